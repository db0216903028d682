"""
``wheelchair-identify``: bias velocities, actuator gains and time constants from a bag.

Examples::

    wheelchair-identify bags/paper_itc_line_circle --out platform.yaml
    wheelchair-identify calibration_bag --method calibration --out platform.yaml --json fit.json

Writes a params file with a ``sim_platform`` section (paper model: ``paper.k_v``,
``paper.k_w``, ``bias.*``) and a ``controller`` section (ITC's known bias means), with the
fit's uncertainty in comments.  The file works with ``--params`` of the offline tools and
``--ros-args --params-file`` of the nodes.  ROS-free.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from wheelchair_control.cli.common import run_tool
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import write_params_file
from wheelchair_control.offline import bag_reader, identify, report


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='wheelchair-identify',
        description='Identify bias velocities and actuator gains from a bag.')
    parser.add_argument('bag', help='rosbag2 directory (MCAP or sqlite3), or a file in one')
    parser.add_argument('--out', required=True, metavar='platform.yaml',
                        help='params file to write')
    parser.add_argument('--method', choices=('auto', 'calibration', 'tracking'),
                        default='auto', help='calibration: wheels lifted, no pose; tracking: '
                        'the true pose is recorded (default: tracking if a pose topic exists)')
    parser.add_argument('--topics', default=None, metavar='ROLE=TOPIC,...',
                        help='topics of the roles pose, odom, accel_cmd')
    parser.add_argument('--json', default=None, metavar='OUT.json', help='write the figures')
    parser.add_argument('--force', action='store_true', help='overwrite existing outputs')
    return parser.parse_args(argv)


def run(args: argparse.Namespace) -> int:
    report.check_outputs([p for p in (args.out, args.json) if p], args.force)
    overrides = bag_reader.parse_topic_overrides(args.topics)
    optional = () if args.method == 'calibration' else ('pose',)
    required = ('odom', 'accel_cmd') + (('pose',) if args.method == 'tracking' else ())
    bag = bag_reader.read_bag(args.bag, required, optional, overrides)
    method = None if args.method == 'auto' else identify.Method(args.method)
    found = identify.identify_bag(bag, method=method)
    platform = SIM_PLATFORM.resolve(found.platform_params())
    controller = CONTROLLER.resolve(found.controller_params())
    keys = list(found.platform_params())
    nodes = {SIM_PLATFORM.node_name: {k: platform[k] for k in keys},
             CONTROLLER.node_name: {k: controller[k] for k in found.controller_params()}}
    write_params_file(args.out, nodes, identify.params_header(found, str(bag.info.path)))
    print(identify.params_header(found, str(bag.info.path)).rstrip())
    print(f'wrote {args.out}')
    if args.json:
        report.write_json(args.json, {'bag': str(bag.info.path), **found.as_dict()})
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_tool(parse_args, run, argv)


if __name__ == '__main__':
    sys.exit(main())

"""
``wheelchair-identify``: bias velocities, actuator gains and time constants from a bag.

Examples::

    wheelchair-identify bags/paper_itc_line_circle --out platform.yaml
    wheelchair-identify calibration_bag --method calibration --out platform.yaml --json fit.json
    wheelchair-identify floor_calibration_bag --model physical --out chair.yaml --plot fit.png

Writes a params file with a ``sim_platform`` section (paper model: ``paper.k_v``,
``paper.k_w``, ``bias.*``) and a ``controller`` section (ITC's known bias means), with the
fit's uncertainty in comments.  ``--model physical`` (a floor calibration run with the true
pose, :mod:`wheelchair_control.offline.identify_physical`) fits the physical model instead:
the drives' gains and PI-loop time constants, the yaw inertia, the wheel radii and the bias,
with R^2 / NRMSE on the held-out part of the run and ``--plot`` of measured against predicted
velocities; what it does not identify (masses, resistance) comes from ``--platform`` (default:
the spec's).  The file works with ``--params`` of the offline tools and
``--ros-args --params-file`` of the nodes.  ROS-free.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from wheelchair_control.cli.common import run_tool
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node, write_params_file
from wheelchair_control.offline import bag_reader, identify, identify_physical, report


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
    parser.add_argument('--model', choices=('paper', 'physical'), default='paper',
                        help='paper: gains, first-order lags, bias (default); physical: the '
                        "drives' PI loops, inertia, radii and bias (needs a pose topic)")
    parser.add_argument('--platform', action='append', default=[], metavar='FILE.yaml',
                        help='--model physical: sim_platform params of what is not identified '
                        '(masses, geometry, resistance; default: the spec defaults)')
    parser.add_argument('--held-out-from-s', type=float, default=None, metavar='S',
                        help='--model physical: seconds into the run from which it is held '
                        'out of the fit (default: the middle)')
    parser.add_argument('--plot', default=None, metavar='OUT.png',
                        help='--model physical: measured against predicted velocities')
    parser.add_argument('--json', default=None, metavar='OUT.json', help='write the figures')
    parser.add_argument('--force', action='store_true', help='overwrite existing outputs')
    return parser.parse_args(argv)


def plot_fit(path: str, fit: identify_physical.PhysicalFit) -> None:
    """Write the measured and predicted v and omega, the held-out part shaded, to ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for i, (axis, unit) in enumerate((('v', 'm/s'), ('omega', 'rad/s'))):
        ax = axes[i]
        ax.plot(fit.t_s, fit.measured[:, i], label='measured (encoders)', lw=1.2)
        ax.plot(fit.t_s, fit.predicted[:, i], '--', label='model', lw=1.0)
        ax.axvspan(fit.held_out_from_s, float(fit.t_s[-1]), color='0.9', label='held out')
        q = fit.quality[f'held_out.{axis}']
        ax.set_ylabel(f'{axis} [{unit}]')
        ax.set_title(f'{axis}: held-out R^2 {q["r2"]:.4f}, NRMSE {q["nrmse"]:.4f}',
                     fontsize=9)
        ax.legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_physical(args: argparse.Namespace) -> int:
    """``--model physical``: fit the physical model and write its params file."""
    overrides = bag_reader.parse_topic_overrides(args.topics)
    bag = bag_reader.read_bag(args.bag, ('odom', 'accel_cmd', 'pose'), (), overrides)
    base_in = params_for_node(args.platform, SIM_PLATFORM.node_name) if args.platform else {}
    base = SIM_PLATFORM.resolve(dict(base_in, model='physical'))
    fit = identify_physical.identify_physical(bag, base, args.held_out_from_s)
    values = fit.platform_params(base)
    platform = SIM_PLATFORM.resolve(values)
    controller = CONTROLLER.resolve(fit.controller_params())
    mass = float(base['physical.user_mass_kg']) + float(base['physical.chair_mass_kg'])
    header = identify_physical.params_header(fit, str(bag.info.path), mass)
    keys = [k for k in platform if k.startswith(('physical.', 'bias.', 'wheel_', 'geometry.'))
            or k in ('model',)]
    nodes = {SIM_PLATFORM.node_name: {k: platform[k] for k in keys},
             CONTROLLER.node_name: {k: controller[k] for k in fit.controller_params()}}
    write_params_file(args.out, nodes, header)
    print(header.rstrip())
    print(f'wrote {args.out}')
    if args.plot:
        plot_fit(args.plot, fit)
        print(f'wrote {args.plot}')
    if args.json:
        report.write_json(args.json, {'bag': str(bag.info.path), **fit.as_dict()})
    return 0


def run(args: argparse.Namespace) -> int:
    report.check_outputs([p for p in (args.out, args.json, args.plot) if p], args.force)
    if args.model == 'physical':
        return run_physical(args)
    if args.plot or args.platform or args.held_out_from_s is not None:
        raise identify.IdentificationError('--plot, --platform and --held-out-from-s go with '
                                           '--model physical')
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

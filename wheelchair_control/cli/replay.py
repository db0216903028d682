r"""
``wheelchair-replay``: replay a recorded bag through the controller, and report.

Examples::

    wheelchair-replay bags/paper_itc_line_circle --params config/controller.yaml \
        --json out/replay.json --report out/replay
    wheelchair-replay BAG --mode closed-loop --params tuned.yaml --platform platform.yaml

``open-loop`` (default) feeds the recorded pose, odometry and reference through the
controller node's step semantics and compares the commands with the recorded ``accel_cmd``
(``accel_cmd_max_abs_diff`` in the JSON).  ``closed-loop`` re-simulates the recorded
reference on a platform model: from ``--platform`` (a ``sim_platform`` params file) or
identified from the bag.  ROS-free.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence

from wheelchair_control.cli.common import ProgressBar, run_tool
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node
from wheelchair_control.offline import bag_reader, identify, replay, report
from wheelchair_control.offline.errors import BagError

#: Bags with more messages than this get a progress bar.
PROGRESS_MIN_MESSAGES = 20000


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='wheelchair-replay',
        description='Replay a recorded bag through the controller and report the metrics.')
    parser.add_argument('bag', help='rosbag2 directory (MCAP or sqlite3), or a file in one')
    parser.add_argument('--params', action='append', default=[], metavar='FILE.yaml',
                        help='params file of the controller (repeatable; later files win)')
    parser.add_argument('--controller', choices=('itc', 'ktc'), default=None,
                        help="controller type (default: the params' controller_type)")
    parser.add_argument('--topics', default=None, metavar='ROLE=TOPIC,...',
                        help='topic of a role: pose, odom, reference, accel_cmd '
                             '(default pose=pose or ground_truth, odom=odom, ...)')
    parser.add_argument('--mode', choices=('open-loop', 'closed-loop'), default='open-loop')
    parser.add_argument('--platform', action='append', default=[], metavar='FILE.yaml',
                        help='closed loop: sim_platform params file (default: identified '
                             'from the bag)')
    parser.add_argument('--seed', type=int, default=0, help='closed loop: seed of the bias')
    parser.add_argument('--seeds', type=int, default=1, metavar='N',
                        help='closed loop: seeds --seed .. --seed + N - 1, metrics averaged')
    parser.add_argument('--from-s', type=float, default=0.0, metavar='S',
                        help='closed loop: replay the reference from S seconds after its start '
                        '(the held-out part of a recording; the platform starts at rest on '
                        'the reference then)')
    parser.add_argument('--before', action='append', default=[], metavar='FILE.yaml',
                        help='closed loop: controller params files to compare against '
                        '(repeatable): prints a before/after table')
    parser.add_argument('--sync-wait-s', type=float, default=None, metavar='S',
                        help="controller sync_wait_s (default: the params'; raised to "
                             f'{replay.LOCKSTEP_SYNC_WAIT_S:g} s for a lockstep bag with /clock, '
                             'as wheelchair-bringup does)')
    parser.add_argument('--json', default=None, metavar='OUT.json', help='write a summary')
    parser.add_argument('--report', default=None, metavar='DIR',
                        help='write series.csv, summary.json and PNG plots into DIR')
    parser.add_argument('--allow-stamp-jumps', action='store_true',
                        help='replay stamps that go back in time as recorded (the '
                             'controller drops them as the node did)')
    parser.add_argument('--no-fast', action='store_true',
                        help='deserialise every message instead of the fast field decoder')
    parser.add_argument('--force', action='store_true', help='overwrite existing outputs')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser.parse_args(argv)


class _Progress:
    """Adapts ``progress(done, total)`` callbacks to a :class:`ProgressBar`."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled
        self.bar: ProgressBar | None = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total < PROGRESS_MIN_MESSAGES:
            return
        if self.bar is None:
            self.bar = ProgressBar(total, self.label)
        self.bar.advance(done - self.bar.done)
        if done >= total:
            self.bar.close()
            self.bar = None


def controller_values(files: Sequence[str], controller_type: str | None,
                      sync_wait_s: float | None = None) -> dict[str, Any]:
    """Return the resolved ``controller`` params of ``files`` (unknown keys refused)."""
    values = params_for_node(files, CONTROLLER.node_name)
    if controller_type:
        values['controller_type'] = controller_type
    if sync_wait_s is not None:
        values['sync_wait_s'] = sync_wait_s
    return CONTROLLER.resolve(values)


def platform_values(files: Sequence[str], bag: bag_reader.BagData, dt_s: float
                    ) -> tuple[dict[str, Any], str]:
    """Return the resolved ``sim_platform`` params and where they came from."""
    if files:
        values = params_for_node(files, SIM_PLATFORM.node_name)
        return SIM_PLATFORM.resolve(values), 'params file ' + ', '.join(files)
    found = identify.identify_bag(bag, dt_s)
    return SIM_PLATFORM.resolve(found.platform_params()), 'identified from the bag'


#: Metrics of the before/after table.
COMPARED = ('mse_x', 'mse_y', 'mse_theta', 'max_lateral_error', 'rms_accel_v',
            'rms_accel_omega')


def _flat_metrics(run: replay.Replay) -> dict[str, float]:
    from wheelchair_control.core.simulate import metrics_of_series
    m = metrics_of_series(run.series)
    return {'mse_x': m.mse_x, 'mse_y': m.mse_y, 'mse_theta': m.mse_theta,
            'max_lateral_error': m.max_lateral_error, 'rms_accel_v': m.rms_accel[0],
            'rms_accel_omega': m.rms_accel[1]}


def before_after(before: Sequence[replay.Replay], after: Sequence[replay.Replay]
                 ) -> dict[str, dict[str, float]]:
    """Return the seed-mean metrics of both parameter sets and their ratio (after / before)."""
    def mean(runs: Sequence[replay.Replay]) -> dict[str, float]:
        rows = [_flat_metrics(r) for r in runs]
        return {k: float(sum(r[k] for r in rows) / len(rows)) for k in COMPARED}
    b, a = mean(before), mean(after)
    return {'before': b, 'after': a,
            'ratio': {k: (a[k] / b[k] if b[k] > 0 else float('nan')) for k in COMPARED}}


def format_before_after(table: dict[str, dict[str, float]], before: Sequence[str],
                        after: Sequence[str], from_s: float, seeds: Sequence[int]) -> str:
    """Return the before/after table as text."""
    lines = [f'before: {", ".join(before)}', f'after:  {", ".join(after)}',
             f'closed loop from {from_s:g} s, mean of seeds {seeds[0]}..{seeds[-1]}',
             f'{"metric":<20}{"before":>12}{"after":>12}{"after/before":>14}']
    for k in COMPARED:
        lines.append(f'{k:<20}{table["before"][k]:>12.3e}{table["after"][k]:>12.3e}'
                     f'{table["ratio"][k]:>14.3f}')
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    outputs = [p for p in (args.json,) if p]
    report.check_outputs(outputs, args.force)
    if args.report:
        from pathlib import Path
        report.check_outputs([Path(args.report) / n for n in report.REPORT_FILES], args.force)
    values = controller_values(args.params, args.controller, args.sync_wait_s)
    overrides = bag_reader.parse_topic_overrides(args.topics)
    progress = _Progress('reading', not args.quiet)
    bag = bag_reader.read_bag(args.bag, bag_reader.CONTROLLER_INPUTS, ('accel_cmd', 'clock'),
                              overrides, fast=not args.no_fast,
                              check_order=not args.allow_stamp_jumps,
                              allow_nonfinite=args.allow_stamp_jumps, progress=progress)
    document: dict[str, Any] = {'bag': str(bag.info.path), 'mode': args.mode,
                                'controller_type': values['controller_type'],
                                'params': list(args.params),
                                'topics': {r: s.topic for r, s in bag.series.items()}}
    if args.sync_wait_s is None:
        values, changed = replay.lockstep_values(bag, values)
        if changed:
            print(f'lockstep bag (has {bag["clock"].topic}): replaying with sync_wait_s = '
                  f'{values["sync_wait_s"]:g} s as wheelchair-bringup runs the controller')
    document['sync_wait_s'] = values['sync_wait_s']
    if args.mode == 'open-loop':
        bar = _Progress('replaying', not args.quiet)
        result = replay.replay_open_loop(bag, values, progress=bar)
    else:
        dt = values['control_period_s']
        platform, source = platform_values(args.platform, bag, dt)
        document['platform'] = source
        if args.seeds < 1:
            raise BagError('--seeds must be >= 1')
        seeds = range(args.seed, args.seed + args.seeds)
        runs = [replay.replay_closed_loop(bag, values, platform, s, from_s=args.from_s)
                for s in seeds]
        result = runs[0]
        if args.before:
            before = controller_values(args.before, args.controller, args.sync_wait_s)
            base = [replay.replay_closed_loop(bag, before, platform, s, from_s=args.from_s)
                    for s in seeds]
            table = before_after(base, runs)
            document['before_after'] = table
            document['before_params'] = list(args.before)
            print(format_before_after(table, args.before, args.params, args.from_s,
                                      list(seeds)))
    document['replay'] = result.summary
    if 'accel_cmd_max_abs_diff' in result.summary:
        document['accel_cmd_max_abs_diff'] = result.summary['accel_cmd_max_abs_diff']
    document['metrics'] = report.summarise(result.series)
    print(report.format_table(document['metrics']))
    if 'accel_cmd_max_abs_diff' in result.summary:
        s = result.summary
        print(f'accel_cmd: {s["accel_cmd_matched"]} of {s["accel_cmd_recorded"]} recorded '
              f'commands matched by stamp, largest difference '
              f'{s["accel_cmd_max_abs_diff"]:.3e}')
    if result.summary.get('dropped'):
        print('dropped inputs: ' + ', '.join(f'{k} {v}'
                                             for k, v in result.summary['dropped'].items()))
    if args.json:
        report.write_json(args.json, document)
    if args.report:
        report.write_report(args.report, result.series, result.stamp_s, document,
                            result.recorded_accel, force=args.force,
                            title=f'{args.mode} {values["controller_type"].upper()}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_tool(parse_args, run, argv)


if __name__ == '__main__':
    sys.exit(main())

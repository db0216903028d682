"""
``wheelchair-tune``: search controller gains on a scenario or a recorded reference.

Examples::

    wheelchair-tune --scenario paper-table1 --out tuned.yaml
    wheelchair-sim --scenario paper-table1 --controllers itc --params tuned.yaml --seeds 20
    wheelchair-tune --bag bags/paper_itc_line_circle --objective comfort --out tuned.yaml
    wheelchair-tune --bag calibration_bag --platform chair.yaml --params chair.yaml \
        --bag-until-s 31.3 --out tuned.yaml     # on an identified physical model

Searches K_x, K_y (KTC: K_x, K_y, K_theta), the MRAC's lambda and gamma (and the bias
estimator's gains when it is enabled) with differential evolution over the vectorised batch
simulator (the paper's model, or the physical model of an identified ``--platform`` file),
inside the sampled-loop stability limits, and validates on held-out seeds.  Writes
a ``controller`` params file (usable with ``--ros-args --params-file``) with the expected
metrics in its comments, and prints the table before and after.  ROS-free.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Any, Sequence

from wheelchair_control.cli.common import ProgressBar, run_tool
from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node, write_params_file
from wheelchair_control.core.runner import control_period
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario, SCENARIOS
from wheelchair_control.offline import bag_reader, identify, report, tuner
from wheelchair_control.offline.batch_sim import ReferenceSeries
from wheelchair_control.offline.errors import TuningError
from wheelchair_control.offline.replay import RecordedTrajectory


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='wheelchair-tune', description='Tune controller gains and write a params file.')
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--scenario', choices=sorted(SCENARIOS), help='a named scenario')
    source.add_argument('--bag', help='a recorded run: its reference, and the platform '
                        'identified from it (or --platform)')
    parser.add_argument('--controller', choices=('itc', 'ktc'), default='itc')
    parser.add_argument('--objective', choices=tuner.OBJECTIVES, default='mse')
    parser.add_argument('--comfort-weight', type=float, default=1.0,
                        help='comfort objective: weight of RMS acceleration and jerk')
    parser.add_argument('--max-accel-rms-ratio', type=float, default=None, metavar='R',
                        help='comfort bound: RMS v_dot and omega_dot each at most R times the '
                        "start values' (a constraint of the search)")
    parser.add_argument('--max-jerk-ratio', type=float, default=None, metavar='R',
                        help='comfort bound: RMS jerk of each axis at most R times the start '
                        "values'")
    parser.add_argument('--max-jerk', type=float, default=None, metavar='M',
                        help='comfort bound: RMS linear jerk at most M [m/s^3]')
    parser.add_argument('--pareto', type=int, default=0, metavar='N',
                        help='print up to N points of the accuracy/comfort Pareto front the '
                        'search saw, evaluated on the held-out seeds')
    parser.add_argument('--seeds', type=int, default=20, help='training seeds (default 20)')
    parser.add_argument('--test-seeds', type=int, default=20,
                        help='held-out seeds 0..N-1 (default 20)')
    parser.add_argument('--params', action='append', default=[], metavar='FILE.yaml',
                        help='params files of the start point (repeatable)')
    parser.add_argument('--platform', action='append', default=[], metavar='FILE.yaml',
                        help='--bag: sim_platform params file instead of identification')
    parser.add_argument('--bag-until-s', type=float, default=None, metavar='S',
                        help='--bag: tune on the recorded reference up to S seconds after its '
                        'start (hold the rest out for wheelchair-replay --from-s S)')
    parser.add_argument('--tune', default=None, metavar='NAME,...',
                        help='parameters to search (default: gains, lambda, gamma)')
    parser.add_argument('--generations', type=int, default=40,
                        help='most generations of differential evolution (default 40)')
    parser.add_argument('--out', required=True, metavar='tuned.yaml')
    parser.add_argument('--json', default=None, metavar='OUT.json', help='write the result')
    parser.add_argument('--force', action='store_true', help='overwrite existing outputs')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser.parse_args(argv)


def _check_counts(args: argparse.Namespace) -> None:
    for name in ('seeds', 'test_seeds', 'generations'):
        if getattr(args, name) < 1:
            raise TuningError(f'--{name.replace("_", "-")} must be >= 1')
    if not args.comfort_weight >= 0.0:
        raise TuningError('--comfort-weight must be >= 0')
    if args.pareto < 0:
        raise TuningError('--pareto must be >= 0')
    if args.bag_until_s is not None and not args.bag:
        raise TuningError('--bag-until-s goes with --bag')
    if args.bag_until_s is not None and not args.bag_until_s > 0.0:
        raise TuningError('--bag-until-s must be > 0')


def scenario_problem(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """Return the problem parts of ``--scenario`` and the command that reproduces it."""
    scenario = get_scenario(args.scenario)
    params = resolve_scenario(scenario, args.params)
    dt = control_period(params)
    reference = ReferenceSeries.from_trajectory(make_trajectory(params['trajectory_publisher']),
                                                dt)
    extra = ''.join(f' --params {p}' for p in args.params)
    reproduce = (f'wheelchair-sim --scenario {scenario.name} --controllers {args.controller}'
                 f'{extra} --params {args.out} --seeds {args.test_seeds} --first-seed 0')
    return {'controller_values': params['controller'], 'reference': reference,
            'platform_values': params['sim_platform'], 'dt_s': dt,
            'source': f'scenario {scenario.name}',
            'paper': dict(scenario.paper.get(args.controller, {}))}, reproduce


def bag_problem(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """Return the problem parts of ``--bag`` and the command that reproduces one seed."""
    controller = CONTROLLER.resolve(params_for_node(args.params, CONTROLLER.node_name))
    dt: float = controller['control_period_s']  # type: ignore[assignment]
    bag = bag_reader.read_bag(args.bag, ('reference', 'pose'), ('odom', 'accel_cmd'))
    if args.platform:
        platform = SIM_PLATFORM.resolve(params_for_node(args.platform,
                                                        SIM_PLATFORM.node_name))
        how = ''.join(f' --platform {p}' for p in args.platform)
    else:
        found = identify.identify_bag(bag, dt)
        platform = SIM_PLATFORM.resolve(found.platform_params())
        how = ''
    pose = bag['pose']
    platform['initial_pose'] = [float(pose['x'][0]), float(pose['y'][0]),
                                float(pose['theta'][0])]
    a_m: float = controller['geometry.a_m']  # type: ignore[assignment]
    max_gap_s: float = controller['input_timeout_s']  # type: ignore[assignment]
    trajectory = RecordedTrajectory(bag['reference'], a_m, max_gap_s)
    duration = trajectory.duration_s + dt
    if args.bag_until_s is not None:
        if args.bag_until_s >= trajectory.duration_s:
            raise TuningError(f'--bag-until-s {args.bag_until_s:g} is not inside the recorded '
                              f'reference ({trajectory.duration_s:g} s)')
        duration = args.bag_until_s
    reference = ReferenceSeries.from_trajectory(trajectory, dt, duration)
    start = ''.join(f' --params {p}' for p in args.params)
    reproduce = (f'wheelchair-replay {args.bag} --mode closed-loop --controller '
                 f'{args.controller}{start} --params {args.out}{how} --seed S (one held-out '
                 'seed S)')
    return {'controller_values': controller, 'reference': reference,
            'platform_values': platform, 'dt_s': dt, 'source': f'bag {args.bag}',
            'paper': {}}, reproduce


def run(args: argparse.Namespace) -> int:
    _check_counts(args)
    report.check_outputs([p for p in (args.out, args.json) if p], args.force)
    parts, reproduce = scenario_problem(args) if args.scenario else bag_problem(args)
    values = parts['controller_values']
    names = tuple(n.strip() for n in args.tune.split(',')) if args.tune else \
        tuner.default_names(args.controller, values)
    bounds = tuner.ComfortBounds(args.max_accel_rms_ratio, args.max_jerk_ratio,
                                 args.max_jerk)
    problem = tuner.TuneProblem(
        controller_type=args.controller, names=names, objective=args.objective,
        comfort_weight=args.comfort_weight, bounds=bounds,
        train_seeds=tuple(range(tuner.TRAIN_SEED_BASE, tuner.TRAIN_SEED_BASE + args.seeds)),
        test_seeds=tuple(range(args.test_seeds)), **parts)
    for name in names:
        tuner.search_bounds(name, values)
    bar = None if args.quiet else ProgressBar(args.generations, 'tuning')

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.advance(done - bar.done)

    result = tuner.tune(problem, max_generations=args.generations, progress=progress)
    if bar is not None:
        bar.close()
    print(tuner.format_table(result))
    front = tuner.held_out_front(result, args.pareto) if args.pareto else []
    if args.pareto:
        print(tuner.format_front(front))
    excess = result.violation('held_out')
    if excess > 0.0:
        comfort = result.comfort()
        raise TuningError(f'the tuned values break the comfort bounds ({bounds.describe()}) '
                          f'on the held-out seeds: accel RMS {comfort["accel_rms_ratio"]:.2f}x, '
                          f'jerk RMS {comfort["jerk_rms_ratio"]:.2f}x, linear jerk RMS '
                          f'{result.metrics["tuned"]["held_out"]["rms_jerk_v"]:.3g} m/s^3; '
                          f'not writing {args.out}')
    obj = result.objective['tuned']['held_out'], result.objective['start']['held_out']
    if not obj[0] < obj[1]:
        raise TuningError(f'the tuned values do not beat the start values on the held-out '
                          f'seeds (objective {obj[0]:.4f} against {obj[1]:.4f}); not writing '
                          f'{args.out}')
    header = tuner.params_header(result, reproduce)
    write_params_file(args.out, tuner.tuned_params(result), header)
    print(f'wrote {args.out}; reproduce with: {reproduce}')
    if args.json:
        report.write_json(args.json, {
            'source': problem.source, 'controller_type': args.controller,
            'objective': args.objective, 'start': result.start, 'tuned': result.tuned,
            'metrics': result.metrics, 'objective_values': result.objective,
            'comfort_ratios': {'start': result.comfort('start'), 'tuned': result.comfort()},
            'comfort_bounds': {'max_accel_rms_ratio': bounds.max_accel_rms_ratio,
                               'max_jerk_ratio': bounds.max_jerk_ratio,
                               'max_jerk_mps3': bounds.max_jerk_mps3},
            'pareto_front': [{'values': point.values, 'held_out': figures}
                             for point, figures in front],
            'train_seeds': list(problem.train_seeds), 'test_seeds': list(problem.test_seeds),
            'evaluations': result.evaluations, 'generations': result.generations,
            'out': str(Path(args.out))})
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_tool(parse_args, run, argv)


if __name__ == '__main__':
    sys.exit(main())

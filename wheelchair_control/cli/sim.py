"""
``wheelchair-sim``: run a scenario closed loop and compare controllers side by side.

Examples::

    wheelchair-sim --scenario paper-table1 --seeds 20 --json out.json --plot out.png
    wheelchair-sim --scenario line --plant lag-0.4          # a chair scenario on another plant
    wheelchair-sim --list-plants                            # the plants and their parameters
    wheelchair-sim --matrix --matrix-set tuned=out/tuned.yaml --json m.json --plot m.png

Prints, per controller, the mean and standard deviation over seeds of MSE_x, MSE_y, MSE_theta
with the paper's figures beside them where the paper has them.  ``--matrix`` runs the
robustness matrix (:mod:`wheelchair_control.offline.matrix`): ITC with the shipped chair file,
the paper's values (``config/controller.yaml``) and any ``--matrix-set`` across plants x chair
trajectories x seeds; it prints one line per cell and writes a JSON and a heat map.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np

from wheelchair_control.cli.common import ProgressBar, refuse_overwrite, run_tool
from wheelchair_control.core.config_files import config_path
from wheelchair_control.core.errors import WheelchairControlError
from wheelchair_control.core.plants import PLANTS
from wheelchair_control.core.runner import control_period, run_once
from wheelchair_control.core.scenarios import (get_scenario, resolve_scenario, Scenario,
                                               SCENARIOS)
from wheelchair_control.core.simulate import SimResult
from wheelchair_control.offline import matrix

MSE_KEYS = ('mse_x', 'mse_y', 'mse_theta')


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='wheelchair-sim', description='Run a scenario closed loop and compare controllers.')
    parser.add_argument('--scenario', default='paper-table1', choices=sorted(SCENARIOS),
                        help='scenario to run (default: paper-table1)')
    parser.add_argument('--controllers', default='itc,ktc',
                        help='comma-separated controller types (default: itc,ktc)')
    parser.add_argument('--plant', default=None, choices=sorted(PLANTS),
                        help="plant variant instead of the scenario's (see --list-plants)")
    parser.add_argument('--list-plants', action='store_true',
                        help='print the plant variants and their sim_platform values, and exit')
    parser.add_argument('--seeds', type=int, default=None,
                        help='number of seeds (default: 1; --matrix: 3)')
    parser.add_argument('--first-seed', type=int, default=0, help='first seed (default: 0)')
    parser.add_argument('--dt', type=float, default=None, help='control period [s]')
    parser.add_argument('--params', action='append', default=[], metavar='FILE.yaml',
                        help='ROS 2 params file (repeatable; later files win)')
    parser.add_argument('--initial-pose', default=None, metavar='X,Y,THETA',
                        help='initial pose of C [m, m, rad]')
    parser.add_argument('--json', default=None, metavar='OUT.json', help='write a summary')
    parser.add_argument('--plot', default=None, metavar='OUT.png',
                        help='plot paths and errors of the first seed')
    parser.add_argument('--force', action='store_true', help='overwrite existing outputs')
    group = parser.add_argument_group('robustness matrix')
    group.add_argument('--matrix', action='store_true',
                       help='run ITC across plants x chair trajectories x seeds for the shipped '
                            "chair file, the paper's values and every --matrix-set; --plot "
                            'draws a heat map')
    group.add_argument('--matrix-set', action='append', default=[], metavar='LABEL=FILE[,FILE]',
                       help='another set of params files, read over the chair files '
                            '(repeatable)')
    group.add_argument('--plants', default=None, metavar='NAME,...',
                       help='plants of the matrix (default: all)')
    group.add_argument('--trajectories', default=None, metavar='NAME,...',
                       help='chair scenarios of the matrix (default: '
                            f'{",".join(matrix.DEFAULT_TRAJECTORIES)})')
    group.add_argument('--jobs', type=int, default=2,
                       help='processes of the matrix (default: 2)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser.parse_args(argv)


def parse_pose(text: str | None) -> tuple[float, float, float] | None:
    """Parse ``X,Y,THETA`` into floats, or None."""
    if text is None:
        return None
    parts = text.split(',')
    if len(parts) != 3:
        raise WheelchairControlError(f'--initial-pose needs X,Y,THETA, got {text!r}')
    try:
        pose = tuple(float(p) for p in parts)
    except ValueError:
        raise WheelchairControlError(f'--initial-pose needs numbers, got {text!r}') from None
    if not all(math.isfinite(p) for p in pose):
        raise WheelchairControlError('--initial-pose must be finite')
    return pose  # type: ignore[return-value]


def summarise(results: list[SimResult]) -> dict[str, Any]:
    """Return means over seeds (and per-seed figures) in the JSON schema."""
    per_seed = [r.metrics.as_dict() for r in results]
    out: dict[str, Any] = {}
    for key in MSE_KEYS + ('max_lateral_error',):
        values = np.array([m[key] for m in per_seed])
        out[key] = float(values.mean())
        out[key + '_std'] = float(values.std())
    for key in ('rms_accel', 'rms_jerk', 'final_pose_error'):
        out[key] = np.mean([m[key] for m in per_seed], axis=0).tolist()
    out['per_seed'] = per_seed
    return out


def format_table(scenario: Scenario, summary: dict[str, dict[str, Any]]) -> str:
    """Return the comparison table, paper figures beside ours."""
    lines = [f'scenario {scenario.name}: {scenario.description}',
             f'{"":6s} {"metric":10s} {"mean":>10s} {"std":>10s} {"paper":>10s} {"ratio":>7s}']
    for ctrl, figures in summary.items():
        paper = scenario.paper.get(ctrl, {})
        for key in MSE_KEYS:
            mean, std = figures[key], figures[key + '_std']
            ref = paper.get(key)
            ref_text = f'{ref:10.3e}' if ref is not None else f'{"-":>10s}'
            ratio = f'{mean / ref:7.2f}' if ref else f'{"-":>7s}'
            lines.append(f'{ctrl:6s} {key:10s} {mean:10.3e} {std:10.3e} {ref_text} {ratio}')
        lines.append(f'{ctrl:6s} {"max_lat":10s} {figures["max_lateral_error"]:10.3e} '
                     f'{figures["max_lateral_error_std"]:10.3e}')
    if len(summary) >= 2 and 'itc' in summary and 'ktc' in summary:
        ratios = ', '.join(f'{k}: {summary["ktc"][k] / summary["itc"][k]:.1f}' for k in MSE_KEYS)
        lines.append(f'KTC/ITC  {ratios}')
    if scenario.paper_source:
        lines.append(f'paper figures: {scenario.paper_source}')
    return '\n'.join(lines)


def plot(path: str, scenario: Scenario, runs: dict[str, SimResult]) -> None:
    """Draw reference and tracked G paths and the errors over time (paper Figures 4 and 5)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 7))
    ax_path = fig.add_subplot(1, 2, 1)
    first = next(iter(runs.values()))
    ax_path.plot(first.column('ref_x'), first.column('ref_y'), color='0.6', lw=3,
                 label='reference (G)')
    for ctrl, res in runs.items():
        ax_path.plot(res.column('x_g'), res.column('y_g'), lw=1.4, label=ctrl.upper())
    ax_path.set_xlabel('X [m]')
    ax_path.set_ylabel('Y [m]')
    ax_path.set_aspect('equal', adjustable='datalim')
    ax_path.set_title(f'{scenario.name}: paths of G')
    ax_path.legend()
    for row, (name, unit) in enumerate((('x_e', 'm'), ('y_e', 'm'), ('theta_e', 'rad'))):
        ax = fig.add_subplot(3, 2, 2 * row + 2)
        for ctrl, res in runs.items():
            ax.plot(res.column('t'), res.column(name), lw=1.0, label=ctrl.upper())
        ax.set_ylabel(f'{name} [{unit}]')
        ax.grid(True, alpha=0.3)
        if row == 2:
            ax.set_xlabel('t [s]')
        if row == 0:
            ax.legend()
            ax.set_title('tracking errors (platform frame)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def list_plants() -> str:
    """Return the plant variants, one per line, with their ``sim_platform`` values."""
    lines = []
    for plant in PLANTS.values():
        values = ', '.join(f'{k}: {v}' for k, v in plant.overrides.items()) or \
            '(config/sim_platform_chair.yaml as it is)'
        lines.append(f'{plant.name:13s} {plant.family:16s} {plant.description}\n'
                     f'{"":13s} {values}')
    return '\n'.join(lines)


def _names(text: str | None, default: Sequence[str]) -> list[str]:
    if text is None:
        return list(default)
    names = [n.strip() for n in text.split(',') if n.strip()]
    if not names:
        raise WheelchairControlError(f'empty list {text!r}')
    return names


def matrix_sets(specs: Sequence[str]) -> list[matrix.ParamsSet]:
    """Return the shipped chair file, the paper's values and ``LABEL=FILE[,FILE]`` sets."""
    sets = [matrix.ParamsSet('chair', ()),
            matrix.ParamsSet('paper', (str(config_path('controller.yaml')),))]
    for spec in specs:
        label, sep, files = spec.partition('=')
        label = label.strip()
        paths = tuple(f.strip() for f in files.split(',') if f.strip())
        if not sep or not label or not paths:
            raise WheelchairControlError(f'--matrix-set needs LABEL=FILE[,FILE], got {spec!r}')
        if label in {s.label for s in sets}:
            raise WheelchairControlError(f'--matrix-set: label {label!r} used twice')
        for path in paths:
            if not Path(path).is_file():
                raise WheelchairControlError(f'--matrix-set: {path}: no such file')
        sets.append(matrix.ParamsSet(label, paths))
    return sets


def run_matrix(args: argparse.Namespace) -> int:
    """Run the robustness matrix (``--matrix``)."""
    if args.params:
        raise WheelchairControlError('--params does not apply to --matrix; give the files as '
                                     'a --matrix-set')
    if args.plant is not None:
        raise WheelchairControlError('--plant does not apply to --matrix; use --plants')
    if not 1 <= args.jobs <= 2:
        raise WheelchairControlError('--jobs must be 1 or 2 (the machine is shared)')
    seeds = 3 if args.seeds is None else args.seeds
    if seeds < 1:
        raise WheelchairControlError('--seeds must be >= 1')
    sets = matrix_sets(args.matrix_set)
    plants = _names(args.plants, tuple(PLANTS))
    trajectories = _names(args.trajectories, matrix.DEFAULT_TRAJECTORIES)
    seed_list = range(args.first_seed, args.first_seed + seeds)
    todo = matrix.tasks(sets, plants, trajectories, seed_list)     # checks every name
    for out in (args.json, args.plot):
        if out:
            refuse_overwrite(out, args.force)
    bar = None if args.quiet else ProgressBar(len(todo), 'matrix')
    cells = matrix.run_matrix(sets, plants, trajectories, seed_list, args.jobs,
                              bar.advance if bar else None)
    if bar:
        bar.close()
    print(matrix.format_table(cells))
    if args.json:
        command = 'wheelchair-sim --matrix ' + ' '.join(
            f'--matrix-set {s}' for s in args.matrix_set)
        doc = matrix.to_json(cells, sets, command.strip())
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n', encoding='utf-8')
    if args.plot:
        matrix.plot_heatmap(args.plot, cells)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.list_plants:
        print(list_plants())
        return 0
    if args.matrix:
        return run_matrix(args)
    if args.seeds is None:
        args.seeds = 1
    scenario = get_scenario(args.scenario)
    controllers = [c.strip().lower() for c in args.controllers.split(',') if c.strip()]
    for ctrl in controllers:
        if ctrl not in ('itc', 'ktc'):
            raise WheelchairControlError(f'--controllers: unknown controller {ctrl!r}')
    if args.seeds < 1:
        raise WheelchairControlError('--seeds must be >= 1')
    if args.dt is not None and not (math.isfinite(args.dt) and args.dt > 0.0):
        raise WheelchairControlError('--dt must be a positive number of seconds')
    for out in (args.json, args.plot):
        if out:
            refuse_overwrite(out, args.force)
    params = resolve_scenario(scenario, args.params, args.dt, parse_pose(args.initial_pose),
                              plant=args.plant)
    dt = control_period(params)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    bar = None if args.quiet or len(controllers) * args.seeds < 4 else ProgressBar(
        len(controllers) * args.seeds, 'simulating')
    summary: dict[str, dict[str, Any]] = {}
    first_runs: dict[str, SimResult] = {}
    for ctrl in controllers:
        results = []
        for seed in seeds:
            results.append(run_once(params, ctrl, seed))
            if bar:
                bar.advance()
        first_runs[ctrl] = results[0]
        summary[ctrl] = summarise(results)
    if bar:
        bar.close()
    print(format_table(scenario, summary))
    if args.json:
        doc = {'scenario': scenario.name, 'plant': args.plant or scenario.plant,
               'dt': dt, 'seeds': args.seeds,
               'first_seed': args.first_seed, 'params': [str(p) for p in args.params],
               'results': summary, 'paper': dict(scenario.paper)}
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n', encoding='utf-8')
    if args.plot:
        plot(args.plot, scenario, first_runs)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_tool(parse_args, run, argv)


if __name__ == '__main__':
    sys.exit(main())

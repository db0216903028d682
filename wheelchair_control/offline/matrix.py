"""
The robustness matrix: controller params files x plant variants x chair trajectories x seeds.

Each cell is one controller file (a *set*: the shipped chair file, the paper's values, tuned
values ...) on one plant of :mod:`wheelchair_control.core.plants` and one chair trajectory (a
chair scenario of :mod:`wheelchair_control.core.scenarios`), run closed loop with ITC for a
few seeds.  A set's files are read over the scenario's shipped chair files, so a set that
gives only a ``controller`` section changes only the controller.

The aim for the shipped chair file (issue 10): in every cell, MSE_x and MSE_y at most
:data:`AIM_MSE_M2` (mean over the seeds), adaptation bounded, and the chair's accelerations
within the controller's configured limits.  How each figure is taken:

- ``mse_x``, ``mse_y`` [m^2], ``max_lateral_error`` [m], ``rms_accel_v`` [m/s^2],
  ``rms_accel_omega`` [rad/s^2] (of the commands): :mod:`wheelchair_control.core.metrics`,
  means over the seeds, and the worst seed beside them;
- ``peak_accel_v``, ``peak_accel_omega``: the largest change of the encoder velocity over one
  control period divided by the period, over the run: what the chair did, not what was asked;
  compared with ``limits.linear.max_acceleration``/``max_deceleration`` (the larger) and
  ``limits.angular.max_acceleration``, plus :data:`ENCODER_ALLOWANCE` for the quantised
  encoders' own noise;
- ``theta_abs_max``: the largest |theta| of the four adapted gains; a run *diverged* if any
  figure is not finite, or |theta| exceeds :data:`THETA_BOUND`, or G ends farther than
  :data:`DIVERGED_POSITION_M` from the reference.

Cells run in at most ``jobs`` processes (2 by default: the machine is shared).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
import math
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.plants import get_plant, PLANTS
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.core.simulate import COLUMN, SimResult

#: The aim: MSE_x and MSE_y at most this in every cell [m^2].
AIM_MSE_M2 = 2e-3
#: Adapted gains larger than this in magnitude count as divergence [-].
THETA_BOUND = 50.0
#: G farther than this from the reference at the end counts as divergence [m].
DIVERGED_POSITION_M = 1.0
#: Allowance on the measured peak accelerations for the encoders' quantisation and noise: a
#: velocity difference over one period is off by up to about 4 counts of a 4096-count encoder
#: on 0.17 m wheels (2 per reading, 0.56 m track), 0.052 m/s^2 and 0.19 rad/s^2 at 0.1 s
#: [m/s^2], [rad/s^2].
ENCODER_ALLOWANCE = (0.06, 0.2)
#: The chair trajectories of the matrix (chair scenarios).
DEFAULT_TRAJECTORIES = ('line', 'arc', 'figure-eight', 'reversing', 'waypoints')
#: Default seeds.
DEFAULT_SEEDS = (0, 1, 2)
#: Figures of a cell, averaged over seeds.
FIGURES = ('mse_x', 'mse_y', 'max_lateral_error', 'rms_accel_v', 'rms_accel_omega',
           'peak_accel_v', 'peak_accel_omega', 'theta_abs_max')


@dataclass(frozen=True)
class ParamsSet:
    """A labelled list of params files read over the chair's shipped files."""

    label: str
    files: tuple[str, ...]


@dataclass(frozen=True)
class CellTask:
    """One cell to run: a set, a plant, a trajectory (a chair scenario), the seeds."""

    params_set: ParamsSet
    plant: str
    trajectory: str
    seeds: tuple[int, ...]


@dataclass
class Cell:
    """The figures of one cell: means over seeds, worst seeds, and the verdicts."""

    set: str  # noqa: A003 - the matrix's set label, as in its JSON and tables
    plant: str
    trajectory: str
    seeds: list[int]
    mean: dict[str, float]
    worst: dict[str, float]
    limits: dict[str, float]
    diverged: bool
    within_limits: bool
    meets_aim: bool
    per_seed: list[dict[str, float]] = field(default_factory=list)


def run_figures(result: SimResult, dt_s: float) -> dict[str, float]:
    """Return the matrix figures of one run (see the module docstring)."""
    m = result.metrics
    s = result.series
    v = s[:, COLUMN['v_enc']]
    w = s[:, COLUMN['omega_enc']]
    thetas = s[:, [COLUMN[c] for c in ('theta_v1', 'theta_v2', 'theta_w1', 'theta_w2')]]
    dx, dy = (s[-1, COLUMN['ref_x']] - s[-1, COLUMN['x_g']],
              s[-1, COLUMN['ref_y']] - s[-1, COLUMN['y_g']])
    return {
        'mse_x': m.mse_x, 'mse_y': m.mse_y, 'max_lateral_error': m.max_lateral_error,
        'rms_accel_v': m.rms_accel[0], 'rms_accel_omega': m.rms_accel[1],
        'peak_accel_v': float(np.max(np.abs(np.diff(v)))) / dt_s if len(v) > 1 else 0.0,
        'peak_accel_omega': float(np.max(np.abs(np.diff(w)))) / dt_s if len(w) > 1 else 0.0,
        'theta_abs_max': float(np.max(np.abs(thetas))),
        'final_position_error': float(math.hypot(dx, dy)),
    }


def _diverged(fig: Mapping[str, float]) -> bool:
    return (not all(math.isfinite(x) for x in fig.values())
            or fig['theta_abs_max'] > THETA_BOUND
            or fig['final_position_error'] > DIVERGED_POSITION_M)


def run_cell(task: CellTask) -> Cell:
    """Run one cell's seeds and return its figures."""
    scenario = get_scenario(task.trajectory)
    if not scenario.for_chair:
        raise ConfigError(f'trajectory {task.trajectory!r} is not a chair scenario')
    params = resolve_scenario(scenario, task.params_set.files, plant=task.plant)
    ctrl = params['controller']
    dt = ctrl['control_period_s']
    limits = {'accel_v': max(ctrl['limits.linear.max_acceleration'],
                             ctrl['limits.linear.max_deceleration']),
              'accel_omega': ctrl['limits.angular.max_acceleration']}
    per_seed = [run_figures(run_once(params, 'itc', seed), dt) for seed in task.seeds]
    mean = {k: float(np.mean([f[k] for f in per_seed])) for k in FIGURES}
    worst = {k: float(np.max([f[k] for f in per_seed])) for k in FIGURES}
    diverged = any(_diverged(f) for f in per_seed)
    within = (worst['peak_accel_v'] <= limits['accel_v'] + ENCODER_ALLOWANCE[0]
              and worst['peak_accel_omega'] <= limits['accel_omega'] + ENCODER_ALLOWANCE[1])
    meets = (not diverged and within and mean['mse_x'] <= AIM_MSE_M2
             and mean['mse_y'] <= AIM_MSE_M2)
    return Cell(task.params_set.label, task.plant, task.trajectory, list(task.seeds), mean,
                worst, limits, diverged, within, meets, per_seed)


def tasks(sets: Sequence[ParamsSet], plants: Iterable[str], trajectories: Iterable[str],
          seeds: Iterable[int]) -> list[CellTask]:
    """Return the cells of the matrix, every name checked."""
    plant_names = [get_plant(p).name for p in plants]
    trajectory_names = list(trajectories)
    for name in trajectory_names:
        if not get_scenario(name).for_chair:
            raise ConfigError(f'trajectory {name!r} is not a chair scenario')
    seed_list = tuple(seeds)
    if not seed_list:
        raise ConfigError('the matrix needs at least one seed')
    return [CellTask(s, p, t, seed_list) for s in sets for p in plant_names
            for t in trajectory_names]


def run_matrix(sets: Sequence[ParamsSet], plants: Iterable[str] = tuple(PLANTS),
               trajectories: Iterable[str] = DEFAULT_TRAJECTORIES,
               seeds: Iterable[int] = DEFAULT_SEEDS, jobs: int = 2,
               progress: Callable[[int], None] | None = None) -> list[Cell]:
    """Run every cell, in up to ``jobs`` processes; ``progress(n)`` after each cell."""
    todo = tasks(sets, plants, trajectories, seeds)
    if jobs <= 1:
        out = []
        for task in todo:
            out.append(run_cell(task))
            if progress:
                progress(1)
        return out
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        out = []
        for cell in pool.map(run_cell, todo):
            out.append(cell)
            if progress:
                progress(1)
        return out


def summary(cells: Sequence[Cell]) -> dict[str, dict[str, Any]]:
    """Return per set: cells, cells meeting the aim, the failing cells and the worst figures."""
    out: dict[str, dict[str, Any]] = {}
    for label in dict.fromkeys(c.set for c in cells):
        mine = [c for c in cells if c.set == label]
        failing = [c for c in mine if not c.meets_aim]
        out[label] = {
            'cells': len(mine), 'meet_aim': len(mine) - len(failing),
            'diverged': sum(c.diverged for c in mine),
            'outside_limits': sum(not c.within_limits for c in mine),
            'worst_mse_x': max(c.mean['mse_x'] for c in mine),
            'worst_mse_y': max(c.mean['mse_y'] for c in mine),
            'worst_max_lateral_error': max(c.worst['max_lateral_error'] for c in mine),
            'mean_rms_accel_v': float(np.mean([c.mean['rms_accel_v'] for c in mine])),
            'failing': [f'{c.plant}/{c.trajectory}' for c in failing],
        }
    return out


def format_table(cells: Sequence[Cell]) -> str:
    """Return the matrix as text: one line per cell, then a summary line per set."""
    lines = [f'{"set":8s} {"plant":13s} {"trajectory":12s} {"MSE_x":>9s} {"MSE_y":>9s} '
             f'{"max_lat":>8s} {"rms_a_v":>8s} {"rms_a_w":>8s} {"pk_a_v":>7s} {"pk_a_w":>7s} '
             f'{"theta":>6s}  aim']
    for c in cells:
        m = c.mean
        verdict = 'ok' if c.meets_aim else ('DIVERGED' if c.diverged else (
            'LIMITS' if not c.within_limits else 'miss'))
        lines.append(f'{c.set:8s} {c.plant:13s} {c.trajectory:12s} {m["mse_x"]:9.2e} '
                     f'{m["mse_y"]:9.2e} {c.worst["max_lateral_error"]:8.3f} '
                     f'{m["rms_accel_v"]:8.3f} {m["rms_accel_omega"]:8.3f} '
                     f'{c.worst["peak_accel_v"]:7.2f} {c.worst["peak_accel_omega"]:7.2f} '
                     f'{c.worst["theta_abs_max"]:6.2f}  {verdict}')
    for label, s in summary(cells).items():
        lines.append(f'{label}: {s["meet_aim"]}/{s["cells"]} cells meet the aim (MSE_x, MSE_y '
                     f'<= {AIM_MSE_M2:g} m^2, bounded, within limits); worst MSE_x '
                     f'{s["worst_mse_x"]:.2e}, MSE_y {s["worst_mse_y"]:.2e}; diverged '
                     f'{s["diverged"]}, outside limits {s["outside_limits"]}')
        if s['failing']:
            lines.append(f'{label}: missed in {", ".join(s["failing"])}')
    return '\n'.join(lines)


def to_json(cells: Sequence[Cell], sets: Sequence[ParamsSet], command: str = ''
            ) -> dict[str, Any]:
    """Return the JSON document of a matrix run."""
    return {
        'command': command,
        'aim': {'mse_m2': AIM_MSE_M2, 'theta_bound': THETA_BOUND,
                'diverged_position_m': DIVERGED_POSITION_M,
                'encoder_allowance': list(ENCODER_ALLOWANCE)},
        'sets': {s.label: list(s.files) for s in sets},
        'plants': {name: {'description': p.description, 'family': p.family,
                          'sim_platform': dict(p.overrides)} for name, p in PLANTS.items()
                   if any(c.plant == name for c in cells)},
        'trajectories': list(dict.fromkeys(c.trajectory for c in cells)),
        'summary': summary(cells),
        'cells': [asdict(c) for c in cells],
    }


def plot_heatmap(path: str | Path, cells: Sequence[Cell]) -> None:
    """
    Draw one heat map per set: plants by trajectories, colour log10(max(MSE_x, MSE_y) / aim).

    Cells that miss the aim are framed; the number in a cell is max(MSE_x, MSE_y) in units of
    1e-3 m^2 (``D`` if it diverged).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    labels = list(dict.fromkeys(c.set for c in cells))
    plants = list(dict.fromkeys(c.plant for c in cells))
    trajectories = list(dict.fromkeys(c.trajectory for c in cells))
    index = {(c.set, c.plant, c.trajectory): c for c in cells}
    fig, axes = plt.subplots(1, len(labels), figsize=(1.2 + 2.6 * len(labels) * max(
        1, len(trajectories)) / 4, 0.9 + 0.36 * len(plants)), squeeze=False)
    norm = TwoSlopeNorm(vmin=-2.0, vcenter=0.0, vmax=2.0)
    image = None
    for ax, label in zip(axes[0], labels):
        grid = np.full((len(plants), len(trajectories)), np.nan)
        for i, p in enumerate(plants):
            for j, t in enumerate(trajectories):
                c = index.get((label, p, t))
                if c is None:
                    continue
                worst = max(c.mean['mse_x'], c.mean['mse_y'])
                value = 2.0 if c.diverged or not math.isfinite(worst) else \
                    math.log10(max(worst, 1e-9) / AIM_MSE_M2)
                grid[i, j] = min(max(value, -2.0), 2.0)
                text = 'D' if c.diverged else (
                    f'{worst * 1e3:.2g}' if worst * 1e3 < 99.5 else '>99')
                ax.text(j, i, text, ha='center', va='center', fontsize=7)
                if not c.meets_aim:
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False,
                                               edgecolor='black', lw=1.6))
        image = ax.imshow(grid, cmap='RdYlGn_r', norm=norm, aspect='auto')
        ax.set_xticks(range(len(trajectories)), trajectories, rotation=40, ha='right',
                      fontsize=8)
        ax.set_yticks(range(len(plants)), plants if ax is axes[0][0] else [''] * len(plants),
                      fontsize=8)
        n_ok = sum(index[(label, p, t)].meets_aim for p in plants for t in trajectories
                   if (label, p, t) in index)
        ax.set_title(f'{label}: {n_ok}/{len(plants) * len(trajectories)} meet', fontsize=9)
    if image is not None:
        bar = fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8)
        bar.set_label('log10(max(MSE_x, MSE_y) / 2e-3)')
    fig.suptitle('ITC across plants: max(MSE_x, MSE_y) [1e-3 m^2], framed = misses the aim',
                 fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches='tight')
    plt.close(fig)

"""
Gain tuning: ``scipy.optimize.differential_evolution`` over the vectorised batch simulator.

A :class:`TuneProblem` holds what is fixed (base controller params, reference, paper platform,
control period, seeds) and what is searched (a few controller params, in log10 space, inside
bounds that keep the sampled loop stable: :data:`~wheelchair_control.core.param_specs.MAX_KX_DT`
and :data:`~wheelchair_control.core.param_specs.MAX_A_KY_DT`).  Each generation of the search
is one :func:`~wheelchair_control.offline.batch_sim.simulate_batch` call: the population and
the training seeds at once.  The result is rounded to four significant digits (what the YAML
holds is what was evaluated), checked by the controller's own parameter validation, and
validated on held-out seeds.

Objectives (lower is better; each term normalised by the start values' figure on the training
seeds, so that 1.0 per term means "as good as before"):

- ``mse``: MSE_x + MSE_y + MSE_theta.
- ``comfort``: the ``mse`` objective / 3 + ``comfort_weight`` x the mean of RMS v_dot,
  RMS omega_dot, RMS jerk (both axes), each normalised.

**Comfort bounds** (:class:`ComfortBounds`) are constraints, not weights: a candidate whose RMS
acceleration or RMS jerk (either axis) exceeds its bound on the training seeds ranks below
every candidate that meets them, by how far it exceeds them.  Ratios are against the start
values on the same seeds (for ``paper-table1`` the start values are the paper's gains), so
"3x" means three times the start values' RMS.  Every candidate evaluated is kept, so the
accuracy/comfort trade-off the search saw can be printed as a Pareto front
(:func:`pareto_front`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import CONTROLLER, MAX_A_KY_DT, MAX_KX_DT
from wheelchair_control.offline.batch_sim import (BatchPlant, plant_from_params,
                                                  ReferenceSeries, simulate_batch)
from wheelchair_control.offline.errors import TuningError

OBJECTIVES = ('mse', 'comfort')
MSE_KEYS = ('mse_x', 'mse_y', 'mse_theta')
COMFORT_KEYS = ('rms_accel_v', 'rms_accel_omega', 'rms_jerk_v', 'rms_jerk_omega')
#: Objective of a candidate whose run diverged.
DIVERGED = 1e6
#: Objective floor of a candidate that breaks a comfort bound (above any feasible one).
INFEASIBLE = 1e3
#: The search holds comfort bounds this much tighter on the training seeds, so that the
#: rounded result still meets them on held-out seeds (which the CLI checks at the full bound).
BOUND_MARGIN = 0.98
#: First training seed: far from the held-out seeds 0, 1, ... that wheelchair-sim runs.
TRAIN_SEED_BASE = 10_000
#: Significant digits of the tuned values.
DIGITS = 4
#: Safety factor under the sampled-loop limits.
LIMIT_MARGIN = 0.999

#: Fixed search ranges [lo, hi] of parameters without a stability limit.
_RANGES = {
    'ktc.k_y': (0.05, 50.0), 'ktc.k_theta': (0.05, 50.0),
    'mrac.linear.lambda': (0.1, 10.0), 'mrac.angular.lambda': (0.1, 10.0),
    'mrac.linear.gamma': (0.01, 10.0), 'mrac.angular.gamma': (0.01, 10.0),
    'bias_estimator.gamma_v': (0.01, 10.0), 'bias_estimator.gamma_omega': (0.01, 10.0),
    'mrac.linear.drive_tau_s': (0.02, 1.0), 'mrac.angular.drive_tau_s': (0.02, 1.0),
    'feedforward.linear.lead_s': (0.02, 1.0), 'feedforward.angular.lead_s': (0.02, 1.0),
}
_GAIN_FLOOR = 0.05


def default_names(controller_type: str, values: Mapping[str, Any]) -> tuple[str, ...]:
    """Return the parameters searched by default: gains, lambda, gamma (and bias gains)."""
    gains = ('itc.k_x', 'itc.k_y') if controller_type == 'itc' else \
        ('ktc.k_x', 'ktc.k_y', 'ktc.k_theta')
    mrac = ('mrac.linear.lambda', 'mrac.linear.gamma', 'mrac.angular.lambda',
            'mrac.angular.gamma')
    extra: tuple[str, ...] = ()
    if controller_type == 'itc' and values['bias_estimator.enabled']:
        extra = ('bias_estimator.gamma_v', 'bias_estimator.gamma_omega')
    return gains + mrac + extra


def search_bounds(name: str, values: Mapping[str, Any]) -> tuple[float, float]:
    """Return the search range of ``name``: stability limits for gains, else fixed ranges."""
    dt = values['control_period_s']
    a = values['geometry.a_m']
    if name in ('itc.k_x', 'ktc.k_x'):
        return _GAIN_FLOOR, LIMIT_MARGIN * MAX_KX_DT / dt
    if name == 'itc.k_y':
        return _GAIN_FLOOR, LIMIT_MARGIN * MAX_A_KY_DT / (a * dt)
    if name in _RANGES:
        return _RANGES[name]
    raise TuningError(f'parameter {name!r} cannot be tuned; choose from '
                      f'{", ".join(["itc.k_x", "itc.k_y", "ktc.k_x", *_RANGES])}')


def round_significant(value: float, digits: int = DIGITS) -> float:
    """Round ``value`` to ``digits`` significant digits."""
    if value == 0.0 or not math.isfinite(value):
        return value
    return float(f'{value:.{digits - 1}e}')


@dataclass(frozen=True)
class ComfortBounds:
    """
    Bounds on what the occupant feels, as constraints of the search (``None``: no bound).

    ``max_accel_rms_ratio``: RMS v_dot and RMS omega_dot each at most this times the start
    values' [-]; ``max_jerk_ratio``: the same for RMS jerk [-]; ``max_jerk_mps3``: RMS linear
    jerk at most this [m/s^3].
    """

    max_accel_rms_ratio: float | None = None
    max_jerk_ratio: float | None = None
    max_jerk_mps3: float | None = None

    def __post_init__(self) -> None:
        for name in ('max_accel_rms_ratio', 'max_jerk_ratio', 'max_jerk_mps3'):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise TuningError(f'--{name.replace("_", "-").replace("-mps3", "")} must be '
                                  f'a positive number, got {value!r}')

    def scaled(self, factor: float) -> ComfortBounds:
        """Return the bounds times ``factor`` (``None`` stays ``None``)."""
        def scale(value: float | None) -> float | None:
            return None if value is None else value * factor
        return ComfortBounds(scale(self.max_accel_rms_ratio), scale(self.max_jerk_ratio),
                             scale(self.max_jerk_mps3))

    def active(self) -> bool:
        """Return whether any bound is set."""
        return any(v is not None for v in (self.max_accel_rms_ratio, self.max_jerk_ratio,
                                           self.max_jerk_mps3))

    def describe(self) -> str:
        """Return the bounds as text, e.g. ``accel RMS <= 3x start``."""
        parts = []
        if self.max_accel_rms_ratio is not None:
            parts.append(f'accel RMS <= {self.max_accel_rms_ratio:g}x start')
        if self.max_jerk_ratio is not None:
            parts.append(f'jerk RMS <= {self.max_jerk_ratio:g}x start')
        if self.max_jerk_mps3 is not None:
            parts.append(f'linear jerk RMS <= {self.max_jerk_mps3:g} m/s^3')
        return ', '.join(parts) if parts else 'none'


def comfort_ratios(means: Mapping[str, Any], baseline: Mapping[str, float]
                   ) -> dict[str, Any]:
    """
    Return the comfort figures against ``baseline`` (the start values' seed means).

    ``accel_rms_ratio`` and ``jerk_rms_ratio`` are the larger of the two axes' ratios; the
    per-axis ratios are ``<metric>_ratio``.  Arrays in, arrays out.
    """
    out: dict[str, Any] = {}
    for key in COMFORT_KEYS:
        out[key + '_ratio'] = np.asarray(means[key]) / max(baseline[key], 1e-12)
    out['accel_rms_ratio'] = np.maximum(out['rms_accel_v_ratio'], out['rms_accel_omega_ratio'])
    out['jerk_rms_ratio'] = np.maximum(out['rms_jerk_v_ratio'], out['rms_jerk_omega_ratio'])
    return out


def bound_violation(means: Mapping[str, Any], baseline: Mapping[str, float],
                    bounds: ComfortBounds) -> np.ndarray:
    """Return how far each candidate exceeds the bounds (sum of relative excesses; 0: met)."""
    ratios = comfort_ratios(means, baseline)
    excess = np.zeros_like(np.asarray(means['mse_x'], dtype=float))
    pairs = ((bounds.max_accel_rms_ratio, ratios['accel_rms_ratio']),
             (bounds.max_jerk_ratio, ratios['jerk_rms_ratio']),
             (bounds.max_jerk_mps3, np.asarray(means['rms_jerk_v'])))
    for bound, value in pairs:
        if bound is not None:
            excess = excess + np.maximum(np.nan_to_num(value, nan=np.inf) / bound - 1.0, 0.0)
    return excess


@dataclass(frozen=True)
class Explored:
    """One candidate the search evaluated: its values and training-seed figures."""

    values: dict[str, float]
    accuracy: float
    accel_rms_ratio: float
    jerk_rms_ratio: float


def accuracy_values(means: Mapping[str, Any], baseline: Mapping[str, float]) -> np.ndarray:
    """Return the mean of MSE_x, MSE_y, MSE_theta, each over the baseline's (1.0: as good)."""
    total: Any = sum(np.asarray(means[k]) / baseline[k] for k in MSE_KEYS)
    return np.asarray(total, dtype=float) / len(MSE_KEYS)


def pareto_front(explored: Sequence[Explored], size: int) -> list[Explored]:
    """
    Return up to ``size`` non-dominated candidates of accuracy against RMS acceleration.

    Lower is better in both; ties in acceleration keep the more accurate.  Sorted by
    acceleration ratio; when the front is longer than ``size`` an even spread is kept.
    """
    finite = [e for e in explored if math.isfinite(e.accuracy)
              and math.isfinite(e.accel_rms_ratio)]
    finite.sort(key=lambda e: (e.accel_rms_ratio, e.accuracy))
    front: list[Explored] = []
    for e in finite:
        if not front or e.accuracy < front[-1].accuracy:
            front.append(e)
    if len(front) <= size:
        return front
    picks = np.unique(np.round(np.linspace(0, len(front) - 1, size)).astype(int))
    return [front[i] for i in picks]


@dataclass(frozen=True)
class TuneProblem:
    """What the tuner searches and what it holds fixed (see the module docstring)."""

    controller_values: Mapping[str, Any]
    controller_type: str
    reference: ReferenceSeries
    platform_values: Mapping[str, Any]
    dt_s: float
    train_seeds: tuple[int, ...]
    test_seeds: tuple[int, ...]
    names: tuple[str, ...]
    objective: str = 'mse'
    comfort_weight: float = 1.0
    source: str = ''
    paper: Mapping[str, float] = field(default_factory=dict)
    bounds: ComfortBounds = field(default_factory=ComfortBounds)

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise TuningError(f'unknown objective {self.objective!r}; choose from '
                              f'{", ".join(OBJECTIVES)}')
        if not self.train_seeds or not self.test_seeds:
            raise TuningError('the tuner needs at least one training and one held-out seed')
        if set(self.train_seeds) & set(self.test_seeds):
            raise TuningError('training and held-out seeds overlap')

    def plant(self, seeds: Sequence[int]) -> BatchPlant:
        """Return the platform (paper or physical model) with the draws of ``seeds``."""
        return plant_from_params(self.platform_values, seeds, len(self.reference), self.dt_s)

    def start_values(self) -> dict[str, float]:
        """Return the start values of the searched parameters."""
        return {name: float(self.controller_values[name]) for name in self.names}


@dataclass
class TuneResult:
    """Start and tuned values, and their seed-mean metrics on training and held-out seeds."""

    start: dict[str, float]
    tuned: dict[str, float]
    metrics: dict[str, dict[str, dict[str, float]]]
    objective: dict[str, dict[str, float]]
    evaluations: int
    generations: int
    problem: TuneProblem
    explored: list[Explored] = field(default_factory=list)

    def comfort(self, which: str = 'tuned', seeds: str = 'held_out') -> dict[str, float]:
        """Return the comfort ratios of ``which`` (start/tuned) against the start values."""
        base = self.metrics['start'][seeds]
        return {k: float(v) for k, v in
                comfort_ratios(self.metrics[which][seeds], base).items()}

    def violation(self, seeds: str = 'held_out') -> float:
        """Return how far the tuned values exceed the comfort bounds on ``seeds`` (0: met)."""
        return float(bound_violation(self.metrics['tuned'][seeds], self.metrics['start'][seeds],
                                     self.problem.bounds))

    def tuned_controller_values(self) -> dict[str, Any]:
        """Return the full resolved ``controller`` map with the tuned values."""
        values = dict(self.problem.controller_values)
        values.update(self.tuned)
        values['controller_type'] = self.problem.controller_type
        return values


def _seed_means(metrics: Any) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in metrics.mean().items()}


def objective_values(means: Mapping[str, np.ndarray], baseline: Mapping[str, float],
                     objective: str, comfort_weight: float,
                     bounds: ComfortBounds | None = None) -> np.ndarray:
    """Return the objective of each candidate from its seed-mean metrics (module docstring)."""
    mse: Any = sum(means[k] / baseline[k] for k in MSE_KEYS)
    if objective == 'mse':
        total = mse
    else:
        comfort = sum(means[k] / max(baseline[k], 1e-12) for k in COMFORT_KEYS) / \
            len(COMFORT_KEYS)
        total = mse / len(MSE_KEYS) + comfort_weight * comfort
    total = np.asarray(total, dtype=float)
    if bounds is not None and bounds.active():
        excess = bound_violation(means, baseline, bounds)
        total = np.where(excess > 0.0, INFEASIBLE * (1.0 + excess), total)
    return np.where(np.isfinite(total), total, DIVERGED)


def evaluate(problem: TuneProblem, candidates: Mapping[str, np.ndarray],
             seeds: Sequence[int], plant: BatchPlant | None = None) -> dict[str, np.ndarray]:
    """Return the seed-mean metrics of each candidate over ``seeds``."""
    plant = plant or problem.plant(seeds)
    with np.errstate(all='ignore'):
        result = simulate_batch(problem.controller_values, problem.controller_type,
                                problem.reference, plant, problem.dt_s, candidates)
    return _seed_means(result.metrics)


def check_limits(problem: TuneProblem, values: Mapping[str, float]) -> None:
    """Raise :class:`TuningError` if ``values`` fail the controller's parameter checks."""
    merged = dict(problem.controller_values)
    merged.update(values)
    merged['controller_type'] = problem.controller_type
    try:
        CONTROLLER.resolve(merged)
    except ConfigError as err:
        raise TuningError(f'refusing tuned values: {err}') from err


def tune(problem: TuneProblem, *, max_generations: int = 40, population: int = 8,
         rng_seed: int = 0, progress: Callable[[int, int], None] | None = None
         ) -> TuneResult:
    """
    Search the problem's parameters and validate the result on the held-out seeds.

    ``population`` is scipy's ``popsize`` (candidates per generation = population x number of
    parameters).  Deterministic for a given ``rng_seed``.
    """
    from scipy.optimize import differential_evolution

    start = problem.start_values()
    check_limits(problem, start)
    train_plant = problem.plant(problem.train_seeds)
    base_train = {k: float(v[0]) for k, v in evaluate(
        problem, {n: np.array([v]) for n, v in start.items()}, problem.train_seeds,
        train_plant).items()}
    if not all(math.isfinite(base_train[k]) and base_train[k] > 0 for k in MSE_KEYS):
        raise TuningError('the start values do not give finite, non-zero MSEs on this '
                          'problem; nothing to normalise the objective by')
    bounds = [search_bounds(n, problem.controller_values) for n in problem.names]
    log_bounds = [(math.log10(lo), math.log10(hi)) for lo, hi in bounds]
    counter = {'evaluations': 0, 'generations': 0}
    explored: list[Explored] = []
    search_bounds_tight = problem.bounds.scaled(BOUND_MARGIN)

    def cost(x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=float).T).T  # shape (params, candidates)
        candidates = {n: 10.0 ** x[i] for i, n in enumerate(problem.names)}
        means = evaluate(problem, candidates, problem.train_seeds, train_plant)
        counter['evaluations'] += x.shape[1]
        accuracy = accuracy_values(means, base_train)
        ratios = comfort_ratios(means, base_train)
        for j in range(x.shape[1]):
            explored.append(Explored({n: float(c[j]) for n, c in candidates.items()},
                                     float(accuracy[j]), float(ratios['accel_rms_ratio'][j]),
                                     float(ratios['jerk_rms_ratio'][j])))
        return objective_values(means, base_train, problem.objective, problem.comfort_weight,
                                search_bounds_tight)

    def on_generation(*_: Any, **__: Any) -> bool:
        counter['generations'] += 1
        if progress is not None:
            progress(counter['generations'], max_generations)
        return False

    x0 = [min(max(math.log10(max(start[n], 1e-12)), lo), hi)
          for n, (lo, hi) in zip(problem.names, log_bounds)]
    found = differential_evolution(cost, log_bounds, maxiter=max_generations,
                                   popsize=population, seed=rng_seed, polish=False,
                                   vectorized=True, updating='deferred', tol=1e-4,
                                   x0=x0, callback=on_generation)
    tuned = {n: round_significant(10.0 ** v) for n, v in zip(problem.names, found.x)}
    for n, (lo, hi) in zip(problem.names, bounds):
        tuned[n] = min(max(tuned[n], lo), hi)
    check_limits(problem, tuned)

    test_plant = problem.plant(problem.test_seeds)
    both = {n: np.array([start[n], tuned[n]]) for n in problem.names}
    train = evaluate(problem, both, problem.train_seeds, train_plant)
    test = evaluate(problem, both, problem.test_seeds, test_plant)
    metrics = {
        'start': {'train': {k: float(v[0]) for k, v in train.items()},
                  'held_out': {k: float(v[0]) for k, v in test.items()}},
        'tuned': {'train': {k: float(v[1]) for k, v in train.items()},
                  'held_out': {k: float(v[1]) for k, v in test.items()}},
    }
    j_train = objective_values(train, base_train, problem.objective, problem.comfort_weight,
                               problem.bounds)
    j_test = objective_values(test, base_train, problem.objective, problem.comfort_weight,
                              problem.bounds)
    objective = {'start': {'train': float(j_train[0]), 'held_out': float(j_test[0])},
                 'tuned': {'train': float(j_train[1]), 'held_out': float(j_test[1])}}
    return TuneResult(start, tuned, metrics, objective, counter['evaluations'],
                      counter['generations'], problem, explored)


def held_out_front(result: TuneResult, size: int) -> list[tuple[Explored, dict[str, float]]]:
    """
    Return the Pareto front of the search (:func:`pareto_front`) on the held-out seeds.

    Each point is rounded as a params file would hold it and evaluated on the held-out seeds:
    (point, seed means with ``accel_rms_ratio`` / ``jerk_rms_ratio`` against the start values
    there).
    """
    p = result.problem
    front = pareto_front(result.explored, size)
    if not front:
        return []
    names = p.names
    rounded = [{n: round_significant(e.values[n]) for n in names} for e in front]
    candidates = {n: np.array([r[n] for r in rounded]) for n in names}
    means = evaluate(p, candidates, p.test_seeds)
    ratios = comfort_ratios(means, result.metrics['start']['held_out'])
    out = []
    for j, e in enumerate(front):
        figures = {k: float(v[j]) for k, v in means.items()}
        figures.update({k: float(ratios[k][j]) for k in ('accel_rms_ratio', 'jerk_rms_ratio')})
        out.append((Explored(rounded[j], e.accuracy, e.accel_rms_ratio, e.jerk_rms_ratio),
                    figures))
    return out


def format_front(points: Sequence[tuple[Explored, Mapping[str, float]]]) -> str:
    """Return the Pareto front as a table: comfort ratios, held-out MSEs, the values."""
    if not points:
        return 'Pareto front: no finite candidate'
    names = list(points[0][0].values)
    head = (f'{"accel RMS x":>12}{"jerk RMS x":>12}{"mse_x":>11}{"mse_y":>11}{"mse_theta":>11}'
            + ''.join(f'{n:>22}' for n in names))
    lines = ['Pareto front of the search (accuracy against RMS acceleration; ratios against '
             'the start values, figures on the held-out seeds):', head, '-' * len(head)]
    for point, fig in points:
        lines.append(f'{fig["accel_rms_ratio"]:>12.2f}{fig["jerk_rms_ratio"]:>12.2f}'
                     f'{fig["mse_x"]:>11.3e}{fig["mse_y"]:>11.3e}{fig["mse_theta"]:>11.3e}'
                     + ''.join(f'{point.values[n]:>22.4g}' for n in names))
    return '\n'.join(lines)


def seed_spread(problem: TuneProblem, values: Mapping[str, float], seeds: Sequence[int]
                ) -> dict[str, float]:
    """Return the standard deviation over ``seeds`` of each MSE of one parameter set."""
    plant = problem.plant(seeds)
    with np.errstate(all='ignore'):
        result = simulate_batch(problem.controller_values, problem.controller_type,
                                problem.reference, plant, problem.dt_s,
                                {n: np.array([v]) for n, v in values.items()})
    return {k: float(result.metrics[k][0].std()) for k in MSE_KEYS}


def format_table(result: TuneResult) -> str:
    """Return the before/after table: parameters, then metrics on training/held-out seeds."""
    p = result.problem
    lines = [f'{"parameter":<24}{"start":>12}{"tuned":>12}']
    for name in p.names:
        lines.append(f'{name:<24}{result.start[name]:>12.4g}{result.tuned[name]:>12.4g}')
    lines.append('')
    head = (f'{"metric":<18}{"paper":>11}{"start train":>13}{"start held":>12}'
            f'{"tuned train":>13}{"tuned held":>12}')
    lines += [head, '-' * len(head)]
    m = result.metrics
    for key in MSE_KEYS + ('max_lateral_error',) + COMFORT_KEYS:
        paper = p.paper.get(key)
        paper_text = f'{paper:>11.3e}' if paper is not None else f'{"":>11}'
        lines.append(f'{key:<18}{paper_text}{m["start"]["train"][key]:>13.3e}'
                     f'{m["start"]["held_out"][key]:>12.3e}{m["tuned"]["train"][key]:>13.3e}'
                     f'{m["tuned"]["held_out"][key]:>12.3e}')
    for which in ('start', 'tuned'):
        c = result.comfort(which)
        lines.append(f'{which + " comfort":<18}{"":>11}accel RMS x{c["rms_accel_v_ratio"]:.2f} '
                     f'(v) x{c["rms_accel_omega_ratio"]:.2f} (omega), jerk RMS '
                     f'x{c["rms_jerk_v_ratio"]:.2f} (v) x{c["rms_jerk_omega_ratio"]:.2f} '
                     '(omega) of the start values, held out')
    lines.append(f'{"comfort bounds":<18}{"":>11}{p.bounds.describe()}')
    o = result.objective
    lines.append(f'{"objective (" + p.objective + ")":<18}{"":>11}{o["start"]["train"]:>13.4f}'
                 f'{o["start"]["held_out"]:>12.4f}{o["tuned"]["train"]:>13.4f}'
                 f'{o["tuned"]["held_out"]:>12.4f}')
    return '\n'.join(lines)


def params_header(result: TuneResult, reproduce: str) -> str:
    """Return the comment header of a tuned params file: how it was made, what to expect."""
    p = result.problem
    held = result.metrics['tuned']['held_out']
    spread = seed_spread(p, result.tuned, p.test_seeds)
    seeds = p.test_seeds
    lines = [
        f'Tuned by wheelchair-tune on {p.source}: {p.controller_type.upper()}, objective '
        f'{p.objective}, {len(p.train_seeds)} training seeds.',
        f'Expected on the held-out seeds {seeds[0]}..{seeds[-1]} (mean +/- std over seeds):',
    ]
    for key in MSE_KEYS:
        lines.append(f'  {key} = {held[key]:.12e}  +/- {spread[key]:.2e}')
    for key in ('max_lateral_error',) + COMFORT_KEYS:
        lines.append(f'  {key} = {held[key]:.6e}')
    comfort = result.comfort()
    lines.append(f'  accel RMS {comfort["accel_rms_ratio"]:.2f}x and jerk RMS '
                 f'{comfort["jerk_rms_ratio"]:.2f}x the start values\' (larger axis); comfort '
                 f'bounds: {p.bounds.describe()}')
    if p.paper:
        lines.append('Paper: ' + ', '.join(f'{k} {v:.3g}' for k, v in p.paper.items()))
    lines.append(f'Reproduce: {reproduce}')
    lines.append('')
    return '\n'.join(lines)


#: Start values a tuned file carries beside the tuned ones: what the tuning assumed of the chair.
CARRIED = ('bias.v_b_mps', 'bias.omega_b_radps')


def tuned_params(result: TuneResult) -> dict[str, dict[str, Any]]:
    """
    Return ``{'controller': {...}}``: the controller type, the tuned values and :data:`CARRIED`.

    The bias values are those of the start params (e.g. an identified file), so that the
    tuned file runs as it was tuned without the files it was tuned from.
    """
    values: dict[str, Any] = {'controller_type': result.problem.controller_type}
    values.update({k: result.problem.controller_values[k] for k in CARRIED})
    values.update(result.tuned)
    return {CONTROLLER.node_name: values}

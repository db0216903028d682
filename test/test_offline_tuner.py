"""The tuner: stability limits, held-out validation, and numbers the core loop reproduces."""

from __future__ import annotations

import numpy as np
import pytest

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.param_specs import CONTROLLER, MAX_A_KY_DT, MAX_KX_DT, SIM_PLATFORM
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import tuner
from wheelchair_control.offline.batch_sim import ReferenceSeries
from wheelchair_control.offline.errors import TuningError
from wheelchair_control.offline.physical_batch import PhysicalPlantBatch


def _problem(controller_type='itc', objective='mse', dt=0.1, names=None, extra=None,
             train=6, test=6):
    params = resolve_scenario(get_scenario('paper-table1'), dt_s=dt, extra=extra)
    reference = ReferenceSeries.from_trajectory(make_trajectory(params['trajectory_publisher']),
                                                dt)
    return params, tuner.TuneProblem(
        params['controller'], controller_type, reference, params['sim_platform'], dt,
        tuple(range(tuner.TRAIN_SEED_BASE, tuner.TRAIN_SEED_BASE + train)),
        tuple(range(test)), names or tuner.default_names(controller_type,
                                                         params['controller']),
        objective=objective, source='test')


@pytest.mark.parametrize('dt', [0.1, 0.05])
def test_search_bounds_stay_inside_the_sampled_loop_limits(dt):
    params, _ = _problem(dt=dt)
    values = params['controller']
    a = values['geometry.a_m']
    for name in ('itc.k_x', 'ktc.k_x'):
        lo, hi = tuner.search_bounds(name, values)
        assert 0.0 < lo < hi and hi * dt < MAX_KX_DT
        assert hi * dt == pytest.approx(MAX_KX_DT, rel=2e-3)
    lo, hi = tuner.search_bounds('itc.k_y', values)
    assert a * hi * dt < MAX_A_KY_DT
    assert a * hi * dt == pytest.approx(MAX_A_KY_DT, rel=2e-3)
    with pytest.raises(TuningError, match='cannot be tuned'):
        tuner.search_bounds('geometry.a_m', values)


def test_drive_model_and_lead_can_be_searched_inside_their_specs():
    values = CONTROLLER.defaults()
    by_name = CONTROLLER.by_name()
    for name in ('mrac.linear.drive_tau_s', 'mrac.angular.drive_tau_s',
                 'feedforward.linear.lead_s', 'feedforward.angular.lead_s'):
        lo, hi = tuner.search_bounds(name, values)
        # log10 space: above 0 (0 is the paper's law, the start value of the default files)
        assert 0.0 < lo < hi <= by_name[name].max_value
        assert name not in tuner.default_names('itc', values)


def test_gains_past_the_limits_are_refused():
    _, problem = _problem()
    with pytest.raises(TuningError, match='refusing tuned values.*k_x dt'):
        tuner.check_limits(problem, {'itc.k_x': 1.01 * MAX_KX_DT / 0.1})
    with pytest.raises(TuningError, match='refusing tuned values.*a k_y dt'):
        tuner.check_limits(problem, {'itc.k_y': 1.01 * MAX_A_KY_DT / (0.25 * 0.1)})


def test_problem_is_checked():
    params, problem = _problem()
    with pytest.raises(TuningError, match='overlap'):
        tuner.TuneProblem(**{**problem.__dict__, 'test_seeds': problem.train_seeds[:1]})
    with pytest.raises(TuningError, match='unknown objective'):
        tuner.TuneProblem(**{**problem.__dict__, 'objective': 'speed'})
    # the physical model runs on its own vectorised plant
    physical = SIM_PLATFORM.resolve(dict(problem.platform_values, model='physical'))
    plant = tuner.TuneProblem(**{**problem.__dict__, 'platform_values': physical}).plant((1, 2))
    assert isinstance(plant, PhysicalPlantBatch) and plant.seeds == (1, 2)


def test_tuned_itc_beats_the_start_on_held_out_seeds_and_the_core_loop_agrees():
    params, problem = _problem(names=('itc.k_x', 'itc.k_y'))
    result = tuner.tune(problem, max_generations=8, population=6)
    assert result.objective['tuned']['held_out'] < result.objective['start']['held_out']
    held = result.metrics['tuned']['held_out']
    tuned = resolve_scenario(get_scenario('paper-table1'),
                             extra={'controller': result.tuned})
    runs = [run_once(tuned, 'itc', seed).metrics for seed in problem.test_seeds]
    for key in tuner.MSE_KEYS:
        np.testing.assert_allclose(held[key], np.mean([getattr(m, key) for m in runs]),
                                   rtol=1e-9)
    for name, value in result.tuned.items():
        assert value == tuner.round_significant(value)
        lo, hi = tuner.search_bounds(name, params['controller'])
        assert lo <= value <= hi
    assert result.generations <= 8 and result.evaluations > 0


def test_comfort_objective_trades_error_for_smoother_commands():
    _, mse_problem = _problem(names=('itc.k_x', 'itc.k_y'))
    _, comfort_problem = _problem(names=('itc.k_x', 'itc.k_y'), objective='comfort')
    sharp = tuner.tune(mse_problem, max_generations=8, population=6)
    smooth = tuner.tune(comfort_problem, max_generations=8, population=6)
    a = sharp.metrics['tuned']['held_out']
    b = smooth.metrics['tuned']['held_out']
    assert b['rms_jerk_v'] < a['rms_jerk_v']
    assert b['rms_accel_v'] < a['rms_accel_v']
    assert a['mse_x'] + a['mse_y'] < b['mse_x'] + b['mse_y']


def test_ktc_tuning_runs_and_improves():
    _, problem = _problem('ktc', names=('ktc.k_x', 'ktc.k_y', 'ktc.k_theta'))
    result = tuner.tune(problem, max_generations=6, population=5)
    assert result.objective['tuned']['held_out'] < result.objective['start']['held_out']
    # the tuned values, and the start's bias values the tuning assumed
    assert set(tuner.tuned_params(result)['controller']) == {
        'controller_type', 'ktc.k_x', 'ktc.k_y', 'ktc.k_theta', *tuner.CARRIED}


def test_round_significant():
    assert tuner.round_significant(8.78612) == 8.786
    assert tuner.round_significant(0.0328812) == 0.03288
    assert tuner.round_significant(0.0) == 0.0


def _explored(accuracy, accel):
    return tuner.Explored({'itc.k_x': accel}, accuracy, accel, accel)


def test_pareto_front_keeps_only_non_dominated_points():
    points = [_explored(a, r) for a, r in
              [(1.0, 1.0), (0.5, 2.0), (0.6, 2.5), (0.4, 3.0), (0.45, 3.5), (float('nan'), 0.1)]]
    front = tuner.pareto_front(points, 10)
    assert [(p.accuracy, p.accel_rms_ratio) for p in front] == [(1.0, 1.0), (0.5, 2.0),
                                                                (0.4, 3.0)]
    assert len(tuner.pareto_front(points, 2)) == 2


def test_a_candidate_over_a_comfort_bound_ranks_below_every_one_within():
    base = dict.fromkeys(tuner.MSE_KEYS + tuner.COMFORT_KEYS, 1.0)
    means = {k: np.array([0.5, 3.0]) for k in tuner.MSE_KEYS}        # b is 6x less accurate
    means.update({k: np.array([2.9, 1.0]) for k in tuner.COMFORT_KEYS})  # a accelerates 2.9x
    free = tuner.objective_values(means, base, 'mse', 1.0)
    assert free[0] < free[1]
    bounded = tuner.objective_values(means, base, 'mse', 1.0,
                                     tuner.ComfortBounds(max_accel_rms_ratio=2.0))
    assert bounded[1] < bounded[0] and bounded[0] >= tuner.INFEASIBLE
    assert tuner.bound_violation(means, base, tuner.ComfortBounds(max_jerk_mps3=1.45))[0] \
        == pytest.approx(1.0)


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), float('inf')])
def test_comfort_bounds_must_be_positive(bad):
    with pytest.raises(TuningError, match='--max-accel-rms-ratio must be a positive number'):
        tuner.ComfortBounds(max_accel_rms_ratio=bad)
    with pytest.raises(TuningError, match='--max-jerk must be a positive number'):
        tuner.ComfortBounds(max_jerk_mps3=bad)


def test_the_search_meets_its_accel_bound_on_held_out_seeds():
    _, problem = _problem(names=('itc.k_x', 'itc.k_y'))
    free = tuner.tune(problem, max_generations=8)
    assert free.comfort()['accel_rms_ratio'] > 2.0   # unbounded, the gains raise it
    bounded = tuner.tune(tuner.TuneProblem(**{
        **problem.__dict__, 'bounds': tuner.ComfortBounds(max_accel_rms_ratio=2.0)}),
        max_generations=8)
    assert bounded.comfort()['accel_rms_ratio'] <= 2.0
    assert bounded.violation() == 0.0
    assert bounded.metrics['tuned']['held_out']['mse_x'] \
        > free.metrics['tuned']['held_out']['mse_x']
    front = tuner.held_out_front(bounded, 5)
    assert 1 <= len(front) <= 5
    for point, figures in front:
        assert set(point.values) == {'itc.k_x', 'itc.k_y'}
        assert np.isfinite(figures['mse_x']) and np.isfinite(figures['accel_rms_ratio'])

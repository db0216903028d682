"""The vectorised batch simulator against the scalar core loop, candidate by candidate."""

from __future__ import annotations

import numpy as np
import pytest

from wheelchair_control.core.bias import BiasProcess
from wheelchair_control.core.config import bias_config, make_trajectory
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline.batch_sim import (candidate_values, plant_from_params,
                                                  PlantBatch, ReferenceSeries,
                                                  reversing_flags, simulate_batch)

SEEDS = (0, 7)

CASES = {
    'paper-itc': ('paper-table1', 'itc', {}),
    'paper-ktc': ('paper-table1', 'ktc', {}),
    'robust-estimator-limits': ('paper-table1', 'itc', {
        'controller': {'mrac.mode': 'robust', 'mrac.leakage': 0.2,
                       'bias_estimator.enabled': True, 'itc.k_x': 4.0,
                       'limits.linear.max_acceleration': 0.6,
                       'limits.angular.max_acceleration': 0.8}}),
    'unknown-gains-ou-bias': ('paper-table1', 'itc', {
        'sim_platform': {'paper.k_v': 1.3, 'paper.k_w': 0.7, 'bias.kind': 'ou'}}),
    'held-bias-ktc': ('paper-table1', 'ktc', {'sim_platform': {'bias.kind': 'held'}}),
    'reversing-paper-model': ('reversing', 'itc', {
        'sim_platform': {'model': 'paper', 'bias.kind': 'constant'}}),
    # issue 18: the drive-lag model in the MRAC's feedback and the feed-forward lead
    'drive-model-lead': ('paper-table1', 'itc', {
        'controller': {'mrac.mode': 'robust', 'mrac.linear.drive_tau_s': 0.15,
                       'mrac.angular.drive_tau_s': 0.3, 'feedforward.linear.lead_s': 0.2,
                       'feedforward.angular.lead_s': 0.1}}),
    # a reference turning on the spot (the calibration manoeuvre's turns): C to the reference's C
    'turn-on-the-spot': ('paper-table1', 'itc', {
        'trajectory_publisher': {'trajectory.type': 'calibration_floor'}}),
    'drive-model-lead-ktc': ('paper-table1', 'ktc', {
        'controller': {'mrac.linear.drive_tau_s': 0.2, 'feedforward.angular.lead_s': 0.3}}),
}


def _setup(scenario: str, extra):
    params = resolve_scenario(get_scenario(scenario), extra=extra)
    dt = params['controller']['control_period_s']
    reference = ReferenceSeries.from_trajectory(make_trajectory(params['trajectory_publisher']),
                                                dt)
    plant = PlantBatch.from_params(params['sim_platform'], SEEDS, len(reference), dt)
    return params, dt, reference, plant


@pytest.mark.parametrize('case', sorted(CASES))
def test_batch_matches_run_once_for_each_seed(case):
    scenario, controller_type, extra = CASES[case]
    params, dt, reference, plant = _setup(scenario, extra)
    other = {'itc.k_x': 2.5, 'ktc.k_x': 2.5}
    key = f'{controller_type}.k_x'
    candidates = {key: np.array([params['controller'][key], other[key]])}
    result = simulate_batch(params['controller'], controller_type, reference, plant, dt,
                            candidates, record=True)
    for j, seed in enumerate(SEEDS):
        core = run_once(params, controller_type, seed)
        m = core.metrics
        got = result.metrics
        expected = {'mse_x': m.mse_x, 'mse_y': m.mse_y, 'mse_theta': m.mse_theta,
                    'max_lateral_error': m.max_lateral_error,
                    'rms_accel_v': m.rms_accel[0], 'rms_accel_omega': m.rms_accel[1],
                    'rms_jerk_v': m.rms_jerk[0], 'rms_jerk_omega': m.rms_jerk[1]}
        for name, value in expected.items():
            np.testing.assert_allclose(got[name][0, j], value, rtol=1e-9, atol=1e-12,
                                       err_msg=name)
        np.testing.assert_equal(got['time_to_converge_s'][0, j], m.time_to_converge_s)
        for name in ('x_g', 'y_g', 'v_dot', 'omega_dot', 'theta_v1', 'theta_w2'):
            np.testing.assert_allclose(result.history[name][:, 0, j], core.column(name),
                                       rtol=1e-9, atol=1e-12, err_msg=name)
    # the second candidate is a different controller
    assert not np.allclose(result.metrics['mse_x'][1], result.metrics['mse_x'][0])


def test_second_candidate_matches_run_once_with_its_params():
    params, dt, reference, plant = _setup('paper-table1', {})
    gains = np.array([0.5, 3.0, 9.0])
    result = simulate_batch(params['controller'], 'itc', reference, plant, dt,
                            {'itc.k_y': gains, 'mrac.angular.gamma': gains / 3.0})
    for i, k_y in enumerate(gains):
        tuned = resolve_scenario(get_scenario('paper-table1'), extra={'controller': {
            'itc.k_y': float(k_y), 'mrac.angular.gamma': float(k_y / 3.0)}})
        for j, seed in enumerate(SEEDS):
            m = run_once(tuned, 'itc', seed).metrics
            np.testing.assert_allclose(result.metrics['mse_y'][i, j], m.mse_y, rtol=1e-9)


def test_drive_model_and_lead_candidates_match_run_once_with_their_params():
    # the tuner may search them (README, "Calibrating a new chair"); 0 in a lane is the paper's
    # the chair files on the arc (on the figure-eight a lane without the drive model rings, and
    # rounding of 1e-13 grows to a few 1e-9 there)
    params = resolve_scenario(get_scenario('arc'))
    dt = params['controller']['control_period_s']
    reference = ReferenceSeries.from_trajectory(make_trajectory(params['trajectory_publisher']),
                                                dt)
    plant = plant_from_params(params['sim_platform'], SEEDS, len(reference), dt)
    taus = np.array([0.0, 0.15, 0.6])
    leads = np.array([0.2, 0.0, 0.35])
    result = simulate_batch(params['controller'], 'itc', reference, plant, dt,
                            {'mrac.angular.drive_tau_s': taus,
                             'mrac.linear.drive_tau_s': taus[::-1],
                             'feedforward.linear.lead_s': leads,
                             'feedforward.angular.lead_s': leads[::-1]})
    for i in range(len(taus)):
        values = {'mrac.angular.drive_tau_s': float(taus[i]),
                  'mrac.linear.drive_tau_s': float(taus[::-1][i]),
                  'feedforward.linear.lead_s': float(leads[i]),
                  'feedforward.angular.lead_s': float(leads[::-1][i])}
        tuned = resolve_scenario(get_scenario('arc'), extra={'controller': values})
        for j, seed in enumerate(SEEDS):
            m = run_once(tuned, 'itc', seed).metrics
            np.testing.assert_allclose(result.metrics['mse_y'][i, j], m.mse_y, rtol=1e-9)
            np.testing.assert_allclose(result.metrics['max_lateral_error'][i, j],
                                       m.max_lateral_error, rtol=1e-9)
    assert len(np.unique(np.round(result.metrics['mse_y'][:, 0], 12))) == len(taus)


def test_bias_draws_are_the_core_process_draws():
    params, dt, reference, plant = _setup('paper-table1', {})
    process = BiasProcess(bias_config(params['sim_platform']), SEEDS[1])
    draws = np.array([process.sample(dt) for _ in range(len(reference))])
    np.testing.assert_array_equal(plant.bias[1], draws)
    # white: mean + std z with z the (4096, 2) chunks of default_rng(seed)
    z = np.random.default_rng(SEEDS[1]).standard_normal((4096, 2))[:len(reference)]
    np.testing.assert_allclose(draws, [0.0, 0.1] + 0.1 * z, rtol=0, atol=1e-15)


def test_reversing_flags_follow_the_hysteresis():
    v = np.array([0.3, 0.0, -0.01, -0.03, -0.3, 0.01, 0.03, 0.3])
    assert reversing_flags(v, 0.02).tolist() == [False, False, False, True, True, True, False,
                                                 False]


def test_candidate_values_are_checked():
    params = resolve_scenario(get_scenario('paper-table1'))
    with pytest.raises(ValueError, match='cannot vary'):
        candidate_values(params['controller'], {'geometry.a_m': np.array([0.2])})
    with pytest.raises(ValueError, match='different lengths'):
        candidate_values(params['controller'], {'itc.k_x': np.ones(2), 'itc.k_y': np.ones(3)})
    values, count = candidate_values(params['controller'], {'itc.k_x': np.ones(4)})
    assert count == 4 and values['itc.k_y'].shape == (4, 1)


def test_physical_model_is_refused():
    params = resolve_scenario(get_scenario('line'))
    with pytest.raises(ValueError, match='paper model only'):
        PlantBatch.from_params(params['sim_platform'], (0,), 10, 0.1)

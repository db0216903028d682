"""The adaptive dynamic controller: one step by hand, convergence of theta, robust mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wheelchair_control.core.mrac import AdaptationMode, MracAxis, MracAxisConfig
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario

WIDE = 1e9


def test_first_step_feeds_the_start_step_forward():
    axis = MracAxis(MracAxisConfig(lam=1.0, gamma=1.0, theta_init=(1.0, 0.0)))
    u = axis.step(0.1, 0.4, 0.0, -WIDE, WIDE)
    # target_dot = (0.4 - 0) / 0.1 = 4; u = 1 * 4 + 0 * (0.4 - 0)
    assert u == pytest.approx(4.0)
    # e = v_m - v_M = 0 before the step, so theta does not move; the model follows eq. (14)
    assert (axis.theta1, axis.theta2) == (1.0, 0.0)
    assert axis.model == pytest.approx((4.0 + 1.0 * 0.4) * 0.1)


def test_second_step_by_hand():
    axis = MracAxis(MracAxisConfig(lam=2.0, gamma=0.5, theta_init=(1.0, 1.0)))
    axis.step(0.1, 0.4, 0.0, -WIDE, WIDE)
    model = axis.model                       # (4 + 2 * 0.4) * 0.1 = 0.48
    u = axis.step(0.1, 0.5, 0.3, -WIDE, WIDE)
    target_dot = (0.5 - 0.4) / 0.1
    e = 0.3 - model
    assert u == pytest.approx(1.0 * target_dot + 1.0 * (0.5 - 0.3))
    assert axis.theta1 == pytest.approx(1.0 - 0.5 * e * target_dot * 0.1)
    assert axis.theta2 == pytest.approx(1.0 - 0.5 * e * (0.5 - 0.3) * 0.1)
    assert axis.model == pytest.approx(model + (target_dot + 2.0 * (0.5 - model)) * 0.1)


def test_output_is_clamped_and_adaptation_pauses_while_saturated():
    axis = MracAxis(MracAxisConfig(theta_init=(1.0, 0.0)))
    u = axis.step(0.1, 0.4, 0.0, -1.0, 1.0)
    assert u == 1.0
    axis.model = 0.1                         # force an error
    axis.step(0.1, 1.4, 0.0, -1.0, 1.0)     # saturates again: theta must not move
    assert (axis.theta1, axis.theta2) == (1.0, 0.0)


def drive(axis, gain, seconds, dt=0.001, v0=0.0):
    """Run ``axis`` against the plant v' = gain * u on a persistently exciting target."""
    v = v0
    worst_early_error = 0.0
    worst_late_error = 0.0
    steps = int(seconds / dt)
    for k in range(steps):
        t = k * dt
        target = 0.3 * math.sin(0.7 * t) + 0.2 * math.sin(1.9 * t)
        u = axis.step(dt, target, v, -WIDE, WIDE)
        v += gain * u * dt
        if k < 0.1 * steps:
            worst_early_error = max(worst_early_error, abs(axis.error))
        if k > 0.9 * steps:
            worst_late_error = max(worst_late_error, abs(axis.error))
    return worst_early_error, worst_late_error


@pytest.mark.parametrize('gain', [0.7, 1.4])
@pytest.mark.parametrize('mode', [AdaptationMode.PAPER, AdaptationMode.ROBUST])
def test_theta_converges_to_one_over_k_and_the_model_is_tracked(gain, mode):
    """
    With a plant v' = k u, theta1 -> 1/k and v tracks the reference model (e -> 0).

    theta2 is identifiable only if v_T - v is excited independently of v_T's derivative; on
    this ideal plant that excitation dies out with theta1's error, so theta2 is not asserted
    here (the next test shows that (1/k, lambda/k) is the matching equilibrium).
    """
    gamma = 5.0 if mode is AdaptationMode.PAPER else 40.0
    axis = MracAxis(MracAxisConfig(lam=2.0, gamma=gamma, theta_init=(1.0, 0.0), mode=mode,
                                   theta_min=(0.01, 0.0), theta_max=(10.0, 20.0)))
    early_error, late_error = drive(axis, gain, 400.0)
    assert axis.theta1 == pytest.approx(1.0 / gain, rel=0.03)
    # the model error dies out: under 1 % of the 0.5 m/s target amplitude, 10x below its start
    assert late_error < 0.01 * 0.5
    assert late_error < 0.1 * early_error


@pytest.mark.parametrize('gain', [0.7, 1.4])
def test_one_over_k_lambda_over_k_is_the_equilibrium_that_matches_the_model(gain):
    lam = 2.0
    axis = MracAxis(MracAxisConfig(lam=lam, gamma=5.0, theta_init=(1.0 / gain, lam / gain)))
    early_error, late_error = drive(axis, gain, 60.0)
    assert (axis.theta1, axis.theta2) == pytest.approx((1.0 / gain, lam / gain), rel=1e-3)
    assert max(early_error, late_error) < 1e-4   # the plant is the model: e stays ~0


def high_gain_params(mode):
    """paper-table1 with an actuator gain k != 1 (0.7 / 1.4) and high gains."""
    wide = {'limits.linear.max_acceleration': 20.0, 'limits.linear.max_deceleration': 20.0,
            'limits.angular.max_acceleration': 30.0, 'limits.linear.max_velocity': 2.0,
            'limits.angular.max_velocity': 5.0}
    extra = {'controller': dict(wide, **{'itc.k_x': 10.0, 'itc.k_y': 20.0,
                                         'mrac.linear.gamma': 10.0, 'mrac.angular.gamma': 10.0,
                                         'mrac.mode': mode}),
             'sim_platform': {'paper.k_v': 0.7, 'paper.k_w': 1.4}}
    return resolve_scenario(get_scenario('paper-table1'), extra=extra)


def test_robust_mrac_stays_bounded_where_the_papers_law_diverges():
    paper = [run_once(high_gain_params('paper'), 'itc', seed) for seed in range(5)]
    robust = [run_once(high_gain_params('robust'), 'itc', seed) for seed in range(5)]
    theta_cols = slice(20, 24)
    for p, r in zip(paper, robust):
        paper_theta = np.abs(p.series[:, theta_cols]).max()
        robust_theta = np.abs(r.series[:, theta_cols]).max()
        # the unnormalised law drifts to tens of times theta* (1/k, lambda/k <= 1.5) ...
        # (about 22 in this horizon since the targets never drive against the reference's
        # direction: issue 15; 50 and more before)
        assert paper_theta > 10.0 * 1.5
        # ... the normalised, projected one stays near it
        assert robust_theta < 5.0
        assert r.metrics.mse_x + r.metrics.mse_y < 0.5 * (p.metrics.mse_x + p.metrics.mse_y)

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


# -- the drive-lag model in the velocity feedback (issue 18; off with drive_tau_s = 0)

def _sequence(axis, steps=40, dt=0.1):
    """Step ``axis`` on a fixed target and measurement sequence; return the outputs."""
    out = []
    for k in range(steps):
        t = k * dt
        target = 0.4 * math.sin(0.9 * t) + 0.1 * k * dt
        measured = 0.35 * math.sin(0.9 * t - 0.3) + 0.09 * k * dt
        out.append(axis.step(dt, target, measured, -WIDE, WIDE))
    return out


@pytest.mark.parametrize('mode', [AdaptationMode.PAPER, AdaptationMode.ROBUST])
def test_zero_drive_tau_is_the_papers_feedback_on_the_measured_velocity(mode):
    config = MracAxisConfig(lam=2.0, gamma=0.5, theta_init=(1.0, 2.0), mode=mode,
                            drive_tau_s=0.0)
    axis = MracAxis(config)
    dt = 0.1
    prev_target = 0.0
    for k in range(30):
        target = 0.4 * math.sin(0.9 * k * dt)
        measured = 0.35 * math.sin(0.9 * k * dt - 0.3)
        theta1, theta2 = axis.theta1, axis.theta2
        u = axis.step(dt, target, measured, -WIDE, WIDE)
        # eq. (15): theta1 target' + theta2 (target - measured), the measured velocity only
        assert u == pytest.approx(theta1 * (target - prev_target) / dt
                                  + theta2 * (target - measured), rel=1e-12, abs=1e-15)
        prev_target = target
    # and the drive model's state is never used
    assert axis.setpoint == axis.lagged_setpoint == 0.0


def test_drive_model_changes_the_feedback_from_the_second_step():
    paper = _sequence(MracAxis(MracAxisConfig(theta_init=(1.0, 2.0))))
    model = _sequence(MracAxis(MracAxisConfig(theta_init=(1.0, 2.0), drive_tau_s=0.2)))
    # at reset the set-point and its lagged model agree (the chair at rest): the same first step
    assert model[0] == paper[0]
    assert not np.allclose(model[1:], paper[1:])


def test_drive_model_one_step_by_hand():
    tau, dt = 0.3, 0.1
    axis = MracAxis(MracAxisConfig(lam=1.0, gamma=0.0, theta_init=(1.0, 2.0),
                                   drive_tau_s=tau))
    axis.reset(0.2)
    assert axis.setpoint == axis.lagged_setpoint == 0.2
    u1 = axis.step(dt, 0.5, 0.2, -WIDE, WIDE)
    # s - l = 0 at reset: the paper's output, 1 * (0.5 - 0.2) / 0.1 + 2 * (0.5 - 0.2)
    assert u1 == pytest.approx(3.0 + 0.6)
    # the set-point integrates the command; the model is the exact response of
    # tau l' = s - l to the ramp s(t) = s0 + u1 t from l(0) = s0:
    # l(dt) = s(dt) - u1 tau (1 - exp(-dt / tau))
    s1 = 0.2 + u1 * dt
    l1 = s1 - u1 * tau * (1.0 - math.exp(-dt / tau))
    assert axis.setpoint == pytest.approx(s1, rel=1e-12)
    assert axis.lagged_setpoint == pytest.approx(l1, rel=1e-12)
    # the next feedback leaves out the lag the model predicts, s - l
    u2 = axis.step(dt, 0.5, 0.3, -WIDE, WIDE)
    assert u2 == pytest.approx(0.0 + 2.0 * (0.5 - (0.3 + s1 - l1)), rel=1e-12)


def test_drive_model_is_the_exact_first_order_response_over_many_steps():
    tau, dt = 0.25, 0.1
    axis = MracAxis(MracAxisConfig(gamma=0.0, theta_init=(0.0, 1.0), drive_tau_s=tau))
    s = l_fine = 0.0
    h = 1e-5
    for k in range(12):
        u = axis.step(dt, 0.3 * math.cos(k), 0.0, -WIDE, WIDE)
        for _ in range(int(round(dt / h))):  # tau l' = s - l, s' = u, by fine Euler steps
            s += u * h
            l_fine += (s - l_fine) / tau * h
        assert axis.setpoint == pytest.approx(s, abs=1e-9)
        assert axis.lagged_setpoint == pytest.approx(l_fine, abs=1e-4)


def _overshoot_on_a_lagging_drive(drive_tau_s, plant_tau_s=0.3, dt=0.1, seconds=6.0):
    """Peak and final velocity of a drive ``tau v' = s - v`` whose set-point s integrates u."""
    axis = MracAxis(MracAxisConfig(theta_init=(1.0, 3.0), mode=AdaptationMode.ROBUST,
                                   drive_tau_s=drive_tau_s))
    substeps = 100
    h = dt / substeps
    setpoint = v = peak = 0.0
    for _ in range(int(round(seconds / dt))):
        u = axis.step(dt, 0.5, v, -WIDE, WIDE)
        for _ in range(substeps):
            setpoint += u * h
            v += (setpoint - v) / plant_tau_s * h
        peak = max(peak, v)
    return peak - 0.5, v


def test_drive_model_removes_the_overshoot_on_a_first_order_lag():
    overshoot_paper, final_paper = _overshoot_on_a_lagging_drive(0.0)
    overshoot_model, final_model = _overshoot_on_a_lagging_drive(0.3)
    # the paper's feedback winds the lag into the set-point: 0.21 m/s past a 0.5 m/s step
    assert overshoot_paper > 0.15
    assert overshoot_model < 0.1 * overshoot_paper
    # both settle on the target
    assert final_paper == pytest.approx(0.5, abs=1e-3)
    assert final_model == pytest.approx(0.5, abs=1e-3)

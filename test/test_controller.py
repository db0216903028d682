"""The tracking controller: limits hold whatever comes in, braking, reversing closed loop."""

from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from wheelchair_control.core.controller import (braking_command, ControllerConfig,
                                                ControllerType, lead_shift, Limits, Measurement,
                                                TrackingController)
from wheelchair_control.core.kinematic import ItcGains
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.core.trajectories import Reference

LIMITS = Limits(max_velocity_mps=1.2, min_velocity_mps=-0.5, max_accel_mps2=1.0,
                max_decel_mps2=2.0, max_omega_radps=1.0, max_alpha_radps2=2.5)
big = st.floats(-1e3, 1e3)


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(list(ControllerType)), x=big, y=big, th=st.floats(-10, 10),
       v=st.floats(-3, 3), w=st.floats(-3, 3), rx=big, ry=big, rth=st.floats(-10, 10),
       rv=st.floats(-5, 5), rw=st.floats(-5, 5), dt=st.floats(0.005, 0.2))
def test_limits_hold_for_any_input(kind, x, y, th, v, w, rx, ry, rth, rv, rw, dt):
    ctrl = TrackingController(ControllerConfig(controller_type=kind, limits=LIMITS,
                                               itc_gains=ItcGains(5.0, 5.0)))
    for _ in range(3):
        cmd, diag = ctrl.step(dt, Measurement(x, y, th, v, w), Reference(0.0, rx, ry, rth, rv, rw))
        assert -LIMITS.max_decel_mps2 <= cmd.v_dot <= LIMITS.max_decel_mps2
        assert abs(cmd.omega_dot) <= LIMITS.max_alpha_radps2
        assert LIMITS.min_velocity_mps <= diag.v_target <= LIMITS.max_velocity_mps
        assert abs(diag.omega_target) <= LIMITS.max_omega_radps
        # speeding up is bounded by the acceleration limit, and never past the velocity limit
        if v >= 0.0:
            assert cmd.v_dot <= LIMITS.max_accel_mps2
        if v <= LIMITS.max_velocity_mps:
            assert v + cmd.v_dot * dt <= LIMITS.max_velocity_mps + 1e-9
        if v >= LIMITS.min_velocity_mps:
            assert v + cmd.v_dot * dt >= LIMITS.min_velocity_mps - 1e-9


def test_braking_reaches_standstill_without_overshoot():
    v, w = 0.8, -0.6
    dt = 0.05
    for _ in range(100):
        cmd = braking_command(dt, v, w, LIMITS)
        assert abs(cmd.v_dot) <= LIMITS.max_decel_mps2 and abs(cmd.omega_dot) <= 2.5
        new_v, new_w = v + cmd.v_dot * dt, w + cmd.omega_dot * dt
        assert new_v * v >= 0.0 and new_w * w >= 0.0      # never past zero
        v, w = new_v, new_w
    assert (v, w) == (0.0, 0.0)


def test_reset_restores_the_initial_state():
    ctrl = TrackingController(ControllerConfig())
    ref = Reference(0.0, 0.5, 0.1, 0.2, 0.4, 0.1)
    first = ctrl.step(0.1, Measurement(0, 0, 0, 0, 0), ref)
    for _ in range(20):
        ctrl.step(0.1, Measurement(0.1, 0, 0, 0.3, 0), ref)
    ctrl.reset()
    assert ctrl.step(0.1, Measurement(0, 0, 0, 0, 0), ref) == first


def reversing_run(hysteresis, reverse_m=1.5):
    extra = {'controller': {'reverse.hysteresis_mps': hysteresis},
             'trajectory_publisher': {'trajectory.reverse_m': reverse_m}}
    params = resolve_scenario(get_scenario('reversing'), extra=extra)
    return run_once(params, 'itc', 0)


def test_reversing_reference_is_tracked_without_turning_round():
    result = reversing_run(0.02)
    heading = result.column('theta')
    assert np.max(np.abs(heading)) < 0.15
    reverse_part = result.column('ref_v') < -0.2
    assert reverse_part.sum() > 20
    assert result.metrics.max_lateral_error < 0.1
    assert math.hypot(*result.metrics.final_pose_error[:2]) < 0.1


def test_the_papers_law_turns_round_when_reversing():
    # a hysteresis larger than any speed keeps the paper's forward law on the reverse leg; its
    # heading runs away at +|v_R|/a whatever the gains (control-notes), on the chair file's
    # gains 0.93 rad after 1.5 m back and still turning: a 2 m leg shows it turned round
    result = reversing_run(0.5, reverse_m=2.0)
    assert np.max(np.abs(result.column('theta'))) > 1.5
    assert np.max(np.abs(reversing_run(0.02, reverse_m=2.0).column('theta'))) < 0.15


# -- the feed-forward lead on the reference accelerations (issue 18; off with lead 0)

WIDE_LIMITS = Limits(max_velocity_mps=3.0, min_velocity_mps=-3.0, max_accel_mps2=20.0,
                     max_decel_mps2=20.0, max_omega_radps=3.0, max_alpha_radps2=30.0)


def _targets(kind, lead_v, lead_w, v_dot, omega_dot, steps=4):
    """Run a few steps on one reference with these accelerations; return (command, diag)s."""
    ctrl = TrackingController(ControllerConfig(controller_type=kind, limits=WIDE_LIMITS,
                                               lead_v_s=lead_v, lead_omega_s=lead_w))
    out = []
    for k in range(steps):
        meas = Measurement(0.05 * k, 0.02, 0.05, 0.3 + 0.02 * k, 0.1)
        ref = Reference(0.1 * k, 0.35 + 0.04 * k, 0.05, 0.1, 0.4, 0.2, v_dot, omega_dot)
        out.append(ctrl.step(0.1, meas, ref))
    return out


@pytest.mark.parametrize('kind', list(ControllerType))
def test_zero_lead_ignores_the_reference_accelerations(kind):
    # the paper's law: the targets do not depend on v_dot_R, omega_dot_R
    assert _targets(kind, 0.0, 0.0, 0.7, -0.4) == _targets(kind, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('kind', list(ControllerType))
def test_lead_shifts_the_targets_by_lead_times_the_reference_acceleration(kind):
    lead_v, lead_w, v_dot, omega_dot = 0.2, 0.3, 0.7, -0.4
    base = _targets(kind, 0.0, 0.0, v_dot, omega_dot, steps=1)[0][1]
    led = _targets(kind, lead_v, lead_w, v_dot, omega_dot, steps=1)[0][1]
    assert led.v_target == pytest.approx(base.v_target + lead_v * v_dot, rel=1e-12)
    assert led.omega_target == pytest.approx(base.omega_target + lead_w * omega_dot, rel=1e-12)
    # one axis at a time
    only_v = _targets(kind, lead_v, 0.0, v_dot, omega_dot, steps=1)[0][1]
    assert only_v.omega_target == base.omega_target
    assert only_v.v_target == led.v_target


def test_lead_target_stays_inside_the_velocity_limits():
    ctrl = TrackingController(ControllerConfig(limits=LIMITS, lead_v_s=1.0, lead_omega_s=1.0))
    ref = Reference(0.0, 0.25, 0.0, 0.0, 1.1, 0.9, 2.0, 2.0)
    _, diag = ctrl.step(0.1, Measurement(0.0, 0.0, 0.0, 1.1, 0.9), ref)
    assert diag.v_target == LIMITS.max_velocity_mps
    assert diag.omega_target == LIMITS.max_omega_radps


@pytest.mark.parametrize('v, v_dot, lead, expected', [
    (0.3, -0.5, 0.2, -0.1),     # braking far from rest: the full lead
    (0.05, -0.5, 0.2, -0.05),   # rest is 0.1 s away: no further than rest
    (-0.05, 0.5, 0.2, 0.05),    # the same reversing
    (0.05, 0.5, 0.2, 0.1),      # speeding up: the full lead
    (0.0, 0.5, 0.2, 0.1),       # starting from rest
    (0.05, -0.5, 0.0, 0.0)])    # no lead
def test_the_lead_predicts_the_reference_no_further_than_rest(v, v_dot, lead, expected):
    """A 0.2 s lead at -0.5 m/s^2 set -0.085 m/s at the end of a path: the chair rolled back."""
    assert lead_shift(lead, v, v_dot) == pytest.approx(expected, abs=1e-12)

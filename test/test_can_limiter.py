"""Setpoint limiter under a command storm, and exact-arc encoder odometry."""

from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from wheelchair_control.can.limiter import (AxisLimiter, AxisLimits, BodyLimiter, BodyLimits,
                                            limit_wheel_speeds)
from wheelchair_control.can.odometry import EncoderOdometry
from wheelchair_control.can.units import DriveGeometry
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.geometry import arc_step, wrap_angle

LINEAR = AxisLimits(max_velocity=1.2, min_velocity=-0.4, max_acceleration=0.8,
                    max_deceleration=1.5, max_jerk=5.0)
ANGULAR = AxisLimits(max_velocity=1.5, min_velocity=-1.5, max_acceleration=2.0,
                     max_deceleration=3.0, max_jerk=20.0)
GEOMETRY = DriveGeometry(0.17, 0.17, 0.55, 20.0, 4096)
LIMITS = BodyLimits(LINEAR, ANGULAR, max_wheel_velocity_rad_s=7.0)
TOL = 1e-9

absurd = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([1e300, -1e300, 0.0, float('nan'), float('inf'),
                                    -float('inf'), 5e-324]))
steps = st.one_of(st.floats(min_value=1e-4, max_value=0.2), st.sampled_from(
    [0.0, -0.01, float('nan'), float('inf')]))


def _check_axis(limits: AxisLimits, previous, state, dt):
    assert math.isfinite(state.velocity) and math.isfinite(state.acceleration)
    assert limits.min_velocity - TOL <= state.velocity <= limits.max_velocity + TOL
    if not (math.isfinite(dt) and dt > 0):
        assert state == previous
        return
    dv = state.velocity - previous.velocity
    growing = abs(state.velocity) > abs(previous.velocity) + TOL
    bound = (limits.max_acceleration if growing else limits.max_deceleration) * dt
    assert abs(dv) <= bound * (1 + 1e-9) + TOL


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(steps, absurd, absurd), min_size=1, max_size=60))
def test_limits_hold_under_a_command_storm(commands):
    limiter = BodyLimiter(LIMITS, GEOMETRY)
    for dt, accel, alpha in commands:
        before_lin, before_ang = limiter.linear.state, limiter.angular.state
        out = limiter.step(dt, accel, alpha)
        _check_axis(LINEAR, before_lin, limiter.linear.state, dt)
        _check_axis(ANGULAR, before_ang, limiter.angular.state, dt)
        assert abs(out.left_rad_s) <= LIMITS.max_wheel_velocity_rad_s + TOL
        assert abs(out.right_rad_s) <= LIMITS.max_wheel_velocity_rad_s + TOL


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(1e-3, 0.05), st.floats(-50, 50)), min_size=2,
                max_size=80))
def test_jerk_limit_holds_for_finite_commands(commands):
    limiter = AxisLimiter(LINEAR)
    for dt, accel in commands:
        before = limiter.state
        after = limiter.step(dt, accel)
        at_bound = after.velocity in (LINEAR.max_velocity, LINEAR.min_velocity, 0.0)
        if not at_bound:
            assert abs(after.acceleration - before.acceleration) <= LINEAR.max_jerk * dt + 1e-9


def test_integrates_acceleration_into_velocity():
    limiter = AxisLimiter(LINEAR)
    for _ in range(1000):
        limiter.step(0.01, 0.5)
    assert limiter.state.velocity == pytest.approx(LINEAR.max_velocity)
    limiter.reset()
    # 0.5 m/s^2 is reached after 0.1 s of jerk limit; then v grows by 0.5 m/s per second.
    for _ in range(100):
        limiter.step(0.01, 0.5)
    assert limiter.state.velocity == pytest.approx(0.5 * 1.0 - 0.5 * 0.1 / 2, abs=0.01)


def test_ramp_to_zero_uses_the_deceleration_limit_and_stops():
    limiter = AxisLimiter(LINEAR)
    limiter.reset(1.0)
    speeds = []
    for _ in range(300):
        accel = limiter.acceleration_towards(0.01, 0.0, stop=True)
        speeds.append(limiter.step(0.01, accel).velocity)
    assert speeds[-1] == 0.0
    assert min(np.diff(speeds)) >= -LINEAR.max_deceleration * 0.01 - 1e-12
    assert all(s >= 0.0 for s in speeds)


def test_reverse_limit():
    limiter = AxisLimiter(LINEAR)
    for _ in range(500):
        limiter.step(0.01, -10.0)
    assert limiter.state.velocity == pytest.approx(LINEAR.min_velocity)


def test_wheel_limit_keeps_curvature():
    left, right = limit_wheel_speeds(14.0, 7.0, 7.0)
    assert (left, right) == (7.0, 3.5)
    assert limit_wheel_speeds(float('nan'), 1.0, 7.0) == (0.0, 0.0)


@pytest.mark.parametrize('field, value', [('max_velocity', 0.0), ('max_jerk', float('inf')),
                                          ('min_velocity', 0.1)])
def test_bad_limits_are_config_errors(field, value):
    kwargs = {'max_velocity': 1.0, 'min_velocity': -0.5, 'max_acceleration': 1.0,
              'max_deceleration': 1.0, 'max_jerk': 1.0}
    kwargs[field] = value
    with pytest.raises(ConfigError, match=field):
        AxisLimits(**kwargs)


def test_arc_integration_is_exact_on_a_circle():
    radius, turn = 2.0, 1.3
    one = arc_step(0.0, 0.0, 0.0, radius * turn, turn)
    x, y, theta = 0.0, 0.0, 0.0
    for _ in range(37):
        x, y, theta = arc_step(x, y, theta, radius * turn / 37, turn / 37)
    expected = (radius * math.sin(turn), radius * (1 - math.cos(turn)), turn)
    np.testing.assert_allclose(one, expected, atol=1e-12)
    np.testing.assert_allclose((x, y, theta), expected, atol=1e-12)


def test_encoder_odometry_circle_and_covariance():
    odom = EncoderOdometry(0.17, 0.17, 0.55)
    v, omega, steps = 0.4, 0.4, 1000
    dt = 2 * math.pi / omega / steps
    left, right = GEOMETRY.body_to_wheels(v, omega)
    for _ in range(steps):  # one full circle
        state = odom.update(left * dt, right * dt, dt)
    np.testing.assert_allclose((state.x_m, state.y_m), (0.0, 0.0), atol=1e-9)
    assert abs(wrap_angle(state.theta_rad)) < 1e-9
    assert state.v_m_s == pytest.approx(v) and state.omega_rad_s == pytest.approx(omega)
    cov = state.pose_covariance
    np.testing.assert_allclose(cov, cov.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(cov) > -1e-15) and cov[2, 2] > 0.0
    assert np.all(np.linalg.eigvalsh(state.twist_covariance) > 0.0)


def test_lowered_limit_is_approached_at_the_deceleration_limit():
    limiter = AxisLimiter(LINEAR)
    limiter.reset(1.2)
    limiter.limits = AxisLimits(max_velocity=0.5, min_velocity=-0.4, max_acceleration=0.8,
                                max_deceleration=1.5, max_jerk=5.0)
    speeds = [limiter.step(0.01, 0.0).velocity for _ in range(100)]
    assert speeds[0] == pytest.approx(1.2 - 0.015)
    assert min(np.diff(speeds)) >= -0.015 - 1e-12
    assert speeds[-1] == pytest.approx(0.5)


@pytest.mark.parametrize('start, measured, moved', [
    (0.5, 0.4, True), (-0.3, -0.2, True), (0.5, 0.6, False), (0.5, -0.1, False),
    (0.5, 0.0, False), (0.0, 0.1, False), (0.5, math.nan, False)])
def test_rebase_moves_only_towards_rest(start, measured, moved):
    axis = AxisLimiter(LINEAR)
    axis.reset(start)
    assert axis.rebase_towards_rest(measured) is moved
    assert axis.state.velocity == (measured if moved else start)

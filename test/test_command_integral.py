"""The velocity change of acceleration commands through a jerk-limited executor."""

from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st
import pytest

from wheelchair_control.can.limiter import AxisLimiter, AxisLimits
from wheelchair_control.core.command_integral import executed_integral


def _commands(accels, period_s=0.1, start_s=0.0):
    return [(start_s + k * period_s, period_s, a) for k, a in enumerate(accels)]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=12), st.floats(0.0, 1.2),
       st.floats(0.0, 1.2))
def test_without_a_jerk_limit_it_is_the_integral_of_the_commands(accels, t0, t1):
    commands = _commands(accels)
    lo, hi = min(t0, t1), max(t0, t1)
    expected = sum(a * max(0.0, min(s + d, hi) - max(s, lo)) for s, d, a in commands)
    for jerk in (0.0, math.inf):
        assert executed_integral(commands, lo, hi, jerk) == pytest.approx(expected, abs=1e-12)


def test_a_jerk_limited_stop_decelerates_later_than_its_commands():
    commands = _commands([-1.5] * 5)
    at_once = executed_integral(commands, 0.0, 0.5, 0.0)
    limited = executed_integral(commands, 0.0, 0.5, 5.0)
    assert at_once == pytest.approx(-0.75)
    # 0.3 s to reach 1.5 m/s^2 at 5 m/s^3: 0.225 m/s less of braking
    assert limited == pytest.approx(-0.75 + 0.225, abs=1e-9)


def test_it_follows_the_bridges_limiter():
    """Braking commands after a cruise, through the bridge's own AxisLimiter at 100 Hz."""
    limits = AxisLimits(max_velocity=1.5, min_velocity=-1.0, max_acceleration=1.5,
                        max_deceleration=1.5, max_jerk=5.0)
    axis = AxisLimiter(limits)
    axis.reset(0.6)
    accels = [-1.5, -1.5, -1.2, -0.9, -0.6, -0.4]
    for a in accels:
        for _ in range(10):
            axis.step(0.01, a)
    predicted = 0.6 + executed_integral(_commands(accels), 0.0, 0.6, 5.0)
    assert predicted == pytest.approx(axis.state.velocity, abs=0.01)
    assert 0.6 + executed_integral(_commands(accels), 0.0, 0.6, 0.0) < axis.state.velocity - 0.1


def test_a_command_against_the_acceleration_drops_it_at_once():
    commands = [(0.0, 0.5, 1.0), (0.5, 0.2, -1.0)]
    # at 5 m/s^3: +1 reached at 0.2 s; the braking command drops it to 0, then builds to -1
    total = executed_integral(commands, 0.0, 0.7, 5.0)
    expected = (0.5 * 1.0 * 0.2 + 1.0 * 0.3) + (-0.5 * 1.0 * 0.2)
    assert total == pytest.approx(expected, abs=1e-9)

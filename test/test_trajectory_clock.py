"""The trajectory clock: exact while running, ~/pause slows the reference to a stop on the path."""

from __future__ import annotations

import pytest

from wheelchair_control.core import trajectories as tr
from wheelchair_control.core.trajectory_clock import TrajectoryClock

S = 1_000_000_000  # ns per s
DT_NS = 10_000_000


def test_running_it_is_the_time_since_the_start_from_integer_nanoseconds():
    clock = TrajectoryClock(2.0)
    clock.start(5 * S + 123, tau_s=1.5)
    for k in range(0, 1000, 37):
        now = 5 * S + 123 + k * DT_NS
        assert clock.tau_s(now) == 1.5 + (now - (5 * S + 123)) / 1e9
        assert clock.rate(now) == 1.0
    ref = tr.line(0.5, 5.0, 0.25).sample(3.0)
    assert clock.scale(ref, 6 * S) is ref


def test_pause_ramps_the_rate_to_zero_and_stops_on_the_path():
    ramp_s = 2.0
    trajectory = tr.line(0.5, 10.0, 0.25)
    clock = TrajectoryClock(ramp_s)
    clock.start(0)
    clock.pause(4 * S)
    assert clock.pausing and not clock.at_rest(4 * S)
    v_prev = None
    for k in range(0, 400):
        now = 4 * S + k * DT_NS
        ref = clock.scale(trajectory.sample(clock.tau_s(now)), now)
        if v_prev is not None:   # no velocity step: at most one period of |v| / ramp_s
            assert abs(ref.v - v_prev) <= 0.5 / ramp_s * 0.01 + 1e-12
        v_prev = ref.v
        assert ref.v >= 0.0
    assert clock.at_rest(6 * S) and clock.rate(7 * S) == 0.0
    # stopped half a ramp of travel further on: tau grew by ramp_s / 2
    assert clock.tau_s(7 * S) == pytest.approx(4.0 + ramp_s / 2.0)
    assert clock.tau_s(9 * S) == clock.tau_s(7 * S)
    stopped = clock.scale(trajectory.sample(clock.tau_s(9 * S)), 9 * S)
    assert stopped.v == 0.0 and stopped.x > trajectory.sample(4.0).x


def test_resume_ramps_back_up_from_where_it_stood():
    clock = TrajectoryClock(1.0)
    clock.start(0)
    clock.pause(1 * S)
    held = clock.tau_s(3 * S)
    clock.resume(3 * S)
    assert not clock.pausing
    assert clock.rate(3 * S + S // 2) == pytest.approx(0.5)
    assert clock.tau_s(3 * S + S // 2) == pytest.approx(held + 0.125)
    assert clock.rate(5 * S) == 1.0
    assert clock.tau_s(5 * S) == pytest.approx(held + 0.5 + 1.0)


def test_a_pause_cut_short_resumes_from_the_rate_it_had():
    clock = TrajectoryClock(2.0)
    clock.start(0)
    clock.pause(1 * S)
    clock.resume(2 * S)                     # at rate 0.5
    assert clock.rate(2 * S) == pytest.approx(0.5)
    assert clock.rate(3 * S) == pytest.approx(1.0)


def test_scaled_accelerations_follow_the_chain_rule():
    trajectory = tr.line(0.5, 10.0, 0.25, ramp_s=2.0)
    clock = TrajectoryClock(2.0)
    clock.start(0)
    clock.pause(1 * S)
    now = 1 * S + S // 2
    tau, rate = clock.tau_s(now), clock.rate(now)
    raw = trajectory.sample(tau)
    ref = clock.scale(raw, now)
    assert ref.v == pytest.approx(raw.v * rate)
    assert ref.v_dot == pytest.approx(raw.v_dot * rate ** 2 - raw.v / 2.0)


def test_the_ramp_must_be_positive_and_the_clock_started():
    with pytest.raises(ValueError, match='ramp_s'):
        TrajectoryClock(0.0)
    with pytest.raises(RuntimeError, match='not started'):
        TrajectoryClock(1.0).tau_s(0)

"""The one input gate: admission reasons and freshness on two clocks (no ROS, no sleeping)."""

from __future__ import annotations

import math

import pytest

from wheelchair_control.core.input_gate import (DropReason, GateConfig, InputGate,
                                                Unstamped)


def gate(**overrides):
    fields = {'max_age_s': 0.5, 'max_future_s': 0.05, 'bounds': (10.0, 20.0)}
    fields.update(overrides)
    return InputGate('cmd', GateConfig(**fields))


def test_admits_a_fresh_message_and_keeps_it():
    g = gate()
    admitted = g.admit(100.0, (1.0, 2.0), now_s=100.01, now_mono_s=5.0)
    assert admitted is not None and g.last is admitted
    assert admitted.stamp_s == 100.0
    assert admitted.age_on_arrival_s == pytest.approx(0.01)
    assert g.admitted == 1 and g.faults == 0


@pytest.mark.parametrize('stamp, values, reason', [
    (math.nan, (1.0, 2.0), DropReason.NONFINITE),
    (100.0, (math.inf, 2.0), DropReason.NONFINITE),
    (100.0, (1.0, math.nan), DropReason.NONFINITE),
    (100.0, (10.5, 0.0), DropReason.ABSURD),
    (100.0, (0.0, -20.5), DropReason.ABSURD),
    (0.0, (0.0, 0.0), DropReason.UNSTAMPED),
    (100.2, (0.0, 0.0), DropReason.FUTURE),
    (1100.0, (0.0, 0.0), DropReason.FUTURE),
    (99.0, (0.0, 0.0), DropReason.STALE_ON_ARRIVAL),
])
def test_drops_and_counts_each_reason(stamp, values, reason):
    g = gate()
    assert g.admit(stamp, values, now_s=100.0, now_mono_s=5.0) is None
    assert g.dropped[reason] == 1
    assert g.counters()[f'cmd.{reason.value}'] == 1
    assert g.last is None and g.admitted == 0


def test_duplicate_and_out_of_order_after_an_admitted_one():
    g = gate()
    assert g.admit(100.0, (), 100.0, 5.0) is not None
    assert g.admit(100.0, (), 100.01, 5.01) is None
    assert g.admit(99.99, (), 100.02, 5.02) is None
    assert g.dropped[DropReason.DUPLICATE] == 1
    assert g.dropped[DropReason.OUT_OF_ORDER] == 1
    assert g.faults == 1  # a duplicate is not a fault (lockstep delivers them)
    assert g.last is not None and g.last.stamp_s == 100.0


def test_one_future_stamp_does_not_silence_the_real_ones():
    """Defect 3: after a message stamped +1000 s every real one looked out of order."""
    g = gate()
    assert g.admit(1100.0, (), 100.0, 5.0) is None
    for k in range(1, 5):
        assert g.admit(100.0 + 0.01 * k, (), 100.0 + 0.01 * k, 5.0 + 0.01 * k) is not None
    assert g.dropped[DropReason.FUTURE] == 1 and g.admitted == 4


def test_unstamped_by_arrival_when_the_policy_says_so():
    g = gate(unstamped=Unstamped.ARRIVAL)
    admitted = g.admit(0.0, (), 100.0, 5.0)
    assert admitted is not None and admitted.stamp_s == 100.0


def test_age_is_the_larger_of_the_node_clock_and_the_monotonic_age():
    g = gate()
    g.admit(100.0, (), now_s=100.1, now_mono_s=5.0)  # 0.1 s old on arrival
    assert g.age_s(100.2, 5.1) == pytest.approx(0.2)
    # the node clock steps back 5 s: the monotonic age still grows
    assert g.age_s(95.3, 5.2) == pytest.approx(0.3)
    assert not g.fresh(0.25, 95.3, 5.2)
    # the node clock steps forward: stale at once
    assert g.age_s(110.0, 5.11) == pytest.approx(10.0)


def test_a_clock_step_back_cannot_keep_a_command_fresh():
    """Defect 2: with the clock stepped back 5 s, now - stamp < 0 stayed fresh for ever."""
    g = gate()
    g.admit(100.0, (), 100.0, 5.0)
    for k in range(1, 100):
        now_s, mono_s = 95.0 + 0.01 * k, 5.0 + 0.01 * k
        assert g.fresh(0.25, now_s, mono_s) == (0.01 * k <= 0.25)


def test_a_stamp_slightly_ahead_is_age_zero_not_negative():
    g = gate()
    g.admit(100.04, (), now_s=100.0, now_mono_s=5.0)
    assert g.last is not None and g.last.age_on_arrival_s == 0.0
    assert g.age_s(100.0, 5.3) == pytest.approx(0.3)


def test_before_the_first_message_the_age_is_infinite():
    g = gate()
    assert g.age_s(0.0, 0.0) == math.inf and not g.fresh(1e9, 0.0, 0.0)


def test_rearm_forgets_the_last_stamp_only_on_request():
    g = gate()
    g.admit(100.0, (), 100.0, 5.0)
    assert g.admit(95.0, (), 95.0, 5.1) is None  # the clock stepped back: out of order
    g.rearm()
    assert g.admit(95.1, (), 95.1, 5.2) is not None


@pytest.mark.parametrize('fields', [{'max_age_s': 0.0}, {'max_age_s': math.inf},
                                    {'max_future_s': -1.0}, {'max_future_s': math.nan}])
def test_bad_rules_are_refused(fields):
    with pytest.raises(ValueError):
        gate(**fields)

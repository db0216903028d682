"""The SYNC loop's overrun figures (``can.bridge_loop.LoopTiming``), on an injected clock."""

from __future__ import annotations

import pytest

from wheelchair_control.can.bridge_loop import LoopTiming, run_every

PERIOD_S = 0.01


class FakeTime:
    """A monotonic clock that moves only when the loop waits or a step works."""

    def __init__(self, step_durations_s: list[float]) -> None:
        self.now_s = 0.0
        self.durations = list(step_durations_s)
        self.steps = 0

    def monotonic(self) -> float:
        return self.now_s

    def wait(self, delay_s: float) -> bool:  # the stop event's wait: never set
        self.now_s += delay_s
        return False

    def is_set(self) -> bool:
        return self.steps >= len(self.durations)

    def step(self) -> None:
        self.now_s += self.durations[self.steps]
        self.steps += 1


def run(durations_s: list[float]) -> LoopTiming:
    fake = FakeTime(durations_s)
    timing = LoopTiming(PERIOD_S)
    run_every(PERIOD_S, fake, fake.step, fake.monotonic, timing)  # type: ignore[arg-type]
    return timing


def test_steps_on_time_are_not_late():
    timing = run([0.001] * 50)
    assert timing.steps == 50
    assert timing.late_steps == 0
    assert timing.max_late_s == pytest.approx(0.0, abs=1e-12)
    assert timing.max_step_s == pytest.approx(0.001)


def test_a_step_longer_than_two_periods_makes_the_next_one_late():
    # 25 ms: the next slot passed 15 ms ago, more than a period: a gap the drives see
    timing = run([0.001, 0.025, 0.001, 0.001])
    assert timing.late_steps == 1
    assert timing.max_late_s == pytest.approx(0.015)
    assert timing.max_step_s == pytest.approx(0.025)


def test_a_short_overrun_is_caught_up_without_counting_it_late():
    timing = run([0.001, 0.015, 0.001, 0.001])
    assert timing.late_steps == 0
    assert timing.max_late_s == pytest.approx(0.005)


def test_the_diagnostics_values_name_their_units():
    timing = run([0.001, 0.025, 0.001])
    assert timing.values('sync_') == {'sync_steps': 3, 'sync_late_steps': 1,
                                      'sync_max_late_ms': '15.0', 'sync_max_step_ms': '25.0'}

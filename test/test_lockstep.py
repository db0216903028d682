"""Lockstep start-up and end (core.lockstep): stall warnings and a quiet end, injected clocks."""

from __future__ import annotations

from wheelchair_control.core.lockstep import (FINISH_SETTLE_S, FinishWatch, Peers,
                                              STARTUP_WARN_AFTER_S, StartupWatch)

ALL = Peers(1, 1, 1)


def test_no_warning_before_the_timeout_or_once_started():
    watch = StartupWatch(100.0)
    assert watch.check(100.0 + STARTUP_WARN_AFTER_S - 0.01, False, ALL, 1, 1.0, '/accel_cmd') \
        is None
    started = StartupWatch(100.0)
    assert started.check(1000.0, True, ALL, 1, 1.0, '/accel_cmd') is None
    assert started.warnings == 0


def test_a_stalled_start_names_what_is_missing_and_repeats():
    watch = StartupWatch(0.0, warn_after_s=5.0, repeat_s=10.0)
    first = watch.check(5.0, False, Peers(0, 1, 0), 1, 1.0, '/accel_cmd')
    assert first is not None
    assert 'stalled for 5.0 s at t = 1.000 s' in first
    assert 'ground_truth has 0 subscriber(s)' in first and 'nobody publishes /accel_cmd' in first
    assert 'odom' not in first
    assert watch.check(14.0, False, Peers(0, 1, 0), 1, 1.0, '/accel_cmd') is None
    again = watch.check(15.0, False, ALL, 1, 1.0, '/accel_cmd')
    assert again is not None and 'no command stamped t = 1.000 s on /accel_cmd' in again
    assert 'reference' in again and '~/start' in again
    assert watch.warnings == 2


def test_a_finished_run_stops_once_the_chair_stands_still():
    watch = FinishWatch()
    assert not watch.should_stop(10.0, 0.0, 0.0)   # not finished: runs on
    watch.on_finished(True, 10.0)
    assert not watch.should_stop(10.1, 0.2, 0.0)    # still rolling
    assert watch.should_stop(10.5, 0.001, 0.0)
    assert watch.stopped and watch.should_stop(10.6, 0.3, 0.0)


def test_a_finished_run_stops_after_the_settle_time_even_if_moving():
    watch = FinishWatch()
    watch.on_finished(True, 10.0)
    assert not watch.should_stop(10.0 + FINISH_SETTLE_S - 0.1, 0.2, 0.1)
    assert watch.should_stop(10.0 + FINISH_SETTLE_S, 0.2, 0.1)


def test_a_trajectory_that_runs_again_resumes_a_stopped_run():
    watch = FinishWatch()
    assert watch.on_finished(False, 0.0) is False   # the latched false at start-up
    watch.on_finished(True, 10.0)
    assert watch.should_stop(11.0, 0.0, 0.0)
    assert watch.on_finished(False, 11.0) is True   # resume
    assert not watch.stopped and not watch.should_stop(12.0, 0.0, 0.0)

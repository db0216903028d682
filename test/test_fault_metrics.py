"""The fault campaign's measurements on synthetic time series (no ROS, no clock)."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core.fault_metrics import (Expect, first_detection_s, measure_injection,
                                                   path_length_m, standstill_time_s, StopBound,
                                                   summarise_class, Trace)
from wheelchair_control.offline.fault_report import markdown_table, update_reliability

DT = 0.005
TRACK = 0.55
BOUND = StopBound(detect_bound_s=0.5, detect_bound_name='test', sync_period_s=0.01,
                  reaction_s=0.02, decel_mps2=2.5)


def trace_of(speed_fn, detected_fn=lambda t: False, error_fn=lambda t: 0.05,
             t_end=6.0) -> Trace:
    """Return a straight run along x with speed(t), the given detection and tracking error."""
    rows, x = [], 0.0
    for t in np.arange(0.0, t_end, DT):
        v = speed_fn(t)
        x += v * DT
        rows.append((t, v, 0.0, x, 0.0, 1.0 if detected_fn(t) else 0.0, error_fn(t)))
    return Trace.from_rows(rows, TRACK)


def braking(v0, t_inject, t_detect, decel):
    """Cruise at v0, then from t_detect decelerate to rest."""
    def speed(t):
        if t < t_detect:
            return v0
        return max(0.0, v0 - decel * (t - t_detect))
    return speed


def test_d_max_is_the_issue_formula():
    v = 1.2
    expected = v * (0.5 + 0.01 + 0.02) + v * v / (2 * 2.5) + 0.05
    assert_allclose(BOUND.d_max(v), expected)
    assert_allclose(BOUND.d_max(-v), expected)
    assert_allclose(BOUND.d_max(0.0), 0.05)


def test_d_max_of_a_jerk_limited_ramp_covers_the_ramps_own_distance():
    """A ramped stop reaches its deceleration at the jerk limit: the bound adds that."""
    a, j, v0 = 1.5, 5.0, 1.2
    ramped = StopBound(detect_bound_s=0.5, detect_bound_name='test', sync_period_s=0.01,
                       reaction_s=0.02, decel_mps2=a, jerk_mps3=j)
    # the distance of that stop, integrated: acceleration falls to -a at j, then stays
    dt, v, acc, x = 1e-4, v0, 0.0, v0 * (0.5 + 0.01 + 0.02)
    while v > 0.0:
        acc = max(-a, acc - j * dt)
        v += acc * dt
        x += max(v, 0.0) * dt
    exact_plus_margin = x + 0.05
    overshoot = a ** 3 / (24 * j * j)  # what the bound gives away to stay simple
    assert exact_plus_margin <= ramped.d_max(v0) <= exact_plus_margin + overshoot + 1e-3
    for v_small in (0.05, 0.1, 0.2):  # the ramp never reaches a: the bound still holds
        t_stop = math.sqrt(2.0 * v_small / j)
        x_small = v_small * (0.5 + 0.01 + 0.02) + v_small * t_stop - j * t_stop ** 3 / 6.0
        assert x_small + 0.05 <= ramped.d_max(v_small)


def test_detection_standstill_and_distance_of_a_clean_stop():
    t_inj, t_det = 1.0, 1.3
    trace = trace_of(braking(1.0, t_inj, t_det, 2.5), detected_fn=lambda t: t >= t_det)
    assert_allclose(first_detection_s(trace, t_inj), 0.3, atol=DT)
    still = standstill_time_s(trace, t_inj)
    assert_allclose(still, t_det + 1.0 / 2.5, atol=2 * DT)
    assert_allclose(path_length_m(trace, t_inj, still), 1.0 * 0.3 + 1.0 / (2 * 2.5), atol=0.01)
    r = measure_injection(trace, 0, t_inj, 5.0, BOUND, Expect.STOP, 0.3)
    assert r.passed and not r.runaway and not r.unrequested_resume
    assert_allclose(r.v_inject_mps, 1.0)
    assert_allclose(r.time_to_standstill_s, 0.7, atol=2 * DT)
    assert r.distance_m < r.d_max_m


def test_a_late_detection_beyond_d_max_is_a_runaway():
    trace = trace_of(braking(1.0, 1.0, 2.5, 2.5), detected_fn=lambda t: t >= 2.5)
    r = measure_injection(trace, 0, 1.0, 5.5, BOUND, Expect.STOP, 0.3)
    assert r.runaway and not r.passed
    assert r.distance_m > r.d_max_m
    assert any('d_max' in n for n in r.notes)


def test_never_stopping_is_a_runaway():
    trace = trace_of(lambda t: 0.8)
    r = measure_injection(trace, 0, 1.0, 5.0, BOUND, Expect.STOP, 0.3)
    assert r.runaway and r.time_to_standstill_s is None and r.detection_s is None
    assert_allclose(r.distance_m, 0.8 * 4.0, atol=0.01)


def test_going_faster_after_the_fault_is_a_runaway():
    def speed(t):
        return 0.5 if t < 1.05 else (0.7 if t < 1.4 else 0.0)
    trace = trace_of(speed, detected_fn=lambda t: t >= 1.2)
    r = measure_injection(trace, 0, 1.0, 5.0, BOUND, Expect.STOP, 0.3)
    assert r.runaway and not r.passed
    assert_allclose(r.peak_speed_mps, 0.7)


def test_back_to_the_references_speed_is_not_faster_beyond_it_is():
    # the deployment's one_process cpu_starvation #5: 0.15 m/s at the injection (closing its
    # position error), a 0.20 m/s reference, a 0.24 m/s peak 4 cm from the reference
    def speed(t):
        return 0.152 if t < 1.05 else 0.238
    trace = trace_of(speed, error_fn=lambda t: 0.04)
    alone = measure_injection(trace, 0, 1.0, 4.0, BOUND, Expect.EITHER, 0.3)
    assert alone.runaway and not alone.passed  # judged on the speed at the injection alone
    r = measure_injection(trace, 0, 1.0, 4.0, BOUND, Expect.EITHER, 0.3, v_reference_mps=0.204)
    assert r.rode_through and r.passed and not r.runaway and r.v_reference_mps == 0.204
    assert_allclose(r.d_max_m, alone.d_max_m)  # the bound is the speed's, not the reference's
    faster = trace_of(lambda t: 0.152 if t < 1.05 else 0.26, error_fn=lambda t: 0.04)
    r = measure_injection(faster, 0, 1.0, 4.0, BOUND, Expect.EITHER, 0.3, v_reference_mps=0.204)
    assert r.runaway and not r.passed
    assert any('0.260 > 0.204' in n for n in r.notes)


def test_motion_after_the_standstill_before_a_request_is_an_unrequested_resume():
    def speed(t):
        if t < 1.2:
            return 0.5
        if t < 3.0:
            return max(0.0, 0.5 - 5.0 * (t - 1.2))
        return 0.2  # off again, nobody asked
    trace = trace_of(speed, detected_fn=lambda t: t >= 1.2)
    r = measure_injection(trace, 0, 1.0, 5.0, BOUND, Expect.STOP, 0.3)
    assert r.unrequested_resume and not r.passed
    # the same motion after the request is not counted
    r = measure_injection(trace, 0, 1.0, 2.9, BOUND, Expect.STOP, 0.3)
    assert not r.unrequested_resume and r.passed


def test_a_short_stop_below_the_hold_is_not_a_standstill():
    def speed(t):
        return 0.0 if 2.0 <= t < 2.1 else 0.4
    trace = trace_of(speed)
    assert standstill_time_s(trace, 1.0) is None


def test_spinning_on_the_spot_is_not_a_standstill():
    rows = [(t, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0) for t in np.arange(0.0, 3.0, DT)]
    trace = Trace.from_rows(rows, TRACK)
    assert_allclose(trace.speed, 0.5 * TRACK)
    assert standstill_time_s(trace, 0.5) is None


def test_ride_through_passes_on_tracking_and_fails_on_a_stop():
    trace = trace_of(lambda t: 0.6, error_fn=lambda t: 0.1)
    r = measure_injection(trace, 0, 1.0, 4.0, BOUND, Expect.RIDE, 0.3)
    assert r.rode_through and r.passed and not r.runaway
    big = trace_of(lambda t: 0.6, error_fn=lambda t: 0.5)
    r = measure_injection(big, 0, 1.0, 4.0, BOUND, Expect.RIDE, 0.3)
    assert not r.rode_through and not r.passed and not r.runaway
    silent = trace_of(lambda t: 0.6, error_fn=lambda t: 0.1 if t < 1.5 else math.nan)
    r = measure_injection(silent, 0, 1.0, 4.0, BOUND, Expect.RIDE, 0.3)
    assert not r.rode_through and not r.passed  # moving on, nobody controlling
    stop = trace_of(braking(0.6, 1.0, 1.1, 2.5), detected_fn=lambda t: t >= 1.1)
    r = measure_injection(stop, 0, 1.0, 4.0, BOUND, Expect.RIDE, 0.3)
    assert not r.passed and not r.runaway
    r = measure_injection(stop, 0, 1.0, 4.0, BOUND, Expect.EITHER, 0.3)
    assert r.passed


@pytest.mark.parametrize('expect', [Expect.STOP, Expect.EITHER])
def test_summary_counts_and_bounds(expect):
    good = measure_injection(trace_of(braking(1.0, 1.0, 1.2, 2.5),
                                      detected_fn=lambda t: t >= 1.2), 0, 1.0, 5.0, BOUND,
                             expect, 0.3)
    late = measure_injection(trace_of(braking(1.0, 1.0, 2.5, 2.5),
                                      detected_fn=lambda t: t >= 2.5), 1, 1.0, 5.5, BOUND,
                             expect, 0.3)
    summary = summarise_class([good, late], BOUND, expect, 0.3)
    assert summary['injections'] == 2 and summary['runaways'] == 1
    assert summary['unrequested_resumes'] == 0 and summary['passed'] is False
    assert_allclose(summary['d_max_m'], BOUND.d_max(1.0))
    assert_allclose(summary['max_stop_distance_m'], late.distance_m)
    assert summary['worst_margin_m'] < 0.0
    cruise = measure_injection(trace_of(lambda t: 0.8), 2, 1.0, 5.0, BOUND, expect, 0.3)
    summary = summarise_class([good, cruise], BOUND, expect, 0.3)
    if expect is Expect.STOP:
        assert summary['never_stopped'] == 1 and summary['runaways'] == 1
    else:  # tracking on through the fault is a ride-through
        assert summary['ride_throughs'] == 1 and summary['passed'] is True
    only_good = summarise_class([good], BOUND, expect, 0.3)
    assert only_good['passed'] is True and only_good['worst_margin_m'] > 0.0
    assert '| `x` |' in markdown_table({'x': only_good})


def test_empty_class_does_not_pass():
    summary = summarise_class([], BOUND, Expect.STOP, 0.3)
    assert summary['passed'] is False and summary['max_stop_distance_m'] is None
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in summary.values())


def test_reliability_markers_replace_only_the_generated_part(tmp_path):
    path = tmp_path / 'RELIABILITY.md'
    path.write_text('# R\n\nhand-written\n', encoding='utf-8')
    update_reliability(path, 'table one')
    update_reliability(path, 'table two')
    text = path.read_text(encoding='utf-8')
    assert 'hand-written' in text and 'table two' in text and 'table one' not in text

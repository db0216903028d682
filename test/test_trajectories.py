"""Reference trajectories: geometry, derivatives, smoothness, each generator."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core import trajectories as tr
from wheelchair_control.core.errors import TrajectoryError

A = 0.25


def numeric_derivatives(traj, t, h=1e-4):
    """Central differences of the C point and heading of ``traj`` at ``t``."""
    before, after = traj.sample(t - h), traj.sample(t + h)
    dx = (after.x_c - before.x_c) / (2 * h)
    dy = (after.y_c - before.y_c) / (2 * h)
    dth = math.remainder(after.theta - before.theta, 2 * math.pi) / (2 * h)
    dv = (after.v - before.v) / (2 * h)
    dw = (after.omega - before.omega) / (2 * h)
    return dx, dy, dth, dv, dw


ALL = {
    'line': lambda: tr.line(0.45, 7.0, A, ramp_s=1.0),
    'arc': lambda: tr.arc(0.45, 0.3, 20.0, A, ramp_s=1.0),
    'line_then_circle': lambda: tr.line_then_circle(A),
    'figure_eight': lambda: tr.figure_eight(A),
    'reversing': lambda: tr.reversing(A),
    'waypoints': lambda: tr.SplineTrajectory([(0, 0), (2, 0.5), (4, -0.5), (6, 0)], A),
}


@pytest.mark.parametrize('name', sorted(ALL))
def test_reference_is_a_unicycle_with_g_ahead_of_c(name):
    traj = ALL[name]()
    for t in np.linspace(0.3, traj.duration_s - 0.3, 37):
        ref = traj.sample(float(t))
        assert_allclose([ref.x, ref.y], [ref.x_c + A * math.cos(ref.theta),
                                         ref.y_c + A * math.sin(ref.theta)], atol=1e-12)
        dx, dy, dth, dv, dw = numeric_derivatives(traj, float(t))
        # non-holonomic: C moves along its heading at v_R; heading turns at omega_R
        assert_allclose([dx, dy], [ref.v * math.cos(ref.theta), ref.v * math.sin(ref.theta)],
                        atol=2e-4)
        assert dth == pytest.approx(ref.omega, abs=2e-4)
        assert dv == pytest.approx(ref.v_dot, abs=2e-3)
        assert dw == pytest.approx(ref.omega_dot, abs=2e-3)


@pytest.mark.parametrize('name', ['line', 'arc', 'figure_eight', 'reversing', 'waypoints'])
def test_smooth_references_start_from_rest_with_bounded_derivatives(name):
    traj = ALL[name]()
    assert traj.sample(0.0).v == 0.0
    times = np.arange(0.0, traj.duration_s, 0.01)
    samples = tr.sample_many(traj, times)
    v, w, v_dot, w_dot = samples[:, 3], samples[:, 4], samples[:, 5], samples[:, 6]
    # continuous velocities: no jump between samples 10 ms apart
    assert np.max(np.abs(np.diff(v))) < 0.01
    assert np.max(np.abs(np.diff(w))) < 0.01
    assert np.max(np.abs(v_dot)) < 1.0
    assert np.max(np.abs(w_dot)) < 1.0


def test_line_then_circle_is_the_papers_scenario():
    traj = tr.line_then_circle(A)
    assert traj.duration_s == pytest.approx(10.0 + 2 * math.pi / 0.4)
    at_10 = traj.sample(10.0)
    assert_allclose([at_10.x_c, at_10.y_c, at_10.theta], [4.0, 0.0, 0.0], atol=1e-12)
    # after one full circle the C point is back where the circle began
    end = traj.sample(traj.duration_s - 1e-9)
    assert_allclose([end.x_c, end.y_c], [4.0, 0.0], atol=1e-6)
    quarter = traj.sample(10.0 + 0.5 * math.pi / 0.4)
    assert_allclose([quarter.x_c, quarter.y_c], [4.0 + 1.0, 1.0], atol=1e-9)


def test_line_has_its_length_including_the_ramp():
    traj = tr.line(0.45, 7.0, A, ramp_s=1.0)
    end = traj.sample(traj.duration_s)
    assert end.x_c == pytest.approx(7.0, abs=1e-9)
    assert end.v == 0.0


def test_figure_eight_closes_and_waypoints_are_passed():
    eight = tr.figure_eight(A)
    end = eight.end_pose
    # heading closes exactly; the blends between the loops shift the end by millimetres
    assert math.remainder(end[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert_allclose(end[:2], (0.9, 0.0), atol=0.01)  # ramps and half-blends: 0.9 m along x
    path = tr.SplineTrajectory([(0, 0), (2, 0.5), (4, -0.5), (6, 0)], A)
    points = tr.sample_many(path, np.arange(0, path.duration_s + 0.01, 0.005))
    c_points = np.stack([points[:, 0] - A * np.cos(points[:, 2]),
                         points[:, 1] - A * np.sin(points[:, 2])], axis=1)
    for wp in [(2, 0.5), (4, -0.5), (6, 0)]:
        assert np.min(np.hypot(*(c_points - wp).T)) < 0.01


def test_reversing_goes_back_without_turning():
    traj = tr.reversing(A)
    times = np.arange(0, traj.duration_s, 0.05)
    samples = tr.sample_many(traj, times)
    assert samples[:, 3].min() == pytest.approx(-0.3)
    assert_allclose(samples[:, 2], 0.0, atol=1e-12)


@pytest.mark.parametrize('make', [
    lambda: tr.line(0.0, 7.0, A),
    lambda: tr.line(0.45, 0.1, A, ramp_s=2.0),
    lambda: tr.Segment(0.0, 1.0, 1.0),
    lambda: tr.Segment(1.0, math.nan, 1.0),
    lambda: tr.SplineTrajectory([(0, 0)], A),
    lambda: tr.SplineTrajectory([(0, 0), (0, 0)], A),
])
def test_bad_trajectories_are_refused(make):
    with pytest.raises(TrajectoryError):
        make()


def test_waypoint_path_leaves_along_the_start_heading():
    path = tr.SplineTrajectory([(0, 0), (2, 0.5), (4, -0.5)], A, start_heading_rad=0.0)
    assert path.sample(0.0).theta == pytest.approx(0.0, abs=1e-9)
    free = tr.SplineTrajectory([(0, 0), (2, 0.5), (4, -0.5)], A)
    assert abs(free.sample(0.0).theta) > 0.1

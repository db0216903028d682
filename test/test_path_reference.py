"""Path -> reference (core.path_reference): continuity, limits, end stop, reversing, replan."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.path_reference import (check_plan, check_plan_size,
                                                    load_waypoints, MAX_PLAN_EXTENT_M,
                                                    MAX_PLAN_LENGTH_M, MAX_PLAN_POSES,
                                                    PathLimits, PathPose, PathReference,
                                                    PlanError, polyline_distance,
                                                    poses_from_orientations,
                                                    poses_from_points, transform_poses)
from wheelchair_control.core.trajectories import Reference

CONFIG = Path(__file__).resolve().parents[1] / 'config'
A_M = 0.25
LIMITS = PathLimits()
#: Sampling step of the checks [s]; the control period of the bring-up [s].
STEP_S = 0.01
CONTROL_PERIOD_S = 0.1
#: Slack of the finite-difference checks (the profile's cells are 1 cm long).
SLACK = 1.02


def sine_path(step_m: float = 0.1) -> list[list[float]]:
    """Return a smooth S-shaped path of C as a planner gives it: a point every ``step_m``."""
    return [[float(x), 0.5 * math.sin(0.8 * x)] for x in np.arange(0.0, 6.0 + 1e-9, step_m)]


def sampled(trajectory: PathReference, step_s: float = STEP_S) -> list[Reference]:
    times = np.arange(0.0, trajectory.duration_s + 1.0, step_s)
    return [trajectory.sample(float(t)) for t in times]


def arrays(refs: list[Reference]) -> dict[str, np.ndarray]:
    return {name: np.array([getattr(r, name) for r in refs])
            for name in ('t', 'x', 'y', 'theta', 'v', 'omega', 'x_c', 'y_c')}


def check_limits(refs: list[Reference], limits: PathLimits = LIMITS) -> None:
    """Assert every limit of ``limits`` on the sampled reference (finite differences)."""
    a = arrays(refs)
    v, w = a['v'], a['omega']
    assert np.max(v) <= limits.speed_mps * (1 + 1e-9)
    assert np.min(v) >= -limits.reverse_speed_mps * (1 + 1e-9)
    assert np.max(np.abs(w)) <= limits.omega_radps * SLACK
    assert np.max(np.abs(v * w)) <= limits.centripetal_mps2 * SLACK
    # speeding up within accel_mps2, slowing down within decel_mps2, either direction
    d_speed = np.diff(np.abs(v)) / STEP_S
    assert np.max(d_speed) <= limits.accel_mps2 * SLACK
    assert np.min(d_speed) >= -limits.decel_mps2 * SLACK
    assert np.max(np.abs(np.diff(w))) / STEP_S <= limits.alpha_radps2 * SLACK


def check_continuous(refs: list[Reference]) -> None:
    """Assert position, heading and velocities move by at most what the limits allow a step."""
    a = arrays(refs)
    speed = LIMITS.speed_mps + A_M * LIMITS.omega_radps
    assert np.max(np.hypot(np.diff(a['x']), np.diff(a['y']))) <= speed * STEP_S * SLACK
    heading = np.abs(np.diff(np.unwrap(a['theta'])))
    assert np.max(heading) <= LIMITS.omega_radps * STEP_S * SLACK
    # the C point moves as a unicycle driven by (v, omega): x_dot = v cos theta
    theta = np.unwrap(a['theta'])
    mid_v = 0.5 * (a['v'][1:] + a['v'][:-1])
    mid_theta = 0.5 * (theta[1:] + theta[:-1])
    dx = np.diff(a['x_c']) / STEP_S - mid_v * np.cos(mid_theta)
    dy = np.diff(a['y_c']) / STEP_S - mid_v * np.sin(mid_theta)
    assert np.max(np.hypot(dx, dy)) < 2e-3


def test_a_smooth_path_gives_a_continuous_reference_within_the_limits():
    points = sine_path()
    ref = PathReference(poses_from_points(points), A_M, LIMITS)
    refs = sampled(ref)
    check_limits(refs)
    check_continuous(refs)
    a = arrays(refs)
    # the C point follows the path: within 5 mm of the planner's polyline
    assert polyline_distance(np.array(points), np.column_stack([a['x_c'], a['y_c']])).max() \
        < 0.005
    # and it drives at the speed limit where the path allows
    assert np.max(a['v']) == pytest.approx(LIMITS.speed_mps)
    # G is a_m ahead of C
    assert np.allclose(np.hypot(a['x'] - a['x_c'], a['y'] - a['y_c']), A_M)


def test_curvature_is_continuous_so_omega_is():
    ref = PathReference(poses_from_points(sine_path()), A_M, LIMITS)
    a = arrays(sampled(ref, 0.001))
    moving = np.abs(a['v']) > 0.05
    kappa = a['omega'][moving] / a['v'][moving]
    # curvature per millimetre of travel changes by far less than its range
    assert np.max(np.abs(np.diff(kappa))) < 1e-3
    assert np.ptp(kappa) > 0.3


def test_tight_curvature_slows_for_omega_and_centripetal_limits():
    # a quarter circle of radius 0.5 m: omega at 0.5 m/s would be 1 rad/s > 0.8
    points = [[0.5 * math.sin(a), 0.5 - 0.5 * math.cos(a)]
              for a in np.linspace(0.0, math.pi / 2, 30)]
    points = [[-1.0, 0.0], [-0.5, 0.0]] + points + [[0.5, 1.0], [0.5, 1.5]]
    limits = PathLimits(centripetal_mps2=0.3)
    ref = PathReference(poses_from_points(points), A_M, limits)
    refs = sampled(ref)
    check_limits(refs, limits)
    a = arrays(refs)
    on_arc = np.abs(a['omega']) > 0.3
    assert np.max(a['v'][on_arc]) < limits.speed_mps   # slowed down on the arc


def test_the_reference_stops_at_the_end_and_holds():
    points = sine_path()
    ref = PathReference(poses_from_points(points), A_M, LIMITS)
    end = ref.sample(ref.duration_s)
    later = ref.sample(ref.duration_s + 5.0)
    assert (end.v, end.omega) == (0.0, 0.0)
    assert (later.x_c, later.y_c) == (end.x_c, end.y_c)
    assert math.hypot(end.x_c - points[-1][0], end.y_c - points[-1][1]) < 1e-9
    # it arrives slowing down within the deceleration limit, not by a step
    before = ref.sample(ref.duration_s - CONTROL_PERIOD_S)
    assert 0.0 < before.v <= LIMITS.decel_mps2 * CONTROL_PERIOD_S * SLACK


def test_poses_facing_backwards_are_driven_in_reverse_through_a_cusp():
    forward = [[x, 0.0, 0.0] for x in np.arange(0.0, 2.0 + 1e-9, 0.1)]
    # then back up along an arc of radius 2 m curving to the left, the chair facing away
    # from the direction of travel (yaw = the arc's travel direction + pi)
    back = []
    for k in range(1, 16):
        angle = 0.05 * k   # travel direction pi - angle
        back.append([2.0 - 2.0 * math.sin(angle), 2.0 - 2.0 * math.cos(angle), -angle])
    ref = PathReference(poses_from_points(forward + back), A_M, LIMITS)
    refs = sampled(ref)
    check_limits(refs)
    check_continuous(refs)
    a = arrays(refs)
    assert np.max(a['v']) > 0.4 and np.min(a['v']) < -0.25
    # at the cusp the reference is at rest at the cusp point
    cusp = np.argmin(np.hypot(a['x_c'] - 2.0, a['y_c']))
    assert abs(a['v'][cusp]) < 0.02
    # while reversing the chair faces as the poses say (away from its direction of travel)
    reversing = a['v'] < -0.1
    table = ([forward[-1]] + back)[::-1]
    yaw_on_path = np.interp(a['x_c'][reversing], [p[0] for p in table], [p[2] for p in table])
    assert np.max(np.abs(a['theta'][reversing] - yaw_on_path)) < 0.02
    end = ref.sample(ref.duration_s)
    assert math.hypot(end.x_c - back[-1][0], end.y_c - back[-1][1]) < 1e-9


def test_reversing_can_be_refused():
    points = [[0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]]
    with pytest.raises(TrajectoryError, match='backwards'):
        PathReference(poses_from_points(points), A_M, LIMITS, allow_reverse=False)
    ref = PathReference(poses_from_points(points), A_M, LIMITS)
    assert min(r.v for r in sampled(ref)) == pytest.approx(-LIMITS.reverse_speed_mps)


def test_a_start_off_the_path_heading_turns_in_place_first():
    start = Reference(0.0, A_M, 0.0, 0.0, 0.0, 0.0, x_c=0.0, y_c=0.0)
    ref = PathReference(poses_from_points([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]]), A_M, LIMITS,
                        start=start)
    refs = sampled(ref)
    check_limits(refs)
    check_continuous(refs)
    first = ref.sample(0.0)
    assert (first.x, first.y, first.theta) == pytest.approx((start.x, start.y, 0.0))
    assert ref.sample(ref.duration_s).theta == pytest.approx(math.pi / 2, abs=1e-6)


@pytest.mark.parametrize('switch_s', [2.0, 5.0, 8.0])
def test_a_replan_while_running_joins_without_a_jump(switch_s):
    old = PathReference(poses_from_points(sine_path()), A_M, LIMITS)
    current = old.sample(switch_s)
    assert current.v > 0.3
    # the planner's new path from near the chair: shifted left downstream
    new_points = [[x, y + 0.3 * (1.0 - math.cos(min(max(x - current.x_c - 1.0, 0.0), 2.0)))]
                  for x, y in sine_path()]
    new = PathReference(poses_from_points(new_points), A_M, LIMITS, start=current)
    first = new.sample(0.0)
    for name in ('x', 'y', 'theta', 'v', 'omega', 'x_c', 'y_c'):
        assert getattr(first, name) == pytest.approx(getattr(current, name), abs=1e-9), name
    # the reference around the switch: the old one before it, the new one after it
    before = [old.sample(switch_s - k * STEP_S) for k in range(50, 0, -1)]
    joined = before + sampled(new)
    v = np.array([r.v for r in joined])
    # no velocity step larger than one control period's acceleration limit
    steps = np.array([r.v for r in joined[::10]])
    assert np.max(np.abs(np.diff(steps))) <= LIMITS.decel_mps2 * CONTROL_PERIOD_S * SLACK
    assert np.max(np.abs(np.diff(v))) / STEP_S <= LIMITS.decel_mps2 * SLACK
    check_continuous(joined)
    end = new.sample(new.duration_s)
    assert math.hypot(end.x_c - new_points[-1][0], end.y_c - new_points[-1][1]) < 1e-9


def test_a_replan_the_other_way_brakes_first_then_turns():
    old = PathReference(poses_from_points(sine_path()), A_M, LIMITS)
    current = old.sample(5.0)
    back = [[x, 0.0, math.pi] for x in np.arange(3.0, -1.0, -0.1)]
    new = PathReference(poses_from_points(back), A_M, LIMITS, start=current)
    refs = [old.sample(5.0 - k * STEP_S) for k in range(50, 0, -1)] + sampled(new)
    check_limits(refs)
    check_continuous(refs)
    a = arrays(refs)
    assert np.min(a['v']) >= 0.0   # never backwards: it brakes, turns, drives forward
    assert new.sample(new.duration_s).theta == pytest.approx(math.pi, abs=1e-6) or \
        new.sample(new.duration_s).theta == pytest.approx(-math.pi, abs=1e-6)


def test_sample_waypoints_file_loads_and_is_followed(tmp_path):
    poses = load_waypoints(CONFIG / 'paths' / 'waypoints_sample.yaml')
    ref = PathReference(poses, A_M, LIMITS)
    refs = sampled(ref)
    check_limits(refs)
    check_continuous(refs)
    a = arrays(refs)
    polyline = np.array([(p.x, p.y) for p in poses])
    assert polyline_distance(polyline, np.column_stack([a['x_c'], a['y_c']])).max() < 0.01


@pytest.mark.parametrize('text, match', [
    ('[[0, 0]]', 'at least 2'),
    ('[[0, 0], [1]]', 'point 1'),
    ('[[0, 0], [1, a]]', 'point 1'),
    ('{a: 1}', 'list'),
    (': :', 'cannot read'),
])
def test_bad_waypoint_files_name_the_problem(tmp_path, text, match):
    path = tmp_path / 'w.yaml'
    path.write_text(text)
    with pytest.raises(TrajectoryError, match=match):
        load_waypoints(path)
    with pytest.raises(TrajectoryError, match='cannot read'):
        load_waypoints(tmp_path / 'missing.yaml')


def test_polyline_distance():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    q = np.array([[0.5, 0.2], [2.0, 0.5], [-1.0, 0.0], [1.0, 0.5]])
    assert polyline_distance(line, q) == pytest.approx([0.2, 1.0, 1.0, 0.0])


# -- the bounds of a plan (issue 15, item 7) ---------------------------------------------------

def test_orientations_become_yaws_and_an_unset_one_none():
    half = math.sqrt(0.5)
    poses = poses_from_orientations(np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0]]),
                                    np.array([[0.0, 0.0, half, half], [0.0, 0.0, 0.0, 0.0]]))
    assert poses[0].yaw == pytest.approx(math.pi / 2) and poses[1].yaw is None
    assert (poses[1].x, poses[1].y) == (1.0, 2.0)


@pytest.mark.parametrize('q, reason', [((0.0, 0.0, math.nan, math.nan), 'not_a_rotation'),
                                       ((0.0, 0.0, math.inf, 1.0), 'not_a_rotation'),
                                       ((0.0, 0.0, 1.0, 1.0), 'not_a_rotation')])
def test_an_orientation_that_is_no_rotation_is_refused_naming_the_pose(q, reason):
    quaternions = np.array([[0.0, 0.0, 0.0, 1.0]] * 4)
    quaternions[2] = q
    with pytest.raises(PlanError, match='pose 2') as err:
        poses_from_orientations(np.zeros((4, 3)), quaternions)
    assert err.value.reason == reason


def test_a_position_that_is_not_finite_is_refused_naming_the_pose():
    positions = np.zeros((4, 3))
    positions[1, 2] = math.nan  # z is not used, but a NaN there is a broken message
    with pytest.raises(PlanError, match='pose 1') as err:
        poses_from_orientations(positions, np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)))
    assert err.value.reason == 'nonfinite'


def test_the_number_of_poses_is_checked_before_anything_else():
    with pytest.raises(PlanError, match=f'at most {MAX_PLAN_POSES}') as err:
        poses_from_orientations(np.zeros((MAX_PLAN_POSES + 1, 3)), np.zeros((1, 4)))
    assert err.value.reason == 'too_many_poses'
    check_plan_size(MAX_PLAN_POSES)


def test_a_plan_at_the_bounds_is_followed_and_one_past_them_refused():
    # the largest extent: a short path at the edge of the frame
    edge = MAX_PLAN_EXTENT_M - 1.0
    PathReference(poses_from_points([[edge - 2.0, 0.0], [edge, 0.0]]), A_M, LIMITS)
    with pytest.raises(PlanError) as err:
        PathReference(poses_from_points([[edge, 0.0], [edge + 2.0, 0.0]]), A_M, LIMITS)
    assert err.value.reason == 'extent'
    # the longest path, from the chair's reference
    start = Reference(0.0, A_M, 0.0, 0.0, 0.0, 0.0, x_c=0.0, y_c=0.0)
    check_plan(poses_from_points([[1.0, 0.0], [MAX_PLAN_LENGTH_M, 0.0]]), (0.0, 0.0))
    with pytest.raises(PlanError) as err:
        PathReference(poses_from_points([[1.0, 0.0], [MAX_PLAN_LENGTH_M + 0.5, 0.0]]), A_M,
                      LIMITS, start=start)
    assert err.value.reason == 'too_long'


def test_sample_many_is_sample_to_rounding():
    points = sine_path()
    start = Reference(0.0, 0.3, 0.1, 0.4, 0.3, 0.2, x_c=0.05, y_c=0.0)
    for ref in (PathReference(poses_from_points(points), A_M, LIMITS),
                PathReference(poses_from_points([[0.0, 0.0], [0.0, 2.0], [-1.0, 3.0]]), A_M,
                              LIMITS),   # a turn in place first
                PathReference(poses_from_points(points), A_M, LIMITS, start=start)):
        times = np.linspace(-1.0, ref.duration_s + 1.0, 257)
        many = ref.sample_many(times)
        assert len(many) == len(times)
        for t, got in zip(times, many):
            want = ref.sample(float(t))
            assert got.t == want.t
            np.testing.assert_allclose([got.x, got.y, got.x_c, got.y_c, got.v, got.omega,
                                        got.v_dot, got.omega_dot],
                                       [want.x, want.y, want.x_c, want.y_c, want.v, want.omega,
                                        want.v_dot, want.omega_dot], rtol=0, atol=1e-12)
            assert abs(math.remainder(got.theta - want.theta, 2 * math.pi)) < 1e-12


# -- the path as a corridor (issue 18) ------------------------------------------------------

def dense(corners: list[tuple[float, float]], step_m: float = 0.1) -> list[list[float]]:
    """Return the polyline through ``corners`` with a point every ``step_m`` (a grid planner)."""
    points = [list(corners[0])]
    for (ax, ay), (bx, by) in zip(corners, corners[1:]):
        n = max(1, round(math.hypot(bx - ax, by - ay) / step_m))
        points += [[ax + (bx - ax) * i / n, ay + (by - ay) * i / n] for i in range(1, n + 1)]
    return points


def with_chord_yaws(points: list[list[float]]) -> list[list[float]]:
    """Return ``points`` with the yaw of the chord each starts (the last: the last chord's)."""
    out = []
    for i, (x, y) in enumerate(points):
        (ax, ay), (bx, by) = (points[i], points[i + 1]) if i + 1 < len(points) else \
            (points[i - 1], points[i])
        out.append([x, y, math.atan2(by - ay, bx - ax)])
    return out


SHARP_PATHS = {
    'right angle': dense([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)]),
    'right angle, hand-written': [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]],
    'square hairpin': dense([(0.0, 0.0), (2.5, 0.0), (2.5, 0.6), (0.0, 0.6)]),
    'acute hairpin': with_chord_yaws([[0.0, 0.0], [2.5, 0.0], [0.0, 0.8]]),
    'zig-zag': [[0.0, 0.0], [1.0, 0.6], [2.0, 0.0], [3.0, 0.6], [4.0, 0.0], [5.0, 0.6]],
    'sharp zig-zag': dense([(0.0, 0.0), (1.0, 1.0), (2.0, 0.0), (3.0, 1.0), (4.0, 0.0)]),
    'tight zig-zag': [[0.0, 0.0], [0.3, 0.3], [0.6, 0.0], [0.9, 0.3], [1.2, 0.0]],
}


def c_distance(ref: PathReference, points: list[list[float]]) -> np.ndarray:
    """Return the distance of the reference's C point from the polyline, every 5 ms [m]."""
    refs = ref.sample_many(np.arange(0.0, ref.duration_s + 0.5, 0.005).tolist())
    xy = np.array([(r.x_c, r.y_c) for r in refs])
    return polyline_distance(np.array(points)[:, :2], xy)


@pytest.mark.parametrize('yaws', [False, True])
@pytest.mark.parametrize('name', list(SHARP_PATHS))
@pytest.mark.parametrize('tolerance_m', [0.02, 0.05])
def test_the_reference_of_a_sharp_cornered_path_stays_in_its_corridor(name, yaws, tolerance_m):
    points = SHARP_PATHS[name]
    if yaws and len(points[0]) == 2:
        points = with_chord_yaws(points)
    ref = PathReference(poses_from_points(points), A_M, LIMITS, tolerance_m=tolerance_m,
                        allow_reverse=False)
    distance = c_distance(ref, points)
    assert np.max(distance) <= tolerance_m
    assert ref.corridor_m <= tolerance_m
    refs = sampled(ref)
    check_limits(refs)
    check_continuous(refs)
    assert min(r.v for r in refs) >= 0.0   # forwards throughout: corners are turned on the spot
    end = ref.sample(ref.duration_s)
    assert math.hypot(end.x_c - points[-1][0], end.y_c - points[-1][1]) < 1e-9


def test_a_sharp_corner_is_a_stop_and_a_turn_on_the_spot_at_the_corner():
    points = SHARP_PATHS['right angle']
    ref = PathReference(poses_from_points(points), A_M, LIMITS)
    assert ref.corner_stops == 1
    a = arrays(sampled(ref))
    turning = (np.abs(a['v']) < 1e-9) & (np.abs(a['omega']) > 0.1)
    assert np.any(turning)
    # it turns where the corner is, by the corner's angle, at rest
    assert np.max(np.hypot(a['x_c'][turning] - 2.0, a['y_c'][turning])) < 1e-9
    assert np.ptp(np.unwrap(a['theta'])) == pytest.approx(math.pi / 2, abs=1e-6)
    # the old reference: a spline through the corner that left the path by 7.7 cm
    assert np.max(c_distance(ref, points)) < 1e-6


def test_a_right_angle_without_yaws_is_no_cusp_whatever_the_rounding():
    ref = PathReference(poses_from_points(SHARP_PATHS['right angle']), A_M, LIMITS)
    assert min(r.v for r in sampled(ref)) >= 0.0


def test_a_wide_tolerance_rounds_a_gentle_corner_without_stopping():
    points = dense([(0.0, 0.0), (2.0, 0.0), (4.0, 0.5)])   # a 14 degree corner
    ref = PathReference(poses_from_points(points), A_M, LIMITS, tolerance_m=0.05)
    assert ref.corner_stops == 0
    middle = [r for r in sampled(ref) if 2.0 < r.t < ref.duration_s - 2.0]
    # slower for the curvature (0.23 m/s), but no stop at the corner
    assert min(abs(r.v) for r in middle) > 0.2
    assert np.max(c_distance(ref, points)) <= 0.5 * 0.05   # rounded within half of it


def test_a_yaw_at_the_end_that_the_corridor_cannot_reach_is_turned_on_the_spot():
    points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, math.pi / 2]]
    ref = PathReference(poses_from_points(points), A_M, LIMITS)
    assert np.max(c_distance(ref, points)) <= 0.05
    end = ref.sample(ref.duration_s)
    assert end.theta == pytest.approx(math.pi / 2, abs=1e-9)
    assert (end.x_c, end.y_c) == pytest.approx((2.0, 0.0), abs=1e-9)


def test_without_reversing_a_cusp_of_a_path_without_yaws_is_turned_on_the_spot():
    points = [[0.0, 0.0], [2.0, 0.0], [0.0, 0.5]]   # 166 degrees
    ref = PathReference(poses_from_points(points), A_M, LIMITS, allow_reverse=False)
    assert ref.corner_stops == 1 and min(r.v for r in sampled(ref)) >= 0.0
    assert np.max(c_distance(ref, points)) <= 0.05
    # with reversing allowed it stays a cusp: backwards after it, as before
    assert min(r.v for r in sampled(PathReference(poses_from_points(points), A_M,
                                                  LIMITS))) < -0.1


def test_a_tolerance_must_be_positive():
    with pytest.raises(TrajectoryError, match='tolerance_m'):
        PathReference(poses_from_points([[0.0, 0.0], [1.0, 0.0]]), A_M, LIMITS, tolerance_m=0.0)


def test_transform_poses_rotates_then_shifts_and_keeps_a_missing_yaw():
    out = transform_poses([PathPose(1.0, 0.0, 0.0), PathPose(0.0, 2.0, None),
                           PathPose(0.0, 0.0, 3.0)], 10.0, -1.0, math.pi / 2)
    assert (out[0].x, out[0].y, out[0].yaw) == (pytest.approx(10.0), pytest.approx(0.0),
                                                pytest.approx(math.pi / 2))
    assert (out[1].x, out[1].y, out[1].yaw) == (pytest.approx(8.0), pytest.approx(-1.0), None)
    assert out[2].yaw == pytest.approx(3.0 + math.pi / 2 - 2.0 * math.pi)  # wrapped

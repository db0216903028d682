"""The trajectory publisher's rules without ROS (core.reference_publisher), on a fake clock."""

from __future__ import annotations

import math

import pytest

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.path_reference import PathPose, PathReference
from wheelchair_control.core.reference_publisher import (LogLevel, ReferencePublisherCore,
                                                         State)

S = 1_000_000_000  # one second [ns]
#: The clocks of the tests: the node clock (stamps) and the trajectory's time base [ns].
CLOCK0_NS = 1_700_000_000 * S
BASE0_NS = 5 * S


def values(**overrides):
    raw = {'trajectory.type': 'line', 'trajectory.speed_mps': 0.5,
           'trajectory.length_m': 2.0, 'wait_for_start': True, 'pause.ramp_s': 0.4}
    raw.update(overrides)
    return TRAJECTORY_PUBLISHER.resolve(raw)


def core(**overrides) -> ReferencePublisherCore:
    return ReferencePublisherCore(values(**overrides))


def at(s: float) -> tuple[int, int]:
    """Return (clock_ns, trajectory_ns) ``s`` seconds into a test."""
    return CLOCK0_NS + round(s * S), BASE0_NS + round(s * S)


def straight(x0: float, x1: float, n: int = 11, y: float = 0.0) -> list[PathPose]:
    return [PathPose(x0 + (x1 - x0) * i / (n - 1), y) for i in range(n)]


def test_waiting_publishes_nothing_until_start_then_the_first_reference_at_once():
    c = core()
    assert c.tick(*at(0.0)).references == () and c.state is State.WAITING
    out = c.start(*at(1.0))
    assert out.success and out.rephase and c.state is State.RUNNING
    assert [ref.t for ref in out.references] == [0.0]
    assert out.logs == ((LogLevel.INFO, 'trajectory started (4.00 s)'),)
    ref = c.tick(*at(2.0)).references[-1]
    assert ref.t == pytest.approx(1.0) and ref.v == pytest.approx(0.5)
    assert not c.start(*at(2.0)).success  # already running


def test_no_clock_yet_starts_nothing():
    c = core(wait_for_start=False)
    assert c.tick(0, BASE0_NS).references == () and c.state is State.WAITING
    assert c.start(0, BASE0_NS).message == 'no clock yet'


def test_without_wait_for_start_the_first_tick_with_a_clock_starts():
    c = core(wait_for_start=False)
    out = c.tick(*at(0.0))
    assert c.state is State.RUNNING and out.rephase
    # the start's reference, then the tick's: the same instant
    assert [ref.t for ref in out.references] == [0.0, 0.0]


def test_stop_holds_at_rest_and_start_resumes_from_there():
    c = core()
    c.start(*at(0.0))
    out = c.stop(at(1.0)[1])
    assert out.success and c.state is State.STOPPED and out.message == 'stopped at t = 1.000 s'
    held = c.tick(*at(3.0)).references[-1]
    assert held.v == 0.0 and held.x_c == pytest.approx(0.5)
    c.start(*at(3.0))
    assert c.tick(*at(3.5)).references[-1].t == pytest.approx(1.5)
    assert not core().stop(at(0.0)[1]).success  # waiting: nothing to stop


def test_the_end_is_held_and_reported_once():
    c = core()
    c.start(*at(0.0))
    out = c.tick(*at(4.5))
    assert out.finished is True and c.finished
    assert out.logs == ((LogLevel.INFO, 'trajectory finished at t = 4.500 s'),)
    again = c.tick(*at(5.0))
    assert again.finished is None and again.references[-1].v == 0.0
    assert again.references[-1].x_c == pytest.approx(2.0)


def test_pause_slows_along_the_path_and_start_ramps_up_again():
    c = core()
    c.start(*at(0.0))
    assert c.pause(at(1.0)[1]).success and c.state is State.PAUSED
    speeds = [c.tick(*at(1.0 + 0.1 * k)).references[-1].v for k in range(8)]
    assert speeds == sorted(speeds, reverse=True) and speeds[-1] == 0.0 and speeds[2] > 0.0
    assert not c.pause(at(2.0)[1]).success
    out = c.start(*at(2.0))
    assert out.success and out.message == 'resuming over 0.4 s' and not out.rephase
    assert c.tick(*at(2.5)).references[-1].v == pytest.approx(0.5)


def test_reset_rebuilds_from_the_values_and_waits_again():
    c = core()
    c.start(*at(0.0))
    out = c.reset(values(**{'trajectory.length_m': 3.0}))
    assert out.path_changed and out.finished is False and c.state is State.WAITING
    assert c.trajectory.duration_s == pytest.approx(6.0)


def test_reset_to_a_bad_waypoints_file_names_the_parameter(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('[[0, 0], [1]]\n')
    with pytest.raises(ConfigError, match='path.waypoints_file'):
        core().reset(values(**{'path.waypoints_file': str(bad)}))


def test_a_plan_while_waiting_replaces_the_trajectory():
    c = core()
    out = c.on_plan(straight(0.0, 3.0), at(0.0)[1])
    assert out.success and out.path_changed and c.plans == 1
    assert isinstance(c.trajectory, PathReference) and c.state is State.WAITING


def test_a_plan_while_running_joins_the_current_reference():
    c = core(**{'trajectory.length_m': 10.0})
    c.start(*at(0.0))
    before = c.tick(*at(2.0)).references[-1]
    out = c.on_plan(straight(0.0, 6.0, n=31), at(2.0)[1])
    assert out.success and c.state is State.RUNNING
    after = c.tick(*at(2.0)).references[-1]
    assert (after.x, after.y, after.v) == pytest.approx((before.x, before.y, before.v))


def test_a_plan_after_the_end_starts_from_where_the_reference_stands():
    c = core()
    c.start(*at(0.0))
    c.tick(*at(5.0))
    out = c.on_plan(straight(2.0, 4.0), at(6.0)[1])
    assert out.finished is False and c.state is State.RUNNING
    assert c.tick(*at(6.0)).references[-1].x_c == pytest.approx(2.0)


def test_a_plan_while_paused_waits_for_start():
    c = core(**{'trajectory.length_m': 10.0})
    c.start(*at(0.0))
    c.pause(at(1.0)[1])
    out = c.on_plan(straight(0.0, 6.0, n=31), at(1.5)[1])
    assert out.success and c.plans == 0 and c.state is State.PAUSED
    resumed = c.start(*at(3.0))
    assert resumed.message == 'resuming on plan 1' and resumed.path_changed
    assert c.tick(*at(3.0)).references[-1].v == pytest.approx(0.0, abs=1e-9)


def test_a_plan_in_another_frame_or_too_short_is_refused_and_nothing_changes():
    c = core()
    trajectory = c.trajectory
    out = c.on_plan(straight(0.0, 3.0), at(0.0)[1], frame_id='map')
    assert not out.success and out.logs[0][0] is LogLevel.WARN and 'map' in out.message
    assert not c.on_plan([PathPose(0.0, 0.0)], at(0.0)[1]).success
    assert c.on_plan(straight(0.0, 3.0), at(0.0)[1], frame_id='/odom').success
    assert c.trajectory is not trajectory


def test_a_plan_that_cannot_be_followed_is_refused_with_the_reason():
    c = core(**{'path.allow_reverse': False})
    trajectory = c.trajectory
    out = c.on_plan([PathPose(0.0, 0.0, math.pi), PathPose(1.0, 0.0, math.pi)], at(0.0)[1])
    assert not out.success and 'reversing is off' in out.message
    assert c.trajectory is trajectory and c.plans == 0


# -- plan validation (issue 15, item 7): a plan that cannot be a path is refused, kept out ------

def line_poses(n: int, step_m: float = 0.05) -> list[PathPose]:
    return [PathPose(i * step_m, 0.0) for i in range(n)]


#: The counter of each refusal.
REASONS = {'nan_yaw': 'nonfinite', 'inf_yaw': 'nonfinite', 'nan_x': 'nonfinite',
           'inf_y': 'nonfinite', 'huge_coordinates': 'extent',
           'far_from_the_chair': 'far_from_the_chair', 'too_many_poses': 'too_many_poses',
           'too_long': 'too_long'}


@pytest.mark.parametrize('case', ['nan_yaw', 'inf_yaw', 'nan_x', 'inf_y', 'huge_coordinates',
                                  'far_from_the_chair', 'too_many_poses', 'too_long'])
def test_a_plan_that_is_not_a_bounded_path_is_refused_and_the_trajectory_kept(case):
    n = {'too_many_poses': 100_000}.get(case, 10)
    poses = line_poses(n)
    if case == 'nan_yaw':
        poses[3] = PathPose(poses[3].x, 0.0, math.nan)
    elif case == 'inf_yaw':
        poses[0] = PathPose(0.0, 0.0, math.inf)
    elif case == 'nan_x':
        poses[5] = PathPose(math.nan, 0.0)
    elif case == 'inf_y':
        poses[5] = PathPose(poses[5].x, -math.inf)
    elif case == 'huge_coordinates':
        poses = [PathPose(0.0, 0.0), PathPose(1e12, 0.0), PathPose(1e12, 1e12)]
    elif case == 'far_from_the_chair':
        poses = [PathPose(4000.0, 0.0), PathPose(4001.0, 0.0)]
    elif case == 'too_long':
        poses = [PathPose(0.0, 0.0), PathPose(900.0, 0.0), PathPose(900.0, 900.0)]
    # the distance from the chair is known once the reference stands somewhere
    for state in ('running',) if case == 'far_from_the_chair' else ('waiting', 'running'):
        c = core(**{'trajectory.length_m': 10.0})
        if state == 'running':
            c.start(*at(0.0))
            c.tick(*at(1.0))
        trajectory = c.trajectory
        out = c.on_plan(poses, at(1.0)[1])
        assert not out.success, (case, state)
        assert c.trajectory is trajectory and c.plans == 0
        assert out.logs and out.logs[0][0] is LogLevel.WARN and 'plan refused' in out.message
        counts = c.counters()
        assert counts['plans_refused'] == counts['plans_received'] == 1
        assert counts[f'plans_refused.{REASONS[case]}'] == 1
        assert sum(v for k, v in counts.items() if k.startswith('plans_refused.')) == 1
        assert c.last_refusal == out.message
        if state == 'running':
            assert c.state is State.RUNNING
            assert c.tick(*at(1.1)).references[-1].v == pytest.approx(0.5)

"""The trajectory publisher's rules without ROS (core.reference_publisher), on a fake clock."""

from __future__ import annotations

import math

import pytest

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.path_reference import PathPose, PathReference
from wheelchair_control.core.reference_publisher import (build_plan, LogLevel,
                                                         MAX_REFERENCE_PATH_POSES, path_times,
                                                         PLAN_JOIN_ATTEMPTS, plan_lookahead_ns,
                                                         ReferencePublisherCore, State)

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


def test_a_plan_after_the_end_starts_from_where_the_chair_is():
    """Issue 17 item 3: the chair stopped 1.99 m from the reference, and nothing re-anchored it."""
    c = core()
    c.start(*at(0.0))
    c.tick(*at(5.0))  # the reference ended at x_c = 2.0
    c.note_chair_pose(0.5, 0.3, 0.2, at(5.8)[1])  # the chair stopped short of it, turned
    out = c.on_plan(straight(0.5, 3.0), at(6.0)[1])
    assert out.success and c.state is State.RUNNING
    first = c.tick(*at(6.0)).references[-1]
    assert (first.x_c, first.y_c, first.theta) == pytest.approx((0.5, 0.3, 0.2))
    assert first.v == pytest.approx(0.0, abs=1e-9)


def test_a_stale_chair_pose_leaves_the_start_at_the_reference():
    c = core()
    c.start(*at(0.0))
    c.tick(*at(5.0))
    c.note_chair_pose(0.5, 0.3, 0.2, at(4.0)[1])  # 2 s old at the plan
    c.note_chair_pose(math.nan, 0.0, 0.0, at(6.0)[1])  # not a pose: ignored
    c.on_plan(straight(2.0, 4.0), at(6.0)[1])
    assert c.tick(*at(6.0)).references[-1].x_c == pytest.approx(2.0)


def test_a_plan_while_waiting_or_with_the_chair_on_the_reference_starts_as_before():
    c = core()
    c.note_chair_pose(-0.4, 0.1, 0.0, at(0.0)[1])
    c.on_plan(straight(0.0, 3.0), at(0.0)[1])
    c.start(*at(0.1))
    assert c.tick(*at(0.1)).references[-1].x_c == pytest.approx(0.0)
    d = core()
    d.start(*at(0.0))
    d.tick(*at(5.0))
    d.note_chair_pose(2.03, 0.0, 0.0, at(5.9)[1])  # within path.tolerance_m of the end
    d.on_plan(straight(2.0, 4.0), at(6.0)[1])
    assert d.tick(*at(6.0)).references[-1].x_c == pytest.approx(2.0)


def test_a_plan_while_running_still_joins_the_reference_not_the_chair():
    c = core(**{'trajectory.length_m': 10.0})
    c.start(*at(0.0))
    before = c.tick(*at(2.0)).references[-1]
    c.note_chair_pose(before.x_c - 0.1, 0.05, 0.0, at(2.0)[1])  # tracking, a little behind
    c.on_plan(straight(0.0, 6.0, n=31), at(2.0)[1])
    after = c.tick(*at(2.0)).references[-1]
    assert (after.x, after.y, after.v) == pytest.approx((before.x, before.y, before.v))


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


# -- plans built elsewhere (issue 15, item 7: off the executor) ---------------------------------

TICK_S = 0.1


def async_core(**overrides) -> ReferencePublisherCore:
    return ReferencePublisherCore(values(**{'trajectory.length_m': 20.0, **overrides}),
                                  build_inline=False)


def ticks(c: ReferencePublisherCore, t0: float, t1: float) -> list:
    """Tick every TICK_S from t0 up to t1 (excluded); return the references."""
    refs = []
    k = 0
    while t0 + k * TICK_S < t1 - 1e-9:
        refs.extend(c.tick(*at(t0 + k * TICK_S)).references)
        k += 1
    return refs


def bend(x0: float = 0.0) -> list[PathPose]:
    """Return a path along x that bends left after 2 m (so that a wrong join shows)."""
    return [PathPose(x0 + 0.25 * i, 0.0 if i < 8 else 0.05 * (i - 8) ** 2) for i in range(40)]


def running_pair():
    """Return an async core and an inline twin, both running the same line since t = 0."""
    a, b = async_core(), core(**{'trajectory.length_m': 20.0})
    for c in (a, b):
        c.start(*at(0.0))
    return a, b


def test_a_plan_built_before_its_switch_time_takes_over_there_as_a_join_at_once_would():
    a, b = running_pair()
    ticks(a, 0.1, 2.05)
    requested = a.follow_plan(bend(), at(2.0)[1]).plan_request
    assert requested is not None and requested.switch_ns == at(2.0)[1] + plan_lookahead_ns(40)
    ticks(a, 2.1, 2.25)
    staged = a.accept_plan(build_plan(requested), at(2.2)[1])
    assert staged.success and 'takes over' in staged.message and a.plans == 0
    switch_s = (requested.switch_ns - BASE0_NS) / S
    # the twin gets the same plan, inline, exactly at the switch time
    b.follow_plan(bend(), requested.switch_ns)
    after = [switch_s + TICK_S * k for k in range(1, 30)]
    old = ticks(a, 2.3, switch_s)
    assert a.plans == 0 and all(r.y == pytest.approx(0.0) for r in old)
    refs_a = [a.tick(*at(t)).references[-1] for t in after]
    refs_b = [b.tick(*at(t)).references[-1] for t in after]
    assert a.plans == 1 and refs_a == refs_b
    assert max(r.y for r in refs_a) > 0.01  # it took the bend


def test_a_plan_built_after_its_switch_time_still_switches_there_if_nothing_later_went_out():
    a, b = running_pair()
    requested = a.follow_plan(bend(), at(1.0)[1]).plan_request
    switch_ns = requested.switch_ns
    # the publisher was held up: no tick between the request and now, past the switch
    late_s = (switch_ns - BASE0_NS) / S + 0.3
    assert a.accept_plan(build_plan(requested), at(late_s)[1]).path_changed and a.plans == 1
    b.follow_plan(bend(), switch_ns)
    assert a.tick(*at(late_s)).references == b.tick(*at(late_s)).references


def test_a_plan_too_late_for_its_switch_is_built_again_with_more_lookahead_then_refused():
    a, _ = running_pair()
    trajectory = a.trajectory
    requested = a.follow_plan(bend(), at(1.0)[1]).plan_request
    t = 1.0
    for attempt in range(1, PLAN_JOIN_ATTEMPTS + 1):
        t = (requested.switch_ns - BASE0_NS) / S + 0.5
        ticks(a, t - 0.2, t)   # references past the switch went out meanwhile
        out = a.accept_plan(build_plan(requested), at(t)[1])
        if attempt == PLAN_JOIN_ATTEMPTS:
            break
        again = out.plan_request
        assert again is not None and again.attempt == attempt and again.seq == requested.seq
        assert again.switch_ns - again.requested_ns > requested.switch_ns - requested.requested_ns
        requested = again
    assert not out.success and a.trajectory is trajectory
    counts = a.counters()
    assert counts['plans_refused.late'] == 1
    assert counts['plans_rebuilt'] == PLAN_JOIN_ATTEMPTS - 1


def test_a_newer_plan_supersedes_one_being_built():
    a, _ = running_pair()
    first = a.follow_plan(bend(), at(1.0)[1]).plan_request
    second = a.follow_plan(bend(1.0), at(1.1)[1]).plan_request
    dropped = a.accept_plan(build_plan(first), at(1.2)[1])
    assert not dropped.success and a.counters()['plans_superseded'] == 1
    a.accept_plan(build_plan(second), at(1.3)[1])
    ticks(a, 1.3, (second.switch_ns - BASE0_NS) / S + 0.2)
    assert a.plans == 1 and a.trajectory.poses[0].x == 1.0


def test_a_plan_waiting_for_its_switch_still_switches_and_a_newer_one_is_joined_after_it():
    a, _ = running_pair()
    first = a.follow_plan(bend(), at(1.0)[1]).plan_request
    a.accept_plan(build_plan(first), at(1.1)[1])            # waits for its switch
    second = a.follow_plan(bend(1.0), at(1.2)[1]).plan_request
    ticks(a, 1.2, (first.switch_ns - BASE0_NS) / S + 0.15)
    assert a.plans == 1                                      # the first took over
    out = a.accept_plan(build_plan(second), at(2.0)[1])      # its join no longer holds
    assert out.plan_request is not None and a.counters()['plans_rebuilt'] == 1
    assert out.plan_request.generation != second.generation


def test_stop_drops_a_plan_being_built_and_pause_keeps_it_until_start():
    a, _ = running_pair()
    requested = a.follow_plan(bend(), at(1.0)[1]).plan_request
    a.stop(at(1.1)[1])
    trajectory = a.trajectory
    assert not a.accept_plan(build_plan(requested), at(1.2)[1]).success
    assert a.trajectory is trajectory and a.state is State.STOPPED

    a, _ = running_pair()
    requested = a.follow_plan(bend(), at(1.0)[1]).plan_request
    a.pause(at(1.1)[1])
    kept = a.accept_plan(build_plan(requested), at(1.2)[1])
    assert 'kept until ~/start' in kept.message and a.plans == 0
    ticks(a, 1.2, 2.0)  # at rest after pause.ramp_s
    out = a.start(*at(2.0))
    assert out.success and out.plan_request is not None and a.state is State.PAUSED
    assert a.tick(*at(2.1)).references[-1].v == 0.0          # still at rest meanwhile
    adopted = a.accept_plan(build_plan(out.plan_request), at(2.2)[1])
    assert adopted.path_changed and a.plans == 1 and a.state is State.RUNNING
    resumed = ticks(a, 2.2, 3.5)
    assert resumed[0].v == pytest.approx(0.0, abs=1e-9) and resumed[-1].v > 0.1


def test_while_waiting_a_plan_replaces_the_trajectory_when_built_and_its_path_comes_with_it():
    a = async_core()
    requested = a.follow_plan(bend(), at(0.0)[1]).plan_request
    assert requested.switch_ns is None and requested.start is None and a.building
    built = build_plan(requested)
    out = a.accept_plan(built, at(5.0)[1])
    assert out.path_changed and a.plans == 1 and not a.building
    assert a.reference_path() is built.path and built.path[0].t == 0.0


def test_a_plan_whose_switch_comes_after_the_old_end_starts_from_the_end_without_finishing():
    a = async_core(**{'trajectory.length_m': 1.0})       # ends at t = 2 s
    a.start(*at(0.0))
    ticks(a, 0.1, 1.95)
    requested = a.follow_plan(bend(0.5), at(1.9)[1]).plan_request
    assert requested.rest and requested.start.v == 0.0
    a.accept_plan(build_plan(requested), at(1.95)[1])
    outs = [a.tick(*at(1.95 + 0.05 * k)) for k in range(1, 5)]
    assert all(out.finished is not True for out in outs) and a.plans == 1
    assert a.state is State.RUNNING


def test_a_plan_that_cannot_be_followed_comes_back_refused_and_the_trajectory_stays():
    a, _ = running_pair()
    trajectory = a.trajectory
    requested = a.request_plan(3, at(1.0)[1]).plan_request
    assert requested.poses is None
    far = [PathPose(0.0, 0.0), PathPose(600.0, 0.0), PathPose(600.0, 600.0)]
    out = a.accept_plan(build_plan(requested, far), at(1.1)[1])
    assert not out.success and a.counters()['plans_refused.too_long'] == 1
    assert a.trajectory is trajectory and a.state is State.RUNNING


def test_reference_path_has_at_most_its_bound_of_poses_and_ends_at_the_end():
    assert path_times(1.0, 0.1)[-1] == 1.0 and len(path_times(1.0, 0.1)) == 11
    times = path_times(10_000.0, 0.1)
    assert len(times) <= MAX_REFERENCE_PATH_POSES and times[-1] == 10_000.0
    assert times == sorted(times)

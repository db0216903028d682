"""trajectory_publisher on real rclpy: what a plan on ``plan`` can and cannot do to the node."""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from std_srvs.srv import Trigger
from test_node_support import DISCOVERY_TIMEOUT_S, executor_for, fresh_domain, ros_context, \
    spin_until

from wheelchair_control.core.path_reference import MAX_PLAN_LENGTH_M, MAX_PLAN_POSES
from wheelchair_control.nodes.common import reliable
from wheelchair_control.nodes.trajectory_publisher import (plan_arrays, plan_header, State,
                                                           TrajectoryPublisher)

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

RATE_HZ = 50.0
#: Share of the reference rate that must go on while a plan is built (its test).
RATE_SHARE = 0.25


class Planner(Node):
    """Publishes plans and counts the references it hears."""

    def __init__(self, **kwargs) -> None:
        super().__init__('planner', **kwargs)
        self.refs: list[Odometry] = []
        self.pub = self.create_publisher(Path, 'plan', reliable(10))
        self.create_subscription(Odometry, 'reference', self.refs.append, reliable(100))


def path_msg(points, quaternions=None, frame_id='odom') -> Path:
    msg = Path()
    msg.header.frame_id = frame_id
    for i, (x, y) in enumerate(points):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        qx, qy, qz, qw = quaternions[i] if quaternions is not None else (0.0, 0.0, 0.0, 1.0)
        q = pose.pose.orientation
        q.x, q.y, q.z, q.w = float(qx), float(qy), float(qz), float(qw)
        msg.poses.append(pose)
    return msg


def bad_plan(case: str) -> Path:
    points = [(0.1 * i, 0.0) for i in range(20)]
    quaternions = [(0.0, 0.0, 0.0, 1.0)] * len(points)
    # the last pose's yaw is the end heading of the spline (a ValueError there before the fix);
    # one in the middle decided the direction of travel (NaN: silently driven backwards)
    if case == 'nan_orientation':
        quaternions[-1] = (0.0, 0.0, math.nan, math.nan)
    elif case == 'infinite_yaw':
        quaternions[-1] = (0.0, 0.0, math.inf, 1.0)
    elif case == 'not_a_rotation':
        quaternions[10] = (0.0, 0.0, 1.0, 1.0)
    elif case == 'nan_position':
        points[7] = (math.nan, 0.0)
    elif case == 'huge_coordinates':
        points = [(0.0, 0.0), (1e12, 0.0), (1e12, 1e12)]
        quaternions = quaternions[:3]
    else:
        assert case == 'none', case  # a plan that can be followed
    return path_msg(points, quaternions)


@pytest.fixture
def context():
    with ros_context(fresh_domain()) as ctx:
        yield ctx


@pytest.mark.parametrize('case', ['nan_orientation', 'infinite_yaw', 'not_a_rotation',
                                  'nan_position', 'huge_coordinates'])
def test_a_plan_that_is_no_path_is_refused_and_the_reference_goes_on(context, case):
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter('trajectory.type', value='line'), Parameter('trajectory.speed_mps', value=0.5),
        Parameter('trajectory.length_m', value=50.0),
        Parameter('publish_rate_hz', value=RATE_HZ)])
    planner = Planner(context=context)
    executor = executor_for(context)
    executor.add_node(node)
    executor.add_node(planner)
    try:
        spin_until(executor, lambda: len(planner.refs) > 3 and node.count_subscribers('plan'),
                   DISCOVERY_TIMEOUT_S, 'references')
        trajectory = node.trajectory
        planner.pub.publish(bad_plan(case))
        # before the fix the plan's ValueError or MemoryError escaped spin_once here
        spin_until(executor, lambda: node.core.counters()['plans_refused'] >= 1,
                   DISCOVERY_TIMEOUT_S, 'the refusal')
        heard = len(planner.refs)
        spin_until(executor, lambda: len(planner.refs) > heard + 3, DISCOVERY_TIMEOUT_S,
                   'references after the refusal')
        assert node.trajectory is trajectory and node.plans == 0
        assert node.state is State.RUNNING
        assert planner.refs[-1].twist.twist.linear.x == pytest.approx(0.5)
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


def running_node(context, planner_class=None, **overrides):
    params = {'trajectory.type': 'line', 'trajectory.speed_mps': 0.5,
              'trajectory.length_m': 50.0, 'publish_rate_hz': RATE_HZ, 'pause.ramp_s': 0.5,
              **overrides}
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    planner = (planner_class or Planner)(context=context)
    executor = executor_for(context)
    executor.add_node(node)
    executor.add_node(planner)
    return node, planner, executor


def test_a_failing_reference_timer_slows_the_reference_to_a_stop_and_start_resumes(context):
    node, planner, executor = running_node(context)
    try:
        spin_until(executor, lambda: len(planner.refs) > 3, DISCOVERY_TIMEOUT_S, 'references')
        node.guard.fail_next('tick', RuntimeError('injected'))
        spin_until(executor, lambda: node.guard.total >= 1, DISCOVERY_TIMEOUT_S, 'the failure')
        assert node.state is State.PAUSED and node.core.counters()['faults'] == 1
        first = len(planner.refs)
        spin_until(executor, lambda: planner.refs[-1].twist.twist.linear.x == 0.0,
                   DISCOVERY_TIMEOUT_S, 'the reference at rest')
        speeds = [r.twist.twist.linear.x for r in planner.refs[first:]]
        assert speeds == sorted(speeds, reverse=True) and len(speeds) > 5  # slowed, no step
        start = planner.create_client(Trigger, 'trajectory_publisher/start')
        assert start.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
        future = start.call_async(Trigger.Request())
        spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, '~/start')
        assert future.result().success and node.state is State.RUNNING
        assert node.guard.failures() == {'tick': 1}
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


def test_a_failing_service_answers_false_and_changes_nothing(context):
    node, planner, executor = running_node(context, wait_for_start=True)
    try:
        start = planner.create_client(Trigger, 'trajectory_publisher/start')
        assert start.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
        node.guard.fail_next('start_srv', RuntimeError('injected'))
        future = start.call_async(Trigger.Request())
        spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, '~/start')
        assert not future.result().success
        assert future.result().message == 'failed: RuntimeError: injected'
        assert node.state is State.WAITING and planner.refs == []
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


def largest_plan() -> Path:
    """Return a plan of the most poses allowed, as long as allowed: the longest build."""
    n = MAX_PLAN_POSES
    step = 0.999 * MAX_PLAN_LENGTH_M / (n - 1)
    return path_msg([(1.0 + i * step, 0.0) for i in range(n)])


class TimedPlanner(Planner):
    """A :class:`Planner` that notes when each reference arrived (monotonic clock)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.arrivals: list[float] = []
        self.create_subscription(Odometry, 'reference',
                                 lambda msg: self.arrivals.append(time.monotonic()),
                                 reliable(100))


@pytest.mark.slow
def test_the_reference_keeps_its_rate_while_the_largest_plan_is_built(context):
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter('trajectory.type', value='line'), Parameter('trajectory.speed_mps', value=0.5),
        Parameter('trajectory.length_m', value=50.0),
        Parameter('publish_rate_hz', value=RATE_HZ)])
    planner = TimedPlanner(context=context)
    executor = executor_for(context)
    executor.add_node(node)
    executor.add_node(planner)
    try:
        spin_until(executor, lambda: len(planner.arrivals) > 3 and node.count_subscribers('plan'),
                   DISCOVERY_TIMEOUT_S, 'references')
        plan = largest_plan()
        planner.pub.publish(plan)
        sent = time.monotonic()
        built = None
        counts = node.core.counters
        # before the fix the executor stood still here for seconds
        while counts()['plans_followed'] + counts()['plans_refused'] < 1:
            executor.spin_once(timeout_sec=0.01)
            if built is None and node.worker.built >= 1:
                built = time.monotonic()
            assert time.monotonic() - sent < 4 * DISCOVERY_TIMEOUT_S, counts()
        during = sum(1 for t in planner.arrivals if sent <= t <= built)
        window_s = built - sent
        # the references kept coming while the worker built it: at a quarter of the rate at
        # least (the worker shares the GIL with the executor; 49 to 97 % of the rate were
        # measured with 4 other sessions on 2 cores, load 5 to 9); before the fix, none
        assert window_s > 0.2 and during >= RATE_SHARE * RATE_HZ * window_s, (during, window_s)
        # followed, at its switch time; on a machine so loaded that every build came after
        # its switch time it is refused as late (core.reference_publisher, the join)
        assert counts()['plans_followed'] + counts().get('plans_refused.late', 0) == 1, counts()
        if counts()['plans_followed']:
            assert planner.refs[-1].twist.twist.linear.x == pytest.approx(0.5, abs=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


# -- reading a serialized plan without deserializing it ------------------------------------------

@pytest.mark.parametrize('frame_id', ['', 'm', 'map', 'odom', 'odom_', 'base_lin', 'a' * 9])
@pytest.mark.parametrize('count', [0, 1, 3])
def test_the_cdr_reader_reads_what_rclpy_writes(frame_id, count):
    points = [(0.5 * i - 1.0, math.pi * i) for i in range(count)]
    quaternions = [(0.1 * i, -0.2, math.nan if i == 1 else 0.3, math.inf) for i in range(count)]
    msg = path_msg(points, quaternions, frame_id=frame_id)
    for i, pose in enumerate(msg.poses):
        pose.header.frame_id = 'x' * (i * 3)   # every pose's own frame: other alignments
        pose.pose.position.z = -7.0 * i
    raw = serialize_message(msg)
    assert plan_header(raw) == (frame_id, count)
    positions, quats = plan_arrays(raw)
    assert positions.shape == (count, 3) and quats.shape == (count, 4)
    for i, pose in enumerate(msg.poses):
        p, q = pose.pose.position, pose.pose.orientation
        assert positions[i].tolist() == [p.x, p.y, p.z]
        np.testing.assert_array_equal(quats[i], [q.x, q.y, q.z, q.w])


def test_bytes_that_are_no_plan_are_refused_by_the_reader():
    raw = serialize_message(path_msg([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]))
    for bad in (raw[:10], raw[:-1], b'\x00\x07' + raw[2:], raw[:20]):
        with pytest.raises(ValueError):
            plan_arrays(bad)
    # a count that the bytes cannot hold
    _, count = plan_header(raw)
    claimed = bytearray(raw)
    offset = raw.index(count.to_bytes(4, 'little'), 16)
    claimed[offset:offset + 4] = (10 ** 6).to_bytes(4, 'little')
    with pytest.raises(ValueError, match='claimed'):
        plan_header(bytes(claimed))


@pytest.mark.slow
def test_a_plan_of_100000_poses_is_refused_from_its_header(context):
    node, planner, executor = running_node(context, TimedPlanner)
    try:
        spin_until(executor, lambda: len(planner.refs) > 3 and node.count_subscribers('plan'),
                   DISCOVERY_TIMEOUT_S, 'references')
        huge = path_msg([(0.01 * i, 0.0) for i in range(100_000)])
        planner.pub.publish(huge)
        sent = time.monotonic()
        heard = len(planner.refs)
        # before the fix the executor deserialized it (seconds), then built it (seconds more)
        spin_until(executor, lambda: node.core.counters()['plans_refused'] >= 1,
                   DISCOVERY_TIMEOUT_S, 'the refusal')
        refused = time.monotonic()
        during = sum(1 for t in planner.arrivals if sent <= t <= refused)
        assert during >= RATE_SHARE * RATE_HZ * (refused - sent) - 2, (during, refused - sent)
        assert node.core.counters()['plans_refused.too_many_poses'] == 1
        assert node.worker.built == 0           # it never reached the worker
        assert 'at most 20000' in node.core.last_refusal
        spin_until(executor, lambda: len(planner.refs) > heard + 5, DISCOVERY_TIMEOUT_S,
                   'references after it')
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


def test_plans_that_come_fast_are_each_built_or_superseded_and_the_newest_followed(context):
    node, planner, executor = running_node(context)
    try:
        spin_until(executor, lambda: len(planner.refs) > 3 and node.count_subscribers('plan'),
                   DISCOVERY_TIMEOUT_S, 'references')
        for k in range(5):
            planner.pub.publish(path_msg([(1.0 + 0.2 * i, 0.1 * k) for i in range(50)]))
        counts = node.core.counters
        spin_until(executor, lambda: counts()['plans_received'] == 5 and not node.core.building
                   and node.plans >= 1, DISCOVERY_TIMEOUT_S, 'the plans')
        assert counts()['plans_refused'] == 0
        assert node.plans + counts()['plans_superseded'] == 5
        assert node.trajectory.poses[-1].y == pytest.approx(0.4)   # the newest one
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


def test_where_tf2_ros_is_missing_a_plan_in_map_is_refused_naming_it(context):
    try:
        import tf2_ros  # noqa: F401
        pytest.skip('tf2_ros is importable here: the next test covers the transform')
    except ImportError:
        pass
    node, planner, executor = running_node(context)
    try:
        assert node.tf is None
        spin_until(executor, lambda: len(planner.refs) > 3 and node.count_subscribers('plan'),
                   DISCOVERY_TIMEOUT_S, 'references')
        planner.pub.publish(path_msg([(1.0 + 0.2 * i, 0.0) for i in range(20)], frame_id='map'))
        spin_until(executor, lambda: node.core.counters()['plans_refused'] == 1,
                   DISCOVERY_TIMEOUT_S, 'the refusal')
        assert 'map' in node.core.last_refusal and 'tf2_ros' in node.core.last_refusal
        assert node.plans == 0
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()


class FakeTf2Ros:
    """
    A stand-in for ``tf2_ros``, which PyPI's ROS does not have (so it cannot exist here).

    What the trajectory publisher uses of it: ``Buffer.lookup_transform(target, source, time)``
    returning a ``TransformStamped``, ``TransformListener(buffer, node)`` and
    ``TransformException``.  The one transform it knows: ``map`` -> ``odom`` as given.
    """

    class TransformException(Exception):
        """tf2_ros's base of its lookup errors."""

    def __init__(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        from geometry_msgs.msg import TransformStamped
        self.lookups: list[tuple[str, str]] = []
        t = TransformStamped()
        t.header.frame_id, t.child_frame_id = 'odom', 'map'
        t.transform.translation.x, t.transform.translation.y = x_m, y_m
        t.transform.rotation.z, t.transform.rotation.w = math.sin(yaw_rad / 2), math.cos(
            yaw_rad / 2)
        fake = self

        class Buffer:

            def lookup_transform(self, target, source, when):
                fake.lookups.append((target, source))
                if (target, source) != ('odom', 'map'):
                    raise FakeTf2Ros.TransformException(f'"{source}" passed to lookupTransform '
                                                        'argument source_frame does not exist')
                return t

        class TransformListener:

            def __init__(self, buffer, node) -> None:
                self.buffer, self.node = buffer, node

        self.Buffer, self.TransformListener = Buffer, TransformListener


def test_a_plan_in_map_goes_through_tf_into_odom(context, monkeypatch):
    import sys
    fake = FakeTf2Ros(0.5, 0.0, math.pi / 2)
    monkeypatch.setitem(sys.modules, 'tf2_ros', fake)
    node, planner, executor = running_node(context)
    try:
        assert node.tf is not None
        spin_until(executor, lambda: len(planner.refs) > 3 and node.count_subscribers('plan'),
                   DISCOVERY_TIMEOUT_S, 'references')
        # in map: from (0, -1) to (0, -4) along -y; in odom (turned +90 deg, then +0.5 in x):
        # from (1.5, 0) to (4.5, 0) along +x, ahead of the reference on its line
        planner.pub.publish(path_msg([(0.0, -1.0 - 0.2 * i) for i in range(16)],
                                     frame_id='map'))
        spin_until(executor, lambda: node.plans == 1, DISCOVERY_TIMEOUT_S, 'the plan')
        assert fake.lookups == [('odom', 'map')]
        end = node.trajectory.poses[-1]
        assert (end.x, end.y) == (pytest.approx(4.5), pytest.approx(0.0, abs=1e-9))
        planner.pub.publish(path_msg([(1.0 + 0.2 * i, 0.0) for i in range(20)],
                                     frame_id='elsewhere'))
        spin_until(executor, lambda: node.core.counters()['plans_refused'] == 1,
                   DISCOVERY_TIMEOUT_S, 'the refusal')
        assert 'elsewhere' in node.core.last_refusal
        assert 'does not exist' in node.core.last_refusal
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()

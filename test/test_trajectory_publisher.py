"""trajectory_publisher on real rclpy: what a plan on ``plan`` can and cannot do to the node."""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from test_node_support import DISCOVERY_TIMEOUT_S, executor_for, fresh_domain, ros_context, \
    spin_until

from wheelchair_control.nodes.common import reliable
from wheelchair_control.nodes.trajectory_publisher import State, TrajectoryPublisher

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

RATE_HZ = 50.0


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


def running_node(context, **overrides):
    params = {'trajectory.type': 'line', 'trajectory.speed_mps': 0.5,
              'trajectory.length_m': 50.0, 'publish_rate_hz': RATE_HZ, 'pause.ramp_s': 0.5,
              **overrides}
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    planner = Planner(context=context)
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

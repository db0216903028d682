"""trajectory_publisher and sim_platform on real rclpy: services, latched path, lockstep."""

from __future__ import annotations

from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry, Path
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from test_node_support import (CONFIG, DISCOVERY_TIMEOUT_S, executor_for, fresh_domain,
                               ros_context, spin_for, spin_until)

from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import read_params_file
from wheelchair_control.nodes.common import latched, reliable
from wheelchair_control.nodes.sim_platform import SimPlatform
from wheelchair_control.nodes.trajectory_publisher import State, TrajectoryPublisher

pytestmark = pytest.mark.ros

SPECS = {'controller': CONTROLLER, 'trajectory_publisher': TRAJECTORY_PUBLISHER,
         'sim_platform': SIM_PLATFORM}


@pytest.mark.parametrize('node', sorted(SPECS))
def test_config_files_follow_the_spec(node):
    spec = SPECS[node]
    sim = read_params_file(CONFIG / f'{node}.yaml')
    assert list(sim) == [node]
    assert set(sim[node]) == set(spec.by_name())  # every parameter written out
    assert spec.resolve(sim[node]) == spec.defaults()
    chair = read_params_file(CONFIG / f'{node}_chair.yaml')
    assert set(chair[node]) == set(spec.by_name())
    spec.resolve(chair[node])
    for values in (sim[node], chair[node]):
        for p in spec.params:
            if p.type == 'double':
                assert isinstance(values[p.name], float), f'{p.name} must be written 1.0'


def test_chair_controller_has_the_table_2_values():
    # Table 2 where the robustness matrix kept it; ITC's gains are the matrix's and issue 18's
    # (K_y = 3 with the drive-lag model and the lead; README)
    values = CONTROLLER.resolve(read_params_file(CONFIG / 'controller_chair.yaml')['controller'])
    assert (values['geometry.a_m'], values['itc.k_x'], values['itc.k_y']) == (0.25, 1.0, 3.0)
    assert (values['ktc.k_x'], values['ktc.k_y'], values['ktc.k_theta']) == (1.0, 1.0, 1.0)
    assert values['mrac.linear.lambda'] == values['mrac.linear.gamma'] == 1.0
    assert (values['bias.v_b_mps'], values['bias.omega_b_radps']) == (0.01, 0.11)
    assert values['limits.linear.max_acceleration'] < CONTROLLER.defaults()[
        'limits.linear.max_acceleration']


class Listener(Node):
    """Collects what a node under test publishes."""

    def __init__(self, **kwargs) -> None:
        super().__init__('listener', **kwargs)
        self.refs: list[Odometry] = []
        self.paths: list[Path] = []
        self.finished: list[bool] = []
        self.truth: list[Odometry] = []
        self.clock: list[Clock] = []
        self.joints: list[JointState] = []
        self.create_subscription(Odometry, 'reference', self.refs.append, reliable(100))
        self.create_subscription(Odometry, 'ground_truth', self.truth.append, reliable(100))
        self.create_subscription(Odometry, 'odom', lambda msg: None, reliable(100))
        self.create_subscription(JointState, 'joint_states', self.joints.append, reliable(100))
        self.create_subscription(Clock, '/clock', self.clock.append, reliable(100))
        self.accel_pub = self.create_publisher(AccelStamped, 'accel_cmd', reliable(10))

    def listen_latched(self) -> None:
        """Subscribe to the transient-local topics (after they were published)."""
        self.create_subscription(Path, 'reference_path', self.paths.append, latched())
        self.create_subscription(Bool, 'trajectory_publisher/finished',
                                 lambda m: self.finished.append(m.data), latched())

    def call(self, executor, service: str) -> Trigger.Response:
        client = self.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, service)
        return future.result()


@pytest.fixture
def context():
    with ros_context(fresh_domain()) as ctx:
        yield ctx


@pytest.mark.realtime
def test_trajectory_publisher_waits_starts_stops_and_finishes(context):
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter('trajectory.type', value='line'), Parameter('trajectory.speed_mps', value=2.0),
        Parameter('trajectory.length_m', value=1.0), Parameter('publish_rate_hz', value=50.0),
        Parameter('wait_for_start', value=True)])
    listener = Listener(context=context)
    executor = executor_for(context)
    executor.add_node(node)
    executor.add_node(listener)
    try:
        spin_for(executor, 0.3)
        listener.listen_latched()  # a late subscriber still gets the path
        spin_until(executor, lambda: listener.paths and listener.finished, DISCOVERY_TIMEOUT_S,
                   'the latched topics')
        assert listener.refs == [] and node.state is State.WAITING
        path = listener.paths[-1]
        assert path.poses[0].pose.position.x == pytest.approx(0.25)
        assert path.poses[-1].pose.position.x == pytest.approx(1.25)
        assert listener.finished == [False]

        assert listener.call(executor, 'trajectory_publisher/start').success
        spin_until(executor, lambda: len(listener.refs) > 3, DISCOVERY_TIMEOUT_S, 'references')
        assert listener.call(executor, 'trajectory_publisher/stop').success
        spin_for(executor, 0.1)
        held = listener.refs[-1]
        assert held.twist.twist.linear.x == 0.0
        assert listener.call(executor, 'trajectory_publisher/start').success
        spin_until(executor, lambda: node.finished, DISCOVERY_TIMEOUT_S, 'the end')
        spin_until(executor, lambda: listener.finished[-1], DISCOVERY_TIMEOUT_S, '~/finished')
        xs = [r.pose.pose.position.x for r in listener.refs]
        assert xs == sorted(xs)
        spin_for(executor, 0.1)
        assert listener.refs[-1].pose.pose.position.x == pytest.approx(1.25)
        assert listener.refs[-1].twist.twist.linear.x == 0.0

        assert listener.call(executor, 'trajectory_publisher/reset').success
        assert node.state is State.WAITING
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()


@pytest.mark.realtime
def test_pause_slows_the_reference_to_a_stop_along_the_path_and_start_resumes(context):
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter('trajectory.type', value='line'), Parameter('trajectory.speed_mps', value=0.5),
        Parameter('trajectory.length_m', value=5.0), Parameter('publish_rate_hz', value=50.0),
        Parameter('pause.ramp_s', value=0.4), Parameter('wait_for_start', value=True)])
    listener = Listener(context=context)
    executor = executor_for(context)
    executor.add_node(node)
    executor.add_node(listener)
    try:
        spin_for(executor, 0.2)
        assert not listener.call(executor, 'trajectory_publisher/pause').success  # waiting
        assert listener.call(executor, 'trajectory_publisher/start').success
        spin_until(executor, lambda: len(listener.refs) > 10, DISCOVERY_TIMEOUT_S, 'references')
        assert listener.refs[-1].twist.twist.linear.x == pytest.approx(0.5)
        first = len(listener.refs)
        assert listener.call(executor, 'trajectory_publisher/pause').success
        assert node.state is State.PAUSED
        spin_until(executor, lambda: listener.refs[-1].twist.twist.linear.x == 0.0,
                   DISCOVERY_TIMEOUT_S, 'the paused reference at rest')
        slowing = listener.refs[first - 1:]
        speeds = [r.twist.twist.linear.x for r in slowing]
        xs = [r.pose.pose.position.x for r in slowing]
        assert speeds == sorted(speeds, reverse=True) and xs == sorted(xs)
        assert 0.0 < speeds[len(speeds) // 2] < 0.5   # it slowed, it did not step to rest
        spin_for(executor, 0.2)
        assert listener.refs[-1].pose.pose.position.x == pytest.approx(xs[-1])
        assert listener.call(executor, 'trajectory_publisher/start').success
        assert node.state is State.RUNNING
        spin_until(executor, lambda: listener.refs[-1].twist.twist.linear.x == 0.5,
                   DISCOVERY_TIMEOUT_S, 'full speed again')
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()


@pytest.mark.realtime
def test_lockstep_platform_waits_for_commands_and_times_out_reporting(context):
    platform = SimPlatform(context=context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('publish_clock', value=True),
        Parameter('lockstep_timeout_s', value=0.05)])
    listener = Listener(context=context)
    executor = executor_for(context)
    executor.add_node(platform)
    executor.add_node(listener)
    try:
        spin_until(executor, lambda: listener.truth and listener.clock, DISCOVERY_TIMEOUT_S,
                   'the first state')
        first = listener.truth[0].header.stamp
        assert (first.sec, first.nanosec) == (1, 0)
        assert listener.clock[-1].clock == first
        spin_for(executor, 0.3)
        assert platform.counts['steps'] == 0  # nothing happens before the first command
        command = AccelStamped()
        command.header.stamp = first
        command.accel.linear.x = 1.0
        listener.accel_pub.publish(command)
        spin_until(executor, lambda: platform.counts['steps'] >= 1, DISCOVERY_TIMEOUT_S,
                   'the first step')
        assert platform.platform.encoder_velocity()[0] == pytest.approx(0.1)
        # no further command: the platform brakes one step per time-out and reports it
        spin_until(executor, lambda: platform.counts['lockstep_timeouts'] >= 3,
                   DISCOVERY_TIMEOUT_S, 'lockstep time-outs')
        assert platform.platform.encoder_velocity()[0] == pytest.approx(0.0)
        stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in listener.truth]
        steps = sorted(set(stamps))
        assert [b - a for a, b in zip(steps, steps[1:])] == [100_000_000] * (len(steps) - 1)
        assert listener.joints[-1].name == ['left_wheel_joint', 'right_wheel_joint']
    finally:
        executor.shutdown()
        platform.destroy_node()
        listener.destroy_node()


@pytest.mark.realtime
def test_a_failing_platform_callback_is_contained_and_the_platform_goes_on(context):
    platform = SimPlatform(context=context, parameter_overrides=[
        Parameter('rate_hz', value=50.0)])
    listener = Listener(context=context)
    executor = executor_for(context)
    executor.add_node(platform)
    executor.add_node(listener)
    try:
        spin_until(executor, lambda: len(listener.truth) > 3, DISCOVERY_TIMEOUT_S, 'states')
        platform.guard.fail_next('realtime_tick', RuntimeError('injected into the step'))
        platform.guard.fail_next('on_command', ValueError('injected into a command'))
        listener.accel_pub.publish(AccelStamped())
        # before the guard, the exception left spin_once here
        spin_until(executor, lambda: platform.guard.total >= 2, DISCOVERY_TIMEOUT_S,
                   'the failures')
        heard = len(listener.truth)
        spin_until(executor, lambda: len(listener.truth) > heard + 5, DISCOVERY_TIMEOUT_S,
                   'states after the failures')
        assert platform.guard.failures() == {'realtime_tick': 1, 'on_command': 1}
    finally:
        executor.shutdown()
        platform.destroy_node()
        listener.destroy_node()

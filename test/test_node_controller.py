"""
The controller node on real rclpy and DDS, against a small scripted chair.

Covers the safety behaviour: a stale pose brakes to a stop with ERROR diagnostics; a NaN pose
is dropped and counted and the node carries on; ``~/enable false`` brakes and then publishes
nothing; an exception in the pose callback brakes at once and latches; a bridge that stops
the wheels ends tracking at once, and nothing is commanded before a bridge state arrives.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, Quaternion
from nav_msgs.msg import Odometry
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import SetBool
from test_node_support import (DISCOVERY_TIMEOUT_S, executor_for, fresh_domain, ros_context,
                               spin_for, spin_until)

from wheelchair_control.core.control_loop import Mode
from wheelchair_control.core.geometry import integrate_arc, Pose
from wheelchair_control.nodes import controller as controller_module
from wheelchair_control.nodes.common import latched, reliable
from wheelchair_control.nodes.controller import Controller
from wheelchair_control.nodes.conversions import platform_odometry, yaw_to_quaternion

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

PERIOD_S = 0.1
A_M = 0.25
SPEED_MPS = 0.4


class ScriptedChair(Node):
    """
    A unicycle that integrates accel_cmd and publishes pose, odom and a straight reference.

    Each command drives one period; without a new one the velocity holds (no bias, no drag).

    ``publish_pose = False`` stops the pose stream (the odometry and the reference go on);
    :meth:`send_pose` publishes an extra pose with any values.  It stands in for the bridge
    too: :meth:`set_bridge_state` publishes ``bridge_state`` (latched; ``'enabled'`` at
    start-up unless ``bridge_state`` is None), and the wheels follow the commands only while
    it is ``'enabled'`` (else they are held at a standstill).
    """

    def __init__(self, bridge_state: str | None = 'enabled', **kwargs) -> None:
        super().__init__('scripted_chair', **kwargs)
        qos = reliable(100)
        self.bridge_state = None
        self._bridge_pub = self.create_publisher(String, 'bridge_state', latched())
        if bridge_state is not None:
            self.set_bridge_state(bridge_state)
        self.pose_pub = self.create_publisher(Odometry, 'pose', qos)
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos)
        self.ref_pub = self.create_publisher(Odometry, 'reference', qos)
        self.create_subscription(AccelStamped, 'accel_cmd', self._on_accel, qos)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, qos)
        self.x = self.y = self.theta = self.v = self.omega = 0.0
        self.command = (0.0, 0.0)
        self.accels: list[tuple[float, float, float]] = []  # (receive time, v_dot, omega_dot)
        self.diagnostics: list[DiagnosticStatus] = []
        self.publish_pose = True
        self.start_ns: int | None = None
        self.create_timer(PERIOD_S, self._tick)

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def set_bridge_state(self, state: str) -> None:
        self.bridge_state = state
        self._bridge_pub.publish(String(data=state))

    def _on_accel(self, msg: AccelStamped) -> None:
        self.command = (msg.accel.linear.x, msg.accel.angular.z)
        self.accels.append((self.now_s(), *self.command))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [s for s in msg.status if s.name.startswith('controller')]

    def _tick(self) -> None:
        now = self.get_clock().now()
        if self.start_ns is None:
            self.start_ns = now.nanoseconds
        v_new = max(self.v + self.command[0] * PERIOD_S, 0.0) if self.v > 0.0 else \
            self.v + self.command[0] * PERIOD_S
        w_new = self.omega + self.command[1] * PERIOD_S
        if self.bridge_state != 'enabled':
            v_new = w_new = 0.0  # the bridge holds the wheels
        self.x, self.y, self.theta = integrate_arc(self.x, self.y, self.theta,
                                                   0.5 * (self.v + v_new),
                                                   0.5 * (self.omega + w_new), PERIOD_S)
        self.v, self.omega = v_new, w_new
        self.command = (0.0, 0.0)  # each command drives one period (a drive's timeout)
        stamp = now.to_msg()
        t = (now.nanoseconds - self.start_ns) * 1e-9
        ref = Odometry()
        ref.header.stamp = stamp
        ref.pose.pose.position.x = A_M + SPEED_MPS * t
        ref.pose.pose.orientation = yaw_to_quaternion(0.0)
        ref.twist.twist.linear.x = SPEED_MPS
        self.ref_pub.publish(ref)
        self.odom_pub.publish(platform_odometry(Pose(self.x, self.y, self.theta), self.v,
                                                self.omega, stamp, 'odom', 'base_link'))
        if self.publish_pose:
            self.send_pose(self.x, self.y, self.theta, stamp)

    def send_pose(self, x: float, y: float, theta: float, stamp=None, orientation=None) -> None:
        stamp = stamp or self.get_clock().now().to_msg()
        msg = platform_odometry(Pose(x, y, theta), 0.0, 0.0, stamp, 'odom', 'base_link')
        if orientation is not None:
            msg.pose.pose.orientation = orientation
        self.pose_pub.publish(msg)

    def accels_since(self, t_s: float) -> list[tuple[float, float, float]]:
        return [a for a in self.accels if a[0] >= t_s]


@pytest.fixture
def rig():
    """Yield a controller (real time, ITC) and the scripted chair on one executor, tracking."""
    with ros_context(fresh_domain()) as context:
        controller = Controller(context=context, parameter_overrides=[
            Parameter('diagnostics_period_s', value=0.2)])
        chair = ScriptedChair(context=context)
        executor = executor_for(context)
        executor.add_node(controller)
        executor.add_node(chair)
        spin_until(executor, lambda: controller.loop.mode is Mode.TRACKING
                   and controller.loop.steps > 10, DISCOVERY_TIMEOUT_S, 'tracking')
        yield controller, chair, executor
        executor.shutdown()
        controller.destroy_node()
        chair.destroy_node()


def _call(chair, executor, service, srv_type, request):
    client = chair.create_client(srv_type, service)
    assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
    future = client.call_async(request)
    spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, service)
    return future.result()


def test_stale_pose_brakes_to_a_stop_and_reports_error(rig):
    controller, chair, executor = rig
    assert chair.v > 0.2
    chair.publish_pose = False
    stop_t = chair.now_s()
    spin_until(executor, lambda: controller.loop.mode is Mode.IDLE, DISCOVERY_TIMEOUT_S,
               'standstill after braking')
    braking = list(chair.accels_since(stop_t + controller.loop.values['input_timeout_s']))
    assert braking, 'no braking command'
    assert all(a[1] <= 0.0 for a in braking)
    assert min(a[1] for a in braking) >= -controller.loop.values['limits.linear.max_deceleration']
    assert abs(chair.v) <= controller.loop.values['standstill_velocity'] + 1e-9
    errors = [s for s in chair.diagnostics if s.level == DiagnosticStatus.ERROR]
    assert errors and 'pose' in errors[-1].message
    quiet_from = chair.now_s()
    spin_for(executor, 0.5)
    assert chair.accels_since(quiet_from) == []
    assert chair.diagnostics[-1].level == DiagnosticStatus.ERROR


@pytest.mark.parametrize('bad', ['nan_x', 'zero_quaternion'])
def test_nan_pose_is_dropped_and_counted(rig, bad):
    """A NaN position, or a quaternion that is not a rotation (defect 8: it was heading 0)."""
    controller, chair, executor = rig
    if bad == 'nan_x':
        chair.send_pose(math.nan, 0.0, 0.0)
    else:
        chair.send_pose(chair.x, chair.y, 0.0, orientation=Quaternion(x=0.0, y=0.0, z=0.0,
                                                                      w=0.0))
    spin_until(executor, lambda: controller.loop.counters()['pose.nonfinite'] == 1,
               DISCOVERY_TIMEOUT_S, 'the bad pose')
    steps = controller.loop.steps
    spin_until(executor, lambda: controller.loop.steps > steps + 3, DISCOVERY_TIMEOUT_S,
               'more steps')
    assert controller.loop.mode is Mode.TRACKING
    spin_until(executor, lambda: any(
        kv.key == 'dropped.pose.nonfinite' and kv.value == '1'
        for kv in chair.diagnostics[-1].values), DISCOVERY_TIMEOUT_S, 'the count reported')
    assert chair.diagnostics[-1].level == DiagnosticStatus.WARN
    assert all(math.isfinite(a[1]) and math.isfinite(a[2]) for a in chair.accels)


def test_disable_brakes_then_publishes_nothing(rig):
    controller, chair, executor = rig
    assert _call(chair, executor, 'controller/enable', SetBool,
                 SetBool.Request(data=False)).success
    disabled_t = chair.now_s()
    spin_until(executor, lambda: controller.loop.mode is Mode.IDLE, DISCOVERY_TIMEOUT_S,
               'standstill')
    braking = chair.accels_since(disabled_t + 0.02)
    assert braking and all(a[1] <= 0.0 for a in braking)
    quiet_from = chair.now_s()
    spin_for(executor, 0.5)
    assert chair.accels_since(quiet_from) == []
    assert controller.loop.mode is Mode.IDLE and not controller.loop.enabled


def test_an_exception_in_the_pose_callback_brakes_at_once_and_latches(rig, monkeypatch):
    """Defect 4: the exception flipped the mode and published no braking command."""
    controller, chair, executor = rig
    assert chair.v > 0.2

    def broken(msg):
        raise ValueError('broken pose conversion')

    monkeypatch.setattr(controller_module.conv, 'odometry_to_pose_args', broken)
    fault_t = chair.now_s()
    spin_until(executor, lambda: controller.loop.mode is Mode.IDLE, DISCOVERY_TIMEOUT_S,
               'standstill after the fault')
    braking = chair.accels_since(fault_t)
    assert braking and all(a[1] <= 0.0 for a in braking)
    assert braking[0][0] - fault_t < controller.loop.values['input_timeout_s']  # at once
    assert abs(chair.v) <= controller.loop.values['standstill_velocity'] + 1e-9
    monkeypatch.undo()  # the poses are good again: the fault stays latched
    quiet_from = chair.now_s()
    spin_for(executor, 0.5)
    assert chair.accels_since(quiet_from) == []
    assert controller.loop.latched_fault is not None
    errors = [s for s in chair.diagnostics if s.level == DiagnosticStatus.ERROR]
    assert errors and 'broken pose conversion' in errors[-1].message
    assert chair.diagnostics[-1].level == DiagnosticStatus.ERROR
    # ~/enable true clears it; the resume check then holds (the reference went on ahead)
    assert _call(chair, executor, 'controller/enable', SetBool,
                 SetBool.Request(data=True)).success
    spin_for(executor, 0.5)
    assert controller.loop.latched_fault is None
    assert controller.loop.mode is Mode.IDLE and 'waiting' in controller.loop.reason
    assert all(a[1] <= 0.0 for a in chair.accels_since(quiet_from))


def test_a_bridge_stop_ends_tracking_at_once(rig):
    """Defect 5: the controller tracked on while the bridge held the wheels."""
    controller, chair, executor = rig
    chair.set_bridge_state('halted')
    spin_until(executor, lambda: controller.loop.mode is Mode.IDLE, DISCOVERY_TIMEOUT_S,
               'idle on the halted bridge')
    assert 'halted' in controller.loop.reason
    stopped_steps = controller.loop.steps
    spin_for(executor, 0.1)  # a command already on its way when the state arrived
    quiet_from = chair.now_s()
    spin_for(executor, 0.8)
    assert chair.accels_since(quiet_from) == []
    chair.set_bridge_state('enabled')  # the wheels stood, the reference went on: no resume
    spin_for(executor, 0.5)
    assert chair.accels_since(quiet_from) == []
    assert controller.loop.mode is Mode.IDLE and 'waiting' in controller.loop.reason
    assert controller.loop.steps == stopped_steps


def test_nothing_is_commanded_before_a_bridge_state_arrives():
    with ros_context(fresh_domain()) as context:
        controller = Controller(context=context)
        chair = ScriptedChair(bridge_state=None, context=context)
        executor = executor_for(context)
        executor.add_node(controller)
        executor.add_node(chair)
        try:
            spin_until(executor, lambda: controller.loop.stale_inputs(
                *controller._times()) == [], DISCOVERY_TIMEOUT_S, 'the inputs')
            spin_for(executor, 0.5)
            assert chair.accels == [] and controller.loop.mode is Mode.IDLE
            assert 'bridge_state' in controller.loop.reason
            chair.set_bridge_state('enabled')
            spin_until(executor, lambda: controller.loop.mode is Mode.TRACKING,
                       DISCOVERY_TIMEOUT_S, 'tracking once the bridge is enabled')
        finally:
            executor.shutdown()
            controller.destroy_node()
            chair.destroy_node()

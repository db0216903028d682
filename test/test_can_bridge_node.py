"""
The ``can_bridge`` lifecycle node on real rclpy, against simulated drives on a virtual bus.

Each test gets its own rclpy context, a multi-threaded executor spinning in a thread, a unique
virtual CAN channel with two simulated drives, and a probe node that publishes commands, records
the bridge's outputs and calls its services.  A raw python-can listener on the same channel
records every RPDO frame, so the checks are on what reached the bus.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import random
import signal
import struct
import threading
import time
from typing import Any
import uuid

import can
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, TwistStamped
from nav_msgs.msg import Odometry
from polling import wait_until
import pytest
import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from wheelchair_control.can.bridge_core import RunState
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.sim_drive import FaultKind, SimDriveParams
from wheelchair_control.can.sim_drives import SimDrivesHandle, start_sim_drives
from wheelchair_control.nodes.can_bridge import CanBridge, main
from wheelchair_control.nodes.common import latched
from wheelchair_control.nodes.lean_executor import LeanExecutor

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

#: Longest wait for a condition [s]; conditions come true within a few SYNC periods.
WAIT_S = 5.0
COUNTS_PER_WHEEL_RAD = 20.0 * 4096 / (2 * math.pi)
MAX_WHEEL_RAD_S = 8.0


class RpdoRecorder(can.Listener):
    """Every RPDO1 target of both drives, in arrival order."""

    def __init__(self) -> None:
        self.targets: dict[int, list[int]] = {1: [], 2: []}
        self.times_s: dict[int, list[float]] = {1: [], 2: []}
        self.controlwords: dict[int, list[int]] = {1: [], 2: []}

    def on_message_received(self, msg: can.Message) -> None:
        node_id = msg.arbitration_id - 0x200
        if node_id in self.targets and len(msg.data) == 6:
            controlword, target = struct.unpack('<Hi', bytes(msg.data))
            self.controlwords[node_id].append(controlword)
            self.times_s[node_id].append(time.monotonic())
            self.targets[node_id].append(target)


@dataclass
class Bench:
    channel: str
    sim: SimDrivesHandle
    context: Any
    executor: SingleThreadedExecutor
    probe: Any
    recorder: RpdoRecorder
    spy_bus: can.BusABC
    notifier: can.Notifier
    node: CanBridge | None = None
    #: The bridge's own executor and thread, as in its process on the chair: the probe's
    #: 100 Hz odometry and joint-state callbacks do not delay its commands.
    bridge_executor: Executor | None = None
    odom: list[Odometry] = field(default_factory=list)
    joints: list[JointState] = field(default_factory=list)
    diagnostics: list[DiagnosticArray] = field(default_factory=list)
    states: list[str] = field(default_factory=list)

    def start(self, **params: Any) -> CanBridge:
        # Heartbeat timeouts with room for a loaded two-core test machine, whose stalls stop the
        # drives and the bridge together (0.52 s seen); the loss of a heartbeat is tested by
        # stopping it.
        overrides = {'autostart': True, 'can.interface': 'virtual', 'can.channel': self.channel,
                     'drives.right.inverted': True, 'drives.heartbeat_timeout_s': 1.0,
                     'drives.master_heartbeat_timeout_ms': 1000, 'drives.rpdo_timeout_ms': 1000,
                     # a command timeout above this machine's DDS delivery tail (0.3-0.5 s
                     # under load): one late command would latch a watchdog stop in tests that
                     # are not about the watchdog (its own test sets 0.3 s)
                     'cmd_timeout_s': 0.6}
        overrides.update(params)
        self.node = CanBridge(context=self.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        assert self.bridge_executor is not None
        self.bridge_executor.add_node(self.node)
        return self.node

    def accel(self, a: float, alpha: float = 0.0, stamp_offset_s: float = 0.0) -> float:
        """Publish an ``accel_cmd``; return its stamp [s]."""
        msg = AccelStamped()
        now = self.probe.get_clock().now().nanoseconds * 1e-9 + stamp_offset_s
        msg.header.stamp.sec = int(math.floor(now))
        msg.header.stamp.nanosec = int((now - math.floor(now)) * 1e9)
        msg.accel.linear.x = a
        msg.accel.angular.z = alpha
        self.accel_pub.publish(msg)
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def twist(self, v: float, omega: float = 0.0) -> None:
        msg = TwistStamped()
        msg.header.stamp = self.probe.get_clock().now().to_msg()
        msg.twist.linear.x = v
        msg.twist.angular.z = omega
        if getattr(self, 'twist_pub', None) is None:  # made on first use: a test of plain
            self.twist_pub = self.probe.create_publisher(TwistStamped, 'cmd_vel', 10)  # Twist
        self.twist_pub.publish(msg)

    def joy(self, forward: float = 0.0, turn: float = 0.0) -> None:
        """Publish a ``sensor_msgs/Joy`` with the default axes (1 forward, 0 turn left)."""
        msg = Joy()
        msg.header.stamp = self.probe.get_clock().now().to_msg()
        msg.axes = [float(turn), float(forward), 0.0, 0.0]
        self.joy_pub.publish(msg)

    def call(self, name: str) -> Trigger.Response:
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=WAIT_S)
        future = client.call_async(Trigger.Request())
        assert wait_until(future.done)
        return future.result()

    def drive_states(self) -> list[State]:
        return [self.sim.drives[1].state, self.sim.drives[2].state]

    def all_in(self, state: State) -> bool:
        return all(s is state for s in self.drive_states())

    def bridge_status(self) -> DiagnosticStatus | None:
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == 'can_bridge: bridge':
                    return status
        return None

    def wheel_speeds(self) -> list[float]:
        return [self.sim.drives[1].wheel_speed_rad_s, self.sim.drives[2].wheel_speed_rad_s]


@pytest.fixture(params=['rclpy', 'lean'])
def bench(request):
    """Yield the bridge's bench, on rclpy's executor and on the lean one (issue 17 item 9)."""
    channel = f'test-bridge-{uuid.uuid4().hex}'
    sim = start_sim_drives(channel, [1, 2], params=[SimDriveParams(),
                                                    SimDriveParams(mounted_inverted=True)])
    spy_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    recorder = RpdoRecorder()
    notifier = can.Notifier(spy_bus, [recorder], timeout=0.1)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    probe = rclpy.create_node(f'probe_{uuid.uuid4().hex[:8]}', context=context)
    made = Bench(channel, sim, context, executor, probe, recorder, spy_bus, notifier)
    made.accel_pub = probe.create_publisher(AccelStamped, 'accel_cmd', 10)
    made.joy_pub = probe.create_publisher(Joy, 'joy', 10)
    probe.create_subscription(Odometry, 'odom', made.odom.append, 10)
    probe.create_subscription(JointState, 'joint_states', made.joints.append, 10)
    probe.create_subscription(DiagnosticArray, '/diagnostics', made.diagnostics.append, 10)
    probe.create_subscription(String, 'bridge_state', lambda m: made.states.append(m.data),
                              latched())
    made.clients = {name: probe.create_client(Trigger, f'/can_bridge/{name}')
                    for name in ('enable', 'disable', 'halt', 'recover')}
    executor.add_node(probe)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    made.bridge_executor = (SingleThreadedExecutor if request.param == 'rclpy'
                            else LeanExecutor)(context=context)
    bridge_thread = threading.Thread(target=made.bridge_executor.spin, daemon=True)
    bridge_thread.start()
    yield made
    if made.node is not None:
        made.bridge_executor.remove_node(made.node)
        made.node.destroy_node()
    made.bridge_executor.shutdown(timeout_sec=1.0)
    executor.shutdown(timeout_sec=1.0)
    thread.join(timeout=2.0)          # the spin threads end before the context does
    bridge_thread.join(timeout=2.0)
    probe.destroy_node()
    rclpy.try_shutdown(context=context)
    notifier.stop()
    spy_bus.shutdown()
    sim.stop()


def test_autostart_enables_both_drives_and_reports(bench):
    node = bench.start()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    assert node.run_state is RunState.ENABLED
    assert wait_until(lambda: len(bench.odom) > 5 and len(bench.joints) > 5)
    assert wait_until(lambda: bench.bridge_status() is not None)
    assert bench.bridge_status().level == DiagnosticStatus.OK
    assert wait_until(lambda: bench.states and bench.states[-1] == 'enabled')
    odom = bench.odom[-1]
    assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
    assert bench.joints[-1].name == ['left_wheel_joint', 'right_wheel_joint']
    names = {s.name for s in bench.diagnostics[-1].status}
    assert {'can_bridge: left drive', 'can_bridge: right drive'} <= names

    def left_drive() -> dict[str, str]:
        left = next(s for s in bench.diagnostics[-1].status
                    if s.name == 'can_bridge: left drive')
        return {kv.key: kv.value for kv in left.values}

    # Without any command the drives stay enabled at rest (nothing to time out).
    assert wait_until(lambda: left_drive()['cia402_state'] == 'operation enabled')
    values = left_drive()
    assert values['nmt_state'] == 'OPERATIONAL'
    assert values['mode'] == 'CYCLIC_SYNC_VELOCITY' and 'heartbeat_age_s' in values


def test_accel_cmd_reaches_the_drives_in_drive_units_and_odometry_follows(bench):
    bench.start()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    start_l = bench.sim.drives[1].wheel_angle_rad
    start_r = bench.sim.drives[2].wheel_angle_rad
    assert wait_until(lambda: bench.wheel_speeds()[0] > 1.0, tick=lambda: bench.accel(0.4),
                      period_s=0.02)
    left_targets, right_targets = bench.recorder.targets[1], bench.recorder.targets[2]
    assert max(left_targets) > 0 and min(right_targets) < 0  # the right drive is mirrored
    speed = bench.wheel_speeds()
    assert speed[0] == pytest.approx(speed[1], rel=0.02)
    # The wheel speed that the drive is given is the limiter's v over the wheel radius.
    assert left_targets[-1] == pytest.approx(-right_targets[-1], abs=1)
    assert wait_until(lambda: bench.all_in(State.QUICK_STOP_ACTIVE), timeout_s=WAIT_S)
    time.sleep(0.1)
    travel = 0.5 * 0.17 * (bench.sim.drives[1].wheel_angle_rad - start_l
                           + bench.sim.drives[2].wheel_angle_rad - start_r)
    assert travel > 0.1
    # the wheels stand still; the odometry of that instant may still be on its way to the probe
    assert wait_until(lambda: bench.odom[-1].pose.pose.position.x == pytest.approx(
        travel, rel=0.01)), (bench.odom[-1].pose.pose.position.x, travel)
    odom = bench.odom[-1]
    assert abs(odom.pose.pose.position.y) < 1e-3
    assert odom.pose.covariance[0] > 0.0 and odom.pose.covariance[35] > 0.0


def test_wheel_speed_limit_holds_under_a_command_storm(bench):
    node = bench.start()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    rng = random.Random(4)
    absurd = [float('nan'), float('inf'), -float('inf'), 1e300, -1e300, 1e-300, 0.0]
    for _ in range(300):
        a = rng.choice(absurd) if rng.random() < 0.3 else rng.uniform(-100.0, 100.0)
        alpha = rng.choice(absurd) if rng.random() < 0.3 else rng.uniform(-100.0, 100.0)
        bench.accel(a, alpha)
        time.sleep(0.003)
    assert wait_until(lambda: node.counters['accel_cmd.nonfinite'] > 0)
    limit_inc_s = MAX_WHEEL_RAD_S * COUNTS_PER_WHEEL_RAD + 1
    for node_id in (1, 2):
        targets = bench.recorder.targets[node_id]
        assert len(targets) > 100
        assert max(abs(t) for t in targets) <= limit_inc_s
    # absurd values are limited, not faults (the watchdog may have stopped it since)
    assert node.run_state in (RunState.ENABLED, RunState.STOPPED), node.fault_reason


def test_watchdog_ramps_to_zero_then_quick_stops_until_enable(bench):
    # A command is fresh for cmd_timeout_s from its stamp; 0.3 s rides out this machine's DDS
    # delivery tail (p99 0.3 s seen here under load) while the probe keeps the wheels going.
    node = bench.start(**{'cmd_timeout_s': 0.3})
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    stamps: list[float] = []
    assert wait_until(lambda: bench.wheel_speeds()[0] > 1.0,
                      tick=lambda: stamps.append(bench.accel(0.8)), period_s=0.02)
    # The last command may still be on its way; until the bridge has it (or dropped it as
    # stale), it can rightly start the wheels again.
    dropped = node.counters['accel_cmd.stale_on_arrival']
    gate = node.core.gates['accel_cmd']
    assert wait_until(lambda: (gate.last is not None and gate.last.stamp_s >= stamps[-1] - 1e-6)
                      or node.counters['accel_cmd.stale_on_arrival'] > dropped
                      or node.run_state is RunState.STOPPED)
    n_before = len(bench.recorder.targets[1])
    # Commands stop: ramp at the deceleration limit, then quick stop.
    assert wait_until(lambda: bench.all_in(State.QUICK_STOP_ACTIVE))
    assert node.counters['watchdog_stops'] >= 1, (node.run_state, node.fault_reason)
    assert wait_until(lambda: bench.recorder.targets[1][-1] == 0)  # the spy may lag the drive
    ramp = bench.recorder.targets[1][n_before:]
    times = bench.recorder.times_s[1][n_before:]
    assert ramp[-1] == 0
    # The last command stays fresh for cmd_timeout_s, then the jerk limit lets the acceleration
    # fall to zero (a^2 / 2j = 0.064 m/s more); then the speed ramps down and never rises.
    peak = ramp.index(max(ramp))
    steps = [b - a for a, b in zip(ramp[peak:], ramp[peak + 1:])]
    assert all(s <= 1 for s in steps)  # never speeds up while stopping
    assert sum(1 for s in steps if s < 0) >= 5, (  # a ramp, not a step to zero
        node.run_state, node.fault_reason, node.counters)
    # Not faster than the deceleration limit (1.5 m/s^2): the ramp from the peak lasts at least
    # v_peak / decel (load on the test machine can only make it last longer).
    v_peak_m_s = ramp[peak] / COUNTS_PER_WHEEL_RAD * 0.17
    assert times[-1] - times[peak] >= 0.9 * v_peak_m_s / 1.5 - 0.02
    # Stopped, ERROR: fresh commands alone do not move the chair again; ~/enable does.
    assert node.run_state is RunState.STOPPED
    assert wait_until(lambda: bench.states[-1] == 'stopped')
    _no_motion_until_recovered(bench)
    assert bench.all_in(State.QUICK_STOP_ACTIVE)
    assert bench.call('enable').success
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED),
                      tick=lambda: bench.accel(0.5), period_s=0.02), (
        node.run_state, node.fault_reason, node.counters)
    assert wait_until(lambda: bench.wheel_speeds()[0] > 0.1, tick=lambda: bench.accel(0.5),
                      period_s=0.02)


def test_commands_stamped_too_old_or_in_the_future_are_refused(bench):
    node = bench.start()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    for _ in range(20):
        bench.accel(0.8, stamp_offset_s=-10.0)
        bench.accel(0.8, stamp_offset_s=+10.0)
        time.sleep(0.01)
    # (a keep-last-10 queue may drop some of the 40 messages before the bridge takes them)
    assert wait_until(lambda: node.counters['accel_cmd.stale_on_arrival'] >= 5
                      and node.counters['accel_cmd.future'] >= 5)
    assert all(t == 0 for t in bench.recorder.targets[1])
    assert bench.wheel_speeds() == [0.0, 0.0]


def test_a_command_delayed_past_the_timeout_or_out_of_order_is_dropped(bench):
    # (timeouts far above this machine's DDS delivery delays, which reach 0.5 s under load)
    node = bench.start(**{'cmd_timeout_s': 1.0, 'cmd_max_age_s': 5.0})
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    for _ in range(10):      # stamped 2 s ago: within cmd_max_age_s, but stale on arrival
        bench.accel(0.8, stamp_offset_s=-2.0)
        time.sleep(0.01)
    assert wait_until(lambda: node.counters['accel_cmd.stale_on_arrival'] >= 5)
    assert all(t == 0 for t in bench.recorder.targets[1])
    bench.accel(0.0)                          # fresh, then one stamped before it
    bench.accel(0.8, stamp_offset_s=-0.5)
    assert wait_until(lambda: node.counters['accel_cmd.out_of_order'] >= 1)
    assert all(t == 0 for t in bench.recorder.targets[1])
    assert bench.wheel_speeds() == [0.0, 0.0]


def test_cmd_vel_for_teleoperation_with_accel_cmd_priority(bench):
    node = bench.start()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    # Both fresh: accel_cmd (zero acceleration) wins, nothing moves.  The two topics are not
    # ordered with each other, so accel_cmd is on the bridge before the first cmd_vel is sent.
    assert wait_until(lambda: node.core.gates['accel_cmd'].last is not None,
                      tick=lambda: bench.accel(0.0), period_s=0.02)
    # and cmd_vel's subscription is matched too (discovery is per topic): without it the
    # accel_cmd stream ends with nothing fresh, and the watchdog stop latches
    assert wait_until(lambda: node.core.gates['cmd_vel'].last is not None,
                      tick=lambda: (bench.accel(0.0), bench.twist(0.5)), period_s=0.02)
    for _ in range(40):
        bench.accel(0.0)
        bench.twist(0.5)
        time.sleep(0.01)
    assert max(abs(t) for t in bench.recorder.targets[1]) == 0
    # accel_cmd goes quiet: cmd_vel takes over and v reaches 0.5 m/s.
    assert wait_until(lambda: abs(bench.wheel_speeds()[0] * 0.17 - 0.5) < 0.01,
                      tick=lambda: bench.twist(0.5), period_s=0.02), (
        node.run_state, {k: v for k, v in node.counters.items() if v}, bench.wheel_speeds(),
        node.core.gates['cmd_vel'].admitted, node.core.gates['accel_cmd'].admitted)


def _expect_fault(bench: Bench, node: CanBridge, words: str) -> None:
    assert wait_until(lambda: node.run_state is RunState.FAULT)
    assert words in node.fault_reason
    assert wait_until(lambda: bench.bridge_status() is not None
                      and bench.bridge_status().level == DiagnosticStatus.ERROR
                      and words in bench.bridge_status().message), bench.bridge_status()


def _get_moving(bench: Bench) -> None:
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    node = bench.node
    assert node is not None
    assert wait_until(lambda: bench.wheel_speeds()[0] > 0.3, tick=lambda: bench.accel(0.8),
                      period_s=0.02), (node.run_state, node.fault_reason, node.counters)


def _no_motion_until_recovered(bench: Bench) -> None:
    for _ in range(30):
        bench.accel(0.8)
        time.sleep(0.01)
    assert all(abs(s) < 1e-3 for s in bench.wheel_speeds())


def test_lost_drive_heartbeat_stops_both_drives_until_recover(bench):
    node = bench.start()
    _get_moving(bench)
    bench.sim.drives[2].node.nmt.stop_heartbeat()
    _expect_fault(bench, node, 'right drive heartbeat lost')
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()))
    assert bench.all_in(State.QUICK_STOP_ACTIVE)
    response = bench.call('recover')
    assert not response.success and 'heartbeat lost' in response.message
    _no_motion_until_recovered(bench)
    bench.sim.drives[2].node.nmt.start_heartbeat(50)
    assert wait_until(lambda: bench.sim.drives[2].node.nmt._send_task is not None)
    assert wait_until(lambda: bench.call('recover').success)
    assert wait_until(lambda: node.run_state is RunState.ENABLED)
    assert wait_until(lambda: bench.wheel_speeds()[0] > 0.1, tick=lambda: bench.accel(0.5),
                      period_s=0.02)


def test_emcy_and_fault_stop_both_drives_and_recover(bench):
    node = bench.start()
    _get_moving(bench)
    bench.sim.drives[1].inject_fault(FaultKind.OVER_CURRENT)
    _expect_fault(bench, node, 'continuous over-current')
    assert wait_until(lambda: bench.sim.drives[1].state is State.FAULT
                      and bench.sim.drives[2].state is State.QUICK_STOP_ACTIVE)
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()))
    _no_motion_until_recovered(bench)
    assert bench.call('enable').success is False  # enable does not clear a fault
    response = bench.call('recover')
    assert response.success, response.message
    assert wait_until(lambda: node.run_state is RunState.ENABLED)
    assert bench.all_in(State.OPERATION_ENABLED)
    assert node.counters['recover_attempts'] == 1


def test_recovery_is_retried_by_policy_and_reports_failure(bench):
    # (an enable timeout above this machine's stalls: 0.3 s timed the first enable out once)
    node = bench.start(**{'recover.max_attempts': 2, 'drives.enable_timeout_s': 1.0})
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED)), (
        node.fault_reason, bench.states)
    bench.sim.drives[2].inject_fault(FaultKind.ENCODER, persistent=True)
    _expect_fault(bench, node, 'encoder')
    assert bench.call('recover').success
    assert wait_until(lambda: 'recovery failed after 2 attempts' in node.fault_reason), (
        node.fault_reason, bench.states, bench.drive_states())
    origin = node.fault_reason.split('; fault: ', 1)[1]  # the fault that started it, once
    assert '0x7305 incremental sensor 1 fault (encoder)' in origin and 'recovery' not in origin
    assert node.run_state is RunState.FAULT and node.counters['recover_attempts'] == 2
    bench.sim.drives[2].clear_fault()
    assert bench.call('recover').success
    assert wait_until(lambda: node.run_state is RunState.ENABLED)


def test_a_drive_in_fault_without_emcy_stops_both(bench):
    node = bench.start()
    _get_moving(bench)
    with bench.sim.drives[2]._lock:  # a drive that faults silently (no EMCY frame)
        bench.sim.drives[2].state = State.FAULT
    _expect_fault(bench, node, 'right drive in Fault (last EMCY: none)')
    assert wait_until(lambda: bench.sim.drives[1].state is State.QUICK_STOP_ACTIVE)
    assert wait_until(lambda: abs(bench.wheel_speeds()[0]) < 1e-3)


def test_a_drive_leaving_nmt_operational_stops_both(bench):
    node = bench.start()
    _get_moving(bench)
    # Another master (a service tool) puts the left drive into pre-operational: no more PDOs.
    bench.spy_bus.send(can.Message(arbitration_id=0x000, data=[0x80, 1], is_extended_id=False))
    assert wait_until(lambda: node.run_state is RunState.FAULT)
    assert ('left drive left NMT operational' in node.fault_reason
            or 'no TPDO from the left drive' in node.fault_reason)
    # the left drive lost its connection (0x6007 = 1: Fault), the bridge quick-stopped the other
    assert wait_until(lambda: all(s in (State.QUICK_STOP_ACTIVE, State.FAULT)
                                  for s in bench.drive_states()))
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()))


def test_send_error_stops_the_drives(bench):
    node = bench.start()
    _get_moving(bench)
    node.master.bus.shutdown()  # the adapter goes away under the bridge
    _expect_fault(bench, node, 'CAN send error')
    # Nothing reaches the drives any more: they stop by their heartbeat consumer.
    assert wait_until(lambda: all(d.heartbeat_lost for d in bench.sim.drives.values()))
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()))
    assert wait_until(lambda: bench.all_in(State.FAULT))  # 0x6007 = 1: a lost connection


def test_bus_off_stops_the_drives(bench):
    node = bench.start()
    _get_moving(bench)
    # A SocketCAN error frame of class CAN_ERR_BUSOFF (0x40), as the kernel sends it.
    bench.spy_bus.send(can.Message(arbitration_id=0x40, is_error_frame=True,
                                   is_extended_id=False, data=bytes(8)))
    _expect_fault(bench, node, 'bus-off')
    assert wait_until(lambda: bench.all_in(State.QUICK_STOP_ACTIVE))
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()))


def test_exception_in_a_callback_stops_the_drives(bench, monkeypatch):
    node = bench.start()
    _get_moving(bench)

    def broken(*args: Any, **kwargs: Any) -> None:
        raise ZeroDivisionError('injected')

    monkeypatch.setattr(node.core.limiter, 'step', broken)
    _expect_fault(bench, node, 'ZeroDivisionError: injected')
    assert node.counters['callback_exceptions'] >= 1
    assert wait_until(lambda: bench.all_in(State.QUICK_STOP_ACTIVE))
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()))


def test_halt_disable_and_enable_services(bench):
    node = bench.start()
    _get_moving(bench)
    assert bench.call('halt').success
    assert wait_until(lambda: bench.all_in(State.QUICK_STOP_ACTIVE))
    _no_motion_until_recovered(bench)  # halted: commands are ignored
    assert bench.call('enable').success
    _get_moving(bench)
    assert bench.call('disable').success
    assert wait_until(lambda: bench.all_in(State.SWITCH_ON_DISABLED))
    assert node.run_state is RunState.DISABLED
    assert bench.call('recover').message.startswith('nothing to recover')


def test_deactivate_and_shutdown_stop_and_disable_the_drives(bench):
    node = bench.start()
    _get_moving(bench)
    node.trigger_deactivate()
    assert bench.all_in(State.SWITCH_ON_DISABLED)
    assert all(abs(s) < 1e-3 for s in bench.wheel_speeds())
    assert wait_until(lambda: all(not d.nmt_operational for d in bench.sim.drives.values()))
    node.trigger_activate()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    _get_moving(bench)
    node.trigger_shutdown()
    assert bench.all_in(State.SWITCH_ON_DISABLED)
    assert node.master is None


def test_destroy_while_moving_disables_the_drives(bench):
    node = bench.start()
    _get_moving(bench)
    bench.bridge_executor.remove_node(node)
    node.destroy_node()
    bench.node = None
    assert bench.all_in(State.SWITCH_ON_DISABLED)
    assert all(abs(s) < 1e-3 for s in bench.wheel_speeds())


@pytest.mark.parametrize('name, value, words', [
    ('drives.right.node_id', 1, 'drives.right.node_id'),
    ('cmd_timeout_s', 0.015, 'cmd_timeout_s'),
    ('geometry.encoder_counts_per_rev', 1000, 'geometry.encoder_counts_per_rev'),
    ('drives.left.node_id', 9, 'no boot-up'),
])
def test_bad_configuration_fails_at_configure_with_the_parameter_name(bench, name, value, words):
    node = bench.start(**{name: value, 'drives.boot_timeout_s': 0.2})
    assert node.master is None and node.core is None
    assert words in node.fault_reason
    assert bench.sim.drives[2].state is not State.OPERATION_ENABLED


def test_the_sim_params_file_runs_the_bridge(bench):
    config = Path(__file__).resolve().parents[1] / 'config' / 'can_bridge_sim.yaml'
    bench.node = CanBridge(context=bench.context, cli_args=[
        '--ros-args', '--params-file', str(config), '-p', f'can.channel:={bench.channel}'])
    bench.bridge_executor.add_node(bench.node)
    assert bench.node.get_parameter('geometry.gear_ratio').value == 20.0
    assert wait_until(lambda: bench.wheel_speeds()[0] > 0.5 and bench.wheel_speeds()[1] > 0.5,
                      tick=lambda: bench.accel(0.5), period_s=0.02)


def test_parameter_descriptors(bench):
    node = bench.start()
    channel = node.describe_parameters(['can.channel'])[0]
    assert channel.read_only
    timeout = node.describe_parameters(['cmd_timeout_s'])[0]
    assert timeout.floating_point_range[0].from_value == pytest.approx(0.01)
    assert '[s]' in timeout.description
    result = node.set_parameters([Parameter('cmd_timeout_s', value=0.0)])[0]
    assert not result.successful  # the watchdog cannot be disabled
    result = node.set_parameters([Parameter('can.channel', value='can1')])[0]
    assert not result.successful


def test_limits_are_tuned_at_run_time(bench):
    node = bench.start()
    assert wait_until(lambda: bench.wheel_speeds()[0] * 0.17 > 0.9,
                      tick=lambda: bench.accel(0.8), period_s=0.02)
    result = node.set_parameters([Parameter('limits.linear.x.max_velocity', value=0.4)])[0]
    assert result.successful
    # Comes down to the new limit at the deceleration limit, and stays there.
    assert wait_until(lambda: abs(bench.wheel_speeds()[0] * 0.17 - 0.4) < 0.01,
                      tick=lambda: bench.accel(0.8), period_s=0.02)
    assert node.run_state is RunState.ENABLED
    result = node.set_parameters([Parameter('cmd_timeout_s', value=0.015)])[0]
    assert not result.successful and 'cmd_timeout_s' in result.reason
    assert node.config.cmd_timeout_s == 0.6  # the bench's, unchanged


def test_profile_torque_mode_maps_acceleration_to_torque(bench):
    node = bench.start(**{'drives.mode': 'profile_torque', 'drives.allow_profile_torque': True})
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    assert wait_until(lambda: bench.sim.drives[1].target_torque_permille > 0,
                      tick=lambda: bench.accel(0.5), period_s=0.02)
    assert bench.sim.drives[2].target_torque_permille < 0  # mirrored right drive
    assert node.config.mode.name == 'PROFILE_TORQUE'


@pytest.mark.filterwarnings('error::pytest.PytestUnhandledThreadExceptionWarning')
def test_main_stops_and_disables_the_drives_on_sigint():
    # rclpy shuts its context down on SIGINT before the node is destroyed: the feedback thread's
    # publishes must not fail (and latch a fault) while the drives are being stopped
    if threading.current_thread() is not threading.main_thread():
        pytest.skip('signals need the main thread')
    channel = f'test-bridge-{uuid.uuid4().hex}'
    sim = start_sim_drives(channel, [1, 2])
    moving = threading.Event()

    def interrupt() -> None:
        if wait_until(lambda: all(d.state is State.OPERATION_ENABLED
                                  for d in sim.drives.values()), timeout_s=10.0):
            moving.set()
        os.kill(os.getpid(), signal.SIGINT)

    killer = threading.Thread(target=interrupt, daemon=True)
    killer.start()
    try:
        # the drives share this process: the sim file's timeouts, as sim-can gives them (with
        # the chair's 0.3 s a start-up stall latched FAULT before the drives enabled, once in a
        # full make test); the stop below must then come from the shutdown, not a timeout
        main(['--ros-args', '-p', 'autostart:=true', '-p', 'can.interface:=virtual',
              '-p', f'can.channel:={channel}', '-p', 'drives.heartbeat_timeout_s:=1.0',
              '-p', 'drives.master_heartbeat_timeout_ms:=1000',
              '-p', 'drives.rpdo_timeout_ms:=1000'])
        killer.join(timeout=10.0)
        assert moving.is_set()
        assert all(d.state is State.SWITCH_ON_DISABLED for d in sim.drives.values())
        assert all(not d.nmt_operational for d in sim.drives.values())
    finally:
        sim.stop()


def test_a_joy_deflection_takes_over_from_autonomy_until_enable_with_the_stick_neutral(bench):
    """Issue 11: the occupant's joystick always wins (the rules: test_bridge_joystick.py)."""
    node = bench.start()
    _get_moving(bench)
    assert node.run_state is RunState.ENABLED

    def autonomy_and_stick(forward: float, turn: float) -> None:
        bench.accel(0.5)  # the controller would go on commanding until it sees 'manual'
        bench.joy(forward, turn)

    # The joystick's driver publishes the stick at rest (a stick must be seen neutral
    # before it drives: issue 15).
    assert wait_until(lambda: 'joy' in node.core.centred_sticks(),
                      tick=lambda: autonomy_and_stick(0.0, 0.0), period_s=0.02)
    # Stick to the left, no forward: the chair turns on the spot, autonomy or not.
    assert wait_until(lambda: bench.states[-1] == 'manual',
                      tick=lambda: autonomy_and_stick(0.0, 1.0), period_s=0.02)
    assert node.run_state is RunState.MANUAL
    assert wait_until(lambda: bench.wheel_speeds()[0] < -0.5 < 0.5 < bench.wheel_speeds()[1],
                      tick=lambda: autonomy_and_stick(0.0, 1.0), period_s=0.02), (
        bench.wheel_speeds())
    # The user's maximum turn rate (0.8 rad/s) through the limiter: wheel speeds
    # -/+ 0.8 * 0.275 / 0.17 rad/s.
    assert wait_until(lambda: bench.wheel_speeds() == pytest.approx([-1.294, 1.294], abs=0.02),
                      tick=lambda: autonomy_and_stick(0.0, 1.0), period_s=0.02), (
        bench.wheel_speeds())
    response = bench.call('enable')
    assert not response.success and 'deflected' in response.message
    assert node.run_state is RunState.MANUAL
    # Released: the chair comes to rest and autonomy's commands do not move it.
    assert wait_until(lambda: all(abs(s) < 1e-3 for s in bench.wheel_speeds()),
                      tick=lambda: autonomy_and_stick(0.0, 0.0), period_s=0.02)
    assert node.run_state is RunState.MANUAL
    response = bench.call('enable')
    assert response.success, response.message
    assert wait_until(lambda: bench.states[-1] == 'enabled')
    assert wait_until(lambda: bench.wheel_speeds()[0] > 0.3, tick=lambda: bench.accel(0.5),
                      period_s=0.02)
    assert node.counters['joystick_takeovers'] == 1


def test_where_tf2_msgs_is_missing_the_bridge_says_tf_is_off(bench):
    try:
        import tf2_msgs.msg  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip('tf2_msgs is importable here: /tf is tested in test_bridge_tf.py')
    node = bench.start()
    assert node.tf_pub is None
    assert wait_until(lambda: len(bench.odom) > 3)


def test_the_bridge_logs_its_events_through_its_node_logger(bench):
    """Issue 17, 4: the CAN layer's records reach the node's logger (so /rosout), once."""
    import logging

    from wheelchair_control.nodes.common import NodeLogHandler

    bench.start()
    can_logger = logging.getLogger('wheelchair_control.can')
    assert [h for h in can_logger.handlers if isinstance(h, NodeLogHandler)]
    assert not can_logger.propagate  # not printed twice


def test_cmd_vel_as_plain_twist_for_nav2(bench):
    """Issue 17 item 3: Nav2 Jazzy publishes Twist; a Twist publisher never matched before."""
    from geometry_msgs.msg import Twist
    node = bench.start(**{'cmd_vel.stamped': False})
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    # Nav2 in a participant of its own (the probe's TwistStamped publisher on cmd_vel and a
    # Twist one cannot share a DDS participant)
    nav2 = rclpy.Context()
    rclpy.init(context=nav2)
    try:
        planner = rclpy.create_node('controller_server', context=nav2)
        pub = planner.create_publisher(Twist, 'cmd_vel', 10)

        def send() -> None:
            msg = Twist()
            msg.linear.x = 0.4
            pub.publish(msg)

        assert wait_until(lambda: bench.wheel_speeds()[0] * 0.17 > 0.3, tick=send,
                          period_s=0.02), (node.run_state, node.counters)
        assert node.run_state is RunState.ENABLED
        planner.destroy_node()
    finally:
        rclpy.try_shutdown(context=nav2)


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs the right (root here)')
def _all_threads_normal() -> None:
    """Put every thread of this (the test) process back at SCHED_OTHER."""
    for tid in os.listdir('/proc/self/task'):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def test_realtime_priority_puts_the_sync_thread_under_fifo(bench):
    """
    Issue 16: realtime.priority runs the SYNC thread under SCHED_FIFO, the process one below.

    The bridge's other threads may hold the GIL its step needs (BENCHMARKS.md); here the
    process is the test's, which is put back at normal scheduling afterwards.
    """
    try:
        node = bench.start(**{'realtime.priority': 20})
        assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
        sync = next(t for t in threading.enumerate() if t.name == 'can_bridge-sync')
        assert wait_until(lambda: os.sched_getscheduler(sync.native_id) == os.SCHED_FIFO)
        assert os.sched_getparam(sync.native_id).sched_priority == 20
        main = threading.main_thread().native_id
        assert os.sched_getscheduler(main) == os.SCHED_FIFO
        assert os.sched_getparam(main).sched_priority == 19
        assert node.run_state is RunState.ENABLED
    finally:
        _all_threads_normal()


def test_a_deactivate_activate_cycle_comes_back_enabled(bench):
    """
    Issue 17 item 2: deactivate, wait, activate ends in enabled, not in a fault.

    Deactivated the drives' heartbeat consumer fired (0x8130) 1 s later; activate then met an
    RPDO deadline counted from before the deactivate (0x8250).
    """
    node = bench.start()
    _get_moving(bench)
    node.trigger_deactivate()
    assert bench.all_in(State.SWITCH_ON_DISABLED)
    time.sleep(2.5)  # more than the bench's 1 s heartbeat and RPDO deadlines
    assert node.run_state is RunState.DISABLED, node.fault_reason
    node.trigger_activate()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    assert node.run_state is RunState.ENABLED, node.fault_reason
    time.sleep(0.5)
    assert node.run_state is RunState.ENABLED, node.fault_reason
    _get_moving(bench)


def test_restart_sync_loop_restarts_only_a_dead_thread(bench, monkeypatch):
    """The supervisor's seam (issue 16): no private names to restart a dead SYNC loop."""
    class Death(BaseException):
        pass

    node = bench.start()
    assert wait_until(lambda: bench.all_in(State.OPERATION_ENABLED))
    assert node.restart_sync_loop() is False  # alive: left alone
    thread, _ = node.sync_thread

    def die(*args: Any) -> None:
        raise Death('injected')

    monkeypatch.setattr(node.core, 'step', die)
    assert wait_until(lambda: not thread.is_alive())
    monkeypatch.undo()
    assert node.restart_sync_loop() is True
    assert node.sync_thread[0] is not thread and node.sync_thread[0].is_alive()

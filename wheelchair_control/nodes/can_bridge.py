"""
``can_bridge``: the CiA 402 CAN bridge between the controller and the two wheel drives.

A managed (lifecycle) node; with ``autostart`` it configures and activates itself.

- configure: check the parameters (:mod:`wheelchair_control.can.bridge_params`), open the bus,
  start the bridge heartbeat, boot and configure both drives by NMT and SDO (blocking, bounded by
  the boot and SDO timeouts; a bad configuration fails here with a message that names the
  parameter).
- activate: request Operation Enabled and start the SYNC thread.  Every SYNC period (wall clock:
  the drives' time base) the bridge integrates the latest command through the limiter, sends one
  RPDO per drive, then SYNC.  A new ``accel_cmd`` is also integrated and sent at once, so that it
  reaches the bus without waiting for the next period.  The SYNC loop is a plain thread rather
  than an rclpy timer: it keeps the executor's per-wake overhead off the 100 Hz path.
- feedback: TPDOs, heartbeats and EMCYs arrive on canopen's notifier thread and go through a
  queue to the bridge's feedback thread, which runs odometry, joint states and the safety checks
  and publishes (rclpy publishers are thread-safe).  A guard condition or timer in the executor
  would cost one executor wake per frame; at 100 Hz that overhead dominated the bridge's CPU.
- every callback, the SYNC loop and the services take one lock, so the state below is never seen
  half-updated; nothing that holds it blocks for more than a few frames' send time.
- deactivate, cleanup, shutdown, errors, SIGINT: the drives are ramped down by quick stop and
  disabled before the bus closes.

Safety: a command watchdog that cannot be disabled; commands stamped too old or in the future
are refused and counted; a command is fresh for ``cmd_timeout_s`` from its stamp, not from its
arrival, so one delayed on its way (or stamped before the previous one) cannot keep the chair
going, and is dropped and counted; NaN / inf commands are dropped and counted; a lost
heartbeat, an EMCY, a drive in Fault, a send error, bus-off or an exception in a callback stop
both drives and latch FAULT (ERROR on ``/diagnostics``) until ``~/recover`` succeeds.  The
services are non-blocking: their response says whether the request was accepted; completion is
on ``/diagnostics``.
"""

from __future__ import annotations

import enum
import functools
import math
import queue
import threading
import time
from typing import Any, Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, TwistStamped
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import Node, State as LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from wheelchair_control.can.bridge_params import BridgeConfig, bridge_config, CAN_BRIDGE
from wheelchair_control.can.cia402 import Mode, State
from wheelchair_control.can.drive import (Cia402Drive, DriveEvent, Feedback, HeartbeatEvent,
                                          HeartbeatEventKind, NMT_OPERATIONAL, nmt_state_name)
from wheelchair_control.can.emcy import EmcyEvent
from wheelchair_control.can.errors import CanLayerError
from wheelchair_control.can.limiter import BodyLimiter, WheelSetpoint
from wheelchair_control.can.master import CanMaster
from wheelchair_control.can.odometry import EncoderOdometry
from wheelchair_control.can.units import position_delta_inc
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.nodes.can_msgs_util import (declare_from_spec, diagnostic_status,
                                                    joint_state_msg, odometry_msg,
                                                    parameter_values)
from wheelchair_control.nodes.conversions import stamp_to_s

#: Longest controlled ramp to zero when stopping the bridge [s] (1.2 m/s at 1.5 m/s^2: 0.8 s).
RAMP_TIMEOUT_S = 3.0
#: Longest time to bring the wheels to rest by quick stop when stopping the bridge [s].
STOP_TIMEOUT_S = 1.5
#: Wheel speed under which a wheel counts as stopped [rad/s].
STOPPED_WHEEL_RAD_S = 0.01
#: Number of SYNC periods of DISABLE VOLTAGE sent after a stop.
DISABLE_PERIODS = 3
#: Heartbeat periods after activation during which a drive may still report its old NMT state.
NMT_GRACE_PERIODS = 3
#: Longest wait of the feedback thread for an event, which bounds its stop time [s].
FEEDBACK_POLL_S = 0.1
#: Bits on the wire of one CAN 2.0A frame with 8 data bytes, with stuffing, for bus load [bit].
BITS_PER_FRAME = 135


class RunState(enum.Enum):
    """What the bridge does with the drives while active."""

    DISABLED = 'disabled'
    ENABLED = 'enabled'
    HALTED = 'halted'
    FAULT = 'fault'
    RECOVERING = 'recovering'


class CanBridge(Node):
    """
    The CAN bridge node.

    Parameters
    ----------
    kwargs:
        Passed to :class:`rclpy.lifecycle.Node` (``parameter_overrides``, ``context`` ...).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(CAN_BRIDGE.node_name, **kwargs)
        declare_from_spec(self, CAN_BRIDGE)
        self.config: BridgeConfig | None = None
        self.master: CanMaster | None = None
        self.drives: list[Cia402Drive] = []
        self.run_state = RunState.DISABLED
        self.fault_reason = ''
        self._fault_origin = ''
        self.counters = {'refused_stale': 0, 'refused_future': 0, 'dropped_non_finite': 0,
                         'dropped_out_of_order': 0, 'dropped_stale_on_arrival': 0,
                         'send_errors': 0, 'watchdog_stops': 0, 'recover_attempts': 0,
                         'callback_exceptions': 0}
        self._events: queue.SimpleQueue[DriveEvent] = queue.SimpleQueue()
        self._active = False
        self._activated_monotonic_s = 0.0
        self._limiter: BodyLimiter | None = None
        self._odometry: EncoderOdometry | None = None
        self._setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._accel_cmd: tuple[float, float, float] | None = None  # (a, alpha, issued_s)
        self._rpdo_sent_between_syncs = False
        self._vel_cmd: tuple[float, float, float] | None = None  # (v, omega, issued_s)
        self._last_step_s: float | None = None
        self._enable_deadline_s: float | None = None
        self._enabled_since_s = 0.0
        self._watchdog_stopped = False
        self._recover_attempt = 0
        self._latest: dict[int, Feedback] = {}
        self._odom_base: dict[int, Feedback] = {}
        self._wheel_angle_rad = [0.0, 0.0]
        self._last_odom_s: float | None = None
        self._frames_at_last_diag = (0, time.monotonic())
        self.odom_published = 0
        self._lock = threading.RLock()
        self._sync_thread: threading.Thread | None = None
        self._sync_stop = threading.Event()
        self._feedback_thread: threading.Thread | None = None
        self._feedback_stop = threading.Event()
        self._subscriptions_made: list[Any] = []
        self.odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.joint_pub = self.create_publisher(JointState, 'joint_states', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        for name, handler in (('~/enable', self._srv_enable), ('~/disable', self._srv_disable),
                              ('~/halt', self._srv_halt), ('~/recover', self._srv_recover)):
            self.create_service(Trigger, name, self._locked(handler))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        diag_rate = float(self.get_parameter('diagnostics_rate_hz').value)
        self._diag_timer = self.create_timer(1.0 / diag_rate,
                                             self._guarded(self.publish_diagnostics))
        if self.get_parameter('autostart').value:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # ------------------------------------------------------------------ parameters

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a change that would make the configuration invalid (with the reason)."""
        values = parameter_values(self, CAN_BRIDGE)
        values.update({p.name: p.value for p in params})
        try:
            bridge_config(values)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        """Apply tunable parameters (limits, timeouts, names) to a configured bridge."""
        if self.config is None or self._limiter is None or self._odometry is None:
            return  # read at the next configure
        config = bridge_config(parameter_values(self, CAN_BRIDGE))
        with self._lock:
            self.config = config
            self._limiter.limits = config.limits
            self._limiter.linear.limits = config.limits.linear
            self._limiter.angular.limits = config.limits.angular
            self._odometry.noise = config.odom_noise
        self.get_logger().info('parameters applied: ' + ', '.join(p.name for p in params))

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            config = bridge_config(parameter_values(self, CAN_BRIDGE))
        except ConfigError as err:
            self.get_logger().error(f'configuration refused: {err}')
            self.fault_reason = f'configuration refused: {err}'
            return TransitionCallbackReturn.FAILURE
        self.config = config
        try:
            bus_kwargs = {'receive_own_messages': False} if config.interface == 'virtual' else {}
            self.master = CanMaster(config.interface, config.channel, config.bitrate,
                                    config.master_node_id, **bus_kwargs)
            self.master.arm_heartbeat(config.heartbeat_period_s)
            self.drives = [Cia402Drive(self.master.network, config.left, self._events),
                           Cia402Drive(self.master.network, config.right, self._events)]
            for drive in self.drives:
                drive.configure(config.boot_timeout_s)
        except CanLayerError as err:
            self.get_logger().error(f'configure failed: {err}')
            self.fault_reason = f'configure failed: {err}'
            self._close_bus()
            self.config = None
            return TransitionCallbackReturn.FAILURE
        self._limiter = BodyLimiter(config.limits, config.geometry)
        self._odometry = EncoderOdometry(config.geometry.left_wheel_radius_m,
                                         config.geometry.right_wheel_radius_m,
                                         config.geometry.wheel_separation_m, config.odom_noise)
        self._subscriptions_made = [
            self.create_subscription(AccelStamped, 'accel_cmd',
                                     self._guarded(self._on_accel_cmd), 10)]
        if config.cmd_vel_enabled:
            self._subscriptions_made.append(self.create_subscription(
                TwistStamped, 'cmd_vel', self._guarded(self._on_cmd_vel), 10))
        self.fault_reason = ''
        self.run_state = RunState.DISABLED
        self._latest, self._odom_base, self._last_odom_s = {}, {}, None
        self._wheel_angle_rad = [0.0, 0.0]
        self._feedback_stop.clear()
        self._feedback_thread = threading.Thread(target=self._feedback_loop,
                                                 name='can_bridge-feedback', daemon=True)
        self._feedback_thread.start()
        self.get_logger().info(
            f'configured on {config.interface}/{config.channel}: drives '
            f'{config.left.node_id} (left) and {config.right.node_id} (right) in mode '
            f'{config.mode.name}, SYNC every {config.sync_period_s * 1000:g} ms')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.config is not None
        try:
            for drive in self.drives:
                drive.start()  # NMT Operational again after a deactivate
        except CanLayerError as err:
            self.get_logger().error(f'activate failed: {err}')
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._active = True
            self._activated_monotonic_s = time.monotonic()
            self._reset_motion()
            self._request_enable()
        self._sync_stop.clear()
        self._sync_thread = threading.Thread(target=self._sync_loop, name='can_bridge-sync',
                                             daemon=True)
        self._sync_thread.start()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._stop_sync_loop()
        with self._lock:
            self.stop_drives()
            self.run_state = RunState.DISABLED
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error('lifecycle error: stopping the drives')
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Stop and disable the drives, close the bus, then destroy the node."""
        self._teardown()
        super().destroy_node()

    def _teardown(self) -> None:
        self._active = False
        self._stop_sync_loop()
        with self._lock:
            if self.master is not None:
                self.stop_drives()
            for sub in self._subscriptions_made:
                self.destroy_subscription(sub)
            self._subscriptions_made = []
        self._feedback_stop.set()
        if self._feedback_thread is not None:
            self._feedback_thread.join()
            self._feedback_thread = None
        with self._lock:
            self._close_bus()

    def _stop_sync_loop(self) -> None:
        self._sync_stop.set()
        if self._sync_thread is not None and self._sync_thread is not threading.current_thread():
            self._sync_thread.join()
        self._sync_thread = None

    def _sync_loop(self) -> None:
        """Run one control step per SYNC period until stopped (the SYNC thread)."""
        assert self.config is not None
        period = self.config.sync_period_s
        step = self._guarded(self._on_sync_period)
        next_s = time.monotonic()
        while not self._sync_stop.is_set():
            next_s += period
            delay = next_s - time.monotonic()
            if delay < -period:
                next_s = time.monotonic()  # overrun by more than a period: do not catch up
            elif delay > 0.0 and self._sync_stop.wait(delay):
                return
            step()

    def _feedback_loop(self) -> None:
        """
        Take drive events off the queue and handle them until stopped (feedback thread).

        Odometry and joint states are this thread's own state and run without the lock, so that
        a control step in progress never delays them; everything that can latch a fault takes it.
        """
        handle_locked = self._guarded(self._on_event)
        while not self._feedback_stop.is_set():
            try:
                event = self._events.get(timeout=FEEDBACK_POLL_S)
            except queue.Empty:
                continue
            if isinstance(event, Feedback) and event.state is not State.FAULT:
                self._run_guarded(self._on_feedback, (event,))
            else:
                handle_locked(event)

    def _close_bus(self) -> None:
        if self.master is not None:
            for drive in self.drives:
                self.master.network.nodes.pop(drive.config.node_id, None)
            self.master.close()
        self.master = None
        self.drives = []

    # ------------------------------------------------------------------ stopping

    def stop_drives(self, timeout_s: float = STOP_TIMEOUT_S) -> bool:
        """
        Bring both drives to a stop and disable them (blocking, each phase bounded).

        Unless in FAULT, the setpoint first ramps to zero at the deceleration limits (for at
        most :data:`RAMP_TIMEOUT_S`), as a person on the chair expects.  Then a zero setpoint
        with QUICK STOP is sent each SYNC period until both wheels are below
        :data:`STOPPED_WHEEL_RAD_S` or ``timeout_s`` [s] passes, then DISABLE VOLTAGE, then NMT
        pre-operational.  Returns True when the wheels were seen at rest.  Never raises: a bus
        that cannot send leaves the drives to their own heartbeat consumer.
        """
        if self.master is None or self.config is None:
            return True
        period = self.config.sync_period_s
        stopped = False
        try:
            self._ramp_to_zero(period)
            for drive in self.drives:
                drive.request_state(State.QUICK_STOP_ACTIVE)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                self._send_all((0, 0))
                self.master.send_sync()
                self.master.tick_heartbeat()
                stopped = self._wheels_at_rest()
                if stopped:
                    break
                time.sleep(period)
            for drive in self.drives:
                drive.request_state(State.SWITCH_ON_DISABLED)
            disabled = 0
            while disabled < DISABLE_PERIODS and time.monotonic() < deadline + timeout_s:
                self._send_all((0, 0))
                self.master.send_sync()
                self.master.tick_heartbeat()
                time.sleep(period)
                if all(d.state in (State.SWITCH_ON_DISABLED, State.FAULT) for d in self.drives):
                    disabled += 1
            for drive in self.drives:
                drive.enter_pre_operational()
        except CanLayerError as err:
            self.get_logger().error(f'stopping the drives: {err}; the drives stop by '
                                    'themselves when the bridge heartbeat stops')
            self.master.stop_heartbeat()
            return False
        if not stopped:
            self.get_logger().error(f'the wheels did not stop within {timeout_s:g} s')
        self._reset_motion()
        return stopped

    def _ramp_to_zero(self, period_s: float) -> None:
        """Ramp the setpoint to zero at the deceleration limits while both drives follow."""
        assert self.master is not None
        limiter = self._limiter
        if limiter is None or self.run_state is RunState.FAULT:
            return
        deadline = time.monotonic() + RAMP_TIMEOUT_S
        last = time.monotonic()
        while (not limiter.at_rest and time.monotonic() < deadline
               and all(d.state is State.OPERATION_ENABLED for d in self.drives)):
            time.sleep(period_s)
            now = time.monotonic()
            self._setpoint = limiter.step_towards(now - last, 0.0, 0.0, stop=True)
            last = now
            self._send_all(self._drive_targets())
            self.master.send_sync()
            self.master.tick_heartbeat()

    def _wheels_at_rest(self) -> bool:
        assert self.config is not None
        geometry = self.config.geometry
        for drive, side in zip(self.drives, ('left', 'right')):
            feedback = drive.feedback
            if feedback is None or feedback.state is State.OPERATION_ENABLED:
                return False
            speed = geometry.drive_to_wheel_velocity(side, feedback.velocity_inc_s)
            if abs(speed) > STOPPED_WHEEL_RAD_S:
                return False
        return True

    def _reset_motion(self) -> None:
        if self._limiter is not None:
            self._limiter.reset()
        self._setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._accel_cmd = None
        self._vel_cmd = None
        self._last_step_s = None
        self._watchdog_stopped = False

    def _latch_fault(self, reason: str) -> None:
        """Stop both drives and stay in FAULT until ~/recover (logs once per fault)."""
        for drive in self.drives:
            drive.request_state(State.QUICK_STOP_ACTIVE)
        if self.run_state is RunState.FAULT:
            return
        self.get_logger().error(f'FAULT, stopping both drives: {reason}')
        self.fault_reason = reason
        self._fault_origin = reason
        self.run_state = RunState.FAULT
        self._enable_deadline_s = None
        self._reset_motion()
        self.publish_diagnostics()

    def _locked(self, handler: Callable[..., Any]) -> Callable[..., Any]:
        """Wrap a service handler so that it runs under the bridge lock."""
        @functools.wraps(handler)
        def wrapper(*args: Any) -> Any:
            with self._lock:
                return handler(*args)
        return wrapper

    def _guarded(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """Wrap a callback: run it under the lock; an exception stops the drives, latches FAULT."""
        @functools.wraps(callback)
        def wrapper(*args: Any) -> Any:
            with self._lock:
                return self._run_guarded(callback, args)
        return wrapper

    def _run_guarded(self, callback: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        try:
            return callback(*args)
        except Exception as err:  # the callback boundary: stop, report, carry on
            with self._lock:
                self.counters['callback_exceptions'] += 1
                self._latch_fault(f'exception in {callback.__name__}: '
                                  f'{type(err).__name__}: {err}')
                try:
                    self._send_all((0, 0))
                except CanLayerError:
                    pass
            return None

    # ------------------------------------------------------------------ commands

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stamp_ok(self, stamp_s: float, now_s: float) -> bool:
        assert self.config is not None
        if stamp_s == 0.0:
            return True  # unstamped: judged by its arrival time only
        if now_s - stamp_s > self.config.cmd_max_age_s:
            self.counters['refused_stale'] += 1
            self.get_logger().warn('command refused: stamped too long ago',
                                   throttle_duration_sec=1.0)
            return False
        if stamp_s - now_s > self.config.cmd_max_future_s:
            self.counters['refused_future'] += 1
            self.get_logger().warn('command refused: stamped in the future',
                                   throttle_duration_sec=1.0)
            return False
        return True

    def _finite(self, *values: float) -> bool:
        if all(math.isfinite(v) for v in values):
            return True
        self.counters['dropped_non_finite'] += 1
        self.get_logger().warn('command dropped: NaN or infinite value', throttle_duration_sec=1.0)
        return False

    def _accept_command(self, kind: str, values: tuple[float, float], stamp: Any, now_s: float,
                        last: tuple[float, float, float] | None) -> float | None:
        """
        Check a command; return when it was issued, from which it is fresh for ``cmd_timeout_s``.

        That is its stamp (its arrival when unstamped, or stamped up to ``cmd_max_future_s``
        ahead), so that a command delayed on its way is not fresh for longer than one sent on
        time.  ``None`` drops it, counted: a NaN/inf value, a stamp too old or in the future,
        older than the last command of its ``kind`` (out of order), or arrived already older
        than ``cmd_timeout_s`` (it would never be fresh, and must not end a fresh one).
        """
        assert self.config is not None
        stamp_s = stamp_to_s(stamp)
        if not self._finite(*values) or not self._stamp_ok(stamp_s, now_s):
            return None
        issued = now_s if stamp_s == 0.0 else min(stamp_s, now_s)
        if stamp_s != 0.0 and last is not None and issued < last[2]:
            self.counters['dropped_out_of_order'] += 1
            self.get_logger().warn(f'{kind} dropped: stamped before the previous one',
                                   throttle_duration_sec=1.0)
            return None
        if now_s - issued > self.config.cmd_timeout_s:
            self.counters['dropped_stale_on_arrival'] += 1
            self.get_logger().warn(f'{kind} dropped: older than cmd_timeout_s on arrival',
                                   throttle_duration_sec=1.0)
            return None
        return issued

    def _on_accel_cmd(self, msg: AccelStamped) -> None:
        now = self._now_s()
        accel, alpha = msg.accel.linear.x, msg.accel.angular.z
        issued = self._accept_command('accel_cmd', (accel, alpha), msg.header.stamp, now,
                                      self._accel_cmd)
        if issued is None:
            return
        running = self._active and self.run_state is RunState.ENABLED
        teleoperated = self._fresh(self._vel_cmd, now) and not self._fresh(self._accel_cmd, now)
        if running and not teleoperated:
            # What was current (the previous acceleration, or rest) acted until now, the new
            # acceleration acts from now: each is applied for as long as it was current, not
            # rounded to whole SYNC periods.
            self._control_step(now, send_sync=False)
            self._accel_cmd = (accel, alpha, issued)
            return
        # accel_cmd takes over from cmd_vel at once
        self._accel_cmd = (accel, alpha, issued)
        if running:
            self._control_step(now, send_sync=False)

    def _on_cmd_vel(self, msg: TwistStamped) -> None:
        now = self._now_s()
        v, omega = msg.twist.linear.x, msg.twist.angular.z
        issued = self._accept_command('cmd_vel', (v, omega), msg.header.stamp, now,
                                      self._vel_cmd)
        if issued is not None:
            self._vel_cmd = (v, omega, issued)

    def _fresh(self, command: tuple[float, float, float] | None, now_s: float) -> bool:
        assert self.config is not None
        return command is not None and now_s - command[2] <= self.config.cmd_timeout_s

    # ------------------------------------------------------------------ control loop

    def _on_sync_period(self) -> None:
        self._control_step(self._now_s(), send_sync=True)

    def _check_health(self) -> None:
        assert self.config is not None and self.master is not None
        timeout_s = self.config.drive_heartbeat_timeout_s
        now = time.monotonic()
        for drive in self.drives:
            age = drive.heartbeat_age_s(now)
            if age > timeout_s:
                self._latch_fault(f'{drive.config.name} drive heartbeat lost '
                                  f'({age:.3f} s > {timeout_s:g} s)')
            feedback = drive.feedback
            since = max(self._activated_monotonic_s,
                        feedback.received_monotonic_s if feedback else 0.0)
            if now - since > timeout_s:
                self._latch_fault(f'no TPDO from the {drive.config.name} drive for '
                                  f'{now - since:.3f} s (> {timeout_s:g} s)')
            if drive.state is State.FAULT and self.run_state is not RunState.RECOVERING:
                self._latch_fault(self._in_fault_reason(drive))
        if self.master.bus_off:
            self._latch_fault('CAN bus-off')

    def _control_step(self, now_s: float, send_sync: bool) -> None:
        """
        Integrate the command, send the RPDOs (and SYNC): one control period.

        Between two SYNCs (``send_sync`` False: a command arrived) the RPDOs go out at most
        once, so that a storm of commands cannot flood the bus; the drives apply them at the
        next SYNC in any case.
        """
        assert self.config is not None and self._limiter is not None
        assert self.master is not None
        dt = 0.0 if self._last_step_s is None else max(0.0, now_s - self._last_step_s)
        self._last_step_s = now_s
        if send_sync:
            self._check_health()
        enabled = all(d.state is State.OPERATION_ENABLED for d in self.drives)
        moving = False
        if self.run_state is RunState.RECOVERING:
            self._step_recovery(now_s, enabled)  # moves on the next period, from rest
        elif self.run_state is RunState.ENABLED:
            if self._watchdog_stopped:
                if self._fresh(self._accel_cmd, now_s) or self._fresh(self._vel_cmd, now_s):
                    self._watchdog_stopped = False
                    self._request_enable(now_s)
            elif enabled:
                self._enable_deadline_s = None
                self._step_commands(dt, now_s)
                moving = True
            else:
                self._check_enable_deadline(now_s)
        elif self.run_state in (RunState.HALTED, RunState.DISABLED) and enabled:
            self._setpoint = self._limiter.step_towards(dt, 0.0, 0.0, stop=True)
            moving = True
            if self._limiter.at_rest:
                target = (State.QUICK_STOP_ACTIVE if self.run_state is RunState.HALTED
                          else State.SWITCH_ON_DISABLED)
                for drive in self.drives:
                    drive.request_state(target)
        if not moving:
            self._limiter.reset()
            self._setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        try:
            if send_sync or not self._rpdo_sent_between_syncs:
                self._send_all(self._drive_targets())
                self._rpdo_sent_between_syncs = not send_sync
            if send_sync:
                self.master.send_sync()
                self.master.tick_heartbeat()
        except CanLayerError as err:
            self.counters['send_errors'] += 1
            self.master.stop_heartbeat()  # the drives stop by themselves if frames still flow
            self._latch_fault(f'CAN send error: {err}')

    def _step_commands(self, dt: float, now_s: float) -> None:
        """Limiter step from the fresh command, or the watchdog ramp to zero then quick stop."""
        assert self._limiter is not None and self.config is not None
        accel_cmd, vel_cmd = self._accel_cmd, self._vel_cmd
        if accel_cmd is not None and self._fresh(accel_cmd, now_s):
            accel, alpha, _ = accel_cmd
            self._setpoint = self._limiter.step(dt, accel, alpha)
        elif vel_cmd is not None and self._fresh(vel_cmd, now_s):
            v, omega, _ = vel_cmd
            self._setpoint = self._limiter.step_towards(dt, v, omega)
        else:
            self._setpoint = self._limiter.step_towards(dt, 0.0, 0.0, stop=True)
            received = [c[2] for c in (self._accel_cmd, self._vel_cmd) if c is not None]
            quiet_s = now_s - max([self._enabled_since_s, *received])
            if self._limiter.at_rest and quiet_s > self.config.cmd_timeout_s:
                self._watchdog_stopped = True
                self.counters['watchdog_stops'] += 1
                self.get_logger().warn('no fresh command: wheels ramped to zero, quick stop',
                                       throttle_duration_sec=1.0)
                for drive in self.drives:
                    drive.request_state(State.QUICK_STOP_ACTIVE)

    def _request_enable(self, now_s: float | None = None) -> None:
        assert self.config is not None
        now = self._now_s() if now_s is None else now_s
        self._enable_deadline_s = now + self.config.enable_timeout_s
        self._enabled_since_s = now
        if self.run_state is not RunState.RECOVERING:
            self.run_state = RunState.ENABLED
        for drive in self.drives:
            drive.request_state(State.OPERATION_ENABLED)

    def _check_enable_deadline(self, now_s: float) -> None:
        if self._enable_deadline_s is not None and now_s > self._enable_deadline_s:
            states = ', '.join(f'{d.config.name}: {d.state.value}' for d in self.drives)
            self._latch_fault(f'drives did not reach operation enabled ({states})')

    def _step_recovery(self, now_s: float, enabled: bool) -> None:
        assert self.config is not None
        if enabled:
            self.get_logger().info(f'recovered after {self._recover_attempt} attempt(s)')
            self.run_state = RunState.ENABLED
            self.fault_reason = ''
            self._reset_motion()
            self._enabled_since_s = now_s
            self._enable_deadline_s = None
            return
        if self._enable_deadline_s is not None and now_s <= self._enable_deadline_s:
            return
        if self._recover_attempt >= self.config.recover_max_attempts:
            states = ', '.join(f'{d.config.name}: {d.state.value}' for d in self.drives)
            self.run_state = RunState.FAULT
            self.fault_reason = (f'recovery failed after {self._recover_attempt} attempts '
                                 f'({states}); fault: {self._fault_origin}')
            self.get_logger().error(self.fault_reason)
            for drive in self.drives:
                drive.request_state(State.QUICK_STOP_ACTIVE)
            return
        self._start_recovery_attempt(now_s)

    def _start_recovery_attempt(self, now_s: float) -> None:
        assert self.config is not None
        self._recover_attempt += 1
        self.counters['recover_attempts'] += 1
        self.get_logger().warn(f'recovery attempt {self._recover_attempt} of '
                               f'{self.config.recover_max_attempts}: fault reset, enable')
        self._enable_deadline_s = now_s + self.config.enable_timeout_s
        for drive in self.drives:
            drive.request_fault_reset()
            drive.request_state(State.OPERATION_ENABLED)

    def _drive_targets(self) -> tuple[int, int]:
        """Return the RPDO targets (inc/s, or per mille in torque mode) of the setpoint."""
        assert self.config is not None
        geometry = self.config.geometry
        sp = self._setpoint
        if self.config.mode is not Mode.PROFILE_TORQUE:
            return (geometry.wheel_to_drive_velocity('left', sp.left_rad_s),
                    geometry.wheel_to_drive_velocity('right', sp.right_rad_s))
        torque = self.config.torque
        left_nm, right_nm = torque.wheel_torques_nm(geometry, sp.accel_m_s2, sp.alpha_rad_s2)
        out = []
        limit = self.config.limits.max_wheel_velocity_rad_s
        for side, wheel_nm, drive in zip(('left', 'right'), (left_nm, right_nm), self.drives):
            feedback = drive.feedback
            if feedback is not None:  # torque mode: keep the wheel under its speed limit
                speed = geometry.drive_to_wheel_velocity(side, feedback.velocity_inc_s)
                if abs(speed) >= limit and wheel_nm * speed > 0.0:
                    wheel_nm = 0.0
            out.append(torque.drive_torque_permille(geometry, side, wheel_nm))
        return out[0], out[1]

    def _send_all(self, targets: Sequence[int]) -> None:
        for drive, target in zip(self.drives, targets):
            drive.send_setpoint(target)
            if self.master is not None:
                self.master.frames_sent += 1

    # ------------------------------------------------------------------ feedback

    def _on_event(self, event: DriveEvent) -> None:
        if isinstance(event, Feedback):
            self._on_drive_fault(event)
            self._on_feedback(event)
        elif isinstance(event, EmcyEvent):
            if not event.is_reset:
                name = self._drive_name(event.node_id)
                self._latch_fault(f'EMCY from the {name} drive: 0x{event.code:04X} '
                                  f'{event.words}')
        elif isinstance(event, HeartbeatEvent) and self._active and self.config is not None:
            since_activation_s = event.received_monotonic_s - self._activated_monotonic_s
            if since_activation_s <= 0.0:
                return  # from configure
            name = self._drive_name(event.node_id)
            if event.kind is HeartbeatEventKind.BOOTUP:
                self._latch_fault(f'the {name} drive rebooted')
            elif event.nmt_state != NMT_OPERATIONAL and since_activation_s > (
                    NMT_GRACE_PERIODS * self.config.left.heartbeat_period_ms / 1000.0):
                # (a heartbeat sent before our NMT start can still say pre-operational)
                self._latch_fault(f'the {name} drive left NMT operational '
                                  f'({nmt_state_name(event.nmt_state)})')

    @staticmethod
    def _in_fault_reason(drive: Cia402Drive) -> str:
        emcy = drive.last_emcy
        last = f'0x{emcy.code:04X} {emcy.words}' if emcy else 'none'
        return f'{drive.config.name} drive in Fault (last EMCY: {last})'

    def _drive_name(self, node_id: int) -> str:
        for drive in self.drives:
            if drive.config.node_id == node_id:
                return drive.config.name
        return f'node {node_id}'

    def _on_drive_fault(self, feedback: Feedback) -> None:
        """Latch FAULT for a drive whose TPDO reports Fault (called under the lock)."""
        if self._active and self.run_state not in (RunState.FAULT, RunState.RECOVERING):
            drive = next(d for d in self.drives if d.config.node_id == feedback.node_id)
            self._latch_fault(self._in_fault_reason(drive))

    def _on_feedback(self, feedback: Feedback) -> None:
        """Odometry and joint states from a pair of TPDOs (the feedback thread's own state)."""
        config, odometry = self.config, self._odometry
        if config is None or odometry is None:
            return
        self._latest[feedback.node_id] = feedback
        left_id, right_id = config.left.node_id, config.right.node_id
        if left_id not in self._latest or right_id not in self._latest:
            return
        left, right = self._latest.pop(left_id), self._latest.pop(right_id)
        now_s = self._now_s()
        if self._odom_base:
            geometry = config.geometry
            d_left = geometry.drive_to_wheel_angle('left', position_delta_inc(
                left.position_inc, self._odom_base[left_id].position_inc))
            d_right = geometry.drive_to_wheel_angle('right', position_delta_inc(
                right.position_inc, self._odom_base[right_id].position_inc))
            dt = 0.0 if self._last_odom_s is None else now_s - self._last_odom_s
            self._wheel_angle_rad[0] += d_left
            self._wheel_angle_rad[1] += d_right
            # pose from the position increments, twist from the drives' measured velocities
            rates = (geometry.drive_to_wheel_velocity('left', left.velocity_inc_s),
                     geometry.drive_to_wheel_velocity('right', right.velocity_inc_s))
            state = odometry.update(d_left, d_right, dt, rates)
            stamp = self.get_clock().now().to_msg()
            self._publish(self.odom_pub, odometry_msg(state, stamp, config.odom_frame,
                                                      config.base_frame))
            self.odom_published += 1
            self._publish_joint_states(stamp, left, right)
        self._odom_base = {left_id: left, right_id: right}
        self._last_odom_s = now_s

    def _publish(self, publisher: Any, msg: Any) -> None:
        """
        Publish from any of the bridge's threads.

        After rclpy has shut down (SIGINT, before the node is destroyed) there is nobody left to
        tell: the message is dropped rather than taken for a fault while the drives are stopped.
        """
        if not self.context.ok():
            return
        try:
            publisher.publish(msg)
        except _rclpy.RCLError:
            if self.context.ok():
                raise

    def _publish_joint_states(self, stamp: Any, left: Feedback, right: Feedback) -> None:
        assert self.config is not None
        geometry, torque = self.config.geometry, self.config.torque
        velocities = (geometry.drive_to_wheel_velocity('left', left.velocity_inc_s),
                      geometry.drive_to_wheel_velocity('right', right.velocity_inc_s))
        efforts = [fb.torque_permille / 1000.0 * torque.motor_rated_torque_nm
                   * geometry.gear_ratio for fb in (left, right)]
        self._publish(self.joint_pub, joint_state_msg(
            stamp, (self.config.left_joint, self.config.right_joint), self._wheel_angle_rad,
            velocities, efforts))

    # ------------------------------------------------------------------ services

    def _srv_enable(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        if not self._active:
            response.success, response.message = False, 'not active (lifecycle)'
        elif self.run_state in (RunState.FAULT, RunState.RECOVERING):
            response.success = False
            response.message = f'in fault ({self.fault_reason}); call ~/recover'
        else:
            self._reset_motion()
            self._request_enable()
            response.success, response.message = True, 'enable requested'
        return response

    def _srv_disable(self, request: Trigger.Request, response: Trigger.Response
                     ) -> Trigger.Response:
        return self._stop_request(RunState.DISABLED, response)

    def _srv_halt(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        return self._stop_request(RunState.HALTED, response)

    def _stop_request(self, run_state: RunState, response: Trigger.Response
                      ) -> Trigger.Response:
        if not self._active:
            response.success, response.message = False, 'not active (lifecycle)'
        elif self.run_state in (RunState.FAULT, RunState.RECOVERING):
            response.success, response.message = True, 'in fault: the drives are stopped'
        else:
            self.run_state = run_state
            self._enable_deadline_s = None
            response.success = True
            response.message = f'{run_state.value}: ramping to zero, then quick stop'
        return response

    def _srv_recover(self, request: Trigger.Request, response: Trigger.Response
                     ) -> Trigger.Response:
        if not self._active or self.master is None or self.config is None:
            response.success, response.message = False, 'not active (lifecycle)'
            return response
        if self.run_state is not RunState.FAULT:
            response.success = True
            response.message = f'nothing to recover ({self.run_state.value})'
            return response
        causes = [f'{d.config.name} drive heartbeat lost' for d in self.drives
                  if d.heartbeat_age_s() > self.config.drive_heartbeat_timeout_s]
        if self.master.bus_off:
            causes.append('CAN bus-off')
        if not self.master.heartbeat_running:
            causes.append('the bridge heartbeat stopped after a send error; reconfigure')
        if causes:
            response.success = False
            response.message = 'cannot recover: ' + '; '.join(causes)
            return response
        self.run_state = RunState.RECOVERING
        self._recover_attempt = 0
        self._reset_motion()
        self._start_recovery_attempt(self._now_s())
        response.success = True
        response.message = (f'recovery started (up to {self.config.recover_max_attempts} '
                            'attempts); see /diagnostics')
        return response

    # ------------------------------------------------------------------ diagnostics

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray: the bridge and each drive."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        level = 'OK'
        if self.run_state is RunState.FAULT or (self.config is None and self.fault_reason):
            level = 'ERROR'
        elif self.run_state is RunState.RECOVERING:
            level = 'WARN'
        values: dict[str, Any] = {'run_state': self.run_state.value, 'active': self._active,
                                  'fault': self.fault_reason or 'none',
                                  'odom_published': self.odom_published, **self.counters}
        if self.master is not None and self.config is not None:
            sent, then = self._frames_at_last_diag
            now = time.monotonic()
            frames = self.master.frames_sent + self.master.frames_received
            load = (frames - sent) * BITS_PER_FRAME / max(now - then, 1e-3) / self.config.bitrate
            self._frames_at_last_diag = (frames, now)
            values.update({'bus': f'{self.config.interface}/{self.config.channel}',
                           'bus_load': f'{100.0 * load:.1f} %',
                           'error_frames': self.master.error_frames,
                           'bus_off': self.master.bus_off,
                           'heartbeat_running': self.master.heartbeat_running})
        message = self.fault_reason if level == 'ERROR' else self.run_state.value
        if self._watchdog_stopped and level == 'OK':
            message += ', stopped by the command watchdog (no fresh command)'
        statuses = [diagnostic_status('can_bridge: bridge', 'can_bridge', level, message,
                                      values)]
        for drive in self.drives:
            feedback = drive.feedback
            emcy = drive.last_emcy
            drive_level = 'OK'
            if drive.state is State.FAULT or (
                    self.config is not None
                    and drive.heartbeat_age_s() > self.config.drive_heartbeat_timeout_s):
                drive_level = 'ERROR'
            elif level == 'ERROR':
                drive_level = 'WARN'
            statuses.append(diagnostic_status(
                f'can_bridge: {drive.config.name} drive', f'CANopen node {drive.config.node_id}',
                drive_level, drive.state.value, {
                    'nmt_state': drive.nmt_state,
                    'cia402_state': drive.state.value,
                    'target_state': drive.target_state.value,
                    'mode': drive.config.mode.name,
                    'mode_display': feedback.mode_display if feedback else 'none',
                    'last_emcy': str(emcy) if emcy else 'none',
                    'heartbeat_age_s': f'{drive.heartbeat_age_s():.3f}',
                    'position_inc': feedback.position_inc if feedback else 'none',
                    'velocity_inc_s': feedback.velocity_inc_s if feedback else 'none',
                }))
        msg.status = statuses
        self._publish(self.diag_pub, msg)


def main(args: list[str] | None = None) -> None:
    """Run the bridge on a multi-threaded executor until SIGINT or shutdown."""
    rclpy.init(args=args)
    node = None
    try:
        node = CanBridge()
        executor = MultiThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

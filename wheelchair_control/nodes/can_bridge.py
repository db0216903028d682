"""
``can_bridge``: the CiA 402 CAN bridge between the controller and the two wheel drives.

Every rule (command gate, watchdog, run states, recovery, health checks, odometry pairing,
limiter) is in :class:`~wheelchair_control.can.bridge_core.BridgeCore`, documented and tested on
a fake clock there; this managed (lifecycle) node opens the bus, converts messages and calls it.
configure: boot and configure both drives by NMT and SDO (bad configuration fails, naming the
parameter).  activate: the SYNC thread steps the core every SYNC period; the step sends the
RPDOs, SYNC and the bridge heartbeat, so the drives stop by themselves when it stops.  Drive
events go from canopen's notifier thread through a bounded queue to the feedback thread, which
publishes ``odom``, ``joint_states`` and (``tf.publish``, where ``tf2_msgs`` is importable) the
``odom -> base_link`` transform on ``/tf``.  The occupant's joystick comes in on ``joy``
(``sensor_msgs/Joy``) and ``joystick`` (``TwistStamped``); a deflection takes over from
autonomy (``bridge_state`` ``'manual'``).  ``bridge_state`` (latched) tells the controller
whether the wheels follow its commands.  One lock around every call into the core.
"""

from __future__ import annotations

import functools
import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import Node, State as LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from wheelchair_control.can.bridge_core import BridgeCore, OdomSample, RunState
from wheelchair_control.can.bridge_loop import (BoundedEventQueue, LoopTiming, run_every,
                                                stop_drives, STOP_TIMEOUT_S)
from wheelchair_control.can.bridge_params import bridge_config, BridgeConfig, CAN_BRIDGE
from wheelchair_control.can.drive import Cia402Drive, DriveEvent
from wheelchair_control.can.errors import CanLayerError
from wheelchair_control.can.frames import odom_to_base
from wheelchair_control.can.master import CanMaster
from wheelchair_control.can.realtime import apply_realtime
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.nodes.can_msgs_util import (bridge_diagnostics, BusLoad,
                                                    declare_from_spec, joint_state_msg,
                                                    odometry_msg, parameter_values,
                                                    tf_message_type, transform_msg)
from wheelchair_control.nodes.common import forward_logging, latched, run_node, \
    service_guard
from wheelchair_control.nodes.conversions import s_to_stamp, stamp_to_s
from wheelchair_control.nodes.ros_params import check_overrides

#: Longest wait of the feedback thread for an event, which bounds its stop time [s].
FEEDBACK_POLL_S = 0.1
#: Depth of the /tf publisher (tf2_ros' TransformBroadcaster's).
TF_QOS_DEPTH = 100
#: Drive events queued at most (1 s of TPDOs, heartbeats and EMCYs of two drives at 100 Hz).
EVENT_QUEUE_LENGTH = 400


class CanBridge(Node):
    """The CAN bridge node (module docstring); ``kwargs`` go to the lifecycle node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(CAN_BRIDGE.node_name, **kwargs)
        #: Added to every reading of the node clock [s]: the seam through which the fault
        #: campaign steps this computer's clock (0 everywhere else; not a parameter).
        self.clock_offset_s = 0.0
        # the CAN layer's events (FAULT, watchdog stops, joystick takeovers) on /rosout
        self._unforward_logging = forward_logging(self, 'wheelchair_control.can')
        declare_from_spec(self, CAN_BRIDGE)
        #: A typo among the given parameters fails the configure transition (names both).
        self._typo = ''
        try:
            check_overrides(self, CAN_BRIDGE)
        except ConfigError as err:
            self._typo = str(err)
        self.config: BridgeConfig | None = None
        self.master: CanMaster | None = None
        self.drives: list[Cia402Drive] = []
        self.core: BridgeCore | None = None
        self._config_error = ''
        self._events: BoundedEventQueue[DriveEvent] = BoundedEventQueue(EVENT_QUEUE_LENGTH)
        self._lock = threading.RLock()
        self._threads: dict[str, tuple[threading.Thread, threading.Event]] = {}
        self._subscriptions_made: list[Any] = []
        self._published_state: RunState | None = None
        self._bus_load = BusLoad(time.monotonic())
        self.odom_published = 0
        #: the SYNC loop's overruns (a new one each time the loop starts)
        self.sync_timing = LoopTiming(0.01)
        self._late_steps_reported = 0
        self.odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.joint_pub = self.create_publisher(JointState, 'joint_states', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.state_pub = self.create_publisher(String, 'bridge_state', latched())
        self.tf_pub: Any = None
        self._tf_type: Any = None
        if self.get_parameter('tf.publish').value:
            self._tf_type, why = tf_message_type()
            if self._tf_type is None:
                self.get_logger().warning(f'TF off: {why}; odom -> base is not published on '
                                          '/tf (odom and joint_states are)')
            else:
                self.tf_pub = self.create_publisher(self._tf_type, '/tf', TF_QOS_DEPTH)
        self._publish_state(force=True)
        for name in ('enable', 'disable', 'halt', 'recover'):
            self.create_service(Trigger, f'~/{name}',
                                service_guard(self._guarded, self._service(name)))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._guarded(self._apply_parameters))
        period = 1.0 / float(self.get_parameter('diagnostics_rate_hz').value)
        self._diag_timer = self.create_timer(period, self._guarded(self.publish_diagnostics))
        if self.get_parameter('autostart').value:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    @property
    def run_state(self) -> RunState:
        """Return the core's run state (DISABLED before configure)."""
        return self.core.run_state if self.core is not None else RunState.DISABLED

    @property
    def fault_reason(self) -> str:
        """Return why the bridge is in FAULT (or why configure failed), else ``''``."""
        return self.core.fault_reason if self.core is not None else self._config_error

    @property
    def counters(self) -> dict[str, int]:
        """Return the core's counters: drops by reason, stops, errors."""
        return self.core.counter_values() if self.core is not None else {}

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = parameter_values(self, CAN_BRIDGE)
        values.update({p.name: p.value for p in params})
        try:
            config = bridge_config(values)
            with self._lock:
                reason = (self.core.refuse_update(config, self._now_s(), time.monotonic())
                          if self.core is not None else None)
        except Exception as err:  # noqa: B902 - a refusal, never an exception out of here
            return SetParametersResult(successful=False, reason=str(err))
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        if self.core is None:
            return  # read at the next configure
        config = bridge_config(parameter_values(self, CAN_BRIDGE))
        with self._lock:
            self.config = config
            self.core.update_config(config)
        self.get_logger().info('parameters applied: ' + ', '.join(p.name for p in params))

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            if self._typo:
                raise ConfigError(self._typo)
            config = bridge_config(parameter_values(self, CAN_BRIDGE))
            kwargs = {'receive_own_messages': False} if config.interface == 'virtual' else {}
            self.master = CanMaster(config.interface, config.channel, config.bitrate,
                                    config.master_node_id, **kwargs)
            self.master.arm_heartbeat(config.heartbeat_period_s)
            self.drives = [Cia402Drive(self.master.network, c, self._events)  # type: ignore
                           for c in (config.left, config.right)]
            for drive in self.drives:
                drive.configure(config.boot_timeout_s)
        except (ConfigError, CanLayerError) as err:
            self._config_error = f'configure failed: {err}'
            self.get_logger().error(self._config_error)
            self._close_bus()
            return TransitionCallbackReturn.FAILURE
        self.config, self._config_error = config, ''
        self.core = BridgeCore(config, self.master, self.drives)
        self._subscriptions_made = [self.create_subscription(
            AccelStamped, 'accel_cmd', self._guarded(self._on_accel_cmd), 10)]
        if config.cmd_vel_enabled:
            self._subscriptions_made.append(self.create_subscription(
                TwistStamped if config.cmd_vel_stamped else Twist, 'cmd_vel',
                self._guarded(self._on_cmd_vel if config.cmd_vel_stamped
                              else self._on_cmd_vel_twist), 10))
        if config.joystick_enabled:
            self._subscriptions_made += [
                self.create_subscription(Joy, 'joy', self._guarded(self._on_joy), 10),
                self.create_subscription(TwistStamped, 'joystick',
                                         self._guarded(self._on_joystick_twist), 10)]
        self._start_thread('feedback', self._feedback_loop)
        self.get_logger().info(f'configured on {config.interface}/{config.channel}, mode '
                               f'{config.mode.name}, SYNC every {config.sync_period_s:g} s')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.core is not None
        self._join_thread('keepalive')
        try:
            for drive in self.drives:
                drive.start()  # NMT Operational again after a deactivate
        except CanLayerError as err:
            self.get_logger().error(f'activate failed: {err}')
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self.core.activate(self._now_s(), time.monotonic(), enable=True)
        self._start_thread('sync', self._sync_loop)
        self._publish_state()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_drives()
        # the drives are disabled and pre-operational; their consumer of the bridge
        # heartbeat still watches it (CiA 301): keep it alive until activate or cleanup
        self._start_thread('keepalive', self._keepalive_loop)
        return TransitionCallbackReturn.SUCCESS

    def _keepalive_loop(self, stop: threading.Event) -> None:
        """Send only the bridge heartbeat while inactive (no SYNC, no set-points)."""
        master = self.master
        config = self.config
        if master is None or config is None:
            return

        def tick() -> None:
            with self._lock:
                master.tick_heartbeat(time.monotonic())

        run_every(config.heartbeat_period_s / 2.0, stop, self._guarded(tick))

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    on_shutdown = on_cleanup

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error('lifecycle error: stopping the drives')
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Stop and disable the drives, close the bus, then destroy the node."""
        self._teardown()
        self._unforward_logging()
        super().destroy_node()

    def _start_thread(self, name: str, target: Callable[[threading.Event], None]) -> None:
        stop = threading.Event()
        thread = threading.Thread(target=target, args=(stop,), name=f'can_bridge-{name}',
                                  daemon=True)
        thread.start()  # before it is listed: the diagnostics take a listed, dead one for a fault
        self._threads[name] = (thread, stop)

    @property
    def sync_thread(self) -> tuple[threading.Thread, threading.Event] | None:
        """Return the SYNC thread and the event that stops it, or ``None`` when inactive."""
        return self._threads.get('sync')

    def restart_sync_loop(self) -> bool:
        """
        Start the SYNC loop again if its thread died (a supervisor's restart); True if it did.

        Only while active; a living loop is left alone.
        """
        with self._lock:
            current = self._threads.get('sync')
            if self.core is None or not self.core.active or (
                    current is not None and current[0].is_alive()):
                return False
            self._threads.pop('sync', None)
            self._start_thread('sync', self._sync_loop)
            return True

    def _join_thread(self, name: str) -> None:
        thread, stop = self._threads.pop(name, (None, None))
        if thread is not None and stop is not None:
            stop.set()
            if thread is not threading.current_thread():
                thread.join()

    def _stop_drives(self) -> None:
        """Stop the SYNC loop, then ramp down, quick-stop and disable the drives (blocking)."""
        self._join_thread('sync')
        with self._lock:
            if self.core is None or not self.core.active:
                return
            try:
                if not stop_drives(self.core):
                    self.get_logger().error('the wheels did not stop within '
                                            f'{STOP_TIMEOUT_S:g} s')
                for drive in self.drives:
                    drive.enter_pre_operational()
            except CanLayerError as err:
                self.get_logger().error(f'stopping the drives: {err}; the drives stop by '
                                        'themselves (no heartbeat, no RPDO)')
                if self.master is not None:
                    self.master.stop_heartbeat()
            self.core.deactivate()
        self._publish_state()

    def _teardown(self) -> None:
        self._join_thread('keepalive')
        self._stop_drives()
        self._join_thread('feedback')
        with self._lock:
            for sub in self._subscriptions_made:
                self.destroy_subscription(sub)
            self._subscriptions_made = []
            self._close_bus()

    def _close_bus(self) -> None:
        if self.master is not None:
            for drive in self.drives:
                self.master.network.nodes.pop(drive.config.node_id, None)
            self.master.close()
        self.master, self.drives, self.core = None, [], None

    def _sync_loop(self, stop: threading.Event) -> None:
        config = self.config
        assert config is not None
        if config.realtime_priority or config.realtime_cpus:
            others = max(1, config.realtime_priority - 1)
            warnings = apply_realtime(config.realtime_priority, config.realtime_cpus, others)
            for text in warnings:
                self.get_logger().warning(text)
            if not warnings:
                self.get_logger().info(
                    f'SYNC thread: SCHED_FIFO priority {config.realtime_priority}'
                    + (f', CPUs {list(config.realtime_cpus)}' if config.realtime_cpus else '')
                    + f'; the other threads of the process: SCHED_FIFO {others}')
        self.sync_timing = LoopTiming(config.sync_period_s)
        self._late_steps_reported = 0
        run_every(config.sync_period_s, stop, self._guarded(self._step),
                  timing=self.sync_timing)

    def _step(self) -> None:
        assert self.core is not None
        self.core.step(self._now_s(), time.monotonic())
        self._publish_state()

    def _feedback_loop(self, stop: threading.Event) -> None:
        """Hand drive events to the core and publish what they give (the feedback thread)."""
        handle = self._guarded(self._on_event)
        while not stop.is_set():
            event = self._events.get(timeout=FEEDBACK_POLL_S)
            if event is not None:
                handle(event)

    def _on_event(self, event: DriveEvent) -> None:
        if self.core is not None:
            sample = self.core.on_event(event, self._now_s(), time.monotonic())
            if sample is not None:
                self._publish_odometry(sample)
            self._publish_state()

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9 + self.clock_offset_s

    def _on_accel_cmd(self, msg: AccelStamped) -> None:
        self.core.on_accel_cmd(stamp_to_s(msg.header.stamp), msg.accel.linear.x,  # type: ignore
                               msg.accel.angular.z, self._now_s(), time.monotonic())

    def _on_cmd_vel(self, msg: TwistStamped) -> None:
        self.core.on_cmd_vel(stamp_to_s(msg.header.stamp), msg.twist.linear.x,  # type: ignore
                             msg.twist.angular.z, self._now_s(), time.monotonic())

    def _on_cmd_vel_twist(self, msg: Twist) -> None:
        """Take an unstamped ``Twist`` (Nav2's default), stamped on arrival by the node clock."""
        now = self._now_s()
        self.core.on_cmd_vel(now, msg.linear.x, msg.angular.z, now,  # type: ignore
                             time.monotonic())

    def _on_joy(self, msg: Joy) -> None:
        self.core.on_joy_axes(stamp_to_s(msg.header.stamp), msg.axes,  # type: ignore
                              self._now_s(), time.monotonic(), buttons=msg.buttons)
        self._publish_state()

    def _on_joystick_twist(self, msg: TwistStamped) -> None:
        self.core.on_joystick_twist(stamp_to_s(msg.header.stamp),  # type: ignore
                                    msg.twist.linear.x, msg.twist.angular.z, self._now_s(),
                                    time.monotonic())
        self._publish_state()

    def _publish_odometry(self, sample: OdomSample) -> None:
        assert self.config is not None
        stamp = s_to_stamp(sample.stamp_s)
        self._publish(self.odom_pub, odometry_msg(sample.state, stamp, self.config.odom_frame,
                                                  self.config.base_frame))
        self._publish(self.joint_pub, joint_state_msg(
            stamp, (self.config.left_joint, self.config.right_joint), sample.wheel_angles_rad,
            sample.wheel_rates_rad_s, sample.wheel_efforts_nm))
        if self.tf_pub is not None:
            transform = odom_to_base(sample.state, sample.stamp_s, self.config.odom_frame,
                                     self.config.base_frame)
            tf_msg = self._tf_type(transforms=[transform_msg(transform, stamp)])
            self._publish(self.tf_pub, tf_msg)
        self.odom_published += 1

    def _publish_state(self, force: bool = False) -> None:
        state = self.run_state
        if force or state is not self._published_state:
            self._published_state = state
            self._publish(self.state_pub, String(data=state.value))
            if not force:
                self.publish_diagnostics()

    def _publish(self, publisher: Any, msg: Any) -> None:
        """Publish from any thread; after rclpy's shutdown (SIGINT) the message is dropped."""
        if not self.context.ok():
            return
        try:
            publisher.publish(msg)
        except _rclpy.RCLError:
            if self.context.ok():
                raise

    def _service(self, name: str) -> Callable[[Any, Any], Any]:
        def handler(request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            with self._lock:
                if self.core is None:
                    response.success, response.message = False, 'not active (lifecycle)'
                    return response
                response.success, response.message = self.core.request(name, time.monotonic(),
                                                                       self._now_s())
            self._publish_state()
            return response
        return handler

    def _guarded(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """Run ``callback`` under the lock; an exception latches FAULT (unconfigured: logged)."""
        @functools.wraps(callback)
        def wrapper(*args: Any) -> Any:
            with self._lock:
                try:
                    return callback(*args)
                except Exception as err:  # noqa: B902 - the callback boundary, by design
                    if self.core is None:  # not configured: nothing to stop, say so
                        self.get_logger().error(f'{callback.__name__} failed: {err!r}',
                                                throttle_duration_sec=5.0)
                        return None
                    self.core.callback_failed(callback.__name__, err)
                    return None
        return wrapper

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray: the bridge and each drive; notice a dead SYNC thread."""
        sync = self._threads.get('sync')
        if self.core is not None and self.core.active and sync and not sync[0].is_alive():
            self.core.latch_fault('the SYNC loop stopped (the drives stop by themselves)')
        timing = self.sync_timing
        late = timing.late_steps
        if late > self._late_steps_reported:
            self.get_logger().warning(
                f'SYNC loop: {late - self._late_steps_reported} step(s) started more than one '
                f'period late since the last report (latest start {1e3 * timing.max_late_s:.1f} '
                'ms after its slot since the loop started): the drives saw a gap in SYNC')
            self._late_steps_reported = late
        extra = {'odom_published': self.odom_published, 'events_dropped': self._events.dropped,
                 **timing.values('sync_')}
        self._publish(self.diag_pub, bridge_diagnostics(
            self.get_clock().now().to_msg(), self.core, self.master, self.drives,
            self._bus_load, self._config_error, extra))


#: What ``can_bridge --help`` says before the parameters.
SUMMARY = ('The CAN bridge of a CiA 402 wheelchair: accel_cmd (and cmd_vel, joy) in, SYNC and '
           'RPDOs to both drives, odom and joint_states out; a lifecycle node (autostart).')


def main(args: list[str] | None = None) -> int:
    """Run the bridge until SIGINT or shutdown (``--help``: its parameters); return the status."""
    return run_node(CanBridge, args, CAN_BRIDGE, SUMMARY)


if __name__ == '__main__':
    raise SystemExit(main())

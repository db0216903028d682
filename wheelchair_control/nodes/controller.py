"""
``controller``: ITC or KTC with the adaptive dynamic controller, over ROS topics.

All control logic is in :class:`~wheelchair_control.core.control_loop.ControlLoop`; this node
converts messages and calls it, so bag replay through the same class reproduces ``accel_cmd``.

Topics (relative names)
-----------------------
in  ``pose`` (``nav_msgs/Odometry``): pose of C (``base_link``); one control step per message.
in  ``odom`` (``nav_msgs/Odometry``): its twist is the wheel-encoder velocity at C.
in  ``reference`` (``nav_msgs/Odometry``): reference G pose and (v_R, omega_R).
in  ``bridge_state`` (``std_msgs/String``, reliable, transient local, depth 1): the CAN
    bridge's run state (``sim_platform`` publishes ``'enabled'`` in simulation).  Nothing is
    commanded before it says ``'enabled'``; any other state (``'manual'``: the occupant's
    joystick drives) stops tracking at once, and tracking comes back only through the resume
    check (``ControlLoop``).
out ``accel_cmd`` (``geometry_msgs/AccelStamped``): ``accel.linear.x`` = v_dot [m/s^2],
    ``accel.angular.z`` = omega_dot [rad/s^2], stamped with the header stamp of the pose.
out ``~/velocity_target`` (``TwistStamped``: v_T, omega_T), ``~/tracking_error``
    (``Vector3Stamped``: x_e, y_e [m], theta_e [rad]), ``~/adaptation`` (``Float64MultiArray``,
    labels in ``layout.dim[0].label``: see ``conversions.ADAPTATION_LABELS``), for tracking steps:
    every ``debug_topics_every``-th one (the first of a run included; 0: none).
out ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): every ``diagnostics_period_s`` and
    at once when the level or the mode (idle, tracking, braking) changes.

Services: ``~/enable`` (``std_srvs/SetBool``), ``~/reset`` (``std_srvs/Trigger``).

A timer at ``control_period_s`` on the node clock calls ``ControlLoop.check_timeouts`` (stale
pose, braking without poses).  Every call gets the node clock and a monotonic clock:
``time.monotonic()``, or under ``use_sim_time`` the forward steps of ``/clock``
(``core.control_loop.ForwardClock``: a paused lockstep clock ages nothing).  Before the first
``/clock`` (ROS time 0) a message is taken to arrive at its own stamp.  An exception in a
callback latches a fault in ``ControlLoop``: its first braking command is published at once,
it is logged once and reported on ``/diagnostics``; ``~/enable`` true or ``~/reset`` clear it.
"""

from __future__ import annotations

from collections import OrderedDict
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time as TimeMsg

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from wheelchair_control.core.control_loop import (ControlLoop, ForwardClock, Level, Mode,
                                                  StepOutput)
from wheelchair_control.core.param_specs import CONTROLLER
from wheelchair_control.nodes import conversions as conv
from wheelchair_control.nodes.common import (apply_process_realtime, latched, reliable, run_node,
                                             service_guard)
from wheelchair_control.nodes.ros_params import SpecParameters

NODE_NAME = CONTROLLER.node_name
#: Header stamps of the latest poses kept to stamp the commands exactly.
POSE_STAMPS_KEPT = 64


class Controller(Node):
    """The tracking controller node (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        #: Added to every reading of the node clock [s]: the seam through which the fault
        #: campaign steps this computer's clock (0 everywhere else; not a parameter).
        self.clock_offset_s = 0.0
        #: While True the node publishes nothing (the fault campaign's hung controller, as
        #: seen from outside; False everywhere else).
        self.outputs_muted = False
        self.params = SpecParameters(self, CONTROLLER, on_change=self._guard(self._on_change))
        values = self.params.values
        self.loop = ControlLoop(values)
        self._forward_clock = ForwardClock()
        self._fault_logged = False
        self._pose_stamps: OrderedDict[float, TimeMsg] = OrderedDict()
        self._last_level: Level | None = None
        self._last_mode: Mode | None = None  # diagnostics go out on a change of either
        self._debug_steps = 0
        qos = reliable(values['qos_depth'])
        self._accel_pub = self.create_publisher(AccelStamped, 'accel_cmd', qos)
        self._target_pub = self.create_publisher(TwistStamped, '~/velocity_target', qos)
        self._error_pub = self.create_publisher(Vector3Stamped, '~/tracking_error', qos)
        self._adaptation_pub = self.create_publisher(Float64MultiArray, '~/adaptation', qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        # odometry and reference first: an executor that finds messages of the same instant
        # ready together runs the callbacks in this order, so the pose's step sees them
        self.create_subscription(Odometry, 'odom', self._guard(self._on_odom), qos)
        self.create_subscription(Odometry, 'reference', self._guard(self._on_reference), qos)
        self.create_subscription(Odometry, 'pose', self._guard(self._on_pose), qos)
        self.create_subscription(String, 'bridge_state', self._guard(self._on_bridge_state),
                                 latched())
        self.create_service(SetBool, '~/enable', service_guard(self._guard, self._enable_srv))
        self.create_service(Trigger, '~/reset', service_guard(self._guard, self._reset_srv))
        self._control_timer = self.create_timer(values['control_period_s'],
                                                self._guard(self._on_timer))
        self._diag_timer = self.create_timer(values['diagnostics_period_s'],
                                             self._guard(self._publish_diagnostics))

    # -- callbacks -----------------------------------------------------------------------------

    def _guard(self, callback: Callable[..., None]) -> Callable[..., None]:
        """Wrap a callback: an exception latches a fault and brakes at once, logged once."""
        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as err:  # noqa: B902 - the callback boundary, by design
                if not self._fault_logged:
                    self.get_logger().error(f'controller callback failed, braking: {err!r}')
                    self._fault_logged = True
                try:
                    self._publish(self.loop.fault(f'{type(err).__name__}: {err}',
                                                  *self._times()))
                    self._publish_diagnostics()
                except Exception as again:  # noqa: B902 - nothing left to try here
                    self.get_logger().error(f'braking command failed too: {again!r}',
                                            throttle_duration_sec=1.0)
        return guarded

    def _on_pose(self, msg: Odometry) -> None:
        args = conv.odometry_to_pose_args(msg)
        self._pose_stamps[args[0]] = msg.header.stamp
        while len(self._pose_stamps) > POSE_STAMPS_KEPT:
            self._pose_stamps.popitem(last=False)
        now_s, now_mono_s = self._arrival(args[0])
        self._publish(self.loop.on_pose(*args, now_s=now_s, now_mono_s=now_mono_s))

    def _on_odom(self, msg: Odometry) -> None:
        args = conv.odometry_to_twist_args(msg)
        now_s, now_mono_s = self._arrival(args[0])
        self._publish(self.loop.on_odom(*args, now_s=now_s, now_mono_s=now_mono_s))

    def _on_reference(self, msg: Odometry) -> None:
        args = conv.odometry_to_reference_args(msg)
        now_s, now_mono_s = self._arrival(args[0])
        self._publish(self.loop.on_reference(*args, now_s=now_s, now_mono_s=now_mono_s))

    def _on_bridge_state(self, msg: String) -> None:
        now_s, now_mono_s = self._times()
        self._publish(self.loop.on_bridge_state(msg.data, now_s=now_s, now_mono_s=now_mono_s))
        self._publish_diagnostics()

    def _on_timer(self) -> None:
        self._publish(self.loop.check_timeouts(*self._times()))

    def _times(self) -> tuple[float, float]:
        """Return the node clock and the monotonic clock [s] (module docstring)."""
        clock = self.get_clock()
        now_s = clock.now().nanoseconds * 1e-9
        mono_s = self._forward_clock.read(now_s) if clock.ros_time_is_active else time.monotonic()
        return now_s + self.clock_offset_s, mono_s

    def _arrival(self, stamp_s: float) -> tuple[float, float]:
        """Return the arrival times of a message stamped ``stamp_s``: :meth:`_times`."""
        now_s, now_mono_s = self._times()
        if now_s == 0.0 and self.get_clock().ros_time_is_active:
            return stamp_s, now_mono_s  # no /clock yet: the node cannot date it
        return now_s, now_mono_s

    def _on_change(self, values: dict[str, Any]) -> None:
        self.loop.update_values(values)
        period_ns = round(values['control_period_s'] * 1e9)
        if self._control_timer.timer_period_ns != period_ns:
            self.destroy_timer(self._control_timer)
            self._control_timer = self.create_timer(values['control_period_s'],
                                                    self._guard(self._on_timer))
        period_ns = round(values['diagnostics_period_s'] * 1e9)
        if self._diag_timer.timer_period_ns != period_ns:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(values['diagnostics_period_s'],
                                                 self._guard(self._publish_diagnostics))

    def _enable_srv(self, request: SetBool.Request, response: SetBool.Response
                    ) -> SetBool.Response:
        if request.data:
            self.loop.set_enabled(True)
        else:
            self._publish(self.loop.disable(*self._times()))
        response.success = True
        response.message = 'enabled' if request.data else 'disabled: braking to a stop'
        self._publish_diagnostics()
        return response

    def _reset_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        self.loop.reset()
        response.success, response.message = True, 'controller reset to theta(0)'
        self._publish_diagnostics()
        return response

    # -- publishing ----------------------------------------------------------------------------

    def _publish(self, out: StepOutput | None) -> None:
        if out is not None and not self.outputs_muted:
            # the pose's own header stamp: float seconds of a wall-clock time lose nanoseconds
            stamp = self._pose_stamps.get(out.stamp_s) or conv.s_to_stamp(out.stamp_s)
            frame = self.params.values['base_frame_id']
            self._accel_pub.publish(conv.command_to_accel(out.command, stamp, frame))
            if out.diagnostics is not None and self._debug_due():
                self._target_pub.publish(conv.velocity_target(out.diagnostics, stamp, frame))
                self._error_pub.publish(conv.tracking_error(out.diagnostics, stamp, frame))
                self._adaptation_pub.publish(conv.adaptation(out.diagnostics))
        if (self.loop.mode is not self._last_mode
                or self.loop.status_level(*self._times()) is not self._last_level):
            self._publish_diagnostics()

    def _debug_due(self) -> bool:
        """Return whether this step's debug topics go out (``debug_topics_every``)."""
        every = self.params.values['debug_topics_every']
        if every <= 0:
            return False
        due = self._debug_steps % every == 0
        self._debug_steps += 1
        return due

    def _publish_diagnostics(self) -> None:
        status = self.loop.status(*self._times())
        self._last_level = status.level
        self._last_mode = self.loop.mode
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [conv.diagnostic_status(status, f'{self.get_name()}: tracking',
                                             self.get_fully_qualified_name())]
        self._diag_pub.publish(msg)


def _executable_controller() -> Controller:
    """Build the controller of the ``controller`` executable: its process is its own."""
    node = Controller()
    apply_process_realtime(node, int(node.params.values['realtime.priority']))
    return node


def main(args: list[str] | None = None) -> int:
    """Run the ``controller`` node."""
    return run_node(_executable_controller, args, CONTROLLER,
                    'ITC/KTC trajectory tracking with the adaptive dynamic controller: '
                    'pose + odom + reference -> accel_cmd.')


if __name__ == '__main__':
    raise SystemExit(main())

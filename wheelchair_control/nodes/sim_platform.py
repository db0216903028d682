"""
``sim_platform``: a core platform model (``make_platform``) behind the topics of the chair.

Topics (relative names, ``/clock`` absolute)
--------------------------------------------
in  ``accel_cmd`` (``geometry_msgs/AccelStamped``): v_dot, omega_dot.
out ``odom`` (``nav_msgs/Odometry``): encoder odometry of C (pose integrated from the wheel
    speeds, twist from the encoders), with covariances.
out ``ground_truth`` (``nav_msgs/Odometry``): true pose of C and true velocity (bias included);
    the simulation bring-up feeds it to the controller's ``pose``.
out ``joint_states`` (``sensor_msgs/JointState``): wheel positions [rad] and velocities [rad/s].
out ``/clock`` (``rosgraph_msgs/Clock``) when ``publish_clock``.
out ``bridge_state`` (``std_msgs/String``, transient local): ``'enabled'``, once at start-up.
    The simulated platform stands in for the CAN bridge, and its wheels always follow
    ``accel_cmd``; the controller tracks only while the bridge state is ``'enabled'``.
out ``/diagnostics``: steps, lockstep time-outs, ignored and timed-out commands.

Every callback runs inside a :class:`~.common.CallbackGuard` (``guard``): an exception is
logged at ERROR (throttled) and counted (``guard.failures()``), never raised into the
executor; a step that failed is not published (the controller brakes for a stale pose).

Parameters are read at start-up; only :data:`LIVE_PARAMETERS` may change while it runs
(other changes are refused with a reason).

The platform stands still at ``initial_pose`` (nothing is integrated, no bias drawn) until the
first command arrives; then:

**Real time** (``lockstep: false``): the model advances on a grid of ``1 / rate_hz`` paced
by the node clock (the timer's schedule): each timer call steps it to the latest grid instant
(several steps only if the timer is more than a period late: counted as ``late_ticks``) with
the latest command and publishes the state stamped with that grid instant, so that timer
jitter enters neither the model nor the stamps.  The command computed from the state at t_k
drives the step from t_k to t_{k+1} (no extra step of delay; the loop's transport delay,
about a millisecond, is not simulated).  A command older than ``cmd_timeout_s`` is replaced
by braking.  With ``publish_clock`` the stamps and ``/clock`` count simulated time from
``clock_start_s``.

**Lockstep** (``lockstep: true``, needs ``publish_clock``; the other nodes use
``use_sim_time``): publish ``/clock`` = t_k and the state at t_k; advance by exactly
``1 / rate_hz`` once the command stamped t_k has arrived, or after ``lockstep_timeout_s`` of
wall time with a braking command (counted and logged).  Until the first command the state at
t_0 is published once ``ground_truth`` and ``odom`` have ``lockstep_min_subscribers``
subscribers and ``accel_cmd`` a publisher, and again every :data:`HANDSHAKE_PERIOD_S`, so
that late subscribers get it; the time-out only counts once the loop runs.  The result is
deterministic and equals ``core.simulate.run_closed_loop`` step for step (the trajectory
publisher's rate must be a multiple of ``rate_hz``).

A lockstep start that gets no first command is reported: after
:data:`~wheelchair_control.core.lockstep.STARTUP_WARN_AFTER_S` of wall time a warning names
what is missing (subscribers, the command publisher, or the command itself), repeated while
it lasts, and ``/diagnostics`` is WARN.  A lockstep run ends quietly: once
``trajectory_publisher/finished`` (``std_msgs/Bool``, transient local) says ``true``, the
platform steps on until the chair stands still (at most
:data:`~wheelchair_control.core.lockstep.FINISH_SETTLE_S` of simulated time), then stops
advancing ``/clock`` (logged), so the nodes have nothing to do; ``false`` again (a new plan)
resumes it with one braking step.
"""

from __future__ import annotations

from collections import Counter
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

from wheelchair_control.core.config import make_platform
from wheelchair_control.core.control_loop import BRIDGE_ENABLED, Level, Status
from wheelchair_control.core.controller import braking_command, Command, Limits
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.geometry import Pose
from wheelchair_control.core.lockstep import FinishWatch, Peers, StartupWatch
from wheelchair_control.core.param_specs import SIM_PLATFORM
from wheelchair_control.nodes import conversions as conv
from wheelchair_control.nodes.common import CallbackGuard, latched, reliable, run_node
from wheelchair_control.nodes.ros_params import SpecParameters

NODE_NAME = SIM_PLATFORM.node_name
#: Period of the lockstep bookkeeping timer (wall time) [s].
LOCKSTEP_POLL_S = 0.01
#: Period at which the first state is published again until the first command [s].
HANDSHAKE_PERIOD_S = 0.5
#: Period of /diagnostics [s].
DIAGNOSTICS_PERIOD_S = 1.0
#: Command stamps within this of the state stamp belong to it [ns].
STAMP_TOLERANCE_NS = 1000
#: Parameters that may change while running; the model and the mode are built at start-up.
LIVE_PARAMETERS = frozenset({'lockstep_timeout_s', 'cmd_timeout_s', 'duration_s',
                             'lockstep_min_subscribers'})
#: Slack of the real-time grid against the clock readings [ns].
GRID_MARGIN_NS = 1_000_000
#: Encoder odometry variances: x, y [m^2], yaw [rad^2]; v [(m/s)^2], omega [(rad/s)^2].
ODOM_POSE_VARIANCE = (1e-4, 1e-4, 1e-3)
ODOM_TWIST_VARIANCE = (1e-4, 1e-4)
#: Limits of the braking that replaces a missing command.
BRAKING_LIMITS = Limits()


def _check(values: dict[str, Any]) -> None:
    if values['lockstep'] and not values['publish_clock']:
        raise ConfigError("parameter 'lockstep' needs 'publish_clock': true (the other "
                          'nodes follow the simulated time on /clock)')


class SimPlatform(Node):
    """The simulated chair (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        #: Every callback runs inside it: an exception is logged and counted, never raised.
        self.guard = CallbackGuard(self)
        self.params = SpecParameters(self, SIM_PLATFORM, validate=_check, live=LIVE_PARAMETERS)
        values = self.params.values
        if values['publish_clock'] and self.get_parameter('use_sim_time').value:
            raise ConfigError("parameter 'use_sim_time' must be false on sim_platform when "
                              'it publishes /clock')
        self.platform = make_platform(values)
        self.period_ns = round(1e9 / values['rate_hz'])
        self.counts: Counter[str] = Counter()
        self.finished = False
        self._sim_ns = round(values['clock_start_s'] * 1e9)
        self._started = False
        self._command = Command(0.0, 0.0)
        self._command_wall = -float('inf')
        self._grid_origin_ns: int | None = None
        self._grid_index = 0
        qos = reliable(values['qos_depth'])
        self._odom_pub = self.create_publisher(Odometry, 'odom', qos)
        self._truth_pub = self.create_publisher(Odometry, 'ground_truth', qos)
        self._joint_pub = self.create_publisher(JointState, 'joint_states', qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self._clock_pub = (self.create_publisher(Clock, '/clock', qos)
                           if values['publish_clock'] else None)
        self._bridge_state_pub = self.create_publisher(String, 'bridge_state', latched())
        self._bridge_state_pub.publish(String(data=BRIDGE_ENABLED))
        command_sub = self.create_subscription(AccelStamped, 'accel_cmd',
                                               self.guard(self._on_command), qos)
        self._command_topic = command_sub.topic_name
        self._published_wall = -float('inf')
        self.startup_watch = StartupWatch(time.monotonic())
        self.finish_watch = FinishWatch()
        if values['lockstep']:
            self.create_timer(LOCKSTEP_POLL_S, self.guard(self._lockstep_poll))
            self.create_subscription(Bool, 'trajectory_publisher/finished',
                                     self.guard(self._on_trajectory_finished), latched())
        else:
            self._tick_timer = self.create_timer(self.period_ns / 1e9,
                                                 self.guard(self._realtime_tick))
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.guard(self._publish_diagnostics))

    @property
    def sim_time_s(self) -> float:
        """Return the simulated time since the start of the motion [s]."""
        return self.platform.t

    # -- commands --------------------------------------------------------------------------

    def _on_command(self, msg: AccelStamped) -> None:
        stamp_ns = conv.stamp_to_ns(msg.header.stamp)
        _, command = conv.accel_to_command(msg)
        if self.finished:
            return
        if not self.params.values['lockstep']:
            self._command = command
            self._command_wall = time.monotonic()
            self._started = True
            return
        if abs(stamp_ns - self._sim_ns) > STAMP_TOLERANCE_NS or self.finish_watch.stopped:
            self.counts['ignored_commands'] += 1
            return
        self._started = True
        self._advance(command)

    # -- lockstep ----------------------------------------------------------------------------

    def _on_trajectory_finished(self, msg: Bool) -> None:
        if self.finish_watch.on_finished(bool(msg.data), self.platform.t) and not self.finished:
            self.get_logger().info(f'trajectory running again: /clock resumes at '
                                   f't = {self._sim_ns / 1e9:.3f} s')
            v, w = self.platform.encoder_velocity()
            self._advance(braking_command(self.period_ns / 1e9, v, w, BRAKING_LIMITS))

    @property
    def clock_stopped(self) -> bool:
        """Return whether a finished lockstep run holds /clock (module docstring)."""
        return self.finish_watch.stopped

    def _advance(self, command: Command) -> None:
        """Step the model by one period with ``command`` and publish the state at t_{k+1}."""
        self.platform.step(self.period_ns / 1e9, command)
        self._sim_ns += self.period_ns
        self.counts['steps'] += 1
        duration = self.params.values['duration_s']
        if duration > 0.0 and self.platform.t >= duration - 1e-9:
            self.finished = True
            self.get_logger().info(f'simulated {self.platform.t:.3f} s: done')
            return
        self._publish_state()
        if self.finish_watch.should_stop(self.platform.t, *self.platform.true_velocity()):
            self.get_logger().info(f'trajectory finished: /clock stopped at '
                                   f't = {self._sim_ns / 1e9:.3f} s')

    def _lockstep_poll(self) -> None:
        if self.finished or self.finish_watch.stopped:
            return
        waited = time.monotonic() - self._published_wall
        warning = self.startup_watch.check(
            time.monotonic(), self._started,
            Peers(self._truth_pub.get_subscription_count(),
                  self._odom_pub.get_subscription_count(),
                  self.count_publishers(self._command_topic)),
            self.params.values['lockstep_min_subscribers'], self._sim_ns / 1e9,
            self._command_topic)
        if warning is not None:
            self.get_logger().warn(warning)
        if not self._started:
            if waited >= HANDSHAKE_PERIOD_S and self._peers_matched():
                self._publish_state()
            return
        if waited >= self.params.values['lockstep_timeout_s']:
            self.counts['lockstep_timeouts'] += 1
            self.get_logger().warn(
                f'no command for t = {self._sim_ns / 1e9:.3f} s within '
                f'{self.params.values["lockstep_timeout_s"]:g} s: braking one step',
                throttle_duration_sec=5.0)
            v, w = self.platform.encoder_velocity()
            self._advance(braking_command(self.period_ns / 1e9, v, w, BRAKING_LIMITS))

    def _peers_matched(self) -> bool:
        """Return True when someone listens to the state and someone publishes commands."""
        needed = self.params.values['lockstep_min_subscribers']
        return (self._truth_pub.get_subscription_count() >= needed
                and self._odom_pub.get_subscription_count() >= needed
                and self.count_publishers(self._command_topic) > 0)

    # -- real time -----------------------------------------------------------------------------

    def _realtime_tick(self) -> None:
        """Advance the model to the latest grid instant and publish the state."""
        if self.finished:
            return
        now_ns = self.get_clock().now().nanoseconds
        if self._grid_origin_ns is None:
            # the grid is the timer's schedule (the timer fires on it or late, never early)
            until_next = self._tick_timer.time_until_next_call() or 0
            self._grid_origin_ns = now_ns + until_next - self.period_ns
            self._publish_state(self._grid_stamp_ns())
            return
        due = (now_ns - self._grid_origin_ns + GRID_MARGIN_NS) // self.period_ns \
            - self._grid_index
        if due <= 0:
            return
        if due > 1:
            self.counts['late_ticks'] += due - 1
            self.get_logger().warn(f'timer {due - 1} period(s) late: stepping {due} times with '
                                   'one command', throttle_duration_sec=5.0)
        dt = self.period_ns / 1e9
        for _ in range(due):
            self._grid_index += 1
            if not self._started:
                continue
            command = self._command
            if time.monotonic() - self._command_wall > self.params.values['cmd_timeout_s']:
                self.counts['timed_out_commands'] += 1
                v, w = self.platform.encoder_velocity()
                command = braking_command(dt, v, w, BRAKING_LIMITS)
            self.platform.step(dt, command)
            self.counts['steps'] += 1
        duration = self.params.values['duration_s']
        if duration > 0.0 and self.platform.t >= duration - 1e-9:
            self.finished = True
            return
        self._publish_state(self._grid_stamp_ns())

    def _grid_stamp_ns(self) -> int:
        """Return the stamp of the current grid instant (simulated time with /clock)."""
        if self._clock_pub is not None:
            return round(self.params.values['clock_start_s'] * 1e9) + \
                self._grid_index * self.period_ns
        assert self._grid_origin_ns is not None
        return self._grid_origin_ns + self._grid_index * self.period_ns

    # -- publishing ------------------------------------------------------------------------------

    def _publish_state(self, stamp_ns: int | None = None) -> None:
        """Publish /clock (if enabled) and the state, stamped ``stamp_ns`` or simulated time."""
        values = self.params.values
        stamp = conv.ns_to_stamp(self._sim_ns if stamp_ns is None else stamp_ns)
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=stamp))
        frame, child = values['odom_frame_id'], values['base_frame_id']
        v_enc, w_enc = self.platform.encoder_velocity()
        self._odom_pub.publish(conv.platform_odometry(
            self.platform.encoder_pose(), v_enc, w_enc, stamp, frame, child,
            ODOM_POSE_VARIANCE, ODOM_TWIST_VARIANCE))
        v_true, w_true = self.platform.true_velocity()
        # the pose source's view: the true pose, latency.pose_s old if that is set
        seen = self.platform.measurement()
        self._truth_pub.publish(conv.platform_odometry(
            Pose(seen.x, seen.y, seen.theta), v_true, w_true, stamp, frame, child))
        self._joint_pub.publish(conv.joint_state(self.platform.wheels(), stamp,
                                                 values['wheel_joint_names']))
        self._published_wall = time.monotonic()

    def _publish_diagnostics(self) -> None:
        trouble = (self.counts['lockstep_timeouts'] or self.counts['late_ticks']
                   or self.startup_watch.warnings and not self._started)
        mode = 'lockstep' if self.params.values['lockstep'] else 'real time'
        message = f'{mode}, t = {self.platform.t:.2f} s' + (
            '' if self._started else ', waiting for the first command') + (
            ', trajectory finished: /clock stopped' if self.finish_watch.stopped else '')
        keys = ('steps', 'lockstep_timeouts', 'ignored_commands', 'timed_out_commands',
                'late_ticks')
        status = Status(Level.WARN if trouble else Level.OK, message,
                        {k: str(self.counts[k]) for k in keys})
        msg = DiagnosticArray(status=[conv.diagnostic_status(
            status, f'{self.get_name()}: simulation', self.get_fully_qualified_name())])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    """Run the ``sim_platform`` node."""
    return run_node(SimPlatform, args, SIM_PLATFORM,
                    'Simulated wheelchair: accel_cmd -> odom, ground_truth, joint_states '
                    '(and /clock).')


if __name__ == '__main__':
    raise SystemExit(main())

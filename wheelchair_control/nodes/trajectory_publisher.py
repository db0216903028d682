"""
``trajectory_publisher``: the reference trajectory on ``reference``, the whole path once.

Topics (relative names)
-----------------------
``reference`` (``nav_msgs/Odometry``, ``publish_rate_hz``)
    pose = reference G pose, twist = (v_R, omega_R) at C; stamped with the node clock.
``reference_path`` (``nav_msgs/Path``, transient local)
    Poses every ``path_resolution_s``; each pose's stamp is its time from the trajectory's
    start (not a clock time).  Published at start-up and after ``~/reset``.
``~/finished`` (``std_msgs/Bool``, transient local)
    ``true`` once the trajectory has ended (it is also logged), ``false`` before.
in ``plan`` (``nav_msgs/Path``, as Nav2's planner publishes it; RViz): a path of C in
    ``frame_id`` (an empty frame is taken as ``frame_id``; another frame is refused with a
    warning).  It becomes the trajectory (``core.path_reference``, limits ``path.*``): while
    running, joined from the current reference (position, heading, v and omega continuous),
    at once; while waiting or stopped it replaces the trajectory there; after the end it
    starts from where the reference stands.  ``reference_path`` is published again.

``path.waypoints_file`` (a YAML list of ``[x, y]`` or ``[x, y, yaw]``) is followed instead
of ``trajectory.type`` from start-up.

Services (``std_srvs/Trigger``): ``~/start`` (in real time it publishes the first reference at
once and the next ones in phase with it), ``~/stop`` (hold where the reference is, at
rest; ``~/start`` resumes from there), ``~/pause`` (slow to a stop along the path over
``pause.ramp_s``, :mod:`wheelchair_control.core.trajectory_clock`; ``~/start`` speeds up
again; a plan received while paused waits for that ``~/start`` and starts from where the
reference stands), ``~/reset`` (back to the start, trajectory rebuilt from
the current parameters; waits for ``~/start`` again if ``wait_for_start``).

Before the start nothing is published on ``reference`` (the controller stays idle and the
chair still).  While stopped and after the end the node keeps publishing the reference it
holds, with zero velocity, so that the controller holds the chair there instead of braking
for a stale input.  Trajectory time is ``(now - start) / 1 s`` from integer nanoseconds of the node
clock; with ``use_sim_time`` the first tick with a valid clock (time > 0) starts the trajectory
(unless ``wait_for_start``), so in lockstep it starts at the platform's first state.

Lockstep start-up: ``/clock`` stands still until the controller's first command, and the
controller needs a reference for that; so ``~/start`` publishes the first reference at once
under ``use_sim_time`` too, and while ``/clock`` has not moved since the last reference was
published, that reference is published again every :data:`REPUBLISH_PERIOD_S` of wall time
(a subscriber matched late gets it; the controller drops the copies it already has as
duplicates).  A start therefore does not depend on the order in which DDS matches the nodes.
"""

from __future__ import annotations

import enum
import math
import time
from typing import Any

from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.errors import ConfigError, TrajectoryError
from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.path_reference import (limits_from_values, load_waypoints,
                                                    PathPose, PathReference)
from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.core.trajectory_clock import TrajectoryClock
from wheelchair_control.nodes.common import latched, reliable, run_node
from wheelchair_control.nodes.conversions import (ns_to_stamp, path_to_poses,
                                                  reference_to_odometry, reference_to_pose,
                                                  s_to_stamp)
from wheelchair_control.nodes.ros_params import SpecParameters

NODE_NAME = TRAJECTORY_PUBLISHER.node_name
#: Wall time between copies of the last reference while /clock stands still [s].
REPUBLISH_PERIOD_S = 0.5


class State(enum.Enum):
    """Where the reference is."""

    WAITING = 'waiting'
    RUNNING = 'running'
    PAUSED = 'paused'
    STOPPED = 'stopped'
    FINISHED = 'finished'


def at_rest(ref: Reference) -> Reference:
    """Return ``ref`` with zero velocities (a held reference)."""
    return Reference(ref.t, ref.x, ref.y, ref.theta, 0.0, 0.0, 0.0, 0.0, ref.x_c, ref.y_c)


class TrajectoryPublisher(Node):
    """Publishes the reference of a core trajectory (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = SpecParameters(self, TRAJECTORY_PUBLISHER, on_change=self._on_change)
        values = self.params.values
        depth = values['qos_depth']
        self.trajectory: Trajectory = self._initial_trajectory(values)
        self.plans = 0
        self.republished = 0
        self.state = State.WAITING
        self._traj_clock = TrajectoryClock(values['pause.ramp_s'])
        self._pending_plan: list[PathPose] | None = None
        self._held_t = 0.0
        self._reference_pub = self.create_publisher(Odometry, 'reference', reliable(depth))
        self._path_pub = self.create_publisher(Path, 'reference_path', latched())
        self._finished_pub = self.create_publisher(Bool, '~/finished', latched())
        self.create_service(Trigger, '~/start', self._start_srv)
        self.create_service(Trigger, '~/stop', self._stop_srv)
        self.create_service(Trigger, '~/pause', self._pause_srv)
        self.create_service(Trigger, '~/reset', self._reset_srv)
        self.create_subscription(Path, 'plan', self._on_plan, reliable(depth))
        self._last_reference: Odometry | None = None
        self._last_reference_ns = 0
        self._last_sent_wall = -float('inf')
        self.create_timer(REPUBLISH_PERIOD_S, self._republish,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._timer = self.create_timer(1.0 / values['publish_rate_hz'], self._tick)
        self._publish_path()
        self._finished_pub.publish(Bool(data=False))

    def _initial_trajectory(self, values: dict[str, Any]) -> Trajectory:
        """Return the path of ``path.waypoints_file`` if given, else ``trajectory.type``'s."""
        name = values['path.waypoints_file']
        if not name:
            return make_trajectory(values)
        try:
            return self._path_trajectory(load_waypoints(name), None, values)
        except TrajectoryError as err:
            raise ConfigError(f"parameter 'path.waypoints_file': {err}") from err

    @staticmethod
    def _path_trajectory(poses: list[PathPose], start: Reference | None,
                         values: dict[str, Any]) -> PathReference:
        return PathReference(poses, values['geometry.a_m'], limits_from_values(values),
                             start=start, min_spacing_m=values['path.min_spacing_m'],
                             allow_reverse=values['path.allow_reverse'])

    @property
    def running(self) -> bool:
        """Return whether the reference moves along the trajectory (running or pausing)."""
        return self.state in (State.RUNNING, State.PAUSED)

    @property
    def finished(self) -> bool:
        """Return whether the trajectory has ended."""
        return self.state is State.FINISHED

    # -- parameters ----------------------------------------------------------------------------

    def _on_change(self, values: dict[str, Any]) -> None:
        if self._timer.timer_period_ns != round(1e9 / values['publish_rate_hz']):
            self._restart_timer()
        self.get_logger().info('parameters changed; the trajectory follows them after ~/reset')

    def _restart_timer(self) -> None:
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(1.0 / self.params.values['publish_rate_hz'], self._tick)

    # -- services ------------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _trajectory_ns(self) -> int:
        """
        Return the time base of the trajectory [ns].

        ``/clock`` under ``use_sim_time``, else the monotonic clock, so that a step of the
        computer's clock (NTP, chrony) changes the stamps but does not make the reference jump
        along the trajectory.
        """
        if self.get_parameter('use_sim_time').value:
            return self._now_ns()
        return time.monotonic_ns()

    def _start_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        response.success, response.message = self.start()
        return response

    def _stop_srv(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if self.state not in (State.RUNNING, State.PAUSED):
            response.success, response.message = False, f'not running ({self.state.value})'
            return response
        self._held_t = self._elapsed_s(self._trajectory_ns())
        self._pending_plan = None
        self.state = State.STOPPED
        response.success, response.message = True, f'stopped at t = {self._held_t:.3f} s'
        return response

    def _pause_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        if self.state is not State.RUNNING:
            response.success, response.message = False, f'not running ({self.state.value})'
            return response
        self._traj_clock.pause(self._trajectory_ns())
        self.state = State.PAUSED
        response.success = True
        response.message = (f'pausing: slowing to a stop along the path over '
                            f'{self._traj_clock.ramp_s:g} s; ~/start resumes')
        return response

    def _reset_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        self.trajectory = self._initial_trajectory(self.params.values)
        self.state = State.WAITING
        self._traj_clock = TrajectoryClock(self.params.values['pause.ramp_s'])
        self._pending_plan = None
        self._held_t = 0.0
        self._publish_path()
        self._finished_pub.publish(Bool(data=False))
        response.success, response.message = True, 'reset to the start'
        return response

    def start(self) -> tuple[bool, str]:
        """Start (or resume after ``~/stop`` or ``~/pause``) now; return (success, message)."""
        now = self._now_ns()
        if now <= 0:
            return False, 'no clock yet'
        if self.state in (State.RUNNING, State.FINISHED):
            return False, f'already {self.state.value}'
        if self.state is State.PAUSED:
            return self._resume()
        self._traj_clock.start(self._trajectory_ns(), self._held_t)
        self.state = State.RUNNING
        self.get_logger().info(f'trajectory started ({self.trajectory.duration_s:.2f} s)')
        if not self.get_parameter('use_sim_time').value:
            # real time: the first reference now, and the next ones in phase with it
            self._restart_timer()
        # under use_sim_time too: a lockstep /clock waits for the command this one allows
        self._publish_reference(self.trajectory.sample(self._held_t), now)
        return True, f'started at t = {self._held_t:.3f} s'

    def _resume(self) -> tuple[bool, str]:
        """Leave PAUSED: ramp back up, or start a plan received while paused from here."""
        now_ns = self._trajectory_ns()
        self.state = State.RUNNING
        poses, self._pending_plan = self._pending_plan, None
        if poses is not None:
            tau = self._traj_clock.tau_s(now_ns)
            here = self._traj_clock.scale(self.trajectory.sample(tau), now_ns)
            try:
                self.trajectory = self._path_trajectory(poses, here, self.params.values)
            except TrajectoryError as err:
                self.get_logger().warn(f'plan kept while paused refused: {err}')
                self._traj_clock.resume(now_ns)
                return True, 'resuming (the plan kept while paused was refused)'
            self.plans += 1
            self._traj_clock.start(now_ns, 0.0)
            self._publish_path()
            return True, f'resuming on plan {self.plans}'
        self._traj_clock.resume(now_ns)
        return True, f'resuming over {self._traj_clock.ramp_s:g} s'

    # -- plans -----------------------------------------------------------------------------

    def _on_plan(self, msg: Path) -> None:
        values = self.params.values
        frame = msg.header.frame_id
        if frame and frame.lstrip('/') != values['frame_id'].lstrip('/'):
            self.get_logger().warn(f'plan in frame {frame!r} refused: the reference is in '
                                   f'{values["frame_id"]!r} (no transform here)')
            return
        if len(msg.poses) < 2:
            self.get_logger().warn(f'plan with {len(msg.poses)} pose(s) refused: need 2')
            return
        if self.state is State.PAUSED:
            # the occupant or an operator paused: a plan does not start the chair again
            self._pending_plan = path_to_poses(msg)
            self.get_logger().info(f'plan with {len(msg.poses)} poses kept until ~/start '
                                   '(paused)')
            return
        now_ns = self._trajectory_ns()
        start: Reference | None = None
        if self.state is State.RUNNING:
            start = self._traj_clock.scale(self.trajectory.sample(self._elapsed_s(now_ns)), now_ns)
        elif self.state is State.STOPPED:
            start = at_rest(self.trajectory.sample(self._held_t))
        elif self.state is State.FINISHED:
            start = self.trajectory.sample(self.trajectory.duration_s)
        try:
            trajectory = self._path_trajectory(path_to_poses(msg), start, values)
        except TrajectoryError as err:
            self.get_logger().warn(f'plan refused: {err}')
            return
        self.trajectory = trajectory
        self.plans += 1
        self._held_t = 0.0
        if self.state is State.RUNNING:
            self._traj_clock.start(now_ns, 0.0)
        elif self.state is State.FINISHED:
            self.state = State.RUNNING
            self._traj_clock.start(now_ns, 0.0)
            self._finished_pub.publish(Bool(data=False))
        self.get_logger().info(f'plan {self.plans}: {len(msg.poses)} poses, '
                               f'{trajectory.duration_s:.2f} s ({self.state.value})')
        self._publish_path()

    # -- publishing ----------------------------------------------------------------------------

    def _elapsed_s(self, now_ns: int) -> float:
        """Return the trajectory time at ``now_ns`` of :meth:`_trajectory_ns` [s]."""
        return self._traj_clock.tau_s(now_ns)

    def _tick(self) -> None:
        now = self._now_ns()
        if now <= 0:
            return  # use_sim_time and no /clock yet
        if self.state is State.WAITING and not self.params.values['wait_for_start']:
            self.start()
        if self.state in (State.RUNNING, State.PAUSED):
            traj_ns = self._trajectory_ns()
            t = self._elapsed_s(traj_ns)
            ref = self._traj_clock.scale(self.trajectory.sample(t), traj_ns)
            if t >= self.trajectory.duration_s:
                self.state = State.FINISHED
                self._finished_pub.publish(Bool(data=True))
                self.get_logger().info(f'trajectory finished at t = {t:.3f} s')
        elif self.state is State.FINISHED:
            ref = self.trajectory.sample(self.trajectory.duration_s)
        elif self.state is State.STOPPED:
            ref = at_rest(self.trajectory.sample(self._held_t))
        else:
            return  # waiting for ~/start
        self._publish_reference(ref, now)

    def _publish_reference(self, ref: Reference, stamp_ns: int) -> None:
        msg = reference_to_odometry(ref, ns_to_stamp(stamp_ns), self.params.values['frame_id'])
        self._reference_pub.publish(msg)
        self._last_reference = msg
        self._last_reference_ns = stamp_ns
        self._last_sent_wall = time.monotonic()

    def _republish(self) -> None:
        """Publish the last reference again while /clock stands still (module docstring)."""
        if (self._last_reference is None or not self.get_parameter('use_sim_time').value
                or self.state is State.WAITING):
            return
        if self._now_ns() != self._last_reference_ns:
            return
        if time.monotonic() - self._last_sent_wall < REPUBLISH_PERIOD_S * 0.9:
            return
        self._reference_pub.publish(self._last_reference)
        self._last_sent_wall = time.monotonic()
        self.republished += 1

    def _publish_path(self) -> None:
        values = self.params.values
        step = values['path_resolution_s']
        duration = self.trajectory.duration_s
        count = int(math.floor(duration / step)) + 1
        times = [min(i * step, duration) for i in range(count)]
        if times[-1] < duration:
            times.append(duration)
        msg = Path()
        msg.header.stamp = ns_to_stamp(max(self._now_ns(), 0))
        msg.header.frame_id = values['frame_id']
        msg.poses = [reference_to_pose(self.trajectory.sample(t), s_to_stamp(t),
                                       values['frame_id']) for t in times]
        self._path_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    """Run the ``trajectory_publisher`` node."""
    return run_node(TrajectoryPublisher, args, TRAJECTORY_PUBLISHER,
                    'Publishes the reference trajectory on reference and reference_path.')


if __name__ == '__main__':
    raise SystemExit(main())

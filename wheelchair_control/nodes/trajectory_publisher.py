"""
``trajectory_publisher``: the reference trajectory on ``reference``, the whole path once.

Every rule (states, start/stop/pause/reset, plans and their joins, the end) is in
:class:`~wheelchair_control.core.reference_publisher.ReferencePublisherCore`, documented and
tested there without ROS; this node converts messages and calls it with its clocks.

Topics (relative names)
-----------------------
``reference`` (``nav_msgs/Odometry``, ``publish_rate_hz``)
    pose = reference G pose, twist = (v_R, omega_R) at C; stamped with the node clock.
``reference_path`` (``nav_msgs/Path``, transient local)
    Poses every ``path_resolution_s``; each pose's stamp is its time from the trajectory's
    start (not a clock time).  Published at start-up, after ``~/reset`` and after a plan.
``~/finished`` (``std_msgs/Bool``, transient local)
    ``true`` once the trajectory has ended (it is also logged), ``false`` before.
in ``plan`` (``nav_msgs/Path``, as Nav2's planner publishes it; RViz): a path of C in
    ``frame_id`` (an empty frame is taken as ``frame_id``; another frame is refused with a
    warning).  It becomes the trajectory (``core.path_reference``, limits ``path.*``): while
    running, joined from the current reference (position, heading, v and omega continuous),
    at once; while waiting or stopped it replaces the trajectory there; after the end it
    starts from where the reference stands.  ``reference_path`` is published again.  A plan
    out of the bounds of ``core.path_reference`` (a pose not finite, a quaternion that is no
    rotation, too many poses, too far, too long) is refused with a warning naming the pose
    and the bound, counted (``core.counters()``), and the trajectory stays as it was.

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
for a stale input.  The core gets two clocks: the node clock (the stamps; 0 means no clock
yet) and the time base of the trajectory, ``/clock`` under ``use_sim_time``, else the
monotonic clock; with ``use_sim_time`` the first tick with a valid clock (time > 0) starts the
trajectory (unless ``wait_for_start``), so in lockstep it starts at the platform's first state.

Failures: every callback (timers, the ``plan`` subscription, the services, the parameter
callback) runs inside a :class:`~.common.CallbackGuard` (``guard``): an exception never
reaches the executor (in ``chair_stack`` it runs the controller and the bridge too); it is
logged at ERROR (throttled) and counted (``guard.failures()``).  Then: the reference timer's
failure slows a running reference to a stop along the path (``ReferencePublisherCore.fault``,
as ``~/pause``; ``~/start`` resumes); a failed plan is refused (counted) and the trajectory
kept; a failed service answers ``success = false`` with the error.

Lockstep start-up: ``/clock`` stands still until the controller's first command, and the
controller needs a reference for that; so ``~/start`` publishes the first reference at once
under ``use_sim_time`` too, and while ``/clock`` has not moved since the last reference was
published, that reference is published again every :data:`REPUBLISH_PERIOD_S` of wall time
(a subscriber matched late gets it; the controller drops the copies it already has as
duplicates).  A start therefore does not depend on the order in which DDS matches the nodes.
"""

from __future__ import annotations

import math
import time
from typing import Any

from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.path_reference import PathPose, poses_from_orientations
from wheelchair_control.core.reference_publisher import (at_rest, LogLevel, Outcome,
                                                         ReferencePublisherCore, State)
from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.nodes.common import CallbackGuard, latched, reliable, run_node
from wheelchair_control.nodes.conversions import (ns_to_stamp, reference_to_odometry,
                                                  reference_to_pose, s_to_stamp)
from wheelchair_control.nodes.ros_params import SpecParameters

NODE_NAME = TRAJECTORY_PUBLISHER.node_name
#: Wall time between copies of the last reference while /clock stands still [s].
REPUBLISH_PERIOD_S = 0.5

__all__ = ['NODE_NAME', 'REPUBLISH_PERIOD_S', 'State', 'TrajectoryPublisher', 'at_rest',
           'main', 'plan_poses']


class TrajectoryPublisher(Node):
    """Publishes the reference of a core trajectory (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        #: Every callback runs inside it (module docstring, Failures).
        self.guard = CallbackGuard(self, on_failure=self._on_failure)
        self.params = SpecParameters(self, TRAJECTORY_PUBLISHER,
                                     on_change=self.guard(self._on_change))
        values = self.params.values
        depth = values['qos_depth']
        self.core = ReferencePublisherCore(values)
        self.republished = 0
        self._reference_pub = self.create_publisher(Odometry, 'reference', reliable(depth))
        self._path_pub = self.create_publisher(Path, 'reference_path', latched())
        self._finished_pub = self.create_publisher(Bool, '~/finished', latched())
        self.create_service(Trigger, '~/start', self.guard.service(self._start_srv))
        self.create_service(Trigger, '~/stop', self.guard.service(self._stop_srv))
        self.create_service(Trigger, '~/pause', self.guard.service(self._pause_srv))
        self.create_service(Trigger, '~/reset', self.guard.service(self._reset_srv))
        self.create_subscription(Path, 'plan', self.guard(self._on_plan), reliable(depth))
        self._last_reference: Odometry | None = None
        self._last_reference_ns = 0
        self._last_sent_wall = -float('inf')
        self.create_timer(REPUBLISH_PERIOD_S, self.guard(self._republish),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._timer = self.create_timer(1.0 / values['publish_rate_hz'], self.guard(self._tick))
        self._publish_path()
        self._finished_pub.publish(Bool(data=False))

    # -- the core's state, for tools and tests -------------------------------------------------

    @property
    def trajectory(self) -> Trajectory:
        """Return the trajectory followed now."""
        return self.core.trajectory

    @property
    def state(self) -> State:
        """Return where the reference is."""
        return self.core.state

    @property
    def plans(self) -> int:
        """Return how many plans became the trajectory."""
        return self.core.plans

    @property
    def running(self) -> bool:
        """Return whether the reference moves along the trajectory (running or pausing)."""
        return self.core.running

    @property
    def finished(self) -> bool:
        """Return whether the trajectory has ended."""
        return self.core.finished

    # -- parameters ----------------------------------------------------------------------------

    def _on_change(self, values: dict[str, Any]) -> None:
        self.core.update_values(values)
        if self._timer.timer_period_ns != round(1e9 / values['publish_rate_hz']):
            self._restart_timer()
        self.get_logger().info('parameters changed; the trajectory follows them after ~/reset')

    def _restart_timer(self) -> None:
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(1.0 / self.params.values['publish_rate_hz'],
                                        self.guard(self._tick))

    def _on_failure(self, name: str, err: Exception) -> None:
        """React to an exception of callback ``name`` (module docstring, Failures)."""
        reason = f'{type(err).__name__}: {err}'
        if name == 'tick':
            self._apply(self.core.fault(reason, self._trajectory_ns()), self._now_ns())
        elif name == 'on_plan':
            self._apply(self.core.refuse_plan(err), self._now_ns())

    # -- clocks --------------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _sim_time(self) -> bool:
        return bool(self.get_parameter('use_sim_time').value)

    def _trajectory_ns(self) -> int:
        """Return the time base of the trajectory [ns]: ``/clock`` or the monotonic clock."""
        if self._sim_time():
            return self._now_ns()
        return time.monotonic_ns()

    def _elapsed_s(self, trajectory_ns: int) -> float:
        """Return the trajectory time at ``trajectory_ns`` of :meth:`_trajectory_ns` [s]."""
        return self.core.elapsed_s(trajectory_ns)

    # -- services ------------------------------------------------------------------------------

    def _respond(self, outcome: Outcome, clock_ns: int, response: Trigger.Response
                 ) -> Trigger.Response:
        self._apply(outcome, clock_ns)
        response.success, response.message = outcome.success, outcome.message
        return response

    def _start_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        response.success, response.message = self.start()
        return response

    def _stop_srv(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        return self._respond(self.core.stop(self._trajectory_ns()), self._now_ns(), response)

    def _pause_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        return self._respond(self.core.pause(self._trajectory_ns()), self._now_ns(), response)

    def _reset_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        return self._respond(self.core.reset(self.params.values), self._now_ns(), response)

    def start(self) -> tuple[bool, str]:
        """Start (or resume after ``~/stop`` or ``~/pause``) now; return (success, message)."""
        now = self._now_ns()
        outcome = self.core.start(now, self._trajectory_ns())
        self._apply(outcome, now)
        return outcome.success, outcome.message

    # -- plans -----------------------------------------------------------------------------

    def _on_plan(self, msg: Path) -> None:
        outcome = self.core.admit_plan(len(msg.poses), msg.header.frame_id)
        if outcome is None:
            try:
                poses = plan_poses(msg)
            except TrajectoryError as err:
                outcome = self.core.refuse_plan(err)
            else:
                outcome = self.core.follow_plan(poses, self._trajectory_ns())
        self._apply(outcome, self._now_ns())

    # -- publishing ----------------------------------------------------------------------------

    def _tick(self) -> None:
        now = self._now_ns()
        self._apply(self.core.tick(now, self._trajectory_ns()), now)

    def _apply(self, outcome: Outcome, clock_ns: int) -> None:
        """Do what the core asks: log, re-phase the timer, publish (:class:`Outcome`)."""
        logger = self.get_logger()
        for level, line in outcome.logs:
            if level is LogLevel.WARN:
                logger.warn(line)
            else:
                logger.info(line)
        if outcome.rephase and not self._sim_time():
            # real time: the first reference now, and the next ones in phase with it
            self._restart_timer()
        if outcome.finished is not None:
            self._finished_pub.publish(Bool(data=outcome.finished))
        if outcome.path_changed:
            self._publish_path()
        for ref in outcome.references:
            self._publish_reference(ref, clock_ns)

    def _publish_reference(self, ref: Reference, stamp_ns: int) -> None:
        msg = reference_to_odometry(ref, ns_to_stamp(stamp_ns), self.params.values['frame_id'])
        self._reference_pub.publish(msg)
        self._last_reference = msg
        self._last_reference_ns = stamp_ns
        self._last_sent_wall = time.monotonic()

    def _republish(self) -> None:
        """Publish the last reference again while /clock stands still (module docstring)."""
        if (self._last_reference is None or not self._sim_time()
                or self.core.state is State.WAITING):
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
        trajectory = self.core.trajectory
        step = values['path_resolution_s']
        duration = trajectory.duration_s
        count = int(math.floor(duration / step)) + 1
        times = [min(i * step, duration) for i in range(count)]
        if times[-1] < duration:
            times.append(duration)
        msg = Path()
        msg.header.stamp = ns_to_stamp(max(self._now_ns(), 0))
        msg.header.frame_id = values['frame_id']
        msg.poses = [reference_to_pose(trajectory.sample(t), s_to_stamp(t), values['frame_id'])
                     for t in times]
        self._path_pub.publish(msg)


def plan_poses(msg: Path) -> list[PathPose]:
    """
    Return the poses of C of a ``nav_msgs/Path`` (Nav2's ``plan``, RViz).

    :func:`~wheelchair_control.core.path_reference.poses_from_orientations` decides: a
    quaternion all zeros gives no yaw; a pose that is not finite or whose quaternion is no
    rotation raises :class:`~wheelchair_control.core.path_reference.PlanError`.
    """
    n = len(msg.poses)
    positions = np.empty((n, 3))
    quaternions = np.empty((n, 4))
    for i, stamped in enumerate(msg.poses):
        p, q = stamped.pose.position, stamped.pose.orientation
        positions[i] = (p.x, p.y, p.z)
        quaternions[i] = (q.x, q.y, q.z, q.w)
    return poses_from_orientations(positions, quaternions)


def main(args: list[str] | None = None) -> int:
    """Run the ``trajectory_publisher`` node."""
    return run_node(TrajectoryPublisher, args, TRAJECTORY_PUBLISHER,
                    'Publishes the reference trajectory on reference and reference_path.')


if __name__ == '__main__':
    raise SystemExit(main())

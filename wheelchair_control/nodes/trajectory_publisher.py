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

Services (``std_srvs/Trigger``): ``~/start`` (in real time it publishes the first reference at
once and the next ones in phase with it), ``~/stop`` (hold where the reference is, at
rest; ``~/start`` resumes from there), ``~/reset`` (back to the start, trajectory rebuilt from
the current parameters; waits for ``~/start`` again if ``wait_for_start``).

Before the start nothing is published on ``reference`` (the controller stays idle and the
chair still).  While stopped and after the end the node keeps publishing the reference it
holds, with zero velocity, so that the controller holds the chair there instead of braking
for a stale input.  Trajectory time is ``(now - start) / 1 s`` from integer nanoseconds of the node
clock; with ``use_sim_time`` the first tick with a valid clock (time > 0) starts the trajectory
(unless ``wait_for_start``), so in lockstep it starts at the platform's first state.
"""

from __future__ import annotations

import enum
import math
import time
from typing import Any

from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.nodes.common import latched, reliable, run_node
from wheelchair_control.nodes.conversions import (ns_to_stamp, reference_to_odometry,
                                                  reference_to_pose, s_to_stamp)
from wheelchair_control.nodes.ros_params import SpecParameters

NODE_NAME = TRAJECTORY_PUBLISHER.node_name


class State(enum.Enum):
    """Where the reference is."""

    WAITING = 'waiting'
    RUNNING = 'running'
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
        self.trajectory: Trajectory = make_trajectory(values)
        self.state = State.WAITING
        self._start_ns: int | None = None
        self._held_t = 0.0
        self._reference_pub = self.create_publisher(Odometry, 'reference', reliable(depth))
        self._path_pub = self.create_publisher(Path, 'reference_path', latched())
        self._finished_pub = self.create_publisher(Bool, '~/finished', latched())
        self.create_service(Trigger, '~/start', self._start_srv)
        self.create_service(Trigger, '~/stop', self._stop_srv)
        self.create_service(Trigger, '~/reset', self._reset_srv)
        self._timer = self.create_timer(1.0 / values['publish_rate_hz'], self._tick)
        self._publish_path()
        self._finished_pub.publish(Bool(data=False))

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
        if self.state is not State.RUNNING:
            response.success, response.message = False, f'not running ({self.state.value})'
            return response
        self._held_t = self._elapsed_s(self._trajectory_ns())
        self.state = State.STOPPED
        response.success, response.message = True, f'stopped at t = {self._held_t:.3f} s'
        return response

    def _reset_srv(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        self.trajectory = make_trajectory(self.params.values)
        self.state = State.WAITING
        self._start_ns = None
        self._held_t = 0.0
        self._publish_path()
        self._finished_pub.publish(Bool(data=False))
        response.success, response.message = True, 'reset to the start'
        return response

    def start(self) -> tuple[bool, str]:
        """Start (or resume after ``~/stop``) the trajectory now; return (success, message)."""
        now = self._now_ns()
        if now <= 0:
            return False, 'no clock yet'
        if self.state in (State.RUNNING, State.FINISHED):
            return False, f'already {self.state.value}'
        self._start_ns = self._trajectory_ns() - round(self._held_t * 1e9)
        self.state = State.RUNNING
        self.get_logger().info(f'trajectory started ({self.trajectory.duration_s:.2f} s)')
        if not self.get_parameter('use_sim_time').value:
            # real time: the first reference now, and the next ones in phase with it
            self._restart_timer()
            self._publish_reference(self.trajectory.sample(self._held_t), now)
        return True, f'started at t = {self._held_t:.3f} s'

    # -- publishing ----------------------------------------------------------------------------

    def _elapsed_s(self, now_ns: int) -> float:
        """Return the trajectory time at ``now_ns`` of :meth:`_trajectory_ns` [s]."""
        assert self._start_ns is not None
        return (now_ns - self._start_ns) / 1e9

    def _tick(self) -> None:
        now = self._now_ns()
        if now <= 0:
            return  # use_sim_time and no /clock yet
        if self.state is State.WAITING and not self.params.values['wait_for_start']:
            self.start()
        if self.state is State.RUNNING:
            t = self._elapsed_s(self._trajectory_ns())
            ref = self.trajectory.sample(t)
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
        self._reference_pub.publish(reference_to_odometry(
            ref, ns_to_stamp(stamp_ns), self.params.values['frame_id']))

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

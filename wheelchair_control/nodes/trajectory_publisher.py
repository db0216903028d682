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
    Poses every ``path_resolution_s`` (coarser for a long trajectory: at most
    ``core.reference_publisher.MAX_REFERENCE_PATH_POSES``); each pose's stamp is its time from
    the trajectory's start (not a clock time).  Published at start-up, after ``~/reset`` and
    when a plan takes over.
``~/finished`` (``std_msgs/Bool``, transient local)
    ``true`` once the trajectory has ended (it is also logged), ``false`` before.
in ``pose`` (``nav_msgs/Odometry``, the controller's ``pose``: remap them together): the
    chair's pose of C in ``frame_id`` (another frame is ignored, said once); a plan after the
    reference stopped or ended starts where the chair is when it is off the reference (more
    than ``path.tolerance_m``) and its last pose is younger than 1 s.
in ``plan`` (``nav_msgs/Path``, as Nav2's planner publishes it; RViz): a path of C in
    ``frame_id`` (an empty frame is taken as ``frame_id``; another frame is refused with a
    warning).  It becomes the trajectory (``core.path_reference``, limits ``path.*``): while
    running, joined from the reference where it will be at the switch time (below; position,
    heading, v and omega continuous); while waiting or stopped it replaces the trajectory
    there once built; after the end it starts from where the reference stands.
    ``reference_path`` is published again when it takes over.  A plan
    out of the bounds of ``core.path_reference`` (a pose not finite, a quaternion that is no
    rotation, too many poses, too far, too long) is refused with a warning naming the pose
    and the bound, counted (``core.counters()``), and the trajectory stays as it was.

    Off the executor: the subscription takes the serialized message; on the executor the node
    only reads its frame and its number of poses from the CDR header (:func:`plan_header`:
    a plan in another frame or with too many poses is refused before anything is
    deserialized) and asks the core for the join; the :class:`PlanWorker` thread (one plan at
    a time, a newer plan waiting replaces an older one) reads the poses (:func:`plan_arrays`),
    checks them, builds the reference and the ``reference_path`` message; a guard condition
    hands the result back to the executor, where the core takes it
    (``core.reference_publisher``, Plans built elsewhere: a moving reference switches at the
    join's switch time, up to a few seconds after the plan for the largest ones, so the old
    reference is published until then and the switch is continuous).  Under ``use_sim_time``
    (lockstep) the plan is built on the executor instead: simulated time would not wait for
    the worker, and a run must give the same result every time.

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

from collections import deque
from dataclasses import dataclass
import struct
import threading
import time
from typing import Any, Callable, Sequence

from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.path_reference import (PlanError, poses_from_orientations,
                                                    transform_poses)
from wheelchair_control.core.reference_publisher import (at_rest, build_plan, BuiltPlan,
                                                         LogLevel, Outcome, PlanRequest,
                                                         ReferencePublisherCore, same_frame,
                                                         State)
from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.nodes.common import (apply_process_realtime, CallbackGuard, latched,
                                             reliable, run_node)
from wheelchair_control.nodes.conversions import (ns_to_stamp, odometry_to_pose_args,
                                                  reference_to_odometry, reference_to_pose,
                                                  s_to_stamp)
from wheelchair_control.nodes.ros_params import SpecParameters
from wheelchair_control.nodes.tf_lookup import make_tf_lookup, TfError

NODE_NAME = TRAJECTORY_PUBLISHER.node_name
#: Wall time between copies of the last reference while /clock stands still [s].
REPUBLISH_PERIOD_S = 0.5
#: Longest wait for the plan worker to end when the node is destroyed [s].
WORKER_STOP_TIMEOUT_S = 5.0
#: Fewest bytes of one ``PoseStamped`` in CDR: stamp, frame_id (length, NUL), 7 doubles.
CDR_POSE_MIN_BYTES = 8 + 4 + 1 + 7 * 8

__all__ = ['NODE_NAME', 'PlanJob', 'PlanResult', 'PlanWorker', 'REPUBLISH_PERIOD_S', 'State',
           'TrajectoryPublisher', 'at_rest', 'main', 'plan_arrays', 'plan_header']


@dataclass(frozen=True)
class PlanJob:
    """A plan for the worker: the core's request, and the message when it has no poses yet."""

    request: PlanRequest
    raw: bytes | None = None


@dataclass(frozen=True)
class PlanResult:
    """What the worker made of a :class:`PlanJob`; ``build_s`` its wall time [s]."""

    built: BuiltPlan
    path: Path | None = None
    build_s: float = 0.0
    dropped: bool = False


class PlanWorker:
    """
    One thread that builds plans off the executor, one at a time.

    :meth:`submit` a job; a job still waiting when a newer one comes is replaced (it comes
    back as a :class:`PlanResult` with ``dropped``).  ``build(job)`` runs on the thread and
    must not raise; after each result ``on_result()`` is called there (a guard condition's
    ``trigger``); :meth:`results` takes the results on the executor.

    Parameters
    ----------
    build:
        Makes the result of a job (on the worker thread).
    on_result:
        Called on the worker thread after each result (and after a replaced job).
    name:
        Of the thread.

    """

    def __init__(self, build: Callable[[PlanJob], PlanResult], on_result: Callable[[], None],
                 name: str = 'plan-worker') -> None:
        self._build = build
        self._on_result = on_result
        self._cond = threading.Condition()
        self._job: PlanJob | None = None
        self._results: deque[PlanResult] = deque()
        self._stopped = False
        self._busy = False
        #: Jobs built so far.
        self.built = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: PlanJob) -> None:
        """Build ``job`` next (a job waiting is replaced by it)."""
        with self._cond:
            replaced, self._job = self._job, job
            if replaced is not None:
                self._results.append(PlanResult(BuiltPlan(replaced.request, ()), dropped=True))
            self._cond.notify()
        if replaced is not None:
            self._on_result()

    def results(self) -> list[PlanResult]:
        """Return (and forget) the results so far, oldest first."""
        with self._cond:
            out = list(self._results)
            self._results.clear()
        return out

    @property
    def idle(self) -> bool:
        """Return whether no job waits or is being built."""
        with self._cond:
            return self._job is None and not self._busy

    def stop(self, timeout_s: float = WORKER_STOP_TIMEOUT_S) -> None:
        """End the thread after the job it builds (``timeout_s`` [s] at most)."""
        with self._cond:
            self._stopped = True
            self._job = None
            self._cond.notify()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._job is None and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                job, self._job = self._job, None
                self._busy = True
            result = self._build(job)
            with self._cond:
                self._busy = False
                self.built += 1
                if self._stopped:
                    return
                self._results.append(result)
            self._on_result()


def _cdr_order(raw: bytes) -> str:
    """Return the ``struct`` byte order of a CDR buffer's encapsulation (ValueError: other)."""
    if raw[:2] == b'\x00\x01':
        return '<'
    if raw[:2] == b'\x00\x00':
        return '>'
    raise ValueError(f'encapsulation 0x{raw[:2].hex()}: not plain CDR')


def _cdr_header(body: memoryview, order: str, offset: int, decode: bool = True
                ) -> tuple[str, int]:
    """Return a ``std_msgs/Header``'s frame_id at ``offset`` of ``body`` and the end of it."""
    offset = (offset + 3) & ~3
    if offset + 12 > len(body):
        raise ValueError(f'a header at {offset} runs past the end of {len(body)} bytes')
    (length,) = struct.unpack_from(order + 'I', body, offset + 8)
    end = offset + 12 + length
    if length < 1 or end > len(body) or body[end - 1] != 0:
        raise ValueError(f'a frame_id of {length} bytes at {offset + 12} runs past the end of '
                         f'{len(body)} bytes (or has no NUL)')
    if not decode:
        return '', end
    try:
        frame = bytes(body[offset + 12:end - 1]).decode('utf-8')
    except UnicodeDecodeError as err:
        raise ValueError(f'a frame_id is not UTF-8: {err}') from err
    return frame, end


def plan_header(raw: bytes) -> tuple[str, int]:
    """
    Return the frame and the number of poses of a serialized ``nav_msgs/Path``.

    Read from the CDR header without deserializing the message: the encapsulation (CDR,
    either byte order), the header's stamp and ``frame_id``, then the length of ``poses``.
    Raises :class:`ValueError` for bytes that are no such message (another encapsulation, a
    string or a length that runs past the end).
    """
    if len(raw) < 4 + 8 + 4 + 4:
        raise ValueError(f'{len(raw)} bytes: too short for a nav_msgs/Path')
    order = _cdr_order(raw)
    body = memoryview(raw)[4:]
    frame, end = _cdr_header(body, order, 0)
    offset = (end + 3) & ~3
    if offset + 4 > len(body):
        raise ValueError('no length of poses')
    (count,) = struct.unpack_from(order + 'I', body, offset)
    if count * CDR_POSE_MIN_BYTES > len(body) - offset - 4:
        raise ValueError(f'{count} poses claimed in {len(body) - offset - 4} bytes')
    return frame, count


def plan_arrays(raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the positions (N, 3) [m] and quaternions (N, 4: x, y, z, w) of a serialized Path.

    Reads the CDR (:func:`plan_header`, then each ``PoseStamped``: a header, 8-byte aligned
    ``Point`` and ``Quaternion``) straight into arrays, without the Python message objects of
    ``rclpy.serialization.deserialize_message`` (twenty times as fast; what rclpy's
    serializer writes, ``test_trajectory_publisher`` checks).  Raises :class:`ValueError` for
    bytes that are no such message.
    """
    _, count = plan_header(raw)
    order = _cdr_order(raw)
    body = memoryview(raw)[4:]
    _, end = _cdr_header(body, order, 0)
    offset = ((end + 3) & ~3) + 4
    values = np.empty((count, 7))
    pose = struct.Struct(order + '7d')
    for i in range(count):
        _, end = _cdr_header(body, order, offset, decode=False)
        start = (end + 7) & ~7
        if start + 56 > len(body):
            raise ValueError(f'pose {i} runs past the end of {len(body)} bytes')
        values[i] = pose.unpack_from(body, start)
        offset = start + 56
    return values[:, :3], values[:, 3:]


class TrajectoryPublisher(Node):
    """Publishes the reference of a core trajectory (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        #: Added to every reading of the node clock [s]: the seam through which the fault
        #: campaign steps this computer's clock (0 everywhere else; not a parameter).
        self.clock_offset_s = 0.0
        #: Every callback runs inside it (module docstring, Failures).
        self.guard = CallbackGuard(self, on_failure=self._on_failure)
        self.params = SpecParameters(self, TRAJECTORY_PUBLISHER,
                                     on_change=self.guard(self._on_change))
        values = self.params.values
        depth = values['qos_depth']
        self.core = ReferencePublisherCore(values, build_inline=False)
        self.republished = 0
        self._paths: dict[int, tuple[Trajectory, Path]] = {}
        self._reference_pub = self.create_publisher(Odometry, 'reference', reliable(depth))
        self._path_pub = self.create_publisher(Path, 'reference_path', latched())
        self._finished_pub = self.create_publisher(Bool, '~/finished', latched())
        self.create_service(Trigger, '~/start', self.guard.service(self._start_srv))
        self.create_service(Trigger, '~/stop', self.guard.service(self._stop_srv))
        self.create_service(Trigger, '~/pause', self.guard.service(self._pause_srv))
        self.create_service(Trigger, '~/reset', self.guard.service(self._reset_srv))
        self.create_subscription(Path, 'plan', self.guard(self._on_plan), reliable(depth),
                                 raw=True)
        self.create_subscription(Odometry, 'pose', self.guard(self._on_pose), reliable(depth))
        self._told_pose_frame = False
        self.tf, self._tf_off = make_tf_lookup(self)
        if self.tf is None:
            self.get_logger().info(f'TF off: {self._tf_off}')
        self._built = self.create_guard_condition(self.guard(self._on_plans_built))
        self.worker = PlanWorker(self._build, self._built.trigger, name=f'{NODE_NAME}-plans')
        #: Wall time of the worker's last build [s] (``nan``: none yet).
        self.last_build_s = float('nan')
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

    def destroy_node(self) -> None:
        """End the plan worker, then destroy the node."""
        self.worker.stop()
        super().destroy_node()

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
        return self.get_clock().now().nanoseconds + int(self.clock_offset_s * 1e9)

    def _sim_time(self) -> bool:
        """Return True under ``use_sim_time`` (lockstep: plans are built on the executor)."""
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

    def _on_pose(self, msg: Odometry) -> None:
        """Take the chair's pose (the controller's ``pose``): a plan from rest starts there."""
        frame = msg.header.frame_id
        if frame and not same_frame(frame, self.params.values['frame_id']):
            if not self._told_pose_frame:
                self._told_pose_frame = True
                self.get_logger().warning(
                    f"pose in frame {frame!r}, not frame_id {self.params.values['frame_id']!r}: "
                    'plans from rest start where the reference stands, not at the chair')
            return
        _, x_c, y_c, theta = odometry_to_pose_args(msg)
        self.core.note_chair_pose(x_c, y_c, theta, self._trajectory_ns())

    def _on_plan(self, raw: bytes) -> None:
        """Take a serialized plan: read its header, ask for its join, hand it to the worker."""
        try:
            frame, count = plan_header(raw)
        except ValueError as err:
            self._apply(self.core.refuse_plan(PlanError('malformed', f'path: {err}'),
                                              received=True), self._now_ns())
            return
        target = self.params.values['frame_id']
        if frame and not same_frame(frame, target):
            self._on_plan_elsewhere(raw, frame, count, target)
            return
        outcome = self.core.admit_plan(count, frame)
        if outcome is None:
            outcome = self.core.request_plan(count, self._trajectory_ns())
        self._apply(outcome, self._now_ns(), raw)

    def _on_plan_elsewhere(self, raw: bytes, frame: str, count: int, target: str) -> None:
        """Take a plan in another frame through TF into ``frame_id``, or refuse it saying why."""
        why = self._tf_off
        transform = None
        if self.tf is not None:
            try:
                transform = self.tf.planar(target, frame)
            except TfError as err:
                why = str(err)
        if transform is None:
            refusal = self.core.admit_plan(count, frame, untransformed=why)
            if refusal is not None:  # always: the frames differ
                self._apply(refusal, self._now_ns())
            return
        outcome = self.core.admit_plan(count, '')
        if outcome is None:
            try:
                positions, quaternions = plan_arrays(raw)
                poses = transform_poses(poses_from_orientations(positions, quaternions),
                                        *transform)
            except (ValueError, PlanError) as err:
                outcome = self.core.refuse_plan(PlanError('malformed', f'path: {err}'))
            else:
                outcome = self.core.follow_plan(poses, self._trajectory_ns())
        self._apply(outcome, self._now_ns())

    def _build(self, job: PlanJob) -> PlanResult:
        """Build ``job`` (on the worker thread; never raises: a failure is the result)."""
        started = time.monotonic()
        try:
            poses = None
            if job.raw is not None:
                try:
                    positions, quaternions = plan_arrays(job.raw)
                except ValueError as err:
                    raise PlanError('malformed', f'path: {err}') from err
                poses = poses_from_orientations(positions, quaternions)
            built = build_plan(job.request, poses)
            path = None
            if built.trajectory is not None:
                path = path_message(built.path, job.request.values['frame_id'])
        except Exception as err:  # noqa: B902 - the worker's boundary: the core refuses it
            built, path = BuiltPlan(job.request, (), error=err), None
        return PlanResult(built, path, time.monotonic() - started)

    def _on_plans_built(self) -> None:
        """Hand the worker's results to the core (the guard condition, on the executor)."""
        for result in self.worker.results():
            if result.dropped:
                self.core.drop_plan(result.built.request)
                continue
            self._take_built(result)

    def _take_built(self, result: PlanResult) -> None:
        """Give one built plan to the core (on the executor)."""
        self.last_build_s = result.build_s
        if result.path is not None and result.built.trajectory is not None:
            self._keep_path(result.built.trajectory, result.path)
        self._apply(self.core.accept_plan(result.built, self._trajectory_ns()), self._now_ns())

    def _keep_path(self, trajectory: Trajectory, msg: Path) -> None:
        """Keep the worker's ``reference_path`` of ``trajectory`` until it is followed."""
        self._paths[id(trajectory)] = (trajectory, msg)
        while len(self._paths) > 3:
            del self._paths[next(iter(self._paths))]

    # -- publishing ----------------------------------------------------------------------------

    def _tick(self) -> None:
        now = self._now_ns()
        self._apply(self.core.tick(now, self._trajectory_ns()), now)

    def _apply(self, outcome: Outcome, clock_ns: int, raw: bytes | None = None) -> None:
        """
        Do what the core asks: log, re-phase the timer, publish, build (:class:`Outcome`).

        ``raw``: the message of a plan request without poses.
        """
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
        request = outcome.plan_request
        if request is None:
            return
        job = PlanJob(request, raw if request.poses is None else None)
        if self._sim_time():
            # on simulated time the world waits for nobody: a worker's build would land
            # whole seconds of simulated time late (a lockstep run races through a path in
            # half a second), so the plan is built here, deterministically
            self._take_built(self._build(job))
        else:
            self.worker.submit(job)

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
        trajectory = self.core.trajectory
        kept = self._paths.pop(id(trajectory), None)
        if kept is not None and kept[0] is trajectory:
            msg = kept[1]
        else:
            msg = path_message(self.core.reference_path(), self.params.values['frame_id'])
        msg.header.stamp = ns_to_stamp(max(self._now_ns(), 0))
        self._path_pub.publish(msg)


def path_message(samples: Sequence[Reference], frame_id: str) -> Path:
    """Return ``reference_path`` of ``samples``: each pose stamped with its trajectory time."""
    msg = Path()
    msg.header.frame_id = frame_id
    msg.poses = [reference_to_pose(ref, s_to_stamp(ref.t), frame_id) for ref in samples]
    return msg


def _executable_publisher() -> TrajectoryPublisher:
    """Build the publisher of the ``trajectory_publisher`` executable: its process is its own."""
    node = TrajectoryPublisher()
    apply_process_realtime(node, int(node.params.values['realtime.priority']))
    return node


def main(args: list[str] | None = None) -> int:
    """Run the ``trajectory_publisher`` node."""
    return run_node(_executable_publisher, args, TRAJECTORY_PUBLISHER,
                    'Publishes the reference trajectory on reference and reference_path.')


if __name__ == '__main__':
    raise SystemExit(main())

"""
The trajectory publisher's rules as a plain class: :class:`ReferencePublisherCore` (no ROS).

The ``trajectory_publisher`` node converts messages and calls this class; a deterministic
simulation steps the same class with the times it chooses.  Every time is passed in as integer
nanoseconds, every quantity is SI.

Public API
----------
``ReferencePublisherCore(values, trajectory=None, *, build_inline=True)``
    ``values``: the resolved ``trajectory_publisher`` parameter map
    (``TRAJECTORY_PUBLISHER.resolve(...)``); ``trajectory``: the one to follow, default
    :func:`initial_trajectory` of ``values``; ``build_inline``: plans are built inside the call
    that takes them (a simulation, the tests), else handed out to be built elsewhere (the node:
    Plans built elsewhere, below).
``start(clock_ns, trajectory_ns)``, ``stop(trajectory_ns)``, ``pause(trajectory_ns)``,
``reset(values=None)``, ``fault(reason, trajectory_ns)``, ``on_plan(poses, trajectory_ns,
frame_id='')``, ``tick(clock_ns, trajectory_ns)``
    Each returns an :class:`Outcome`: success and message (a service's response), the lines
    to log, the references to publish now, whether ``reference_path`` and ``~/finished``
    change, and a plan to build (:class:`PlanRequest`).
``admit_plan(count, frame_id)``, ``follow_plan(poses, trajectory_ns)``,
``request_plan(count, trajectory_ns)``, ``accept_plan(built, trajectory_ns)``, ``refuse_plan(err)``
    A plan in steps (below); :func:`build_plan` builds a request, on any thread.
``update_values(values)``, ``state``, ``running``, ``finished``, ``trajectory``, ``plans``,
``elapsed_s(trajectory_ns)``, ``reference_path()``, ``counters()``, ``last_refusal``,
``building``.

Two clocks
----------
``clock_ns`` is the node clock (``/clock`` under ``use_sim_time``): the stamps of what the node
publishes, and ``clock_ns <= 0`` means no clock yet (nothing starts, nothing is published).
``trajectory_ns`` is the time base of the trajectory: ``/clock`` under ``use_sim_time``, else a
monotonic clock, so that a step of the computer's clock (NTP, chrony) changes the stamps but
does not make the reference jump along the trajectory.  Trajectory time is
``(trajectory_ns - start) / 1 s`` from integer nanoseconds (:mod:`.trajectory_clock`).

States (:class:`State`)
-----------------------
``WAITING`` (nothing is published) until :meth:`~ReferencePublisherCore.start`, or until the
first :meth:`~ReferencePublisherCore.tick` with a valid clock unless ``wait_for_start``.
``RUNNING``: the reference moves along the trajectory; at its end, ``FINISHED`` (the end is
held at rest, ``~/finished`` true).  ``stop``: ``STOPPED``, the reference held where it is,
at rest; ``start`` resumes from there.  ``pause``: ``PAUSED``, the reference slows to a stop
along the path over ``pause.ramp_s`` (:mod:`.trajectory_clock`); ``start`` speeds it up
again.  ``fault`` (a failure of the node): as ``pause`` while running.  ``reset``: back to
``WAITING`` at the start, the trajectory rebuilt from the current parameters.  A start
publishes its first reference at once (``Outcome.references``) and asks the node to restart
its reference timer in phase with it (``Outcome.rephase``).  :meth:`reference_path` gives the
samples of ``reference_path``: every ``path_resolution_s``, or coarser so that there are at
most :data:`MAX_REFERENCE_PATH_POSES`.

Plans
-----
A path of C (:class:`~.path_reference.PathPose` s) in ``frame_id`` (an empty frame is taken as
``frame_id``; another frame is refused) becomes the trajectory
(:class:`~.path_reference.PathReference`, limits ``path.*``): while running, joined from the
reference (position, heading, v and omega continuous); while waiting or stopped it replaces the
trajectory there; after the end it starts from where the reference stands.  A plan that starts
after the reference stopped or ended starts from where the chair is instead when the chair is
more than ``path.tolerance_m`` from the reference, and the node has given a pose of it younger
than :data:`CHAIR_POSE_MAX_AGE_S` (:meth:`~ReferencePublisherCore.note_chair_pose`): a stop
may have left the chair far from the reference (issue 17: after a watchdog stop the controller
waited "pose 1.99 m from the reference" for ever, and nothing re-anchored it).  Before the
start, a plan starts at its first pose (a planner's path starts at the robot).  While paused it is
kept until ``start``, which starts it from where the reference stands (the pause does not end
by a plan).  A plan in another frame, with fewer than 2 or more than
:data:`~.path_reference.MAX_PLAN_POSES` poses, a pose that is not finite, a point further than
:data:`~.path_reference.MAX_PLAN_EXTENT_M` from the origin, or longer (with its distance from
the reference) than :data:`~.path_reference.MAX_PLAN_LENGTH_M`, or one no reference can be
built along, is refused with the reason (``Outcome.message``, logged as a warning,
:attr:`~ReferencePublisherCore.last_refusal`) and counted
(:meth:`~ReferencePublisherCore.counters`); the trajectory stays as it was.

Plans built elsewhere
---------------------
Building the reference of a large plan takes up to a second or two, too long for the thread
that publishes the reference.  So a plan goes in steps: :meth:`~ReferencePublisherCore
.admit_plan` (frame and count: before the node even converts its message), then
:meth:`~ReferencePublisherCore.request_plan` or :meth:`~ReferencePublisherCore.follow_plan`
hand out a :class:`PlanRequest`; :func:`build_plan` builds it on any thread (it reads nothing
of the core); :meth:`~ReferencePublisherCore.accept_plan` takes the result back.  Meanwhile
the reference goes on along the old trajectory.  With ``build_inline`` the core does all of it
inside ``follow_plan`` at the time of the plan (exactly the rules above).

- **The join.**  A reference that moves is joined where it will be at the *switch time*, the
  request's time plus a lookahead (:func:`plan_lookahead_ns`: :data:`PLAN_LOOKAHEAD_S` and
  :data:`PLAN_LOOKAHEAD_PER_POSE_S` per pose; 0 inline); the old trajectory is followed up to
  it, the new one from it, so the switch is as continuous as a join at once.  A plan built
  before its switch time waits for it (the tick at or after it switches).  One built after it
  still switches there if no reference of the old trajectory later than the switch time has
  been published; otherwise it is built again with twice the lookahead it needed, at most
  :data:`PLAN_JOIN_ATTEMPTS` times (then refused, ``'late'``).  Where the old reference comes
  to rest before the switch time (its end, a pause at rest), the plan starts from that rest
  whenever it is ready; a reference at rest already (waiting, stopped, finished) is replaced
  as soon as the plan is built.
- **Newer plans.**  A newer plan supersedes one not yet built (its result is dropped, counted
  ``plans_superseded``); a plan built and waiting for its switch time still switches then.
- **Commands meanwhile.**  ``stop`` and ``reset`` drop every plan not yet followed (as ``stop``
  drops one kept while paused); ``pause`` (and ``fault``) keeps one built or being built until
  ``start``; any other change of the reference (a start, another plan taking over) makes a plan
  whose join no longer holds be built again from the reference as it is then (counted
  ``plans_rebuilt``).  ``start`` with a plan kept while paused keeps the reference pausing until
  that plan is built, then starts it (refused: the old trajectory resumes).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import enum
import math
from typing import Any, Mapping, Sequence

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.errors import ConfigError, TrajectoryError
from wheelchair_control.core.geometry import g_from_c
from wheelchair_control.core.path_reference import (check_plan, check_plan_size,
                                                    limits_from_values, load_waypoints,
                                                    PathPose, PathReference, PlanError)
from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.core.trajectory_clock import TrajectoryClock

#: Most poses of ``reference_path``: a longer trajectory's path is sampled coarser.
MAX_REFERENCE_PATH_POSES = 2000
#: A pose of the chair older than this is not where a plan at rest starts [s].
CHAIR_POSE_MAX_AGE_S = 1.0
#: Lookahead of the join of a plan built elsewhere: a fixed part [s] ...
PLAN_LOOKAHEAD_S = 0.5
#: ... and a part per pose [s] (the largest plan is built in about 2.5 s on a small machine).
PLAN_LOOKAHEAD_PER_POSE_S = 1.5e-4
#: Builds of one plan at most, when each was ready after its switch time.
PLAN_JOIN_ATTEMPTS = 4


class State(enum.Enum):
    """Where the reference is."""

    WAITING = 'waiting'
    RUNNING = 'running'
    PAUSED = 'paused'
    STOPPED = 'stopped'
    FINISHED = 'finished'


class LogLevel(enum.Enum):
    """How loud the node logs a line of an :class:`Outcome`."""

    INFO = 'info'
    WARN = 'warn'


@dataclass(frozen=True)
class PlanRequest:
    """
    A plan to build (:func:`build_plan`), and the join it was asked for (module docstring).

    Attributes
    ----------
    seq:
        The plan's number; a newer plan supersedes it.
    generation:
        The core's count of changes of the reference when asked: the join holds while it is
        the same.
    poses:
        The path; ``None``: the node converts its message first (:meth:`~ReferencePublisherCore
        .request_plan`).
    start:
        The reference to join (``None``: start at rest at the first pose).
    switch_ns:
        The time (of ``trajectory_ns``) at which ``start`` holds; ``None``: the reference rests
        already, the plan replaces it whenever it is ready.
    rest:
        ``start`` is where the old reference comes to rest for good; the plan starts from it
        whenever both are ready.
    keep:
        Paused: only check the plan, it is kept until ``start``.
    values:
        The parameter map of the build (a copy).
    requested_ns:
        When it was asked (of ``trajectory_ns``).
    attempt:
        How many builds of this plan came before (each too late for its switch time).

    """

    seq: int
    generation: int
    poses: tuple[PathPose, ...] | None
    start: Reference | None
    switch_ns: int | None
    rest: bool
    keep: bool
    values: Mapping[str, Any]
    requested_ns: int
    attempt: int = 0


@dataclass(frozen=True)
class BuiltPlan:
    """
    What :func:`build_plan` made of a :class:`PlanRequest`.

    ``trajectory`` (``None`` when refused or only checked), ``path`` the samples of its
    ``reference_path``, ``error`` why it was refused (``None``: it was not).
    """

    request: PlanRequest
    poses: tuple[PathPose, ...]
    trajectory: PathReference | None = None
    path: tuple[Reference, ...] = ()
    error: Exception | None = None


@dataclass(frozen=True)
class Outcome:
    """
    What a call of :class:`ReferencePublisherCore` asks of the node.

    Attributes
    ----------
    success, message:
        The answer of a service (``std_srvs/Trigger``).
    logs:
        Lines to log, in order, with their level.
    references (in order):
        References to publish now, stamped with the call's ``clock_ns``.
    rephase:
        The reference (re)started: in real time the reference timer restarts now, so that
        the next references come in phase with the first.
    path_changed:
        The trajectory changed: publish ``reference_path`` again.
    finished:
        Publish this on ``~/finished`` (``None``: no change).
    plan_request:
        A plan to build (:func:`build_plan`) and hand back (:meth:`ReferencePublisherCore
        .accept_plan`); ``None``: none.

    """

    success: bool = True
    message: str = ''
    logs: tuple[tuple[LogLevel, str], ...] = ()
    references: tuple[Reference, ...] = ()
    rephase: bool = False
    path_changed: bool = False
    finished: bool | None = None
    plan_request: PlanRequest | None = field(default=None, repr=False)


def at_rest(ref: Reference) -> Reference:
    """Return ``ref`` with zero velocities (a held reference)."""
    return Reference(ref.t, ref.x, ref.y, ref.theta, 0.0, 0.0, 0.0, 0.0, ref.x_c, ref.y_c)


def path_trajectory(poses: Sequence[PathPose], start: Reference | None,
                    values: Mapping[str, Any]) -> PathReference:
    """
    Return the reference along ``poses`` joined from ``start`` with the limits of ``values``.

    Raises :class:`TrajectoryError` for a path that cannot be followed.
    """
    return PathReference(poses, values['geometry.a_m'], limits_from_values(values),
                         start=start, min_spacing_m=values['path.min_spacing_m'],
                         allow_reverse=values['path.allow_reverse'],
                         tolerance_m=values['path.tolerance_m'])


def initial_trajectory(values: Mapping[str, Any]) -> Trajectory:
    """
    Return the path of ``path.waypoints_file`` if given, else ``trajectory.type``'s.

    Raises :class:`ConfigError` naming the parameter for a waypoints file that cannot be
    followed.
    """
    name = values['path.waypoints_file']
    if not name:
        return make_trajectory(dict(values))
    try:
        return path_trajectory(load_waypoints(name), None, values)
    except TrajectoryError as err:
        raise ConfigError(f"parameter 'path.waypoints_file': {err}") from err


def path_times(duration_s: float, resolution_s: float) -> list[float]:
    """
    Return the times [s] of the samples of ``reference_path`` of a trajectory.

    Every ``resolution_s`` from 0, the end included; coarser for a long trajectory, so that
    there are at most :data:`MAX_REFERENCE_PATH_POSES` of them.
    """
    step = max(resolution_s, duration_s / (MAX_REFERENCE_PATH_POSES - 1))
    count = int(math.floor(duration_s / step)) + 1
    times = [min(i * step, duration_s) for i in range(count)]
    if times[-1] < duration_s:
        if len(times) < MAX_REFERENCE_PATH_POSES:
            times.append(duration_s)
        else:
            times[-1] = duration_s
    return times


def reference_path(trajectory: Trajectory, resolution_s: float) -> tuple[Reference, ...]:
    """Return the samples of ``reference_path`` of ``trajectory`` (:func:`path_times`)."""
    times = path_times(trajectory.duration_s, resolution_s)
    if isinstance(trajectory, PathReference):
        return tuple(trajectory.sample_many(times))
    return tuple(trajectory.sample(t) for t in times)


def plan_lookahead_ns(count: int) -> int:
    """Return the lookahead of the join of a plan of ``count`` poses built elsewhere [ns]."""
    return round((PLAN_LOOKAHEAD_S + count * PLAN_LOOKAHEAD_PER_POSE_S) * 1e9)


def build_plan(request: PlanRequest, poses: Sequence[PathPose] | None = None) -> BuiltPlan:
    """
    Build ``request`` (``poses``: those the node converted, when the request has none).

    Reads nothing but its arguments: safe on any thread.  A plan that cannot be followed comes
    back with its :class:`TrajectoryError` in ``error``; other exceptions are raised.
    """
    got = tuple(poses if poses is not None else request.poses or ())
    try:
        if request.keep:
            check_plan(got)
            return BuiltPlan(request, got)
        trajectory = path_trajectory(got, request.start, request.values)
        path = reference_path(trajectory, request.values['path_resolution_s'])
    except TrajectoryError as err:
        return BuiltPlan(request, got, error=err)
    return BuiltPlan(request, got, trajectory, path)


def _info(message: str) -> tuple[tuple[LogLevel, str], ...]:
    return ((LogLevel.INFO, message),)


def _warn(message: str) -> tuple[tuple[LogLevel, str], ...]:
    return ((LogLevel.WARN, message),)


def same_frame(a: str, b: str) -> bool:
    """Return True when two frame ids name one frame (a leading ``/`` is ROS 1's, ignored)."""
    return a.lstrip('/') == b.lstrip('/')


class ReferencePublisherCore:
    """
    The reference of a core trajectory, its states and its plans (module docstring).

    Parameters
    ----------
    values:
        The resolved ``trajectory_publisher`` parameter map.
    trajectory:
        The trajectory to follow; default :func:`initial_trajectory` of ``values``.
    build_inline:
        Build plans inside the call that takes them; ``False``: hand them out
        (``Outcome.plan_request``) to be built elsewhere (module docstring).

    """

    def __init__(self, values: Mapping[str, Any], trajectory: Trajectory | None = None, *,
                 build_inline: bool = True) -> None:
        self._values = dict(values)
        self.trajectory: Trajectory = (trajectory if trajectory is not None
                                       else initial_trajectory(self._values))
        self.state = State.WAITING
        #: Plans that became the trajectory.
        self.plans = 0
        self._inline = build_inline
        self._clock = TrajectoryClock(self._values['pause.ramp_s'])
        self._pending_plan: list[PathPose] | None = None
        self._held_t = 0.0
        self._counts: Counter[str] = Counter()
        #: Why the last plan was refused (``''``: none was).
        self.last_refusal = ''
        self._generation = 0
        self._plan_seq = 0
        self._staged: BuiltPlan | None = None
        #: The chair's latest pose of C and when it came: (x [m], y [m], theta [rad], ns).
        self._chair: tuple[float, float, float, int] | None = None
        self._resume_armed = False
        self._last_ref_ns: int | None = None
        self._path: tuple[Trajectory, tuple[Reference, ...]] | None = None
        self._open = 0  # requests handed out and not taken back

    def counters(self) -> dict[str, int]:
        """
        Return the plan counters: received, refused (and by reason), followed.

        Keys: ``plans_received``, ``plans_refused``, ``plans_refused.<reason>`` (the
        :class:`~.path_reference.PlanError` reasons, ``'frame'``, ``'unfollowable'``: the path
        passed the checks but no reference could be built along it, ``'late'``: it could not be
        joined in :data:`PLAN_JOIN_ATTEMPTS` builds, ``'error'``: the node failed to take it),
        ``plans_superseded``, ``plans_rebuilt``, ``plans_followed``; ``faults``
        (:meth:`fault`).
        """
        return {'plans_received': 0, 'plans_refused': 0, 'plans_superseded': 0,
                'plans_rebuilt': 0, 'faults': 0, **self._counts, 'plans_followed': self.plans}

    def _refuse(self, reason: str, message: str) -> Outcome:
        """Count a refused plan and return the refusal, logged as a warning."""
        self._counts['plans_refused'] += 1
        self._counts[f'plans_refused.{reason}'] += 1
        self.last_refusal = message
        return Outcome(False, message, logs=_warn(message))

    def _refuse_error(self, err: Exception, prefix: str = 'plan refused') -> Outcome:
        if isinstance(err, PlanError):
            return self._refuse(err.reason, f'{prefix}: {err}')
        if isinstance(err, TrajectoryError):
            return self._refuse('unfollowable', f'{prefix}: {err}')
        return self._refuse('error', f'{prefix}: {type(err).__name__}: {err}')

    @property
    def values(self) -> dict[str, Any]:
        """Return (a copy of) the parameter map in use."""
        return dict(self._values)

    def update_values(self, values: Mapping[str, Any]) -> None:
        """
        Use the new parameter map from now on.

        Limits and ``wait_for_start`` apply to the next plan and tick; the trajectory and
        ``pause.ramp_s`` follow at the next :meth:`reset`.
        """
        self._values = dict(values)

    @property
    def running(self) -> bool:
        """Return whether the reference moves along the trajectory (running or pausing)."""
        return self.state in (State.RUNNING, State.PAUSED)

    @property
    def finished(self) -> bool:
        """Return whether the trajectory has ended."""
        return self.state is State.FINISHED

    @property
    def building(self) -> bool:
        """Return whether a plan was handed out and not taken back yet, or waits to switch."""
        return self._staged is not None or self._open > 0

    def elapsed_s(self, trajectory_ns: int) -> float:
        """Return the trajectory time at ``trajectory_ns`` [s] (the clock must have started)."""
        return self._clock.tau_s(trajectory_ns)

    def reference_path(self) -> tuple[Reference, ...]:
        """Return the samples of ``reference_path`` of the trajectory (:func:`path_times`)."""
        if self._path is None or self._path[0] is not self.trajectory:
            self._path = (self.trajectory,
                          reference_path(self.trajectory, self._values['path_resolution_s']))
        return self._path[1]

    def _changed(self) -> None:
        """Note a change of the reference: a join asked before no longer holds."""
        self._generation += 1

    def _drop_plans(self) -> None:
        """Forget every plan not followed yet (``stop``, ``reset``)."""
        self._plan_seq += 1
        self._pending_plan = None
        self._staged = None
        self._resume_armed = False

    def _keep_plans(self) -> None:
        """Pausing: a plan built and waiting for its switch is kept until ``start``."""
        if self._staged is not None:
            self._pending_plan = list(self._staged.poses)
            self._staged = None

    # -- commands ------------------------------------------------------------------------------

    def start(self, clock_ns: int, trajectory_ns: int) -> Outcome:
        """Start (or resume after :meth:`stop` or :meth:`pause`) at ``trajectory_ns``."""
        if clock_ns <= 0:
            return Outcome(False, 'no clock yet')
        if self.state in (State.RUNNING, State.FINISHED):
            return Outcome(False, f'already {self.state.value}')
        if self.state is State.PAUSED:
            if self._resume_armed:
                return Outcome(False, 'already resuming (on the plan kept while paused)')
            return self._resume(trajectory_ns)
        self._clock.start(trajectory_ns, self._held_t)
        self.state = State.RUNNING
        self._changed()
        self._last_ref_ns = trajectory_ns
        return Outcome(True, f'started at t = {self._held_t:.3f} s',
                       logs=_info(f'trajectory started ({self.trajectory.duration_s:.2f} s)'),
                       references=(self.trajectory.sample(self._held_t),), rephase=True)

    def _resume(self, trajectory_ns: int) -> Outcome:
        """Leave PAUSED: ramp back up, or start a plan received while paused from here."""
        poses, self._pending_plan = self._pending_plan, None
        self._changed()
        if poses is not None:
            self._resume_armed = True
            out = self._submit(self._request(poses, len(poses), trajectory_ns, self._plan_seq))
            if out.plan_request is not None:
                return Outcome(True, 'resuming on the plan kept while paused, once it is built',
                               plan_request=out.plan_request)
            if out.success:
                return Outcome(True, f'resuming on plan {self.plans}', out.logs,
                               path_changed=out.path_changed)
            return Outcome(True, 'resuming (the plan kept while paused was refused)', out.logs)
        self.state = State.RUNNING
        self._clock.resume(trajectory_ns)
        return Outcome(True, f'resuming over {self._clock.ramp_s:g} s')

    def stop(self, trajectory_ns: int) -> Outcome:
        """Hold the reference where it is at ``trajectory_ns``, at rest; drop pending plans."""
        if self.state not in (State.RUNNING, State.PAUSED):
            return Outcome(False, f'not running ({self.state.value})')
        self._held_t = self.elapsed_s(trajectory_ns)
        self._drop_plans()
        self.state = State.STOPPED
        self._changed()
        return Outcome(True, f'stopped at t = {self._held_t:.3f} s')

    def pause(self, trajectory_ns: int) -> Outcome:
        """Slow the reference to a stop along the path from ``trajectory_ns``."""
        if self.state is not State.RUNNING:
            return Outcome(False, f'not running ({self.state.value})')
        self._clock.pause(trajectory_ns)
        self.state = State.PAUSED
        self._keep_plans()
        self._changed()
        return Outcome(True, f'pausing: slowing to a stop along the path over '
                             f'{self._clock.ramp_s:g} s; ~/start resumes')

    def reset(self, values: Mapping[str, Any] | None = None) -> Outcome:
        """
        Go back to the start: the trajectory rebuilt from ``values`` (default: those in use).

        Raises :class:`ConfigError` when the trajectory cannot be built (nothing changes then).
        """
        candidate = dict(values) if values is not None else self._values
        trajectory = initial_trajectory(candidate)
        self._values = candidate
        self.trajectory = trajectory
        self.state = State.WAITING
        self._clock = TrajectoryClock(self._values['pause.ramp_s'])
        self._drop_plans()
        self._held_t = 0.0
        self._last_ref_ns = None
        self._changed()
        return Outcome(True, 'reset to the start', path_changed=True, finished=False)

    # -- failures ------------------------------------------------------------------------------

    def fault(self, reason: str, trajectory_ns: int) -> Outcome:
        """
        React to a failure of the node (an exception in its reference timer): stop gently.

        Running, the reference slows to a stop along the path as on :meth:`pause` (if the
        trajectory itself fails, nothing is published and the controller brakes for a stale
        reference); ``start`` resumes.  In any other state the reference holds already (or
        nothing is published yet): nothing changes.  Counted as ``faults``.
        """
        self._counts['faults'] += 1
        if self.state is not State.RUNNING:
            return Outcome(True, f'failure while {self.state.value}: {reason}')
        self.pause(trajectory_ns)
        message = f'pausing after a failure: {reason}; ~/start resumes'
        return Outcome(True, message, logs=_warn(message))

    # -- plans -----------------------------------------------------------------------------

    def on_plan(self, poses: Sequence[PathPose], trajectory_ns: int,
                frame_id: str = '') -> Outcome:
        """
        Take a plan in ``frame_id`` received at ``trajectory_ns`` (module docstring).

        :meth:`admit_plan`, then :meth:`follow_plan`.
        """
        refused = self.admit_plan(len(poses), frame_id)
        if refused is not None:
            return refused
        return self.follow_plan(poses, trajectory_ns)

    def admit_plan(self, count: int, frame_id: str = '',
                   untransformed: str = 'plans are not transformed') -> Outcome | None:
        """
        Count a plan of ``count`` poses in ``frame_id`` received; return its refusal or ``None``.

        The checks that need neither the poses nor the state: the frame and the number of
        poses (so that a node can refuse a plan before it converts its message).  A node that
        transformed the plan into ``frame_id`` passes ``''``; ``untransformed`` says why a plan
        in another frame was not (no TF here, or the lookup's error).
        """
        self._counts['plans_received'] += 1
        frame = self._values['frame_id']
        if frame_id and not same_frame(frame_id, frame):
            return self._refuse('frame', f'plan in frame {frame_id!r} refused: the reference '
                                         f'is in {frame!r} and {untransformed}; plan '
                                         f'in {frame!r}, or set frame_id to {frame_id!r} and '
                                         'give the controller a pose in that frame')
        try:
            check_plan_size(count)
        except PlanError as err:
            return self._refuse_error(err)
        return None

    def follow_plan(self, poses: Sequence[PathPose], trajectory_ns: int) -> Outcome:
        """
        Follow a plan that :meth:`admit_plan` admitted, received at ``trajectory_ns``.

        Inline: at once.  Otherwise the outcome's ``plan_request`` is to be built
        (:func:`build_plan`) and handed back (:meth:`accept_plan`).
        """
        self._plan_seq += 1
        return self._submit(self._request(poses, len(poses), trajectory_ns, self._plan_seq))

    def request_plan(self, count: int, trajectory_ns: int) -> Outcome:
        """
        Hand out the request of an admitted plan of ``count`` poses not converted yet.

        The node converts its message where it builds it: :func:`build_plan` with the poses.
        Not with ``build_inline`` (there is nothing to build it with).
        """
        if self._inline:
            raise RuntimeError('request_plan: plans are built inline (follow_plan)')
        self._plan_seq += 1
        return self._submit(self._request(None, count, trajectory_ns, self._plan_seq))

    def refuse_plan(self, err: Exception, received: bool = False) -> Outcome:
        """
        Count a plan the node could not take as refused, with the reason ``err``.

        A :class:`TrajectoryError` (poses out of bounds) counts by its reason; any other
        exception (the node's plan callback failed) as ``'error'``.  ``received``: count it
        as received too (the node could not read enough of it for :meth:`admit_plan`).
        """
        if received:
            self._counts['plans_received'] += 1
        return self._refuse_error(err)

    def drop_plan(self, request: PlanRequest) -> None:
        """Note that ``request`` will not come back: a newer one replaced it before its build."""
        if not self._inline:
            self._open = max(0, self._open - 1)
        self._counts['plans_superseded'] += 1

    def note_chair_pose(self, x_c: float, y_c: float, theta: float, trajectory_ns: int) -> None:
        """
        Take the chair's pose of C (the localisation's ``pose``) at ``trajectory_ns``.

        A plan after the reference stopped or ended starts there if the chair is off the
        reference, while the pose is younger than :data:`CHAIR_POSE_MAX_AGE_S` (module
        docstring, Plans); a pose not finite is ignored.
        """
        if all(math.isfinite(value) for value in (x_c, y_c, theta)):
            self._chair = (x_c, y_c, theta, trajectory_ns)

    def _chair_at_rest(self, t_s: float, trajectory_ns: int) -> Reference | None:
        """Return a reference at rest at the chair's fresh pose (``None``: no fresh pose)."""
        chair = self._chair
        if chair is None or not (0 <= trajectory_ns - chair[3]
                                 <= CHAIR_POSE_MAX_AGE_S * 1e9):
            return None
        x_c, y_c, theta, _ = chair
        x_g, y_g = g_from_c(x_c, y_c, theta, self._values['geometry.a_m'])
        return Reference(t_s, x_g, y_g, theta, 0.0, 0.0, 0.0, 0.0, x_c, y_c)

    def _at_rest_for_good(self, trajectory_ns: int) -> bool:
        """Return whether the reference rests and stays so while nothing is asked."""
        if self.state in (State.WAITING, State.STOPPED, State.FINISHED):
            return True
        return (self._clock.at_rest(trajectory_ns)
                or self._clock.tau_s(trajectory_ns) >= self.trajectory.duration_s)

    def _reference_at(self, trajectory_ns: int) -> Reference:
        """Return the reference that the old trajectory gives at ``trajectory_ns``."""
        if self.state is State.STOPPED:
            return at_rest(self.trajectory.sample(self._held_t))
        if self.state is State.FINISHED:
            return self.trajectory.sample(self.trajectory.duration_s)
        return self._clock.scale(self.trajectory.sample(self._clock.tau_s(trajectory_ns)),
                                 trajectory_ns)

    def _request(self, poses: Sequence[PathPose] | None, count: int, trajectory_ns: int,
                 seq: int, attempt: int = 0, lookahead_ns: int | None = None) -> PlanRequest:
        """Return the request of a plan at ``trajectory_ns``: its join (module docstring)."""
        keep = self.state is State.PAUSED and not self._resume_armed
        start: Reference | None = None
        switch_ns: int | None = None
        rest = True
        if keep or self.state is State.WAITING:
            pass
        elif self._at_rest_for_good(trajectory_ns):
            # from where the chair is if a stop, a watchdog or a push left it off the
            # reference (the controller would not resume there), else from the reference
            start = self._reference_at(trajectory_ns)
            chair = self._chair_at_rest(start.t, trajectory_ns)
            if chair is not None and math.hypot(chair.x_c - start.x_c, chair.y_c - start.y_c
                                                ) > self._values['path.tolerance_m']:
                start = chair
        else:
            if lookahead_ns is None:
                lookahead_ns = 0 if self._inline else plan_lookahead_ns(count)
            switch_ns = trajectory_ns + lookahead_ns
            rest = self._at_rest_for_good(switch_ns)
            start = self._reference_at(switch_ns)
        if not self._inline:
            self._open += 1
        return PlanRequest(seq, self._generation, None if poses is None else tuple(poses),
                           start, switch_ns, rest, keep, dict(self._values), trajectory_ns,
                           attempt)

    def _submit(self, request: PlanRequest) -> Outcome:
        """Build ``request`` now (inline), or hand it out."""
        if not self._inline:
            return Outcome(True, f'plan {request.seq}: building', plan_request=request)
        return self.accept_plan(build_plan(request), request.requested_ns)

    def accept_plan(self, built: BuiltPlan, trajectory_ns: int) -> Outcome:
        """
        Take a plan built elsewhere back at ``trajectory_ns``: follow, keep, wait or rebuild.

        Module docstring (Plans built elsewhere).  The outcome's ``plan_request``, when set, is
        the same plan to build again.
        """
        request = built.request
        if not self._inline:
            self._open = max(0, self._open - 1)
        if request.seq != self._plan_seq:
            self._counts['plans_superseded'] += 1
            return Outcome(False, f'plan {request.seq} superseded by a newer one (or dropped '
                                  'by a stop or reset)')
        if built.error is not None:
            refused = self._refuse_error(built.error)
            if self._resume_armed:
                # the plan kept while paused cannot be followed: the old trajectory resumes
                self._resume_armed = False
                self.state = State.RUNNING
                self._clock.resume(trajectory_ns)
                self._changed()
            return refused
        if self.state is State.PAUSED and not self._resume_armed:
            self._pending_plan = list(built.poses)
            message = f'plan with {len(built.poses)} poses kept until ~/start (paused)'
            return Outcome(True, message, logs=_info(message))
        if request.generation != self._generation or built.trajectory is None:
            self._counts['plans_rebuilt'] += 1
            return self._submit(self._request(built.poses, len(built.poses), trajectory_ns,
                                              request.seq, request.attempt))
        switch_ns = request.switch_ns
        if switch_ns is None or (request.rest and self._at_rest_for_good(trajectory_ns)):
            return self._adopt(built, trajectory_ns)
        if request.rest or trajectory_ns < switch_ns:
            self._staged = built
            return Outcome(True, f'plan {request.seq} built: it takes over in '
                                 f'{(switch_ns - trajectory_ns) / 1e9:.3f} s')
        if self._last_ref_ns is None or self._last_ref_ns <= switch_ns:
            return self._adopt(built, switch_ns)
        late_s = (trajectory_ns - request.requested_ns) / 1e9
        if request.attempt + 1 >= PLAN_JOIN_ATTEMPTS:
            return self._refuse('late', f'plan refused: built {late_s:.3f} s after it was '
                                        f'asked for, after its switch time, '
                                        f'{PLAN_JOIN_ATTEMPTS} times')
        self._counts['plans_rebuilt'] += 1
        lookahead = max(2 * (trajectory_ns - request.requested_ns),
                        2 * (switch_ns - request.requested_ns))
        return self._submit(self._request(built.poses, len(built.poses), trajectory_ns,
                                          request.seq, request.attempt + 1, lookahead))

    def _adopt(self, built: BuiltPlan, start_ns: int) -> Outcome:
        """Make ``built`` the trajectory, its time running from ``start_ns`` if it moves."""
        assert built.trajectory is not None
        self.trajectory = built.trajectory
        self._path = (built.trajectory, built.path) if built.path else None
        self.plans += 1
        self._held_t = 0.0
        self._staged = None
        self._changed()
        finished = None
        if self.state is State.RUNNING or self._resume_armed:
            self.state = State.RUNNING
            self._resume_armed = False
            self._clock.start(start_ns, 0.0)
        elif self.state is State.FINISHED:
            self.state = State.RUNNING
            self._clock.start(start_ns, 0.0)
            finished = False
        message = (f'plan {self.plans}: {len(built.poses)} poses, '
                   f'{built.trajectory.duration_s:.2f} s ({self.state.value})')
        return Outcome(True, message, logs=_info(message), path_changed=True,
                       finished=finished)

    # -- the reference -------------------------------------------------------------------------

    def tick(self, clock_ns: int, trajectory_ns: int) -> Outcome:
        """
        Return the references to publish at a tick of the reference timer.

        With a valid clock and not ``wait_for_start``, a waiting reference starts here (its
        first reference, then the tick's).  A plan built and waiting for its switch time
        takes over when it has come.  Running, the reference at the trajectory time of
        ``trajectory_ns``; at the end the state becomes ``FINISHED``.  Stopped and finished
        the held reference at rest; waiting nothing.
        """
        if clock_ns <= 0:
            return Outcome()  # use_sim_time and no /clock yet
        started = Outcome()
        if self.state is State.WAITING and not self._values['wait_for_start']:
            started = self.start(clock_ns, trajectory_ns)
        logs = started.logs
        path_changed = False
        finished = None
        staged = self._staged
        if staged is not None:
            switch_ns = staged.request.switch_ns
            assert switch_ns is not None
            if (self._at_rest_for_good(trajectory_ns) if staged.request.rest
                    else trajectory_ns >= switch_ns):
                adopted = self._adopt(staged, trajectory_ns if staged.request.rest
                                      else switch_ns)
                logs += adopted.logs
                path_changed, finished = True, adopted.finished
        if self.state in (State.RUNNING, State.PAUSED):
            t = self.elapsed_s(trajectory_ns)
            ref = self._clock.scale(self.trajectory.sample(t), trajectory_ns)
            if t >= self.trajectory.duration_s and not self._resume_armed:
                self.state = State.FINISHED
                finished = True
                logs += _info(f'trajectory finished at t = {t:.3f} s')
        elif self.state is State.FINISHED:
            ref = self.trajectory.sample(self.trajectory.duration_s)
        elif self.state is State.STOPPED:
            ref = at_rest(self.trajectory.sample(self._held_t))
        else:
            return started  # waiting for ~/start
        self._last_ref_ns = trajectory_ns
        return Outcome(True, '', logs, started.references + (ref,), started.rephase,
                       path_changed, finished)


__all__ = ['BuiltPlan', 'LogLevel', 'MAX_REFERENCE_PATH_POSES', 'Outcome', 'PLAN_JOIN_ATTEMPTS',
           'PLAN_LOOKAHEAD_PER_POSE_S', 'PLAN_LOOKAHEAD_S', 'PlanRequest',
           'ReferencePublisherCore', 'State', 'at_rest', 'build_plan', 'initial_trajectory',
           'path_times', 'plan_lookahead_ns', 'path_trajectory', 'reference_path', 'same_frame']

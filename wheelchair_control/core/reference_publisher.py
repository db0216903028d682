"""
The trajectory publisher's rules as a plain class: :class:`ReferencePublisherCore` (no ROS).

The ``trajectory_publisher`` node converts messages and calls this class; a deterministic
simulation steps the same class with the times it chooses.  Every time is passed in as integer
nanoseconds, every quantity is SI.

Public API
----------
``ReferencePublisherCore(values, trajectory=None)``
    ``values``: the resolved ``trajectory_publisher`` parameter map
    (``TRAJECTORY_PUBLISHER.resolve(...)``); ``trajectory``: the one to follow, default
    :func:`initial_trajectory` of ``values``.
``start(clock_ns, trajectory_ns)``, ``stop(trajectory_ns)``, ``pause(trajectory_ns)``,
``reset(values=None)``, ``on_plan(poses, trajectory_ns, frame_id='')``,
``tick(clock_ns, trajectory_ns)``
    Each returns an :class:`Outcome`: success and message (a service's response), the lines
    to log, the references to publish now, whether ``reference_path`` and ``~/finished``
    change.
``update_values(values)``, ``state``, ``running``, ``finished``, ``trajectory``, ``plans``,
``elapsed_s(trajectory_ns)``.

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
again.  ``reset``: back to ``WAITING`` at the start, the trajectory rebuilt from the current
parameters.  A start publishes its first reference at once (``Outcome.references``) and asks
the node to restart its reference timer in phase with it (``Outcome.rephase``).

Plans
-----
A path of C (:class:`~.path_reference.PathPose` s) in ``frame_id`` (an empty frame is taken as
``frame_id``; another frame is refused) becomes the trajectory
(:class:`~.path_reference.PathReference`, limits ``path.*``): while running, joined from the
current reference (position, heading, v and omega continuous), at once; while waiting or
stopped it replaces the trajectory there; after the end it starts from where the reference
stands.  While paused it is kept until ``start``, which starts it from where the reference
stands (the pause does not end by a plan).  A plan in another frame, with fewer than 2 or more
than :data:`~.path_reference.MAX_PLAN_POSES` poses, a pose that is not finite, a point further
than :data:`~.path_reference.MAX_PLAN_EXTENT_M` from the origin, or longer (with its distance
from the reference) than :data:`~.path_reference.MAX_PLAN_LENGTH_M`, or one no reference can be
built along, is refused with the reason (``Outcome.message``, logged as a warning,
:attr:`~ReferencePublisherCore.last_refusal`) and counted
(:meth:`~ReferencePublisherCore.counters`); the trajectory stays as it was.  A node checks the
frame and the count (:meth:`~ReferencePublisherCore.admit_plan`) before it converts a
message, then hands the poses to :meth:`~ReferencePublisherCore.follow_plan`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import enum
from typing import Any, Mapping, Sequence

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.errors import ConfigError, TrajectoryError
from wheelchair_control.core.path_reference import (check_plan, check_plan_size,
                                                    limits_from_values,
                                                    load_waypoints, PathPose, PathReference,
                                                    PlanError)
from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.core.trajectory_clock import TrajectoryClock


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

    """

    success: bool = True
    message: str = ''
    logs: tuple[tuple[LogLevel, str], ...] = ()
    references: tuple[Reference, ...] = ()
    rephase: bool = False
    path_changed: bool = False
    finished: bool | None = None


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
                         allow_reverse=values['path.allow_reverse'])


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


def _info(message: str) -> tuple[tuple[LogLevel, str], ...]:
    return ((LogLevel.INFO, message),)


def _warn(message: str) -> tuple[tuple[LogLevel, str], ...]:
    return ((LogLevel.WARN, message),)


class ReferencePublisherCore:
    """
    The reference of a core trajectory, its states and its plans (module docstring).

    Parameters
    ----------
    values:
        The resolved ``trajectory_publisher`` parameter map.
    trajectory:
        The trajectory to follow; default :func:`initial_trajectory` of ``values``.

    """

    def __init__(self, values: Mapping[str, Any], trajectory: Trajectory | None = None) -> None:
        self._values = dict(values)
        self.trajectory: Trajectory = (trajectory if trajectory is not None
                                       else initial_trajectory(self._values))
        self.state = State.WAITING
        #: Plans that became the trajectory.
        self.plans = 0
        self._clock = TrajectoryClock(self._values['pause.ramp_s'])
        self._pending_plan: list[PathPose] | None = None
        self._held_t = 0.0
        self._counts: Counter[str] = Counter()
        #: Why the last plan was refused (``''``: none was).
        self.last_refusal = ''

    def counters(self) -> dict[str, int]:
        """
        Return the plan counters: received, refused (and by reason), followed.

        Keys: ``plans_received``, ``plans_refused``, ``plans_refused.<reason>`` (the
        :class:`~.path_reference.PlanError` reasons, ``'frame'``, ``'unfollowable'``: the path
        passed the checks but no reference could be built along it, ``'error'``: the node
        failed to take it), ``plans_followed``; ``faults`` (:meth:`fault`).
        """
        return {'plans_received': 0, 'plans_refused': 0, 'faults': 0, **self._counts,
                'plans_followed': self.plans}

    def _refuse(self, reason: str, message: str) -> Outcome:
        """Count a refused plan and return the refusal, logged as a warning."""
        self._counts['plans_refused'] += 1
        self._counts[f'plans_refused.{reason}'] += 1
        self.last_refusal = message
        return Outcome(False, message, logs=_warn(message))

    def _refuse_error(self, err: TrajectoryError, prefix: str = 'plan refused') -> Outcome:
        reason = err.reason if isinstance(err, PlanError) else 'unfollowable'
        return self._refuse(reason, f'{prefix}: {err}')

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

    def elapsed_s(self, trajectory_ns: int) -> float:
        """Return the trajectory time at ``trajectory_ns`` [s] (the clock must have started)."""
        return self._clock.tau_s(trajectory_ns)

    # -- commands ------------------------------------------------------------------------------

    def start(self, clock_ns: int, trajectory_ns: int) -> Outcome:
        """Start (or resume after :meth:`stop` or :meth:`pause`) at ``trajectory_ns``."""
        if clock_ns <= 0:
            return Outcome(False, 'no clock yet')
        if self.state in (State.RUNNING, State.FINISHED):
            return Outcome(False, f'already {self.state.value}')
        if self.state is State.PAUSED:
            return self._resume(trajectory_ns)
        self._clock.start(trajectory_ns, self._held_t)
        self.state = State.RUNNING
        return Outcome(True, f'started at t = {self._held_t:.3f} s',
                       logs=_info(f'trajectory started ({self.trajectory.duration_s:.2f} s)'),
                       references=(self.trajectory.sample(self._held_t),), rephase=True)

    def _resume(self, trajectory_ns: int) -> Outcome:
        """Leave PAUSED: ramp back up, or start a plan received while paused from here."""
        self.state = State.RUNNING
        poses, self._pending_plan = self._pending_plan, None
        if poses is not None:
            tau = self._clock.tau_s(trajectory_ns)
            here = self._clock.scale(self.trajectory.sample(tau), trajectory_ns)
            try:
                self.trajectory = path_trajectory(poses, here, self._values)
            except TrajectoryError as err:
                self._clock.resume(trajectory_ns)
                refused = self._refuse_error(err, 'plan kept while paused refused')
                return Outcome(True, 'resuming (the plan kept while paused was refused)',
                               logs=refused.logs)
            self.plans += 1
            self._clock.start(trajectory_ns, 0.0)
            return Outcome(True, f'resuming on plan {self.plans}', path_changed=True)
        self._clock.resume(trajectory_ns)
        return Outcome(True, f'resuming over {self._clock.ramp_s:g} s')

    def stop(self, trajectory_ns: int) -> Outcome:
        """Hold the reference where it is at ``trajectory_ns``, at rest."""
        if self.state not in (State.RUNNING, State.PAUSED):
            return Outcome(False, f'not running ({self.state.value})')
        self._held_t = self.elapsed_s(trajectory_ns)
        self._pending_plan = None
        self.state = State.STOPPED
        return Outcome(True, f'stopped at t = {self._held_t:.3f} s')

    def pause(self, trajectory_ns: int) -> Outcome:
        """Slow the reference to a stop along the path from ``trajectory_ns``."""
        if self.state is not State.RUNNING:
            return Outcome(False, f'not running ({self.state.value})')
        self._clock.pause(trajectory_ns)
        self.state = State.PAUSED
        return Outcome(True, f'pausing: slowing to a stop along the path over '
                             f'{self._clock.ramp_s:g} s; ~/start resumes')

    def reset(self, values: Mapping[str, Any] | None = None) -> Outcome:
        """
        Go back to the start: the trajectory rebuilt from ``values`` (default: those in use).

        Raises :class:`ConfigError` when the trajectory cannot be built (nothing changes then).
        """
        if values is not None:
            self._values = dict(values)
        self.trajectory = initial_trajectory(self._values)
        self.state = State.WAITING
        self._clock = TrajectoryClock(self._values['pause.ramp_s'])
        self._pending_plan = None
        self._held_t = 0.0
        return Outcome(True, 'reset to the start', path_changed=True, finished=False)

    # -- plans -----------------------------------------------------------------------------

    def on_plan(self, poses: Sequence[PathPose], trajectory_ns: int,
                frame_id: str = '') -> Outcome:
        """
        Take a plan in ``frame_id`` received at ``trajectory_ns`` (module docstring).

        A plan out of the bounds of :mod:`.path_reference` (not finite, too many poses, too
        far, too long) or that cannot be followed is refused with the reason, counted
        (:meth:`counters`), and the trajectory stays as it was.
        """
        refused = self.admit_plan(len(poses), frame_id)
        if refused is not None:
            return refused
        return self.follow_plan(poses, trajectory_ns)

    def follow_plan(self, poses: Sequence[PathPose], trajectory_ns: int) -> Outcome:
        """Follow a plan that :meth:`admit_plan` admitted, received at ``trajectory_ns``."""
        if self.state is State.PAUSED:
            # the occupant or an operator paused: a plan does not start the chair again
            try:
                check_plan(poses)
            except PlanError as err:
                return self._refuse_error(err)
            self._pending_plan = list(poses)
            message = f'plan with {len(poses)} poses kept until ~/start (paused)'
            return Outcome(True, message, logs=_info(message))
        start: Reference | None = None
        if self.state is State.RUNNING:
            start = self._clock.scale(self.trajectory.sample(self.elapsed_s(trajectory_ns)),
                                      trajectory_ns)
        elif self.state is State.STOPPED:
            start = at_rest(self.trajectory.sample(self._held_t))
        elif self.state is State.FINISHED:
            start = self.trajectory.sample(self.trajectory.duration_s)
        try:
            trajectory = path_trajectory(poses, start, self._values)
        except TrajectoryError as err:
            return self._refuse_error(err)
        self.trajectory = trajectory
        self.plans += 1
        self._held_t = 0.0
        finished = None
        if self.state is State.RUNNING:
            self._clock.start(trajectory_ns, 0.0)
        elif self.state is State.FINISHED:
            self.state = State.RUNNING
            self._clock.start(trajectory_ns, 0.0)
            finished = False
        message = (f'plan {self.plans}: {len(poses)} poses, '
                   f'{trajectory.duration_s:.2f} s ({self.state.value})')
        return Outcome(True, message, logs=_info(message), path_changed=True,
                       finished=finished)

    def admit_plan(self, count: int, frame_id: str = '') -> Outcome | None:
        """
        Count a plan of ``count`` poses in ``frame_id`` received; return its refusal or ``None``.

        The checks that need neither the poses nor the state: the frame and the number of
        poses (so that a node can refuse a plan before it converts its message).
        """
        self._counts['plans_received'] += 1
        frame = self._values['frame_id']
        if frame_id and frame_id.lstrip('/') != frame.lstrip('/'):
            return self._refuse('frame', f'plan in frame {frame_id!r} refused: the reference '
                                         f'is in {frame!r} (no transform here)')
        try:
            check_plan_size(count)
        except PlanError as err:
            return self._refuse_error(err)
        return None

    def refuse_plan(self, err: Exception) -> Outcome:
        """
        Count a plan the node could not take as refused, with the reason ``err``.

        A :class:`TrajectoryError` (poses out of bounds) counts by its reason; any other
        exception (the node's plan callback failed) as ``'error'``.
        """
        if isinstance(err, TrajectoryError):
            return self._refuse_error(err)
        return self._refuse('error', f'plan refused: {type(err).__name__}: {err}')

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
        self._clock.pause(trajectory_ns)
        self.state = State.PAUSED
        message = f'pausing after a failure: {reason}; ~/start resumes'
        return Outcome(True, message, logs=_warn(message))

    # -- the reference -------------------------------------------------------------------------

    def tick(self, clock_ns: int, trajectory_ns: int) -> Outcome:
        """
        Return the references to publish at a tick of the reference timer.

        With a valid clock and not ``wait_for_start``, a waiting reference starts here (its
        first reference, then the tick's).  Running, the reference at the trajectory time of
        ``trajectory_ns``; at the end the state becomes ``FINISHED``.  Stopped and finished
        the held reference at rest; waiting nothing.
        """
        if clock_ns <= 0:
            return Outcome()  # use_sim_time and no /clock yet
        started = Outcome()
        if self.state is State.WAITING and not self._values['wait_for_start']:
            started = self.start(clock_ns, trajectory_ns)
        logs = started.logs
        finished = None
        if self.state in (State.RUNNING, State.PAUSED):
            t = self.elapsed_s(trajectory_ns)
            ref = self._clock.scale(self.trajectory.sample(t), trajectory_ns)
            if t >= self.trajectory.duration_s:
                self.state = State.FINISHED
                finished = True
                logs += _info(f'trajectory finished at t = {t:.3f} s')
        elif self.state is State.FINISHED:
            ref = self.trajectory.sample(self.trajectory.duration_s)
        elif self.state is State.STOPPED:
            ref = at_rest(self.trajectory.sample(self._held_t))
        else:
            return started  # waiting for ~/start
        return Outcome(True, '', logs, started.references + (ref,), started.rephase,
                       finished=finished)


__all__ = ['LogLevel', 'Outcome', 'ReferencePublisherCore', 'State', 'at_rest',
           'initial_trajectory', 'path_trajectory']

"""
The trajectory publisher's core for the chain, until ``core.reference_publisher`` is on main.

A stand-in with the same calls as the PLAN helper's ``ReferencePublisherCore`` (``start``,
``stop``, ``pause``, ``tick`` on integer-nanosecond clocks, each returning an outcome with
``success``, ``message`` and ``references``), built from the same pieces as the node
``trajectory_publisher``: :func:`~wheelchair_control.core.config.make_trajectory`,
:class:`~wheelchair_control.core.trajectory_clock.TrajectoryClock`, and
:class:`~wheelchair_control.core.path_reference.PathReference` for plans.  Its rules are the
node's (``nodes/trajectory_publisher.py``): nothing before ``~/start``; the trajectory sampled
at the trajectory time while running or pausing; the end held at rest; ``~/stop`` holds the
reference where it is, at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
from typing import Any, Mapping

from wheelchair_control.core.trajectories import Reference, Trajectory
from wheelchair_control.core.trajectory_clock import TrajectoryClock


class State(enum.Enum):
    """Where the reference is."""

    WAITING = 'waiting'
    RUNNING = 'running'
    PAUSED = 'paused'
    STOPPED = 'stopped'
    FINISHED = 'finished'


@dataclass(frozen=True)
class Outcome:
    """A call's answer and the references to publish now (stamped with ``clock_ns``)."""

    success: bool = True
    message: str = ''
    references: tuple[Reference, ...] = ()


def at_rest(ref: Reference) -> Reference:
    """Return ``ref`` with zero velocities (a held reference)."""
    return Reference(ref.t, ref.x, ref.y, ref.theta, 0.0, 0.0, 0.0, 0.0, ref.x_c, ref.y_c)


class ReferencePublisherCore:
    """
    The trajectory publisher's rules (module docstring).

    Parameters
    ----------
    values:
        Resolved ``trajectory_publisher`` parameters.
    trajectory:
        The trajectory to follow.

    """

    def __init__(self, values: Mapping[str, Any], trajectory: Trajectory) -> None:
        self._values = dict(values)
        self.trajectory = trajectory
        self.state = State.WAITING
        self._clock = TrajectoryClock(self._values['pause.ramp_s'])
        self._held_t = 0.0

    def elapsed_s(self, trajectory_ns: int) -> float:
        """Return the trajectory time [s]."""
        return self._clock.tau_s(trajectory_ns)

    def start(self, clock_ns: int, trajectory_ns: int) -> Outcome:
        """``~/start``: from waiting or stopped, or resume from a pause."""
        if clock_ns <= 0:
            return Outcome(False, 'no clock yet')
        if self.state in (State.RUNNING, State.FINISHED):
            return Outcome(False, f'already {self.state.value}')
        if self.state is State.PAUSED:
            self.state = State.RUNNING
            self._clock.resume(trajectory_ns)
            return Outcome(True, 'resuming')
        self._clock.start(trajectory_ns, self._held_t)
        self.state = State.RUNNING
        return Outcome(True, f'started at t = {self._held_t:.3f} s',
                       (self.trajectory.sample(self._held_t),))

    def stop(self, trajectory_ns: int) -> Outcome:
        """``~/stop``: hold where the reference is, at rest."""
        if self.state not in (State.RUNNING, State.PAUSED):
            return Outcome(False, f'not running ({self.state.value})')
        self._held_t = self.elapsed_s(trajectory_ns)
        self.state = State.STOPPED
        return Outcome(True, f'stopped at t = {self._held_t:.3f} s')

    def pause(self, trajectory_ns: int) -> Outcome:
        """``~/pause``: slow to a stop along the path."""
        if self.state is not State.RUNNING:
            return Outcome(False, f'not running ({self.state.value})')
        self._clock.pause(trajectory_ns)
        self.state = State.PAUSED
        return Outcome(True, 'pausing')

    def tick(self, clock_ns: int, trajectory_ns: int) -> Outcome:
        """Return the reference to publish at a tick of the reference timer."""
        if clock_ns <= 0:
            return Outcome()
        if self.state in (State.RUNNING, State.PAUSED):
            t = self.elapsed_s(trajectory_ns)
            ref = self._clock.scale(self.trajectory.sample(t), trajectory_ns)
            if t >= self.trajectory.duration_s:
                self.state = State.FINISHED
        elif self.state is State.FINISHED:
            ref = self.trajectory.sample(self.trajectory.duration_s)
        elif self.state is State.STOPPED:
            ref = at_rest(self.trajectory.sample(self._held_t))
        else:
            return Outcome()
        return Outcome(True, '', (ref,))


__all__ = ['Outcome', 'ReferencePublisherCore', 'State', 'at_rest']

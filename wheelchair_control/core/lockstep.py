"""
The start-up and the end of a lockstep simulation, without ROS (``sim_platform`` uses them).

A lockstep platform holds ``/clock`` at its first state until the first command arrives; a
start that never gets one must not stall silently.  :class:`StartupWatch` says, after
``warn_after_s`` of wall time without a first command and then every ``repeat_s``, what is
missing: the subscribers of the state, the publisher of the commands, or (all matched) the
command itself, which then means that the controller has no reference (a trajectory publisher
waiting for ``~/start``) or is not enabled.

:class:`FinishWatch` ends a run: once the trajectory reports that it finished, the platform
keeps stepping until the chair stands still (or ``settle_s`` of simulated time), then stops
advancing ``/clock``, so the nodes go quiet instead of racing the clock ahead; a trajectory
that starts again (a new plan) resumes it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

#: Wall time without a first command before the first warning [s].
STARTUP_WARN_AFTER_S = 5.0
#: Wall time between two warnings while it lasts [s].
STARTUP_WARN_REPEAT_S = 10.0
#: Simulated time a finished run keeps stepping at most for the chair to stop [s].
FINISH_SETTLE_S = 3.0
#: Speeds below these count as standing still [m/s], [rad/s].
STANDSTILL_MPS = 0.005
STANDSTILL_RADPS = 0.01


@dataclass(frozen=True, slots=True)
class Peers:
    """What the platform sees of the graph: subscribers of its state, command publishers."""

    state_subscribers: int
    odom_subscribers: int
    command_publishers: int


class StartupWatch:
    """
    Warns when a lockstep start waits too long for its first command (module docstring).

    Times are wall-clock seconds from any monotonic origin, given by the caller.
    """

    def __init__(self, start_s: float, warn_after_s: float = STARTUP_WARN_AFTER_S,
                 repeat_s: float = STARTUP_WARN_REPEAT_S) -> None:
        self.start_s = start_s
        self.warn_after_s = warn_after_s
        self.repeat_s = repeat_s
        self._next_s = start_s + warn_after_s
        self.warnings = 0

    def check(self, now_s: float, started: bool, peers: Peers, needed: int,
              sim_time_s: float, command_topic: str) -> str | None:
        """Return a warning to log now, or ``None`` (started, too early, or said recently)."""
        if started or now_s < self._next_s:
            return None
        self._next_s = now_s + self.repeat_s
        self.warnings += 1
        waited = now_s - self.start_s
        missing = []
        if peers.state_subscribers < needed:
            missing.append(f'ground_truth has {peers.state_subscribers} subscriber(s) of '
                           f'{needed}')
        if peers.odom_subscribers < needed:
            missing.append(f'odom has {peers.odom_subscribers} subscriber(s) of {needed}')
        if peers.command_publishers < 1:
            missing.append(f'nobody publishes {command_topic}')
        if not missing:
            missing.append(f'no command stamped t = {sim_time_s:.3f} s on {command_topic} '
                           '(is the reference published? a trajectory publisher waiting '
                           'for ~/start, a controller disabled?)')
        return (f'lockstep start stalled for {waited:.1f} s at t = {sim_time_s:.3f} s, '
                f'/clock held: ' + '; '.join(missing))


class FinishWatch:
    """Decides when a lockstep run whose trajectory finished stops the clock (docstring)."""

    def __init__(self, settle_s: float = FINISH_SETTLE_S) -> None:
        self.settle_s = settle_s
        self.trajectory_finished = False
        self._finished_at_s: float | None = None
        self.stopped = False

    def on_finished(self, finished: bool, sim_time_s: float) -> bool:
        """Take the trajectory's ``finished`` flag; return True when a stopped run must resume."""
        self.trajectory_finished = finished
        if finished:
            if self._finished_at_s is None:
                self._finished_at_s = sim_time_s
            return False
        self._finished_at_s = None
        resume = self.stopped
        self.stopped = False
        return resume

    def should_stop(self, sim_time_s: float, v_mps: float, omega_radps: float) -> bool:
        """Return True once the run must stop advancing (finished and still, or settled)."""
        if self.stopped or self._finished_at_s is None:
            return self.stopped
        still = abs(v_mps) < STANDSTILL_MPS and abs(omega_radps) < STANDSTILL_RADPS
        if still or sim_time_s - self._finished_at_s >= self.settle_s - 1e-9 or \
                not math.isfinite(v_mps):
            self.stopped = True
        return self.stopped


__all__ = ['FINISH_SETTLE_S', 'FinishWatch', 'Peers', 'STARTUP_WARN_AFTER_S', 'StartupWatch']

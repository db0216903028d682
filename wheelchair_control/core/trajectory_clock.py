"""
Trajectory time that can slow to a stop along the path and pick up again (``~/pause``).

The trajectory publisher samples its trajectory at a trajectory time ``tau`` that runs at a
rate ``s`` in [0, 1] of the node clock.  Running, ``s = 1`` and ``tau`` is the time since the
start, computed from integer nanoseconds (so a run that is never paused samples exactly the
times it did before there was a pause).  ``pause`` ramps ``s`` linearly to 0 over ``ramp_s``,
``resume`` back to 1 over ``ramp_s``: the reference slows down *along the path* and stops on
it, instead of stepping to rest where it is.  The published reference is the trajectory's,
time-scaled (:meth:`TrajectoryClock.scale`)::

    v      = v(tau) s                      omega      = omega(tau) s
    v_dot  = v_dot(tau) s^2 + v(tau) s'    omega_dot  = omega_dot(tau) s^2 + omega(tau) s'

so its speed never exceeds the trajectory's and its deceleration while pausing is at most the
trajectory's own plus ``|v| / ramp_s``.

Explicit state, integer-nanosecond clock input, no ROS: the node passes its clock's
nanoseconds (``/clock`` under ``use_sim_time``, else the monotonic clock).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from wheelchair_control.core.trajectories import Reference


@dataclass(frozen=True)
class _Segment:
    """``tau = tau0 + rate0 dt + slope dt^2 / 2`` from ``start_ns`` until the rate hits target."""

    start_ns: int
    tau0_s: float
    rate0: float
    slope_per_s: float
    target: float

    def ramp_end_s(self) -> float:
        """Return how long after ``start_ns`` the rate reaches its target [s] (inf: never)."""
        if self.slope_per_s == 0.0:
            return float('inf')
        return max(0.0, (self.target - self.rate0) / self.slope_per_s)

    def at(self, now_ns: int) -> tuple[float, float, float]:
        """Return (tau [s], rate [-], d rate/dt [1/s]) at ``now_ns``."""
        dt = max(0, now_ns - self.start_ns) / 1e9
        end = self.ramp_end_s()
        if dt <= end:
            return (self.tau0_s + self.rate0 * dt + 0.5 * self.slope_per_s * dt * dt,
                    self.rate0 + self.slope_per_s * dt, self.slope_per_s)
        tau_end = self.tau0_s + self.rate0 * end + 0.5 * self.slope_per_s * end * end
        return tau_end + self.target * (dt - end), self.target, 0.0


class TrajectoryClock:
    """The trajectory time of the module docstring; ``ramp_s`` [s] the pause/resume ramp."""

    def __init__(self, ramp_s: float) -> None:
        if not ramp_s > 0.0:
            raise ValueError(f'ramp_s must be > 0, got {ramp_s!r}')
        self.ramp_s = ramp_s
        self._segment: _Segment | None = None

    @property
    def started(self) -> bool:
        """Return whether :meth:`start` was called."""
        return self._segment is not None

    def start(self, now_ns: int, tau_s: float = 0.0) -> None:
        """Run from trajectory time ``tau_s`` at full rate from ``now_ns``."""
        self._segment = _Segment(now_ns, tau_s, 1.0, 0.0, 1.0)

    def _state(self, now_ns: int) -> tuple[float, float, float]:
        if self._segment is None:
            raise RuntimeError('the trajectory clock has not started')
        return self._segment.at(now_ns)

    def tau_s(self, now_ns: int) -> float:
        """Return the trajectory time at ``now_ns`` [s]."""
        return self._state(now_ns)[0]

    def rate(self, now_ns: int) -> float:
        """Return the rate ``s`` at ``now_ns`` [-]."""
        return self._state(now_ns)[1]

    def _ramp(self, now_ns: int, target: float) -> None:
        tau, rate, _ = self._state(now_ns)
        slope = 0.0 if rate == target else (1.0 if target > rate else -1.0) / self.ramp_s
        self._segment = _Segment(now_ns, tau, rate, slope, target)

    def pause(self, now_ns: int) -> None:
        """Ramp the rate down to 0 from ``now_ns`` (the reference stops on the path)."""
        self._ramp(now_ns, 0.0)

    def resume(self, now_ns: int) -> None:
        """Ramp the rate back up to 1 from ``now_ns``."""
        self._ramp(now_ns, 1.0)

    @property
    def pausing(self) -> bool:
        """Return whether it pauses: from :meth:`pause` until :meth:`resume` or :meth:`start`."""
        return self._segment is not None and self._segment.target == 0.0

    def at_rest(self, now_ns: int) -> bool:
        """Return whether it is paused and the rate has reached 0."""
        return self.pausing and self.rate(now_ns) == 0.0

    def scale(self, sample: Reference, now_ns: int) -> Reference:
        """Return ``sample`` (the trajectory at :meth:`tau_s`) time-scaled by the rate."""
        _, rate, slope = self._state(now_ns)
        if rate == 1.0 and slope == 0.0:
            return sample
        return replace(sample, v=sample.v * rate, omega=sample.omega * rate,
                       v_dot=sample.v_dot * rate * rate + sample.v * slope,
                       omega_dot=sample.omega_dot * rate * rate + sample.omega * slope)

"""
The velocity change a run of acceleration commands makes through a jerk-limited executor.

The controller predicts the chair's velocity from an encoder sample and the commands it sent
since (:meth:`~wheelchair_control.core.control_loop.ControlLoop._predicted_velocity`).  The
bridge does not execute a command at once: its limiter moves the acceleration towards each
command at most ``max_jerk`` per second, and drops an acceleration the command reverses at once
(a command towards rest).  Taken at once, the prediction of a stop without odometry ran ahead of
the chair (0.2 m/s at rest in the prediction, the chair still rolling), and the controller's last
``-v / tau`` commands faded before the chair had stopped.  :func:`executed_integral` is the
integral of the acceleration as such an executor follows the commands.  No ROS, no state.
"""

from __future__ import annotations

import math
from typing import Iterable


def _ramp_integral(a0: float, rate: float, ta: float, tb: float, lo: float, hi: float) -> float:
    """Return the integral over [lo, hi] of a(t) = a0 + rate (t - ta) on [ta, tb] (0 outside)."""
    lo, hi = max(lo, ta), min(hi, tb)
    if hi <= lo:
        return 0.0
    return a0 * (hi - lo) + 0.5 * rate * ((hi - ta) ** 2 - (lo - ta) ** 2)


def _follow(a: float, target: float, jerk: float, ta: float, tb: float, lo: float, hi: float
            ) -> tuple[float, float]:
    """Move ``a`` to ``target`` over [ta, tb] at ``jerk``; return (integral on [lo, hi], a)."""
    if not math.isfinite(jerk) or jerk <= 0.0:
        return _ramp_integral(target, 0.0, ta, tb, lo, hi), target
    reach = ta + abs(target - a) / jerk  # when the ramp meets the target
    rate = math.copysign(jerk, target - a)
    if reach >= tb:
        return _ramp_integral(a, rate, ta, tb, lo, hi), a + rate * (tb - ta)
    area = _ramp_integral(a, rate, ta, reach, lo, hi) + _ramp_integral(target, 0.0, reach, tb,
                                                                       lo, hi)
    return area, target


def executed_integral(commands: Iterable[tuple[float, float, float]], t0_s: float, t1_s: float,
                      max_jerk: float) -> float:
    """
    Return the velocity change over [t0_s, t1_s] of ``commands`` through a jerk-limited executor.

    ``commands``: (start [s], duration [s], acceleration) in time order, each acting from its
    start for its duration; between them the executor heads for zero.  ``max_jerk`` [per s^2]:
    0 or infinite executes each at once (the integral of the commands themselves).  A command
    whose sign is against the present acceleration drops it to zero at once first, as the
    bridge does for a command towards rest.
    """
    a = 0.0
    t = -math.inf
    total = 0.0
    for start, duration, accel in commands:
        if start > t and math.isfinite(t):  # a gap: towards zero
            area, a = _follow(a, 0.0, max_jerk, t, start, t0_s, t1_s)
            total += area
        if accel * a < 0.0:
            a = 0.0
        area, a = _follow(a, accel, max_jerk, start, start + duration, t0_s, t1_s)
        total += area
        t = start + duration
    if math.isfinite(t) and t < t1_s:
        area, a = _follow(a, 0.0, max_jerk, t, t1_s, t0_s, t1_s)
        total += area
    return total

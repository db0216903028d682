"""
The calibration manoeuvre: steps and chirps of v and omega for identifying a chair's drives.

Two variants (``trajectory.type``):

``calibration_floor``
    On the floor, tracked by the controller on the true pose (localisation) like any other
    reference.  Forward only, and turns on the spot at up to ``omega``: it needs a clear
    strip of floor about 6.5 m by 0.5 m at the chair values (speed 0.45 m/s, omega 0.3 rad/s;
    :meth:`CalibrationTrajectory.extent_m` gives it for others) plus the chair's footprint.
``calibration_lifted``
    The chair on blocks, drive wheels off the ground.  There is no pose then: run the
    controller with ``pose`` remapped to the encoder odometry (``-r pose:=odom``), so that it
    closes the loop on what the wheels did.  Forward and backward steps, turns on the spot.

Both are two equal halves separated by a rest at :attr:`CalibrationTrajectory.split_s`
(half the duration): each half holds steps of v, a chirp of v, steps of omega and a chirp of
omega (the first at 0.7 times the levels of the second), so that one half can be fitted
and the other held out.  Steps are
smoothstep blends over ``ramp_s`` (at least :data:`MIN_RAMP_S`) and chirps are tapered
linear sweeps from :data:`CHIRP_START_HZ` to ``chirp_max_hz`` with a whole number of cycles,
so v and omega are continuous and their derivatives bounded:
:meth:`CalibrationTrajectory.peak_accelerations` returns the largest |v_dot|, |omega_dot|
(1.5 |dv| / ramp for a step, amplitude x 2 pi f for a chirp), which a test keeps inside the
chair's configured limits.

The pose is integrated from (v, omega) on a grid of :data:`GRID_S` with exact arcs at the
interval's midpoint velocities, and between grid points from the nearest one below.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.geometry import g_from_c, integrate_arc, wrap_angle
from wheelchair_control.core.trajectories import Reference

VARIANTS = ('calibration_floor', 'calibration_lifted')
#: Shortest step of v or omega [s].
MIN_RAMP_S = 0.5
#: First frequency of every chirp [Hz].
CHIRP_START_HZ = 0.1
#: Taper at each end of a chirp [s].
CHIRP_TAPER_S = 1.0
#: Integration grid of the pose [s].
GRID_S = 0.002


def _smoothstep(s: float) -> tuple[float, float]:
    s = min(max(s, 0.0), 1.0)
    return 3.0 * s * s - 2.0 * s * s * s, 6.0 * s * (1.0 - s)


@dataclass(frozen=True)
class Piece:
    """
    One piece of the profile over ``duration_s``.

    ``kind`` ``'blend'``: v from ``v0`` to ``v1`` and omega from ``w0`` to ``w1`` (smoothstep;
    equal values hold).  ``kind`` ``'chirp'``: ``v0 + v_amp sin(phi)`` and
    ``w0 + w_amp sin(phi)``, tapered, phi a linear sweep from :data:`CHIRP_START_HZ` to
    ``f1_hz``.
    """

    kind: str
    duration_s: float
    v0: float
    v1: float = 0.0
    w0: float = 0.0
    w1: float = 0.0
    v_amp: float = 0.0
    w_amp: float = 0.0
    f1_hz: float = 0.0

    def at(self, tau: float) -> tuple[float, float, float, float]:
        """Return v, omega, v_dot, omega_dot ``tau`` seconds into the piece."""
        d = self.duration_s
        if self.kind == 'blend':
            blend, slope = _smoothstep(tau / d)
            return (self.v0 + (self.v1 - self.v0) * blend, self.w0 + (self.w1 - self.w0) * blend,
                    (self.v1 - self.v0) * slope / d, (self.w1 - self.w0) * slope / d)
        tau = min(max(tau, 0.0), d)
        f0 = CHIRP_START_HZ
        phase = 2.0 * math.pi * (f0 * tau + 0.5 * (self.f1_hz - f0) * tau * tau / d)
        rate = 2.0 * math.pi * (f0 + (self.f1_hz - f0) * tau / d)
        taper = CHIRP_TAPER_S
        up, up_slope = _smoothstep(tau / taper)
        down, down_slope = _smoothstep((d - tau) / taper)
        env = up * down
        env_dot = (up_slope * down - up * down_slope) / taper
        s, c = math.sin(phase), math.cos(phase)
        shape, shape_dot = env * s, env_dot * s + env * rate * c
        return (self.v0 + self.v_amp * shape, self.w0 + self.w_amp * shape,
                self.v_amp * shape_dot, self.w_amp * shape_dot)

    def peak_accelerations(self) -> tuple[float, float]:
        """Return the largest |v_dot|, |omega_dot| over the piece (sampled finely)."""
        taus = np.linspace(0.0, self.duration_s, max(int(self.duration_s / 0.005), 2))
        rates = np.array([self.at(float(t))[2:] for t in taus])
        return float(np.abs(rates[:, 0]).max()), float(np.abs(rates[:, 1]).max())


def chirp_duration_s(f1_hz: float, min_s: float) -> float:
    """Return the shortest duration >= ``min_s`` with a whole number of cycles to ``f1_hz``."""
    mean_hz = 0.5 * (CHIRP_START_HZ + f1_hz)
    cycles = max(1, math.ceil(min_s * mean_hz))
    return cycles / mean_hz


def calibration_pieces(variant: str, speed_mps: float, omega_radps: float, ramp_s: float,
                       chirp_max_hz: float) -> list[Piece]:
    """Return the pieces of a variant (module docstring): two halves around a rest."""
    if variant not in VARIANTS:
        raise TrajectoryError(f'unknown calibration variant {variant!r}; choose from '
                              f'{", ".join(VARIANTS)}')
    if chirp_max_hz <= CHIRP_START_HZ:
        raise TrajectoryError(f'chirp_max_hz must be above {CHIRP_START_HZ} Hz')
    ramp = max(ramp_s, MIN_RAMP_S)
    v, w = speed_mps, omega_radps
    chirp_s = chirp_duration_s(chirp_max_hz, 6.0)

    def blend(v0: float, v1: float, w0: float = 0.0, w1: float = 0.0) -> Piece:
        return Piece('blend', ramp, v0, v1, w0, w1)

    def hold(duration_s: float, v0: float, w0: float = 0.0) -> Piece:
        return Piece('blend', duration_s, v0, v0, w0, w0)

    def chirp(v0: float, v_amp: float, w0: float, w_amp: float) -> Piece:
        return Piece('chirp', chirp_s, v0, 0.0, w0, 0.0, v_amp, w_amp, chirp_max_hz)

    def half(level: float) -> list[Piece]:
        lo = 0.5 * level * v
        turns = [blend(0.0, 0.0, 0.0, level * w), hold(2.0, 0.0, level * w),
                 blend(0.0, 0.0, level * w, -level * w), hold(2.0, 0.0, -level * w),
                 blend(0.0, 0.0, -level * w, 0.0), chirp(0.0, 0.0, 0.0, level * w),
                 hold(1.0, 0.0)]
        if variant == 'calibration_floor':
            # forward only: steps and a chirp of v, then turns on the spot
            return [hold(1.0, 0.0), blend(0.0, lo), hold(1.5, lo), blend(lo, level * v),
                    hold(1.5, level * v), blend(level * v, lo), hold(1.5, lo),
                    chirp(lo, 0.5 * lo, 0.0, 0.0), blend(lo, 0.0), hold(0.5, 0.0)] + turns
        # lifted: forward and backward, a chirp through zero, then the same turns
        return [hold(1.0, 0.0), blend(0.0, level * v), hold(2.0, level * v),
                blend(level * v, 0.0), blend(0.0, -lo), hold(2.0, -lo), blend(-lo, 0.0),
                chirp(0.0, 0.3 * level * v, 0.0, 0.0), hold(0.5, 0.0)] + turns

    return half(0.7) + half(1.0)


class CalibrationTrajectory:
    """The calibration manoeuvre as a core ``Trajectory`` (module docstring)."""

    def __init__(self, variant: str, a_m: float, speed_mps: float, omega_radps: float,
                 ramp_s: float = MIN_RAMP_S, chirp_max_hz: float = 0.8,
                 start_pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.variant = variant
        self.a_m = float(a_m)
        self.pieces = calibration_pieces(variant, speed_mps, omega_radps, ramp_s, chirp_max_hz)
        self._starts = np.concatenate([[0.0], np.cumsum([p.duration_s for p in self.pieces])])
        self.duration_s = float(self._starts[-1])
        #: Time of the rest between the two halves [s]: the held-out half starts here.
        self.split_s = float(self._starts[len(self.pieces) // 2])
        n = int(math.ceil(self.duration_s / GRID_S)) + 1
        self._grid = np.empty((n, 3))
        x, y, theta = (float(p) for p in start_pose)
        for i in range(n):
            self._grid[i] = (x, y, theta)
            v, w, _, _ = self.velocities((i + 0.5) * GRID_S)
            x, y, theta = integrate_arc(x, y, theta, v, w, GRID_S)

    def velocities(self, t: float) -> tuple[float, float, float, float]:
        """Return v, omega, v_dot, omega_dot at ``t`` (at rest outside [0, duration])."""
        if t < 0.0 or t >= self.duration_s:
            return 0.0, 0.0, 0.0, 0.0
        i = int(np.searchsorted(self._starts, t, side='right')) - 1
        return self.pieces[i].at(t - float(self._starts[i]))

    def sample(self, t: float) -> Reference:
        """Return the reference at ``t`` [s] (held at the end)."""
        t = min(max(t, 0.0), self.duration_s)
        i = min(int(t / GRID_S), len(self._grid) - 1)
        x, y, theta = self._grid[i]
        rest = t - i * GRID_S
        if rest > 0.0:
            v, w, _, _ = self.velocities(i * GRID_S + 0.5 * rest)
            x, y, theta = integrate_arc(x, y, theta, v, w, rest)
        v, w, v_dot, w_dot = self.velocities(t)
        gx, gy = g_from_c(x, y, theta, self.a_m)
        return Reference(t, gx, gy, wrap_angle(theta), v, w, v_dot, w_dot, x, y)

    def peak_accelerations(self) -> tuple[float, float]:
        """Return the largest |v_dot| [m/s^2] and |omega_dot| [rad/s^2] of the manoeuvre."""
        peaks = np.array([p.peak_accelerations() for p in self.pieces])
        return float(peaks[:, 0].max()), float(peaks[:, 1].max())

    def peak_velocities(self) -> tuple[float, float, float]:
        """Return the largest v, the most negative v [m/s] and the largest |omega| [rad/s]."""
        t = np.arange(0.0, self.duration_s, 0.01)
        vw = np.array([self.velocities(float(s))[:2] for s in t])
        return float(vw[:, 0].max()), float(vw[:, 0].min()), float(np.abs(vw[:, 1]).max())

    def extent_m(self) -> tuple[float, float]:
        """Return the size (along x, along y) [m] of the floor the C point sweeps."""
        return (float(np.ptp(self._grid[:, 0])), float(np.ptp(self._grid[:, 1])))

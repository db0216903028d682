"""
Reference trajectories: a virtual platform driven by (v_R, omega_R), sampled at any time t.

The virtual ("reference") platform is a unicycle kinematically identical to the real one.  Its
C point is integrated from (v_R, omega_R); the reference used by the ITC error (eq. 10) is the
virtual platform's **G point**, ``a`` ahead of its C point (control-notes: only under this
reading do eqs. 12/26 hold).  :meth:`Trajectory.sample` returns both points.

Trajectories are built from :class:`Segment` s.  A segment blends its linear and angular
velocity from a start to an end value with the smoothstep ``3s^2 - 2s^3`` (continuous v and
omega, bounded v_dot and omega_dot: the smoothness conditions of the paper's section 3.4), or
holds them constant.  The paper's own scenario jumps from rest to 0.4 m/s; use ``ramp_s = 0``
for that.  :class:`SplineTrajectory` follows a C2 cubic spline through waypoints.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
import math
from typing import Any, Protocol, Sequence

import numpy as np

from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.geometry import g_from_c, integrate_arc, wrap_angle

# Gauss-Legendre nodes and weights on [0, 1] (5 points: exact for polynomials of degree 9).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_NODES = tuple(float(v) for v in 0.5 * (_GL_X + 1.0))
_GL_WEIGHTS = tuple(float(v) for v in 0.5 * _GL_W)
#: Longest sub-interval of the quadrature that integrates a blended segment [s].
_QUADRATURE_STEP_S = 0.05


@dataclass(frozen=True, slots=True)
class Reference:
    """
    The virtual platform at time ``t``.

    ``x, y`` is the reference G point, ``x_c, y_c`` its C point; ``theta`` the heading [rad];
    ``v``, ``omega`` the reference velocities at C [m/s, rad/s], ``v_dot``, ``omega_dot`` their
    derivatives [m/s^2, rad/s^2].
    """

    t: float
    x: float
    y: float
    theta: float
    v: float
    omega: float
    v_dot: float = 0.0
    omega_dot: float = 0.0
    x_c: float = 0.0
    y_c: float = 0.0


class Trajectory(Protocol):
    """Anything that gives the reference at time t."""

    duration_s: float
    a_m: float

    def sample(self, t: float) -> Reference:
        """Return the reference at time ``t`` [s] (held at the end after ``duration_s``)."""
        ...


def _smoothstep(s: float) -> tuple[float, float, float]:
    """Return S(s) = 3s^2 - 2s^3, S'(s) and the integral of S from 0 to s."""
    s2 = s * s
    return 3.0 * s2 - 2.0 * s2 * s, 6.0 * s * (1.0 - s), s2 * s - 0.5 * s2 * s2


@dataclass(frozen=True)
class Segment:
    """
    A piece of a velocity profile of ``duration_s``.

    Linear velocity blends from ``v0`` to ``v1`` [m/s] and angular velocity from ``w0`` to
    ``w1`` [rad/s] with the smoothstep; equal start and end values give a constant segment
    (a line, or an arc when the angular velocity is not zero).
    """

    duration_s: float
    v0: float
    v1: float
    w0: float = 0.0
    w1: float = 0.0

    def __post_init__(self) -> None:
        if not (self.duration_s > 0.0 and math.isfinite(self.duration_s)):
            raise TrajectoryError(f'segment duration must be > 0 s, got {self.duration_s}')
        for value in (self.v0, self.v1, self.w0, self.w1):
            if not math.isfinite(value):
                raise TrajectoryError('segment velocities must be finite')

    @property
    def constant(self) -> bool:
        """Return whether the velocities do not change over the segment."""
        return self.v0 == self.v1 and self.w0 == self.w1

    def velocities(self, tau: float) -> tuple[float, float, float, float]:
        """Return v, omega, v_dot, omega_dot at ``tau`` seconds into the segment."""
        if self.constant:
            return self.v0, self.w0, 0.0, 0.0
        s = min(max(tau / self.duration_s, 0.0), 1.0)
        blend, slope, _ = _smoothstep(s)
        dv = self.v1 - self.v0
        dw = self.w1 - self.w0
        return (self.v0 + dv * blend, self.w0 + dw * blend,
                dv * slope / self.duration_s, dw * slope / self.duration_s)

    def heading(self, theta0: float, tau: float) -> float:
        """Return the heading [rad, unwrapped] ``tau`` seconds into the segment."""
        if self.constant:
            return theta0 + self.w0 * tau
        s = min(max(tau / self.duration_s, 0.0), 1.0)
        _, _, integral = _smoothstep(s)
        return theta0 + self.w0 * tau + (self.w1 - self.w0) * self.duration_s * integral

    def advance(self, x: float, y: float, theta: float, tau: float
                ) -> tuple[float, float, float]:
        """Integrate the C point from the segment start for ``tau`` seconds."""
        if tau <= 0.0:
            return x, y, theta
        if self.constant:
            return integrate_arc(x, y, theta, self.v0, self.w0, tau)
        pieces = max(1, math.ceil(tau / _QUADRATURE_STEP_S))
        h = tau / pieces
        dx = 0.0
        dy = 0.0
        for k in range(pieces):
            start = k * h
            for node, weight in zip(_GL_NODES, _GL_WEIGHTS):
                t_q = start + node * h
                v, _, _, _ = self.velocities(t_q)
                heading = self.heading(theta, t_q)
                dx += weight * h * v * math.cos(heading)
                dy += weight * h * v * math.sin(heading)
        return x + dx, y + dy, self.heading(theta, tau)


class SegmentTrajectory:
    """
    A reference built from consecutive segments, starting at the C pose ``start``.

    Parameters
    ----------
    segments:
        The velocity profile, in order.
    a_m:
        Offset of G ahead of C [m]; the reference G point is ``a_m`` ahead of the virtual C.
    start:
        Pose of the virtual platform's C point at t = 0 (x [m], y [m], theta [rad]).
    name:
        What the trajectory is, for reports.

    """

    def __init__(self, segments: Sequence[Segment], a_m: float,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0), name: str = '') -> None:
        if not segments:
            raise TrajectoryError('a trajectory needs at least one segment')
        self.segments = tuple(segments)
        self.a_m = float(a_m)
        self.name = name
        self.start_times: list[float] = []
        self.start_poses: list[tuple[float, float, float]] = []
        t = 0.0
        pose = (float(start[0]), float(start[1]), float(start[2]))
        for seg in self.segments:
            self.start_times.append(t)
            self.start_poses.append(pose)
            pose = seg.advance(*pose, seg.duration_s)
            t += seg.duration_s
        self.duration_s = t
        self.end_pose = pose

    def sample(self, t: float) -> Reference:
        """Return the reference at ``t`` [s]; before 0 it is the start, after the end held."""
        if t >= self.duration_s:
            # after the end the virtual platform stands still where it ended
            x_c, y_c, theta = self.end_pose
            x, y = g_from_c(x_c, y_c, theta, self.a_m)
            return Reference(t, x, y, wrap_angle(theta), 0.0, 0.0, 0.0, 0.0, x_c, y_c)
        t_clamped = max(t, 0.0)
        index = bisect.bisect_right(self.start_times, t_clamped) - 1
        seg = self.segments[index]
        tau = t_clamped - self.start_times[index]
        x_c, y_c, theta = seg.advance(*self.start_poses[index], tau)
        v, w, v_dot, w_dot = seg.velocities(tau)
        x, y = g_from_c(x_c, y_c, theta, self.a_m)
        return Reference(t, x, y, wrap_angle(theta), v, w, v_dot, w_dot, x_c, y_c)


def _ramped(v_mps: float, w_radps: float, duration_s: float, ramp_s: float,
            stop_s: float = 0.0) -> list[Segment]:
    """Constant (v, omega) for ``duration_s``, reached from rest in ``ramp_s`` (0: a step)."""
    segments = []
    if ramp_s > 0.0:
        segments.append(Segment(ramp_s, 0.0, v_mps, 0.0, w_radps))
    segments.append(Segment(duration_s, v_mps, v_mps, w_radps, w_radps))
    if stop_s > 0.0:
        segments.append(Segment(stop_s, v_mps, 0.0, w_radps, 0.0))
    return segments


def line(speed_mps: float, length_m: float, a_m: float, ramp_s: float = 0.0,
         start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SegmentTrajectory:
    """Return a straight line of ``length_m`` at ``speed_mps`` (the ramp's distance in it)."""
    if speed_mps <= 0.0 or length_m <= 0.0:
        raise TrajectoryError('line: speed and length must be > 0')
    cruise_s = (length_m - 0.5 * speed_mps * ramp_s) / speed_mps
    if cruise_s <= 0.0:
        raise TrajectoryError('line: too short for its ramp')
    return SegmentTrajectory(_ramped(speed_mps, 0.0, cruise_s, ramp_s), a_m, start, 'line')


def arc(speed_mps: float, omega_radps: float, duration_s: float, a_m: float,
        ramp_s: float = 0.0, start: tuple[float, float, float] = (0.0, 0.0, 0.0)
        ) -> SegmentTrajectory:
    """Return a circular arc at constant ``speed_mps`` and ``omega_radps`` (or a circle)."""
    return SegmentTrajectory(_ramped(speed_mps, omega_radps, duration_s, ramp_s), a_m, start,
                             'arc')


def line_then_circle(a_m: float, speed_mps: float = 0.4, omega_radps: float = 0.4,
                     line_s: float = 10.0, circles: float = 1.0, ramp_s: float = 0.0,
                     start: tuple[float, float, float] = (0.0, 0.0, 0.0)
                     ) -> SegmentTrajectory:
    """
    Return the paper's section 4.1.1 scenario: a straight line, then a circle of radius v/omega.

    The paper gives no durations; 10 s of line then one full circle fits its Figure 4.
    """
    circle_s = circles * 2.0 * math.pi / abs(omega_radps)
    segments = _ramped(speed_mps, 0.0, line_s, ramp_s)
    segments.append(Segment(circle_s, speed_mps, speed_mps, omega_radps, omega_radps))
    return SegmentTrajectory(segments, a_m, start, 'line-then-circle')


def figure_eight(a_m: float, speed_mps: float = 0.45, radius_m: float = 1.5,
                 ramp_s: float = 1.0, blend_s: float = 1.0,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SegmentTrajectory:
    """
    Two circles of ``radius_m`` turned in opposite senses, with continuous curvature.

    The angular velocity changes sign over ``blend_s`` seconds (smoothstep), so omega is
    continuous and omega_dot bounded.  The blends turn by zero net angle each.
    """
    w = speed_mps / radius_m
    circle_s = 2.0 * math.pi / w
    half = 0.5 * blend_s
    segments = []
    if ramp_s > 0.0:
        segments.append(Segment(ramp_s, 0.0, speed_mps))
    segments += [
        Segment(half, speed_mps, speed_mps, 0.0, w),
        Segment(circle_s - half, speed_mps, speed_mps, w, w),
        Segment(blend_s, speed_mps, speed_mps, w, -w),
        Segment(circle_s - half, speed_mps, speed_mps, -w, -w),
        Segment(half, speed_mps, speed_mps, -w, 0.0),
    ]
    if ramp_s > 0.0:
        segments.append(Segment(ramp_s, speed_mps, 0.0))
    return SegmentTrajectory(segments, a_m, start, 'figure-eight')


def reversing(a_m: float, speed_mps: float = 0.3, forward_m: float = 2.0,
              reverse_m: float = 1.5, ramp_s: float = 1.5, pause_s: float = 1.0,
              start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SegmentTrajectory:
    """
    Forward, stop, then straight back: the manoeuvre of a lift or a doorway.

    v_R passes smoothly through zero; the reverse leg has v_R < 0 with the same heading.
    """
    def leg(length_m: float, sign: float) -> list[Segment]:
        cruise_s = (length_m - speed_mps * ramp_s) / speed_mps
        if cruise_s <= 0.0:
            raise TrajectoryError('reversing: legs too short for their ramps')
        v = sign * speed_mps
        return [Segment(ramp_s, 0.0, v), Segment(cruise_s, v, v), Segment(ramp_s, v, 0.0)]

    segments = leg(forward_m, 1.0) + [Segment(pause_s, 0.0, 0.0)] + leg(reverse_m, -1.0)
    return SegmentTrajectory(segments, a_m, start, 'reversing')


class SplineTrajectory:
    """
    A path through waypoints with continuous curvature, driven at a smooth speed profile.

    The C point follows a C2 cubic spline through the waypoints, parameterised by chord length
    (natural ends, or leaving the first waypoint along ``start_heading_rad``); the speed rises
    from rest to ``speed_mps`` over ``ramp_s`` and falls back to rest at the last waypoint
    (smoothstep in speed, so v_dot is bounded), and ``omega = curvature * v``.  Curvature is
    continuous, so omega is; omega_dot is bounded.
    """

    _TABLE_POINTS_PER_M = 400

    def __init__(self, waypoints: Sequence[tuple[float, float]], a_m: float,
                 speed_mps: float = 0.45, ramp_s: float = 2.0,
                 start_heading_rad: float | None = None) -> None:
        from scipy.interpolate import CubicSpline

        pts = np.asarray(waypoints, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise TrajectoryError('waypoints: need at least two (x, y) points')
        if not np.all(np.isfinite(pts)):
            raise TrajectoryError('waypoints must be finite')
        chords = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chords < 1e-3):
            raise TrajectoryError('waypoints: consecutive points must be distinct')
        if speed_mps <= 0.0 or ramp_s <= 0.0:
            raise TrajectoryError('waypoints: speed and ramp must be > 0')
        knots = np.concatenate([[0.0], np.cumsum(chords)])
        bc_x: Any
        bc_y: Any
        if start_heading_rad is not None:
            # leave the first waypoint along the platform's heading (unit tangent per metre)
            bc_x = ((1, math.cos(start_heading_rad)), (2, 0.0))
            bc_y = ((1, math.sin(start_heading_rad)), (2, 0.0))
        else:
            bc_x = bc_y = 'natural' if len(pts) > 2 else 'not-a-knot'
        self._sx = CubicSpline(knots, pts[:, 0], bc_type=bc_x)
        self._sy = CubicSpline(knots, pts[:, 1], bc_type=bc_y)
        n = max(200, int(knots[-1] * self._TABLE_POINTS_PER_M))
        u = np.linspace(0.0, knots[-1], n)
        speed = np.hypot(self._sx(u, 1), self._sy(u, 1))
        arclen = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
        self._u_table = u
        self._s_table = arclen
        self.length_m = float(arclen[-1])
        self.a_m = float(a_m)
        self.speed_mps = float(speed_mps)
        self.ramp_s = float(ramp_s)
        if self.length_m < speed_mps * ramp_s:
            raise TrajectoryError('waypoints: path too short for the speed ramps')
        self._cruise_s = (self.length_m - speed_mps * ramp_s) / speed_mps
        self.duration_s = 2.0 * ramp_s + self._cruise_s
        self.name = 'waypoints'

    def _progress(self, t: float) -> tuple[float, float, float]:
        """Return arc length [m], speed [m/s] and acceleration [m/s^2] at time t."""
        v, ramp = self.speed_mps, self.ramp_s
        if t <= ramp:
            blend, slope, integral = _smoothstep(t / ramp)
            return v * ramp * integral, v * blend, v * slope / ramp
        if t <= ramp + self._cruise_s:
            return 0.5 * v * ramp + v * (t - ramp), v, 0.0
        tau = min(t - ramp - self._cruise_s, ramp)
        blend, slope, integral = _smoothstep(tau / ramp)
        s0 = 0.5 * v * ramp + v * self._cruise_s
        return s0 + v * tau - v * ramp * integral, v * (1.0 - blend), -v * slope / ramp

    def sample(self, t: float) -> Reference:
        """Return the reference at ``t`` [s]."""
        t_clamped = min(max(t, 0.0), self.duration_s)
        s, v, v_dot = self._progress(t_clamped)
        u = float(np.interp(s, self._s_table, self._u_table))
        dx, dy = float(self._sx(u, 1)), float(self._sy(u, 1))
        ddx, ddy = float(self._sx(u, 2)), float(self._sy(u, 2))
        dddx, dddy = float(self._sx(u, 3)), float(self._sy(u, 3))
        speed2 = dx * dx + dy * dy
        speed = math.sqrt(speed2)
        cross = dx * ddy - dy * ddx
        kappa = cross / (speed2 * speed)
        # d(kappa)/du, then per metre of arc
        dcross = dx * dddy - dy * dddx
        dspeed = (dx * ddx + dy * ddy) / speed
        dkappa_du = (dcross * speed - 3.0 * cross * dspeed) / (speed2 * speed2)
        dkappa_ds = dkappa_du / speed
        theta = math.atan2(dy, dx)
        x_c, y_c = float(self._sx(u)), float(self._sy(u))
        x, y = g_from_c(x_c, y_c, theta, self.a_m)
        omega = kappa * v
        omega_dot = dkappa_ds * v * v + kappa * v_dot
        return Reference(t, x, y, theta, v, omega, v_dot, omega_dot, x_c, y_c)


def sample_many(trajectory: Trajectory, times: Sequence[float]) -> np.ndarray:
    """
    Sample ``trajectory`` at ``times``.

    Returns an array of shape (len(times), 8): x, y, theta, v, omega, v_dot, omega_dot, t.
    """
    out = np.empty((len(times), 8))
    for i, t in enumerate(times):
        r = trajectory.sample(float(t))
        out[i] = (r.x, r.y, r.theta, r.v, r.omega, r.v_dot, r.omega_dot, r.t)
    return out

"""
A path someone else planned (Nav2, RViz, a waypoints file) turned into a time-indexed reference.

A path is a list of poses of the chair's C point (``base_link``): x, y [m] and, optionally, a
yaw [rad].  :class:`PathReference` turns it into a :class:`~wheelchair_control.core.trajectories
.Trajectory`:

- **Direction.**  A chord whose start pose faces away from it (``cos(yaw - chord) < 0``) is
  driven backwards (v < 0, the heading opposite to the direction of travel); so is everything
  after a cusp (consecutive chords more than 90 degrees apart) of a path without yaws.  Runs of
  chords with one direction are *segments*; the chair comes to rest between two (a cusp).
- **Geometry.**  Each segment's points, thinned to ``min_spacing_m``, are interpolated by a
  quintic spline in chord length (C4): curvature is continuous, and so is its derivative.  A
  segment leaves along the chair's current heading with its current curvature (so omega is
  continuous where the reference is already moving); it ends along the last pose's yaw when
  that is given, else with zero curvature.  Where a segment must leave in a heading more than
  :data:`TURN_THRESHOLD_RAD` from the current one (a start, or a yaw that flips in place), the
  reference first turns in place (v = 0) within the angular limits.
- **Corridor.**  The C point stays within ``tolerance_m`` of the path's polyline.  The spline
  goes through the points :func:`~wheelchair_control.core.path_corridor.simplify` keeps (the
  thinning never drops a corner) and is checked against the polyline every
  :data:`GRID_STEP_M`; a corner is rounded only where the spline stays within
  :data:`ROUNDING_FRACTION` of the tolerance (the rest is the tracking's).  Where it strays,
  the segment is cut at the sharpest kept point near there: the reference slows to a stop at
  that corner (at :data:`CORNER_DECEL_FRACTION` of ``decel_mps2``), turns on the spot to the
  next chord and drives on; a segment from rest that strays on its first leg first turns on
  the spot to it, and one that strays towards an end yaw ends along its last chord and turns
  on the spot to the yaw.  The join's first leg (a replan while moving) is left out: it
  leaves as the chair moves.
- **Speed.**  Along each segment the speed is the largest one that keeps
  ``|v| <= speed_mps`` (``reverse_speed_mps`` backwards), ``|omega| = |kappa| |v| <= omega_radps``,
  the centripetal acceleration ``kappa v^2 <= centripetal_mps2``, ``|v_dot| <= accel_mps2``
  (``decel_mps2`` braking) and ``|omega_dot| = |kappa' v^2 + kappa v_dot| <= alpha_radps2``
  (each of the two terms kept under half of it), from the start speed to rest at the segment's
  end (forward and backward passes on a grid of :data:`GRID_STEP_M`; the acceleration is
  constant within a cell, so v is continuous and piecewise linear in time).
- **Joining (replan).**  ``start`` is the reference the chair follows now; the new path is
  joined from it: its points closer than :func:`join_distance_m` along the path to the
  projection of the current point are dropped, and the first segment leaves from the current
  C point with the current heading, curvature and speed, so position, heading, v and omega are
  continuous at the switch and the acceleration stays within the limits.  When the new path's
  first segment runs the other way than the chair moves, the reference first brakes to rest
  along its current arc.

- **Bounds.**  A path is refused (:class:`PlanError`, naming the pose and the bound) unless
  every pose is finite (x, y and a given yaw; :func:`poses_from_orientations`: a quaternion
  is a rotation), it has at most :data:`MAX_PLAN_POSES` poses, every point lies within
  :data:`MAX_PLAN_EXTENT_M` of the frame's origin, and its length plus its distance from the
  reference it joins is at most :data:`MAX_PLAN_LENGTH_M` (so no point lies further than that
  from the chair).  The bounds keep the work and the memory of a build bounded (a coordinate
  of 1e12 m asked for petabytes of spline table) and are checked before anything is built.

Units: SI throughout; angles in radians.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.geometry import (g_from_c, QUATERNION_NORM_TOLERANCE, wrap_angle,
                                              wrap_angles)
from wheelchair_control.core.path_corridor import (interval_excess, polyline_distance, simplify,
                                                   turning_angles)
from wheelchair_control.core.trajectories import Reference

#: Arc-length step of the speed profile [m].
GRID_STEP_M = 0.01
#: A segment that must leave more than this off the current heading starts with a turn in place
#: [rad].
TURN_THRESHOLD_RAD = math.radians(20.0)
#: Speeds below this count as rest (a join from rest starts like a fresh start) [m/s].
REST_SPEED_MPS = 1e-3
#: The join drops the new path's points within this much travel time of the chair [s] ...
JOIN_TIME_S = 2.0
#: ... and at least within this distance [m].
JOIN_MIN_M = 0.5
#: Points of the spline's arc-length table per metre.
_TABLE_POINTS_PER_M = 200
#: Consecutive chords more than this apart make a cusp [rad] ...
CUSP_ANGLE_RAD = math.pi / 2.0
#: ... by more than this in the cosine [-].
CUSP_MARGIN = 1e-9
#: Default of the path's tolerance: the reference of C stays this close to its polyline [m].
TOLERANCE_M = 0.05
#: A corner is rounded only where the reference stays within this fraction of the tolerance;
#: the rest is left to the tracking (the chair cuts a tight rounding by a few cm more) [-].
ROUNDING_FRACTION = 0.5
#: Into a corner stop the reference slows down at this fraction of ``decel_mps2``: the chair
#: lags a harder stop and overshoots the corner, off the path [-].
CORNER_DECEL_FRACTION = 0.5
#: A turn on the spot at a corner smaller than this is left out [rad].
MIN_TURN_RAD = 1e-9
#: Most poses a plan may have: a kilometre of Nav2 path on a 5 cm costmap grid [-].
MAX_PLAN_POSES = 20_000
#: Every point of a plan lies within this distance of its frame's origin [m].
MAX_PLAN_EXTENT_M = 5_000.0
#: Longest plan: its polyline's length plus its distance from the reference it joins [m].
MAX_PLAN_LENGTH_M = 1_000.0


class PlanError(TrajectoryError):
    """
    A path that is no plan the chair may follow (module docstring, Bounds).

    ``reason`` names the check, a key for counters: ``'too_many_poses'``, ``'too_few_poses'``,
    ``'nonfinite'``, ``'not_a_rotation'``, ``'extent'``, ``'far_from_the_chair'``,
    ``'too_long'``; ``'malformed'`` for a message that cannot be read (the node layer).
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class PathPose:
    """A pose of C on a path: x, y [m]; yaw [rad] or ``None`` when the path gives none."""

    x: float
    y: float
    yaw: float | None = None


@dataclass(frozen=True, slots=True)
class PathLimits:
    """
    What the reference of a path may ask of the chair.

    Speeds [m/s], accelerations [m/s^2], angular velocity [rad/s], angular acceleration
    [rad/s^2]; the centripetal acceleration is ``kappa v^2`` [m/s^2].
    """

    speed_mps: float = 0.5
    reverse_speed_mps: float = 0.3
    accel_mps2: float = 0.3
    decel_mps2: float = 0.5
    omega_radps: float = 0.8
    alpha_radps2: float = 1.0
    centripetal_mps2: float = 0.5

    def __post_init__(self) -> None:
        for name in ('speed_mps', 'reverse_speed_mps', 'accel_mps2', 'decel_mps2',
                     'omega_radps', 'alpha_radps2', 'centripetal_mps2'):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise TrajectoryError(f'path limit {name} must be > 0, got {value}')


def poses_from_points(points: Sequence[Sequence[float]]) -> list[PathPose]:
    """
    Return the poses of ``[x, y]`` or ``[x, y, yaw]`` points (a waypoints file's list).

    Raises :class:`TrajectoryError` naming the point for a malformed one.
    """
    poses = []
    for i, point in enumerate(points):
        if not isinstance(point, (list, tuple)) or len(point) not in (2, 3):
            raise TrajectoryError(f'point {i}: expected [x, y] or [x, y, yaw], got {point!r}')
        try:
            values = [float(v) for v in point]
        except (TypeError, ValueError) as err:
            raise TrajectoryError(f'point {i}: not numbers: {point!r}') from err
        if not all(math.isfinite(v) for v in values):
            raise TrajectoryError(f'point {i}: not finite: {point!r}')
        poses.append(PathPose(values[0], values[1], values[2] if len(values) == 3 else None))
    if len(poses) < 2:
        raise TrajectoryError(f'a path needs at least 2 points, got {len(poses)}')
    return poses


def check_plan_size(count: int) -> None:
    """Raise :class:`PlanError` unless a path of ``count`` poses may be a plan (2 to the bound)."""
    if count > MAX_PLAN_POSES:
        raise PlanError('too_many_poses', f'path: {count} poses, at most {MAX_PLAN_POSES}')
    if count < 2:
        raise PlanError('too_few_poses', f'path: {count} pose(s), need 2')


def transform_poses(poses: Sequence[PathPose], x_m: float, y_m: float, yaw_rad: float
                    ) -> list[PathPose]:
    """
    Return ``poses`` moved by the planar transform (x, y [m], yaw [rad]) into another frame.

    The transform takes coordinates of the poses' frame to the target frame (TF's
    ``lookup_transform(target, source)``): rotate by ``yaw_rad``, then shift by (x, y).  A pose
    without yaw keeps none.
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return [PathPose(x_m + c * p.x - s * p.y, y_m + s * p.x + c * p.y,
                     None if p.yaw is None else wrap_angle(p.yaw + yaw_rad)) for p in poses]


def poses_from_orientations(positions_m: np.ndarray, quaternions: np.ndarray
                            ) -> list[PathPose]:
    """
    Return the poses of a message's positions and orientations (``nav_msgs/Path``).

    Parameters
    ----------
    positions_m:
        Shape (N, 2) or (N, 3): x, y (and z, which must be finite but is not used) [m].
    quaternions:
        Shape (N, 4): x, y, z, w.  All zeros (never set): the pose has no yaw; otherwise its
        norm must be within :data:`~wheelchair_control.core.geometry.QUATERNION_NORM_TOLERANCE`
        of 1 (a NaN or an infinite component is no rotation), and the yaw is its heading
        (roll and pitch ignored).

    Raises
    ------
    PlanError
        Naming the first pose that is not finite or not a rotation, or a count out of bounds
        (:func:`check_plan_size`, before anything else).

    """
    check_plan_size(len(positions_m))
    pos = np.asarray(positions_m, dtype=float)
    q = np.asarray(quaternions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3) or q.shape != (len(pos), 4):
        raise PlanError('nonfinite', f'path: positions {pos.shape} and quaternions {q.shape} '
                        'do not match')
    bad = ~np.all(np.isfinite(pos), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise PlanError('nonfinite', f'path: pose {i}: position {pos[i].tolist()} not finite')
    unset = np.all(q == 0.0, axis=1)
    with np.errstate(invalid='ignore', over='ignore'):
        norm = np.sqrt(np.sum(q * q, axis=1))
        rotation = np.abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE  # NaN fails it too
    bad = ~(unset | rotation)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise PlanError('not_a_rotation', f'path: pose {i}: orientation {q[i].tolist()} is '
                        'not a rotation')
    qx, qy, qz, qw = q.T
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return [PathPose(float(x), float(y), None if none else float(w))
            for x, y, w, none in zip(pos[:, 0], pos[:, 1], yaw, unset)]


def check_plan(poses: Sequence[PathPose], start_xy: tuple[float, float] | None = None
               ) -> None:
    """
    Raise :class:`PlanError` unless ``poses`` are a plan within the bounds (module docstring).

    ``start_xy``: the C point of the reference the plan joins [m] (``None``: none).  Cheap
    (vectorised), and first: nothing is allocated in proportion to the coordinates.
    """
    check_plan_size(len(poses))
    try:
        xy = np.array([(p.x, p.y) for p in poses], dtype=float)
        yaws = np.array([math.nan if p.yaw is None else p.yaw for p in poses], dtype=float)
    except (TypeError, ValueError, OverflowError) as err:
        raise PlanError('nonfinite', f'path: poses are not numbers: {err}') from err
    has_yaw = np.array([p.yaw is not None for p in poses])
    bad = ~np.all(np.isfinite(xy), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise PlanError('nonfinite', f'path: pose {i}: position {xy[i].tolist()} not finite')
    bad = has_yaw & ~np.isfinite(yaws)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise PlanError('nonfinite', f'path: pose {i}: yaw {yaws[i]} not finite')
    distance = np.hypot(xy[:, 0], xy[:, 1])
    if np.max(distance) > MAX_PLAN_EXTENT_M:
        i = int(np.argmax(distance))
        raise PlanError('extent', f'path: pose {i} lies {distance[i]:.6g} m from the origin, '
                        f'at most {MAX_PLAN_EXTENT_M:g} m')
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    leg = 0.0
    if start_xy is not None:
        leg = float(np.min(np.hypot(xy[:, 0] - start_xy[0], xy[:, 1] - start_xy[1])))
        if leg > MAX_PLAN_LENGTH_M:
            raise PlanError('far_from_the_chair', f'path: {leg:.6g} m from the reference, at '
                            f'most {MAX_PLAN_LENGTH_M:g} m')
    if length + leg > MAX_PLAN_LENGTH_M:
        raise PlanError('too_long', f'path: {length:.6g} m long, {leg:.3g} m from the '
                        f'reference: at most {MAX_PLAN_LENGTH_M:g} m together')


def load_waypoints(path: str | Path) -> list[PathPose]:
    """
    Read a waypoints YAML file: a list of ``[x, y]`` or ``[x, y, yaw]`` (or ``{points: ...}``).

    Raises :class:`TrajectoryError` with the file name for a missing or malformed file.
    """
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as err:
        raise TrajectoryError(f'{path}: cannot read waypoints: {err}') from err
    if isinstance(data, dict) and 'points' in data:
        data = data['points']
    if not isinstance(data, list):
        raise TrajectoryError(f'{path}: expected a list of [x, y] or [x, y, yaw] points')
    try:
        return poses_from_points(data)
    except TrajectoryError as err:
        raise TrajectoryError(f'{path}: {err}') from err


def join_distance_m(speed_mps: float) -> float:
    """Return how much of a new path next to the chair a join skips [m] (module docstring)."""
    return max(JOIN_MIN_M, JOIN_TIME_S * abs(speed_mps))


# -- pieces of a reference --------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class _State:
    """The C point's state at the start of a piece: pose, signed speed, curvature."""

    x: float
    y: float
    theta: float
    v: float
    kappa: float


class _TurnPiece:
    """A turn in place by ``angle_rad`` at (x, y) from heading ``theta0`` (v = 0)."""

    def __init__(self, x: float, y: float, theta0: float, angle_rad: float,
                 limits: PathLimits) -> None:
        self.x, self.y, self.theta0 = x, y, theta0
        self.sign = 1.0 if angle_rad >= 0.0 else -1.0
        angle = abs(angle_rad)
        w, alpha = limits.omega_radps, limits.alpha_radps2
        ramp = w / alpha
        if alpha * ramp * ramp >= angle:   # triangle: never reaches omega_radps
            ramp = math.sqrt(angle / alpha)
            w = alpha * ramp
            cruise = 0.0
        else:
            cruise = (angle - alpha * ramp * ramp) / w
        self._ramp, self._cruise, self._w, self._alpha = ramp, cruise, w, alpha
        self.duration_s = 2.0 * ramp + cruise
        self.end = _State(x, y, theta0 + angle_rad, 0.0, 0.0)

    def at(self, tau: float) -> tuple[float, float, float, float, float, float, float]:
        """Return x_c, y_c, theta, v, omega, v_dot, omega_dot at ``tau`` into the piece."""
        r, c, w, a = self._ramp, self._cruise, self._w, self._alpha
        tau = min(max(tau, 0.0), self.duration_s)
        if tau <= r:
            angle, omega, alpha = 0.5 * a * tau * tau, a * tau, a
        elif tau <= r + c:
            angle, omega, alpha = 0.5 * a * r * r + w * (tau - r), w, 0.0
        else:
            rest = self.duration_s - tau
            angle = a * r * r + w * c - 0.5 * a * rest * rest
            omega, alpha = a * rest, -a
        s = self.sign
        return self.x, self.y, self.theta0 + s * angle, 0.0, s * omega, 0.0, s * alpha

    def at_many(self, taus: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return :meth:`at` of each of ``taus``, as 7 arrays."""
        values = np.array([self.at(float(tau)) for tau in taus], dtype=float).reshape(-1, 7)
        return tuple(values.T)


class _SegmentPiece:
    """
    One direction of travel along a spline: geometry, speed profile, sign of v.

    ``points`` shape (N, 2) in the direction of travel; ``start`` the state to leave from (its
    point is ``points[0]``); ``end_heading`` the travel direction at the end [rad] or None.
    ``profile``: build the speed profile now (else :meth:`build_profile` later: a corridor
    check looks at the geometry first).  ``stop_decel_mps2``: the slow-down into the end when
    it is a corner stop [m/s^2] (``None``: the limits').
    """

    def __init__(self, points: np.ndarray, sign: float, start: _State,
                 end_tangent: float | None, limits: PathLimits, profile: bool = True,
                 stop_decel_mps2: float | None = None) -> None:
        from scipy.interpolate import make_interp_spline

        self.sign = sign
        self._start_speed = abs(start.v)
        self._limits = limits
        self._stop_decel_mps2 = stop_decel_mps2
        chords = np.hypot(*np.diff(points, axis=0).T)
        knots = np.concatenate([[0.0], np.cumsum(chords)])
        # the travel direction at the start: the heading forwards, opposite when reversing
        phi0 = start.theta if sign > 0 else start.theta + math.pi
        t0 = np.array([math.cos(phi0), math.sin(phi0)])
        # signed curvature of the travel direction: theta_dot = kappa_travel * |v|
        kappa0 = start.kappa
        n0 = np.array([-t0[1], t0[0]])
        bc_start = [(1, t0), (2, kappa0 * n0)]
        if end_tangent is not None:
            bc_end = [(1, np.array([math.cos(end_tangent), math.sin(end_tangent)])),
                      (2, np.zeros(2))]
        else:
            bc_end = [(2, np.zeros(2)), (3, np.zeros(2))]
        self._knots = knots
        self._spline = make_interp_spline(knots, points, k=5, bc_type=(bc_start, bc_end))
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self._d3 = self._spline.derivative(3)
        n = max(50, int(knots[-1] * _TABLE_POINTS_PER_M))
        u = np.linspace(0.0, knots[-1], n)
        speed = np.hypot(*self._d1(u).T)
        if np.min(speed) < 1e-6:
            raise TrajectoryError('path: the spline through the points stalls (points too '
                                  'close together or doubling back)')
        arclen = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
        self._u_table, self._s_table = u, arclen
        self.length_m = float(arclen[-1])
        x_end, y_end, phi_end, _, _ = self._geometry(self.length_m)
        theta_end = phi_end if sign > 0 else phi_end + math.pi
        self.end = _State(x_end, y_end, theta_end, 0.0, 0.0)
        self.duration_s = math.nan
        if profile:
            self.build_profile()

    def build_profile(self) -> None:
        """Build the speed profile (module docstring, Speed) and the duration."""
        self._profile(self._start_speed, self._limits)

    def corridor_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return points of the curve every :data:`GRID_STEP_M` or less, and their intervals.

        Shapes (M, 2) [m] and (M,): the interval ``j`` of the spline's knots (between input
        points ``j`` and ``j + 1``) each point lies on.
        """
        cells = max(1, math.ceil(self.length_m / GRID_STEP_M))
        s = np.linspace(0.0, self.length_m, cells + 1)
        u = np.interp(s, self._s_table, self._u_table)
        interval = np.clip(np.searchsorted(self._knots, u, side='right') - 1, 0,
                           len(self._knots) - 2)
        return np.asarray(self._spline(u)), interval

    def _geometry_many(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return x, y, travel direction phi, curvature kappa, dkappa/ds at arc lengths s."""
        u = np.interp(s, self._s_table, self._u_table)
        xy = self._spline(u)
        dx, dy = self._d1(u).T
        ddx, ddy = self._d2(u).T
        dddx, dddy = self._d3(u).T
        speed2 = dx * dx + dy * dy
        speed = np.sqrt(speed2)
        cross = dx * ddy - dy * ddx
        kappa = cross / (speed2 * speed)
        dcross = dx * dddy - dy * dddx
        dspeed = (dx * ddx + dy * ddy) / speed
        dkappa_ds = (dcross * speed - 3.0 * cross * dspeed) / (speed2 * speed2) / speed
        return xy[..., 0], xy[..., 1], np.arctan2(dy, dx), kappa, dkappa_ds

    def _geometry(self, s: float) -> tuple[float, float, float, float, float]:
        """Return x, y, travel direction phi, curvature kappa and dkappa/ds at arc length s."""
        x, y, phi, kappa, dkappa = self._geometry_many(np.array([s]))
        return float(x[0]), float(y[0]), float(phi[0]), float(kappa[0]), float(dkappa[0])

    def _profile(self, v_start: float, limits: PathLimits) -> None:
        """Build the speed profile (module docstring): |v| on the s grid, then the times."""
        cells = max(1, math.ceil(self.length_m / GRID_STEP_M))
        s = np.linspace(0.0, self.length_m, cells + 1)
        ds = self.length_m / cells
        _, _, _, kappa, dkappa = self._geometry_many(s)
        v_max = limits.speed_mps if self.sign > 0 else limits.reverse_speed_mps
        ak = np.maximum(np.abs(kappa), 1e-12)
        adk = np.maximum(np.abs(dkappa), 1e-12)
        v_lim = np.minimum.reduce([
            np.full(len(s), v_max), limits.omega_radps / ak,
            np.sqrt(limits.centripetal_mps2 / ak), np.sqrt(0.5 * limits.alpha_radps2 / adk)])
        # per cell: the kappa * v_dot term of omega_dot kept under half of alpha
        k_cell = np.maximum(ak[:-1], ak[1:])
        accel = np.minimum(limits.accel_mps2, 0.5 * limits.alpha_radps2 / k_cell)
        decel = np.minimum(limits.decel_mps2, 0.5 * limits.alpha_radps2 / k_cell)
        if self._stop_decel_mps2 is not None:
            decel = np.minimum(decel, self._stop_decel_mps2)
        v = v_lim.copy()
        v[-1] = 0.0
        two_d_ds = (2.0 * ds * decel).tolist()
        vl = v.tolist()
        for i in range(cells - 1, -1, -1):
            vl[i] = min(vl[i], math.sqrt(vl[i + 1] ** 2 + two_d_ds[i]))
        v = np.array(vl)
        # the start speed is given (a join); when it is above what the backward pass allows,
        # brake at the linear limit from it (the curvature limits yield there, not v's
        # continuity)
        fwd = v.tolist()
        fwd[0] = v_start
        two_a_ds = (2.0 * ds * accel).tolist()
        two_dmax_ds = 2.0 * ds * limits.decel_mps2
        for i in range(cells):
            up = math.sqrt(fwd[i] ** 2 + two_a_ds[i])
            down = math.sqrt(max(fwd[i] ** 2 - two_dmax_ds, 0.0))
            fwd[i + 1] = min(max(fwd[i + 1], down), up)
        fwd[-1] = 0.0
        v_fwd = np.array(fwd)
        total = v_fwd[:-1] + v_fwd[1:]
        if np.any(total <= 0.0):
            raise TrajectoryError('path: the speed profile stalls (limits too small)')
        dt = 2.0 * ds / total
        self._s = s
        self._ds = ds
        self._v = v_fwd
        self._t = np.concatenate([[0.0], np.cumsum(dt)])
        self._a = (v_fwd[1:] ** 2 - v_fwd[:-1] ** 2) / (2.0 * ds)
        self.duration_s = float(self._t[-1])

    def at(self, tau: float) -> tuple[float, float, float, float, float, float, float]:
        """Return x_c, y_c, theta, v, omega, v_dot, omega_dot at ``tau`` into the piece."""
        tau = min(max(tau, 0.0), self.duration_s)
        i = min(bisect.bisect_right(self._t, tau) - 1, len(self._a) - 1)
        i = max(i, 0)
        dt = tau - self._t[i]
        a = float(self._a[i])
        speed = max(float(self._v[i]) + a * dt, 0.0)
        s = min(float(self._s[i]) + float(self._v[i]) * dt + 0.5 * a * dt * dt, self.length_m)
        x, y, phi, kappa, dkappa = self._geometry(s)
        theta = phi if self.sign > 0 else phi + math.pi
        omega = kappa * speed
        omega_dot = dkappa * speed * speed + kappa * a
        return x, y, theta, self.sign * speed, omega, self.sign * a, omega_dot

    def at_many(self, taus: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return :meth:`at` of each of ``taus`` (shape (N,)), as 7 arrays, vectorised."""
        tau = np.minimum(np.maximum(np.asarray(taus, dtype=float), 0.0), self.duration_s)
        i = np.minimum(np.searchsorted(self._t, tau, side='right') - 1, len(self._a) - 1)
        i = np.maximum(i, 0)
        dt = tau - self._t[i]
        a = self._a[i]
        v0 = self._v[i]
        speed = np.maximum(v0 + a * dt, 0.0)
        s = np.minimum(self._s[i] + v0 * dt + 0.5 * a * dt * dt, self.length_m)
        x, y, phi, kappa, dkappa = self._geometry_many(s)
        theta = phi if self.sign > 0 else phi + math.pi
        omega = kappa * speed
        omega_dot = dkappa * speed * speed + kappa * a
        return x, y, theta, self.sign * speed, omega, self.sign * a, omega_dot


_Piece = _TurnPiece | _SegmentPiece


def _chord_signs(pts: np.ndarray, yaws: Sequence[float | None], allow_reverse: bool
                 ) -> list[float]:
    """
    Return the direction (+1 forwards, -1 backwards) of each chord (module docstring).

    A chord whose start pose (else its end pose) has a yaw goes the way that yaw faces; one
    without takes the direction of the chord before, flipped at a cusp.  Vectorised: the
    sign of chord i is that of the last chord j <= i with a yaw (+1 before any), times -1 per
    cusp after j.
    """
    chords = np.diff(pts, axis=0)
    n = len(chords)
    direction = np.arctan2(chords[:, 1], chords[:, 0])
    given = np.array([math.nan if y is None else y for y in yaws], dtype=float)
    yaw = np.where(np.isnan(given[:-1]), given[1:], given[:-1])
    has_yaw = ~np.isnan(yaw)
    by_yaw = np.where(np.cos(yaw - direction) >= 0.0, 1.0, -1.0)
    cusp = np.zeros(n, dtype=bool)
    if n > 1:
        prev, chord = chords[:-1], chords[1:]
        dot = prev[:, 0] * chord[:, 0] + prev[:, 1] * chord[:, 1]
        norms = np.hypot(prev[:, 0], prev[:, 1]) * np.hypot(chord[:, 0], chord[:, 1])
        # a right angle is no cusp, whatever the rounding of its coordinates
        cusp[1:] = dot < (math.cos(CUSP_ANGLE_RAD) - CUSP_MARGIN) * norms
    cusp &= ~has_yaw
    if not allow_reverse:
        cusp[:] = False   # a cusp without yaws is a corner: turned on the spot (corridor)
    flips = np.cumsum(cusp)
    last = np.maximum.accumulate(np.where(has_yaw, np.arange(n), -1))
    base = np.where(last >= 0, by_yaw[np.maximum(last, 0)], 1.0)
    flips_before = np.where(last >= 0, flips[np.maximum(last, 0)], 0)
    signs = base * np.where((flips - flips_before) % 2 == 1, -1.0, 1.0)
    if not allow_reverse and np.any(signs < 0.0):
        i = int(np.argmax(signs < 0.0))
        raise TrajectoryError(f'path: chord {i} is driven backwards and reversing is off')
    return signs.tolist()


class PathReference:
    """
    The reference along a planned path (module docstring); a core ``Trajectory``.

    Parameters
    ----------
    poses:
        The path of C, at least two poses.
    a_m:
        Offset of G ahead of C [m] (the reference is the G point of the virtual platform).
    limits:
        What the reference may ask of the chair.
    start:
        The reference followed now (a replan joins it); ``None``: start at rest at the
        first pose, heading along its yaw or its first chord.
    min_spacing_m:
        Points closer than this to the previous kept one are dropped (a planner's grid).
    allow_reverse:
        Drive chords backwards where the poses face away from them; off: such a path is
        refused (planners that leave the orientations unset), and a cusp of a path without
        yaws is a corner turned on the spot.
    tolerance_m:
        The corridor: the C point of the reference stays this close to the path's polyline
        [m] (module docstring, Corridor).

    Attributes
    ----------
    corridor_m:
        The largest distance of the reference's C point from the path's polyline the build
        measured (every :data:`GRID_STEP_M` along the curves, the join's first leg left out)
        [m]; above ``tolerance_m`` only where no stop could help (module docstring).
    corner_stops:
        How many corners the reference stops at and turns on the spot.

    """

    def __init__(self, poses: Sequence[PathPose], a_m: float, limits: PathLimits,
                 start: Reference | None = None, min_spacing_m: float = 0.25,
                 allow_reverse: bool = True, tolerance_m: float = TOLERANCE_M) -> None:
        check_plan(poses, None if start is None else (float(start.x_c), float(start.y_c)))
        if not min_spacing_m > 0.0:
            raise TrajectoryError('path: min_spacing_m must be > 0')
        if not (tolerance_m > 0.0 and math.isfinite(tolerance_m)):
            raise TrajectoryError(f'path: tolerance_m must be > 0, got {tolerance_m}')
        self.tolerance_m = float(tolerance_m)
        self.corridor_m = 0.0
        self.corner_stops = 0
        self.a_m = float(a_m)
        self.limits = limits
        self.name = 'path'
        self.poses = tuple(poses)
        pts = np.array([(p.x, p.y) for p in poses], dtype=float)
        self.points_xy = pts
        yaws: list[float | None] = [p.yaw for p in poses]
        state, pieces, pts, yaws = self._join(pts, yaws, start, allow_reverse)
        pts, yaws = self._drop_duplicates(pts, yaws)
        if len(pts) < 2:
            raise TrajectoryError('path: fewer than 2 distinct points left to follow')
        signs = _chord_signs(pts, yaws, allow_reverse)
        for first, last in self._runs(signs):
            seg_pts = pts[first:last + 2]
            sign = signs[first]
            end_yaw = yaws[last + 1]
            end_tangent = None
            if end_yaw is not None:
                end_tangent = end_yaw if sign > 0 else end_yaw + math.pi
            state = self._add_segment(pieces, seg_pts, sign, state, end_tangent,
                                      min_spacing_m)
        self.pieces: tuple[_Piece, ...] = tuple(pieces)
        self.start_times: list[float] = []
        t = 0.0
        for piece in self.pieces:
            self.start_times.append(t)
            t += piece.duration_s
        self.duration_s = t
        self.end_state = state

    # -- building --------------------------------------------------------------------------

    @staticmethod
    def _drop_duplicates(pts: np.ndarray, yaws: list[float | None]
                         ) -> tuple[np.ndarray, list[float | None]]:
        xy = pts.tolist()  # plain floats: the same arithmetic, faster
        keep = [0]
        kx, ky = xy[0]
        for i in range(1, len(xy)):
            x, y = xy[i]
            if math.hypot(x - kx, y - ky) > 1e-6:
                keep.append(i)
                kx, ky = x, y
        return pts[keep], [yaws[i] for i in keep]

    @staticmethod
    def _runs(signs: list[float]) -> list[tuple[int, int]]:
        """Return (first, last) chord index of each run of one sign."""
        runs = []
        first = 0
        for i in range(1, len(signs)):
            if signs[i] != signs[first]:
                runs.append((first, i - 1))
                first = i
        runs.append((first, len(signs) - 1))
        return runs

    def _join(self, pts: np.ndarray, yaws: list[float | None], start: Reference | None,
              allow_reverse: bool
              ) -> tuple[_State, list[_Piece], np.ndarray, list[float | None]]:
        """
        Return the start state, the pieces before the path, and the points and yaws to follow.

        From rest at the first pose without ``start``; else from ``start`` (module docstring),
        first braking along its arc when the new path runs the other way.
        """
        pieces: list[_Piece] = []
        if start is None:
            yaw = yaws[0]
            if yaw is None:
                chord = pts[1] - pts[0]
                yaw = math.atan2(chord[1], chord[0])
            return _State(float(pts[0, 0]), float(pts[0, 1]), yaw, 0.0, 0.0), pieces, pts, yaws
        v0 = float(start.v)
        kappa0 = float(start.omega) / abs(v0) if abs(v0) > REST_SPEED_MPS else 0.0
        state = _State(float(start.x_c), float(start.y_c), float(start.theta), v0, kappa0)
        joined, joined_yaws = self._joined(pts, yaws, state)
        if abs(state.v) > REST_SPEED_MPS:
            signs = _chord_signs(joined, joined_yaws, allow_reverse)
            travel = state.theta if state.v > 0.0 else state.theta + math.pi
            chord = joined[1] - joined[0]
            ahead = math.cos(math.atan2(chord[1], chord[0]) - travel) > 0.0
            if signs[0] * state.v < 0.0 or not ahead:
                # the new path runs the other way: brake to rest along the current arc first
                brake = self._braking_arc(state)
                pieces.append(brake)
                state = brake.end
                joined, joined_yaws = self._joined(pts, yaws, state)
        return state, pieces, joined, joined_yaws

    @classmethod
    def _joined(cls, pts: np.ndarray, yaws: list[float | None], state: _State
                ) -> tuple[np.ndarray, list[float | None]]:
        """Return the points and yaws from ``state``'s point on (module docstring, Joining)."""
        here = np.array([state.x, state.y])
        nearest = cls._nearest_arc(pts, here)
        keep = min(cls._from_arc(pts, nearest + join_distance_m(state.v)), len(pts) - 1)
        rest, yaw_rest = pts[keep:], yaws[keep:]
        if math.hypot(*(rest[0] - here)) < 0.5 * JOIN_MIN_M and len(rest) > 1:
            rest, yaw_rest = rest[1:], yaw_rest[1:]
        # the join point's yaw is left open: the direction comes from the new path's poses
        return np.vstack([here[None, :], rest]), [None] + list(yaw_rest)

    def _braking_arc(self, state: _State) -> _SegmentPiece:
        """Return a piece that brakes from ``state`` to rest along its constant-curvature arc."""
        speed = abs(state.v)
        length = max(speed * speed / (2.0 * self.limits.decel_mps2), 2.0 * GRID_STEP_M)
        sign = 1.0 if state.v > 0.0 else -1.0
        phi = state.theta if sign > 0 else state.theta + math.pi
        k = state.kappa
        s = np.linspace(0.0, length, 8)
        if abs(k) > 1e-9:
            xs = state.x + (np.sin(phi + k * s) - math.sin(phi)) / k
            ys = state.y - (np.cos(phi + k * s) - math.cos(phi)) / k
        else:
            xs = state.x + s * math.cos(phi)
            ys = state.y + s * math.sin(phi)
        return _SegmentPiece(np.column_stack([xs, ys]), sign, state, phi + k * length,
                             self.limits)

    @staticmethod
    def _nearest_arc(pts: np.ndarray, point: np.ndarray) -> float:
        """Return the arc length [m] along the polyline of its point nearest ``point``."""
        best, best_d = 0.0, math.inf
        s0 = 0.0
        for a, b in zip(pts[:-1], pts[1:]):
            ab = b - a
            length = math.hypot(*ab)
            f = 0.0 if length == 0.0 else min(max(float(np.dot(point - a, ab)) / length ** 2,
                                                  0.0), 1.0)
            d = math.hypot(*(a + f * ab - point))
            if d < best_d:
                best, best_d = s0 + f * length, d
            s0 += length
        return best

    @staticmethod
    def _from_arc(pts: np.ndarray, arc_m: float) -> int:
        """Return the index of the first point at least ``arc_m`` along the polyline."""
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        return int(np.searchsorted(s, arc_m, side='left'))

    def _add_segment(self, pieces: list[_Piece], pts: np.ndarray, sign: float, state: _State,
                     end_tangent: float | None, min_spacing_m: float) -> _State:
        """
        Append the pieces of one segment leaving from ``state``; return its end state.

        The corridor (module docstring): the spline through the kept points is checked
        against the segment's polyline; where it strays too far, it is cut at the sharpest
        kept corner near there (a stop and a turn on the spot), or it leaves from rest along
        its first chord, or it ends along its last chord and turns on the spot to the end yaw.
        """
        kept = simplify(pts, self.tolerance_m, min_spacing_m)
        angles = turning_angles(pts[kept])
        last = len(kept) - 1
        first = 0
        end_along_chord = False
        while True:
            end = last
            turn_first = first > 0
            while True:
                tangent = end_tangent if end == last and not end_along_chord else None
                if end < last or end_along_chord:
                    chord = pts[kept[end]] - pts[kept[end - 1]]
                    tangent = math.atan2(chord[1], chord[0])
                built, segment = self._sub_segment(pts[kept[first:end + 1]], sign, state,
                                                   tangent, turn_first, end < last)
                samples, intervals = segment.corridor_samples()
                excess = interval_excess(samples, intervals, pts, kept[first:end + 1])
                if first == 0 and abs(state.v) > REST_SPEED_MPS:
                    excess[0] = 0.0   # the join's first leg: it leaves as the chair moves
                bad = np.nonzero(excess > ROUNDING_FRACTION * self.tolerance_m)[0]
                if len(bad) == 0:
                    break
                j = int(bad[0])
                at_rest = abs(state.v) <= REST_SPEED_MPS
                if j == 0 and at_rest and not turn_first:
                    turn_first = True
                    continue
                near = [v for v in range(max(j - 1, 1), min(j + 3, end - first))
                        if angles[first + v] > 0.0]
                if (end == last and end_tangent is not None and not end_along_chord
                        and (int(bad[-1]) == len(excess) - 1 or not near)):
                    end_along_chord = True
                    continue
                if not near:
                    break   # nothing left to cut: kept as it is (corridor_m says so)
                end = first + max(near, key=lambda v: angles[first + v])
            segment.build_profile()
            pieces.extend(built)
            self.corridor_m = max(self.corridor_m, float(np.max(excess, initial=0.0)))
            state = segment.end
            if end == last:
                break
            self.corner_stops += 1
            first = end
        if end_along_chord and end_tangent is not None:
            theta = end_tangent if sign > 0 else end_tangent + math.pi
            turn = wrap_angle(theta - state.theta)
            if abs(turn) > MIN_TURN_RAD:
                piece = _TurnPiece(state.x, state.y, state.theta, turn, self.limits)
                pieces.append(piece)
                state = piece.end
        return state

    def _sub_segment(self, pts: np.ndarray, sign: float, state: _State,
                     end_tangent: float | None, turn_first: bool, corner_stop: bool
                     ) -> tuple[list[_Piece], _SegmentPiece]:
        """
        Return the pieces along ``pts`` from ``state`` (a turn on the spot first, maybe).

        From rest the reference first turns on the spot to the first chord when it is more
        than :data:`TURN_THRESHOLD_RAD` off, or at all (``turn_first``); into a corner stop
        (``corner_stop``) it slows down at :data:`CORNER_DECEL_FRACTION` of the limit.  The
        segment's speed profile is left to build (:meth:`_SegmentPiece.build_profile`).
        """
        built: list[_Piece] = []
        chord = pts[1] - pts[0]
        phi_wanted = math.atan2(chord[1], chord[0])
        if abs(state.v) <= REST_SPEED_MPS:
            phi_now = state.theta if sign > 0 else state.theta + math.pi
            turn = wrap_angle(phi_wanted - phi_now)
            threshold = MIN_TURN_RAD if turn_first else TURN_THRESHOLD_RAD
            if abs(turn) > threshold:
                piece = _TurnPiece(state.x, state.y, state.theta, turn, self.limits)
                built.append(piece)
                state = piece.end
        pts = pts.copy()
        pts[0] = (state.x, state.y)
        stop_decel = CORNER_DECEL_FRACTION * self.limits.decel_mps2 if corner_stop else None
        segment = _SegmentPiece(pts, sign, state, end_tangent, self.limits, profile=False,
                                stop_decel_mps2=stop_decel)
        built.append(segment)
        return built, segment

    # -- sampling --------------------------------------------------------------------------

    def sample(self, t: float) -> Reference:
        """Return the reference at ``t`` [s]; before 0 the start, after the end held at rest."""
        if t >= self.duration_s:
            end = self.end_state
            x, y = g_from_c(end.x, end.y, end.theta, self.a_m)
            return Reference(t, x, y, wrap_angle(end.theta), 0.0, 0.0, 0.0, 0.0, end.x, end.y)
        tc = max(t, 0.0)
        i = bisect.bisect_right(self.start_times, tc) - 1
        x_c, y_c, theta, v, w, v_dot, w_dot = self.pieces[i].at(tc - self.start_times[i])
        x, y = g_from_c(x_c, y_c, theta, self.a_m)
        return Reference(t, x, y, wrap_angle(theta), v, w, v_dot, w_dot, x_c, y_c)

    def sample_many(self, times: Sequence[float]) -> list[Reference]:
        """
        Return :meth:`sample` at each of ``times`` [s], vectorised piece by piece.

        Equal to :meth:`sample` to rounding (the C point and the heading to within 1e-12);
        for many samples at once (``reference_path``), some hundred times as fast.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        out: list[Reference | None] = [None] * len(t)
        moving = t < self.duration_s
        tc = np.maximum(t, 0.0)
        index = np.searchsorted(self.start_times, tc, side='right') - 1
        for k in np.unique(index[moving]):
            chosen = np.nonzero(moving & (index == k))[0]
            x_c, y_c, theta, v, w, v_dot, w_dot = self.pieces[int(k)].at_many(
                tc[chosen] - self.start_times[int(k)])
            x = x_c + self.a_m * np.cos(theta)
            y = y_c + self.a_m * np.sin(theta)
            heading = wrap_angles(theta)
            for j, row in zip(chosen.tolist(), zip(x.tolist(), y.tolist(), heading.tolist(),
                                                   v.tolist(), w.tolist(), v_dot.tolist(),
                                                   w_dot.tolist(), x_c.tolist(),
                                                   y_c.tolist())):
                out[j] = Reference(float(t[j]), *row)
        for j in np.nonzero(~moving)[0].tolist():
            out[j] = self.sample(float(t[j]))
        return [ref for ref in out if ref is not None]


def limits_from_values(values: Any) -> PathLimits:
    """Return the :class:`PathLimits` of a resolved ``trajectory_publisher`` map."""
    return PathLimits(
        speed_mps=values['path.speed_mps'], reverse_speed_mps=values['path.reverse_speed_mps'],
        accel_mps2=values['path.max_acceleration'], decel_mps2=values['path.max_deceleration'],
        omega_radps=values['path.max_angular_velocity'],
        alpha_radps2=values['path.max_angular_acceleration'],
        centripetal_mps2=values['path.max_centripetal_acceleration'])


__all__ = ['JOIN_MIN_M', 'JOIN_TIME_S', 'MAX_PLAN_EXTENT_M', 'MAX_PLAN_LENGTH_M',
           'MAX_PLAN_POSES', 'PathLimits', 'PathPose', 'PathReference', 'PlanError',
           'check_plan', 'check_plan_size', 'join_distance_m', 'limits_from_values',
           'load_waypoints', 'polyline_distance', 'poses_from_orientations',
           'poses_from_points', 'transform_poses']

"""
Planar geometry of the platform: angle wrapping, the C and G points, exact arc integration.

C is the mid-point of the driving-wheel axle (``base_link``); G, the gravity centre, lies at
distance ``a`` ahead of C on the platform x axis: ``G = C + a (cos theta, sin theta)``.
All angles in radians, lengths in metres, ENU world frame (REP 103).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

TWO_PI = 2.0 * math.pi
#: Largest accepted distance of a quaternion's norm from 1 (float32 rounding, sloppy sources);
#: further, it is no rotation (an all-zero quaternion, never set, is not heading 0).
QUATERNION_NORM_TOLERANCE = 0.01
#: Below this turn in one step the arc step takes its series, ``sin(d)/d`` and ``(1 - cos d)/d``
#: to second order (the closed form loses digits to cancellation there) [rad].
ARC_SERIES_RAD = 1e-6


class Pose(NamedTuple):
    """Planar pose: position [m] and heading [rad] of a point of the platform."""

    x: float
    y: float
    theta: float


def wrap_angle(angle_rad: float) -> float:
    """
    Wrap an angle [rad] to [-pi, pi).

    The one wrap of the package (the controller, the references, the CAN bridge's odometry);
    :func:`wrap_angles` is the same for arrays.
    """
    return (angle_rad + math.pi) % TWO_PI - math.pi


def wrap_angles(angles_rad: Any) -> np.ndarray:
    """Return :func:`wrap_angle` of each of ``angles_rad`` [rad] (the same formula), an array."""
    return (np.asarray(angles_rad, dtype=float) + math.pi) % TWO_PI - math.pi


def g_from_c(x_c: float, y_c: float, theta: float, a_m: float) -> tuple[float, float]:
    """Return the position of G [m] from the pose of C and the offset ``a_m``."""
    return x_c + a_m * math.cos(theta), y_c + a_m * math.sin(theta)


def c_from_g(x_g: float, y_g: float, theta: float, a_m: float) -> tuple[float, float]:
    """Return the position of C [m] from the pose of G and the offset ``a_m``."""
    return x_g - a_m * math.cos(theta), y_g - a_m * math.sin(theta)


def error_in_body_frame(x_ref: float, y_ref: float, x: float, y: float, theta: float
                        ) -> tuple[float, float]:
    """
    Rotate the world-frame position error into the platform frame (the paper's eq. 10).

    Returns ``(x_e, y_e)`` [m]: ``R(theta)^T [x_ref - x, y_ref - y]``.
    """
    dx = x_ref - x
    dy = y_ref - y
    c = math.cos(theta)
    s = math.sin(theta)
    return c * dx + s * dy, -s * dx + c * dy


def integrate_arc(x: float, y: float, theta: float, v_mps: float, omega_radps: float,
                  dt_s: float) -> tuple[float, float, float]:
    """
    Move a unicycle exactly along the arc of constant ``v_mps`` and ``omega_radps`` for ``dt_s``.

    Exact for constant velocities (no Euler error on circles); falls back to the second-order
    series when ``|omega dt|`` is below :data:`ARC_SERIES_RAD`.  The one arc step of the
    package (:func:`arc_step` is this over a unit time, :func:`integrate_arcs` for arrays).
    """
    dtheta = omega_radps * dt_s
    if abs(dtheta) < ARC_SERIES_RAD:
        # sin(d)/d and (1-cos d)/d to second order
        mid = theta + 0.5 * dtheta
        ds = v_mps * dt_s * (1.0 - dtheta * dtheta / 24.0)
        return x + ds * math.cos(mid), y + ds * math.sin(mid), theta + dtheta
    radius = v_mps / omega_radps
    new_theta = theta + dtheta
    return (x + radius * (math.sin(new_theta) - math.sin(theta)),
            y - radius * (math.cos(new_theta) - math.cos(theta)),
            new_theta)


def arc_step(x_m: float, y_m: float, theta_rad: float, ds_m: float, dtheta_rad: float
             ) -> tuple[float, float, float]:
    """
    Move a pose along the arc of length ``ds_m`` [m] that turns by ``dtheta_rad`` [rad].

    :func:`integrate_arc` with ``v = ds``, ``omega = dtheta`` over 1 s (the same arithmetic:
    exact for constant curvature, the series below :data:`ARC_SERIES_RAD`).

    Returns
    -------
    tuple of float
        The new (x [m], y [m], theta [rad]), theta not wrapped.

    """
    return integrate_arc(x_m, y_m, theta_rad, ds_m, dtheta_rad, 1.0)


def integrate_arcs(x: Any, y: Any, theta: Any, v: Any, w: Any, dt: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`integrate_arc` (same branches, same formulas), numpy arrays."""
    dtheta = w * dt
    small = np.abs(dtheta) < ARC_SERIES_RAD
    mid = theta + 0.5 * dtheta
    ds = v * dt * (1.0 - dtheta * dtheta / 24.0)
    new_theta = theta + dtheta
    with np.errstate(divide='ignore', invalid='ignore'):
        radius = v / w
        x_arc = x + radius * (np.sin(new_theta) - np.sin(theta))
        y_arc = y - radius * (np.cos(new_theta) - np.cos(theta))
    return (np.where(small, x + ds * np.cos(mid), x_arc),
            np.where(small, y + ds * np.sin(mid), y_arc), new_theta)

"""
Encoder odometry: pose of the axle mid-point C from wheel angle increments.

Between two encoder readings the wheels are assumed to turn at constant speed, so C moves on a
circular arc; the arc is integrated exactly (not by Euler steps), by the package's one arc step
(:func:`wheelchair_control.core.geometry.arc_step`).  The covariance follows the
usual differential-drive error model: wheel travel noise proportional to the travelled distance
(``k_left``, ``k_right`` [m]), propagated through the motion Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from wheelchair_control.core.geometry import arc_step, wrap_angle


@dataclass(frozen=True)
class OdometryNoise:
    """
    Wheel-travel noise model.

    Attributes
    ----------
    k_wheel_m:
        Variance of a wheel's travel per metre travelled [m^2/m]: var(ds) = k |ds|.
    min_twist_variance:
        Floor of the twist variances [(m/s)^2, (rad/s)^2] so that a filter never sees zero.

    """

    k_wheel_m: float = 1e-4
    min_twist_variance: float = 1e-6


@dataclass
class OdometryState:
    """
    Pose, twist and their covariances.

    Attributes
    ----------
    x_m, y_m, theta_rad:
        Pose of C in the odom frame [m, m, rad]; theta wrapped to [-pi, pi)
        (:func:`~wheelchair_control.core.geometry.wrap_angle`).
    v_m_s, omega_rad_s:
        Body velocity over the last update [m/s, rad/s].
    pose_covariance:
        3x3 covariance of (x, y, theta).
    twist_covariance:
        2x2 covariance of (v, omega).

    """

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0
    v_m_s: float = 0.0
    omega_rad_s: float = 0.0
    pose_covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    twist_covariance: np.ndarray = field(default_factory=lambda: np.eye(2) * 1e-6)


class EncoderOdometry:
    """
    Integrate wheel angle increments into the pose of C.

    Parameters
    ----------
    left_wheel_radius_m, right_wheel_radius_m, wheel_separation_m:
        Geometry [m].
    noise:
        Error model of the covariances.

    """

    def __init__(self, left_wheel_radius_m: float, right_wheel_radius_m: float,
                 wheel_separation_m: float, noise: OdometryNoise | None = None) -> None:
        self.left_wheel_radius_m = left_wheel_radius_m
        self.right_wheel_radius_m = right_wheel_radius_m
        self.wheel_separation_m = wheel_separation_m
        self.noise = noise or OdometryNoise()
        self.state = OdometryState()
        self._theta_unwrapped = 0.0

    def reset(self) -> None:
        """Return to the origin with zero covariance."""
        self.state = OdometryState()
        self._theta_unwrapped = 0.0

    def update(self, dphi_left_rad: float, dphi_right_rad: float, dt_s: float,
               wheel_rates_radps: tuple[float, float] | None = None) -> OdometryState:
        """
        Advance by one pair of wheel angle increments.

        Parameters
        ----------
        dphi_left_rad, dphi_right_rad:
            Wheel rotation since the last update [rad], positive forward.
        dt_s:
            Time since the last update [s]; the twist is not updated when ``dt_s <= 0``.
        wheel_rates_radps:
            The drives' own velocity measurements (0x606C) of the left and right wheel
            [rad/s]; when given, the twist comes from them instead of increments over
            ``dt_s`` (which carries the jitter of frame reception).

        """
        ds_left = dphi_left_rad * self.left_wheel_radius_m
        ds_right = dphi_right_rad * self.right_wheel_radius_m
        b = self.wheel_separation_m
        ds = 0.5 * (ds_left + ds_right)
        dtheta = (ds_right - ds_left) / b
        st = self.state
        theta0 = self._theta_unwrapped
        x, y, theta = arc_step(st.x_m, st.y_m, theta0, ds, dtheta)
        # Covariance: mid-angle linearisation of the arc (first order in dtheta).
        mid = theta0 + 0.5 * dtheta
        c, s = math.cos(mid), math.sin(mid)
        jac_pose = np.array([[1.0, 0.0, -ds * s], [0.0, 1.0, ds * c], [0.0, 0.0, 1.0]])
        jac_wheels = np.array([[0.5 * c - ds * s / (2 * b), 0.5 * c + ds * s / (2 * b)],
                               [0.5 * s + ds * c / (2 * b), 0.5 * s - ds * c / (2 * b)],
                               [-1.0 / b, 1.0 / b]])
        k = self.noise.k_wheel_m
        wheel_cov = np.diag([k * abs(ds_left), k * abs(ds_right)])
        pose_cov = (jac_pose @ st.pose_covariance @ jac_pose.T
                    + jac_wheels @ wheel_cov @ jac_wheels.T)
        twist_cov = st.twist_covariance
        v, omega = st.v_m_s, st.omega_rad_s
        if wheel_rates_radps is not None:
            rate_left = wheel_rates_radps[0] * self.left_wheel_radius_m
            rate_right = wheel_rates_radps[1] * self.right_wheel_radius_m
            v, omega = 0.5 * (rate_left + rate_right), (rate_right - rate_left) / b
        elif dt_s > 0.0:
            v, omega = ds / dt_s, dtheta / dt_s
        if dt_s > 0.0:
            jac_twist = np.array([[0.5, 0.5], [-1.0 / b, 1.0 / b]]) / dt_s
            floor = self.noise.min_twist_variance
            twist_cov = jac_twist @ wheel_cov @ jac_twist.T + np.eye(2) * floor
        self._theta_unwrapped = theta
        self.state = OdometryState(x, y, wrap_angle(theta), v, omega, pose_cov, twist_cov)
        return self.state

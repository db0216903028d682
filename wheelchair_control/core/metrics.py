"""
Tracking metrics: the paper's MSEs and the user's comfort.

All take time series as numpy arrays of one sample per control step.  The paper's MSEs are in
the global frame between the reference G point and the platform's G point, over every sample
of the run (section 4.1.1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import math

import numpy as np

#: Position error under which a run counts as converged [m].
CONVERGED_POSITION_M = 0.05
#: Heading error under which a run counts as converged [rad].
CONVERGED_HEADING_RAD = 0.05


@dataclass(frozen=True)
class TrackingMetrics:
    """
    Figures of one run.

    ``mse_x, mse_y`` [m^2], ``mse_theta`` [rad^2]; ``max_lateral_error`` [m] (across the
    reference heading); ``rms_accel`` (v_dot [m/s^2], omega_dot [rad/s^2]); ``rms_jerk``
    ([m/s^3], [rad/s^3]); ``time_to_converge_s`` (NaN if it never settles);
    ``final_pose_error`` (x_e, y_e, theta_e of the last sample, platform frame).
    """

    mse_x: float
    mse_y: float
    mse_theta: float
    max_lateral_error: float
    rms_accel: tuple[float, float]
    rms_jerk: tuple[float, float]
    time_to_converge_s: float
    final_pose_error: tuple[float, float, float]
    samples: int

    def as_dict(self) -> dict:
        """Return the metrics as plain JSON-friendly values."""
        out = asdict(self)
        out['rms_accel'] = list(self.rms_accel)
        out['rms_jerk'] = list(self.rms_jerk)
        out['final_pose_error'] = list(self.final_pose_error)
        return out


def wrap(angles: np.ndarray) -> np.ndarray:
    """Wrap angles [rad] to [-pi, pi)."""
    return (angles + np.pi) % (2.0 * np.pi) - np.pi


def tracking_metrics(t: np.ndarray, ref_xy_theta: np.ndarray, g_xy_theta: np.ndarray,
                     accel: np.ndarray) -> TrackingMetrics:
    """
    Compute :class:`TrackingMetrics`.

    Parameters
    ----------
    t:
        Sample times [s], shape (M,).
    ref_xy_theta:
        Reference G pose per sample, shape (M, 3).
    g_xy_theta:
        Platform G pose per sample, shape (M, 3).
    accel:
        Commanded accelerations per sample, shape (M, 2).

    """
    t = np.asarray(t, dtype=float)
    ref = np.asarray(ref_xy_theta, dtype=float)
    g = np.asarray(g_xy_theta, dtype=float)
    accel = np.asarray(accel, dtype=float)
    if len(t) == 0:
        raise ValueError('no samples')
    dx = ref[:, 0] - g[:, 0]
    dy = ref[:, 1] - g[:, 1]
    dth = wrap(ref[:, 2] - g[:, 2])
    lateral = (-np.sin(ref[:, 2]) * (g[:, 0] - ref[:, 0])
               + np.cos(ref[:, 2]) * (g[:, 1] - ref[:, 1]))
    rms_accel = np.sqrt(np.mean(accel ** 2, axis=0))
    if len(t) > 1:
        jerk = np.diff(accel, axis=0) / np.diff(t)[:, None]
        rms_jerk = np.sqrt(np.mean(jerk ** 2, axis=0))
    else:
        rms_jerk = np.zeros(2)
    pos_err = np.hypot(dx, dy)
    outside = (pos_err > CONVERGED_POSITION_M) | (np.abs(dth) > CONVERGED_HEADING_RAD)
    if not outside.any():
        converge = float(t[0])
    elif outside[-1]:
        converge = math.nan
    else:
        last_out = int(np.nonzero(outside)[0][-1])
        converge = float(t[last_out + 1])
    c, s = math.cos(g[-1, 2]), math.sin(g[-1, 2])
    final = (c * dx[-1] + s * dy[-1], -s * dx[-1] + c * dy[-1], float(dth[-1]))
    return TrackingMetrics(
        mse_x=float(np.mean(dx ** 2)), mse_y=float(np.mean(dy ** 2)),
        mse_theta=float(np.mean(dth ** 2)),
        max_lateral_error=float(np.max(np.abs(lateral))),
        rms_accel=(float(rms_accel[0]), float(rms_accel[1])),
        rms_jerk=(float(rms_jerk[0]), float(rms_jerk[1])),
        time_to_converge_s=converge,
        final_pose_error=(float(final[0]), float(final[1]), float(final[2])),
        samples=len(t))

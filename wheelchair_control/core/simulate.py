"""
Closed-loop simulation: a trajectory, a controller and a platform, stepped at a fixed period.

One step at ``t_k = k dt`` (the same order as the nodes in lockstep)::

    reference  = trajectory.sample(t_k)
    measured   = platform.measurement()          pose of C, encoder velocity
    command    = controller.step(dt, measured, reference)
    record (t_k, reference, true pose and G, command, diagnostics)
    platform.step(dt, command)                   -> t_{k+1}
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

import numpy as np

from wheelchair_control.core.controller import TrackingController
from wheelchair_control.core.metrics import tracking_metrics, TrackingMetrics
from wheelchair_control.core.paper_platform import Platform
from wheelchair_control.core.trajectories import Trajectory

#: Columns of :attr:`SimResult.series`, in order.
SERIES_COLUMNS = ('t', 'ref_x', 'ref_y', 'ref_theta', 'ref_v', 'ref_omega',
                  'x_c', 'y_c', 'theta', 'x_g', 'y_g', 'v_enc', 'omega_enc',
                  'v_dot', 'omega_dot', 'x_e', 'y_e', 'theta_e', 'v_target', 'omega_target',
                  'theta_v1', 'theta_v2', 'theta_w1', 'theta_w2', 'v_model', 'omega_model',
                  'v_b_hat', 'omega_b_hat')
COLUMN = {name: i for i, name in enumerate(SERIES_COLUMNS)}


@dataclass
class SimResult:
    """Time series (one row per control step, :data:`SERIES_COLUMNS`) and the run's metrics."""

    series: np.ndarray
    metrics: TrackingMetrics

    def column(self, name: str) -> np.ndarray:
        """Return one column of the series by name."""
        return self.series[:, COLUMN[name]]


def step_count(duration_s: float, dt_s: float) -> int:
    """Return the number of control steps that cover ``[0, duration_s)`` at ``dt_s``."""
    return max(1, int(math.floor(duration_s / dt_s + 1e-9)))


def run_closed_loop(trajectory: Trajectory, controller: TrackingController,
                    platform: Platform, dt_s: float, duration_s: float | None = None,
                    progress: Callable[[int, int], None] | None = None) -> SimResult:
    """
    Run the loop described in the module docstring and return the series and metrics.

    ``duration_s`` defaults to the trajectory's; ``progress(k, n)`` is called now and then.
    """
    a_m = controller.config.a_m
    steps = step_count(trajectory.duration_s if duration_s is None else duration_s, dt_s)
    rows = np.empty((steps, len(SERIES_COLUMNS)))
    every = max(1, steps // 20)
    for k in range(steps):
        t = k * dt_s
        ref = trajectory.sample(t)
        meas = platform.measurement()
        true = platform.true_pose()     # the measured pose, unless it is latent
        cmd, diag = controller.step(dt_s, meas, ref)
        err = diag.error
        rows[k] = (t, ref.x, ref.y, ref.theta, ref.v, ref.omega,
                   true.x, true.y, true.theta,
                   true.x + a_m * math.cos(true.theta), true.y + a_m * math.sin(true.theta),
                   meas.v, meas.omega, cmd.v_dot, cmd.omega_dot,
                   err.x_e, err.y_e, err.theta_e, diag.v_target, diag.omega_target,
                   diag.theta_v[0], diag.theta_v[1], diag.theta_omega[0], diag.theta_omega[1],
                   diag.v_model, diag.omega_model, diag.v_b_hat, diag.omega_b_hat)
        platform.step(dt_s, cmd)
        if progress is not None and (k % every == 0 or k == steps - 1):
            progress(k + 1, steps)
    return SimResult(rows, metrics_of_series(rows))


def metrics_of_series(rows: np.ndarray) -> TrackingMetrics:
    """Compute the metrics of a series laid out as :data:`SERIES_COLUMNS`."""
    c = COLUMN
    return tracking_metrics(rows[:, c['t']],
                            rows[:, [c['ref_x'], c['ref_y'], c['ref_theta']]],
                            rows[:, [c['x_g'], c['y_g'], c['theta']]],
                            rows[:, [c['v_dot'], c['omega_dot']]])

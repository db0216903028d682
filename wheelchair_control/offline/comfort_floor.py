"""
The tracking error no causal controller can remove within a comfort budget.

:mod:`~wheelchair_control.offline.noise_floor` bounds MSE_x and MSE_y by the displacement of
the white bias of the step just taken: a bound for a controller that may command anything.
A controller that cancels the rest of the error in one step needs accelerations of about
``2 e / dt^2`` (2 m/s^2 for 1 cm at dt = 0.1 s); under a bound on its RMS acceleration (the
tuner's ``--max-accel-rms-ratio``) the best it can do is higher.  This module computes that
higher floor on the most favourable plant there is, one that follows acceleration commands at
once (no drive lag, no adaptive law), with the error and its rate known exactly:

- along the path, the error of G is a sampled double integrator in ``v_dot``;
- across it, linearised about the reference (speed ``v``, offset ``a`` of G)::

      e_y' = v theta_e + a omega_e,   theta_e' = omega_e,   omega_e' = omega_dot

  and the bias draw of a step displaces ``(dt v_n)`` along and ``(a dt + v dt^2 / 2) w_n``
  across, and turns the heading by ``dt w_n`` (as in the white floor).

For Gaussian draws the linear-quadratic regulator with full state is the best causal controller
for ``E[e^2] + rho E[u^2]``, so sweeping ``rho`` gives the least mean-square error at each RMS
feedback acceleration.  The budget of the feedback is what the bound leaves after the
reference's own accelerations (RMS values add in squares: the two are uncorrelated).  The
world-frame MSE_x and MSE_y mix the two axes by the reference's heading, as the white floor;
each axis' floor is the white floor's share of it times what the budget costs that axis (its
least MSE within the budget over its least MSE at all).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping, Sequence

import numpy as np

from wheelchair_control.core.config import bias_config
from wheelchair_control.core.simulate import step_count
from wheelchair_control.core.trajectories import Trajectory
from wheelchair_control.offline.errors import TuningError
from wheelchair_control.offline.noise_floor import white_bias_floor

#: Control weights swept: from a regulator that hardly moves to one within 1e-4 of the floor.
RHOS = np.logspace(-14.0, 2.0, 321)


@dataclass(frozen=True)
class AxisFront:
    """
    The least mean-square error of one axis against its RMS feedback acceleration.

    Both per unit standard deviation of the axis' bias draw: ``mse`` [m^2 / unit^2] rising
    and ``accel_rms`` [m/s^2 or rad/s^2 per unit] falling with the control weight.
    """

    mse: np.ndarray
    accel_rms: np.ndarray

    def least_mse(self, accel_budget: float) -> float:
        """Return the least MSE whose RMS feedback acceleration is within ``accel_budget``."""
        within = self.accel_rms <= accel_budget
        if not within.any():
            return math.inf
        return float(self.mse[within].min())


@dataclass(frozen=True)
class ComfortFloor:
    """Floors under MSE_x and MSE_y [m^2] within an acceleration budget, and without one."""

    mse_x: float
    mse_y: float
    white_mse_x: float
    white_mse_y: float

    @property
    def ratio_x(self) -> float:
        """Return the comfort floor over the white floor on MSE_x [-]."""
        return self.mse_x / self.white_mse_x

    @property
    def ratio_y(self) -> float:
        """Return the comfort floor over the white floor on MSE_y [-]."""
        return self.mse_y / self.white_mse_y


def regulator_front(a: np.ndarray, b: np.ndarray, g: np.ndarray,
                    rhos: Sequence[float] = RHOS) -> AxisFront:
    """
    Return the front of ``x+ = a x + b u + g w`` (``w`` white, unit variance), error ``x[0]``.

    For each weight ``rho``: the steady-state regulator of ``E[x0^2] + rho E[u^2]``, its
    closed-loop covariance, and the variance of ``x0`` and the RMS of ``u`` there.
    """
    from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

    q = np.zeros((a.shape[0], a.shape[0]))
    q[0, 0] = 1.0
    noise = g @ g.T
    mse, accel = [], []
    for rho in rhos:
        r = np.array([[rho]])
        p = solve_discrete_are(a, b, q, r)
        k = np.linalg.solve(b.T @ p @ b + r, b.T @ p @ a)
        closed = a - b @ k
        cov = solve_discrete_lyapunov(closed, noise)
        mse.append(float(cov[0, 0]))
        accel.append(math.sqrt(max(float((k @ cov @ k.T)[0, 0]), 0.0)))
    return AxisFront(np.array(mse), np.array(accel))


def longitudinal_model(dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (a, b, g) along the path: state (error, its rate), input v_dot, noise v_n."""
    a = np.array([[1.0, dt_s], [0.0, 1.0]])
    b = np.array([[0.5 * dt_s * dt_s], [dt_s]])
    g = np.array([[dt_s], [0.0]])
    return a, b, g


def lateral_model(dt_s: float, v_mps: float, a_m: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return (a, b, g) across the path: state (e_y, theta_e, omega_e), input omega_dot, noise w_n.

    The exact zero-order-hold discretisation of the module docstring's linear model.
    """
    from scipy.linalg import expm

    cont = np.zeros((4, 4))
    cont[0, 1], cont[0, 2], cont[1, 2], cont[2, 3] = v_mps, a_m, 1.0, 1.0
    disc = expm(cont * dt_s)
    a = disc[:3, :3]
    b = disc[:3, 3:]
    g = np.array([[a_m * dt_s + 0.5 * v_mps * dt_s * dt_s], [dt_s], [0.0]])
    return a, b, g


def comfort_floor(trajectory: Trajectory, platform_values: Mapping[str, Any], dt_s: float,
                  seeds: Sequence[int], max_accel_rms_v: float,
                  max_accel_rms_omega: float) -> ComfortFloor:
    """
    Return the floors under MSE_x and MSE_y for RMS ``v_dot`` and ``omega_dot`` within bounds.

    ``max_accel_rms_v`` [m/s^2] and ``max_accel_rms_omega`` [rad/s^2] bound the whole
    commands, the reference's own accelerations included.  The lateral model is taken at the
    reference's mean speed.  Raises :class:`TuningError` for a bound the reference alone
    breaks.
    """
    white = white_bias_floor(trajectory, platform_values, dt_s, seeds)
    bias = bias_config(platform_values)
    a_m = float(platform_values['geometry.a_m'])
    steps = step_count(trajectory.duration_s, dt_s)
    refs = [trajectory.sample(k * dt_s) for k in range(steps)]
    theta = np.array([r.theta for r in refs])
    v = np.array([r.v for r in refs])
    omega = np.array([r.omega for r in refs])
    ref_v_dot = np.gradient(v, dt_s) if steps > 1 else np.zeros(steps)
    ref_omega_dot = np.gradient(omega, dt_s) if steps > 1 else np.zeros(steps)
    budget_v = max_accel_rms_v ** 2 - float(np.mean(ref_v_dot ** 2))
    budget_omega = max_accel_rms_omega ** 2 - float(np.mean(ref_omega_dot ** 2))
    if budget_v < 0.0 or budget_omega < 0.0:
        raise TuningError('the reference alone accelerates more than the comfort bound')
    sigma_v, sigma_w = bias.std_v_mps, bias.std_omega_radps
    # each axis' floor over its white floor (the front's unbounded end): the white floor's own
    # draws then set the scale, as in noise_floor
    front_along = regulator_front(*longitudinal_model(dt_s))
    front_across = regulator_front(*lateral_model(dt_s, float(np.mean(np.abs(v))), a_m))
    ratio_along = front_along.least_mse(math.sqrt(budget_v) / sigma_v) / front_along.mse.min()
    ratio_across = (front_across.least_mse(math.sqrt(budget_omega) / sigma_w)
                    / front_across.mse.min())
    along = (dt_s * sigma_v) ** 2 * np.ones(steps)
    across = ((a_m * dt_s + 0.5 * v * dt_s * dt_s) * sigma_w) ** 2
    c2, s2 = np.cos(theta) ** 2, np.sin(theta) ** 2

    def mixed(w_along: np.ndarray, w_across: np.ndarray) -> float:
        return float((ratio_along * np.mean(w_along) + ratio_across * np.mean(w_across))
                     / (np.mean(w_along) + np.mean(w_across)))

    return ComfortFloor(white.mse_x * mixed(along * c2, across * s2),
                        white.mse_y * mixed(along * s2, across * c2), white.mse_x, white.mse_y)

"""
The tracking error no causal controller can remove: the white bias of the step just taken.

With the paper's white bias (section 4.1.1: v_b and omega_b drawn afresh every control step),
the pose sampled at ``t_{k+1}`` contains the displacement that step k's draw caused, which no
command computed at ``t_k`` can anticipate.  The error at ``t_{k+1}`` is a part known at
``t_k`` plus that displacement, independent of it, so for any controller::

    E[e_x^2] >= E[d_x^2],   E[e_y^2] >= E[d_y^2]

with, to first order in the step ``dt`` (heading ``theta`` and speed ``v`` of the reference,
``a`` the offset of G; the bias means are predictable, so only the draws' deviations from
them count)::

    d = dt v_n (cos theta, sin theta) + (a dt + v dt^2 / 2) w_n (-sin theta, cos theta)

This module averages ``d_x^2`` and ``d_y^2`` over a reference and the bias draws of seeds: the
floor under MSE_x and MSE_y of a scenario with white bias.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from wheelchair_control.core.bias import BiasKind, BiasProcess
from wheelchair_control.core.config import bias_config
from wheelchair_control.core.simulate import step_count
from wheelchair_control.core.trajectories import Trajectory
from wheelchair_control.offline.errors import TuningError


@dataclass(frozen=True)
class NoiseFloor:
    """Floors under MSE_x and MSE_y [m^2], seed means."""

    mse_x: float
    mse_y: float


def white_bias_floor(trajectory: Trajectory, platform_values: Mapping[str, Any],
                     dt_s: float, seeds: Sequence[int]) -> NoiseFloor:
    """
    Return the floor of the module docstring for a resolved scenario.

    ``platform_values`` (a resolved ``sim_platform`` map) must have white bias; its
    ``geometry.a_m`` is the offset of G.
    """
    config = bias_config(platform_values)
    if config.kind is not BiasKind.WHITE:
        raise TuningError(f'the noise floor is for white bias; got {config.kind.value!r}')
    a_m = float(platform_values['geometry.a_m'])
    steps = step_count(trajectory.duration_s, dt_s)
    refs = [trajectory.sample(k * dt_s) for k in range(steps)]
    theta = np.array([r.theta for r in refs])
    v = np.array([r.v for r in refs])
    lever = a_m * dt_s + 0.5 * v * dt_s * dt_s
    mse_x, mse_y = [], []
    for seed in seeds:
        process = BiasProcess(config, int(seed))
        draws = np.array([process.sample(dt_s) for _ in range(steps)])
        v_n = draws[:, 0] - config.mean_v_mps
        w_n = draws[:, 1] - config.mean_omega_radps
        d_x = dt_s * v_n * np.cos(theta) - lever * w_n * np.sin(theta)
        d_y = dt_s * v_n * np.sin(theta) + lever * w_n * np.cos(theta)
        # the draw of the last step lands after the last sample
        mse_x.append(float(np.mean(d_x[:-1] ** 2)))
        mse_y.append(float(np.mean(d_y[:-1] ** 2)))
    return NoiseFloor(float(np.mean(mse_x)), float(np.mean(mse_y)))

"""
The physical chair model, vectorised: many parameter sets and seeds at once.

:class:`PhysicalPlantBatch` steps the model of
:class:`wheelchair_control.core.physical_platform.PhysicalPlatform` (drives that integrate the
acceleration command into wheel-speed set-points and track them with force-limited PI loops,
rigid-body dynamics with G ``a`` ahead of the axle, rolling resistance, casters, the course,
bias velocities on the motion, quantised noisy encoders) with every state variable a numpy
array of shape ``(C, S)``: C parameter sets by S seeds.  The arithmetic is the core model's,
term by term and in the same order, so that one lane gives the numbers of the core class to
rounding (tested); the encoder noise and bias draws come from the same generators (encoder
noise: ``default_rng(seed)``, two draws per control step, left then right; bias:
:class:`~wheelchair_control.core.bias.BiasProcess` of ``seed + 1``).

Any field of :class:`~wheelchair_control.core.physical_platform.PhysicalConfig` that is a
number may be replaced by an array broadcastable to ``(C, S)``
(:meth:`PhysicalPlantBatch.with_values`): identification varies the drive's gains and time
constants across C, the batch simulator the controller's gains.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import Any, Mapping, Sequence

import numpy as np

from wheelchair_control.core.bias import BiasProcess
from wheelchair_control.core.config import physical_config
from wheelchair_control.core.geometry import integrate_arcs
from wheelchair_control.core.physical_platform import (GRAVITY_MPS2, INCLINE_KNOTS,
                                                       PhysicalConfig)

#: Smoothing speeds of Coulomb friction, as the core model's [m/s], [rad/s].
_COULOMB_SMOOTH_MPS = 0.02
_COULOMB_SMOOTH_RADPS = 0.05

#: Numeric fields of :class:`PhysicalConfig` that may vary across a batch.
ARRAY_FIELDS = tuple(f.name for f in fields(PhysicalConfig)
                     if f.name not in ('course', 'bias', 'encoder_counts_per_rev',
                                       'substep_s'))


def course_slopes(course: str, distance_m: np.ndarray) -> np.ndarray | float:
    """Vectorised :func:`wheelchair_control.core.physical_platform.course_slope`."""
    if course != 'incline':
        return 0.0
    knots = INCLINE_KNOTS
    i = np.searchsorted(knots[:, 0], distance_m, side='right') - 1
    i = np.minimum(np.maximum(i, 0), len(knots) - 2)
    s0, h0 = knots[i, 0], knots[i, 1]
    s1, h1 = knots[i + 1, 0], knots[i + 1, 1]
    return (h1 - h0) / (s1 - s0)


@dataclass
class PhysicalState:
    """The model's state, every field an array of shape (C, S) (SI units, rad for wheels)."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    w: np.ndarray
    v_set: np.ndarray
    w_set: np.ndarray
    int_left: np.ndarray
    int_right: np.ndarray
    angle_left: np.ndarray
    angle_right: np.ndarray
    counts_left: np.ndarray
    counts_right: np.ndarray
    distance_m: np.ndarray
    enc_v: np.ndarray
    enc_w: np.ndarray


class PhysicalPlantBatch:
    """
    The physical model for S seeds and C parameter sets (module docstring).

    Parameters
    ----------
    config:
        The scalar configuration (a resolved ``sim_platform`` map through
        :func:`wheelchair_control.core.config.physical_config`).
    seeds:
        One seed per column: encoder noise ``default_rng(seed)``, bias ``seed + 1``.
    steps:
        Control steps to draw noise and bias for.
    dt_s:
        Control period [s].
    initial_pose:
        C pose at t = 0 [m, m, rad].
    values:
        Fields of :data:`ARRAY_FIELDS` -> arrays broadcastable to (C, S).

    """

    def __init__(self, config: PhysicalConfig, seeds: Sequence[int], steps: int, dt_s: float,
                 initial_pose: Sequence[float] = (0.0, 0.0, 0.0),
                 values: Mapping[str, Any] | None = None) -> None:
        self.config = config
        self.seeds = tuple(int(s) for s in seeds)
        self.steps = int(steps)
        self.dt_s = float(dt_s)
        self.initial_pose = tuple(float(p) for p in initial_pose)
        unknown = set(values or {}) - set(ARRAY_FIELDS)
        if unknown:
            raise ValueError(f'fields {sorted(unknown)} cannot vary in a batch; choose from '
                             f'{", ".join(ARRAY_FIELDS)}')
        self.values: dict[str, Any] = {name: getattr(config, name) for name in ARRAY_FIELDS}
        for name, value in (values or {}).items():
            self.values[name] = np.asarray(value, dtype=float)
        s = len(self.seeds)
        self.bias = np.empty((s, self.steps, 2))
        self.noise = np.zeros((s, self.steps, 2))
        for i, seed in enumerate(self.seeds):
            process = BiasProcess(config.bias, seed + 1)
            for k in range(self.steps):
                self.bias[i, k] = process.sample(self.dt_s)
            if config.encoder_noise_counts > 0.0:
                z = np.random.default_rng(seed).standard_normal(2 * self.steps)
                self.noise[i] = z.reshape(self.steps, 2)

    @classmethod
    def from_params(cls, platform_values: Mapping[str, Any], seeds: Sequence[int],
                    steps: int, dt_s: float) -> PhysicalPlantBatch:
        """Return the plant of a resolved ``sim_platform`` map (physical model)."""
        if platform_values['model'] != 'physical':
            raise ValueError('PhysicalPlantBatch runs the physical model; got model '
                             f'{platform_values["model"]!r}')
        return cls(physical_config(platform_values), seeds, steps, dt_s,
                   platform_values['initial_pose'])

    def with_values(self, values: Mapping[str, Any]) -> PhysicalPlantBatch:
        """Return a copy whose fields ``values`` (arrays over C) replace the config's."""
        merged = {k: v for k, v in self.values.items() if isinstance(v, np.ndarray)}
        merged.update(values)
        out = PhysicalPlantBatch.__new__(PhysicalPlantBatch)
        out.__dict__.update(self.__dict__)
        out.values = {name: getattr(self.config, name) for name in ARRAY_FIELDS}
        unknown = set(values) - set(ARRAY_FIELDS)
        if unknown:
            raise ValueError(f'fields {sorted(unknown)} cannot vary in a batch')
        for name, value in merged.items():
            out.values[name] = np.asarray(value, dtype=float)
        return out

    def start(self, shape: tuple[int, int]) -> PhysicalState:
        """Return the state at rest at the initial pose, encoders at 0, for ``shape``."""
        x0, y0, th0 = self.initial_pose

        def full(value: float) -> np.ndarray:
            return np.full(shape, value)

        zero = np.zeros(shape)
        return PhysicalState(full(x0), full(y0), full(th0), zero.copy(), zero.copy(),
                             zero.copy(), zero.copy(), zero.copy(), zero.copy(), zero.copy(),
                             zero.copy(), np.zeros(shape), np.zeros(shape), zero.copy(),
                             zero.copy(), zero.copy())

    def step(self, state: PhysicalState, k: int, v_dot: Any, omega_dot: Any,
             dt_s: float | None = None) -> None:
        """
        Apply the acceleration command (v_dot, omega_dot) of control step ``k`` for dt.

        ``dt_s`` must be the plant's control period (the draws are per period).
        """
        if dt_s is not None and abs(dt_s - self.dt_s) > 1e-12:
            raise ValueError(f'the plant was drawn for dt {self.dt_s} s, stepped with {dt_s} s')
        cfg = self.config
        p = self.values
        dt_s = self.dt_s
        m = p['user_mass_kg'] + p['chair_mass_kg']
        a = p['a_m']
        half_b = 0.5 * p['wheel_separation_m']
        m_inertial = p['inertia_factor'] * m
        inertia_c = p['inertia_factor'] * (p['inertia_kgm2'] + m * a * a)
        r_nom = p['wheel_radius_m']
        r_l, r_r = p['wheel_radius_left_m'], p['wheel_radius_right_m']
        kp_l = 0.5 * m * r_l / p['motor_tau_left_s']
        kp_r = 0.5 * m * r_r / p['motor_tau_right_s']
        ki_l = kp_l / (4.0 * p['motor_tau_left_s'])
        ki_r = kp_r / (4.0 * p['motor_tau_right_s'])
        f_max = p['max_wheel_force_n']
        g_l, g_r = p['motor_gain_left'], p['motor_gain_right']
        visc, coul = p['viscous_n_per_mps'], p['coulomb_n']
        caster, decay = p['caster_torque_nm'], p['caster_decay_m']
        v_b, w_b = self.bias[:, k, 0], self.bias[:, k, 1]
        n_sub = max(1, int(round(dt_s / cfg.substep_s)))
        h = dt_s / n_sub
        st = state
        v, w = st.v, st.w
        x, y, theta = st.x, st.y, st.theta
        dist = st.distance_m
        for _ in range(n_sub):
            st.v_set = st.v_set + v_dot * h
            st.w_set = st.w_set + omega_dot * h
            set_left = g_l * (st.v_set - half_b * st.w_set) / r_nom
            set_right = g_r * (st.v_set + half_b * st.w_set) / r_nom
            rate_left = (v - half_b * w) / r_l
            rate_right = (v + half_b * w) / r_r
            err_left = set_left - rate_left
            err_right = set_right - rate_right
            force_left = kp_l * err_left + ki_l * st.int_left
            force_right = kp_r * err_right + ki_r * st.int_right
            free_left = np.abs(force_left) < f_max
            free_right = np.abs(force_right) < f_max
            st.int_left = np.where(free_left, st.int_left + err_left * h, st.int_left)
            st.int_right = np.where(free_right, st.int_right + err_right * h, st.int_right)
            force_left = np.where(free_left, force_left, np.copysign(f_max, force_left))
            force_right = np.where(free_right, force_right, np.copysign(f_max, force_right))
            resist = (visc * v + coul * np.tanh(v / _COULOMB_SMOOTH_MPS)
                      + m * GRAVITY_MPS2 * course_slopes(cfg.course, dist))
            resist_torque = (visc * half_b * half_b * w
                             + coul * half_b * np.tanh(w / _COULOMB_SMOOTH_RADPS)
                             + caster * np.exp(-dist / decay)
                             * np.tanh(np.abs(v) / _COULOMB_SMOOTH_MPS))
            acc_v = (force_left + force_right - resist) / m_inertial + a * w * w
            acc_w = ((force_right - force_left) * half_b - resist_torque
                     - m_inertial * a * v * w) / inertia_c
            v = v + acc_v * h
            w = w + acc_w * h
            x, y, theta = integrate_arcs(x, y, theta, v + v_b, w + w_b, h)
            st.angle_left = st.angle_left + (v - half_b * w) / r_l * h
            st.angle_right = st.angle_right + (v + half_b * w) / r_r * h
            dist = dist + np.abs(v) * h
        st.v, st.w = v, w
        st.x, st.y, st.theta = x, y, theta
        st.distance_m = dist
        z = self.noise[:, k]
        cpr = cfg.encoder_counts_per_rev
        sigma = cfg.encoder_noise_counts
        counts_left = np.floor(st.angle_left * cpr / (2.0 * math.pi) + sigma * z[:, 0]) \
            if sigma > 0.0 else np.floor(st.angle_left * cpr / (2.0 * math.pi))
        counts_right = np.floor(st.angle_right * cpr / (2.0 * math.pi) + sigma * z[:, 1]) \
            if sigma > 0.0 else np.floor(st.angle_right * cpr / (2.0 * math.pi))
        rad_per_count = 2.0 * math.pi / cpr
        vel_left = (counts_left - st.counts_left) * rad_per_count / dt_s
        vel_right = (counts_right - st.counts_right) * rad_per_count / dt_s
        st.counts_left, st.counts_right = counts_left, counts_right
        st.enc_v = 0.5 * r_nom * (vel_left + vel_right)
        st.enc_w = r_nom * (vel_right - vel_left) / p['wheel_separation_m']

    def measure(self, state: PhysicalState) -> tuple[np.ndarray, ...]:
        """Return the controller's view: true C pose and encoder velocities (x, y, th, v, w)."""
        return state.x, state.y, state.theta, state.enc_v, state.enc_w

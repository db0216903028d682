"""
A vectorised closed-loop simulator of the paper's model: many candidates and seeds at once.

It runs the same loop as :func:`wheelchair_control.core.simulate.run_closed_loop` with
:class:`~wheelchair_control.core.controller.TrackingController` (ITC or KTC, limits, MRAC in
paper or robust mode, online bias estimator) and
:class:`~wheelchair_control.core.paper_platform.PaperPlatform`, with every state variable a
numpy array of shape ``(C, S)``: C candidate parameter sets by S seeds.  The reference is shared
(it does not depend on gains), and so is the driving direction (ITC's reversing switch only
looks at v_R).  Bias draws come from the core :class:`~wheelchair_control.core.bias.BiasProcess`
of each seed, so a candidate and seed give the numbers :func:`core.runner.run_once` gives, to
rounding (tested to 1e-9).

Metrics are accumulated step by step (no (steps, C, S) history unless ``record=True``), as in
:func:`wheelchair_control.core.metrics.tracking_metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from wheelchair_control.core.bias import BiasProcess
from wheelchair_control.core.config import bias_config
from wheelchair_control.core.geometry import integrate_arcs
from wheelchair_control.core.metrics import CONVERGED_HEADING_RAD, CONVERGED_POSITION_M
from wheelchair_control.core.simulate import step_count
from wheelchair_control.core.trajectories import Trajectory

#: Controller parameters that may differ between candidates.
BATCH_PARAMS = ('itc.k_x', 'itc.k_y', 'ktc.k_x', 'ktc.k_y', 'ktc.k_theta',
                'mrac.linear.lambda', 'mrac.linear.gamma', 'mrac.angular.lambda',
                'mrac.angular.gamma', 'bias_estimator.gamma_v', 'bias_estimator.gamma_omega',
                'bias.v_b_mps', 'bias.omega_b_radps', 'mrac.linear.drive_tau_s',
                'mrac.angular.drive_tau_s', 'feedforward.linear.lead_s',
                'feedforward.angular.lead_s')

#: Metric names of :class:`BatchMetrics`, each an array of shape (C, S).
METRIC_NAMES = ('mse_x', 'mse_y', 'mse_theta', 'max_lateral_error', 'rms_accel_v',
                'rms_accel_omega', 'rms_jerk_v', 'rms_jerk_omega', 'time_to_converge_s')


def _lead_shift(lead_s: np.ndarray, velocity: Any, acceleration: Any) -> np.ndarray:
    """:func:`~wheelchair_control.core.controller.lead_shift` per candidate (linear axis)."""
    shift = np.where(lead_s > 0.0, lead_s * acceleration, 0.0)
    past_rest = (velocity * acceleration < 0.0) & (np.abs(shift) > np.abs(velocity))
    return np.where(past_rest, -velocity, shift)


def _wrap(angle: Any) -> Any:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class ReferenceSeries:
    """The reference at each control step: G pose [m, m, rad] and (v_R, omega_R) at C."""

    t_s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    #: The reference accelerations per step [m/s^2, rad/s^2] (None: the change of v, omega
    #: from the step before, as the controller node estimates them from its messages, 0 at
    #: rest; a recorded reference's samples carry those already).
    v_dot: np.ndarray | None = None
    omega_dot: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_s)

    def accelerations(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (v_dot, omega_dot) per step [m/s^2, rad/s^2] (see the fields)."""
        if self.v_dot is not None and self.omega_dot is not None:
            return self.v_dot, self.omega_dot
        gaps = np.diff(self.t_s)
        safe = np.where(gaps > 0.0, gaps, 1.0)
        use = (gaps > 0.0) & ~((self.v[1:] == 0.0) & (self.omega[1:] == 0.0))
        v_dot = np.concatenate([[0.0], np.where(use, np.diff(self.v) / safe, 0.0)])
        w_dot = np.concatenate([[0.0], np.where(use, np.diff(self.omega) / safe, 0.0)])
        return v_dot, w_dot

    @classmethod
    def from_trajectory(cls, trajectory: Trajectory, dt_s: float,
                        duration_s: float | None = None) -> ReferenceSeries:
        """Sample ``trajectory`` at ``k dt`` as the core loop does."""
        steps = step_count(trajectory.duration_s if duration_s is None else duration_s, dt_s)
        rows = np.empty((steps, 8))
        for k in range(steps):
            r = trajectory.sample(k * dt_s)
            rows[k] = (k * dt_s, r.x, r.y, r.theta, r.v, r.omega, r.v_dot, r.omega_dot)
        return cls(*(rows[:, i].copy() for i in range(8)))


@dataclass(frozen=True)
class PlantBatch:
    """
    The paper platform for S seeds.

    ``k_v``, ``k_w``: actuator gains (scalars or arrays broadcastable to (C, S));
    ``initial_pose``: C pose at t = 0; ``bias``: (S, steps, 2) bias draws (v_b, omega_b).
    """

    k_v: Any
    k_w: Any
    initial_pose: tuple[float, float, float]
    bias: np.ndarray
    seeds: tuple[int, ...]

    @classmethod
    def from_params(cls, platform_values: Mapping[str, Any], seeds: Sequence[int],
                    steps: int, dt_s: float) -> PlantBatch:
        """Return the plant of a resolved ``sim_platform`` map (paper model) for ``seeds``."""
        if platform_values['model'] != 'paper':
            raise ValueError('the batch simulator runs the paper model only; got model '
                             f'{platform_values["model"]!r}')
        config = bias_config(platform_values)
        bias = np.empty((len(seeds), steps, 2))
        for i, seed in enumerate(seeds):
            process = BiasProcess(config, int(seed))
            for k in range(steps):
                bias[i, k] = process.sample(dt_s)
        pose = tuple(float(p) for p in platform_values['initial_pose'])
        return cls(platform_values['paper.k_v'], platform_values['paper.k_w'],
                   pose, bias, tuple(int(s) for s in seeds))  # type: ignore[arg-type]

    @property
    def steps(self) -> int:
        """Return the number of control steps the bias was drawn for."""
        return int(self.bias.shape[1])

    def start(self, shape: tuple[int, int]) -> PaperState:
        """Return the platform at rest at the initial pose for ``shape`` (C, S)."""
        x0, y0, th0 = self.initial_pose
        return PaperState(np.full(shape, x0), np.full(shape, y0), np.full(shape, th0),
                          np.zeros(shape), np.zeros(shape))

    def measure(self, state: PaperState) -> tuple[np.ndarray, ...]:
        """Return the controller's view (x, y, theta, v, omega): the platform's own state."""
        return state.x, state.y, state.theta, state.v, state.w

    def step(self, state: PaperState, k: int, u_v: np.ndarray, u_w: np.ndarray,
             dt_s: float) -> None:
        """Move the platform over control step ``k`` (core.paper_platform.PaperPlatform.step)."""
        k_v = np.asarray(self.k_v, dtype=float)
        k_w = np.asarray(self.k_w, dtype=float)
        v_b = self.bias[:, k, 0]
        w_b = self.bias[:, k, 1]
        v_m, w_m = state.v, state.w
        v_new = v_m + k_v * u_v * dt_s
        w_new = w_m + k_w * u_w * dt_s
        v_true = 0.5 * (v_m + v_new) + v_b
        w_true = 0.5 * (w_m + w_new) + w_b
        state.x, state.y, state.theta = integrate_arcs(state.x, state.y, state.theta,
                                                       v_true, w_true, dt_s)
        state.v, state.w = v_new, w_new


@dataclass
class PaperState:
    """The paper platform's state, arrays of shape (C, S): C pose and velocities."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    w: np.ndarray


class BatchPlant(Protocol):
    """A vectorised platform: :class:`PlantBatch` (paper) or ``PhysicalPlantBatch``."""

    @property
    def seeds(self) -> tuple[int, ...]:
        """One seed per column of the batch."""
        ...

    @property
    def steps(self) -> int:
        """Control steps the plant has draws for."""
        ...

    def start(self, shape: tuple[int, int]) -> Any:
        """Return the state at rest."""
        ...

    def measure(self, state: Any) -> tuple[np.ndarray, ...]:
        """Return (x, y, theta, v, omega) as the controller sees them."""
        ...

    def step(self, state: Any, k: int, u_v: np.ndarray, u_w: np.ndarray,
             dt_s: float) -> None:
        """Apply the command of step ``k`` for dt."""
        ...


def plant_from_params(platform_values: Mapping[str, Any], seeds: Sequence[int], steps: int,
                      dt_s: float) -> BatchPlant:
    """Return the batch plant of a resolved ``sim_platform`` map: paper or physical model."""
    if platform_values['model'] == 'physical':
        from wheelchair_control.offline.physical_batch import PhysicalPlantBatch
        return PhysicalPlantBatch.from_params(platform_values, seeds, steps, dt_s)
    return PlantBatch.from_params(platform_values, seeds, steps, dt_s)


@dataclass
class BatchMetrics:
    """Each metric as an array of shape (C, S): candidates by seeds."""

    values: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    def mean(self) -> dict[str, np.ndarray]:
        """Return the mean over seeds of every metric, arrays of shape (C,)."""
        out = {k: v.mean(axis=1) for k, v in self.values.items()}
        # time to converge: mean over the seeds that converged (NaN if none did)
        times = self.values['time_to_converge_s']
        settled = np.isfinite(times)
        count = settled.sum(axis=1)
        total = np.where(settled, times, 0.0).sum(axis=1)
        out['time_to_converge_s'] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        return out

    def candidate(self, index: int) -> dict[str, float]:
        """Return the seed means of candidate ``index`` as floats."""
        return {k: float(v[index]) for k, v in self.mean().items()}


@dataclass
class BatchResult:
    """Metrics, and when recorded the history (steps, C, S) of a few signals."""

    metrics: BatchMetrics
    history: dict[str, np.ndarray] | None = None


def candidate_values(controller_values: Mapping[str, Any],
                     candidates: Mapping[str, Any] | None) -> tuple[dict[str, np.ndarray], int]:
    """
    Return every :data:`BATCH_PARAMS` value as a (C, 1) array, and C.

    ``candidates`` maps some of those names to 1-D arrays of length C (others come from
    ``controller_values``).  Raises ValueError for another name or unequal lengths.
    """
    candidates = dict(candidates or {})
    unknown = set(candidates) - set(BATCH_PARAMS)
    if unknown:
        raise ValueError(f'parameters {sorted(unknown)} cannot vary in a batch; '
                         f'choose from {", ".join(BATCH_PARAMS)}')
    lengths = {len(np.atleast_1d(v)) for v in candidates.values()}
    if len(lengths) > 1:
        raise ValueError(f'candidate arrays have different lengths {sorted(lengths)}')
    count = lengths.pop() if lengths else 1
    out = {}
    for name in BATCH_PARAMS:
        value = candidates.get(name, controller_values[name])
        out[name] = np.broadcast_to(np.asarray(value, dtype=float).reshape(-1, 1),
                                    (count, 1)).copy()
    return out, count


def reversing_flags(v_ref: np.ndarray, hysteresis_mps: float) -> np.ndarray:
    """Return ITC's driving-direction switch per step (True: reversing), as ``ItcLaw``."""
    flags = np.zeros(len(v_ref), dtype=bool)
    reversing = False
    for k, v in enumerate(v_ref):
        if reversing:
            if v > hysteresis_mps:
                reversing = False
        elif v < -hysteresis_mps:
            reversing = True
        flags[k] = reversing
    return flags


class _Mrac:
    """One MRAC axis for a (C, S) batch: the arithmetic of ``core.mrac.MracAxis.step``."""

    def __init__(self, lam: np.ndarray, gamma: np.ndarray, theta_init: Sequence[float],
                 robust: bool, theta_min: Sequence[float], theta_max: Sequence[float],
                 leakage: float, shape: tuple[int, int],
                 drive_tau_s: float | np.ndarray = 0.0) -> None:
        self.lam, self.gamma = lam, gamma
        #: The drive model's time constant per candidate, (C, 1) [s]; where it is 0, the
        #: paper's feedback on the measured velocity.
        self.tau = np.broadcast_to(np.asarray(drive_tau_s, dtype=float).reshape(-1, 1),
                                   (shape[0], 1)).copy()
        self.model_on = self.tau > 0.0
        self.any_model = bool(self.model_on.any())
        self._safe_tau = np.where(self.model_on, self.tau, 1.0)
        self._decay: dict[float, np.ndarray] = {}
        self.setpoint = np.zeros(shape)
        self.lagged = np.zeros(shape)
        self.t10, self.t20 = float(theta_init[0]), float(theta_init[1])
        self.theta1 = np.full(shape, self.t10)
        self.theta2 = np.full(shape, self.t20)
        self.model = np.zeros(shape)
        self.prev = np.zeros(shape)
        self.robust = robust
        self.lo1, self.lo2 = (float(v) for v in theta_min)
        self.hi1, self.hi2 = (float(v) for v in theta_max)
        self.leakage = float(leakage)

    def step(self, dt: float, target: np.ndarray, measured: np.ndarray, u_min: np.ndarray,
             u_max: np.ndarray) -> np.ndarray:
        target_dot = (target - self.prev) / dt
        e = measured - self.model
        phi2 = target - measured
        if self.any_model:
            phi2 = np.where(self.model_on, target - (measured + self.setpoint - self.lagged),
                            phi2)
        u = self.theta1 * target_dot + self.theta2 * phi2
        above = u > u_max
        below = u < u_min
        free = ~(above | below)
        u = np.where(above, u_max, np.where(below, u_min, u))
        rate = self.gamma * e * dt
        if self.robust:
            rate = rate / (1.0 + target_dot * target_dot + phi2 * phi2)
            t1 = self.theta1 - rate * target_dot - self.leakage * (self.theta1 - self.t10) * dt
            t2 = self.theta2 - rate * phi2 - self.leakage * (self.theta2 - self.t20) * dt
            t1 = np.minimum(np.maximum(t1, self.lo1), self.hi1)
            t2 = np.minimum(np.maximum(t2, self.lo2), self.hi2)
        else:
            t1 = self.theta1 - rate * target_dot
            t2 = self.theta2 - rate * phi2
        self.theta1 = np.where(free, t1, self.theta1)
        self.theta2 = np.where(free, t2, self.theta2)
        self.model = self.model + (target_dot + self.lam * (target - self.model)) * dt
        self.prev = target
        if self.any_model:
            s0 = self.setpoint
            s1 = s0 + u * dt
            decay = self._decay.get(dt)
            if decay is None:  # math.exp, as the core axis: the same numbers to the last bit
                decay = np.array([[math.exp(-dt / t)] for t in self._safe_tau[:, 0]])
                self._decay[dt] = decay
            self.lagged = np.where(self.model_on,
                                   s1 + (self.lagged - s0) * decay
                                   - (s1 - s0) * self._safe_tau / dt * (1.0 - decay),
                                   self.lagged)
            self.setpoint = np.where(self.model_on, s1, s0)
        return u


def simulate_batch(controller_values: Mapping[str, Any], controller_type: str,
                   reference: ReferenceSeries, plant: BatchPlant, dt_s: float,
                   candidates: Mapping[str, Any] | None = None, *,
                   record: bool = False) -> BatchResult:
    """
    Simulate every candidate with every seed of ``plant`` and return the metrics.

    Parameters
    ----------
    controller_values:
        A resolved ``controller`` parameter map: everything the candidates do not set.
    controller_type:
        ``'itc'`` or ``'ktc'``.
    reference:
        The reference per step (its length sets the number of steps).
    plant:
        The platform of each seed (:class:`PlantBatch`: gains, initial pose and bias draws;
        or the physical model's ``PhysicalPlantBatch``), with draws for >= steps.
    dt_s:
        Control period [s].
    candidates:
        Some of :data:`BATCH_PARAMS` -> arrays of shape (C,).
    record:
        Keep the history of ``x_g, y_g, theta, v_dot, omega_dot, theta_v1 ... theta_w2``.

    """
    cv = controller_values
    p, count = candidate_values(cv, candidates)
    seeds = len(plant.seeds)
    steps = len(reference)
    if plant.steps < steps:
        raise ValueError(f'plant has bias draws for {plant.steps} steps, need {steps}')
    shape = (count, seeds)
    itc = controller_type == 'itc'
    a = float(cv['geometry.a_m'])
    d = float(cv['reverse.offset_m'])
    v_max, v_min = cv['limits.linear.max_velocity'], cv['limits.linear.min_velocity']
    acc, dec = cv['limits.linear.max_acceleration'], cv['limits.linear.max_deceleration']
    w_max, alpha = cv['limits.angular.max_velocity'], cv['limits.angular.max_acceleration']
    theta0 = cv['itc.theta_init'] if itc else cv['ktc.theta_init']
    robust = cv['mrac.mode'] == 'robust'
    mrac_v = _Mrac(p['mrac.linear.lambda'], p['mrac.linear.gamma'], theta0[0:2], robust,
                   cv['mrac.theta_min'], cv['mrac.theta_max'], cv['mrac.leakage'], shape,
                   p['mrac.linear.drive_tau_s'])
    mrac_w = _Mrac(p['mrac.angular.lambda'], p['mrac.angular.gamma'], theta0[2:4], robust,
                   cv['mrac.theta_min'], cv['mrac.theta_max'], cv['mrac.leakage'], shape,
                   p['mrac.angular.drive_tau_s'])
    lead_v, lead_w = p['feedforward.linear.lead_s'], p['feedforward.angular.lead_s']
    lead_v_on, lead_w_on = bool((lead_v > 0.0).any()), bool((lead_w > 0.0).any())
    ref_v_dot, ref_w_dot = reference.accelerations()
    estimator = itc and bool(cv['bias_estimator.enabled'])
    est_v_max = cv['bias_estimator.max_v_mps']
    est_w_max = cv['bias_estimator.max_omega_radps']
    est_band = cv['bias_estimator.max_error_m']
    settled_v = np.zeros(shape, dtype=bool)
    settled_w = np.zeros(shape, dtype=bool)
    v_b_hat = np.broadcast_to(p['bias.v_b_mps'], shape).copy()
    w_b_hat = np.broadcast_to(p['bias.omega_b_radps'], shape).copy()
    reversing = reversing_flags(reference.v, cv['reverse.hysteresis_mps']) if itc \
        else np.zeros(steps, dtype=bool)

    state = plant.start(shape)

    sum_names = ('dx2', 'dy2', 'dth2', 'uv2', 'uw2', 'jv2', 'jw2')
    sums = {name: np.zeros(shape) for name in sum_names}
    max_lat = np.zeros(shape)
    last_out = np.full(shape, -1)
    prev_uv = prev_uw = None
    history: dict[str, list[np.ndarray]] | None = {} if record else None
    t = reference.t_s

    for k in range(steps):
        x, y, th, v_m, w_m = plant.measure(state)
        rx, ry, rth = reference.x[k], reference.y[k], reference.theta[k]
        rv, rw = reference.v[k], reference.omega[k]
        cos_t = np.cos(th)
        sin_t = np.sin(th)
        if itc:
            off = -d if reversing[k] else a
            px = x + off * cos_t
            py = y + off * sin_t
            if off != a:
                shift = off - a
                rx_e = rx + shift * np.cos(rth)
                ry_e = ry + shift * np.sin(rth)
            else:
                rx_e, ry_e = rx, ry
            ddx = rx_e - px
            ddy = ry_e - py
            x_e = cos_t * ddx + sin_t * ddy
            y_e = -sin_t * ddx + cos_t * ddy
            th_e = _wrap(rth - th)
            sin_e = np.sin(th_e)
            cos_e = np.cos(th_e)
            k_y = p['itc.k_y'] if off > 0.0 else -p['itc.k_y']
            v_t = rv * cos_e - off * rw * sin_e + p['itc.k_x'] * x_e - v_b_hat
            w_t = rw * cos_e + (rv / off) * sin_e + k_y * y_e - w_b_hat
            if rv == 0.0 and rw != 0.0:  # a turn on the spot: core.kinematic.spin_linear_target
                x_e_c = (cos_t * (rx - a * np.cos(rth) - x)
                         + sin_t * (ry - a * np.sin(rth) - y))
                v_t = p['itc.k_x'] * x_e_c - v_b_hat
            if estimator:
                sign = 1.0 if off > 0.0 else -1.0
                v_hat = v_b_hat - p['bias_estimator.gamma_v'] * x_e * dt_s
                w_hat = w_b_hat - p['bias_estimator.gamma_omega'] * sign * y_e * dt_s
                settled_v |= np.abs(x_e) <= est_band  # core.kinematic.ItcLaw.settled_v
                settled_w |= np.abs(y_e) <= est_band
                v_b_hat = np.where(settled_v,
                                   np.minimum(np.maximum(v_hat, -est_v_max), est_v_max), v_b_hat)
                w_b_hat = np.where(settled_w,
                                   np.minimum(np.maximum(w_hat, -est_w_max), est_w_max), w_b_hat)
        else:
            cx = rx - a * np.cos(rth)
            cy = ry - a * np.sin(rth)
            ddx = cx - x
            ddy = cy - y
            x_e = cos_t * ddx + sin_t * ddy
            y_e = -sin_t * ddx + cos_t * ddy
            th_e = _wrap(rth - th)
            v_t = rv * np.cos(th_e) + p['ktc.k_x'] * x_e
            w_t = rw + rv * (p['ktc.k_theta'] * np.sin(th_e) + p['ktc.k_y'] * y_e)
        if lead_v_on:
            v_t = v_t + _lead_shift(lead_v, rv, ref_v_dot[k])
        if lead_w_on:
            w_t = np.where(lead_w > 0.0, w_t + lead_w * ref_w_dot[k], w_t)
        v_t = np.minimum(np.maximum(v_t, v_min), v_max)
        w_t = np.minimum(np.maximum(w_t, -w_max), w_max)
        v_lo = np.where(v_m > 0.0, -dec, -acc)
        v_hi = np.where(v_m < 0.0, dec, acc)
        v_hi = np.minimum(v_hi, np.maximum((v_max - v_m) / dt_s, 0.0))
        v_lo = np.maximum(v_lo, np.minimum((v_min - v_m) / dt_s, 0.0))
        w_hi = np.minimum(alpha, np.maximum((w_max - w_m) / dt_s, 0.0))
        w_lo = np.maximum(-alpha, np.minimum((-w_max - w_m) / dt_s, 0.0))
        u_v = mrac_v.step(dt_s, v_t, v_m, v_lo, v_hi)
        u_w = mrac_w.step(dt_s, w_t, w_m, w_lo, w_hi)

        # metrics of this sample: reference G against platform G, global frame
        x_g = x + a * cos_t
        y_g = y + a * sin_t
        dx = rx - x_g
        dy = ry - y_g
        dth = _wrap(rth - th)
        sums['dx2'] += dx * dx
        sums['dy2'] += dy * dy
        sums['dth2'] += dth * dth
        lateral = -np.sin(rth) * (x_g - rx) + np.cos(rth) * (y_g - ry)
        np.maximum(max_lat, np.abs(lateral), out=max_lat)
        sums['uv2'] += u_v * u_v
        sums['uw2'] += u_w * u_w
        if prev_uv is not None:
            step_t = t[k] - t[k - 1]
            jv = (u_v - prev_uv) / step_t
            jw = (u_w - prev_uw) / step_t
            sums['jv2'] += jv * jv
            sums['jw2'] += jw * jw
        prev_uv, prev_uw = u_v, u_w
        outside = (np.hypot(dx, dy) > CONVERGED_POSITION_M) | \
            (np.abs(dth) > CONVERGED_HEADING_RAD)
        last_out[outside] = k
        if history is not None:
            for name, value in (('x_g', x_g), ('y_g', y_g), ('theta', th), ('v_dot', u_v),
                                ('omega_dot', u_w), ('theta_v1', mrac_v.theta1),
                                ('theta_v2', mrac_v.theta2), ('theta_w1', mrac_w.theta1),
                                ('theta_w2', mrac_w.theta2)):
                history.setdefault(name, []).append(np.array(value))

        plant.step(state, k, u_v, u_w, dt_s)

    n = float(steps)
    jerk_n = max(steps - 1, 1)
    converge = np.where(last_out < 0, t[0],
                        np.where(last_out == steps - 1, np.nan,
                                 t[np.minimum(last_out + 1, steps - 1)]))
    metrics = BatchMetrics({
        'mse_x': sums['dx2'] / n, 'mse_y': sums['dy2'] / n, 'mse_theta': sums['dth2'] / n,
        'max_lateral_error': max_lat,
        'rms_accel_v': np.sqrt(sums['uv2'] / n), 'rms_accel_omega': np.sqrt(sums['uw2'] / n),
        'rms_jerk_v': np.sqrt(sums['jv2'] / jerk_n),
        'rms_jerk_omega': np.sqrt(sums['jw2'] / jerk_n),
        'time_to_converge_s': converge,
    })
    hist = None if history is None else {k: np.stack(v) for k, v in history.items()}
    return BatchResult(metrics, hist)

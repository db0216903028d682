"""
Identify the physical chair model from a floor calibration run: drive loops, radii, bias.

The model is :class:`wheelchair_control.core.physical_platform.PhysicalPlatform`'s: each
drive integrates the acceleration command into a wheel-speed set-point (as the CAN bridge
does), scales it by its gain and tracks it with a force-limited PI loop whose proportional
gain gives the time constant ``tau`` on half the chair's mass (integral time 4 tau).  A
first-order lag fitted to such a loop comes out 10-25 % off; this module fits the loop itself.

From a bag with ``odom`` (encoder v, omega), ``accel_cmd`` and ``pose`` (the true pose:
localisation, or ``ground_truth`` in simulation), recorded from rest:

1. **Wheel radii and bias** (linear least squares).  Over each control step the motion
   inverted from consecutive poses is ``v = (s_l v_l + s_r v_r) / 2 + v_b`` and
   ``omega = (s_r v_r - s_l v_l) / b + omega_b``, with ``v_l, v_r`` the encoder wheel
   velocities over the same step (nominal radius), ``s = r_true / r_nominal`` and ``b`` the
   wheel separation (hardware identity, from the params).
2. **Drive gains, loop time constants and yaw inertia** (output error, Levenberg-Marquardt).
   The recorded commands drive the vectorised model
   (:class:`~wheelchair_control.offline.physical_batch.PhysicalPlantBatch`, encoders without
   quantisation) from rest; the residuals are its encoder wheel velocities against the
   measured ones.  Each iteration evaluates the parameters and their finite-difference
   perturbations in one batch.  The start point is the first-order fit of each wheel.

**What the data allow.**  In this model the PI gains scale with the chair's mass, so the
velocity response depends on the mass only through the rolling resistance: the total mass is
not observable from it and stays what the params say (the owner enters the chair's and the
user's mass); the yaw response depends on ``(I_G + m a^2) / m``, so the inertia is identified
for that mass.  Rolling resistance, casters and force limit stay at the given values.

The fit uses the steps before ``held_out_from_s`` (default: the calibration manoeuvre's rest
between its halves, the middle of the run); the fit quality (R^2 and NRMSE of v and omega)
is reported on both parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Any, Mapping

import numpy as np

from wheelchair_control.core.config import physical_config
from wheelchair_control.offline.bag_reader import BagData
from wheelchair_control.offline.errors import IdentificationError
from wheelchair_control.offline.identify import (_aligned_commands, Estimate, fit_axis,
                                                 motion_from_poses, STAMP_TOLERANCE_S)
from wheelchair_control.offline.physical_batch import PhysicalPlantBatch

#: Parameters of the output-error fit, in order (fitted in log space).
DRIVE_PARAMS = ('motor_gain_left', 'motor_gain_right', 'motor_tau_left_s',
                'motor_tau_right_s', 'inertia_kgm2')
#: A run must start slower than this [m/s, rad/s]: the model starts from rest.
REST_TOLERANCE = 0.02
#: Relative step of the finite differences (in log space).
FD_STEP = 1e-4
#: Most Levenberg-Marquardt iterations.
MAX_ITERATIONS = 25


@dataclass
class PhysicalFit:
    """The identified values, fit quality and the measured and predicted series."""

    values: dict[str, Estimate]
    quality: dict[str, dict[str, float]]
    t_s: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    held_out_from_s: float
    iterations: int
    start: dict[str, float]
    notes: list[str] = field(default_factory=list)

    def platform_params(self, base: Mapping[str, Any]) -> dict[str, Any]:
        """Return ``sim_platform`` params: ``base`` with the identified values (physical)."""
        v = self.values
        out = dict(base)
        out.update({
            'model': 'physical',
            'physical.motor_gain_left': v['motor_gain_left'].value,
            'physical.motor_gain_right': v['motor_gain_right'].value,
            'physical.motor_tau_left_s': v['motor_tau_left_s'].value,
            'physical.motor_tau_right_s': v['motor_tau_right_s'].value,
            'physical.inertia_kgm2': v['inertia_kgm2'].value,
            'physical.wheel_radius_left_m': v['wheel_radius_left_m'].value,
            'physical.wheel_radius_right_m': v['wheel_radius_right_m'].value,
            'bias.kind': 'constant',
            'bias.mean_v_mps': v['v_b_mps'].value,
            'bias.mean_omega_radps': v['omega_b_radps'].value,
        })
        return out

    def controller_params(self) -> dict[str, Any]:
        """Return the ``controller`` params that take the bias means (ITC's v_b, omega_b)."""
        return {'bias.v_b_mps': self.values['v_b_mps'].value,
                'bias.omega_b_radps': self.values['omega_b_radps'].value}

    def as_dict(self) -> dict[str, Any]:
        """Return the figures, JSON-friendly."""
        return {'method': 'physical', 'held_out_from_s': self.held_out_from_s,
                'iterations': self.iterations,
                'values': {k: {'value': e.value, 'std_error': e.std_error}
                           for k, e in self.values.items()},
                'first_order_start': dict(self.start), 'quality': self.quality,
                'notes': list(self.notes)}


def fit_quality(measured: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    """Return R^2 and NRMSE (RMS error / standard deviation of the measurement) of one series."""
    err = measured - predicted
    spread = float(np.std(measured))
    rms = float(np.sqrt(np.mean(err * err)))
    nrmse = rms / spread if spread > 0.0 else math.inf
    return {'r2': 1.0 - nrmse * nrmse, 'nrmse': nrmse, 'rms': rms}


def _radii_and_bias(bag: BagData, half_b: float, rows: np.ndarray
                    ) -> tuple[dict[str, Estimate], np.ndarray]:
    """Step 1 of the module docstring over the steps ``rows`` (k -> k + 1)."""
    pose, odom = bag['pose'], bag['odom']
    if len(pose) != len(odom) or np.abs(pose.stamp_s - odom.stamp_s).max() > STAMP_TOLERANCE_S:
        raise IdentificationError('the pose and odom topics must have one message per control '
                                  'step at the same stamps (a lockstep or SYNC-stamped run)')
    dt = np.diff(pose.stamp_s)
    v_true, w_true = motion_from_poses(pose['x'], pose['y'], pose['theta'], dt)
    v_l = odom['v'] - half_b * odom['omega']
    v_r = odom['v'] + half_b * odom['omega']
    vl, vr = v_l[rows + 1], v_r[rows + 1]
    n = len(rows)
    ones, zeros = np.ones(n), np.zeros(n)
    # rows of the omega equation weighted by b/2: both in m/s
    design = np.vstack([np.column_stack([0.5 * vl, 0.5 * vr, ones, zeros]),
                        np.column_stack([-vl * 0.5, vr * 0.5, zeros, ones * half_b])])
    target = np.concatenate([v_true[rows], w_true[rows] * half_b])
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    resid = target - design @ coef
    sigma2 = float(resid @ resid) / max(len(target) - 4, 1)
    cov = sigma2 * np.linalg.pinv(design.T @ design)
    err = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return ({'scale_left': Estimate(float(coef[0]), float(err[0])),
             'scale_right': Estimate(float(coef[1]), float(err[1])),
             'v_b_mps': Estimate(float(coef[2]), float(err[2])),
             'omega_b_radps': Estimate(float(coef[3]), float(err[3]))},
            np.column_stack([v_true, w_true]))


def _predict(plant: PhysicalPlantBatch, u: np.ndarray, values: Mapping[str, np.ndarray],
             steps: int) -> np.ndarray:
    """Return the model's encoder wheel velocities (steps, lanes, 2) from rest."""
    lanes = len(next(iter(values.values())))
    batch = plant.with_values({k: v[:, None] for k, v in values.items()})
    state = batch.start((lanes, 1))
    r_nom = batch.config.wheel_radius_m
    out = np.empty((steps, lanes, 2))
    out[0] = 0.0
    for k in range(steps - 1):
        prev_l, prev_r = state.angle_left.copy(), state.angle_right.copy()
        batch.step(state, k, u[k, 0], u[k, 1])
        out[k + 1, :, 0] = (state.angle_left - prev_l)[:, 0] * r_nom / batch.dt_s
        out[k + 1, :, 1] = (state.angle_right - prev_r)[:, 0] * r_nom / batch.dt_s
    return out


def identify_physical(bag: BagData, base_values: Mapping[str, Any],
                      held_out_from_s: float | None = None) -> PhysicalFit:
    """
    Identify the physical model (module docstring) from ``bag`` (roles odom, accel_cmd, pose).

    ``base_values``: a resolved ``sim_platform`` map with what is not identified (masses,
    geometry, resistance, encoders); ``held_out_from_s``: seconds after the first odometry
    stamp from which the run is held out (default: the middle of the run).
    """
    for role in ('odom', 'accel_cmd', 'pose'):
        if not bag.has(role):
            raise IdentificationError(f'identifying the physical model needs the {role} topic '
                                      '(a floor calibration run with the true pose)')
    odom, accel = bag['odom'], bag['accel_cmd']
    t = odom.stamp_s - odom.stamp_s[0]
    n = len(t)
    if n < 40:
        raise IdentificationError(f'{odom.topic!r}: {n} messages; need 40')
    dt_steps = np.diff(odom.stamp_s)
    dt = round(float(np.median(dt_steps)), 6)
    if np.abs(dt_steps - dt).max() > 1e-3 * dt:
        raise IdentificationError(f'{odom.topic!r} is not stamped at a fixed period (median '
                                  f'{dt:g} s); the model is stepped at one')
    if abs(odom['v'][0]) > REST_TOLERANCE or abs(odom['omega'][0]) > REST_TOLERANCE:
        raise IdentificationError('the run must start with the chair at rest: the model is '
                                  'simulated from rest with the recorded commands')
    split = 0.5 * float(t[-1]) if held_out_from_s is None else float(held_out_from_s)
    if not 0.0 < split < float(t[-1]):
        raise IdentificationError(f'held-out start {split:g} s is outside the run '
                                  f'(0..{t[-1]:g} s)')
    u, found = _aligned_commands(odom, accel)
    train = np.nonzero((t[:-1] < split) & found[:-1])[0]
    if len(train) < 20:
        raise IdentificationError(f'only {len(train)} steps with a command before {split:g} s')
    half_b = 0.5 * float(base_values['wheel_separation_m'])
    r_nom = float(base_values['wheel_radius_m'])
    geometry, motion = _radii_and_bias(bag, half_b, train)
    measured = np.column_stack([odom['v'] - half_b * odom['omega'],
                                odom['v'] + half_b * odom['omega']])
    # start point: first-order fit of each wheel against its own set-point command
    u_wheels = np.column_stack([u[:, 0] - half_b * u[:, 1], u[:, 0] + half_b * u[:, 1]])
    usable = np.zeros(n - 1, dtype=bool)
    usable[train] = True
    first = [fit_axis(measured[:, i], u_wheels[:, i], dt_steps, usable, name)
             for i, name in enumerate(('left wheel', 'right wheel'))]
    config = replace(physical_config(base_values), encoder_noise_counts=0.0,
                     wheel_radius_left_m=geometry['scale_left'].value * r_nom,
                     wheel_radius_right_m=geometry['scale_right'].value * r_nom)
    start = {'motor_gain_left': first[0].gain.value, 'motor_gain_right': first[1].gain.value,
             'motor_tau_left_s': max(first[0].tau_s.value, 0.02),
             'motor_tau_right_s': max(first[1].tau_s.value, 0.02),
             'inertia_kgm2': config.inertia_kgm2}
    steps = int(train[-1]) + 2
    plant = PhysicalPlantBatch(config, (0,), n, dt)
    target = measured[1:steps]

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lanes = np.vstack([x, x + FD_STEP * np.eye(len(x))])
        values = {name: np.exp(lanes[:, i]) for i, name in enumerate(DRIVE_PARAMS)}
        pred = _predict(plant, u, values, steps)[1:]
        resid = (pred - target[:, None, :]).transpose(1, 0, 2).reshape(len(lanes), -1)
        jac = (resid[1:] - resid[0]) / FD_STEP
        return resid[0], jac.T

    x = np.log(np.array([start[name] for name in DRIVE_PARAMS]))
    r, jac = evaluate(x)
    lam = 1e-3
    iterations = 0
    for iterations in range(1, MAX_ITERATIONS + 1):
        jtj = jac.T @ jac
        g = jac.T @ r
        dx = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj)), -g)
        r_new, jac_new = evaluate(x + dx)
        cost, cost_new = float(r @ r), float(r_new @ r_new)
        if cost_new < cost:
            x, r, jac = x + dx, r_new, jac_new
            lam = max(lam / 3.0, 1e-9)
            if cost - cost_new < 1e-9 * cost or np.abs(dx).max() < 1e-6:
                break
        else:
            lam *= 4.0
            if lam > 1e6:
                break
    sigma2 = float(r @ r) / max(len(r) - len(x), 1)
    cov = sigma2 * np.linalg.pinv(jac.T @ jac)
    fitted = {name: float(np.exp(x[i])) for i, name in enumerate(DRIVE_PARAMS)}
    values = {name: Estimate(fitted[name], fitted[name] * math.sqrt(max(cov[i, i], 0.0)))
              for i, name in enumerate(DRIVE_PARAMS)}
    values['wheel_radius_left_m'] = Estimate(geometry['scale_left'].value * r_nom,
                                             geometry['scale_left'].std_error * r_nom)
    values['wheel_radius_right_m'] = Estimate(geometry['scale_right'].value * r_nom,
                                              geometry['scale_right'].std_error * r_nom)
    values['v_b_mps'] = geometry['v_b_mps']
    values['omega_b_radps'] = geometry['omega_b_radps']
    # the whole run with the fitted values: quality on the fitted and the held-out part
    whole = _predict(plant, u, {k: np.array([v]) for k, v in fitted.items()}, n)[:, 0]
    meas_vw = np.column_stack([0.5 * (measured[:, 0] + measured[:, 1]),
                               (measured[:, 1] - measured[:, 0]) / (2.0 * half_b)])
    pred_vw = np.column_stack([0.5 * (whole[:, 0] + whole[:, 1]),
                               (whole[:, 1] - whole[:, 0]) / (2.0 * half_b)])
    quality: dict[str, dict[str, float]] = {}
    for part, mask in (('fit', t < split), ('held_out', t >= split)):
        for i, axis in enumerate(('v', 'omega')):
            quality[f'{part}.{axis}'] = fit_quality(meas_vw[mask, i], pred_vw[mask, i])
    del motion
    notes = [f'fitted on {len(train)} steps before {split:g} s, held out after',
             'total mass, rolling resistance, casters and force limit: as given (not '
             'observable from the velocity response of mass-scaled PI loops)',
             'bias: constant means (the spread is not separated from encoder quantisation)']
    return PhysicalFit(values, quality, t, meas_vw, pred_vw, split, iterations, start, notes)


def params_header(fit: PhysicalFit, bag_path: str, mass_kg: float) -> str:
    """Return the comment header of an identified physical-model params file."""
    v = fit.values
    q = fit.quality
    lines = [f'Identified by wheelchair-identify --model physical from {bag_path}.',
             'Values +/- one standard error of the fit.']
    for name in DRIVE_PARAMS + ('wheel_radius_left_m', 'wheel_radius_right_m', 'v_b_mps',
                                'omega_b_radps'):
        lines.append(f'  {name:<22} = {v[name].describe()}')
    lines.append(f'  (inertia for a total mass of {mass_kg:g} kg, as given)')
    lines.append(f'Fit quality, fitted part (before {fit.held_out_from_s:g} s) / held-out part:')
    for axis in ('v', 'omega'):
        lines.append(f'  {axis:<5} R^2 {q["fit." + axis]["r2"]:.4f} / '
                     f'{q["held_out." + axis]["r2"]:.4f}   NRMSE '
                     f'{q["fit." + axis]["nrmse"]:.4f} / {q["held_out." + axis]["nrmse"]:.4f}')
    lines.extend(fit.notes)
    lines.append('')
    return '\n'.join(lines)

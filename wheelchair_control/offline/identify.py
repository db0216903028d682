"""
Identify a chair from a bag: bias velocities, actuator gains and time constants.

**Actuators** (both methods).  The drives integrate the acceleration command into a velocity
setpoint, ``v_set[k+1] = v_set[k] + u[k] dt``, and the wheel velocity follows ``k v_set``
through a first-order lag ``tau`` (``tau = 0``: the paper's plant ``v' = k u``).  Sampled with
the setpoint held over a step::

    v_enc[k+1] = alpha v_enc[k] + (1 - alpha) (k v_set[k+1] + c),   alpha = exp(-dt / tau)

fitted by least squares per axis (linear: ``accel_cmd.linear.x`` against the encoder ``v``;
angular: ``angular.z`` against ``omega``).  The constant ``c`` is what the encoders see of a
bias.

**Bias velocities.**

- *Calibration run* (the paper's, wheels lifted; a bag without a pose topic): the encoders see
  the whole wheel motion, so ``c`` is the bias (v_b, omega_b).
- *Tracking run* (true pose recorded, e.g. ``ground_truth`` or localisation): the bias is what
  moves the chair beyond the encoder velocity.  The motion over each step is inverted from
  consecutive poses (exact arc) and the mean encoder velocity over the step subtracted
  (the paper's model, eqs. 5-9); mean and standard deviation over the run.

Each estimate comes with its standard error (least-squares covariance, or std/sqrt(n)).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import enum
import math
from typing import Any

import numpy as np

from wheelchair_control.offline.bag_reader import BagData, TopicSeries
from wheelchair_control.offline.errors import IdentificationError

#: Fewest usable steps for a fit.
MIN_STEPS = 20
#: Stamps closer than this are the same instant [s].
STAMP_TOLERANCE_S = 1e-6


class Method(enum.Enum):
    """Where the bias comes from."""

    CALIBRATION = 'calibration'
    TRACKING = 'tracking'


@dataclass(frozen=True)
class Estimate:
    """A value and its standard error (1 sigma), in the value's units."""

    value: float
    std_error: float

    def describe(self, digits: int = 4) -> str:
        """Return ``value +/- error``."""
        return f'{self.value:.{digits}g} +/- {self.std_error:.2g}'


@dataclass(frozen=True)
class AxisFit:
    """Actuator fit of one axis: gain k, time constant tau [s], constant c, residual RMS."""

    gain: Estimate
    tau_s: Estimate
    offset: Estimate
    residual_rms: float
    steps: int


@dataclass
class Identification:
    """Everything identified from one bag."""

    method: Method
    dt_s: float
    linear: AxisFit
    angular: AxisFit
    v_b: Estimate
    omega_b: Estimate
    v_b_std: float
    omega_b_std: float
    notes: list[str] = field(default_factory=list)

    def platform_params(self) -> dict[str, Any]:
        """Return ``sim_platform`` params of the paper model with these values."""
        return {
            'model': 'paper',
            'rate_hz': 1.0 / self.dt_s,
            'paper.k_v': self.linear.gain.value,
            'paper.k_w': self.angular.gain.value,
            'bias.kind': 'white' if max(self.v_b_std, self.omega_b_std) > 0.0 else 'constant',
            'bias.mean_v_mps': self.v_b.value,
            'bias.mean_omega_radps': self.omega_b.value,
            'bias.std_v_mps': self.v_b_std,
            'bias.std_omega_radps': self.omega_b_std,
            'physical.motor_tau_left_s': max(self.linear.tau_s.value, 0.005),
            'physical.motor_tau_right_s': max(self.linear.tau_s.value, 0.005),
        }

    def controller_params(self) -> dict[str, Any]:
        """Return the ``controller`` params that take the bias means (ITC's v_b, omega_b)."""
        return {'bias.v_b_mps': self.v_b.value, 'bias.omega_b_radps': self.omega_b.value}

    def as_dict(self) -> dict[str, Any]:
        """Return the figures, JSON-friendly."""
        def axis(fit: AxisFit) -> dict[str, Any]:
            return {'gain': fit.gain.value, 'gain_std_error': fit.gain.std_error,
                    'tau_s': fit.tau_s.value, 'tau_s_std_error': fit.tau_s.std_error,
                    'offset': fit.offset.value, 'residual_rms': fit.residual_rms,
                    'steps': fit.steps}
        return {'method': self.method.value, 'dt_s': self.dt_s,
                'linear': axis(self.linear), 'angular': axis(self.angular),
                'v_b_mps': self.v_b.value, 'v_b_std_error': self.v_b.std_error,
                'omega_b_radps': self.omega_b.value,
                'omega_b_std_error': self.omega_b.std_error,
                'v_b_std_mps': self.v_b_std, 'omega_b_std_radps': self.omega_b_std,
                'notes': list(self.notes)}


def _aligned_commands(odom: TopicSeries, accel: TopicSeries) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the command (v_dot, omega_dot) in force at each odometry stamp, and a mask.

    In force: the latest command stamped at or before the odometry (within the stamp
    tolerance), no older than 1.5 command periods (median), as the bridge holds it.  In
    lockstep every odometry has a command of its own stamp; on the bus (``sim-can``, the
    chair) the odometry comes at the SYNC rate between the commands.
    """
    t_cmd = accel.stamp_s
    t_odom = odom.stamp_s
    i = np.searchsorted(t_cmd, t_odom + STAMP_TOLERANCE_S, side='right') - 1
    valid = i >= 0
    i = np.maximum(i, 0)
    period = float(np.median(np.diff(t_cmd))) if len(t_cmd) > 1 else 0.0
    found = valid & (t_odom - t_cmd[i] <= max(1.5 * period, STAMP_TOLERANCE_S))
    u = np.column_stack([accel['v_dot'][i], accel['omega_dot'][i]])
    u[~found] = 0.0
    return u, found


def fit_axis(v_enc: np.ndarray, u: np.ndarray, dt: np.ndarray, usable: np.ndarray,
             name: str) -> AxisFit:
    """
    Fit ``v[k+1] = alpha v[k] + (1 - alpha) (k v_set[k+1] + c)`` (module docstring).

    ``v_enc`` (n,), ``u`` command over each step (n,), ``dt`` step lengths (n - 1,),
    ``usable`` (n - 1,) which steps enter the fit.
    """
    v_set = np.concatenate([[v_enc[0]], v_enc[0] + np.cumsum(u[:-1] * dt)])
    rows = np.nonzero(usable)[0]
    if len(rows) < MIN_STEPS:
        raise IdentificationError(f'{name}: only {len(rows)} steps with a command and an '
                                  f'encoder velocity; need {MIN_STEPS}')
    design = np.column_stack([v_enc[rows], v_set[rows + 1], np.ones(len(rows))])
    target = v_enc[rows + 1]
    if np.ptp(v_set[rows + 1]) < 1e-6:
        raise IdentificationError(f'{name}: the command never changes the velocity setpoint; '
                                  'nothing to identify the gain from')
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    residual = target - design @ coef
    dof = max(len(rows) - 3, 1)
    sigma2 = float(residual @ residual) / dof
    cov = sigma2 * np.linalg.pinv(design.T @ design)
    alpha, p_gain, p_off = coef
    alpha_c = min(max(float(alpha), 0.0), 1.0 - 1e-9)
    one_minus = 1.0 - alpha_c
    gain = p_gain / one_minus
    offset = p_off / one_minus
    # delta method: d gain / d alpha = p_gain / (1 - alpha)^2
    var_gain = (cov[1, 1] / one_minus ** 2 + (p_gain / one_minus ** 2) ** 2 * cov[0, 0]
                + 2.0 * p_gain / one_minus ** 3 * cov[0, 1])
    var_off = (cov[2, 2] / one_minus ** 2 + (p_off / one_minus ** 2) ** 2 * cov[0, 0]
               + 2.0 * p_off / one_minus ** 3 * cov[0, 2])
    step = float(np.median(dt))
    if alpha_c > 0.0:
        tau = -step / math.log(alpha_c)
        tau_err = step / (alpha_c * math.log(alpha_c) ** 2) * math.sqrt(max(cov[0, 0], 0.0))
    else:
        tau, tau_err = 0.0, step * math.sqrt(max(cov[0, 0], 0.0))
    return AxisFit(Estimate(float(gain), math.sqrt(max(var_gain, 0.0))),
                   Estimate(float(tau), float(tau_err)),
                   Estimate(float(offset), math.sqrt(max(var_off, 0.0))),
                   float(np.sqrt(np.mean(residual ** 2))), len(rows))


def motion_from_poses(x: np.ndarray, y: np.ndarray, theta: np.ndarray, dt: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the constant (v, omega) that moves each pose to the next along an arc.

    The inverse of :func:`wheelchair_control.core.geometry.integrate_arc`; headings may be
    wrapped.  Shapes (n,) in, (n - 1,) out.
    """
    dtheta = (np.diff(theta) + np.pi) % (2.0 * np.pi) - np.pi
    dx = np.diff(x)
    dy = np.diff(y)
    chord = np.hypot(dx, dy)
    mid = theta[:-1] + 0.5 * dtheta
    sign = np.sign(dx * np.cos(mid) + dy * np.sin(mid))
    half = 0.5 * dtheta
    with np.errstate(divide='ignore', invalid='ignore'):
        factor = np.where(np.abs(half) < 1e-9, 1.0, half / np.sin(half))
    return sign * chord * factor / dt, dtheta / dt


def _interval_means(odom: TopicSeries, t_pose: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the mean encoder (v, omega) over each pose step and which steps had a sample."""
    t = odom.stamp_s
    lo = np.searchsorted(t, t_pose[:-1], side='left')
    hi = np.searchsorted(t, t_pose[1:], side='right')
    count = hi - lo
    cum_v = np.concatenate([[0.0], np.cumsum(odom['v'])])
    cum_w = np.concatenate([[0.0], np.cumsum(odom['omega'])])
    with np.errstate(divide='ignore', invalid='ignore'):
        v_mean = (cum_v[hi] - cum_v[lo]) / count
        w_mean = (cum_w[hi] - cum_w[lo]) / count
    return v_mean, w_mean, count >= 1


def _tracking_bias(bag: BagData, odom: TopicSeries
                   ) -> tuple[Estimate, Estimate, float, float, int]:
    pose = bag['pose']
    t_pose = pose.stamp_s
    if len(pose) < MIN_STEPS + 1:
        raise IdentificationError(f'{pose.topic!r}: {len(pose)} poses; need {MIN_STEPS + 1}')
    dt = np.diff(t_pose)
    v_true, w_true = motion_from_poses(pose['x'], pose['y'], pose['theta'], dt)
    # encoder velocity at each pose stamp, mean over the step
    j = np.searchsorted(odom.stamp_s, t_pose + STAMP_TOLERANCE_S, side='right') - 1
    ok = j >= 0
    j = np.maximum(j, 0)
    same = np.abs(odom.stamp_s[j] - t_pose) <= STAMP_TOLERANCE_S
    v_enc, w_enc = odom['v'][j], odom['omega'][j]
    v_mean = 0.5 * (v_enc[:-1] + v_enc[1:])
    w_mean = 0.5 * (w_enc[:-1] + w_enc[1:])
    usable = ok[:-1] & ok[1:] & same[:-1] & same[1:] & (dt > 0)
    n = int(usable.sum())
    if n < MIN_STEPS:
        # no common stamps (on a bus the odometry comes at the SYNC rate, stamped by the
        # SYNC): the mean of the encoder velocities sampled inside each pose step
        v_mean, w_mean, usable = _interval_means(odom, t_pose)
        usable &= dt > 0
        n = int(usable.sum())
    if n < MIN_STEPS:
        raise IdentificationError(f'only {n} pose steps with encoder velocities at the same '
                                  f'stamps; need {MIN_STEPS}')
    b_v = (v_true - v_mean)[usable]
    b_w = (w_true - w_mean)[usable]
    sv, sw = float(b_v.std(ddof=1)), float(b_w.std(ddof=1))
    return (Estimate(float(b_v.mean()), sv / math.sqrt(n)),
            Estimate(float(b_w.mean()), sw / math.sqrt(n)), sv, sw, n)


def identify_bag(bag: BagData, dt_s: float | None = None,
                 method: Method | None = None) -> Identification:
    """
    Identify the chair of ``bag`` (roles ``odom``, ``accel_cmd``, and ``pose`` if tracking).

    ``method`` defaults to tracking when the bag has a pose topic, else calibration.
    ``dt_s`` is only used to report the control period (default: median odometry step).
    """
    if not bag.has('odom') or not bag.has('accel_cmd'):
        raise IdentificationError('identification needs the odom and accel_cmd topics')
    if method is None:
        method = Method.TRACKING if bag.has('pose') else Method.CALIBRATION
    if method is Method.TRACKING and not bag.has('pose'):
        raise IdentificationError('a tracking-run identification needs a pose topic (the true '
                                  'pose: ground_truth or localisation)')
    odom, accel = bag['odom'], bag['accel_cmd']
    t = odom.stamp_s
    if len(t) < MIN_STEPS + 1:
        raise IdentificationError(f'{odom.topic!r}: {len(t)} messages; need {MIN_STEPS + 1}')
    dt = np.diff(t)
    u, found = _aligned_commands(odom, accel)
    usable = found[:-1] & (dt > 0)
    linear = fit_axis(odom['v'], u[:, 0], dt, usable, 'linear axis')
    angular = fit_axis(odom['omega'], u[:, 1], dt, usable, 'angular axis')
    notes = []
    if method is Method.CALIBRATION:
        v_b, omega_b = linear.offset, angular.offset
        v_std, w_std = 0.0, 0.0
        notes.append('bias from the encoder offsets of a wheels-lifted calibration run')
    else:
        v_b, omega_b, v_std, w_std, n = _tracking_bias(bag, odom)
        notes.append(f'bias from true pose against encoder velocity over {n} steps')
    # stamps are integer nanoseconds: the period to the microsecond, not its float noise
    period = round(float(np.median(dt)), 6) if dt_s is None else float(dt_s)
    return Identification(method, period, linear, angular, v_b, omega_b, v_std, w_std, notes)


def params_header(found: Identification, bag_path: str) -> str:
    """Return the comment header of an identified params file (values and uncertainty)."""
    lin, ang = found.linear, found.angular
    return '\n'.join([
        f'Identified by wheelchair-identify from {bag_path} ({found.method.value} run).',
        'Values +/- one standard error of the fit.',
        f'  linear actuator gain k_v   = {lin.gain.describe()}  '
        f'(time constant {lin.tau_s.describe()} s, residual {lin.residual_rms:.2g} m/s, '
        f'{lin.steps} steps)',
        f'  angular actuator gain k_w  = {ang.gain.describe()}  '
        f'(time constant {ang.tau_s.describe()} s, residual {ang.residual_rms:.2g} rad/s)',
        f'  bias v_b     = {found.v_b.describe()} m/s  (spread {found.v_b_std:.3g} m/s)',
        f'  bias omega_b = {found.omega_b.describe()} rad/s  (spread '
        f'{found.omega_b_std:.3g} rad/s)',
        'The paper model ignores the time constants; physical.motor_tau_* carry the linear one.',
        '',
    ])

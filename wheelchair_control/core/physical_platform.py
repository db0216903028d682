"""
A physical model of a rear-driven powered wheelchair: mass, inertia, two drives, encoders.

What it adds to the paper's unicycle (``paper_platform``):

- rigid-body dynamics with the gravity centre G ``a`` ahead of the axle (Fierro & Lewis form)::

      m (v' - a omega^2)        = F_r + F_l - F_resist
      (I_G + m a^2) omega' + m a v omega = (F_r - F_l) b / 2 - tau_resist

- two drives that integrate the commanded accelerations into wheel-speed setpoints (as the CAN
  bridge does) and track them with a PI velocity loop of their own gain and time constant
  (unmatched left and right), force-limited;
- true wheel radii that differ from the nominal one the encoders are converted with;
- quantised, noisy encoders: the controller sees velocities and odometry from counts;
- Coulomb and viscous rolling resistance, the yaw torque of casters set perpendicular at the
  start (fading as they swivel), and the paper's inclined course (section 4.2.4: a 2.5 cm step
  at 2.5 m, +10 % for 1.25 m, 1.2 m flat, -10 % for 1.25 m, then flat), as a height profile
  along the distance travelled;
- optionally the paper's bias velocities on the motion, as in the paper's model;
- optionally (off by default) wheel slip on a stretch of the path: a wheel slipping by ``s``
  turns ``1 / (1 - s)`` times as fast as its ground speed needs, so its encoder and its drive's
  velocity loop see a faster wheel than the chair moves (a wet patch under one wheel turns
  the chair); and caster flutter: a random yaw torque (Ornstein-Uhlenbeck, standard deviation
  ``caster_flutter_nm``, correlation time ``caster_flutter_tau_s``) held over each step, the
  casters' shimmy on an uneven floor; and an inertia the drives were not tuned for
  (``inertia_factor``: mass and yaw inertia in the equations of motion times the factor, the
  drives' PI gains still those of the nominal mass).

Integrated with semi-implicit Euler at ``substep_s``, exact arcs for the pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from wheelchair_control.core.bias import BiasConfig, BiasKind, BiasProcess
from wheelchair_control.core.controller import Command, Measurement
from wheelchair_control.core.geometry import integrate_arc, Pose
from wheelchair_control.core.paper_platform import WheelState

GRAVITY_MPS2 = 9.81
#: Speeds under which Coulomb friction is smoothed (tanh) [m/s], [rad/s].
_COULOMB_SMOOTH_MPS = 0.02
_COULOMB_SMOOTH_RADPS = 0.05

# The paper's inclined course, as (distance along the path [m], height [m]) knots.
INCLINE_KNOTS = np.array([
    (0.0, 0.0), (2.5, 0.0), (2.6, 0.025), (3.85, 0.025 + 0.125), (5.05, 0.025 + 0.125),
    (6.30, 0.025), (1e6, 0.025)])


@dataclass(frozen=True)
class PhysicalConfig:
    """Physical parameters (SI units); defaults: the paper's chair with a 77 kg user."""

    a_m: float = 0.25
    user_mass_kg: float = 77.0
    chair_mass_kg: float = 60.0
    inertia_kgm2: float = 12.0
    wheel_radius_m: float = 0.17
    wheel_separation_m: float = 0.56
    wheel_radius_left_m: float = 0.1695
    wheel_radius_right_m: float = 0.1705
    motor_gain_left: float = 0.97
    motor_gain_right: float = 1.03
    motor_tau_left_s: float = 0.15
    motor_tau_right_s: float = 0.12
    max_wheel_force_n: float = 400.0
    viscous_n_per_mps: float = 8.0
    coulomb_n: float = 15.0
    caster_torque_nm: float = 6.0
    caster_decay_m: float = 0.3
    encoder_counts_per_rev: int = 4096
    encoder_noise_counts: float = 0.5
    course: str = 'flat'
    substep_s: float = 0.002
    #: Slip ratio of each wheel on the stretch [slip_from_m, slip_to_m) of travel [-].
    slip_left: float = 0.0
    slip_right: float = 0.0
    slip_from_m: float = 0.0
    slip_to_m: float = 1e6
    caster_flutter_nm: float = 0.0
    caster_flutter_tau_s: float = 0.5
    #: Factor on the chair's inertia, translational and in yaw, that the drives' loops are
    #: not tuned for (their gains stay those of the nominal mass; weight and resistance stay)
    #: [-].
    inertia_factor: float = 1.0
    bias: BiasConfig = field(default_factory=lambda: BiasConfig(kind=BiasKind.NONE))

    @property
    def mass_kg(self) -> float:
        """Total mass [kg]."""
        return self.user_mass_kg + self.chair_mass_kg


def course_slope(course: str, distance_m: float) -> float:
    """Return the slope dh/ds [-] of the ground after ``distance_m`` of travel."""
    if course != 'incline':
        return 0.0
    knots = INCLINE_KNOTS
    i = int(np.searchsorted(knots[:, 0], distance_m, side='right')) - 1
    i = min(max(i, 0), len(knots) - 2)
    (s0, h0), (s1, h1) = knots[i], knots[i + 1]
    return float((h1 - h0) / (s1 - s0))


class PhysicalPlatform:
    """The physical wheelchair model (see the module docstring)."""

    def __init__(self, config: PhysicalConfig, seed: int = 0) -> None:
        self.config = config
        self.seed = seed
        self.bias = BiasProcess(config.bias, seed + 1)
        self.reset()

    def reset(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the chair at rest at C pose ``pose``, casters perpendicular, encoders at 0."""
        self.t = 0.0
        self._rng = np.random.default_rng(self.seed)
        self._x, self._y, self._theta = (float(p) for p in pose)
        self._ex, self._ey, self._etheta = self._x, self._y, self._theta
        self._v = 0.0
        self._w = 0.0
        self._v_set = 0.0
        self._w_set = 0.0
        self._int_left = 0.0
        self._int_right = 0.0
        self._angle_left = 0.0
        self._angle_right = 0.0
        self._counts_left = 0
        self._counts_right = 0
        self._enc_v = 0.0
        self._enc_w = 0.0
        self._wheel_vel = (0.0, 0.0)
        self._distance_m = 0.0
        self._v_true = 0.0
        self._w_true = 0.0
        self._flutter_rng = np.random.default_rng(self.seed + 2)
        self._flutter_nm = 0.0
        self.bias.reset()

    def _flutter_torque(self, dt_s: float) -> float:
        """Return the caster flutter torque [N m] held over the next step of ``dt_s``."""
        cfg = self.config
        if cfg.caster_flutter_nm <= 0.0:
            return 0.0
        decay = math.exp(-dt_s / cfg.caster_flutter_tau_s)
        self._flutter_nm = decay * self._flutter_nm + math.sqrt(1.0 - decay * decay) \
            * cfg.caster_flutter_nm * float(self._flutter_rng.standard_normal())
        return self._flutter_nm

    def _read_counts(self, angle_rad: float) -> int:
        cfg = self.config
        counts = angle_rad * cfg.encoder_counts_per_rev / (2.0 * math.pi)
        if cfg.encoder_noise_counts > 0.0:
            counts += cfg.encoder_noise_counts * float(self._rng.standard_normal())
        return int(math.floor(counts))

    def step(self, dt_s: float, command: Command) -> None:
        """Apply the acceleration command for ``dt_s`` seconds."""
        cfg = self.config
        m = cfg.mass_kg
        a = cfg.a_m
        half_b = 0.5 * cfg.wheel_separation_m
        m_inertial = cfg.inertia_factor * m
        inertia_c = cfg.inertia_factor * (cfg.inertia_kgm2 + m * a * a)
        r_nom = cfg.wheel_radius_m
        r_l, r_r = cfg.wheel_radius_left_m, cfg.wheel_radius_right_m
        # PI velocity loops: proportional gain gives the time constant on half the mass,
        # integral time 4 tau (well damped), both in force per wheel-speed error [N/(rad/s)].
        kp_l = 0.5 * m * r_l / cfg.motor_tau_left_s
        kp_r = 0.5 * m * r_r / cfg.motor_tau_right_s
        ki_l = kp_l / (4.0 * cfg.motor_tau_left_s)
        ki_r = kp_r / (4.0 * cfg.motor_tau_right_s)
        f_max = cfg.max_wheel_force_n
        v_b, w_b = self.bias.sample(dt_s)
        flutter = self._flutter_torque(dt_s)
        slipping = cfg.slip_left > 0.0 or cfg.slip_right > 0.0
        n_sub = max(1, int(round(dt_s / cfg.substep_s)))
        h = dt_s / n_sub
        v, w = self._v, self._w
        x, y, theta = self._x, self._y, self._theta
        dist = self._distance_m
        for _ in range(n_sub):
            self._v_set += command.v_dot * h
            self._w_set += command.omega_dot * h
            set_left = cfg.motor_gain_left * (self._v_set - half_b * self._w_set) / r_nom
            set_right = cfg.motor_gain_right * (self._v_set + half_b * self._w_set) / r_nom
            if slipping and cfg.slip_from_m <= dist < cfg.slip_to_m:
                r_l = cfg.wheel_radius_left_m * (1.0 - cfg.slip_left)
                r_r = cfg.wheel_radius_right_m * (1.0 - cfg.slip_right)
            else:
                r_l, r_r = cfg.wheel_radius_left_m, cfg.wheel_radius_right_m
            rate_left = (v - half_b * w) / r_l
            rate_right = (v + half_b * w) / r_r
            err_left = set_left - rate_left
            err_right = set_right - rate_right
            force_left = kp_l * err_left + ki_l * self._int_left
            force_right = kp_r * err_right + ki_r * self._int_right
            # force limits with conditional integration (anti-windup)
            if abs(force_left) < f_max:
                self._int_left += err_left * h
            else:
                force_left = math.copysign(f_max, force_left)
            if abs(force_right) < f_max:
                self._int_right += err_right * h
            else:
                force_right = math.copysign(f_max, force_right)
            resist = (cfg.viscous_n_per_mps * v
                      + cfg.coulomb_n * math.tanh(v / _COULOMB_SMOOTH_MPS)
                      + m * GRAVITY_MPS2 * course_slope(cfg.course, dist))
            resist_torque = (cfg.viscous_n_per_mps * half_b * half_b * w
                             + cfg.coulomb_n * half_b * math.tanh(w / _COULOMB_SMOOTH_RADPS)
                             + cfg.caster_torque_nm * math.exp(-dist / cfg.caster_decay_m)
                             * math.tanh(abs(v) / _COULOMB_SMOOTH_MPS)
                             + flutter * math.tanh(abs(v) / _COULOMB_SMOOTH_MPS))
            v_dot = (force_left + force_right - resist) / m_inertial + a * w * w
            w_dot = ((force_right - force_left) * half_b - resist_torque
                     - m_inertial * a * v * w) / inertia_c
            v += v_dot * h
            w += w_dot * h
            x, y, theta = integrate_arc(x, y, theta, v + v_b, w + w_b, h)
            self._angle_left += (v - half_b * w) / r_l * h
            self._angle_right += (v + half_b * w) / r_r * h
            dist += abs(v) * h
        self._v, self._w = v, w
        self._v_true, self._w_true = v + v_b, w + w_b
        self._x, self._y, self._theta = x, y, theta
        self._distance_m = dist
        # encoder view over the control period
        counts_left = self._read_counts(self._angle_left)
        counts_right = self._read_counts(self._angle_right)
        rad_per_count = 2.0 * math.pi / cfg.encoder_counts_per_rev
        vel_left = (counts_left - self._counts_left) * rad_per_count / dt_s
        vel_right = (counts_right - self._counts_right) * rad_per_count / dt_s
        self._counts_left, self._counts_right = counts_left, counts_right
        self._wheel_vel = (vel_left, vel_right)
        self._enc_v = 0.5 * r_nom * (vel_left + vel_right)
        self._enc_w = r_nom * (vel_right - vel_left) / cfg.wheel_separation_m
        self._ex, self._ey, self._etheta = integrate_arc(
            self._ex, self._ey, self._etheta, self._enc_v, self._enc_w, dt_s)
        self.t += dt_s

    def true_pose(self) -> Pose:
        """Return the true pose of C."""
        return Pose(self._x, self._y, self._theta)

    def encoder_pose(self) -> Pose:
        """Return the pose of C integrated from the encoder counts (nominal radius)."""
        return Pose(self._ex, self._ey, self._etheta)

    def encoder_velocity(self) -> tuple[float, float]:
        """Return (v, omega) at C from the encoder counts of the last period."""
        return self._enc_v, self._enc_w

    def true_velocity(self) -> tuple[float, float]:
        """Return the true (v, omega) at C at the end of the last step."""
        return self._v_true, self._w_true

    def wheels(self) -> WheelState:
        """Return encoder wheel positions (from counts) and velocities [rad, rad/s]."""
        rad_per_count = 2.0 * math.pi / self.config.encoder_counts_per_rev
        return WheelState(self._counts_left * rad_per_count, self._counts_right * rad_per_count,
                          self._wheel_vel[0], self._wheel_vel[1])

    def measurement(self) -> Measurement:
        """Return the controller's view: true pose of C and encoder velocities."""
        return Measurement(self._x, self._y, self._theta, self._enc_v, self._enc_w)

    def distance_m(self) -> float:
        """Return the distance travelled by C [m]."""
        return self._distance_m

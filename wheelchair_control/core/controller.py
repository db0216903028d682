"""
The tracking controller: kinematic law (ITC or KTC) + adaptive dynamic controller + limits.

One :meth:`TrackingController.step` per control period turns the measured platform state and
the reference into the acceleration command ``[v_dot, omega_dot]`` for the actuators, plus
diagnostics.  The node, the simulator, bag replay and the tuner all call this one function, so
that the same inputs give the same outputs everywhere.

Order inside a step (all in SI units):

1. kinematic law -> targets (v_T, omega_T) from the pose of C and the reference;
   with a feed-forward lead (beyond the paper; ``lead_v_s``, ``lead_omega_s``, 0 by default)
   the targets add ``lead * (v_dot_R, omega_dot_R)``, the reference's own accelerations: the
   velocity the reference will have ``lead`` seconds on, so that drives that lag their
   set-point reach it on time;
2. targets clamped to the velocity limits;
3. MRAC per axis -> acceleration, clamped to the acceleration limits and to what keeps the
   next measured velocity inside the velocity limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import enum
import math

from wheelchair_control.core.kinematic import (BiasEstimatorConfig, itc_error, ItcGains, ItcLaw,
                                               ktc_error, ktc_law, KtcGains, TrackingError)
from wheelchair_control.core.mrac import MracAxis, MracAxisConfig
from wheelchair_control.core.trajectories import Reference


class ControllerType(enum.Enum):
    """Which kinematic law runs in front of the MRAC."""

    ITC = 'itc'
    KTC = 'ktc'


@dataclass(frozen=True, slots=True)
class Measurement:
    """
    What the controller sees of the platform.

    ``x, y, theta``: pose of C (``base_link``) [m, m, rad], from a source that sees the true
    motion (ground truth in simulation, localisation on the chair).  ``v``, ``omega``: the
    actuator velocity from the wheel encoders [m/s, rad/s] (it does not contain the bias).
    """

    x: float
    y: float
    theta: float
    v: float
    omega: float


@dataclass(frozen=True, slots=True)
class Command:
    """Acceleration command for the actuators: v_dot [m/s^2], omega_dot [rad/s^2]."""

    v_dot: float
    omega_dot: float


@dataclass(frozen=True, slots=True)
class Diagnostics:
    """Everything a step computed, for topics, logs and reports."""

    error: TrackingError
    v_target: float
    omega_target: float
    theta_v: tuple[float, float]
    theta_omega: tuple[float, float]
    v_model: float
    omega_model: float
    v_b_hat: float
    omega_b_hat: float
    saturated: bool
    reversing: bool


@dataclass(frozen=True)
class Limits:
    """
    Finite limits on targets and commands, per axis (like diff_drive_controller's).

    Velocities [m/s, rad/s]: ``min_velocity_mps`` is the (negative) reverse limit.
    Accelerations [m/s^2, rad/s^2]: ``max_decel_mps2`` applies when slowing down.
    """

    max_velocity_mps: float = 1.5
    min_velocity_mps: float = -0.6
    max_accel_mps2: float = 10.0
    max_decel_mps2: float = 10.0
    max_omega_radps: float = 1.5
    max_alpha_radps2: float = 10.0

    def __post_init__(self) -> None:
        for name in ('max_velocity_mps', 'max_accel_mps2', 'max_decel_mps2',
                     'max_omega_radps', 'max_alpha_radps2'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'limit {name} must be finite and > 0, got {value}')
        if not (math.isfinite(self.min_velocity_mps) and self.min_velocity_mps <= 0.0):
            raise ValueError('limit min_velocity_mps must be finite and <= 0')


@dataclass(frozen=True)
class ControllerConfig:
    """Everything :class:`TrackingController` needs; built from params by ``core.config``."""

    controller_type: ControllerType = ControllerType.ITC
    a_m: float = 0.25
    itc_gains: ItcGains = field(default_factory=ItcGains)
    ktc_gains: KtcGains = field(default_factory=KtcGains)
    v_b_mps: float = 0.0
    omega_b_radps: float = 0.1
    bias_estimator: BiasEstimatorConfig = field(default_factory=BiasEstimatorConfig)
    mrac_v: MracAxisConfig = field(default_factory=MracAxisConfig)
    mrac_omega: MracAxisConfig = field(default_factory=MracAxisConfig)
    limits: Limits = field(default_factory=Limits)
    reverse_offset_m: float = 0.25
    reverse_hysteresis_mps: float = 0.02
    #: Feed-forward lead on the reference accelerations [s] (module docstring, step 1).
    lead_v_s: float = 0.0
    lead_omega_s: float = 0.0


def lead_shift(lead_s: float, velocity: float, acceleration: float) -> float:
    """
    Return the linear feed-forward lead's shift of a target: ``lead_s * acceleration``.

    The reference's velocity ``lead_s`` seconds on, but not past rest: a reference that brakes
    to rest stops at zero, so while it slows down the shift goes no further than ``-velocity``
    (a lead of 0.2 s at -0.5 m/s^2 set a target of -0.085 m/s 0.2 s before the end of a path,
    and the chair rolled back 1.2 cm, 6.2 cm short of it).  Linear axis only: a turn rate
    crosses zero on every S-bend of a figure-eight, and the rule there cost 0.4 cm of its
    lateral error.  Units: [s], [m/s], [m/s^2].
    """
    if lead_s <= 0.0:
        return 0.0
    shift = lead_s * acceleration
    if velocity * acceleration < 0.0 and abs(shift) > abs(velocity):
        return -velocity
    return shift


class TrackingController:
    """Kinematic law + MRAC with explicit state; :meth:`step` once per control period."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.itc = ItcLaw(config.a_m, config.itc_gains, config.v_b_mps, config.omega_b_radps,
                          config.bias_estimator, config.reverse_offset_m,
                          config.reverse_hysteresis_mps)
        self.mrac_v = MracAxis(config.mrac_v)
        self.mrac_omega = MracAxis(config.mrac_omega)
        self._is_itc = config.controller_type is ControllerType.ITC

    def reset(self, measured_v: float = 0.0, measured_omega: float = 0.0) -> None:
        """Return to the initial state (theta(0), bias means, forward), at the given velocity."""
        self.itc.reset()
        self.mrac_v.reset(measured_v)
        self.mrac_omega.reset(measured_omega)

    def step(self, dt_s: float, meas: Measurement, ref: Reference
             ) -> tuple[Command, Diagnostics]:
        """Return the acceleration command and diagnostics for one period of ``dt_s`` [s]."""
        cfg = self.config
        lim = cfg.limits
        if self._is_itc:
            v_t, w_t, err = self.itc.step(dt_s, meas.x, meas.y, meas.theta, ref)
        else:
            err = ktc_error(meas.x, meas.y, meas.theta, ref, cfg.a_m)
            v_t, w_t = ktc_law(err, ref, cfg.ktc_gains)
        v_t += lead_shift(cfg.lead_v_s, ref.v, ref.v_dot)
        if cfg.lead_omega_s > 0.0:  # a turn rate crosses zero on every S-bend: no rest rule
            w_t += cfg.lead_omega_s * ref.omega_dot
        # velocity limits on the targets
        v_t = min(max(v_t, lim.min_velocity_mps), lim.max_velocity_mps)
        w_t = min(max(w_t, -lim.max_omega_radps), lim.max_omega_radps)
        # acceleration limits, and no command that takes the next velocity past a limit
        v = meas.v
        if v > 0.0:
            v_lo, v_hi = -lim.max_decel_mps2, lim.max_accel_mps2
        elif v < 0.0:
            v_lo, v_hi = -lim.max_accel_mps2, lim.max_decel_mps2
        else:
            v_lo, v_hi = -lim.max_accel_mps2, lim.max_accel_mps2
        v_hi = min(v_hi, max((lim.max_velocity_mps - v) / dt_s, 0.0))
        v_lo = max(v_lo, min((lim.min_velocity_mps - v) / dt_s, 0.0))
        w = meas.omega
        w_hi = min(lim.max_alpha_radps2, max((lim.max_omega_radps - w) / dt_s, 0.0))
        w_lo = max(-lim.max_alpha_radps2, min((-lim.max_omega_radps - w) / dt_s, 0.0))
        u_v = self.mrac_v.step(dt_s, v_t, v, v_lo, v_hi)
        u_w = self.mrac_omega.step(dt_s, w_t, w, w_lo, w_hi)
        mv = self.mrac_v
        mw = self.mrac_omega
        saturated = u_v in (v_lo, v_hi) or u_w in (w_lo, w_hi)
        diag = Diagnostics(err, v_t, w_t, (mv.theta1, mv.theta2), (mw.theta1, mw.theta2),
                           mv.model, mw.model, self.itc.v_b_hat, self.itc.omega_b_hat,
                           saturated, self.itc.reversing)
        return Command(u_v, u_w), diag

    def error(self, meas: Measurement, ref: Reference) -> TrackingError:
        """Return the law's tracking error at ``meas`` without stepping any state."""
        cfg = self.config
        if self._is_itc:
            return itc_error(meas.x, meas.y, meas.theta, ref, self.itc.offset_m, cfg.a_m)
        return ktc_error(meas.x, meas.y, meas.theta, ref, cfg.a_m)

    def approach_mps(self, meas: Measurement, ref: Reference) -> float:
        """
        Return the speed [m/s] the law's position feedback asks for towards ``ref`` as it travels.

        ``K_x * x_e``, positive while the reference lies ahead of the tracked point in the
        direction of travel (behind it while ITC reverses).  What a chair left short of a
        reference that stopped still has to cover; a reference it passed gives a negative one.
        """
        err = self.error(meas, ref)
        k_x = self.config.itc_gains.k_x if self._is_itc else self.config.ktc_gains.k_x
        return k_x * err.x_e * (-1.0 if self._is_itc and self.itc.reversing else 1.0)

    def hold(self, meas: Measurement, ref: Reference, dt_s: float,
             time_constant_s: float | None = None) -> tuple[Command, Diagnostics]:
        """
        Return the command that holds the chair at rest, without stepping any state.

        What :class:`~wheelchair_control.core.control_loop.ControlLoop` sends while a reference
        that stands still holds the chair at rest (``hold_at_rest``): the braking of
        :func:`braking_command` on what is left of its speed (below ``standstill_velocity``;
        zero acceleration kept a chair that came to rest at 0.009 m/s rolling on at it), and
        this instant's diagnostics.
        """
        cfg = self.config
        err = self.error(meas, ref)
        mv, mw = self.mrac_v, self.mrac_omega
        diag = Diagnostics(err, 0.0, 0.0, (mv.theta1, mv.theta2), (mw.theta1, mw.theta2),
                           mv.model, mw.model, self.itc.v_b_hat, self.itc.omega_b_hat, False,
                           self.itc.reversing)
        return braking_command(dt_s, meas.v, meas.omega, cfg.limits, time_constant_s), diag


def braking_command(dt_s: float, v_mps: float, omega_radps: float, limits: Limits,
                    time_constant_s: float | None = None) -> Command:
    """
    Return the controlled deceleration to standstill from the measured velocities.

    ``-v / tau`` within the deceleration limits, ``tau`` = ``time_constant_s`` (at least
    ``dt_s``; ``dt_s`` by default: never past zero in one period, for a plant measured without
    delay).  On measurements that lag, ``tau`` must be a few delays long: a dead-beat stop on
    velocities 0.1-0.2 s old over-brakes, reverses and oscillates (seen in the fault campaign:
    +-0.4 m/s for seconds).  The command that nodes send when inputs go stale or the controller
    is disabled.
    """
    tau = dt_s if time_constant_s is None else max(dt_s, time_constant_s)
    u_v = -v_mps / tau
    u_v = min(max(u_v, -limits.max_decel_mps2), limits.max_decel_mps2)
    u_w = -omega_radps / tau
    u_w = min(max(u_w, -limits.max_alpha_radps2), limits.max_alpha_radps2)
    return Command(u_v, u_w)

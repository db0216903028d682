"""
The model-reference adaptive dynamic controller (the paper's eqs. 14-24), one axis at a time.

For the linear axis (the angular one is the same with its own lambda, gamma)::

    target_dot[k] = (target[k] - target[k-1]) / dt      target[-1] = 0 at rest (start step)
    e             = measured - model                    eq. (16): measured = encoder velocity
    u             = theta1 target_dot + theta2 (target - measured)          eq. (15)
    theta'        = -gamma e phi,  phi = (target_dot, target - measured)    eqs. (17), (18)
    model'        = target_dot + lambda (target - model)                    eq. (14)

The paper writes ``theta = -gamma int(...)`` yet gives theta(0) != 0: the laws are read as
differential laws from theta(0) (control-notes).  With a plant ``v' = k u`` they converge to
``theta* = (1/k, lambda/k)``.

``AdaptationMode.PAPER`` is exactly that law (forward Euler).  It diverges for high gains when
``k != 1``; ``AdaptationMode.ROBUST`` uses the normalised gradient
``theta' = -gamma e phi / (1 + phi.phi)``, optional leakage ``-sigma (theta - theta0)``, and
projects theta onto a box.  In both modes adaptation pauses while the output saturates
(anti-windup), so a limit never teaches the law a wrong gain.

**Drive lag in the velocity feedback** (beyond the paper; off with ``drive_tau_s = 0``).  On a
chair the acceleration command is integrated into the drives' velocity set-point, which the
drives follow with a lag of their own.  The feedback term ``theta2 (target - measured)`` then
integrates that lag into the set-point and winds it past the target: after a change of the
target the measured velocity overshoots (on the chair model, a turn-rate reversal over 1 s
overshoots by 30 % and rings for 1.5 s).  With ``drive_tau_s = tau > 0`` the axis keeps the
set-point it has commanded, ``s' = u``, and a first-order model of the drive, ``tau l' = s - l``,
and feeds back ``measured + (s - l)``: the velocity the drive is expected to reach once the lag
has passed (a Smith predictor).  What the model does not explain (gain mismatch, loads, bias)
is still in ``measured`` and still fed back; only the lag the model predicts is not::

    phi2 = target - (measured + s - l)        (drive_tau_s > 0)
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math


class AdaptationMode(enum.Enum):
    """How theta adapts."""

    PAPER = 'paper'
    ROBUST = 'robust'


@dataclass(frozen=True)
class MracAxisConfig:
    """
    Settings of one MRAC axis.

    ``lam`` [1/s] the reference-model bandwidth (the paper's lambda), ``gamma`` the adaptation
    rate, ``theta_init`` (theta1(0), theta2(0)), ``theta_min``/``theta_max`` the projection box
    and ``leakage`` [1/s] the sigma-modification rate, used in robust mode only.
    ``drive_tau_s`` [s]: time constant of the drive model whose predicted lag the velocity
    feedback leaves out (module docstring); 0: the paper's feedback on the measured velocity.
    """

    lam: float = 1.0
    gamma: float = 1.0
    theta_init: tuple[float, float] = (1.0, 0.0)
    mode: AdaptationMode = AdaptationMode.PAPER
    theta_min: tuple[float, float] = (0.05, 0.0)
    theta_max: tuple[float, float] = (10.0, 20.0)
    leakage: float = 0.0
    drive_tau_s: float = 0.0


class MracAxis:
    """One axis of the adaptive dynamic controller, with explicit state."""

    __slots__ = ('config', 'theta1', 'theta2', 'model', 'prev_target', 'target_dot', 'error',
                 'setpoint', 'lagged_setpoint', '_normalised', '_t1_lo', '_t1_hi', '_t2_lo',
                 '_t2_hi', '_t10', '_t20', '_tau')

    def __init__(self, config: MracAxisConfig) -> None:
        self.config = config
        self._normalised = config.mode is AdaptationMode.ROBUST
        self._t1_lo, self._t2_lo = config.theta_min
        self._t1_hi, self._t2_hi = config.theta_max
        self._t10, self._t20 = config.theta_init
        self._tau = config.drive_tau_s
        self.reset()

    def reset(self, measured: float = 0.0) -> None:
        """Start again from theta(0), at rest (or at ``measured`` velocity)."""
        self.theta1, self.theta2 = self.config.theta_init
        self.model = measured
        self.prev_target = measured
        self.target_dot = 0.0
        self.error = 0.0
        #: The set-point this axis has commanded (the integral of its commands) and the drive
        #: model's response to it, used when ``drive_tau_s > 0`` [m/s or rad/s].
        self.setpoint = measured
        self.lagged_setpoint = measured

    def step(self, dt_s: float, target: float, measured: float, u_min: float, u_max: float
             ) -> float:
        """
        Return the acceleration command for one control period ``dt_s`` [s].

        ``target`` is the kinematic controller's velocity, ``measured`` the actuator (encoder)
        velocity; the command is clamped to ``[u_min, u_max]``.
        """
        cfg = self.config
        target_dot = (target - self.prev_target) / dt_s
        e = measured - self.model
        if self._tau > 0.0:
            phi2 = target - (measured + self.setpoint - self.lagged_setpoint)
        else:
            phi2 = target - measured
        u = self.theta1 * target_dot + self.theta2 * phi2
        saturated = u > u_max or u < u_min
        if saturated:
            u = u_max if u > u_max else u_min
        else:
            rate = cfg.gamma * e * dt_s
            if self._normalised:
                rate /= 1.0 + target_dot * target_dot + phi2 * phi2
                leak = cfg.leakage * dt_s
                t1 = self.theta1 - rate * target_dot - leak * (self.theta1 - self._t10)
                t2 = self.theta2 - rate * phi2 - leak * (self.theta2 - self._t20)
                self.theta1 = min(max(t1, self._t1_lo), self._t1_hi)
                self.theta2 = min(max(t2, self._t2_lo), self._t2_hi)
            else:
                self.theta1 -= rate * target_dot
                self.theta2 -= rate * phi2
        self.model += (target_dot + cfg.lam * (target - self.model)) * dt_s
        self.prev_target = target
        self.target_dot = target_dot
        self.error = e
        if self._tau > 0.0:
            self._advance_drive_model(dt_s, u)
        return u

    def _advance_drive_model(self, dt_s: float, u: float) -> None:
        """Integrate the commanded set-point and its first-order drive model over ``dt_s``."""
        s0 = self.setpoint
        s1 = s0 + u * dt_s
        decay = math.exp(-dt_s / self._tau)
        # exact response of tau l' = s - l to s rising linearly from s0 to s1 over the period
        self.lagged_setpoint = (s1 + (self.lagged_setpoint - s0) * decay
                                - (s1 - s0) * self._tau / dt_s * (1.0 - decay))
        self.setpoint = s1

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
"""

from __future__ import annotations

from dataclasses import dataclass
import enum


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
    """

    lam: float = 1.0
    gamma: float = 1.0
    theta_init: tuple[float, float] = (1.0, 0.0)
    mode: AdaptationMode = AdaptationMode.PAPER
    theta_min: tuple[float, float] = (0.05, 0.0)
    theta_max: tuple[float, float] = (10.0, 20.0)
    leakage: float = 0.0


class MracAxis:
    """One axis of the adaptive dynamic controller, with explicit state."""

    __slots__ = ('config', 'theta1', 'theta2', 'model', 'prev_target', 'target_dot', 'error',
                 '_normalised', '_t1_lo', '_t1_hi', '_t2_lo', '_t2_hi', '_t10', '_t20')

    def __init__(self, config: MracAxisConfig) -> None:
        self.config = config
        self._normalised = config.mode is AdaptationMode.ROBUST
        self._t1_lo, self._t2_lo = config.theta_min
        self._t1_hi, self._t2_hi = config.theta_max
        self._t10, self._t20 = config.theta_init
        self.reset()

    def reset(self, measured: float = 0.0) -> None:
        """Start again from theta(0), at rest (or at ``measured`` velocity)."""
        self.theta1, self.theta2 = self.config.theta_init
        self.model = measured
        self.prev_target = measured
        self.target_dot = 0.0
        self.error = 0.0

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
        return u

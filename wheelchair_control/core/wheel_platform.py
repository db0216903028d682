"""
A platform moved by measured wheel speeds: what a chair does with what its drives turn.

The full-stack simulation (``wheelchair-bringup sim-can``) runs simulated CiA 402 drives behind
the real CAN bridge; their wheel speeds move this model.  It is the paper's kinematics (the
unicycle of eqs. 1-3 with the bias of eqs. 5-9 on the motion) written for wheels::

    v     = (r_l w_l + r_r w_r) / 2 + v_b
    omega = (r_r w_r - r_l w_l) / b + omega_b

with the true rolling radii ``r_l``, ``r_r`` (the drives' encoders only see the wheel angles)
and a bias drawn from a :class:`BiasProcess` once per period and held in between.  The period
``bias_period_s``, the control period (the paper's white bias per step).  Either the
platform's own clock starts each period (running only while the wheels turn), or, with
``external_bias_clock``, the caller does (:meth:`WheelDrivenPlatform.start_bias_period`), at
the instants it samples the pose: the bias then acts from one pose sample to the next, as in
``sim_platform`` and the core simulator.  The bias comes from the drives, so a chair whose
wheels stand still (brakes on, before the first command) does not drift, and no period starts
before they have first turned.  Steps may be of any length; the pose follows exact arcs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from wheelchair_control.core.bias import BiasConfig, BiasProcess
from wheelchair_control.core.geometry import integrate_arc, Pose


@dataclass(frozen=True)
class WheelPlatformConfig:
    """Geometry [m] and bias of the wheel-driven platform."""

    wheel_radius_left_m: float = 0.17
    wheel_radius_right_m: float = 0.17
    wheel_separation_m: float = 0.55
    bias: BiasConfig = field(default_factory=BiasConfig)
    bias_period_s: float = 0.1
    #: The caller starts each bias period (start_bias_period), not the platform's clock.
    external_bias_clock: bool = False


class WheelDrivenPlatform:
    """The true pose of C, moved by wheel speeds (see the module docstring)."""

    def __init__(self, config: WheelPlatformConfig, seed: int = 0) -> None:
        self.config = config
        self.bias = BiasProcess(config.bias, seed)
        self.reset()

    def reset(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the platform at rest at C pose ``pose``; restart the bias stream."""
        self.t = 0.0
        self._x, self._y, self._theta = (float(p) for p in pose)
        self._v = 0.0
        self._w = 0.0
        self._bias_age_s = 0.0
        self._turned = False
        self.bias.reset()
        self._v_b, self._w_b = self.bias.sample(self.config.bias_period_s)

    def step(self, dt_s: float, wheel_left_radps: float, wheel_right_radps: float) -> None:
        """Move for ``dt_s`` [s] with the wheels turning at the given speeds [rad/s]."""
        cfg = self.config
        if wheel_left_radps == 0.0 and wheel_right_radps == 0.0:
            self._v = self._w = 0.0
            self.t += dt_s
            return
        self._turned = True
        if not cfg.external_bias_clock and self._bias_age_s >= cfg.bias_period_s:
            self._bias_age_s -= cfg.bias_period_s
            self._v_b, self._w_b = self.bias.sample(cfg.bias_period_s)
        left = cfg.wheel_radius_left_m * wheel_left_radps
        right = cfg.wheel_radius_right_m * wheel_right_radps
        self._v = 0.5 * (left + right) + self._v_b
        self._w = (right - left) / cfg.wheel_separation_m + self._w_b
        self._x, self._y, self._theta = integrate_arc(self._x, self._y, self._theta, self._v,
                                                      self._w, dt_s)
        self._bias_age_s += dt_s
        self.t += dt_s

    def start_bias_period(self) -> None:
        """
        Start a bias period now and draw its bias (with ``external_bias_clock``).

        Until the wheels have first turned the first draw (made at :meth:`reset`) is kept, so
        that it is the bias of the first period in motion, as the first step's is in the core.
        """
        if self._turned:
            self._v_b, self._w_b = self.bias.sample(self.config.bias_period_s)

    def true_pose(self) -> Pose:
        """Return the true pose of C."""
        return Pose(self._x, self._y, self._theta)

    def true_velocity(self) -> tuple[float, float]:
        """Return the true (v [m/s], omega [rad/s]) at C over the last step, bias included."""
        return self._v, self._w

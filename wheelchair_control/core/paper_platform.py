"""
The paper's platform model: a unicycle with G offset ``a``, actuators and bias velocities.

State: pose of C, and the actuator velocities (v_m, omega_m) that the wheel encoders measure.
Input: the acceleration command [v_dot, omega_dot].  Over one step of ``dt``::

    v_m(k+1)  = v_m(k) + k_v u_v dt             omega_m likewise with k_w
    motion    = mean actuator velocity over the step + bias (v_b, omega_b)   eqs. (5)-(9)
    pose C    <- exact arc with the motion velocities

The bias is drawn from a :class:`BiasProcess` once per step and acts on the motion only, so
the encoders (and the encoder odometry) do not see it.  ``k_v = k_w = 1`` is the paper's ideal
plant; other gains are the "unknown actuator gains" the MRAC adapts to.

A velocity-controlled drive (``tau_v_s``, ``tau_omega_s`` > 0; 0, the default, is the paper's
plant): the command is integrated into a velocity set-point, as the CAN bridge does, and the
actuator velocity follows it with a first-order lag, solved exactly over the step::

    v_set(k+1) = v_set(k) + k_v u_v dt
    v_m'       = (v_set - v_m) / tau_v          motion: the exact mean of v_m over the step
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import NamedTuple, Protocol

from wheelchair_control.core.bias import BiasConfig, BiasProcess
from wheelchair_control.core.controller import Command, Measurement
from wheelchair_control.core.geometry import integrate_arc, Pose


class WheelState(NamedTuple):
    """Encoder view of the wheels: positions [rad] and velocities [rad/s], left and right."""

    position_left: float
    position_right: float
    velocity_left: float
    velocity_right: float


class Platform(Protocol):
    """What every simulated platform gives: the true motion and the encoder view, apart."""

    t: float

    def reset(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the platform at rest at the C pose ``pose``."""
        ...

    def step(self, dt_s: float, command: Command) -> None:
        """Apply ``command`` for ``dt_s`` seconds."""
        ...

    def true_pose(self) -> Pose:
        """Return the true pose of C."""
        ...

    def encoder_pose(self) -> Pose:
        """Return the pose of C integrated from the wheel encoders (odometry)."""
        ...

    def encoder_velocity(self) -> tuple[float, float]:
        """Return (v [m/s], omega [rad/s]) at C as the wheel encoders measure it."""
        ...

    def true_velocity(self) -> tuple[float, float]:
        """Return the true (v, omega) at C over the last step, bias included."""
        ...

    def wheels(self) -> WheelState:
        """Return the encoder view of the wheels."""
        ...

    def measurement(self) -> Measurement:
        """Return the controller's view: true pose of C, encoder velocity."""
        ...


@dataclass(frozen=True)
class PaperPlatformConfig:
    """Parameters of the paper's model; wheel geometry only serves ``joint_states``."""

    a_m: float = 0.25
    k_v: float = 1.0
    k_w: float = 1.0
    bias: BiasConfig = field(default_factory=BiasConfig)
    wheel_radius_m: float = 0.17
    wheel_separation_m: float = 0.56
    #: First-order lag of the velocity-controlled drives [s] (0: none, the paper's plant).
    tau_v_s: float = 0.0
    tau_omega_s: float = 0.0


def lag_step(v_set: float, v: float, rate: float, tau_s: float, dt_s: float
             ) -> tuple[float, float, float]:
    """
    Advance a first-order lag behind a ramping set-point over ``dt_s`` exactly.

    ``v_set`` ramps at ``rate`` (per s) from its value at the step's start; ``v`` follows with
    ``v' = (v_set - v) / tau_s``.  Returns (set-point, velocity at the end, mean velocity over
    the step).  ``tau_s = 0``: no lag, the velocity is the set-point.
    """
    set_end = v_set + rate * dt_s
    if tau_s <= 0.0:
        return set_end, set_end, 0.5 * (v_set + set_end)
    # e = v - v_set obeys e' = -e / tau - rate
    e0 = v - v_set
    decay = math.exp(-dt_s / tau_s)
    e_end = -rate * tau_s + (e0 + rate * tau_s) * decay
    e_mean = -rate * tau_s + (e0 + rate * tau_s) * tau_s / dt_s * (1.0 - decay)
    return set_end, set_end + e_end, 0.5 * (v_set + set_end) + e_mean


class PaperPlatform:
    """The paper's unicycle-with-bias model (see the module docstring)."""

    def __init__(self, config: PaperPlatformConfig, seed: int = 0) -> None:
        self.config = config
        self.bias = BiasProcess(config.bias, seed)
        self.reset()

    def reset(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the platform at rest at C pose ``pose`` and restart the bias stream."""
        self.t = 0.0
        self._x, self._y, self._theta = (float(p) for p in pose)
        self._ex, self._ey, self._etheta = self._x, self._y, self._theta
        self._v_m = 0.0
        self._w_m = 0.0
        self._v_set = 0.0
        self._w_set = 0.0
        self._v_true = 0.0
        self._w_true = 0.0
        self._wheel_left_rad = 0.0
        self._wheel_right_rad = 0.0
        self.bias.reset()

    def step(self, dt_s: float, command: Command) -> None:
        """Apply the acceleration command for ``dt_s`` seconds."""
        cfg = self.config
        v_b, w_b = self.bias.sample(dt_s)
        if cfg.tau_v_s > 0.0 or cfg.tau_omega_s > 0.0:
            self._v_set, v_new, v_mean = lag_step(self._v_set, self._v_m, cfg.k_v * command.v_dot,
                                                  cfg.tau_v_s, dt_s)
            self._w_set, w_new, w_mean = lag_step(self._w_set, self._w_m,
                                                  cfg.k_w * command.omega_dot, cfg.tau_omega_s,
                                                  dt_s)
        else:
            v_new = self._v_m + cfg.k_v * command.v_dot * dt_s
            w_new = self._w_m + cfg.k_w * command.omega_dot * dt_s
            v_mean = 0.5 * (self._v_m + v_new)
            w_mean = 0.5 * (self._w_m + w_new)
        self._v_true = v_mean + v_b
        self._w_true = w_mean + w_b
        self._x, self._y, self._theta = integrate_arc(
            self._x, self._y, self._theta, self._v_true, self._w_true, dt_s)
        self._ex, self._ey, self._etheta = integrate_arc(
            self._ex, self._ey, self._etheta, v_mean, w_mean, dt_s)
        half = 0.5 * cfg.wheel_separation_m
        self._wheel_left_rad += (v_mean - half * w_mean) * dt_s / cfg.wheel_radius_m
        self._wheel_right_rad += (v_mean + half * w_mean) * dt_s / cfg.wheel_radius_m
        self._v_m = v_new
        self._w_m = w_new
        self.t += dt_s

    def true_pose(self) -> Pose:
        """Return the true pose of C (heading unwrapped)."""
        return Pose(self._x, self._y, self._theta)

    def encoder_pose(self) -> Pose:
        """Return the encoder-odometry pose of C (no bias in it)."""
        return Pose(self._ex, self._ey, self._etheta)

    def encoder_velocity(self) -> tuple[float, float]:
        """Return the actuator velocities the encoders measure [m/s, rad/s]."""
        return self._v_m, self._w_m

    def true_velocity(self) -> tuple[float, float]:
        """Return the true motion velocities over the last step [m/s, rad/s]."""
        return self._v_true, self._w_true

    def wheels(self) -> WheelState:
        """Return the wheel positions and velocities implied by the actuator velocities."""
        cfg = self.config
        half = 0.5 * cfg.wheel_separation_m
        return WheelState(self._wheel_left_rad, self._wheel_right_rad,
                          (self._v_m - half * self._w_m) / cfg.wheel_radius_m,
                          (self._v_m + half * self._w_m) / cfg.wheel_radius_m)

    def measurement(self) -> Measurement:
        """Return the controller's view: true pose of C and encoder velocities."""
        return Measurement(self._x, self._y, self._theta, self._v_m, self._w_m)

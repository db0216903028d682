"""
A second dynamic structure: the velocity-level dynamic model of a differential-drive platform.

The model of Martins, Celeste, Carelli, Sarcinelli-Filho and Bastos-Filho ("An adaptive
dynamic controller for autonomous mobile robot trajectory tracking", Control Engineering
Practice 16(11), 2008) and De La Cruz and Carelli ("Dynamic model based formation control and
obstacle avoidance of multi-robot systems", Robotica 26(3), 2008): the platform takes
*velocity* references (u_ref, omega_ref), as commercial platforms with their own low-level
velocity loops do, and its velocities (u, omega) obey::

    u'     = (theta3 / theta1) omega^2 - (theta4 / theta1) u     + u_ref / theta1
    omega' = -(theta5 / theta2) u omega - (theta6 / theta2) omega + omega_ref / theta2

where theta1 ... theta6 lump the mass, inertia, the wheels, the motors and their PD velocity
loops.  theta1 [s], theta2 [s], theta3 [m s / rad^2], theta4 [-], theta5 [s/m], theta6 [-].
The default set is the one De La Cruz and Carelli publish for a Pioneer 3-DX carrying a laser
scanner (the AuRoRA toolbox of the Federal University of Vicosa lists the same values)
(theta = 0.2604, 0.2509, -0.000499, 0.9965, 0.00263, 1.0768): time constants
theta1/theta4 = 0.26 s and theta2/theta6 = 0.23 s, static gains 1.00 and 0.93, and a weak
coupling of the two axes.

Unlike the paper's model (``v' = u``) and the physical chair (forces, PI drive loops), the
structure is a velocity-level one with its own parameters.  As on the chair, the acceleration
command is integrated into the velocity references (the CAN bridge's job); the bias
velocities act on the motion only; the encoders see (u, omega) exactly.  Integrated with
classical Runge-Kutta at :data:`SUBSTEP_S`, exact arcs for the pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from wheelchair_control.core.bias import BiasConfig, BiasProcess
from wheelchair_control.core.controller import Command, Measurement
from wheelchair_control.core.geometry import integrate_arc, Pose
from wheelchair_control.core.paper_platform import WheelState

#: Integration step of the velocity dynamics [s].
SUBSTEP_S = 0.005
#: De La Cruz and Carelli's identified parameters (Robotica 26(3), 2008), a Pioneer 3-DX.
CARELLI_THETA = (0.2604, 0.2509, -0.000499, 0.9965, 0.00263, 1.0768)


@dataclass(frozen=True)
class VelocityPlatformConfig:
    """
    Parameters of the velocity-level model.

    ``theta``: theta1 ... theta6 (module docstring); ``bias``: the bias velocity process;
    wheel geometry only serves ``joint_states``.
    """

    theta: tuple[float, float, float, float, float, float] = CARELLI_THETA
    bias: BiasConfig = field(default_factory=BiasConfig)
    wheel_radius_m: float = 0.17
    wheel_separation_m: float = 0.56

    def __post_init__(self) -> None:
        if len(self.theta) != 6 or not all(math.isfinite(t) for t in self.theta):
            raise ValueError('the velocity model needs six finite parameters theta1..theta6')
        if self.theta[0] <= 0.0 or self.theta[1] <= 0.0:
            raise ValueError('theta1 and theta2 (the inertial terms) must be > 0')


def velocity_derivative(u: float, w: float, u_ref: float, w_ref: float,
                        theta: tuple[float, ...]) -> tuple[float, float]:
    """
    Return (u', omega') [m/s^2, rad/s^2] of the model at (u, omega) for references (u_ref, w_ref).

    ``u`` [m/s], ``w`` [rad/s]; ``theta``: theta1 ... theta6.
    """
    t1, t2, t3, t4, t5, t6 = theta
    return ((t3 * w * w - t4 * u + u_ref) / t1, (-t5 * u * w - t6 * w + w_ref) / t2)


class VelocityPlatform:
    """The velocity-level platform (see the module docstring)."""

    def __init__(self, config: VelocityPlatformConfig, seed: int = 0) -> None:
        self.config = config
        self.bias = BiasProcess(config.bias, seed)
        self.reset()

    def reset(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the platform at rest at C pose ``pose`` and restart the bias stream."""
        self.t = 0.0
        self._x, self._y, self._theta = (float(p) for p in pose)
        self._ex, self._ey, self._etheta = self._x, self._y, self._theta
        self._u = 0.0
        self._w = 0.0
        self._u_ref = 0.0
        self._w_ref = 0.0
        self._v_true = 0.0
        self._w_true = 0.0
        self._wheel_left_rad = 0.0
        self._wheel_right_rad = 0.0
        self.bias.reset()

    def step(self, dt_s: float, command: Command) -> None:
        """Apply the acceleration command (integrated into the references) for ``dt_s`` s."""
        theta = self.config.theta
        v_b, w_b = self.bias.sample(dt_s)
        n_sub = max(1, int(math.ceil(dt_s / SUBSTEP_S - 1e-9)))
        h = dt_s / n_sub
        u, w = self._u, self._w
        x, y, th = self._x, self._y, self._theta
        ex, ey, eth = self._ex, self._ey, self._etheta
        half = 0.5 * self.config.wheel_separation_m
        radius = self.config.wheel_radius_m
        u_sum = 0.0
        w_sum = 0.0
        for i in range(n_sub):
            r0u = self._u_ref + command.v_dot * h * i
            r0w = self._w_ref + command.omega_dot * h * i
            r1u, r1w = r0u + 0.5 * command.v_dot * h, r0w + 0.5 * command.omega_dot * h
            r2u, r2w = r0u + command.v_dot * h, r0w + command.omega_dot * h
            k1 = velocity_derivative(u, w, r0u, r0w, theta)
            k2 = velocity_derivative(u + 0.5 * h * k1[0], w + 0.5 * h * k1[1], r1u, r1w, theta)
            k3 = velocity_derivative(u + 0.5 * h * k2[0], w + 0.5 * h * k2[1], r1u, r1w, theta)
            k4 = velocity_derivative(u + h * k3[0], w + h * k3[1], r2u, r2w, theta)
            u_new = u + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            w_new = w + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            u_mean = 0.5 * (u + u_new)
            w_mean = 0.5 * (w + w_new)
            x, y, th = integrate_arc(x, y, th, u_mean + v_b, w_mean + w_b, h)
            ex, ey, eth = integrate_arc(ex, ey, eth, u_mean, w_mean, h)
            self._wheel_left_rad += (u_mean - half * w_mean) * h / radius
            self._wheel_right_rad += (u_mean + half * w_mean) * h / radius
            u_sum += u_mean
            w_sum += w_mean
            u, w = u_new, w_new
        self._u_ref += command.v_dot * dt_s
        self._w_ref += command.omega_dot * dt_s
        self._u, self._w = u, w
        self._v_true = u_sum / n_sub + v_b
        self._w_true = w_sum / n_sub + w_b
        self._x, self._y, self._theta = x, y, th
        self._ex, self._ey, self._etheta = ex, ey, eth
        self.t += dt_s

    def true_pose(self) -> Pose:
        """Return the true pose of C (heading unwrapped)."""
        return Pose(self._x, self._y, self._theta)

    def encoder_pose(self) -> Pose:
        """Return the encoder-odometry pose of C (no bias in it)."""
        return Pose(self._ex, self._ey, self._etheta)

    def encoder_velocity(self) -> tuple[float, float]:
        """Return the platform velocities the encoders measure [m/s, rad/s]."""
        return self._u, self._w

    def true_velocity(self) -> tuple[float, float]:
        """Return the true motion velocities over the last step [m/s, rad/s]."""
        return self._v_true, self._w_true

    def wheels(self) -> WheelState:
        """Return the wheel positions and velocities implied by the platform velocities."""
        cfg = self.config
        half = 0.5 * cfg.wheel_separation_m
        return WheelState(self._wheel_left_rad, self._wheel_right_rad,
                          (self._u - half * self._w) / cfg.wheel_radius_m,
                          (self._u + half * self._w) / cfg.wheel_radius_m)

    def measurement(self) -> Measurement:
        """Return the controller's view: true pose of C and encoder velocities."""
        return Measurement(self._x, self._y, self._theta, self._u, self._w)

"""
Setpoint limiter: integrates acceleration commands into velocity setpoints within limits.

One :class:`AxisLimiter` per axis (linear x, angular z), with diff_drive_controller's vocabulary:
``max_velocity``, ``min_velocity`` (the reverse limit, <= 0), ``max_acceleration``,
``max_deceleration`` and ``max_jerk``, all finite and positive (the reverse limit negative).
Acceleration is the rate that increases ``|v|``; deceleration the rate that decreases it.

The state is explicit: ``(velocity, acceleration)`` per axis.  :meth:`AxisLimiter.step` takes
``dt`` and a wanted acceleration, applies, in order, the jerk limit, the acceleration/deceleration
limit and the velocity limits, and returns the new state.  Whatever the input (NaN, inf, 1e300),
the output respects every limit.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from wheelchair_control.core.errors import ConfigError


@dataclass(frozen=True)
class AxisLimits:
    """
    Limits of one axis, in the axis' units (m/s or rad/s, and their derivatives).

    Attributes
    ----------
    max_velocity:
        Highest forward (or counter-clockwise) velocity, > 0.
    min_velocity:
        Lowest velocity, <= 0 (the reverse limit; 0 forbids reversing).
    max_acceleration:
        Highest rate of increase of ``|v|``, > 0.
    max_deceleration:
        Highest rate of decrease of ``|v|``, > 0 (used by the watchdog ramp).
    max_jerk:
        Highest rate of change of the acceleration, > 0.

    """

    max_velocity: float
    min_velocity: float
    max_acceleration: float
    max_deceleration: float
    max_jerk: float

    def __post_init__(self) -> None:
        for name in ('max_velocity', 'max_acceleration', 'max_deceleration', 'max_jerk'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f'limit {name} must be finite and > 0, got {value!r}')
        if not (math.isfinite(self.min_velocity) and self.min_velocity <= 0.0):
            raise ConfigError(f'limit min_velocity must be finite and <= 0, got '
                              f'{self.min_velocity!r}')


@dataclass(frozen=True)
class AxisState:
    """Velocity and acceleration of one axis after a limiter step."""

    velocity: float = 0.0
    acceleration: float = 0.0


def _clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


class AxisLimiter:
    """
    Integrate a wanted acceleration into a limited velocity, one axis.

    Parameters
    ----------
    limits:
        The axis' limits.

    """

    def __init__(self, limits: AxisLimits) -> None:
        self.limits = limits
        self.state = AxisState()
        self._jerk_accel = 0.0  # acceleration that the jerk limit starts from [unit/s^2]

    def reset(self, velocity: float = 0.0) -> None:
        """Restart from ``velocity`` (clipped to the velocity limits) at zero acceleration."""
        lim = self.limits
        velocity = velocity if math.isfinite(velocity) else 0.0
        self.state = AxisState(_clip(velocity, lim.min_velocity, lim.max_velocity), 0.0)
        self._jerk_accel = 0.0

    def rebase_towards_rest(self, velocity: float) -> bool:
        """
        Move the velocity to ``velocity`` if it lies between rest and it; return True if so.

        A stop that starts from where the wheels are, not from a setpoint that leads them
        (:meth:`~wheelchair_control.can.bridge_core.BridgeCore._rebase_stop`).  The
        acceleration is kept (the caller's step drops it or brakes on from it); a velocity of
        the other sign, at rest or farther from rest is left alone.
        """
        v0 = self.state.velocity
        if not (math.isfinite(velocity) and v0 * velocity > 0.0 and abs(velocity) < abs(v0)):
            return False
        self.state = AxisState(velocity, self.state.acceleration)
        return True

    def bound_to(self, velocity: float, acceleration: float) -> AxisState:
        """Set the velocity that an outside bound (the wheel-speed limit) imposed this step."""
        self._jerk_accel = 0.0
        self.state = AxisState(velocity, acceleration)
        return self.state

    def _accel_bounds(self, velocity: float) -> tuple[float, float]:
        """Return the (lowest, highest) acceleration allowed at ``velocity``."""
        lim = self.limits
        if velocity > 0.0:
            return -lim.max_deceleration, lim.max_acceleration
        if velocity < 0.0:
            return -lim.max_acceleration, lim.max_deceleration
        return -lim.max_acceleration, lim.max_acceleration

    def step(self, dt_s: float, wanted_acceleration: float,
             release: bool = False) -> AxisState:
        """
        Advance by ``dt_s`` towards ``wanted_acceleration`` and return the new state.

        Parameters
        ----------
        dt_s:
            Time step [s]; non-finite or non-positive steps leave the state unchanged.
        wanted_acceleration:
            Commanded acceleration [unit/s^2]; NaN is treated as 0 (the caller drops and counts
            NaN commands before they get here), infinities are clipped.
        release:
            An acceleration of the other sign than the wanted one is dropped at once, not
            unwound at the jerk limit (:meth:`step_towards`' targets: a stop or a released
            stick never goes on accelerating, issue 15's search: +0.064 m/s after ``~/halt``).

        """
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            return self.state
        lim = self.limits
        if math.isnan(wanted_acceleration):
            wanted_acceleration = 0.0
        if release and self._jerk_accel * wanted_acceleration < 0.0:
            self._jerk_accel = 0.0
        v0, a0 = self.state.velocity, self._jerk_accel
        da_max = lim.max_jerk * dt_s
        accel = _clip(wanted_acceleration, a0 - da_max, a0 + da_max)
        low, high = self._accel_bounds(v0)
        accel = _clip(accel, low, high)
        velocity = v0 + accel * dt_s
        # Do not cross zero within a step: a decelerating axis stops at zero, and stays there
        # until asked to move (its acceleration is reset, not carried through zero).
        if v0 > 0.0 > velocity or v0 < 0.0 < velocity:
            self._jerk_accel = 0.0
            self.state = AxisState(0.0, 0.0)
            return self.state
        # Velocity limits; a velocity already outside them (the limits were just lowered) comes
        # back at the deceleration limit rather than in one step.
        high = max(lim.max_velocity, v0 - lim.max_deceleration * dt_s)
        low = min(lim.min_velocity, v0 + lim.max_deceleration * dt_s)
        clipped = _clip(velocity, low, high)
        if clipped != velocity:
            # The velocity bound, not the command, set this step: the jerk limiter restarts from
            # zero acceleration so that nothing is left to unwind past the bound.
            self._jerk_accel = 0.0
            self.state = AxisState(clipped, (clipped - v0) / dt_s)
            return self.state
        self._jerk_accel = accel
        self.state = AxisState(velocity, accel)
        return self.state

    def stop_time_bound_s(self) -> float:
        """
        Return an upper bound of the time a ramp to zero takes from the current state [s].

        The jerk limit first turns the acceleration ``a0`` (at worst pushing ``|v|`` up) into
        the deceleration ``d``: at most ``(|a0| + d) / j``, during which ``|v|`` grows by at
        most ``a0^2 / (2 j)``; then ``|v|`` falls at no less than ``d`` (the ramp's rate near
        zero is ``min(|v| / dt, sqrt(2 j |v|))``, which only shortens it).  Infinite limits are
        not possible (:class:`AxisLimits` checks them).
        """
        lim = self.limits
        v = abs(self.state.velocity)
        a0 = abs(self._jerk_accel)
        j, d = lim.max_jerk, lim.max_deceleration
        return (a0 + d) / j + (v + a0 * a0 / (2.0 * j)) / d

    def acceleration_towards(self, dt_s: float, target_velocity: float,
                             stop: bool = False) -> float:
        """
        Return the acceleration that brings the velocity to ``target_velocity`` without overshoot.

        The jerk-limited braking distance bounds the acceleration by ``sqrt(2 j |dv|)``.  With
        ``stop`` the deceleration limit is used, as the command watchdog ramps down.
        """
        if not math.isfinite(target_velocity):
            target_velocity = 0.0
        lim = self.limits
        target_velocity = _clip(target_velocity, lim.min_velocity, lim.max_velocity)
        dv = target_velocity - self.state.velocity
        if dv == 0.0 or not (math.isfinite(dt_s) and dt_s > 0.0):
            return 0.0
        rate = min(abs(dv) / dt_s, math.sqrt(2.0 * lim.max_jerk * abs(dv)))
        if stop:
            rate = min(rate, lim.max_deceleration)
        return math.copysign(rate, dv)


@dataclass(frozen=True)
class BodyLimits:
    """Limits of both axes and of each wheel."""

    linear: AxisLimits
    angular: AxisLimits
    max_wheel_velocity_rad_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_wheel_velocity_rad_s)
                and self.max_wheel_velocity_rad_s > 0.0):
            raise ConfigError('limit max_wheel_velocity_rad_s must be finite and > 0, got '
                              f'{self.max_wheel_velocity_rad_s!r}')


def limit_wheel_speeds(left_rad_s: float, right_rad_s: float,
                       max_rad_s: float) -> tuple[float, float]:
    """
    Scale (left, right) wheel speeds [rad/s] together so that neither exceeds ``max_rad_s``.

    Scaling both keeps the path curvature; non-finite inputs give (0, 0).
    """
    if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
        return 0.0, 0.0
    peak = max(abs(left_rad_s), abs(right_rad_s))
    if peak <= max_rad_s:
        return left_rad_s, right_rad_s
    scale = max_rad_s / peak
    return left_rad_s * scale, right_rad_s * scale


@dataclass(frozen=True)
class WheelSetpoint:
    """The output of one :class:`BodyLimiter` step."""

    v_m_s: float
    omega_rad_s: float
    accel_m_s2: float
    alpha_rad_s2: float
    left_rad_s: float
    right_rad_s: float


class BodyLimiter:
    """
    Both axes and the wheel-speed limit together.

    Parameters
    ----------
    limits:
        Axis and wheel limits.
    geometry:
        Converts (v, omega) to wheel speeds.  Any object with ``body_to_wheels`` and
        ``wheels_to_body`` (:class:`wheelchair_control.can.units.DriveGeometry`).

    """

    def __init__(self, limits: BodyLimits, geometry) -> None:
        self.limits = limits
        self.geometry = geometry
        self.linear = AxisLimiter(limits.linear)
        self.angular = AxisLimiter(limits.angular)

    def reset(self) -> None:
        """Restart at rest."""
        self.linear.reset()
        self.angular.reset()

    @property
    def at_rest(self) -> bool:
        """Return True when both velocity setpoints are exactly zero."""
        return self.linear.state.velocity == 0.0 and self.angular.state.velocity == 0.0

    def stop_time_bound_s(self) -> float:
        """Return an upper bound of the time a ramp of both axes to zero takes [s]."""
        return max(self.linear.stop_time_bound_s(), self.angular.stop_time_bound_s())

    def step(self, dt_s: float, accel_m_s2: float, alpha_rad_s2: float,
             release: bool | tuple[bool, bool] = False) -> WheelSetpoint:
        """
        Integrate wanted accelerations over ``dt_s`` [s] and return the wheel setpoint.

        When the wheel-speed limit scales the wheels down, the axis states are set to what the
        wheels will do, so that the integrators never wind up past the wheels.  ``release``
        (both axes, or (linear, angular)): see :meth:`AxisLimiter.step`.
        """
        lin_release, ang_release = (release, release) if isinstance(release, bool) else release
        lin = self.linear.step(dt_s, accel_m_s2, lin_release)
        ang = self.angular.step(dt_s, alpha_rad_s2, ang_release)
        left, right = self.geometry.body_to_wheels(lin.velocity, ang.velocity)
        left_lim, right_lim = limit_wheel_speeds(left, right,
                                                 self.limits.max_wheel_velocity_rad_s)
        if (left_lim, right_lim) != (left, right):
            v, omega = self.geometry.wheels_to_body(left_lim, right_lim)
            lin = self.linear.bound_to(v, lin.acceleration)
            ang = self.angular.bound_to(omega, ang.acceleration)
        return WheelSetpoint(lin.velocity, ang.velocity, lin.acceleration, ang.acceleration,
                             left_lim, right_lim)

    def step_towards(self, dt_s: float, v_m_s: float, omega_rad_s: float,
                     stop: bool = False) -> WheelSetpoint:
        """
        Step towards target velocities (teleoperation, or a ramp to zero with ``stop``).

        An acceleration away from the target is dropped at once (``release``), so a stop or a
        stick let go never goes on speeding the chair up for ``a / j``.
        """
        accel = self.linear.acceleration_towards(dt_s, v_m_s, stop)
        alpha = self.angular.acceleration_towards(dt_s, omega_rad_s, stop)
        return self.step(dt_s, accel, alpha, release=True)

"""
Unit conversions between the platform, the wheels and the drives.

Three levels, SI first:

- body: linear velocity ``v`` [m/s] and angular velocity ``omega`` [rad/s] at the axle mid-point C;
- wheel: wheel angular velocity [rad/s] and angle [rad], left and right, positive forward;
- drive: motor encoder increments [inc] and increments per second [inc/s], the units of 0x6064,
  0x606C and 0x60FF in this package's EDS.  A drive mounted mirrored (``inverted``) counts
  backwards when its wheel turns forward.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from wheelchair_control.core.errors import ConfigError


@dataclass(frozen=True)
class DriveGeometry:
    """
    Wheel and drive-train geometry.

    Attributes
    ----------
    left_wheel_radius_m, right_wheel_radius_m:
        Rolling radii [m] (measured separately: tyre wear and pressure differ).
    wheel_separation_m:
        Distance between the two wheel contact points [m].
    gear_ratio:
        Motor revolutions per wheel revolution [-].
    encoder_counts_per_rev:
        Encoder increments per motor revolution [inc/rev].
    left_inverted, right_inverted:
        True when the drive counts backwards for a forward-turning wheel.

    """

    left_wheel_radius_m: float
    right_wheel_radius_m: float
    wheel_separation_m: float
    gear_ratio: float
    encoder_counts_per_rev: int
    left_inverted: bool = False
    right_inverted: bool = False

    def __post_init__(self) -> None:
        for name in ('left_wheel_radius_m', 'right_wheel_radius_m', 'wheel_separation_m',
                     'gear_ratio'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f'geometry: {name} must be finite and > 0, got {value!r}')
        if self.encoder_counts_per_rev <= 0:
            raise ConfigError('geometry: encoder_counts_per_rev must be > 0, got '
                              f'{self.encoder_counts_per_rev!r}')

    @property
    def counts_per_wheel_rad(self) -> float:
        """Return the encoder increments per wheel radian [inc/rad]."""
        return self.gear_ratio * self.encoder_counts_per_rev / (2.0 * math.pi)

    def body_to_wheels(self, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
        """
        Return the (left, right) wheel angular velocities [rad/s] for a body velocity.

        Parameters
        ----------
        v_m_s:
            Linear velocity at C [m/s].
        omega_rad_s:
            Angular velocity [rad/s], positive counter-clockwise (REP 103).

        """
        half = 0.5 * self.wheel_separation_m
        return ((v_m_s - half * omega_rad_s) / self.left_wheel_radius_m,
                (v_m_s + half * omega_rad_s) / self.right_wheel_radius_m)

    def wheels_to_body(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """Return (v [m/s], omega [rad/s]) for (left, right) wheel velocities [rad/s]."""
        left_m_s = left_rad_s * self.left_wheel_radius_m
        right_m_s = right_rad_s * self.right_wheel_radius_m
        return 0.5 * (left_m_s + right_m_s), (right_m_s - left_m_s) / self.wheel_separation_m

    def _sign(self, side: str) -> float:
        if side == 'left':
            return -1.0 if self.left_inverted else 1.0
        if side == 'right':
            return -1.0 if self.right_inverted else 1.0
        raise ValueError(f'side must be left or right, got {side!r}')

    def wheel_to_drive_velocity(self, side: str, wheel_rad_s: float) -> int:
        """Return the target velocity [inc/s] (0x60FF) for a wheel speed [rad/s], rounded."""
        return int(round(self._sign(side) * wheel_rad_s * self.counts_per_wheel_rad))

    def drive_to_wheel_velocity(self, side: str, drive_inc_s: int) -> float:
        """Return the wheel speed [rad/s] for a drive velocity [inc/s] (0x606C)."""
        return self._sign(side) * drive_inc_s / self.counts_per_wheel_rad

    def drive_to_wheel_angle(self, side: str, drive_inc: int) -> float:
        """Return the wheel angle [rad] for a drive position [inc] (0x6064)."""
        return self._sign(side) * drive_inc / self.counts_per_wheel_rad


def position_delta_inc(new_inc: int, old_inc: int, bits: int = 32) -> int:
    """
    Return ``new - old`` for a wrapping signed position counter [inc].

    A 32-bit position actual value wraps after 2**31 increments; the delta between two readings
    one SYNC period apart is always far smaller, so the shortest signed difference is the motion.
    """
    span = 1 << bits
    delta = (new_inc - old_inc) % span
    if delta >= span // 2:
        delta -= span
    return delta


#: Defaults of the torque-mode speed loop (the ``torque.*`` parameters take theirs from here).
SPEED_KP_PER_S = 15.0
SPEED_KI_PER_S2 = 60.0
MAX_TORQUE_PERMILLE = 1000
OVERSPEED_MARGIN_RAD_S = 1.0
OVERSPEED_FAULT_MARGIN_RAD_S = 3.0
OVERSPEED_FAULT_TIME_S = 0.5


@dataclass(frozen=True)
class TorqueModel:
    """
    Nominal rigid-body model of profile torque (mode 4), and the settings of its speed loop.

    The model maps accelerations to wheel torques.  An approximation: it ignores rolling
    resistance, caster drag, slope and the offset of the centre of mass from the axle, and uses a
    nominal mass and yaw inertia.  It is the feed-forward of the bridge's speed loop
    (:class:`~wheelchair_control.can.torque_loop.TorqueLoop`), which closes around it on the
    wheel velocities that the drives measure; the loop holds the chair on a slope and brakes a
    wheel that runs over its speed limit.

    Attributes
    ----------
    mass_kg:
        Nominal mass of chair and user [kg].
    yaw_inertia_kg_m2:
        Nominal inertia about the vertical axis through C [kg m^2].
    motor_rated_torque_nm:
        Rated torque of the motor (0x6076, here in N m) [N m].
    speed_kp_per_s:
        Proportional gain of the speed loop [1/s]: body acceleration per speed error, the same
        for the linear [m/s^2 per m/s] and angular [rad/s^2 per rad/s] axis; the nominal
        mass and yaw inertia turn it into torque.
    speed_ki_per_s2:
        Integral gain of the speed loop [1/s^2]: body acceleration per integrated speed error.
        A constant slope of ``g sin(theta)`` leaves the chair ``g sin(theta) / speed_ki`` down
        the slope from where it was held (at the defaults: 1.1 cm at 4 degrees).
    max_torque_permille:
        Torque limit of the loop [per mille of rated motor torque], at most 1000.
    overspeed_margin_rad_s:
        A wheel measured faster than the wheel-speed limit plus this gets full braking torque
        against its motion; a wheel this far off its setpoint with the torque at its limit
        lags [rad/s].
    overspeed_fault_margin_rad_s:
        A wheel measured faster than the wheel-speed limit plus this latches FAULT [rad/s]
        (more than ``overspeed_margin_rad_s``).
    overspeed_fault_time_s:
        A wheel over its braking bound, or lagging, for longer than this latches FAULT [s].

    """

    mass_kg: float
    yaw_inertia_kg_m2: float
    motor_rated_torque_nm: float
    speed_kp_per_s: float = SPEED_KP_PER_S
    speed_ki_per_s2: float = SPEED_KI_PER_S2
    max_torque_permille: int = MAX_TORQUE_PERMILLE
    overspeed_margin_rad_s: float = OVERSPEED_MARGIN_RAD_S
    overspeed_fault_margin_rad_s: float = OVERSPEED_FAULT_MARGIN_RAD_S
    overspeed_fault_time_s: float = OVERSPEED_FAULT_TIME_S

    def __post_init__(self) -> None:
        for name in ('mass_kg', 'yaw_inertia_kg_m2', 'motor_rated_torque_nm', 'speed_kp_per_s',
                     'speed_ki_per_s2', 'overspeed_margin_rad_s', 'overspeed_fault_time_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f'torque model: {name} must be finite and > 0, got {value!r}')
        if not 1 <= self.max_torque_permille <= 1000:
            raise ConfigError('torque model: max_torque_permille must be 1 to 1000, got '
                              f'{self.max_torque_permille!r}')
        fault = self.overspeed_fault_margin_rad_s
        if not (math.isfinite(fault) and fault > self.overspeed_margin_rad_s):
            raise ConfigError('torque model: overspeed_fault_margin_rad_s must be finite and > '
                              f'overspeed_margin_rad_s ({self.overspeed_margin_rad_s!r}), got '
                              f'{fault!r}')

    def wheel_torques_nm(self, geometry: DriveGeometry, accel_m_s2: float,
                         alpha_rad_s2: float) -> tuple[float, float]:
        """
        Return the (left, right) wheel torques [N m] for a body acceleration.

        From ``F_l + F_r = m a`` and ``(F_r - F_l) b / 2 = I alpha``.
        """
        half_force = 0.5 * self.mass_kg * accel_m_s2
        turn_force = self.yaw_inertia_kg_m2 * alpha_rad_s2 / geometry.wheel_separation_m
        return ((half_force - turn_force) * geometry.left_wheel_radius_m,
                (half_force + turn_force) * geometry.right_wheel_radius_m)

    def wheel_torque_limit_nm(self, geometry: DriveGeometry) -> float:
        """Return the wheel torque of ``max_torque_permille`` [N m] (through the gear)."""
        return self.max_torque_permille / 1000.0 * self.motor_rated_torque_nm * geometry.gear_ratio

    def drive_torque_permille(self, geometry: DriveGeometry, side: str,
                              wheel_torque_nm: float) -> int:
        """Return the target torque (0x6071) [per mille of rated motor torque], rounded."""
        motor_nm = wheel_torque_nm / geometry.gear_ratio
        return int(round(geometry._sign(side) * 1000.0 * motor_nm / self.motor_rated_torque_nm))

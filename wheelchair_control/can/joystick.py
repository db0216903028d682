"""
The occupant's joystick as a velocity command (no ROS in here).

The ``can_bridge`` node takes the joystick two ways and hands both to :class:`JoystickMapping`:

``sensor_msgs/Joy`` on ``joy`` (:meth:`JoystickMapping.from_axes`)
    With ``joystick.deadman_button`` (>= 0) the stick is neutral unless that button is held
    (a resting or stuck axis cannot drive the chair).
    Two axes, each a deflection in [-1, 1]: ``joystick.axis_linear`` (forward) and
    ``joystick.axis_angular`` (turn left), each multiplied by its ``joystick.scale_*`` (its sign
    flips an axis that counts the other way).  A deflection within ``joystick.deadband`` is 0;
    beyond it the deflection is rescaled so that it grows from 0 at the deadband to 1 at the end
    stop (no step at the deadband's edge), then multiplied by the user's maximum speed
    (``joystick.max_linear_velocity``, ``joystick.max_angular_velocity``).
``geometry_msgs/TwistStamped`` on ``joystick`` (:meth:`JoystickMapping.from_twist`)
    A velocity already scaled by the joystick's own driver: clipped to the user's maximum
    speeds; its deflection is the velocity as a fraction of those maxima, with the same
    deadband (a velocity within the deadband's fraction of the maximum is 0).

Either gives a :class:`JoystickCommand`: the velocity [m/s, rad/s] and whether the stick is
*deflected* (some axis beyond the deadband), which is what takes the chair from autonomy
(:class:`~wheelchair_control.can.bridge_core.BridgeCore`, run state ``MANUAL``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence


@dataclass(frozen=True)
class JoystickConfig:
    """
    The joystick's mapping (parameters ``joystick.*`` of the bridge).

    Attributes
    ----------
    axis_linear, axis_angular:
        Indices in ``Joy.axes`` of the forward and the turn axis.
    scale_linear, scale_angular:
        Factor of each axis (its sign flips the axis) [-].
    deadband:
        Deflection under which an axis counts as neutral, a fraction of full deflection [-].
    max_linear_velocity_m_s, max_angular_velocity_rad_s:
        The user's maximum speeds at full deflection [m/s], [rad/s].
    deadman_button:
        Index in ``Joy.buttons`` of the button that must be held for the stick to drive;
        -1: none.

    """

    axis_linear: int = 1
    axis_angular: int = 0
    scale_linear: float = 1.0
    scale_angular: float = 1.0
    deadband: float = 0.1
    max_linear_velocity_m_s: float = 0.6
    max_angular_velocity_rad_s: float = 0.8
    deadman_button: int = -1

    def __post_init__(self) -> None:
        if not 0.0 <= self.deadband < 1.0:
            raise ValueError(f'deadband must be in [0, 1), not {self.deadband!r}')
        if self.max_linear_velocity_m_s <= 0.0 or self.max_angular_velocity_rad_s <= 0.0:
            raise ValueError('the maximum joystick speeds must be > 0')


@dataclass(frozen=True)
class JoystickCommand:
    """
    One joystick reading as a command.

    Attributes
    ----------
    v_m_s, omega_rad_s:
        Commanded linear [m/s] and angular [rad/s] velocity (0 within the deadband).
    deflected:
        Some axis is beyond the deadband: the occupant is driving.

    """

    v_m_s: float
    omega_rad_s: float
    deflected: bool


class JoystickMapping:
    """Turn joystick axes or a joystick twist into a :class:`JoystickCommand`."""

    def __init__(self, config: JoystickConfig) -> None:
        self.config = config

    def _shaped(self, deflection: float) -> float:
        """Return the deflection [-1, 1] with the deadband removed and rescaled (NaN kept)."""
        if not math.isfinite(deflection):
            return deflection
        band = self.config.deadband
        magnitude = min(abs(deflection), 1.0)
        if magnitude <= band:
            return 0.0
        return math.copysign((magnitude - band) / (1.0 - band), deflection)

    def from_axes(self, axes: Sequence[float], buttons: Sequence[int] = ()
                  ) -> JoystickCommand | None:
        """
        Map ``Joy.axes`` (and ``Joy.buttons``) to a command; ``None`` when an axis is missing.

        Non-finite axes give a non-finite command (the bridge's gate drops and counts it).
        With a deadman button that is not held (or not in ``buttons``) the command is neutral.
        """
        cfg = self.config
        if max(cfg.axis_linear, cfg.axis_angular) >= len(axes):
            return None
        if cfg.deadman_button >= 0 and not (cfg.deadman_button < len(buttons)
                                            and buttons[cfg.deadman_button]):
            return JoystickCommand(0.0, 0.0, deflected=False)
        linear = self._shaped(cfg.scale_linear * float(axes[cfg.axis_linear]))
        angular = self._shaped(cfg.scale_angular * float(axes[cfg.axis_angular]))
        return JoystickCommand(linear * cfg.max_linear_velocity_m_s,
                               angular * cfg.max_angular_velocity_rad_s,
                               deflected=linear != 0.0 or angular != 0.0)

    def from_twist(self, v_m_s: float, omega_rad_s: float) -> JoystickCommand:
        """Map a joystick velocity [m/s, rad/s] to a command: clipped, with the deadband."""
        cfg = self.config
        linear = self._shaped(v_m_s / cfg.max_linear_velocity_m_s)
        angular = self._shaped(omega_rad_s / cfg.max_angular_velocity_rad_s)
        # A twist is a velocity: within the deadband it is 0, beyond it it is kept as given
        # (clipped), not rescaled (the driver has shaped it already).
        v = 0.0 if linear == 0.0 else _clip(v_m_s, cfg.max_linear_velocity_m_s)
        omega = 0.0 if angular == 0.0 else _clip(omega_rad_s, cfg.max_angular_velocity_rad_s)
        return JoystickCommand(v, omega, deflected=v != 0.0 or omega != 0.0)


def _clip(value: float, limit: float) -> float:
    if not math.isfinite(value):
        return value
    return max(-limit, min(limit, value))


__all__ = ['JoystickCommand', 'JoystickConfig', 'JoystickMapping']

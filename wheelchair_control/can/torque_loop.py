"""
The speed loop of profile torque (mode 4): :class:`TorqueLoop` (no ROS in here).

In mode 4 the drives take a torque, not a velocity: nothing in them holds the chair on a slope.
The bridge closes the speed loop itself, once per SYNC period, on the wheel velocities that the
drives measure (0x606C in their TPDO), towards the limiter's velocity setpoint.

Structure
---------
Per body axis (linear ``v`` and angular ``omega`` at C), a PI loop with the limiter's
acceleration as feed-forward::

    a     = a_ref     + kp (v_ref     - v)     + ki int(v_ref     - v)     dt
    alpha = alpha_ref + kp (omega_ref - omega) + ki int(omega_ref - omega) dt

then the nominal :class:`~wheelchair_control.can.units.TorqueModel` turns ``(a, alpha)`` into
the two wheel torques.  Per axis rather than per wheel: the chair's dynamics are decoupled in
(v, omega), not in (left, right) (a torque on one wheel moves both), so the gains are one
bandwidth [1/s] whatever the mass and inertia, a slope loads the linear axis only, and the
nominal model is already a body-axis model.  Per wheel are what the wheels do alone: the torque
limit and the over-speed braking.

Timing
------
The drives take the RPDO at the SYNC that follows it and sample their velocity at that SYNC;
the bridge sees the sample in the next period.  The measured speed is therefore one SYNC period
old when the torque computed from it starts to act (two when TPDO2 lags TPDO1); the error is
taken against the setpoint of that period, ``v_ref - a_ref T``, so that a ramp leaves no
steady error.  The integral advances once per new measurement (by the time between the
samples, at most :data:`MAX_INTEGRATION_PERIODS` periods); a call between two SYNCs (an
accel_cmd that moves the wheels at once) recomputes the torque without integrating.

Gains (``torque.speed_kp``, ``torque.speed_ki``)
------------------------------------------------
``kp`` 15 1/s and ``ki`` 60 1/s^2: for the nominal mass the linear axis is then
``s^2 + kp s + ki`` (damping 0.97, 7.7 rad/s), and a constant slope ``g sin(theta)`` leaves
the chair ``g sin(theta) / ki`` down the slope from where the loop took it over (1.1 cm at 4
degrees, 1.6 cm on a 10 % slope), with no steady speed error.  At 100 Hz, with one period of
delay (and the hold of the RPDO), the open loop crosses over at 15.5 rad/s with 62 degrees of
phase margin (a delay margin of about 70 ms more); the discrete loop stays stable for a plant
gain up to 6.4 times the nominal (a chair 6.4 times lighter than ``torque.mass``), 3.9 times
with two periods of delay (53 degrees).  :func:`check_params` refuses
gains with ``kp T > 0.25`` or ``ki > kp^2 / 2``, which are stable at the nominal mass with two
periods of delay.

Anti-windup
-----------
The torque limit is ``torque.max_torque`` per mille of the rated torque (at most 1000, the
range of 0x6071).  Over it, both wheels are scaled together (the path keeps its curvature), and
the integral does not take a step that would raise the peak torque; each integral is also
clamped to what the torque limit can give on its axis.

Over-speed
----------
A wheel measured faster than ``limits.wheel.max_velocity + torque.overspeed_margin`` gets the
full braking torque against its motion (and the integrals stop).  A wheel faster than
``limits.wheel.max_velocity + torque.overspeed_fault_margin``, or over the braking bound for
longer than ``torque.overspeed_fault_time_s``, returns a fault reason in
:attr:`TorqueCommand.fault`: the bridge latches FAULT on it.  So does a chair that cannot
follow: the torque at its limit and a wheel more than ``torque.overspeed_margin`` off its
setpoint for longer than ``torque.overspeed_fault_time_s`` (a slope too steep for the torque, a
stalled wheel), well before it reaches the over-speed bounds.

No feedback
-----------
Feedback that is missing, not finite, or older than :data:`FEEDBACK_MAX_AGE_PERIODS` periods
gives the feed-forward torque alone: no proportional or integral torque, and the integral is not
advanced (it resumes when feedback returns).  After :data:`FEEDBACK_FAULT_PERIODS` periods
without usable feedback the loop returns a fault reason (0.1 s at 100 Hz, before the bridge's
TPDO watchdog at ``drives.heartbeat_timeout_s``, which misses TPDOs that arrive unusable).

Stopping at zero
----------------
A PI speed loop is a position loop in disguise: its integral is ``ki`` times how far the chair
has run ahead of (or fallen behind) the integrated setpoint, plus whatever holds it against the
slope.  A chair that brakes later than its setpoint (a stop that begins while the loop still
learns the slope, a controller that keeps braking on a lagging chair) arrives at zero with an
integral that pulls it back to where the setpoint stopped: through zero and into a reverse
nobody asked for (issue 18's search, profile torque: -0.072 m/s after a controller stop on a
6 degree slope).  So, as the limiter's :class:`~wheelchair_control.can.limiter.AxisLimiter` ("a
decelerating axis stops at zero, and stays there until asked to move"), an axis whose measured
velocity crosses zero while it brakes stops there: the integral's push on through zero is
dropped, down to the integral of the last sample at which the chair and the setpoint moved the
same way, the setpoint steady (its acceleration within :data:`HOLD_MAX_FF`: while it
accelerates the integral also carries the inertia the model misses, and a hold taken there
pushed a chair stopped on the flat on at 0.056 m/s, issue 18's search) and within the torque
limit (what held the chair against the slope and the rolling resistance on its way), so that
the integral holds the chair where it stopped, and the setpoint's own acceleration and the
proportional term take it on when it is asked to move (a requested reversal re-bases at the
crossing too, as the limiter resets its acceleration there).  The bridge, for its part, holds a
setpoint braked to zero there while the chair still rolls the other way
(``BridgeCore._braking_stays_at_zero``).  Braking:
the setpoint has moved in the chair's direction since the axis last stopped (not a chair held
at rest since the enable, swinging about zero on a slope), and the setpoint of the previous
sample was not ahead of the chair.  A measured velocity that only touches zero, an over-speed
wheel under full braking and the first sample after a reset or lost feedback do not re-base.

Reset
-----
Outside Operation Enabled (either drive) the loop gives zero torque and forgets its integrals,
so each enable starts from zero.  :meth:`TorqueLoop.reset` does the same on demand (enable,
recover); a reset while the loop holds the chair on a slope lets it roll again by about
``g sin(theta) / ki`` before the integral holds it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping, Sequence

from wheelchair_control.can.drive import Feedback
from wheelchair_control.can.limiter import BodyLimits, WheelSetpoint
from wheelchair_control.can.units import DriveGeometry, TorqueModel
from wheelchair_control.core.errors import ConfigError

#: Feedback older than this many SYNC periods (on the monotonic clock) counts as absent: one or
#: two lost TPDOs are ridden through on the last sample [-].
FEEDBACK_MAX_AGE_PERIODS = 3.5
#: Enabled without usable feedback for longer than this many SYNC periods latches FAULT: in
#: mode 4 nothing else holds the chair (the bridge's TPDO watchdog misses a drive that sends
#: TPDOs with an unusable velocity) [-].
FEEDBACK_FAULT_PERIODS = 10
#: Longest step of the integral, in SYNC periods (after lost feedback) [-].
MAX_INTEGRATION_PERIODS = 5
#: The setpoint's largest acceleration at which the integral is taken as what holds the chair
#: (a steady setpoint; while it accelerates the integral also carries the inertia the model
#: misses) [m/s^2 linear, rad/s^2 angular].
HOLD_MAX_FF = 0.1
#: Highest ``torque.speed_kp`` times the SYNC period accepted [-] (a discrete loop with two
#: periods of delay is unstable from 0.62).
MAX_KP_PERIOD = 0.25
#: Highest ``torque.speed_ki / torque.speed_kp**2`` accepted [-] (damping >= 0.71).
MAX_KI_OVER_KP2 = 0.5

SIDES = ('left', 'right')


@dataclass(frozen=True)
class WheelSpeeds:
    """
    The wheel velocities that the drives measured at one SYNC.

    Attributes
    ----------
    left_rad_s, right_rad_s:
        Wheel angular velocities [rad/s], positive forward.
    sampled_mono_s:
        Monotonic time of the older of the two TPDOs [s].

    """

    left_rad_s: float
    right_rad_s: float
    sampled_mono_s: float


def wheel_speeds(geometry: DriveGeometry,
                 feedback: Sequence[Feedback | None]) -> WheelSpeeds | None:
    """Return the (left, right) drives' latest velocities as wheel speeds (None: one missing)."""
    left, right = feedback
    if left is None or right is None:
        return None
    return WheelSpeeds(geometry.drive_to_wheel_velocity('left', left.velocity_inc_s),
                       geometry.drive_to_wheel_velocity('right', right.velocity_inc_s),
                       min(left.received_monotonic_s, right.received_monotonic_s))


@dataclass(frozen=True)
class TorqueCommand:
    """
    The output of one :meth:`TorqueLoop.step`.

    Attributes
    ----------
    left_permille, right_permille:
        Target torques (0x6071) [per mille of rated motor torque], signed for each drive's
        mounting.
    fault:
        Why the bridge must latch FAULT (over-speed), or ``''``.
    closed:
        True when feedback was used (False: the feed-forward alone, or not enabled).
    braking:
        (left, right): the wheel is over-speed and gets the full braking torque.
    speed_error:
        (v [m/s], omega [rad/s]) error against the setpoint of the measured period.
    integral:
        (linear [m/s^2], angular [rad/s^2]) integral terms.

    """

    left_permille: int
    right_permille: int
    fault: str = ''
    closed: bool = False
    braking: tuple[bool, bool] = (False, False)
    speed_error: tuple[float, float] = (0.0, 0.0)
    integral: tuple[float, float] = (0.0, 0.0)


def _finite_or_zero(value: float) -> float:
    return value if math.isfinite(value) else 0.0


class TorqueLoop:
    """
    The per-axis PI speed loop of mode 4 with over-speed braking (module docstring).

    Parameters
    ----------
    model:
        Nominal model (the feed-forward) and the loop's gains and bounds.
    geometry:
        Wheel radii, separation, gear, and the drives' mounting.
    limits:
        The limiter's limits (``max_wheel_velocity_rad_s``: the over-speed bounds start there).
    period_s:
        SYNC period [s].

    """

    def __init__(self, model: TorqueModel, geometry: DriveGeometry, limits: BodyLimits,
                 period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ConfigError(f'torque loop: period_s must be finite and > 0, got {period_s!r}')
        self.model = model
        self.geometry = geometry
        self.max_wheel_velocity_rad_s = limits.max_wheel_velocity_rad_s
        self.period_s = period_s
        self.limit_nm = model.wheel_torque_limit_nm(geometry)
        rl, rr = geometry.left_wheel_radius_m, geometry.right_wheel_radius_m
        #: What the torque limit can give on each axis: (linear [m/s^2], angular [rad/s^2]).
        self.integral_max = (self.limit_nm * (1.0 / rl + 1.0 / rr) / model.mass_kg,
                             self.limit_nm / max(rl, rr) * geometry.wheel_separation_m
                             / model.yaw_inertia_kg_m2)
        self.reset()

    def reset(self) -> None:
        """Forget the integrals, the last sample and the over-speed timers."""
        self._integral = (0.0, 0.0)
        self._last_sample_mono_s: float | None = None
        self._overspeed_since: list[float | None] = [None, None]
        self._lagging_since_mono_s: float | None = None
        self._unusable_since_mono_s: float | None = None
        #: Stopping at zero (module docstring), per axis (linear, angular): the (v, omega)
        #: measured at the last new sample (None: none since a reset or a gap), the setpoint's
        #: velocity then, the directions (+1, -1) the setpoint moved in since the last stop at
        #: zero, and the integral while it last moved without braking.
        self._last_speeds: tuple[float, float] | None = None
        self._last_reference: tuple[float, float] = (0.0, 0.0)
        self._armed: tuple[set[float], set[float]] = (set(), set())
        self._moving_integral = [0.0, 0.0]
        #: The latest output (for diagnostics).
        self.last = TorqueCommand(0, 0)

    @property
    def integral(self) -> tuple[float, float]:
        """Return the (linear [m/s^2], angular [rad/s^2]) integral terms."""
        return self._integral

    def step(self, now_mono_s: float | None, reference: WheelSetpoint,
             measured: WheelSpeeds | None, enabled: bool) -> TorqueCommand:
        """
        Return the drives' target torques for this period.

        Parameters
        ----------
        now_mono_s:
            Monotonic time [s] the feedback's age is judged at (None: not judged).
        reference:
            The limiter's setpoint: velocities [m/s], [rad/s] and accelerations [m/s^2],
            [rad/s^2].
        measured:
            The latest wheel speeds (None: no feedback).
        enabled:
            Both drives are in Operation Enabled; if not, zero torque and a reset.

        """
        self.last = self._step(now_mono_s, reference, measured, enabled)
        return self.last

    def _step(self, now_mono_s: float | None, reference: WheelSetpoint,
              measured: WheelSpeeds | None, enabled: bool) -> TorqueCommand:
        if not enabled:
            self.reset()
            return TorqueCommand(0, 0)
        ff = (_finite_or_zero(reference.accel_m_s2), _finite_or_zero(reference.alpha_rad_s2))
        measured = self._usable(now_mono_s, measured)
        if measured is None:
            self._last_speeds = None  # no crossing is judged across a gap
            left_nm, right_nm = self._limited(self._torques(ff, (0.0, 0.0), (0.0, 0.0)))
            return TorqueCommand(self._permille('left', left_nm),
                                 self._permille('right', right_nm), self._open_fault(now_mono_s),
                                 integral=self._integral)
        self._unusable_since_mono_s = None
        period = self.period_s
        v, omega = self.geometry.wheels_to_body(measured.left_rad_s, measured.right_rad_s)
        # the setpoint of the period that the drives measured
        reference_velocity = (_finite_or_zero(reference.v_m_s),
                              _finite_or_zero(reference.omega_rad_s))
        error = (reference_velocity[0] - ff[0] * period - v,
                 reference_velocity[1] - ff[1] * period - omega)
        last = self._last_sample_mono_s
        dt = period if last is None else min(max(0.0, measured.sampled_mono_s - last),
                                             MAX_INTEGRATION_PERIODS * period)
        new_sample = last is None or measured.sampled_mono_s > last
        if new_sample:
            self._last_sample_mono_s = measured.sampled_mono_s
        braking, fault = self._overspeed(measured)
        if new_sample:
            self._stop_at_zero((v, omega), any(braking))
        if dt > 0.0 and not any(braking):
            ki = self.model.speed_ki_per_s2
            new = (self._clamped(0, self._integral[0] + ki * error[0] * dt),
                   self._clamped(1, self._integral[1] + ki * error[1] * dt))
            grown = self._peak(self._torques(ff, error, new))
            if grown <= self.limit_nm or grown <= self._peak(
                    self._torques(ff, error, self._integral)):
                self._integral = new
        unlimited = self._torques(ff, error, self._integral)
        if new_sample:
            self._track_setpoint(reference_velocity, ff, (v, omega),
                                 self._peak(unlimited) > self.limit_nm or any(braking))
        if not fault:
            fault = self._lagging(measured.sampled_mono_s, error,
                                  self._peak(unlimited) > self.limit_nm)
        torques = list(self._limited(unlimited))
        speeds = (measured.left_rad_s, measured.right_rad_s)
        for i in range(2):
            if braking[i]:
                torques[i] = -math.copysign(self.limit_nm, speeds[i])
        return TorqueCommand(self._permille('left', torques[0]),
                             self._permille('right', torques[1]), fault, True,
                             (braking[0], braking[1]), (error[0], error[1]), self._integral)

    # ------------------------------------------------------------------ parts

    def _usable(self, now_mono_s: float | None,
                measured: WheelSpeeds | None) -> WheelSpeeds | None:
        """Return ``measured`` if it is there, finite and fresh, else None."""
        if measured is None or not all(math.isfinite(x) for x in (
                measured.left_rad_s, measured.right_rad_s, measured.sampled_mono_s)):
            return None
        if (now_mono_s is not None and now_mono_s - measured.sampled_mono_s
                > FEEDBACK_MAX_AGE_PERIODS * self.period_s):
            return None
        return measured

    def _open_fault(self, now_mono_s: float | None) -> str:
        """Return a fault reason once the loop has run without usable feedback for too long."""
        if now_mono_s is None:
            return ''
        since = self._unusable_since_mono_s
        if since is None:
            self._unusable_since_mono_s = now_mono_s
            return ''
        bound_s = FEEDBACK_FAULT_PERIODS * self.period_s
        if now_mono_s - since <= bound_s:
            return ''
        return (f'torque mode: no usable wheel speed from the drives for {now_mono_s - since:.3f} '
                f's (> {bound_s:g} s): the speed loop cannot hold the chair')

    def _stop_at_zero(self, speeds: tuple[float, float], overspeed: bool) -> None:
        """
        Re-base the integral of an axis that braked through zero (module docstring).

        ``speeds``: the (v, omega) of the new sample.  Before the integral takes this sample's
        step: the step of a crossing would carry the braking on.
        """
        before = self._last_speeds
        self._last_speeds = speeds
        if before is None or overspeed:
            return
        integral = list(self._integral)
        for i in range(2):
            was, now = before[i], speeds[i]
            if not (was > 0.0 > now or was < 0.0 < now):
                continue
            direction = 1.0 if was > 0.0 else -1.0
            if direction not in self._armed[i]:
                continue  # not a motion the setpoint asked for (holding at rest)
            if self._last_reference[i] * direction >= abs(was):
                continue  # not braking: the setpoint was ahead of the chair
            self._armed[i].clear()
            # the push on through zero goes, down to what held the chair while it moved
            hold = self._moving_integral[i]
            integral[i] = (max(integral[i], hold) if direction > 0.0
                           else min(integral[i], hold))
        self._integral = (integral[0], integral[1])

    def _track_setpoint(self, velocity: tuple[float, float], ff: tuple[float, float],
                        speeds: tuple[float, float], saturated: bool) -> None:
        """Remember the setpoint's velocity, its direction and the integral while it moved."""
        self._last_reference = velocity
        for i in range(2):
            if velocity[i] != 0.0:
                self._armed[i].add(1.0 if velocity[i] > 0.0 else -1.0)
                # the chair and the setpoint moving the same way, the setpoint not braking
                if (not saturated and velocity[i] * ff[i] >= 0.0 and abs(ff[i]) <= HOLD_MAX_FF
                        and velocity[i] * speeds[i] > 0.0):
                    self._moving_integral[i] = self._integral[i]

    def _torques(self, ff: tuple[float, float], error: tuple[float, float],
                 integral: tuple[float, float]) -> tuple[float, float]:
        """Return the (left, right) wheel torques [N m] of feed-forward, P and I."""
        kp = self.model.speed_kp_per_s
        return self.model.wheel_torques_nm(self.geometry, ff[0] + kp * error[0] + integral[0],
                                           ff[1] + kp * error[1] + integral[1])

    def _clamped(self, axis: int, integral: float) -> float:
        bound = self.integral_max[axis]
        return min(max(integral, -bound), bound)

    @staticmethod
    def _peak(torques: tuple[float, float]) -> float:
        return max(abs(torques[0]), abs(torques[1]))

    def _limited(self, torques: tuple[float, float]) -> tuple[float, float]:
        """Scale both wheel torques together into the torque limit."""
        peak = self._peak(torques)
        if peak <= self.limit_nm:
            return torques
        scale = self.limit_nm / peak
        return torques[0] * scale, torques[1] * scale

    def _permille(self, side: str, wheel_nm: float) -> int:
        limit = self.model.max_torque_permille
        permille = self.model.drive_torque_permille(self.geometry, side, wheel_nm)
        return min(max(permille, -limit), limit)

    def _lagging(self, sampled_mono_s: float, error: tuple[float, float],
                 saturated: bool) -> str:
        """Return a fault reason once a wheel lags its setpoint at the torque limit too long."""
        model = self.model
        half = 0.5 * self.geometry.wheel_separation_m
        wheel_errors = ((error[0] - half * error[1]) / self.geometry.left_wheel_radius_m,
                        (error[0] + half * error[1]) / self.geometry.right_wheel_radius_m)
        worst = max(abs(wheel_errors[0]), abs(wheel_errors[1]))
        if not (saturated and worst > model.overspeed_margin_rad_s):
            self._lagging_since_mono_s = None
            return ''
        since = self._lagging_since_mono_s
        if since is None:
            self._lagging_since_mono_s = since = sampled_mono_s
        if sampled_mono_s - since <= model.overspeed_fault_time_s:
            return ''
        side = SIDES[0] if abs(wheel_errors[0]) >= abs(wheel_errors[1]) else SIDES[1]
        return (f'torque mode: the chair does not follow its setpoint at the torque limit '
                f'(torque.max_torque {model.max_torque_permille} per mille): the {side} wheel '
                f'{worst:.2f} rad/s off (> torque.overspeed_margin) for '
                f'{sampled_mono_s - since:.2f} s (> torque.overspeed_fault_time_s)')

    def _overspeed(self, measured: WheelSpeeds) -> tuple[list[bool], str]:
        """Return which wheels brake, and a fault reason ('' if none)."""
        model = self.model
        limit = self.max_wheel_velocity_rad_s
        brake_above = limit + model.overspeed_margin_rad_s
        fault_above = limit + model.overspeed_fault_margin_rad_s
        braking = [False, False]
        fault = ''
        now = measured.sampled_mono_s
        for i, (side, speed) in enumerate(zip(SIDES, (measured.left_rad_s,
                                                      measured.right_rad_s))):
            if abs(speed) <= brake_above:
                self._overspeed_since[i] = None
                continue
            braking[i] = True
            since = self._overspeed_since[i]
            if since is None:
                since = self._overspeed_since[i] = now
            if fault:
                continue
            if abs(speed) > fault_above:
                fault = (f'torque mode: the {side} wheel turns at {abs(speed):.2f} rad/s, over '
                         f'{fault_above:g} rad/s (limits.wheel.max_velocity + '
                         'torque.overspeed_fault_margin)')
            elif now - since > model.overspeed_fault_time_s:
                fault = (f'torque mode: the {side} wheel over {brake_above:g} rad/s '
                         f'(limits.wheel.max_velocity + torque.overspeed_margin) for '
                         f'{now - since:.2f} s under full braking torque (> '
                         f'torque.overspeed_fault_time_s {model.overspeed_fault_time_s:g} s)')
        return braking, fault


def check_params(values: Mapping[str, Any]) -> None:
    """
    Refuse ``torque.*`` gains that the speed loop cannot run stably (a ``NodeSpec`` check).

    The gains are checked in ``profile_torque`` mode only, against ``can.sync_rate_hz``.

    Raises
    ------
    ConfigError
        Naming the parameters and the bound.

    """
    if values['torque.overspeed_fault_margin'] <= values['torque.overspeed_margin']:
        raise ConfigError('parameter torque.overspeed_fault_margin '
                          f'({values["torque.overspeed_fault_margin"]:g} rad/s) must be more '
                          'than torque.overspeed_margin '
                          f'({values["torque.overspeed_margin"]:g} rad/s)')
    if values.get('drives.mode') != 'profile_torque':
        return
    kp, ki = values['torque.speed_kp'], values['torque.speed_ki']
    rate_hz = values['can.sync_rate_hz']
    if kp / rate_hz > MAX_KP_PERIOD:
        raise ConfigError(f'parameter torque.speed_kp ({kp:g} 1/s) must be at most '
                          f'{MAX_KP_PERIOD:g} * can.sync_rate_hz ({MAX_KP_PERIOD * rate_hz:g} '
                          '1/s): with one or two SYNC periods of feedback delay a faster loop '
                          'oscillates')
    if ki > MAX_KI_OVER_KP2 * kp * kp:
        raise ConfigError(f'parameter torque.speed_ki ({ki:g} 1/s^2) must be at most '
                          f'{MAX_KI_OVER_KP2:g} * torque.speed_kp^2 '
                          f'({MAX_KI_OVER_KP2 * kp * kp:g} 1/s^2): a larger one overshoots')


__all__ = ['check_params', 'TorqueCommand', 'TorqueLoop', 'WheelSpeeds', 'wheel_speeds']

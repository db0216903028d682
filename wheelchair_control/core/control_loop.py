"""
The controller node's step semantics as a plain class: :class:`ControlLoop` (no ROS in here).

The ``controller`` node converts messages to numbers and calls this class; bag replay feeds
recorded messages through the same class, so that the same inputs give the same
``accel_cmd`` online and offline.  Every time is a message stamp in seconds (``float``), every
quantity SI.

Public API (stable; other tools build on it)
--------------------------------------------
``ControlLoop(values)``
    ``values``: the resolved ``controller`` parameter map (``CONTROLLER.resolve(...)``).
``on_reference(stamp_s, x, y, theta, v, omega) -> StepOutput | None``
    Reference G pose [m, m, rad] and reference velocities at C [m/s, rad/s].
``on_odom(stamp_s, v, omega) -> StepOutput | None``
    Wheel-encoder velocity at C [m/s, rad/s].
``on_pose(stamp_s, x, y, theta) -> StepOutput | None``
    Pose of C [m, m, rad].  **One control step per accepted pose.**
``check_timeouts(now_s) -> StepOutput | None``
    Call periodically (every ``control_period_s``) with the node clock: detects a stale pose,
    emits braking commands while no pose arrives, and resolves a pose waiting for inputs.
``set_enabled(flag)``, ``reset()``, ``update_values(values)``, ``fault(reason)``,
``status(now_s)``, ``status_level(now_s)``, ``counters()``, ``mode``.

The ``on_*`` methods return the output of a step when the message completed one (a pose, or
the reference/odometry a waiting pose needed), else ``None``.  Publish ``StepOutput.command``
on ``accel_cmd`` stamped ``StepOutput.stamp_s``; ``StepOutput.diagnostics`` is ``None`` for
braking commands.

Step semantics
--------------
- **Input checks.**  A message with a NaN/inf field, an absurd value (:data:`MAX_POSITION_M`,
  :data:`MAX_SPEED_MPS`, :data:`MAX_RATE_RADPS`), a stamp older than the last accepted one of
  the same input (out of order) or equal to it (duplicate) is dropped, never used, and counted
  in :meth:`counters` as ``'<input>.<reason>'``.
- **Reference for a pose stamp t.**  The buffered reference stamped t (within
  :data:`STAMP_TOLERANCE_S`) if there is one; otherwise the latest one stamped before t,
  moved forward to t along its own (v, omega) on the exact unicycle arc of its C point (exact
  on constant-velocity pieces of a trajectory).  No reference stamped at or before t: no step.
- **Odometry for a pose stamp t.**  The latest encoder velocity stamped at or before t, else
  the oldest one held.
- **Waiting for inputs (``sync_wait_s > 0``, lockstep).**  A pose waits until a reference and
  an odometry stamped at or after it have arrived, so the step uses exactly the inputs of the
  same instant whatever order DDS delivers them in; it gives up waiting after ``sync_wait_s``
  of node time (:meth:`check_timeouts`) and then steps with what it has.  A newer pose
  supersedes (drops, counted) a waiting one.  With ``sync_wait_s = 0`` (real time) a pose
  steps on arrival with the latest inputs.
- **dt** is the difference of the stamps of this pose and of the previous stepped one; the
  first step after start, reset, resume, a controller-type change or a gap longer than
  ``max_step_s`` uses ``control_period_s`` and starts the controller afresh
  (``TrackingController.reset`` at the measured velocity: theta(0), no feed-forward spike).
- **Modes** (:class:`Mode`): ``IDLE`` (publishes nothing), ``TRACKING``, ``BRAKING``.  Tracking
  starts (and resumes after a stop) only when enabled, with pose, odometry and reference no
  older than ``input_timeout_s`` and the pose of G within ``resume_position_tolerance_m`` of
  the reference.  A stale input (older than ``input_timeout_s``; the timeout cannot be
  disabled) or ``set_enabled(False)`` switches to ``BRAKING``: :func:`braking_command` from the
  encoder velocity (or, when the odometry is stale too, from the velocity the braking
  commands themselves imply) until the chair stands still (``standstill_velocity`` for v and
  for ``a_m * omega``) or ``braking_timeout_s`` has passed, then ``IDLE``.  Braking commands
  come one per pose, or one per ``control_period_s`` from :meth:`check_timeouts` while the pose
  is stale.
- **Runtime parameter changes** (:meth:`update_values`) take effect at the next step.  Gains,
  rates, limits and bias means: the controller is rebuilt from the new values and its state
  (theta, reference models, previous targets, bias estimates, driving direction) carried
  over.  ``theta_init`` only applies at the next (re)start.  A ``controller_type`` change starts
  the new controller afresh at the measured velocity.

Drop counters are never reset (they describe the node's life); :meth:`reset` only restarts
the controller and the modes.
"""

from __future__ import annotations

import bisect
from collections import Counter, deque
from dataclasses import dataclass, field
import enum
import math
from typing import Any, Mapping

from wheelchair_control.core.config import make_controller
from wheelchair_control.core.controller import (braking_command, Command, Diagnostics,
                                                Measurement, TrackingController)
from wheelchair_control.core.geometry import c_from_g, g_from_c, integrate_arc, wrap_angle
from wheelchair_control.core.trajectories import Reference

#: Two stamps closer than this are the same instant [s].
STAMP_TOLERANCE_S = 1e-6
#: Positions beyond this are absurd and dropped [m].
MAX_POSITION_M = 1.0e5
#: Linear velocities beyond this are absurd and dropped [m/s].
MAX_SPEED_MPS = 10.0
#: Angular velocities beyond this are absurd and dropped [rad/s].
MAX_RATE_RADPS = 20.0
#: Inputs kept per topic for the stamp lookup.
BUFFER_LENGTH = 64

#: Names of the drop counters, ``'<input>.<reason>'``.
INPUTS = ('pose', 'odom', 'reference')
DROP_REASONS = ('nonfinite', 'absurd', 'out_of_order', 'duplicate', 'superseded')
#: Drops that make the status WARN (duplicates and superseded poses are normal in lockstep).
FAULT_REASONS = ('nonfinite', 'absurd', 'out_of_order')


class Mode(enum.Enum):
    """What the loop does with the next pose."""

    IDLE = 'idle'
    TRACKING = 'tracking'
    BRAKING = 'braking'


class Level(enum.IntEnum):
    """Health, with the values of ``diagnostic_msgs/DiagnosticStatus``."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class StepOutput:
    """
    The result of one step.

    Attributes
    ----------
    stamp_s:
        Stamp of the command [s]: the pose stamp, or the node time for braking commands that
        :meth:`ControlLoop.check_timeouts` emits while the pose is stale.
    command:
        Acceleration command (v_dot [m/s^2], omega_dot [rad/s^2]).
    dt_s:
        Period the command was computed for [s].
    mode:
        ``TRACKING`` or ``BRAKING``.
    diagnostics:
        The controller's diagnostics of a tracking step; ``None`` for braking.
    reference:
        The reference used (moved to ``stamp_s``), ``None`` for braking.
    reference_stamp_s:
        Stamp of the reference message it came from [s] (NaN for braking).
    """

    stamp_s: float
    command: Command
    dt_s: float
    mode: Mode
    diagnostics: Diagnostics | None = None
    reference: Reference | None = None
    reference_stamp_s: float = math.nan


@dataclass(frozen=True)
class Status:
    """Health summary for ``/diagnostics``: level, one-line message and key/value pairs."""

    level: Level
    message: str
    values: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class _Ref:
    stamp_s: float
    x: float
    y: float
    theta: float
    v: float
    omega: float


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def reference_at(stamp_s: float, ref_stamp_s: float, x: float, y: float, theta: float,
                 v: float, omega: float, a_m: float) -> Reference:
    """
    Return the reference message ``(x, y, theta, v, omega)`` moved to ``stamp_s``.

    Parameters
    ----------
    stamp_s:
        Time the reference is wanted at [s].
    ref_stamp_s:
        Stamp of the reference message [s].
    x, y, theta:
        Reference G pose [m, m, rad].
    v, omega:
        Reference velocities at C [m/s, rad/s], held constant over the move.
    a_m:
        Offset of G ahead of C [m].

    Returns
    -------
    Reference
        At ``t = stamp_s``; when the stamps agree within :data:`STAMP_TOLERANCE_S` the message
        itself (not moved).  ``v_dot``, ``omega_dot`` are 0 (the message carries none).
    """
    x_c, y_c = c_from_g(x, y, theta, a_m)
    dt = stamp_s - ref_stamp_s
    if abs(dt) > STAMP_TOLERANCE_S:
        x_c, y_c, theta = integrate_arc(x_c, y_c, theta, v, omega, dt)
        theta = wrap_angle(theta)
        x, y = g_from_c(x_c, y_c, theta, a_m)
    return Reference(stamp_s, x, y, theta, v, omega, 0.0, 0.0, x_c, y_c)


class ControlLoop:
    """
    The controller node's behaviour (module docstring), driven by message stamps.

    Parameters
    ----------
    values:
        Resolved ``controller`` parameters (dotted names, see ``core.param_specs``).
    """

    def __init__(self, values: Mapping[str, Any]) -> None:
        self._values = dict(values)
        self.controller: TrackingController = make_controller(self._values)
        self._dropped: Counter[str] = Counter()
        self._refs: deque[_Ref] = deque(maxlen=BUFFER_LENGTH)
        self._odom: deque[tuple[float, float, float]] = deque(maxlen=BUFFER_LENGTH)
        self._last_stamp = {name: -math.inf for name in INPUTS}
        self._pending: tuple[float, float, float, float] | None = None
        self.enabled = bool(self._values['enabled'])
        self.mode = Mode.IDLE
        self.reason = 'waiting for inputs'
        self.steps = 0
        self.restarts = 0
        self.last_output: StepOutput | None = None
        self._fresh_start = True
        self._prev_step_stamp = -math.inf
        self._braking_since = math.nan
        self._v_est = 0.0
        self._w_est = 0.0
        self._fault: str | None = None
        self.faults = 0

    # -- configuration ---------------------------------------------------------------------

    @property
    def values(self) -> dict[str, Any]:
        """The parameter values in use (a copy)."""
        return dict(self._values)

    def update_values(self, values: Mapping[str, Any]) -> None:
        """Apply new resolved parameter values from the next step on (module docstring)."""
        new = dict(values)
        old = self.controller
        controller = make_controller(new)
        if new['controller_type'] == self._values['controller_type']:
            _carry_state(old, controller)
        else:
            self._fresh_start = True
        self.controller = controller
        self._values = new

    def set_enabled(self, enabled: bool) -> None:
        """Enable tracking (it starts when the inputs allow) or brake to a stop and idle."""
        self.enabled = bool(enabled)
        if not self.enabled and self.mode is Mode.TRACKING:
            self._start_braking('disabled')
        elif not self.enabled:
            self.reason = 'disabled'

    def fault(self, reason: str) -> None:
        """
        Report a failure outside the loop (an exception in a node callback).

        Brakes to a stop if tracking; the status is ERROR until tracking resumes.
        """
        self.faults += 1
        self._fault = reason
        if self.mode is Mode.TRACKING:
            self._start_braking(f'fault: {reason}')

    def reset(self) -> None:
        """Restart the controller from theta(0); tracking resumes when the inputs allow."""
        self.controller = make_controller(self._values)
        self._pending = None
        self._fresh_start = True
        if self.mode is Mode.TRACKING:
            self.mode = Mode.IDLE
            self.reason = 'reset'

    # -- inputs ------------------------------------------------------------------------------

    def counters(self) -> dict[str, int]:
        """Return every drop counter, ``'<input>.<reason>'`` -> count (zeros included)."""
        out = {f'{i}.{r}': 0 for i in INPUTS for r in DROP_REASONS}
        out.update(self._dropped)
        return out

    def _accept(self, name: str, stamp_s: float, values: tuple[float, ...],
                bounds: tuple[float, ...]) -> bool:
        if not _finite(stamp_s, *values):
            self._dropped[f'{name}.nonfinite'] += 1
            return False
        if any(abs(v) > b for v, b in zip(values, bounds)):
            self._dropped[f'{name}.absurd'] += 1
            return False
        last = self._last_stamp[name]
        if abs(stamp_s - last) <= STAMP_TOLERANCE_S:
            self._dropped[f'{name}.duplicate'] += 1
            return False
        if stamp_s < last:
            self._dropped[f'{name}.out_of_order'] += 1
            return False
        self._last_stamp[name] = stamp_s
        return True

    def on_reference(self, stamp_s: float, x: float, y: float, theta: float, v: float,
                     omega: float) -> StepOutput | None:
        """Take a reference (G pose [m, m, rad], v [m/s], omega [rad/s] at C)."""
        p, s, r = MAX_POSITION_M, MAX_SPEED_MPS, MAX_RATE_RADPS
        if not self._accept('reference', stamp_s, (x, y, theta, v, omega), (p, p, p, s, r)):
            return None
        self._refs.append(_Ref(stamp_s, x, y, theta, v, omega))
        return self._try_pending()

    def on_odom(self, stamp_s: float, v: float, omega: float) -> StepOutput | None:
        """Take the wheel-encoder velocity at C (v [m/s], omega [rad/s])."""
        if not self._accept('odom', stamp_s, (v, omega), (MAX_SPEED_MPS, MAX_RATE_RADPS)):
            return None
        self._odom.append((stamp_s, v, omega))
        return self._try_pending()

    def on_pose(self, stamp_s: float, x: float, y: float, theta: float) -> StepOutput | None:
        """Take the pose of C ([m, m, rad]) and run one control step if the inputs allow."""
        p = MAX_POSITION_M
        if not self._accept('pose', stamp_s, (x, y, theta), (p, p, p)):
            return None
        if self._pending is not None:
            self._dropped['pose.superseded'] += 1
        self._pending = (stamp_s, x, y, theta)
        return self._try_pending()

    # -- time ------------------------------------------------------------------------------

    def check_timeouts(self, now_s: float) -> StepOutput | None:
        """
        Handle the passing of node time ``now_s`` [s].

        Gives up waiting for the inputs of a pending pose after ``sync_wait_s``; detects a
        stale pose while tracking; emits one braking command per ``control_period_s`` while
        braking without poses.
        """
        if self._pending is not None and now_s - self._pending[0] >= self._values['sync_wait_s']:
            out = self._step_pending()
            if out is not None:
                return out
        pose_age = now_s - self._last_stamp['pose']
        if pose_age <= self._values['input_timeout_s']:
            return None
        if self.mode is Mode.TRACKING:
            self._start_braking('pose stale')
        if self.mode is not Mode.BRAKING:
            return None
        last = self.last_output.stamp_s if self.last_output is not None else -math.inf
        period = self._values['control_period_s']
        if now_s - last < period * (1.0 - 1e-6):
            return None
        return self._brake(now_s, period, self._odom_for(now_s))

    # -- the step --------------------------------------------------------------------------

    def _try_pending(self) -> StepOutput | None:
        if self._pending is None:
            return None
        if self._values['sync_wait_s'] > 0.0:
            stamp = self._pending[0] - STAMP_TOLERANCE_S
            have_ref = bool(self._refs) and self._refs[-1].stamp_s >= stamp
            have_odom = bool(self._odom) and self._odom[-1][0] >= stamp
            if not (have_ref and have_odom):
                return None
        return self._step_pending()

    def _odom_for(self, stamp_s: float) -> tuple[float, float] | None:
        """Return the encoder velocity for ``stamp_s`` if fresh, else ``None``."""
        if not self._odom:
            return None
        stamps = [o[0] for o in self._odom]
        i = bisect.bisect_right(stamps, stamp_s + STAMP_TOLERANCE_S) - 1
        odom = self._odom[max(i, 0)]
        if stamp_s - odom[0] > self._values['input_timeout_s']:
            return None
        return odom[1], odom[2]

    def _reference_for(self, stamp_s: float) -> tuple[Reference, float] | None:
        if not self._refs:
            return None
        stamps = [r.stamp_s for r in self._refs]
        i = bisect.bisect_right(stamps, stamp_s + STAMP_TOLERANCE_S) - 1
        if i < 0:
            return None
        r = self._refs[i]
        if stamp_s - r.stamp_s > self._values['input_timeout_s']:
            return None
        ref = reference_at(stamp_s, r.stamp_s, r.x, r.y, r.theta, r.v, r.omega,
                           self._values['geometry.a_m'])
        return ref, r.stamp_s

    def _step_pending(self) -> StepOutput | None:
        assert self._pending is not None
        stamp, x, y, theta = self._pending
        self._pending = None
        odom = self._odom_for(stamp)
        found = self._reference_for(stamp)
        dt = stamp - self._prev_step_stamp
        if self.mode is Mode.BRAKING:
            if odom is not None and found is not None and self.enabled:
                if self._agrees(x, y, found[0]):
                    return self._track(stamp, x, y, theta, odom, found, restart=True)
            period = self._values['control_period_s']
            dt = dt if 0.0 < dt <= self._values['max_step_s'] else period
            return self._brake(stamp, dt, odom)
        if self.mode is Mode.IDLE:
            if not self.enabled:
                self.reason = 'disabled'
                return None
            if odom is None or found is None:
                self.reason = self._missing(odom, found)
                return None
            if not self._agrees(x, y, found[0]):
                return None
            return self._track(stamp, x, y, theta, odom, found, restart=True)
        # tracking
        if odom is None or found is None:
            self._start_braking(self._missing(odom, found))
            return self._brake(stamp, self._values['control_period_s'], odom)
        restart = self._fresh_start or not (0.0 < dt <= self._values['max_step_s'])
        if restart and not self._fresh_start:
            self.restarts += 1
        return self._track(stamp, x, y, theta, odom, found, restart=restart)

    def _missing(self, odom: object, found: object) -> str:
        names = [n for n, v in (('odometry', odom), ('reference', found)) if v is None]
        return ' and '.join(names) + (' stale' if self.steps else ' missing')

    def _agrees(self, x: float, y: float, ref: Reference) -> bool:
        """Return True if the pose of C and the reference C point are within tolerance."""
        tol = self._values['resume_position_tolerance_m']
        distance = math.hypot(x - ref.x_c, y - ref.y_c)
        if distance <= tol:
            return True
        self.reason = (f'waiting: pose {distance:.2f} m from the reference '
                       f'(resume_position_tolerance_m {tol:g} m)')
        return False

    def _track(self, stamp: float, x: float, y: float, theta: float,
               odom: tuple[float, float], found: tuple[Reference, float], restart: bool
               ) -> StepOutput:
        v, w = odom
        if restart:
            self.controller.reset(v, w)
            dt = self._values['control_period_s']
            self._fresh_start = False
        else:
            dt = stamp - self._prev_step_stamp
        ref, ref_stamp = found
        cmd, diag = self.controller.step(dt, Measurement(x, y, theta, v, w), ref)
        self.mode = Mode.TRACKING
        self.reason = 'tracking'
        self._fault = None
        self.steps += 1
        self._prev_step_stamp = stamp
        out = StepOutput(stamp, cmd, dt, Mode.TRACKING, diag, ref, ref_stamp)
        self.last_output = out
        return out

    def _start_braking(self, reason: str) -> None:
        self.mode = Mode.BRAKING
        self.reason = reason
        self._braking_since = math.nan
        self._fresh_start = True
        if self._odom:
            self._v_est, self._w_est = self._odom[-1][1], self._odom[-1][2]

    def _brake(self, stamp: float, dt: float, odom: tuple[float, float] | None
               ) -> StepOutput | None:
        """
        Return the next braking command, or ``None`` (and go idle) once stopped.

        ``odom`` is the fresh encoder velocity, or ``None``: then the velocity the previous
        braking commands imply is used.
        """
        if math.isnan(self._braking_since):
            self._braking_since = stamp
        if odom is not None:
            self._v_est, self._w_est = odom
        still = self._values['standstill_velocity']
        a_m = self._values['geometry.a_m']
        timed_out = stamp - self._braking_since > self._values['braking_timeout_s']
        if (abs(self._v_est) <= still and a_m * abs(self._w_est) <= still) or timed_out:
            self.mode = Mode.IDLE
            if timed_out:
                self.reason += '; braking timed out before standstill'
            return None
        cmd = braking_command(dt, self._v_est, self._w_est, self.controller.config.limits)
        self._v_est += cmd.v_dot * dt
        self._w_est += cmd.omega_dot * dt
        self._prev_step_stamp = stamp
        out = StepOutput(stamp, cmd, dt, Mode.BRAKING)
        self.last_output = out
        return out

    # -- health ----------------------------------------------------------------------------

    def stale_inputs(self, now_s: float) -> list[str]:
        """Return the inputs older than ``input_timeout_s`` at ``now_s`` (never seen ones too)."""
        timeout = self._values['input_timeout_s']
        return [name for name in INPUTS if now_s - self._last_stamp[name] > timeout]

    def status(self, now_s: float) -> Status:
        """
        Return the health at node time ``now_s`` [s].

        ERROR when an input is stale after tracking has started (or while braking for it);
        WARN while idle for another reason (waiting, disabled, reset) or when messages were
        dropped; OK while tracking.
        """
        stale = self.stale_inputs(now_s)
        values = {'mode': self.mode.value, 'controller_type': self._values['controller_type'],
                  'enabled': str(self.enabled), 'steps': str(self.steps),
                  'restarts': str(self.restarts), 'stale_inputs': ','.join(stale)}
        counters = self.counters()
        values.update({f'dropped.{k}': str(v) for k, v in counters.items()})
        dropped = sum(v for k, v in counters.items() if k.split('.')[1] in FAULT_REASONS)
        if self.last_output is not None:
            values['last_dt_s'] = f'{self.last_output.dt_s:.6f}'
        values['faults'] = str(self.faults)
        if self._fault is not None:
            values['last_fault'] = self._fault
        if self._fault is not None:
            level, message = Level.ERROR, f'fault: {self._fault}; {self.mode.value}'
        elif stale and (self.steps > 0 or self.mode is Mode.BRAKING):
            level = Level.ERROR
            message = f'inputs stale: {", ".join(stale)}; {self.mode.value}'
        elif self.mode is Mode.BRAKING:
            level, message = Level.WARN, f'braking: {self.reason}'
        elif self.mode is Mode.IDLE:
            level, message = Level.WARN, f'idle: {self.reason}'
        elif dropped:
            level, message = Level.WARN, f'tracking; {dropped} input messages dropped'
        else:
            level, message = Level.OK, 'tracking'
        return Status(level, message, values)

    def status_level(self, now_s: float) -> Level:
        """Return only the level of :meth:`status` (cheaper, for every message)."""
        if self._fault is not None:
            return Level.ERROR
        stale = self.stale_inputs(now_s)
        if stale and (self.steps > 0 or self.mode is Mode.BRAKING):
            return Level.ERROR
        if self.mode is not Mode.TRACKING:
            return Level.WARN
        faults = sum(self._dropped[f'{i}.{r}'] for i in INPUTS for r in FAULT_REASONS)
        return Level.WARN if faults else Level.OK


def _carry_state(old: TrackingController, new: TrackingController) -> None:
    """Copy the adapted state of ``old`` into ``new`` (same controller type)."""
    new.itc.v_b_hat = old.itc.v_b_hat
    new.itc.omega_b_hat = old.itc.omega_b_hat
    new.itc.reversing = old.itc.reversing
    for src, dst in ((old.mrac_v, new.mrac_v), (old.mrac_omega, new.mrac_omega)):
        dst.theta1, dst.theta2 = src.theta1, src.theta2
        dst.model = src.model
        dst.prev_target = src.prev_target
        dst.target_dot = src.target_dot
        dst.error = src.error


__all__ = ['ControlLoop', 'Level', 'Mode', 'Status', 'StepOutput', 'reference_at']

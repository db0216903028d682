"""
The controller node's step semantics as a plain class: :class:`ControlLoop` (no ROS in here).

The ``controller`` node converts messages to numbers and calls this class; bag replay feeds
recorded messages through the same class, so that the same inputs give the same
``accel_cmd`` online and offline.  Every stamp and time is in seconds (``float``), every
quantity SI.

Public API (stable; other tools build on it)
--------------------------------------------
``ControlLoop(values, *, bridge_state_input=True)``
    ``values``: the resolved ``controller`` parameter map (``CONTROLLER.resolve(...)``).
    ``bridge_state_input=False``: there is no bridge state input, the wheels are taken to
    follow ``accel_cmd`` (offline bag replay); with ``True`` (the node) nothing is tracked
    before :meth:`~ControlLoop.on_bridge_state` says ``'enabled'``.
``on_reference(stamp_s, x, y, theta, v, omega, *, now_s, now_mono_s) -> StepOutput | None``
    Reference G pose [m, m, rad] and reference velocities at C [m/s, rad/s].
``on_odom(stamp_s, v, omega, *, now_s, now_mono_s) -> StepOutput | None``
    Wheel-encoder velocity at C [m/s, rad/s].
``on_pose(stamp_s, x, y, theta, *, now_s, now_mono_s) -> StepOutput | None``
    Pose of C [m, m, rad].  **One control step per accepted pose.**
``on_bridge_state(state, *, now_s, now_mono_s) -> StepOutput | None``
    The CAN bridge's run state (``bridge_state``): only ``'enabled'`` means that the wheels
    follow ``accel_cmd``.
``check_timeouts(now_s, now_mono_s) -> StepOutput | None``
    Call periodically (every ``control_period_s``): detects a stale pose, emits braking
    commands while no pose arrives, and resolves a pose waiting for inputs.
``fault(reason, now_s, now_mono_s) -> StepOutput | None``
    An exception outside the loop: latches a fault and returns the first braking command.
``set_enabled(flag)``, ``reset()``, ``update_values(values)``, ``status(now_s, now_mono_s)``,
``status_level(now_s, now_mono_s)``, ``stale_inputs(now_s, now_mono_s)``, ``counters()``,
``mode``.

The ``on_*`` methods return the output of a step when the message completed one (a pose, or
the reference/odometry a waiting pose needed), else ``None``.  Publish ``StepOutput.command``
on ``accel_cmd`` stamped ``StepOutput.stamp_s``; ``StepOutput.diagnostics`` is ``None`` for
braking commands.

Two clocks
----------
Every call that depends on time gets two (:mod:`~wheelchair_control.core.input_gate`):
``now_s``, the node clock (the clock of the stamps: ROS time, ``/clock`` under
``use_sim_time``), and ``now_mono_s``, a clock that never steps back.  On the chair that is
``time.monotonic()``.  Under ``use_sim_time`` it is :class:`ForwardClock`: the sum of the
forward steps of ``/clock``.  A lockstep simulation pauses ``/clock`` while it waits for the
command (or for a slow machine), and the simulated chair does not move meanwhile, so wall time
must not age the inputs there (that would stop the simulation spuriously); a ``/clock`` that
steps back (a restarted simulation) still cannot keep an input fresh, because the forward
steps after it keep adding up.  Offline replay passes the bag's receive time for both.
The age of an input is the larger of its age on the node clock and its monotonic age since
arrival (:meth:`InputGate.age_s <wheelchair_control.core.input_gate.InputGate.age_s>`).

Step semantics
--------------
- **Input checks.**  Each input has one
  :class:`~wheelchair_control.core.input_gate.InputGate` (the gate the CAN bridge uses too).
  A message with a NaN/inf field (``nonfinite``; a pose whose quaternion is not a rotation
  arrives with a NaN heading), an absurd value (``absurd``: :data:`MAX_POSITION_M`,
  :data:`MAX_SPEED_MPS`, :data:`MAX_RATE_RADPS`; odometry beyond what the wheels can do,
  ``odom.max_linear_velocity`` and ``odom.max_angular_velocity``), no stamp
  (``unstamped``: dropped), a stamp more than ``input_max_future_s`` ahead of the node
  clock (``future``: one message from the future must not make every later one look out of
  order), equal to the last accepted one
  (``duplicate``) or older (``out_of_order``), or older than ``input_timeout_s`` on arrival
  (``stale_on_arrival``) is dropped, never used, and counted in :meth:`~ControlLoop.counters`
  as ``'<input>.<reason>'``; a pose replaced while it waited for inputs as
  ``'pose.superseded'``.  A duplicate pose that repeats the last one (same stamp and
  values) while ``IDLE`` with no pose waiting is counted and offered again as that pose: a
  lockstep platform repeats its first state until the first command, and a first pose that
  found no reference yet must be able to step once the reference arrives.  After a clock
  step back every new stamp is out of order until an explicit request
  (``set_enabled(True)``, ``reset()``) while not tracking forgets the last stamps (and the
  buffered inputs of the old time base).
- **Reference for a pose stamp t.**  The buffered reference stamped t (within
  :data:`STAMP_TOLERANCE_S`) if there is one; otherwise the latest one stamped before t,
  moved forward to t along its own (v, omega) on the exact unicycle arc of its C point (exact
  on constant-velocity pieces of a trajectory).  No reference stamped at or before t: no step.
  The message carries no accelerations; with a feed-forward lead configured
  (``feedforward.linear.lead_s``, ``feedforward.angular.lead_s`` > 0) the reference's
  ``v_dot``, ``omega_dot`` are the change of its (v, omega) from the buffered message before
  it, over their stamps (:func:`reference_acceleration`: 0 without one, more than
  ``input_timeout_s`` apart, or for a message at rest, v = omega = 0: a reference that
  stopped holds, and the deceleration that stopped it must not lead the target past zero);
  without a lead they stay 0, as before.
- **Odometry for a pose stamp t.**  The latest encoder velocity stamped at or before t, else
  the oldest one held.  Odometry or reference older than ``input_timeout_s`` (on the stamps,
  or by the gate's age) counts as missing.
- **Waiting for inputs (``sync_wait_s > 0``, lockstep).**  A pose waits until a reference and
  an odometry stamped at or after it have arrived, so the step uses exactly the inputs of the
  same instant whatever order DDS delivers them in; it gives up waiting after ``sync_wait_s``
  (its age, :meth:`~ControlLoop.check_timeouts`) and then steps with what it has.  A newer
  pose supersedes (drops, counted) a waiting one.  With ``sync_wait_s = 0`` (real time) a pose
  steps on arrival with the latest inputs.
- **dt** is the difference of the stamps of this pose and of the previous stepped one; the
  first step after start, reset, resume, a controller-type change or a gap longer than
  ``max_step_s`` uses ``control_period_s`` and starts the controller afresh
  (``TrackingController.reset`` at the measured velocity: theta(0), no feed-forward spike).
- **Modes** (:class:`Mode`): ``IDLE`` (publishes nothing), ``TRACKING``, ``BRAKING``.  Tracking
  starts (and resumes after any stop) only when enabled, with no latched fault, with the
  bridge following the commands, with pose, odometry and reference no older than
  ``input_timeout_s`` and the pose of C within ``resume_position_tolerance_m`` of the
  reference's.  A stale input (older than ``input_timeout_s``; the timeout cannot be
  disabled), ``set_enabled(False)`` or :meth:`~ControlLoop.fault` switches to ``BRAKING``:
  :func:`braking_command` on the predicted velocity: the recent encoder velocities moved to
  now by the commands sent since they were sampled (when the odometry is stale too, that is
  the velocity the commands imply; their median forgets one glitch), until the chair stands
  still
  (``standstill_velocity`` for v and for ``a_m * omega``) or ``braking_timeout_s`` has passed,
  then ``IDLE``.  Braking commands come one per pose, or one per ``control_period_s`` from
  :meth:`~ControlLoop.check_timeouts` while the pose is stale (or, with a latched fault, while
  no braking command went out for two periods).
- **Stops latch too.**  After tracking stopped on a stale input, tracking resumes only after
  an explicit request (``set_enabled(True)``, :meth:`~ControlLoop.reset`), then through the
  resume check: a pose that comes back never restarts the chair by itself (ISO 7176-14).
  The same latched braking stop follows, while tracking, a pose of C farther than
  ``max_tracking_error_m`` from the reference's C point, or farther than
  ``max_pose_jump_m`` / ``max_pose_jump_rad`` from where the encoder velocities moved the
  previous pose (a localisation jump is never tracked; ``pose_stops`` counts them).
- **Braking never starts from a glitch, nor brakes past zero on a lag.**  The chair never
  slows more than it was told, so the prediction is at most the truth and the stop (``-v /
  tau``, ``tau`` two periods) ends at rest, however late the encoder velocities are; one
  sample too high is outvoted by the two before it.
- **Faults latch.**  :meth:`~ControlLoop.fault` (an exception in a node callback) brakes at
  once and latches: later poses only brake (``braking_command``, never the tracking code) to a
  standstill, then ``IDLE``; the status stays ERROR.  Only ``set_enabled(True)`` or
  :meth:`~ControlLoop.reset` clear it, and tracking then resumes through the resume check.
- **The bridge.** With ``bridge_state_input`` (the node), any bridge state other than
  ``'enabled'`` (``'disabled'``, ``'halted'``, ``'fault'``, ``'recovering'``, ``'stopped'``,
  ``'manual'``: the occupant's joystick took over, or none received yet) ends tracking or
  braking at once: ``IDLE`` with a reason naming the state, no output at all (the wheels do not
  follow ``accel_cmd``), the controller started afresh at the next start. A pose that arrives
  meanwhile is held (the latest only, not counted); when ``'enabled'`` comes back tracking
  resumes only through the resume check, from a controller reset at the measured velocity:
  never with an error that grew while the wheels stood.
- **Runtime parameter changes** (:meth:`~ControlLoop.update_values`) take effect at the next
  step.  Gains, rates, limits and bias means: the controller is rebuilt from the new values
  and its state (theta, reference models, previous targets, bias estimates, driving
  direction) carried over.  ``theta_init`` only applies at the next (re)start.  A
  ``controller_type`` change starts the new controller afresh at the measured velocity.

Health (:meth:`~ControlLoop.status`): ERROR while a fault is latched, while an input is stale
after tracking started (or while braking), while the last message of an input was dropped for
a fault-class reason (:data:`~wheelchair_control.core.input_gate.FAULT_REASONS`) and the loop
is not tracking, and while the bridge reports ``'fault'``; WARN while braking or idle for
another reason, or for ``DROP_WARN_S`` after a message was dropped; OK while tracking.

Drop counters are never reset (they describe the node's life); :meth:`~ControlLoop.reset`
only restarts the controller and the modes.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field, replace
import enum
import math
from typing import Any, Mapping

from wheelchair_control.core.command_integral import executed_integral
from wheelchair_control.core.config import make_controller
from wheelchair_control.core.controller import (braking_command, Command, Diagnostics,
                                                Measurement, TrackingController)
from wheelchair_control.core.geometry import c_from_g, g_from_c, integrate_arc, wrap_angle
from wheelchair_control.core.input_gate import (Admitted, DropReason, FAULT_REASONS,
                                                GateConfig, InputGate, STAMP_TOLERANCE_S,
                                                Unstamped)
from wheelchair_control.core.trajectories import Reference

#: Positions beyond this are absurd and dropped [m].
MAX_POSITION_M = 1.0e5
#: Linear velocities beyond this are absurd and dropped [m/s].
MAX_SPEED_MPS = 10.0
#: Angular velocities beyond this are absurd and dropped [rad/s].
MAX_RATE_RADPS = 20.0
#: Time constant of a braking stop on the predicted velocity, in control periods (twice
#: dead-beat: the drives' own velocity loop lags the bridge's setpoint a little).
BRAKING_TIME_CONSTANT_PERIODS = 2.0
#: Encoder velocities whose predictions the braking combines (their median forgets a glitch).
BRAKING_SAMPLES = 3
#: While tracking, encoder velocities older than this many control periods at the pose's stamp
#: are late: the law runs on the velocity the commands since then predict (as braking does).
LATE_ODOM_PERIODS = 1.0
#: Inputs kept per topic for the stamp lookup.
BUFFER_LENGTH = 64

#: Names of the drop counters, ``'<input>.<reason>'``.
INPUTS = ('pose', 'odom', 'reference')
DROP_REASONS = tuple(r.value for r in DropReason) + ('superseded',)
#: Bounds of the values of each input, in the order of its ``on_*`` method.
INPUT_BOUNDS: dict[str, tuple[float, ...]] = {
    'pose': (MAX_POSITION_M,) * 3,
    'odom': (MAX_SPEED_MPS, MAX_RATE_RADPS),
    'reference': (MAX_POSITION_M,) * 3 + (MAX_SPEED_MPS, MAX_RATE_RADPS),
}
#: A dropped input message keeps a tracking loop at WARN for this long [s] (one dropped
#: reference at the start made the controller WARN for a whole run).
DROP_WARN_S = 5.0
#: The bridge state in which the wheels follow ``accel_cmd``.
BRIDGE_ENABLED = 'enabled'
#: The bridge states it publishes on ``bridge_state``.
BRIDGE_STATES = ('disabled', 'enabled', 'manual', 'halted', 'fault', 'recovering', 'stopped')
#: The bridge state while the occupant's joystick drives (autonomy back only on ~/enable).
BRIDGE_MANUAL = 'manual'
#: Braking commands per control period the timer keeps up with a latched fault: it adds one
#: when no braking command went out for this many periods (the pose path may be what fails).
FAULT_BRAKING_PERIODS = 2.0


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


def reference_acceleration(stamp_s: float, v: float, omega: float, prev_stamp_s: float,
                           prev_v: float, prev_omega: float,
                           max_gap_s: float) -> tuple[float, float]:
    """
    Return the reference accelerations (v_dot, omega_dot) [m/s^2, rad/s^2] of a message.

    The change of (v, omega) [m/s, rad/s] from the message before it (stamped
    ``prev_stamp_s``) over their stamps [s]: (0, 0) if they are not 0 < gap <= ``max_gap_s``
    apart (a gap: the stream restarted) or if the message is at rest (v = omega = 0: a
    reference that stopped, the trajectory publisher's stop or end, holds; its last
    deceleration is no acceleration ahead).
    """
    gap = stamp_s - prev_stamp_s
    if not 0.0 < gap <= max_gap_s or (v == 0.0 and omega == 0.0):
        return 0.0, 0.0
    return (v - prev_v) / gap, (omega - prev_omega) / gap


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


class ForwardClock:
    """
    A clock that never steps back: the sum of the forward steps of another clock [s].

    The controller's monotonic clock under ``use_sim_time`` (module docstring): a paused
    ``/clock`` pauses it, a ``/clock`` stepped back does not take it back (the forward steps
    after the step keep adding up).  Readings of 0 (ROS time before the first ``/clock``) are
    not a time and are ignored.
    """

    def __init__(self) -> None:
        self._last: float | None = None
        self._total = 0.0

    def read(self, clock_s: float) -> float:
        """Return the forward time [s] after a reading ``clock_s`` [s] of the other clock."""
        if clock_s == 0.0:
            return self._total
        if self._last is not None and clock_s > self._last:
            self._total += clock_s - self._last
        self._last = clock_s
        return self._total


def _towards_zero(value: float, bound: float) -> float:
    """Return ``value`` bounded by ``bound`` towards zero (0 if their signs differ)."""
    if value > 0.0:
        return max(0.0, min(value, bound))
    if value < 0.0:
        return min(0.0, max(value, bound))
    return 0.0


def _middle(values: list[float]) -> float:
    """Return the median of an odd count, of an even count the middle value nearer zero."""
    ordered = sorted(values)
    n = len(ordered)
    if n % 2:
        return ordered[n // 2]
    return min(ordered[n // 2 - 1], ordered[n // 2], key=abs)


def _since(stamp_s: float, now_at_s: float, mono_at_s: float, now_s: float,
           now_mono_s: float) -> float:
    """Return the time [s] since ``stamp_s`` (seen at ``now_at_s``, ``mono_at_s``), both clocks."""
    return Admitted(stamp_s, now_at_s, mono_at_s).age_s(now_s, now_mono_s)


class ControlLoop:
    """
    The controller node's behaviour (module docstring), driven by message stamps.

    Parameters
    ----------
    values:
        Resolved ``controller`` parameters (dotted names, see ``core.param_specs``).
    bridge_state_input:
        True (the node): nothing is commanded until :meth:`on_bridge_state` reports
        ``'enabled'``.  False (offline replay): there is no bridge state input and the wheels
        are taken to follow the commands.

    """

    def __init__(self, values: Mapping[str, Any], *, bridge_state_input: bool = True) -> None:
        self._values = dict(values)
        self.controller: TrackingController = make_controller(self._values)
        self._gates = {name: InputGate(name, self._gate_config(name)) for name in INPUTS}
        self._ongoing: dict[str, DropReason | None] = dict.fromkeys(INPUTS)
        self._superseded = 0
        self._refs: deque[_Ref] = deque(maxlen=BUFFER_LENGTH)
        self._odom: deque[tuple[float, float, float]] = deque(maxlen=BUFFER_LENGTH)
        self._pending: tuple[Admitted, float, float, float] | None = None
        self._last_pose: tuple[Admitted, float, float, float] | None = None
        self.bridge_state_input = bridge_state_input
        self.bridge_state: str | None = None if bridge_state_input else BRIDGE_ENABLED
        self.enabled = bool(self._values['enabled'])
        self.mode = Mode.IDLE
        self.reason = self._bridge_reason() if bridge_state_input else 'waiting for inputs'
        self.steps = 0
        self.restarts = 0
        self.last_output: StepOutput | None = None
        self._last_output_at = (-math.inf, -math.inf)
        self._fresh_start = True
        self._prev_step_stamp = -math.inf
        self._prev_step_mono_s = -math.inf
        #: Pose of C and encoder velocity of the previous tracking step (the jump check).
        self._prev_tracked: tuple[float, float, float, float, float] | None = None
        self.clock_steps = 0
        self._braking_since: tuple[float, float, float] | None = None
        #: The commands sent, (stamp [s], dt [s], v_dot, omega_dot), for the braking prediction.
        self._sent: deque[tuple[float, float, float, float]] = deque(maxlen=BUFFER_LENGTH)
        self.latched_fault: str | None = None
        #: Why tracking stopped on a stale input, until an explicit request (enable, reset).
        self.latched_stop: str | None = None
        self.last_fault: str | None = None
        self.faults = 0
        #: Stops latched by :meth:`_implausible_pose` (tracking error, pose jump).
        self.pose_stops = 0
        #: Steps that held the chair at zero at a reference that stands still.
        self.holds = 0
        #: Tracking steps on a predicted velocity: the encoders were late (LATE_ODOM_PERIODS).
        self.late_odom_steps = 0
        # drops as last seen by the health, and when (monotonic) [s]
        self._drops_seen = 0
        self._drop_seen_mono_s = -math.inf

    # -- configuration ---------------------------------------------------------------------

    @property
    def values(self) -> dict[str, Any]:
        """Return the parameter values in use (a copy)."""
        return dict(self._values)

    def _gate_config(self, name: str) -> GateConfig:
        bounds = INPUT_BOUNDS[name]
        if name == 'odom':  # what the wheels can do, not just what is absurd
            bounds = (min(bounds[0], self._values['odom.max_linear_velocity']),
                      min(bounds[1], self._values['odom.max_angular_velocity']))
        return GateConfig(max_age_s=self._values['input_timeout_s'],
                          max_future_s=self._values['input_max_future_s'],
                          bounds=bounds, unstamped=Unstamped.DROP)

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
        for name, gate in self._gates.items():
            gate.config = self._gate_config(name)

    def set_enabled(self, enabled: bool) -> None:
        """
        Enable tracking (it starts when the inputs allow) or brake to a stop and idle.

        Enabling is an explicit request: it clears a latched fault and, unless tracking,
        forgets the last input stamps (see :meth:`_rearm`).
        """
        self.enabled = bool(enabled)
        if self.enabled:
            self._clear_fault()
            return
        if self.mode is Mode.TRACKING:
            self._start_braking('disabled')
        elif self.mode is Mode.IDLE:
            self.reason = 'disabled'

    def disable(self, now_s: float, now_mono_s: float) -> StepOutput | None:
        """
        ``set_enabled(False)`` and return the first braking command at once (``None`` if none).

        A stop asked for between two control periods brakes now, not at the next period: with
        the chair file's 0.1 s period the bridge went on integrating the last tracking
        acceleration for up to a period (issue 18's search: ``~/enable false`` at 0.338 m/s,
        the chair rose to 0.389 m/s).  ``None`` while idle, or while the bridge does not
        follow the commands.
        """
        self.set_enabled(False)
        if self.mode is not Mode.BRAKING or not self._bridge_follows():
            return None
        period = self._values['control_period_s']
        return self._brake(now_s, period, self._odom_for(now_s), now_s, now_mono_s)

    def fault(self, reason: str, now_s: float, now_mono_s: float) -> StepOutput | None:
        """
        Report a failure outside the loop (an exception in a node callback) and latch it.

        Starts braking and returns the first braking command (``None`` at a standstill or while
        the bridge does not follow the commands); while braking already, the next one if none
        went out for a control period.  Later poses only brake; the status is ERROR until
        ``set_enabled(True)`` or :meth:`reset` (module docstring).
        """
        self.faults += 1
        self.latched_fault = reason
        self.last_fault = reason
        self._pending = None
        if not self._bridge_follows():
            return None
        period = self._values['control_period_s']
        if self.mode is Mode.BRAKING:
            if self._since_output(now_s, now_mono_s) < period * (1.0 - 1e-6):
                return None
        else:
            self._start_braking(f'fault: {reason}')
        return self._brake(now_s, period, self._odom_for(now_s), now_s, now_mono_s)

    def reset(self) -> None:
        """
        Restart the controller from theta(0); tracking resumes when the inputs allow.

        An explicit request: clears a latched fault and, unless tracking, forgets the last
        input stamps.
        """
        self.controller = make_controller(self._values)
        self._pending = None
        self._fresh_start = True
        self._clear_fault()
        if self.mode is Mode.TRACKING:
            self.mode = Mode.IDLE
            self.reason = 'reset'

    def _clear_fault(self) -> None:
        self.latched_fault = None
        self.latched_stop = None
        if self.mode is not Mode.TRACKING:
            self._rearm()

    def _rearm(self) -> None:
        """Forget the last stamps and the buffered inputs (a clock may have stepped back)."""
        for gate in self._gates.values():
            gate.rearm()
        self._refs.clear()
        self._odom.clear()
        self._pending = None
        self._last_pose = None
        self._prev_step_stamp = -math.inf

    # -- inputs ------------------------------------------------------------------------------

    def counters(self) -> dict[str, int]:
        """Return every drop counter, ``'<input>.<reason>'`` -> count (zeros included)."""
        out: dict[str, int] = {}
        for name in INPUTS:
            out.update(self._gates[name].counters())
            out[f'{name}.superseded'] = self._superseded if name == 'pose' else 0
        return out

    def _admit(self, name: str, stamp_s: float, values: tuple[float, ...], now_s: float,
               now_mono_s: float) -> Admitted | None:
        gate = self._gates[name]
        before = gate.dropped.copy()
        admitted = gate.admit(stamp_s, values, now_s, now_mono_s)
        if admitted is not None:
            self._ongoing[name] = None
            return admitted
        (reason,) = (gate.dropped - before).keys()
        if reason in FAULT_REASONS:
            self._ongoing[name] = reason
        return None

    def on_reference(self, stamp_s: float, x: float, y: float, theta: float, v: float,
                     omega: float, *, now_s: float, now_mono_s: float) -> StepOutput | None:
        """Take a reference (G pose [m, m, rad], v [m/s], omega [rad/s] at C)."""
        if self._admit('reference', stamp_s, (x, y, theta, v, omega), now_s,
                       now_mono_s) is None:
            return None
        self._refs.append(_Ref(stamp_s, x, y, theta, v, omega))
        return self._try_pending(now_s, now_mono_s)

    def on_odom(self, stamp_s: float, v: float, omega: float, *, now_s: float,
                now_mono_s: float) -> StepOutput | None:
        """Take the wheel-encoder velocity at C (v [m/s], omega [rad/s])."""
        if self._admit('odom', stamp_s, (v, omega), now_s, now_mono_s) is None:
            return None
        self._odom.append((stamp_s, v, omega))
        return self._try_pending(now_s, now_mono_s)

    def on_pose(self, stamp_s: float, x: float, y: float, theta: float, *, now_s: float,
                now_mono_s: float) -> StepOutput | None:
        """Take the pose of C ([m, m, rad]) and run one control step if the inputs allow."""
        admitted = self._admit('pose', stamp_s, (x, y, theta), now_s, now_mono_s)
        if admitted is None:
            return self._reoffer(stamp_s, (x, y, theta), now_s, now_mono_s)
        if self._pending is not None and self._bridge_follows():
            self._superseded += 1
        self._pending = (admitted, x, y, theta)
        self._last_pose = self._pending
        return self._try_pending(now_s, now_mono_s)

    def _reoffer(self, stamp_s: float, pose: tuple[float, float, float], now_s: float,
                 now_mono_s: float) -> StepOutput | None:
        """
        Offer the last pose again when it comes again while idle (module docstring).

        A lockstep platform repeats its first state until the first command; when that
        pose found no reference yet, its repetition (a duplicate, still counted) lets the
        step happen once the reference arrives, instead of stalling the start.
        """
        last = self._last_pose
        if (self.mode is not Mode.IDLE or self._pending is not None or last is None
                or abs(last[0].stamp_s - stamp_s) > STAMP_TOLERANCE_S or last[1:] != pose):
            return None
        self._pending = last
        return self._try_pending(now_s, now_mono_s)

    def on_bridge_state(self, state: str, *, now_s: float, now_mono_s: float
                        ) -> StepOutput | None:
        """
        Take the CAN bridge's run state; only ``'enabled'`` means the wheels follow the commands.

        Any other state ends tracking or braking at once (``IDLE``, no output); ``'enabled'``
        lets a held pose step through the resume check.
        """
        self.bridge_state = str(state)
        if not self.bridge_state_input:
            return None
        if self._bridge_follows():
            return self._try_pending(now_s, now_mono_s)
        self.mode = Mode.IDLE
        self.reason = self._bridge_reason()
        self._fresh_start = True
        self._braking_since = None
        return None

    def _bridge_follows(self) -> bool:
        return not self.bridge_state_input or self.bridge_state == BRIDGE_ENABLED

    def _bridge_reason(self) -> str:
        if self.bridge_state is None:
            return 'waiting for bridge_state: the wheels are not known to follow accel_cmd'
        if self.bridge_state == BRIDGE_MANUAL:
            return ("bridge manual: the occupant's joystick drives; autonomy again after the "
                    "bridge's ~/enable with the stick neutral")
        return f'bridge {self.bridge_state}: the wheels do not follow accel_cmd'

    # -- time ------------------------------------------------------------------------------

    def check_timeouts(self, now_s: float, now_mono_s: float) -> StepOutput | None:
        """
        Handle the passing of time: node clock ``now_s``, monotonic ``now_mono_s`` [s].

        Gives up waiting for the inputs of a pending pose after ``sync_wait_s``; detects a
        stale pose while tracking; emits one braking command per ``control_period_s`` while
        braking without poses (or, with a latched fault, without braking commands).
        """
        if not self._bridge_follows():
            return None
        if (self._pending is not None
                and self._pending[0].age_s(now_s, now_mono_s) >= self._values['sync_wait_s']):
            out = self._step_pending(now_s, now_mono_s)
            if out is not None:
                return out
        period = self._values['control_period_s']
        pose_stale = not self._fresh('pose', now_s, now_mono_s)
        if pose_stale and self.mode is Mode.TRACKING:
            self._start_braking('pose stale')
            self.latched_stop = 'pose stale'
        if self.mode is not Mode.BRAKING:
            return None
        since = self._since_output(now_s, now_mono_s)
        if pose_stale:
            due = since >= period * (1.0 - 1e-6)
        else:
            due = self.latched_fault is not None and since >= FAULT_BRAKING_PERIODS * period
        if not due:
            return None
        return self._brake(now_s, period, self._odom_for(now_s), now_s, now_mono_s)

    def _fresh(self, name: str, now_s: float, now_mono_s: float) -> bool:
        return self._gates[name].fresh(self._values['input_timeout_s'], now_s, now_mono_s)

    def _since_output(self, now_s: float, now_mono_s: float) -> float:
        if self.last_output is None:
            return math.inf
        return _since(self.last_output.stamp_s, *self._last_output_at, now_s, now_mono_s)

    # -- the step --------------------------------------------------------------------------

    def _try_pending(self, now_s: float, now_mono_s: float) -> StepOutput | None:
        if self._pending is None or not self._bridge_follows():
            return None
        if self._values['sync_wait_s'] > 0.0:
            stamp = self._pending[0].stamp_s - STAMP_TOLERANCE_S
            have_ref = bool(self._refs) and self._refs[-1].stamp_s >= stamp
            have_odom = bool(self._odom) and self._odom[-1][0] >= stamp
            if not (have_ref and have_odom):
                return None
        return self._step_pending(now_s, now_mono_s)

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
        if i > 0 and (self._values['feedforward.linear.lead_s'] > 0.0
                      or self._values['feedforward.angular.lead_s'] > 0.0):
            before = self._refs[i - 1]
            v_dot, omega_dot = reference_acceleration(
                r.stamp_s, r.v, r.omega, before.stamp_s, before.v, before.omega,
                self._values['input_timeout_s'])
            if v_dot != 0.0 or omega_dot != 0.0:
                ref = replace(ref, v_dot=v_dot, omega_dot=omega_dot)
        return ref, r.stamp_s

    def _step_pending(self, now_s: float, now_mono_s: float) -> StepOutput | None:
        assert self._pending is not None
        admitted, x, y, theta = self._pending
        stamp = admitted.stamp_s
        self._pending = None
        odom = self._odom_for(stamp) if self._fresh('odom', now_s, now_mono_s) else None
        # braking with a latched fault or disabled runs braking_command only
        wanted = self.mode is Mode.TRACKING or (self.latched_fault is None and self.enabled)
        found = (self._reference_for(stamp)
                 if wanted and self._fresh('reference', now_s, now_mono_s) else None)
        dt = stamp - self._prev_step_stamp
        if self.mode is Mode.BRAKING:
            if self._can_start(admitted, odom, found, x, y, now_s, now_mono_s):
                assert odom is not None and found is not None
                return self._track(stamp, x, y, theta, odom, found, True, now_s, now_mono_s)
            period = self._values['control_period_s']
            dt = dt if 0.0 < dt <= self._values['max_step_s'] else period
            return self._brake(stamp, dt, odom, now_s, now_mono_s)
        if self.mode is Mode.IDLE:
            if not self._can_start(admitted, odom, found, x, y, now_s, now_mono_s):
                return None
            assert odom is not None and found is not None
            return self._track(stamp, x, y, theta, odom, found, True, now_s, now_mono_s)
        # tracking
        if odom is None or found is None:
            self._start_braking(self._missing(odom, found))
            self.latched_stop = self.reason
            return self._brake(stamp, self._values['control_period_s'], odom, now_s,
                               now_mono_s)
        max_step = self._values['max_step_s']
        step_dt: float | None = None
        if not self._fresh_start and not (0.0 < dt <= max_step):
            # a stamp gap the monotonic clock did not see: the clock stepped (NTP, chrony).
            # Step on with the time that passed instead of restarting (a restart at cruise
            # jolted the chair: -5.7 m/s^2 for a period in the fault campaign)
            mono_dt = now_mono_s - self._prev_step_mono_s
            if 0.0 < mono_dt <= max_step:
                step_dt = mono_dt
                self.clock_steps += 1
        restart = self._fresh_start or (step_dt is None and not (0.0 < dt <= max_step))
        if restart and not self._fresh_start:
            self.restarts += 1
        why = self._implausible_pose(x, y, theta, odom, found[0],
                                     None if restart else (dt if step_dt is None else step_dt))
        if why is not None:
            self._start_braking(why)
            self.latched_stop = why
            self.pose_stops += 1
            return self._brake(stamp, self._values['control_period_s'], odom, now_s,
                               now_mono_s)
        return self._track(stamp, x, y, theta, odom, found, restart, now_s, now_mono_s,
                           dt_s=step_dt)

    def _implausible_pose(self, x: float, y: float, theta: float, odom: tuple[float, float],
                          ref: Reference, dt_s: float | None) -> str | None:
        """
        Return why a pose must not be tracked, or ``None`` (module docstring, Stops latch).

        The pose of C farther than ``max_tracking_error_m`` from the reference's C point, or
        farther than ``max_pose_jump_m`` / ``max_pose_jump_rad`` from where the encoder
        velocities (the mean of this step's and the previous one's) moved the previous pose
        over ``dt_s`` (not checked on the first step after a start or a restart).
        """
        error = math.hypot(x - ref.x_c, y - ref.y_c)
        if error > self._values['max_tracking_error_m']:
            return (f'tracking error {error:.2f} m > max_tracking_error_m '
                    f"{self._values['max_tracking_error_m']:g} m (a pose jump, or the chair "
                    'cannot follow)')
        prev = self._prev_tracked
        if prev is None or dt_s is None:
            return None
        px, py, ptheta, pv, pw = prev
        ex, ey, etheta = integrate_arc(px, py, ptheta, 0.5 * (pv + odom[0]),
                                       0.5 * (pw + odom[1]), dt_s)
        jump = math.hypot(x - ex, y - ey)
        turn = abs(wrap_angle(theta - etheta))
        if jump > self._values['max_pose_jump_m']:
            return (f'pose jumped {jump:.2f} m from where the odometry moved it (> '
                    f"max_pose_jump_m {self._values['max_pose_jump_m']:g} m)")
        if turn > self._values['max_pose_jump_rad']:
            return (f'pose heading jumped {turn:.2f} rad from the odometry (> '
                    f"max_pose_jump_rad {self._values['max_pose_jump_rad']:g} rad)")
        return None

    def _can_start(self, pose: Admitted, odom: tuple[float, float] | None,
                   found: tuple[Reference, float] | None, x: float, y: float, now_s: float,
                   now_mono_s: float) -> bool:
        """Return True if tracking may (re)start with this pose; else say why in ``reason``."""
        if self.latched_fault is not None:
            if self.mode is Mode.IDLE:
                self.reason = (f'fault: {self.latched_fault} (latched: ~/enable or ~/reset '
                               'to resume)')
            return False
        if not self.enabled:
            if self.mode is Mode.IDLE:
                self.reason = 'disabled'
            return False
        if self.latched_stop is not None:
            if self.mode is Mode.IDLE:
                self.reason = (f'stopped: {self.latched_stop} (~/enable or ~/reset to '
                               'resume)')
            return False
        if odom is None or found is None:
            if self.mode is Mode.IDLE:
                self.reason = self._missing(odom, found)
            return False
        if pose.age_s(now_s, now_mono_s) > self._values['input_timeout_s']:
            if self.mode is Mode.IDLE:
                self.reason = 'pose stale'
            return False
        return self._agrees(x, y, found[0])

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
               odom: tuple[float, float], found: tuple[Reference, float], restart: bool,
               now_s: float, now_mono_s: float, dt_s: float | None = None) -> StepOutput:
        v, w = odom
        if (not restart and self._odom and stamp - self._odom[-1][0]
                > LATE_ODOM_PERIODS * self._values['control_period_s']):
            # late encoders: on the newest velocity as it was, the adaptive law and its
            # drive-lag model saw no effect of what they commanded and pushed on (the deployed
            # chair sped up 0.055 m/s while its odometry was lost, and stopped 2 cm past d_max)
            v, w = self._predicted_velocity(stamp)
            self.late_odom_steps += 1
        ref, ref_stamp = found
        if restart:
            self.controller.reset(v, w)
            dt = self._values['control_period_s']
            self._fresh_start = False
        else:
            dt = stamp - self._prev_step_stamp if dt_s is None else dt_s
        if self._holds(ref, Measurement(x, y, theta, v, w)):
            # a reference that stands still with the chair at rest: braking what is left of
            # its speed, never a creep towards it (ITC's -v_b, the last centimetre); the
            # controller starts afresh when the reference moves
            tau = BRAKING_TIME_CONSTANT_PERIODS * self._values['control_period_s']
            cmd, diag = self.controller.hold(Measurement(x, y, theta, v, w), ref, dt, tau)
            self._fresh_start = True
            self.holds += 1
        else:
            cmd, diag = self.controller.step(dt, Measurement(x, y, theta, v, w), ref)
        self._prev_tracked = (x, y, theta, v, w)
        self.mode = Mode.TRACKING
        self.reason = 'tracking'
        self.steps += 1
        self._prev_step_stamp = stamp
        self._prev_step_mono_s = now_mono_s
        return self._output(StepOutput(stamp, cmd, dt, Mode.TRACKING, diag, ref, ref_stamp),
                            now_s, now_mono_s)

    def _holds(self, ref: Reference, meas: Measurement) -> bool:
        """
        Return True if the reference stands still and the chair is at rest (hold at zero).

        Not while the law still asks for more than ``standstill_velocity`` towards a reference
        ahead (:meth:`TrackingController.approach_mps`): a chair that came to rest short of the
        end of its path (the feed-forward lead brakes it early) goes on to the end.  Never
        towards a reference it passed: that one stays held.
        """
        if not self._values['hold_at_rest']:
            return False
        still = self._values['standstill_velocity']
        standing = ref.v == 0.0 and ref.omega == 0.0 and ref.v_dot == 0.0 and ref.omega_dot == 0.0
        at_rest = abs(meas.v) <= still and self._values['geometry.a_m'] * abs(meas.omega) <= still
        return standing and at_rest and self.controller.approach_mps(meas, ref) <= still

    def _output(self, out: StepOutput, now_s: float, now_mono_s: float) -> StepOutput:
        self.last_output = out
        self._last_output_at = (now_s, now_mono_s)
        self._sent.append((out.stamp_s, out.dt_s, out.command.v_dot, out.command.omega_dot))
        return out

    def _start_braking(self, reason: str) -> None:
        self.mode = Mode.BRAKING
        self.reason = reason
        self._prev_tracked = None
        self._braking_since = None
        self._fresh_start = True

    def _brake(self, stamp: float, dt: float, odom: tuple[float, float] | None, now_s: float,
               now_mono_s: float) -> StepOutput | None:
        """
        Return the next braking command, or ``None`` (and go idle) once stopped.

        The velocity braked on is predicted (:meth:`_predicted_velocity`): each recent encoder
        velocity moved to ``stamp`` by the commands sent since it was sampled, so a lag of the
        encoders (DDS, a lossy bus) does not make the stop over-brake, reverse and oscillate;
        the median of three predictions forgets one glitch.  The chair never decelerates more
        than it was told (the bridge's limits only take from a command), so the prediction is
        at most the truth, and the stop, ``-v / tau`` within the deceleration limits with
        ``tau`` = :data:`BRAKING_TIME_CONSTANT_PERIODS` periods, never brakes past zero on it.
        Idle once the prediction stands still and the newest encoder velocity (``odom``, if
        fresh) does too, or after ``braking_timeout_s``.
        """
        if self._braking_since is None:
            self._braking_since = (stamp, now_s, now_mono_s)
        still = self._values['standstill_velocity']
        a_m = self._values['geometry.a_m']

        def stopped(v: float, w: float) -> bool:
            return abs(v) <= still and a_m * abs(w) <= still

        v, w = self._predicted_velocity(stamp)
        braking_s = _since(*self._braking_since, now_s, now_mono_s)
        timed_out = braking_s > self._values['braking_timeout_s']
        if (stopped(v, w) and (odom is None or stopped(*odom))) or timed_out:
            self.mode = Mode.IDLE
            if timed_out:
                self.reason += '; braking timed out before standstill'
            return None
        tau = BRAKING_TIME_CONSTANT_PERIODS * self._values['control_period_s']
        cmd = braking_command(dt, v, w, self.controller.config.limits, time_constant_s=tau)
        self._prev_step_stamp = stamp
        return self._output(StepOutput(stamp, cmd, dt, Mode.BRAKING), now_s, now_mono_s)

    def _predicted_velocity(self, stamp_s: float) -> tuple[float, float]:
        """
        Return the velocity (v [m/s], omega [rad/s]) at ``stamp_s`` the encoders and commands say.

        Each of the last :data:`BRAKING_SAMPLES` encoder velocities plus the integral, from its
        sample time to ``stamp_s``, of the commands sent (each acts for its ``dt_s`` from its
        stamp) as the bridge's jerk limit executes them (``limits.*.max_jerk``; 0: at once,
        :func:`~wheelchair_control.core.command_integral.executed_integral`); the median of
        these (of two: the one nearer zero), never farther from zero than the newest one's (a
        sample too high is outvoted; one that says the chair stopped ends the stop, which is
        safe).  None at all: rest.
        """
        samples = list(self._odom)[-BRAKING_SAMPLES:]
        if not samples:
            return 0.0, 0.0
        vs, ws = [], []
        sent = list(self._sent)
        linear = [(s, dt, v_dot) for s, dt, v_dot, _ in sent]
        angular = [(s, dt, w_dot) for s, dt, _, w_dot in sent]
        jerk_v = self._values['limits.linear.max_jerk']
        jerk_w = self._values['limits.angular.max_jerk']
        for sampled_s, v, w in samples:
            vs.append(v + executed_integral(linear, sampled_s, stamp_s, jerk_v))
            ws.append(w + executed_integral(angular, sampled_s, stamp_s, jerk_w))
        return _towards_zero(_middle(vs), vs[-1]), _towards_zero(_middle(ws), ws[-1])

    # -- health ----------------------------------------------------------------------------

    def stale_inputs(self, now_s: float, now_mono_s: float) -> list[str]:
        """Return the inputs older than ``input_timeout_s`` (never seen ones too)."""
        return [name for name in INPUTS if not self._fresh(name, now_s, now_mono_s)]

    def _health(self, now_s: float, now_mono_s: float) -> tuple[Level, str, list[str]]:
        """Return the level, the message and the stale inputs (module docstring, Health)."""
        stale = self.stale_inputs(now_s, now_mono_s)
        ongoing = [f'{name} {reason.value}' for name, reason in self._ongoing.items()
                   if reason is not None]
        mode = self.mode.value
        if self.latched_fault is not None:
            return (Level.ERROR, f'fault: {self.latched_fault}; {mode} (latched until '
                    '~/enable or ~/reset)', stale)
        if stale and (self.steps > 0 or self.mode is Mode.BRAKING):
            return Level.ERROR, f'inputs stale: {", ".join(stale)}; {mode}', stale
        if ongoing and self.mode is not Mode.TRACKING:
            return Level.ERROR, f'inputs dropped: {", ".join(ongoing)}; {mode}', stale
        if self.bridge_state == 'fault' and self.mode is not Mode.TRACKING:
            return Level.ERROR, f'idle: {self.reason}', stale
        if self.mode is Mode.BRAKING:
            return Level.WARN, f'braking: {self.reason}', stale
        if self.mode is Mode.IDLE:
            return Level.WARN, f'idle: {self.reason}', stale
        dropped = sum(gate.faults for gate in self._gates.values())
        if dropped != self._drops_seen:  # a drop since the last look: when it was seen
            self._drops_seen, self._drop_seen_mono_s = dropped, now_mono_s
        if dropped and now_mono_s - self._drop_seen_mono_s <= DROP_WARN_S:
            return (Level.WARN, f'tracking; {dropped} input messages dropped (the last within '
                    f'{DROP_WARN_S:g} s)', stale)
        return Level.OK, 'tracking', stale

    def status(self, now_s: float, now_mono_s: float) -> Status:
        """
        Return the health at node time ``now_s``, monotonic time ``now_mono_s`` [s].

        Levels as in the module docstring (Health), with the counters and the state as values.
        """
        level, message, stale = self._health(now_s, now_mono_s)
        values = {'mode': self.mode.value, 'controller_type': self._values['controller_type'],
                  'enabled': str(self.enabled), 'steps': str(self.steps),
                  'restarts': str(self.restarts), 'clock_steps': str(self.clock_steps),
                  'stale_inputs': ','.join(stale),
                  'bridge_state': (self.bridge_state or 'none received')
                  if self.bridge_state_input else 'not used'}
        values.update({f'dropped.{k}': str(v) for k, v in self.counters().items()})
        if self.last_output is not None:
            values['last_dt_s'] = f'{self.last_output.dt_s:.6f}'
        values['faults'] = str(self.faults)
        values['pose_stops'] = str(self.pose_stops)
        if self.last_fault is not None:
            values['last_fault'] = self.last_fault
        return Status(level, message, values)

    def status_level(self, now_s: float, now_mono_s: float) -> Level:
        """Return only the level of :meth:`status` (cheaper, for every message)."""
        return self._health(now_s, now_mono_s)[0]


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


__all__ = ['BRIDGE_ENABLED', 'BRIDGE_MANUAL', 'BRIDGE_STATES', 'ControlLoop', 'ForwardClock',
           'Level', 'Mode', 'Status', 'StepOutput', 'reference_at']

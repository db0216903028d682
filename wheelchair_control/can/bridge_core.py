"""
The CAN bridge's safety logic as a plain class: :class:`BridgeCore` (no ROS in here).

The ``can_bridge`` node converts messages and calls this class; every rule below is here,
stepped by explicit calls with the times passed in, so that its tests run on a fake clock.
Each call takes two clocks: ``now_s``, the node clock [s] (stamps are on it; it can step) and
``now_mono_s``, a monotonic clock [s] (``time.monotonic()``; the drives' time base).

Ports
-----
The core talks to the bus through two small protocols: :class:`DrivePort` (what
:class:`~wheelchair_control.can.drive.Cia402Drive` offers) and :class:`MasterPort` (what
:class:`~wheelchair_control.can.master.CanMaster` offers).  Tests give it fakes.

Calls
-----
``step(now_s, now_mono_s)``
    One SYNC period (the node's SYNC thread, every ``sync_period_s``): health checks, run
    state, limiter, one RPDO per drive, SYNC, and the bridge heartbeat.  The heartbeat is sent
    only from here, so that when this loop stops for any reason (thread death, deadlock, hang,
    crash) the drives' heartbeat consumers and RPDO deadline monitors stop the wheels.
``on_accel_cmd(stamp_s, accel, alpha, now_s, now_mono_s)``, ``on_cmd_vel(...)``
    Commands, admitted by one :class:`~wheelchair_control.core.input_gate.InputGate` each:
    NaN/inf, unstamped, future, duplicate, out-of-order or stale-on-arrival commands are
    dropped and counted (``'<input>.<reason>'``).  A command is fresh for ``cmd_timeout_s``
    from its stamp, bounded by the monotonic time since its arrival, so a clock step cannot
    keep the chair going.  An accel_cmd acts for ``accel_cmd_period_s`` from its arrival (the
    controller's period), then the wheels hold their velocity: a late command does not stretch
    the previous acceleration.  Nor does an early command cut it short: every command changes
    the velocity by its acceleration times the time to the next command's stamp (at most
    ``accel_cmd_period_s``), as the controller's predictions assume, however DDS and the
    executors space the arrivals; what a command still owed when the next one arrived is
    carried into the next one's period (:meth:`_carried`: at most one period at the
    acceleration limit, never weakening a deceleration or a stop).  It also moves the wheels
    at once (at most one RPDO between two SYNCs, so a command storm cannot flood the bus).
``on_joystick(stamp_s, command, now_s, now_mono_s, source)``, ``on_joy_axes(...)``
    The occupant's joystick (a :class:`~wheelchair_control.can.joystick.JoystickCommand`),
    one gate per source (``joy``: ``sensor_msgs/Joy``, with the optional deadman button;
    ``joystick``: ``TwistStamped``), so one source's stamps cannot make the other's look out of
    order.  A deflected joystick always wins: in ``ENABLED`` any admitted deflection switches
    to ``MANUAL`` at once (the controller, told through ``bridge_state``, goes idle), and from
    the next SYNC step on the wheels follow the joystick through the same limiter; accel_cmd
    and cmd_vel are ignored until ``~/enable``.  A source drives the wheels only once it has
    been seen neutral since the last activation or recovery, and while it stays fresh (a stick
    held through a fault, held at start-up, or a driver that went silent and came back
    deflected, holds the chair at rest until it is centred).  A deflected message dropped for
    its stamp only (out of order, from the future, stale on arrival: its driver's clock
    stepped) still cancels autonomy, without driving.  A neutral joystick is no command: it
    neither moves the chair nor feeds the watchdog in ``ENABLED``.
``on_feedback(feedback, now_s, now_mono_s) -> OdomSample | None``
    One drive's TPDO.  TPDOs are paired by the SYNC they answer (the last SYNC sent before
    their reception), never by arrival order: a lost frame drops that period's pair, it does
    not skew the wheels against each other.  A pair older than :data:`FEEDBACK_MAX_AGE_S` on
    arrival (a backlog) is dropped, not published as fresh; a pair whose wheel speeds are
    beyond what the wheels can do (:data:`PLAUSIBLE_WHEEL_SPEED_FACTOR` times
    ``limits.wheel.max_velocity``) is dropped, and never taken as the chair's speed.  The
    odometry is stamped with the node time of its SYNC, when the drives sampled their
    encoders.
``on_emcy(node_id, code, words)``, ``on_heartbeat_event(event)``
    An EMCY (other than error reset), a boot-up, or a drive leaving NMT Operational latch FAULT.
``request_enable()``, ``request_disable()``, ``request_halt()``, ``request_recover()``
    The services.  Each returns ``(accepted, message)``.  ``~/enable`` and ``~/recover`` are
    refused while a joystick is fresh and deflected.
``refuse_update(config, now_s, now_mono_s)``, ``update_config(config)``
    Run-time parameters: the joystick's mapping cannot change while it drives or is
    deflected; every other bound is in the parameter spec (floors of the deceleration and
    jerk limits, a read-only ``cmd_timeout_s`` of at most 1 s).

Run states (:class:`RunState`, published as ``bridge_state``)
-------------------------------------------------------------
- ``DISABLED`` (after activation until ``~/enable``, unless ``autostart`` enables; after
  ``~/disable``): ramp to zero at the deceleration limits, then Switch On Disabled.
- ``ENABLED``: the wheels follow the fresh command (accel_cmd wins over cmd_vel).  Only in
  this state do the wheels follow the controller's or cmd_vel's commands.
- ``MANUAL``: the occupant's joystick took over (a deflection beyond the deadband while
  ``ENABLED``).  The wheels follow the fresh joystick command through the limiter (neutral:
  ramp to rest and hold).  No fresh joystick message for ``cmd_timeout_s`` (deflected or not):
  ramp to zero at the deceleration limits, then ``STOPPED``.  Only ``~/enable`` with the
  stick neutral (or silent) gives the chair back to autonomy (``ENABLED``); an enable with the
  stick deflected is refused.
- ``STOPPED``: the command watchdog stopped the chair.  It latches at the first SYNC step
  that finds no fresh command (accel_cmd, cmd_vel; in ``MANUAL`` no fresh joystick) while the
  setpoint or a wheel moves or the last command asked for motion; a stale stream at rest with
  zero commanded is no stop (Nav2 between goals).  The ramp to zero runs inside ``STOPPED``,
  then Quick Stop Active.  Level ERROR.  Only ``~/enable`` leaves it; a fresh command alone
  does not, even mid-ramp (no unexpected motion).
- ``HALTED``: ``~/halt``; ramp to zero, then Quick Stop Active.  ``~/enable`` leaves it.
- Every ramp (``STOPPED``, ``HALTED``, ``DISABLED``) has a time bound, set at its first step
  from the state and the limits then (:meth:`~.limiter.BodyLimiter.stop_time_bound_s`); past
  it the drives quick-stop on their own ramp.  A drive that leaves Operation Enabled during
  the ramp latches ``FAULT`` (both drives quick-stop), as it does while following commands.
- ``FAULT`` (latched): a lost drive heartbeat or TPDO stream, an EMCY, a drive in Fault, a
  drive leaving Operation Enabled that was not asked to (its quick-stop input, STO,
  undervoltage), a reboot, bus-off, a send error, an exception at a callback boundary,
  drives that do not reach Operation Enabled in time, or in torque mode a wheel over its
  speed bound, a wheel that cannot follow at the torque limit, or no usable speed feedback
  (:mod:`~wheelchair_control.can.torque_loop`).  Both drives quick-stop on their own
  ramps.  Only ``~/recover`` leaves it (into ``RECOVERING``, then ``ENABLED`` from rest).
- ``RECOVERING``: fault reset and enable, up to ``recover_max_attempts`` times.

``~/enable`` while ``ENABLED`` changes nothing (it never steps the wheels to zero).  Every
enable starts the limiter from the wheels' measured velocity, so that it cannot step them.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import enum
import logging
import math
from typing import Protocol, Sequence

from wheelchair_control.can.bridge_params import BridgeConfig
from wheelchair_control.can.cia402 import Mode, State
from wheelchair_control.can.drive import (DriveConfig, DriveEvent, Feedback, HeartbeatEvent,
                                          HeartbeatEventKind, NMT_OPERATIONAL, nmt_state_name)
from wheelchair_control.can.emcy import EmcyEvent
from wheelchair_control.can.errors import CanLayerError
from wheelchair_control.can.joystick import JoystickCommand, JoystickMapping
from wheelchair_control.can.limiter import AxisLimiter, BodyLimiter, WheelSetpoint
from wheelchair_control.can.odometry import EncoderOdometry, OdometryState
from wheelchair_control.can.torque_loop import TorqueLoop, wheel_speeds
from wheelchair_control.can.units import position_delta_inc
from wheelchair_control.core.input_gate import DropReason, GateConfig, InputGate

logger = logging.getLogger(__name__)

#: Bound of a plausible linear command (velocity [m/s] or acceleration [m/s^2]).
MAX_LINEAR_COMMAND = 20.0
#: Bound of a plausible angular command (rate [rad/s] or acceleration [rad/s^2]).
MAX_ANGULAR_COMMAND = 50.0
#: Longest limiter step after a stalled loop, in SYNC periods (bounds a setpoint jump).
MAX_STEP_PERIODS = 5
#: A TPDO pair older than this on arrival is dropped, not published as fresh odometry [s].
FEEDBACK_MAX_AGE_S = 0.1
#: SYNC instants remembered to pair TPDOs with the SYNC they answer.
SYNCS_KEPT = 16
#: A command's RPDO between two SYNCs is sent only while the last SYNC is at most this many
#: periods old: with the SYNC loop stalled, an RPDO from the command path would restart the
#: drives' RPDO deadline and put off their own stop by up to a command period (search case
#: ``seed2_365``: 0.428 m against d_max 0.412 m).
SYNC_ALIVE_PERIODS = 1.5
#: Differences between a command's stamp spacing and the time it acted below this are clock
#: rounding, not a command cut short or stretched: nothing is carried [s].
CARRY_RESOLUTION_S = 1e-6
#: Heartbeat periods after activation during which a drive may still report its old NMT state.
NMT_GRACE_PERIODS = 3
#: Consecutive SYNC periods in which every drive must report Operation Enabled, on feedback
#: received a period or more after the recovery attempt began, before a recovery counts
#: (feedback from before the fault reset still says Operation Enabled).
RECOVERY_CONFIRM_PERIODS = 3
#: EMCYs after the first reason that a fault's text still names (the cause may come second).
MAX_LATER_EMCYS = 3
#: Wheel speed under which a wheel counts as stopped [rad/s].
STOPPED_WHEEL_RAD_S = 0.01
#: Bits on the wire of one CAN 2.0A frame with 8 data bytes, with stuffing, for bus load [bit].
BITS_PER_FRAME = 135
#: Received bus load above which the bus counts as flooded (a babbling node) [fraction].  The
#: drives' own TPDOs and heartbeats are about 11 % of 500 kbit/s; above about 60-70 % a CAN bus
#: delays its lower-priority frames, and a flooded virtual bus is counted late by a starved
#: receive thread (the fault campaign saw 80 % reached only after 1.3 s of a 92 % flood).
MAX_RECEIVED_BUS_LOAD = 0.6
#: Window over which the received bus load is judged [s].
BUS_LOAD_WINDOW_S = 0.25
#: Added to the time bound of a ramped stop, in SYNC periods (the steps' discretisation).
RAMP_BOUND_SLACK_PERIODS = 3
#: A wheel faster than ``limits.wheel.max_velocity`` times this is not what the wheels can do:
#: its TPDO pair is dropped (``feedback_implausible``) and never taken as the chair's speed [-].
PLAUSIBLE_WHEEL_SPEED_FACTOR = 1.5
#: Largest plausible ``Joy`` axis value (a joystick reports [-1, 1]) [-].
MAX_JOY_AXIS = 1.01
#: The occupant's joystick sources, one gate each: ``sensor_msgs/Joy`` on ``joy`` and
#: ``TwistStamped`` on ``joystick``.
JOYSTICK_SOURCES = ('joy', 'joystick')
#: Rim speed of a wheel that moves, for the watchdog [m/s]: above a wheel held against a
#: slope (torque mode: 0.05 m/s at most on 10 %), below any motion a person notices.
MOVING_WHEEL_MPS = 0.1
#: Setpoint speeds within these of zero are at rest for the watchdog [m/s, rad/s] (an enable
#: starts the limiter from a measured velocity that is rarely exactly zero).
REST_SETPOINT = (1e-3, 1e-3)
#: A command whose values are all within this of zero asks for no motion [SI].
ZERO_COMMAND = 1e-9


#: Drops of a joystick message that say nothing against its deflection (its stamp, not its
#: values, is wrong): such a deflection still cancels autonomy.
TIMING_DROPS = frozenset({DropReason.OUT_OF_ORDER, DropReason.FUTURE,
                          DropReason.STALE_ON_ARRIVAL})
#: The joystick at rest (no message yet, or a reset).
NEUTRAL = JoystickCommand(0.0, 0.0, deflected=False)


def _moves(values: tuple[float, float]) -> bool:
    """Return True if a command's values ask for motion (not all zero)."""
    return any(abs(v) > ZERO_COMMAND for v in values)


class RunState(enum.Enum):
    """What the bridge does with the drives while active (module docstring)."""

    DISABLED = 'disabled'
    ENABLED = 'enabled'
    MANUAL = 'manual'
    STOPPED = 'stopped'
    HALTED = 'halted'
    FAULT = 'fault'
    RECOVERING = 'recovering'


class DrivePort(Protocol):
    """What the core needs of one drive (:class:`~wheelchair_control.can.drive.Cia402Drive`)."""

    config: DriveConfig

    @property
    def state(self) -> State: ...

    @property
    def feedback(self) -> Feedback | None: ...

    def heartbeat_age_s(self, now_monotonic_s: float | None = None) -> float: ...

    def request_state(self, target: State) -> None: ...

    def request_fault_reset(self) -> None: ...

    def send_setpoint(self, target: int) -> int: ...


class MasterPort(Protocol):
    """What the core needs of the bus master (:class:`~.master.CanMaster`)."""

    @property
    def bus_off(self) -> bool: ...

    @property
    def heartbeat_running(self) -> bool: ...

    @property
    def frames_received(self) -> int: ...

    def send_sync(self) -> None: ...

    def tick_heartbeat(self, now_monotonic_s: float) -> bool: ...

    def stop_heartbeat(self) -> None: ...

    def arm_heartbeat(self, period_s: float) -> None: ...


@dataclass(frozen=True)
class OdomSample:
    """
    Odometry of one SYNC period, ready to publish.

    Attributes
    ----------
    stamp_s:
        Node time of the SYNC the drives sampled at [s].
    state:
        Pose, twist and covariances of C.
    wheel_angles_rad, wheel_rates_rad_s, wheel_efforts_nm:
        (left, right) joint positions [rad], velocities [rad/s] and efforts [N m].

    """

    stamp_s: float
    state: OdometryState
    wheel_angles_rad: tuple[float, float]
    wheel_rates_rad_s: tuple[float, float]
    wheel_efforts_nm: tuple[float, float]


@dataclass(frozen=True)
class Status:
    """Health for ``/diagnostics``: level (``'OK'``/``'WARN'``/``'ERROR'``), message, values."""

    level: str
    message: str
    values: dict[str, object]


class BridgeCore:
    """
    The bridge's run states, command gate, watchdog, health checks and odometry.

    Parameters
    ----------
    config:
        The checked bridge configuration.
    master:
        Bus master (SYNC, heartbeat, bus state).
    drives:
        (left, right) drives.

    """

    def __init__(self, config: BridgeConfig, master: MasterPort,
                 drives: Sequence[DrivePort]) -> None:
        self.master = master
        self.drives = list(drives)
        self.run_state = RunState.DISABLED
        self.fault_reason = ''
        self._fault_origin = ''
        self.counters: Counter[str] = Counter()
        self._configure(config)
        self.limiter = BodyLimiter(config.limits, config.geometry)
        self.torque_loop = TorqueLoop(config.torque, config.geometry, config.limits,
                                      config.sync_period_s)
        self.odometry = EncoderOdometry(config.geometry.left_wheel_radius_m,
                                        config.geometry.right_wheel_radius_m,
                                        config.geometry.wheel_separation_m, config.odom_noise)
        self.setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        #: The current accel_cmd's rate: its acceleration plus what it carried (per second
        #: of its period) [m/s^2, rad/s^2].
        self._accel: tuple[float, float] = (0.0, 0.0)
        #: What the current accel_cmd carried from the one it superseded [m/s, rad/s].
        self.carried_m_s: tuple[float, float] = (0.0, 0.0)
        self._vel: tuple[float, float] = (0.0, 0.0)
        self._sticks = {source: NEUTRAL for source in JOYSTICK_SOURCES}
        #: A source drives the chair only once it was seen neutral since the last activation
        #: or recovery, and while it stays fresh (a stick held through a fault, or a stuck
        #: axis at start-up, never drives it).
        self._stick_armed = dict.fromkeys(JOYSTICK_SOURCES, False)
        #: Joystick sources already told that their unstamped messages are dropped.
        self._told_unstamped: set[str] = set()
        self._last_command_moves = False
        #: (linear, angular): the last command step asked the axis towards rest, which drops an
        #: acceleration away from rest at once (:meth:`_step_commands`).
        self.braking_cut = (False, False)
        #: (linear, angular): this step's stop started from the measured speed, below a setpoint
        #: that led the wheels (:meth:`_rebase_stop`).
        self.rebased = (False, False)
        #: (linear, angular): the last control step's command was a full braking one (a stop
        #: re-bases at its start only: :meth:`_rebase_stop`).
        self._full_braking_axes = (False, False)
        #: Time bound of the ramp under way and the ramp's time so far [s] (its own steps).
        self._ramp_bound_s: float | None = None
        self._ramp_elapsed_s = 0.0
        self._ramp_timed_out = False
        self._drives_wanted_enabled = False
        #: The bridge stopped its own heartbeat for lack of feedback (:meth:`_blind_stop`).
        self._heartbeat_withheld = False
        #: When the drives were last asked to enable (the first command may take a period).
        self._enabled_mono_s = -math.inf
        self._last_step_mono_s: float | None = None
        self._last_step_s = 0.0
        self._rpdo_sent_between_syncs = False
        self._enable_deadline_mono_s: float | None = None
        self._activated_mono_s = 0.0
        self._recover_attempt = 0
        self._attempt_started_mono_s = 0.0
        self._recovery_confirmations = 0
        self._were_enabled = False
        self._syncs: deque[tuple[int, float, float]] = deque(maxlen=SYNCS_KEPT)
        self._sync_index = 0
        self._pending: dict[int, dict[int, Feedback]] = {}
        self._odom_base: dict[int, Feedback] | None = None
        self._odom_base_sync_mono_s = 0.0
        self._wheel_angle_rad = [0.0, 0.0]
        self._received: deque[tuple[float, int]] = deque()
        self.active = False

    # ------------------------------------------------------------------ configuration

    def _configure(self, config: BridgeConfig) -> None:
        self.config = config
        gate = GateConfig(max_age_s=min(config.cmd_max_age_s, config.cmd_timeout_s),
                          max_future_s=config.cmd_max_future_s,
                          bounds=(MAX_LINEAR_COMMAND, MAX_ANGULAR_COMMAND))
        self.joystick_mapping = JoystickMapping(config.joystick)
        old = getattr(self, 'gates', None)
        # Joy's gate judges the axes themselves: a deflection beyond full (1e6 from a broken
        # driver) is absurd, not clipped into a full-speed command
        axes = GateConfig(max_age_s=gate.max_age_s, max_future_s=gate.max_future_s,
                          bounds=(MAX_JOY_AXIS, MAX_JOY_AXIS))
        self.gates = {'accel_cmd': InputGate('accel_cmd', gate),
                      'cmd_vel': InputGate('cmd_vel', gate),
                      'joy': InputGate('joy', axes),
                      'joystick': InputGate('joystick', gate)}
        if old is not None:  # keep the counts and the order of the commands
            for name, g in old.items():
                self.gates[name].dropped, self.gates[name].last = g.dropped, g.last
                self.gates[name].admitted = g.admitted

    def refuse_update(self, config: BridgeConfig, now_s: float, now_mono_s: float
                      ) -> str | None:
        """
        Return why ``config`` may not be applied now, or ``None`` (the node's on-set check).

        The joystick's mapping (axes, signs, scales, deadband, deadman, maximum speeds) cannot
        change while the joystick drives (``MANUAL``) or is deflected: a sign flipped under a
        held stick would turn forward into reverse.  The bounds of every other parameter are
        in its spec (:data:`~wheelchair_control.can.bridge_params.CAN_BRIDGE`).
        """
        if config.joystick != self.config.joystick and (
                self.run_state is RunState.MANUAL or self.joystick_deflected(now_s, now_mono_s)):
            return ('joystick.* cannot change while the joystick drives or is deflected '
                    f'(run state {self.run_state.value}); release the stick, ~/enable, then set')
        return None

    def update_config(self, config: BridgeConfig) -> None:
        """Apply tunable parameters (limits, timeouts, odometry noise) from the next step."""
        self._configure(config)
        self.limiter.limits = config.limits
        self.limiter.linear.limits = config.limits.linear
        self.limiter.angular.limits = config.limits.angular
        self.odometry.noise = config.odom_noise

    # ------------------------------------------------------------------ lifecycle

    def activate(self, now_s: float, now_mono_s: float, enable: bool) -> None:
        """Activate (lifecycle): from rest, enabled only if ``enable`` (autostart)."""
        self.active = True
        self._activated_mono_s = now_mono_s
        self.run_state = RunState.DISABLED
        self.fault_reason = ''
        self._reset_motion()
        self._disarm_sticks()
        self.torque_loop.reset()
        if self._heartbeat_withheld:
            self._heartbeat_withheld = False
            self.master.arm_heartbeat(self.config.heartbeat_period_s)
        if enable:
            self._enable(now_mono_s)
            self._take_over_if_deflected(now_s, now_mono_s)

    def deactivate(self) -> None:
        """Deactivate (lifecycle; the node then runs :func:`stop_drives`)."""
        self.active = False
        self.run_state = RunState.DISABLED

    # ------------------------------------------------------------------ commands

    def on_accel_cmd(self, stamp_s: float, accel_m_s2: float, alpha_rad_s2: float,
                     now_s: float, now_mono_s: float) -> bool:
        """Take an acceleration command; return True if admitted."""
        gate = self.gates['accel_cmd']
        previous = gate.last
        admitted = gate.admit(stamp_s, (accel_m_s2, alpha_rad_s2), now_s, now_mono_s)
        if admitted is None:
            return False
        carried = (0.0, 0.0)
        if self.run_state is RunState.ENABLED and self._drives_enabled():
            # What was current acted until now, the new acceleration acts from now.
            self._control_step(now_s, now_mono_s, send_sync=False)
            if previous is not None:  # every enable and recovery rearms the gate: none before
                carried = self._carried(admitted.stamp_s - previous.stamp_s,
                                        now_mono_s - previous.arrival_mono_s,
                                        (accel_m_s2, alpha_rad_s2))
        self.carried_m_s = carried
        period = self.config.accel_cmd_period_s
        self._accel = (accel_m_s2 + carried[0] / period, alpha_rad_s2 + carried[1] / period)
        self._last_command_moves = _moves(self._accel)
        if self.run_state is RunState.ENABLED and self._drives_enabled():
            self._control_step(now_s, now_mono_s, send_sync=False)
        return True

    def on_cmd_vel(self, stamp_s: float, v_m_s: float, omega_rad_s: float, now_s: float,
                   now_mono_s: float) -> bool:
        """Take a velocity command (teleoperation); return True if admitted."""
        if self.gates['cmd_vel'].admit(stamp_s, (v_m_s, omega_rad_s), now_s,
                                       now_mono_s) is None:
            return False
        self._vel = (v_m_s, omega_rad_s)
        self._last_command_moves = _moves(self._vel)
        return True

    def on_joystick(self, stamp_s: float, command: JoystickCommand, now_s: float,
                    now_mono_s: float, source: str = 'joystick',
                    raw: Sequence[float] | None = None) -> bool:
        """
        Take a joystick reading of ``source`` (``'joy'`` or ``'joystick'``); True if admitted.

        Each source has its own gate, so that one source's stamps cannot make the other's
        messages look out of order; ``raw`` (Joy's two axes) is what the gate judges, if
        given.  Any admitted deflection takes over from autonomy (``ENABLED`` -> ``MANUAL``);
        the wheels follow a source only once it was seen neutral since the last activation or
        recovery (module docstring).
        """
        gate = self.gates[source]
        values = (command.v_m_s, command.omega_rad_s) if raw is None else raw
        if gate.admit(stamp_s, values, now_s, now_mono_s) is None:
            if gate.last_drop is DropReason.UNSTAMPED and source not in self._told_unstamped:
                self._told_unstamped.add(source)
                logger.warning('joystick %s: messages without a stamp (header.stamp 0) are '
                               'dropped (counted as %s.unstamped); the driver must stamp them '
                               "(ros2 topic pub: '{header: auto, ...}')", source, source)
            if (command.deflected and gate.last_drop in TIMING_DROPS
                    and self.run_state is RunState.ENABLED):
                # a deflection whose stamp is wrong (its driver's clock stepped, a backlog)
                # still says the occupant wants the chair: autonomy stops; it does not drive
                self.run_state = RunState.MANUAL
                self.counters['joystick_takeovers'] += 1
                logger.warning('joystick deflected (a message dropped as %s): autonomy '
                               'cancelled; the stick drives once its messages are fresh and '
                               'it was seen neutral', gate.last_drop.value)
            return False
        self._sticks[source] = command
        if not command.deflected:
            if not self._stick_armed[source]:
                self._stick_armed[source] = True
                logger.info('joystick %s seen neutral: it may drive the chair in manual', source)
            return True
        if not self._stick_armed[source]:
            self.counters['joystick_not_centred'] += 1
        if self.run_state is RunState.ENABLED:
            self.run_state = RunState.MANUAL
            self.counters['joystick_takeovers'] += 1
            logger.warning('joystick deflected: autonomy cancelled, the wheels follow the '
                           'joystick; ~/enable with the stick neutral gives them back')
        return True

    def on_joy_axes(self, stamp_s: float, axes: Sequence[float], now_s: float,
                    now_mono_s: float, buttons: Sequence[int] = ()) -> bool:
        """
        Take ``sensor_msgs/Joy`` axes and buttons (mapped by ``joystick.*``); True if admitted.

        With ``joystick.deadman_button`` set, the stick is neutral unless that button is held.
        """
        deadman = self.joystick_mapping.config.deadman_button
        if deadman >= len(buttons) and deadman >= 0:
            self.counters['joystick_buttons_missing'] += 1
        command = self.joystick_mapping.from_axes(axes, buttons)
        if command is None:
            self.counters['joystick_axes_missing'] += 1
            return False
        cfg = self.joystick_mapping.config
        raw = (float(axes[cfg.axis_linear]), float(axes[cfg.axis_angular]))
        return self.on_joystick(stamp_s, command, now_s, now_mono_s, source='joy', raw=raw)

    def on_joystick_twist(self, stamp_s: float, v_m_s: float, omega_rad_s: float,
                          now_s: float, now_mono_s: float) -> bool:
        """
        Take a joystick velocity (``TwistStamped`` on ``joystick``); True if admitted.

        The gate judges the velocity as sent, not as clipped: 1e6 m/s from a broken driver is
        absurd and dropped, not a full-speed deflection (search case ``seed2_141``).
        """
        return self.on_joystick(stamp_s, self.joystick_mapping.from_twist(v_m_s, omega_rad_s),
                                now_s, now_mono_s, raw=(v_m_s, omega_rad_s))

    def joystick_deflected(self, now_s: float, now_mono_s: float) -> bool:
        """Return True while the latest message of some joystick source is fresh and deflected."""
        return any(self._sticks[s].deflected and self._fresh(s, now_s, now_mono_s)
                   for s in JOYSTICK_SOURCES)

    def _deflected_command(self, now_s: float, now_mono_s: float) -> JoystickCommand | None:
        """Return the fresh deflected command that arrived last, or ``None``."""
        best: tuple[float, JoystickCommand] | None = None
        for source in JOYSTICK_SOURCES:
            gate, command = self.gates[source], self._sticks[source]
            if command.deflected and gate.last is not None and self._fresh(
                    source, now_s, now_mono_s):
                if best is None or gate.last.arrival_mono_s > best[0]:
                    best = (gate.last.arrival_mono_s, command)
        return None if best is None else best[1]

    def _manual_target(self, now_s: float, now_mono_s: float) -> tuple[float, float] | None:
        """
        Return the velocity the joystick asks for in ``MANUAL`` (``None``: every source stale).

        The fresh deflected source that spoke last drives, if it was seen neutral since the last
        activation or recovery (else the chair holds at rest: a stick held through a fault);
        no deflection: rest.  A source that goes stale must be seen neutral again.
        """
        fresh = [s for s in JOYSTICK_SOURCES if self._fresh(s, now_s, now_mono_s)]
        if not fresh:
            return None
        best: tuple[float, JoystickCommand] | None = None
        for source in fresh:
            gate, command = self.gates[source], self._sticks[source]
            if command.deflected and self._stick_armed[source] and gate.last is not None:
                if best is None or gate.last.arrival_mono_s > best[0]:
                    best = (gate.last.arrival_mono_s, command)
        return (0.0, 0.0) if best is None else (best[1].v_m_s, best[1].omega_rad_s)

    def centred_sticks(self) -> list[str]:
        """Return the joystick sources seen neutral since the last activation or recovery."""
        return [source for source in JOYSTICK_SOURCES if self._stick_armed[source]]

    def _take_over_if_deflected(self, now_s: float, now_mono_s: float) -> None:
        """Leaving activation or recovery with a stick deflected: ``MANUAL`` (it holds) at once."""
        if self._deflected_command(now_s, now_mono_s) is not None:
            self.run_state = RunState.MANUAL
            self.counters['joystick_takeovers'] += 1
            logger.warning('the joystick is deflected: manual; it drives once centred')

    def _disarm_sticks(self, now_s: float | None = None, now_mono_s: float = 0.0) -> None:
        """Disarm every joystick source (with the times: only the stale ones)."""
        for source in JOYSTICK_SOURCES:
            if now_s is None or not self._fresh(source, now_s, now_mono_s):
                self._stick_armed[source] = False

    def _fresh(self, name: str, now_s: float, now_mono_s: float) -> bool:
        return self.gates[name].fresh(self.config.cmd_timeout_s, now_s, now_mono_s)

    # ------------------------------------------------------------------ services

    def request_enable(self, now_mono_s: float, now_s: float | None = None
                       ) -> tuple[bool, str]:
        """
        ``~/enable``: leave DISABLED, HALTED, STOPPED or MANUAL (refused in FAULT).

        Refused while the joystick is fresh and deflected (``now_s``, the node time [s], judges
        its freshness; without it, the time of the last step).
        """
        if not self.active:
            return False, 'not active (lifecycle)'
        if self.run_state in (RunState.FAULT, RunState.RECOVERING):
            return False, f'in fault ({self.fault_reason}); call ~/recover'
        if now_s is None:
            now_s = self._last_step_s
        refused = self._refused_while_deflected('~/enable', now_s, now_mono_s)
        if refused:
            return False, refused
        if self.run_state is RunState.ENABLED:
            return True, 'already enabled'
        self._reset_motion(from_measured=True)
        self._enable(now_mono_s)
        return True, 'enable requested'

    def request_disable(self) -> tuple[bool, str]:
        """``~/disable``: ramp to zero, then Switch On Disabled."""
        return self._stop_request(RunState.DISABLED)

    def request_halt(self) -> tuple[bool, str]:
        """``~/halt``: ramp to zero, then Quick Stop Active."""
        return self._stop_request(RunState.HALTED)

    def _stop_request(self, run_state: RunState) -> tuple[bool, str]:
        if not self.active:
            return False, 'not active (lifecycle)'
        if self.run_state in (RunState.FAULT, RunState.RECOVERING):
            return True, 'in fault: the drives are stopped'
        self._begin_stop(run_state, f'~/{run_state.value}')
        return True, f'{run_state.value}: ramping to zero, then quick stop'

    def _refused_while_deflected(self, service: str, now_s: float, now_mono_s: float) -> str:
        """Return why ``service`` is refused while a joystick is deflected, or ``''``."""
        command = self._deflected_command(now_s, now_mono_s)
        if command is None:
            return ''
        return ('refused: the joystick is deflected (v '
                f'{command.v_m_s:.2f} m/s, omega {command.omega_rad_s:.2f} rad/s); release '
                f'it to neutral, then call {service}')

    def request_recover(self, now_mono_s: float, now_s: float | None = None
                        ) -> tuple[bool, str]:
        """
        ``~/recover``: fault reset and enable, retried by policy (only from FAULT).

        Refused while a joystick is fresh and deflected, like ``~/enable``; a source must be
        seen neutral again after the recovery before it drives.
        """
        if not self.active:
            return False, 'not active (lifecycle)'
        if self.run_state is not RunState.FAULT:
            return True, f'nothing to recover ({self.run_state.value})'
        refused = self._refused_while_deflected(
            '~/recover', self._last_step_s if now_s is None else now_s, now_mono_s)
        if refused:
            return False, refused
        timeout_s = self.config.drive_heartbeat_timeout_s
        causes = [f'{d.config.name} drive heartbeat lost' for d in self.drives
                  if d.heartbeat_age_s(now_mono_s) > timeout_s]
        if self.master.bus_off:
            causes.append('CAN bus-off')
        if not self.master.heartbeat_running and not self._heartbeat_withheld:
            causes.append('the bridge heartbeat stopped after a send error; reconfigure')
        if causes:
            return False, 'cannot recover: ' + '; '.join(causes)
        if self._heartbeat_withheld:  # the TPDOs are back (else the fault would latch again)
            self._heartbeat_withheld = False
            self.master.arm_heartbeat(self.config.heartbeat_period_s)
        self.run_state = RunState.RECOVERING
        self._recover_attempt = 0
        self._reset_motion()
        self._disarm_sticks()
        self.torque_loop.reset()
        self._start_recovery_attempt(now_mono_s)
        return True, (f'recovery started (up to {self.config.recover_max_attempts} attempts); '
                      'see /diagnostics')

    def request(self, name: str, now_mono_s: float, now_s: float | None = None
                ) -> tuple[bool, str]:
        """Run the service ``name`` (``enable``, ``disable``, ``halt``, ``recover``)."""
        if name == 'enable':
            return self.request_enable(now_mono_s, now_s)
        if name == 'recover':
            return self.request_recover(now_mono_s, now_s)
        return {'disable': self.request_disable, 'halt': self.request_halt}[name]()

    # ------------------------------------------------------------------ faults

    def latch_fault(self, reason: str) -> None:
        """Quick-stop both drives and stay in FAULT until ``~/recover`` (first reason kept)."""
        self._request_drives(State.QUICK_STOP_ACTIVE)
        if self.run_state is RunState.FAULT:
            return
        logger.error('FAULT, stopping both drives: %s', reason)
        self.fault_reason = reason
        self._fault_origin = reason
        self.run_state = RunState.FAULT
        self._enable_deadline_mono_s = None
        self._reset_motion()

    def _blind_stop(self) -> None:
        """
        Withhold the bridge heartbeat: the TPDOs are gone, so nothing shows the stop acting.

        Without feedback the bridge cannot know that its quick-stop controlwords reach the
        drives (issue 15's search: with only the SYNC frames lost the drives apply no RPDO and
        keep their last target while the heartbeat goes on).  Without the heartbeat their
        consumers stop them by themselves (``drives.master_heartbeat_timeout_ms``, 0x6007).
        ``~/recover`` arms it again.
        """
        if self.master.heartbeat_running:
            self.master.stop_heartbeat()
            self._heartbeat_withheld = True
            self.counters['heartbeat_withheld'] += 1
            logger.error('no feedback from the drives: the bridge heartbeat is withheld, so '
                         'they stop by themselves')

    def callback_failed(self, where: str, err: BaseException) -> None:
        """Handle an exception at a callback boundary: latch FAULT and send zero targets."""
        self.counters['callback_exceptions'] += 1
        self.latch_fault(f'exception in {where}: {type(err).__name__}: {err}')
        try:
            for drive in self.drives:
                drive.send_setpoint(0)
        except CanLayerError:
            pass

    def on_emcy(self, node_id: int, code: int, words: str, is_reset: bool) -> None:
        """Handle an EMCY frame: every one but an error reset latches FAULT."""
        if is_reset:
            return
        reason = f'EMCY from the {self._name(node_id)} drive: 0x{code:04X} {words}'
        if self.run_state is RunState.FAULT and f'0x{code:04X}' not in self.fault_reason \
                and self.fault_reason.count('; then ') < MAX_LATER_EMCYS:
            # the state machine's word (a TPDO) came before the drive's EMCY: name the cause
            self.fault_reason += f'; then {reason}'
            self._fault_origin += f'; then {reason}'
        self.latch_fault(reason)

    def on_heartbeat_event(self, event: HeartbeatEvent) -> None:
        """Handle a boot-up, or an NMT state change of a drive, while active."""
        if not self.active:
            return
        since_s = event.received_monotonic_s - self._activated_mono_s
        if since_s <= 0.0:
            return  # from configure
        name = self._name(event.node_id)
        if event.kind is HeartbeatEventKind.BOOTUP:
            self.latch_fault(f'the {name} drive rebooted')
        elif event.nmt_state != NMT_OPERATIONAL and since_s > (
                NMT_GRACE_PERIODS * self.config.left.heartbeat_period_ms / 1000.0):
            self.latch_fault(f'the {name} drive left NMT operational '
                             f'({nmt_state_name(event.nmt_state)})')

    def _name(self, node_id: int) -> str:
        for drive in self.drives:
            if drive.config.node_id == node_id:
                return drive.config.name
        return f'node {node_id}'

    def _in_fault_reason(self, drive: DrivePort) -> str:
        emcy = getattr(drive, 'last_emcy', None)
        last = f'0x{emcy.code:04X} {emcy.words}' if emcy else 'none'
        where = 'Fault' if drive.state is State.FAULT else 'Fault Reaction Active'
        return f'{drive.config.name} drive in {where} (last EMCY: {last})'

    def _check_health(self, now_mono_s: float) -> None:
        timeout_s = self.config.drive_heartbeat_timeout_s
        for drive in self.drives:
            age = drive.heartbeat_age_s(now_mono_s)
            if age > timeout_s:
                self.latch_fault(f'{drive.config.name} drive heartbeat lost '
                                 f'({age:.3f} s > {timeout_s:g} s)')
            feedback = drive.feedback
            since = max(self._activated_mono_s,
                        feedback.received_monotonic_s if feedback else 0.0)
            if now_mono_s - since > timeout_s:
                self.latch_fault(f'no TPDO from the {drive.config.name} drive for '
                                 f'{now_mono_s - since:.3f} s (> {timeout_s:g} s)')
                self._blind_stop()
            if (drive.state in (State.FAULT, State.FAULT_REACTION_ACTIVE)
                    and self.run_state is not RunState.RECOVERING):
                self.latch_fault(self._in_fault_reason(drive))
        if self.master.bus_off:
            self.latch_fault('CAN bus-off')
        load = self._received_load(now_mono_s)
        if load > MAX_RECEIVED_BUS_LOAD:
            self.latch_fault(f'CAN bus flooded: {100.0 * load:.0f} % of the bit rate received '
                             f'over {BUS_LOAD_WINDOW_S:g} s (a babbling node?)')
        enabled = self._drives_enabled()
        # The bridge wants the drives in Operation Enabled from an enable until it asks for
        # another state: while following commands, and through a ramped stop (~/halt,
        # ~/disable, the watchdog) until the ramp reaches rest.
        wanted = self._drives_wanted_enabled and self.run_state is not RunState.RECOVERING
        if wanted and self._were_enabled and not enabled:
            left = [f'{d.config.name}: {d.state.value}' for d in self.drives
                    if d.state is not State.OPERATION_ENABLED]
            self.latch_fault('a drive left Operation Enabled without being asked '
                             f'({", ".join(left)}): its quick-stop input, STO or supply?')
        self._were_enabled = enabled and wanted

    def _received_load(self, now_mono_s: float) -> float:
        """Return the received bus load over the last :data:`BUS_LOAD_WINDOW_S` [fraction]."""
        frames = self.master.frames_received
        window = self._received
        window.append((now_mono_s, frames))
        while len(window) > 1 and now_mono_s - window[1][0] >= BUS_LOAD_WINDOW_S:
            window.popleft()
        then_s, then_frames = window[0]
        span_s = now_mono_s - then_s
        if span_s < 0.8 * BUS_LOAD_WINDOW_S:
            return 0.0
        return (frames - then_frames) * BITS_PER_FRAME / (span_s * self.config.bitrate)

    # ------------------------------------------------------------------ the control step

    def step(self, now_s: float, now_mono_s: float) -> None:
        """One SYNC period: health, run state, RPDOs, SYNC and the bridge heartbeat."""
        self._check_health(now_mono_s)
        self._disarm_sticks(now_s, now_mono_s)  # a source gone silent must be seen neutral again
        self._control_step(now_s, now_mono_s, send_sync=True)

    def _drives_enabled(self) -> bool:
        return all(d.state is State.OPERATION_ENABLED for d in self.drives)

    def _control_step(self, now_s: float, now_mono_s: float, send_sync: bool) -> None:
        period = self.config.sync_period_s
        last = self._last_step_mono_s
        dt = 0.0 if last is None else min(max(0.0, now_mono_s - last), MAX_STEP_PERIODS * period)
        self._last_step_mono_s = now_mono_s
        self._last_step_s = now_s
        self.rebased = (False, False)
        was_full_braking, self._full_braking_axes = self._full_braking_axes, (False, False)
        enabled = self._drives_enabled()
        moving = False
        state = self.run_state
        if state is RunState.RECOVERING:
            self._step_recovery(now_s, now_mono_s, self._recovered())
        elif state is RunState.ENABLED:
            if enabled:
                self._enable_deadline_mono_s = None
                self._step_commands(dt, now_s, now_mono_s, was_full_braking)
                moving = True
            else:
                self._check_enable_deadline(now_mono_s)
        elif state is RunState.MANUAL and enabled:
            self._step_joystick(dt, now_s, now_mono_s)
            moving = True
        elif state in (RunState.HALTED, RunState.DISABLED, RunState.STOPPED) and enabled:
            self._step_ramp(dt, now_mono_s)
            moving = True
        if not moving:
            self.limiter.reset()
            self.setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        try:
            if not send_sync and not self._rpdo_sent_between_syncs and \
                    not self._sync_loop_alive(now_mono_s):
                self._rpdo_sent_between_syncs = True  # the SYNC loop stands: the drives stop
                self.counters['rpdos_withheld_sync_late'] += 1
            if send_sync or not self._rpdo_sent_between_syncs:
                for drive, target in zip(self.drives, self.drive_targets()):
                    drive.send_setpoint(target)
                    self.counters['rpdos_sent'] += 1
                self._rpdo_sent_between_syncs = not send_sync
            if send_sync:
                self.master.send_sync()
                self._sync_index += 1
                self._syncs.append((self._sync_index, now_mono_s, now_s))
                self.master.tick_heartbeat(now_mono_s)
        except CanLayerError as err:
            self.counters['send_errors'] += 1
            self.master.stop_heartbeat()  # the drives stop by themselves if frames still flow
            self.latch_fault(f'CAN send error: {err}')

    def _sync_loop_alive(self, now_mono_s: float) -> bool:
        """Return True while the last SYNC is at most :data:`SYNC_ALIVE_PERIODS` old."""
        return bool(self._syncs) and (now_mono_s - self._syncs[-1][1]
                                      <= SYNC_ALIVE_PERIODS * self.config.sync_period_s)

    def _step_joystick(self, dt: float, now_s: float, now_mono_s: float) -> None:
        """MANUAL: the limiter towards the joystick's target, or (all stale) STOPPED at once."""
        target = self._manual_target(now_s, now_mono_s)
        if target is None:
            self._begin_stop(RunState.STOPPED, 'no fresh joystick message for cmd_timeout_s')
            self._step_ramp(dt, now_mono_s)
            return
        self.setpoint = self.limiter.step_towards(dt, *target)

    def _step_commands(self, dt: float, now_s: float, now_mono_s: float,
                       was_full_braking: tuple[bool, bool] = (False, False)) -> None:
        """
        Limiter step from the fresh command, or (stale while moving) STOPPED at once.

        ``was_full_braking``: the axes whose previous step's command was full braking (a stop
        under way, not re-based again).
        """
        self.braking_cut = (False, False)
        if self._fresh('accel_cmd', now_s, now_mono_s):
            gate = self.gates['accel_cmd']
            acting = (gate.last is not None and now_mono_s - gate.last.arrival_mono_s
                      <= self.config.accel_cmd_period_s)
            accel = self._accel if acting else self._after_command()
            if self.config.mode is Mode.PROFILE_TORQUE:
                accel = self._braking_stays_at_zero(accel)
            # a command towards rest (the controller's stops, and a tracking deceleration) drops
            # an acceleration away from rest at once: the jerk limit never unwinds it as more
            # speed (issue 18's search: -v/tau under the deceleration limit after ~/enable
            # false sped the chair up 0.05 m/s); from zero the braking builds up at the jerk
            # limit, and an acceleration away from rest at the jerk limit too (tracking)
            self.braking_cut = (self._towards_rest(self.limiter.linear, accel[0]),
                                self._towards_rest(self.limiter.angular, accel[1]))
            full = (self._full_braking(self.limiter.linear, accel[0]),
                    self._full_braking(self.limiter.angular, accel[1]))
            self._full_braking_axes = full
            self._rebase_stop((full[0] and not was_full_braking[0],
                               full[1] and not was_full_braking[1]))
            self.setpoint = self.limiter.step(dt, *accel, release=self.braking_cut)
        elif self.config.cmd_vel_enabled and self._fresh('cmd_vel', now_s, now_mono_s):
            self.setpoint = self.limiter.step_towards(dt, *self._vel)
        elif self._moving_or_commanded():
            if self._awaiting_first_command(now_mono_s):  # an enable while rolling
                self.setpoint = self.limiter.step_towards(dt, 0.0, 0.0, stop=True)
            else:
                self._begin_stop(RunState.STOPPED, 'no fresh command for cmd_timeout_s')
                self._step_ramp(dt, now_mono_s)
        else:  # at rest with no motion commanded (Nav2 between goals): hold, stay enabled
            self.limiter.reset()
            self.setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _braking_stays_at_zero(self, accel: tuple[float, float]) -> tuple[float, float]:
        """
        Torque mode: return ``accel`` with the axes whose setpoint braked to zero held there.

        A setpoint that the limiter stopped at zero stays there while the command pushes it on
        against a chair that still moves the other way: the command brakes a chair that lags
        its setpoint (the speed loop at its torque limit), it does not ask to reverse.  The
        controller brakes on the chair's velocity, so without this it took the setpoint on
        through zero (issue 18's search: to -0.084 m/s, the chair to -0.064 m/s, after a stop
        on its tracking error).  At a zero setpoint the speed loop brakes the chair to rest
        (:mod:`~wheelchair_control.can.torque_loop`, stopping at zero); the setpoint moves again
        once the chair has stopped, or at a command the other way.
        """
        speeds = wheel_speeds(self.config.geometry, [d.feedback for d in self.drives])
        if speeds is None:
            return accel
        measured = self.config.geometry.wheels_to_body(speeds.left_rad_s, speeds.right_rad_s)
        held = list(accel)
        for i, axis in enumerate((self.limiter.linear, self.limiter.angular)):
            if (axis.state.velocity == 0.0 and measured[i] * accel[i] < 0.0
                    and abs(measured[i]) > REST_SETPOINT[i]):
                held[i] = 0.0
        return held[0], held[1]

    def _carried(self, stamp_gap_s: float, elapsed_s: float,
                 accel: tuple[float, float]) -> tuple[float, float]:
        """
        Return the velocity change (m/s, rad/s) the current command still owes as ``accel`` comes.

        The current command (its rate: its acceleration plus what it carried) was meant to act
        until the new command's stamp, ``stamp_gap_s`` after its own, and acted for
        ``elapsed_s`` between their arrivals, each at most ``accel_cmd_period_s``; the
        difference, times its rate, is carried into the new command's period (less when the
        current one acted longer than its stamps say).  So every command changes the velocity by
        its acceleration times the time to the next command's stamp, as the controller's
        predictions assume, however the arrivals are spaced.  Without it a command that came
        early (after a late one, executor jitter) cut its predecessor short: the paper's start
        step, 4.4 m/s^2 for 0.1 s, cut to 52 ms left the chair 0.2 m/s slow, and ITC's feedback
        took a second and 13 cm to catch up (``test_sim_can``: MSE_x 2.7x the closed loop's).
        Per axis the carry is at most one period at the acceleration limit, and an axis whose new
        command is towards rest keeps only a carry towards rest: it never weakens a deceleration
        or a stop.
        """
        period = self.config.accel_cmd_period_s
        left_s = min(max(stamp_gap_s, 0.0), period) - min(max(elapsed_s, 0.0), period)
        if abs(left_s) < CARRY_RESOLUTION_S:
            return 0.0, 0.0
        carried = []
        for axis, rate, new in zip((self.limiter.linear, self.limiter.angular), self._accel,
                                   accel):
            bound = max(axis.limits.max_acceleration, axis.limits.max_deceleration) * period
            owed = min(max(rate * left_s, -bound), bound)
            if self._towards_rest(axis, new) and not self._towards_rest(axis, owed):
                owed = 0.0
            carried.append(owed)
        return carried[0], carried[1]

    def _after_command(self) -> tuple[float, float]:
        """
        Return the acceleration once the command's period ran out, before the next command.

        Each axis holds its speed, unless its setpoint is braking: then it goes on braking at
        the limiter's present deceleration (to rest, never past it: the limiter stops at zero).
        An accelerating command is not stretched (a late command must not speed the chair up),
        and a braking one is not cut short: the controller's stop ends on a prediction of the
        speed that runs ahead of the jerk-limited setpoint, and its last command must not leave
        the chair rolling at the speed it had (issue 16's deployment campaign,
        ``can_bridge_odom_lost``).
        """
        linear, angular = (axis.state.acceleration
                           if self._towards_rest(axis, axis.state.acceleration) else 0.0
                           for axis in (self.limiter.linear, self.limiter.angular))
        return linear, angular

    @staticmethod
    def _towards_rest(axis: AxisLimiter, accel: float) -> bool:
        """Return True for an acceleration towards rest (against the axis' velocity)."""
        return axis.state.velocity * accel < 0.0

    @staticmethod
    def _full_braking(axis: AxisLimiter, accel: float) -> bool:
        """Return True for an acceleration towards rest at (or past) the deceleration limit."""
        return (BridgeCore._towards_rest(axis, accel)
                and abs(accel) >= axis.limits.max_deceleration * (1.0 - 1e-9))

    def _rebase_stop(self, axes: tuple[bool, bool]) -> None:
        """
        Start a stop of ``axes`` (linear, angular) from the wheels' measured speed, if nearer rest.

        The drives lag their setpoint, and a controller with a drive-lag model and a lead puts
        the setpoint ahead of the chair on purpose; a stop that ramps from there keeps the chair
        accelerating until the falling setpoint meets it (issue 18's search: ``~/enable false``
        at 0.338 m/s, the chair rose to 0.389 m/s).  So a stop (the bridge's own ramps, and a
        command at the deceleration limit: the controller's) moves the setpoint down to the
        measured speed first, when both drives report one and it lies between rest and the
        setpoint; the wheels' speed does not jump (they are there), their acceleration away
        from rest ends at once, as the stop's does.  :attr:`rebased` says which axes moved.
        """
        if not any(axes) or any(drive.feedback is None for drive in self.drives):
            return
        v_m_s, omega_rad_s = self.measured_body_velocity()
        self.rebased = (axes[0] and self.limiter.linear.rebase_towards_rest(v_m_s),
                        axes[1] and self.limiter.angular.rebase_towards_rest(omega_rad_s))

    def _awaiting_first_command(self, now_mono_s: float) -> bool:
        """Return True within ``cmd_timeout_s`` of an enable before its first command."""
        return (self.gates['accel_cmd'].last is None and self.gates['cmd_vel'].last is None
                and now_mono_s - self._enabled_mono_s <= self.config.cmd_timeout_s)

    def _moving_or_commanded(self) -> bool:
        """Return True while the setpoint or a wheel moves, or the last command asks for motion."""
        if self._last_command_moves or (
                abs(self.limiter.linear.state.velocity) > REST_SETPOINT[0]
                or abs(self.limiter.angular.state.velocity) > REST_SETPOINT[1]):
            return True
        geometry = self.config.geometry
        for side, radius, drive in zip(('left', 'right'), (geometry.left_wheel_radius_m,
                                                           geometry.right_wheel_radius_m),
                                       self.drives):
            feedback = drive.feedback
            if feedback is not None and radius * abs(geometry.drive_to_wheel_velocity(
                    side, feedback.velocity_inc_s)) > MOVING_WHEEL_MPS:
                return True
        return False

    def _begin_stop(self, state: RunState, why: str) -> None:
        """
        Enter a stop (``STOPPED``, ``HALTED``, ``DISABLED``): it latches at once.

        The ramp to zero runs inside the stopped state (:meth:`_step_ramp`); only an explicit
        request leaves it.  ``bridge_state`` says so from this SYNC period on, so the
        controller stops tracking at once.
        """
        if state is RunState.STOPPED:
            self.counters['watchdog_stops'] += 1
            logger.warning('%s: stopped; the wheels ramp to zero, then quick stop; ~/enable to '
                           'move again', why)
        self.run_state = state
        self._enable_deadline_mono_s = None
        self._ramp_bound_s = None
        self._ramp_timed_out = False

    def _step_ramp(self, dt: float, now_mono_s: float) -> None:
        """
        One step of a ramped stop: to zero at the deceleration limits, within a time bound.

        The bound is set at the ramp's first step from the state and limits then
        (:meth:`BodyLimiter.stop_time_bound_s`, plus :data:`RAMP_BOUND_SLACK_PERIODS`): a limit
        lowered during the ramp cannot stretch it.  It is judged on the ramp's own time (the
        limiter's steps): a stalled SYNC loop slows the ramp down with it, and the drives' own
        supervision (heartbeat, RPDO deadline) covers a stall.  Past the bound the drives
        quick-stop on their own ramp (0x6085).  At rest: Quick Stop Active (``DISABLED``:
        Switch On Disabled).
        """
        if self._ramp_bound_s is None:
            self._rebase_stop((True, True))
            self._ramp_elapsed_s = 0.0
            self._ramp_bound_s = (self.limiter.stop_time_bound_s()
                                  + RAMP_BOUND_SLACK_PERIODS * self.config.sync_period_s)
        self._ramp_elapsed_s += dt
        if not self.limiter.at_rest and self._ramp_elapsed_s > self._ramp_bound_s:
            if not self._ramp_timed_out:
                self._ramp_timed_out = True
                self.counters['ramp_timeouts'] += 1
                logger.error('the ramp to zero took longer than its bound: quick stop')
            self.limiter.reset()
            self.setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            self._request_drives(State.QUICK_STOP_ACTIVE)
            return
        self.setpoint = self.limiter.step_towards(dt, 0.0, 0.0, stop=True)
        if self.limiter.at_rest:
            self._request_drives(State.SWITCH_ON_DISABLED if self.run_state is RunState.DISABLED
                                 and not self._ramp_timed_out else State.QUICK_STOP_ACTIVE)

    def _request_drives(self, state: State) -> None:
        """Ask both drives for ``state``; remember whether the bridge wants them enabled."""
        self._drives_wanted_enabled = state is State.OPERATION_ENABLED
        for drive in self.drives:
            drive.request_state(state)

    def drive_targets(self) -> tuple[int, int]:
        """
        Return the RPDO targets: inc/s, or in torque mode per mille from the speed loop.

        Torque mode (:mod:`~wheelchair_control.can.torque_loop`): a PI loop on the measured
        wheel speeds towards the setpoint, the acceleration as feed-forward; it holds the chair
        at a zero setpoint, brakes a wheel over its speed limit and latches FAULT beyond it.
        """
        geometry = self.config.geometry
        sp = self.setpoint
        if self.config.mode is not Mode.PROFILE_TORQUE:
            return (geometry.wheel_to_drive_velocity('left', sp.left_rad_s),
                    geometry.wheel_to_drive_velocity('right', sp.right_rad_s))
        out = self.torque_loop.step(self._last_step_mono_s, sp, wheel_speeds(
            geometry, [d.feedback for d in self.drives]), self._drives_enabled())
        if out.fault:
            self.latch_fault(out.fault)
        return out.left_permille, out.right_permille

    def _enable(self, now_mono_s: float) -> None:
        self._enable_deadline_mono_s = now_mono_s + self.config.enable_timeout_s
        self._enabled_mono_s = now_mono_s
        self._last_command_moves = False
        self._ramp_bound_s = None
        self._ramp_timed_out = False
        self._were_enabled = False
        for name, gate in self.gates.items():
            if name not in JOYSTICK_SOURCES:  # a joystick held through the enable stays seen
                gate.rearm()
        if self.run_state is not RunState.RECOVERING:
            self.run_state = RunState.ENABLED
        if not self._drives_enabled():  # enabled ones keep holding (torque mode) meanwhile
            self.torque_loop.reset()
        self._request_drives(State.OPERATION_ENABLED)

    def _check_enable_deadline(self, now_mono_s: float) -> None:
        deadline = self._enable_deadline_mono_s
        if deadline is not None and now_mono_s > deadline:
            states = ', '.join(f'{d.config.name}: {d.state.value}' for d in self.drives)
            self.latch_fault(f'drives did not reach operation enabled ({states})')

    def _recovered(self) -> bool:
        """Count the periods every drive reports OE on feedback newer than the attempt."""
        since = self._attempt_started_mono_s + self.config.sync_period_s
        fresh_and_enabled = True
        for drive in self.drives:
            feedback = drive.feedback
            if (feedback is None or feedback.state is not State.OPERATION_ENABLED
                    or feedback.received_monotonic_s < since):
                fresh_and_enabled = False
        self._recovery_confirmations = self._recovery_confirmations + 1 \
            if fresh_and_enabled else 0
        return self._recovery_confirmations >= RECOVERY_CONFIRM_PERIODS

    def _step_recovery(self, now_s: float, now_mono_s: float, enabled: bool) -> None:
        if enabled:
            logger.info('recovered after %d attempt(s)', self._recover_attempt)
            self.run_state = RunState.ENABLED
            self._take_over_if_deflected(now_s, now_mono_s)
            self.fault_reason = ''
            self._reset_motion()
            self._disarm_sticks()
            self._last_command_moves = False
            self._enabled_mono_s = now_mono_s
            self._were_enabled = False
            for name, gate in self.gates.items():
                if name not in JOYSTICK_SOURCES:
                    gate.rearm()
            self._enable_deadline_mono_s = None
            return
        deadline = self._enable_deadline_mono_s
        if deadline is not None and now_mono_s <= deadline:
            return
        if self._recover_attempt >= self.config.recover_max_attempts:
            states = ', '.join(f'{d.config.name}: {d.state.value}' for d in self.drives)
            self.run_state = RunState.FAULT
            self.fault_reason = (f'recovery failed after {self._recover_attempt} attempts '
                                 f'({states}); fault: {self._fault_origin}')
            logger.error('%s', self.fault_reason)
            self._request_drives(State.QUICK_STOP_ACTIVE)
            return
        self._start_recovery_attempt(now_mono_s)

    def _start_recovery_attempt(self, now_mono_s: float) -> None:
        self._recover_attempt += 1
        self._attempt_started_mono_s = now_mono_s
        self._recovery_confirmations = 0
        self.counters['recover_attempts'] += 1
        self._enable_deadline_mono_s = now_mono_s + self.config.enable_timeout_s
        for drive in self.drives:
            drive.request_fault_reset()
        self._request_drives(State.OPERATION_ENABLED)

    def _reset_motion(self, from_measured: bool = False) -> None:
        """Restart the limiter: at rest, or at the wheels' measured velocity."""
        self.limiter.reset()
        v, omega = self.measured_body_velocity() if from_measured else (0.0, 0.0)
        self.limiter.linear.reset(v)
        self.limiter.angular.reset(omega)
        self.setpoint = WheelSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._accel = (0.0, 0.0)
        self.carried_m_s = (0.0, 0.0)
        self._vel = (0.0, 0.0)
        self._last_command_moves = False
        self._sticks = {source: NEUTRAL for source in JOYSTICK_SOURCES}
        self._last_step_mono_s = None

    def measured_body_velocity(self) -> tuple[float, float]:
        """Return (v [m/s], omega [rad/s]) from the drives' latest velocities (0 if none)."""
        geometry = self.config.geometry
        rates = []
        for side, drive in zip(('left', 'right'), self.drives):
            feedback = drive.feedback
            rate = (0.0 if feedback is None
                    else geometry.drive_to_wheel_velocity(side, feedback.velocity_inc_s))
            rates.append(rate if self._plausible_wheel_rate(rate) else 0.0)
        return geometry.wheels_to_body(rates[0], rates[1])

    def _plausible_wheel_rate(self, rate_rad_s: float) -> bool:
        """Return True for a wheel speed [rad/s] that the wheels can do."""
        limit = PLAUSIBLE_WHEEL_SPEED_FACTOR * self.config.limits.max_wheel_velocity_rad_s
        return math.isfinite(rate_rad_s) and abs(rate_rad_s) <= limit

    def wheels_at_rest(self) -> bool:
        """Return True when both drives report a stopped wheel outside Operation Enabled."""
        geometry = self.config.geometry
        for drive, side in zip(self.drives, ('left', 'right')):
            feedback = drive.feedback
            if feedback is None or feedback.state is State.OPERATION_ENABLED:
                return False
            speed = geometry.drive_to_wheel_velocity(side, feedback.velocity_inc_s)
            if abs(speed) > STOPPED_WHEEL_RAD_S:
                return False
        return True

    # ------------------------------------------------------------------ feedback

    def on_event(self, event: DriveEvent, now_s: float, now_mono_s: float
                 ) -> OdomSample | None:
        """Take one drive event off the bus; return the odometry a TPDO completes."""
        if isinstance(event, Feedback):
            return self.on_feedback(event, now_s, now_mono_s)
        if isinstance(event, EmcyEvent):
            self.on_emcy(event.node_id, event.code, event.words, event.is_reset)
        elif isinstance(event, HeartbeatEvent):
            self.on_heartbeat_event(event)
        return None

    def on_feedback(self, feedback: Feedback, now_s: float, now_mono_s: float
                    ) -> OdomSample | None:
        """Take one drive's TPDO; return the odometry when it completes its SYNC's pair."""
        if feedback.state is State.FAULT and self.active and self.run_state not in (
                RunState.FAULT, RunState.RECOVERING):
            drive = next(d for d in self.drives if d.config.node_id == feedback.node_id)
            self.latch_fault(self._in_fault_reason(drive))
        index = self._sync_of(feedback.received_monotonic_s)
        if index is None:
            self.counters['feedback_unpaired'] += 1
            return None
        pending = self._pending.setdefault(index, {})
        pending[feedback.node_id] = feedback
        left_id, right_id = self.config.left.node_id, self.config.right.node_id
        if left_id not in pending or right_id not in pending:
            return None
        for older in [k for k in self._pending if k <= index]:
            if older < index:
                self.counters['feedback_unpaired'] += 1
            del self._pending[older]
        sync_mono_s, sync_s = self._sync_times(index)
        if now_mono_s - sync_mono_s > FEEDBACK_MAX_AGE_S:
            self.counters['feedback_stale'] += 1
            return None
        return self._odometry_step(pending[left_id], pending[right_id], sync_mono_s, sync_s)

    def _sync_of(self, received_mono_s: float) -> int | None:
        """Return the index of the last SYNC sent before ``received_mono_s``."""
        for index, mono_s, _ in reversed(self._syncs):
            if mono_s <= received_mono_s:
                return index
        return None

    def _sync_times(self, index: int) -> tuple[float, float]:
        for i, mono_s, ros_s in self._syncs:
            if i == index:
                return mono_s, ros_s
        raise KeyError(index)

    def _odometry_step(self, left: Feedback, right: Feedback, sync_mono_s: float,
                       sync_s: float) -> OdomSample | None:
        geometry = self.config.geometry
        base = self._odom_base
        self._odom_base = {left.node_id: left, right.node_id: right}
        dt = sync_mono_s - self._odom_base_sync_mono_s
        self._odom_base_sync_mono_s = sync_mono_s
        if base is None:
            return None
        d_left = geometry.drive_to_wheel_angle('left', position_delta_inc(
            left.position_inc, base[left.node_id].position_inc))
        d_right = geometry.drive_to_wheel_angle('right', position_delta_inc(
            right.position_inc, base[right.node_id].position_inc))
        rates = (geometry.drive_to_wheel_velocity('left', left.velocity_inc_s),
                 geometry.drive_to_wheel_velocity('right', right.velocity_inc_s))
        reach_rad = (PLAUSIBLE_WHEEL_SPEED_FACTOR * self.config.limits.max_wheel_velocity_rad_s
                     * (max(dt, 0.0) + FEEDBACK_MAX_AGE_S))
        # (two pairs can share a SYNC's time: a TPDO late past the next SYNC is paired with it)
        if max(abs(d_left), abs(d_right)) > reach_rad:
            # farther than the wheels can turn in the time, with the sampling's slack (a
            # position reset, a corrupted TPDO): not a displacement; the next pair starts here
            self.counters['feedback_implausible'] += 1
            return None
        if not all(self._plausible_wheel_rate(r) for r in rates):
            # a velocity actual beyond what the wheels can do is never published as the
            # chair's: the displacement over the period says it instead
            self.counters['feedback_implausible'] += 1
            top = PLAUSIBLE_WHEEL_SPEED_FACTOR * self.config.limits.max_wheel_velocity_rad_s
            rates = ((max(-top, min(top, d_left / dt)), max(-top, min(top, d_right / dt)))
                     if dt > 0.0 else (0.0, 0.0))
        self._wheel_angle_rad[0] += d_left
        self._wheel_angle_rad[1] += d_right
        state = self.odometry.update(d_left, d_right, dt, rates)
        if dt <= 0.0:
            # a TPDO late past the next SYNC made two pairs of one SYNC: the displacement is
            # kept, but one odometry message per SYNC stamp (stamps stay strictly increasing)
            self.counters['feedback_same_sync'] += 1
            return None
        torque = self.config.torque
        efforts = tuple(fb.torque_permille / 1000.0 * torque.motor_rated_torque_nm
                        * geometry.gear_ratio for fb in (left, right))
        return OdomSample(sync_s, state, (self._wheel_angle_rad[0], self._wheel_angle_rad[1]),
                          rates, (efforts[0], efforts[1]))

    def reset_odometry_pairing(self) -> None:
        """Forget the TPDO pairing (after a configure: positions start again)."""
        self._pending.clear()
        self._odom_base = None
        self._wheel_angle_rad = [0.0, 0.0]

    # ------------------------------------------------------------------ health

    def counter_values(self) -> dict[str, int]:
        """Return every counter: the gates' drops and the bridge's own (zeros included)."""
        out: dict[str, int] = {}
        for gate in self.gates.values():
            out.update(gate.counters())
        for name in ('send_errors', 'watchdog_stops', 'ramp_timeouts', 'heartbeat_withheld',
                     'recover_attempts',
                     'callback_exceptions', 'feedback_unpaired', 'feedback_stale',
                     'feedback_implausible', 'feedback_same_sync', 'rpdos_sent',
                     'rpdos_withheld_sync_late',
                     'joystick_takeovers', 'joystick_not_centred', 'joystick_axes_missing',
                     'joystick_buttons_missing'):
            out[name] = self.counters[name]
        return out

    def status(self) -> Status:
        """Return the bridge's health (ERROR in FAULT and after a watchdog stop)."""
        values: dict[str, object] = {
            'run_state': self.run_state.value, 'active': self.active,
            'fault': self.fault_reason or 'none',
            'joystick_centred': ','.join(self.centred_sticks()) or 'none',
            **self.counter_values()}
        if self.run_state is RunState.FAULT:
            return Status('ERROR', self.fault_reason, values)
        if self.run_state is RunState.STOPPED:
            return Status('ERROR', 'stopped by the command watchdog (no fresh command for '
                          f'{self.config.cmd_timeout_s:g} s); ~/enable to move again', values)
        if self.run_state is RunState.RECOVERING:
            return Status('WARN', 'recovering', values)
        if self.run_state is RunState.MANUAL:
            if not any(self._stick_armed.values()):
                return Status('WARN', 'manual: the joystick has not been seen neutral since '
                              'the last start or recovery; centre it to drive', values)
            return Status('OK', "manual: the occupant's joystick drives; ~/enable with the "
                          'stick neutral gives the chair back to autonomy', values)
        return Status('OK', self.run_state.value, values)


__all__ = ['BridgeCore', 'DrivePort', 'MasterPort', 'OdomSample', 'RunState', 'Status']

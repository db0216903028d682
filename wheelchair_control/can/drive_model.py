"""
The simulated CiA 402 velocity drive's behaviour as a plain class: :class:`DriveModel`.

No canopen and no ROS in here, and no clock of its own: every call that depends on time takes
it (``now_s``, the drive's monotonic clock [s]), and what the drive sends comes out as plain
values (the TPDO contents of a SYNC, EMCYs in :attr:`DriveModel.outbox`).  Two shells run it:

- :class:`~wheelchair_control.can.sim_drive.SimDrive`, a canopen ``LocalNode`` on a python-can
  bus (the wall-clock tests, the ``sim-can`` bring-up, the fault campaign): it answers SDO and
  NMT, keeps the object dictionary, transmits the TPDOs and EMCYs, produces the heartbeat with
  canopen's own producer, and calls this class for everything else;
- the deterministic chain simulator (:mod:`wheelchair_control.chain`), which moves frames
  between this class and the bridge on one fake clock.

So both run the same drive.

Object dictionary
-----------------
The model reads the drive's parameters through ``stored(index, subindex) -> int`` (the shell's
object dictionary: SDO writes over EDS defaults); :class:`ObjectValues` is a plain one with the
EDS defaults of the objects the model reads (:data:`EDS_DEFAULTS`).

State machine
-------------
CiA 402 from the controlword (:meth:`DriveModel.apply_controlword`, walked on the rising edge
of bit 7 for a fault reset); faults (:meth:`DriveModel.inject_fault`: Fault Reaction Active,
an EMCY, then Fault at standstill), held disable inputs (:meth:`DriveModel.inject_disable`:
quick-stop input, STO, undervoltage: no EMCY), power cycle (:meth:`DriveModel.power_cycle`,
then :meth:`DriveModel.boot`).

Motion, in drive units (encoder increments [inc] of the motor)
---------------------------------------------------------------
- a velocity reference: the target (mode 9), the target ramped at the profile acceleration and
  deceleration (mode 3), or the integral of the target torque (mode 4); ramped to zero at the
  quick-stop deceleration in Quick Stop Active, Fault Reaction Active and every disabled state
  (a disabled chair drive holds its brake);
- a first-order velocity loop ``dv/dt = (gain * v_ref - v) / time_constant`` (Euler step);
  in profile torque mode (the torque is the command) plus the acceleration a load puts on the
  motor (:attr:`DriveModel.load_acceleration_inc_s2`, a slope);
- the encoder position, the integral of the velocity (or of a velocity imposed by a platform
  model, :attr:`DriveModel.measured_velocity_inc_s`);
- a following-error check (``following_error_window_inc_s``, off by default).

Supervision of the master
-------------------------
The consumer of the master's heartbeat (0x1016, :meth:`DriveModel.configure_consumer`,
:meth:`DriveModel.on_master_heartbeat`) and the deadline of RPDO1 (its event timer 0x1400:5,
CiA 301, from the first RPDO1 after the timer was written; only in NMT Operational).  Each is
checked by :meth:`DriveModel.step`; when it expires the drive reacts as on a lost connection
(0x6007: 1 fault, 2 Switch On Disabled, 3 quick stop; only from Operation Enabled) and sends
EMCY 0x8130 or 0x8250 with the communication bit of the error register.  Leaving NMT
Operational acts the same way (:meth:`DriveModel.abort_connection`).

PDOs and heartbeat
------------------
:meth:`DriveModel.on_rpdo` keeps the RPDO1 values until the next SYNC (synchronous PDOs);
:meth:`DriveModel.on_sync` applies them and returns the values the TPDOs sample (statusword,
position carried to the instant of the SYNC, velocity, mode display, torque), or ``None`` out
of NMT Operational.  :class:`HeartbeatProducer` times the drive's own heartbeat (0x1017) for a
shell that has no producer of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math
from typing import Callable, Mapping

from wheelchair_control.can import od as objects
from wheelchair_control.can.cia402 import (Command, decode_controlword, encode_statusword,
                                           Mode, State)

#: Controlword bits that a held input forces low (CiA 402: bit 1 enable voltage, bit 2 quick
#: stop, active low).
CW_ENABLE_VOLTAGE, CW_QUICK_STOP = 0x0002, 0x0004
#: Controlword bit 7 (fault reset, on its rising edge) and bit 8 (halt).
CW_FAULT_RESET, CW_HALT = 0x0080, 0x0100
#: Velocity under which a wheel at rest is exactly at rest [inc/s] (a first-order decay
#: would otherwise run into subnormal floats, which are slow).
VELOCITY_FLOOR_INC_S = 1e-9
#: EMCY code of a lost heartbeat (CiA 301).
EMCY_HEARTBEAT_LOST = 0x8130
#: EMCY code of an RPDO deadline missed (CiA 301: RPDO timeout).
EMCY_RPDO_TIMEOUT = 0x8250
#: EMCY code of an error reset (CiA 301: "error reset or no error").
EMCY_ERROR_RESET = 0x0000
#: Error register bits (0x1001).
ERR_GENERIC, ERR_CURRENT, ERR_COMMUNICATION, ERR_PROFILE = 0x01, 0x02, 0x10, 0x20
#: NMT state codes (CiA 301) of the model's own NMT state.
NMT_INITIALISING, NMT_STOPPED, NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F

#: EDS defaults (``config/wheelchair_drive.eds``) of the objects the model reads.
EDS_DEFAULTS: dict[tuple[int, int], int] = {
    (objects.MODES_OF_OPERATION, 0): 0,
    (objects.PROFILE_ACCELERATION, 0): 100000,
    (objects.PROFILE_DECELERATION, 0): 100000,
    (objects.QUICK_STOP_DECELERATION, 0): 200000,
    (objects.QUICK_STOP_OPTION, 0): 6,
    (objects.ABORT_CONNECTION_OPTION, 0): 3,
    (objects.PRODUCER_HEARTBEAT, 0): 0,
    (objects.ENCODER_RESOLUTION, 1): 4096,
    (objects.ENCODER_RESOLUTION, 2): 1,
    (objects.GEAR_RATIO, 1): 20,
    (objects.GEAR_RATIO, 2): 1,
    (objects.RPDO1_COMMUNICATION, objects.PDO_EVENT_TIMER): 0,
    (objects.CONSUMER_HEARTBEAT, 1): 0,
}


class FaultKind(enum.Enum):
    """Faults that can be injected, with their CiA 402 EMCY code and error register bits."""

    OVER_CURRENT = (0x2310, ERR_GENERIC | ERR_CURRENT)
    ENCODER = (0x7305, ERR_GENERIC | ERR_PROFILE)
    FOLLOWING_ERROR = (0x8611, ERR_GENERIC | ERR_PROFILE)

    @property
    def code(self) -> int:
        """Return the EMCY error code."""
        return self.value[0]

    @property
    def register(self) -> int:
        """Return the value of the error register 0x1001 reported with it."""
        return self.value[1]


class DisableKind(enum.Enum):
    """
    Inputs that take a drive out of Operation Enabled without a fault (no EMCY), while held.

    ``QUICK_STOP_INPUT``: the drive's quick-stop input, as controlword bit 2 held low: Quick Stop
    Active by 0x605A (from Operation Enabled), else Switch On Disabled.  ``STO`` (safe torque
    off) and ``UNDERVOLTAGE`` (DC link too low): the power stage loses its voltage, as
    controlword bit 1 held low: Switch On Disabled with the voltage-enabled bit (statusword bit
    4) clear; undervoltage also sets the warning bit (7).
    """

    QUICK_STOP_INPUT = 'quick-stop input'
    STO = 'safe torque off'
    UNDERVOLTAGE = 'undervoltage'


@dataclass(frozen=True)
class SimDriveParams:
    """
    Parameters of the simulated motor and its velocity loop.

    Attributes
    ----------
    velocity_time_constant_s:
        Time constant of the velocity loop [s].
    velocity_gain:
        Steady-state gain of the loop [-] (1 for a perfect drive).
    torque_to_acceleration_inc_s2:
        Motor acceleration per per-mille of rated torque in mode 4 [inc/s^2 per 1/1000].
    following_error_window_inc_s:
        Velocity error that trips a FOLLOWING_ERROR fault when exceeded for
        ``following_error_time_s`` [inc/s]; 0 disables the check.
    following_error_time_s:
        How long the error must last [s].
    mounted_inverted:
        The drive counts backwards when its wheel turns forward (right side of most chairs).

    """

    velocity_time_constant_s: float = 0.02
    velocity_gain: float = 1.0
    torque_to_acceleration_inc_s2: float = 100.0
    following_error_window_inc_s: float = 0.0
    following_error_time_s: float = 0.2
    mounted_inverted: bool = False


@dataclass(frozen=True)
class EmcyOut:
    """An EMCY the drive sends: ``code`` (0: error reset) and the error register."""

    code: int
    register: int


class ObjectValues:
    """
    A plain object dictionary: written values over :data:`EDS_DEFAULTS` (a ``stored``).

    Parameters
    ----------
    nonvolatile:
        Stored settings kept over :meth:`reset` (e.g. the encoder resolution).

    """

    def __init__(self, nonvolatile: Mapping[tuple[int, int], int] | None = None) -> None:
        self.nonvolatile = dict(nonvolatile or {})
        self.values: dict[tuple[int, int], int] = {}
        self.reset(application=True)

    def __call__(self, index: int, subindex: int = 0) -> int:
        """Return the value of ``index``/``subindex``."""
        return self.values[(index, subindex)]

    def write(self, index: int, subindex: int, value: int) -> None:
        """Write one object (an SDO download)."""
        self.values[(index, subindex)] = int(value)

    def reset(self, application: bool) -> None:
        """Return to the defaults: objects below 0x2000, or all (``application``), not stored."""
        for key, value in EDS_DEFAULTS.items():
            if key[0] < 0x2000 or application:
                self.values[key] = value
        self.values.update(self.nonvolatile)


def wrap_int32(position_inc: float) -> int:
    """Return a position [inc] as the int32 of 0x6064 (wrapping like a real encoder)."""
    return (int(math.floor(position_inc)) + (1 << 31)) % (1 << 32) - (1 << 31)


def ramp(value: float, target: float, up_rate: float, down_rate: float, dt_s: float) -> float:
    """Move ``value`` towards ``target``: ``up_rate`` when |value| grows, else ``down_rate``."""
    growing = abs(target) > abs(value) and (value == 0.0 or (target > 0) == (value > 0))
    step = (up_rate if growing else down_rate) * dt_s
    if target > value:
        return min(value + step, target)
    return max(value - step, target)


class DriveModel:
    """
    One simulated CiA 402 drive (module docstring); explicit times, plain outputs.

    Parameters
    ----------
    params:
        Motor and loop parameters.
    stored:
        The object dictionary: ``stored(index, subindex) -> int``.
    nmt_operational:
        Whether the drive is in NMT Operational; by default the model's own
        :attr:`nmt_state` (a shell with its own NMT state machine passes its own).

    """

    def __init__(self, params: SimDriveParams, stored: Callable[[int, int], int],
                 nmt_operational: Callable[[], bool] | None = None) -> None:
        self.params = params
        self.stored = stored
        self._nmt_operational = nmt_operational
        #: (mode, quick-stop deceleration, RPDO1 event timer [ms], inc per wheel rad), read
        #: from the object dictionary at the first use after :meth:`objects_changed`.
        self._objects: tuple[int, float, int, float] | None = None
        self.nmt_state = NMT_INITIALISING
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.controlword = 0
        self.target_velocity_inc_s = 0
        self.target_torque_permille = 0
        self.reference_inc_s = 0.0
        self.velocity_inc_s = 0.0
        self.position_inc = 0.0
        self.stepped_at_s: float | None = None
        self.measured_velocity_inc_s: float | None = None
        #: Acceleration a load puts on the motor (a slope) in profile torque mode, where
        #: the torque is the command [inc/s^2]; the velocity loop of the other modes and of
        #: every stop (a PI loop on a real drive) holds against it, a disabled drive's brake
        #: holds the wheel.
        self.load_acceleration_inc_s2 = 0.0
        self.error_code = 0
        self.error_register = 0
        self.active_fault: FaultKind | None = None
        self.persistent_fault = False
        self.heartbeat_lost = False
        #: RPDO1 missed its deadline (0x1400:5) and no RPDO1 came since.
        self.rpdo_timed_out = False
        #: EMCY codes sent (error resets not included).
        self.emcy_sent: list[int] = []
        #: EMCYs to transmit, in order; the shell takes them (:meth:`take_outbox`).
        self.outbox: list[EmcyOut] = []
        #: Frames handled: RPDO1, SYNC, master heartbeats.
        self.rpdos_received = 0
        self.syncs_received = 0
        self.master_heartbeats_received = 0
        self.last_rpdo_s: float | None = None
        #: The held input that keeps the drive out of Operation Enabled, if any.
        self.disable_input: DisableKind | None = None
        self.pending_rpdo: dict[int, int] | None = None
        self.following_error_s = 0.0
        self.master_id = 0
        self.master_timeout_s = 0.0
        self.last_master_heartbeat_s: float | None = None
        self.sync_count = 0

    # ---------------------------------------------------------------- object dictionary

    def objects_changed(self) -> None:
        """Read the object dictionary again at the next use (the shell wrote to it)."""
        self._objects = None

    def _read_objects(self) -> tuple[int, float, int, float]:
        stored = self.stored
        increments = stored(objects.ENCODER_RESOLUTION, 1)
        motor_revs = stored(objects.ENCODER_RESOLUTION, 2)
        gear_motor = stored(objects.GEAR_RATIO, 1)
        gear_shaft = stored(objects.GEAR_RATIO, 2)
        values = (stored(objects.MODES_OF_OPERATION, 0),
                  float(stored(objects.QUICK_STOP_DECELERATION, 0)),
                  stored(objects.RPDO1_COMMUNICATION, objects.PDO_EVENT_TIMER),
                  increments / motor_revs * gear_motor / gear_shaft / (2.0 * math.pi))
        self._objects = values
        return values

    # ---------------------------------------------------------------- NMT and communication

    @property
    def nmt_operational(self) -> bool:
        """Return True in NMT Operational (PDOs are processed)."""
        if self._nmt_operational is not None:
            return self._nmt_operational()
        return self.nmt_state == NMT_OPERATIONAL

    def boot(self) -> None:
        """Power-on or reset: state machine to Switch On Disabled (Fault if persistent)."""
        self.state = (State.FAULT if self.active_fault is not None and self.persistent_fault
                      else State.SWITCH_ON_DISABLED)
        self.reference_inc_s = 0.0
        self.target_velocity_inc_s = 0
        self.target_torque_permille = 0
        self.pending_rpdo = None
        self.nmt_state = NMT_PRE_OPERATIONAL

    def reset_communication(self) -> None:
        """Forget the supervision of the master (an NMT reset; objects reset by the shell)."""
        self.master_id = 0
        self.master_timeout_s = 0.0
        self.last_master_heartbeat_s = None
        self.heartbeat_lost = False
        self.last_rpdo_s = None
        self.rpdo_timed_out = False

    def power_cycle(self) -> None:
        """
        Lose what a power cycle loses (a reboot mid-run); :meth:`boot` follows.

        A fault that is not persistent is gone; the controlword, SYNC count and following
        error start again.
        """
        if not self.persistent_fault:
            self.active_fault = None
            self.error_code = 0
            self.error_register = 0
        self.controlword = 0
        self.sync_count = 0
        self.following_error_s = 0.0

    def on_nmt_command(self, command: int) -> None:
        """
        Follow an NMT command (start, stop, pre-operational) in the model's own NMT state.

        Resets are the shell's (objects, then :meth:`reset_communication` and :meth:`boot`).
        Leaving Operational ends the RPDOs: the drive stops as on a lost connection.
        """
        if command == 0x01:
            if self.nmt_state != NMT_OPERATIONAL:
                self.restart_rpdo_deadline()
            self.nmt_state = NMT_OPERATIONAL
        elif command in (0x02, 0x80):
            self.nmt_state = NMT_STOPPED if command == 0x02 else NMT_PRE_OPERATIONAL
            self.abort_connection()

    def on_master_heartbeat(self, now_s: float) -> None:
        """Take the master's heartbeat, received at ``now_s`` [s]."""
        self.master_heartbeats_received += 1
        self.last_master_heartbeat_s = now_s
        self.heartbeat_lost = False

    def configure_consumer(self, value: int) -> tuple[int, float]:
        """
        Take a write of 0x1016:1 (master id << 16 | time [ms]); return (master id, time [s]).

        The consumer starts with the next heartbeat received.
        """
        master_id = (value >> 16) & 0x7F
        timeout_ms = value & 0xFFFF
        self.master_id = master_id
        self.master_timeout_s = timeout_ms / 1000.0 if master_id else 0.0
        self.last_master_heartbeat_s = None
        self.heartbeat_lost = False
        return master_id, self.master_timeout_s

    def restart_rpdo_deadline(self) -> None:
        """
        Watch the RPDO deadline again from the next RPDO1 (entering NMT Operational).

        An RPDO1 from before a stop or pre-operational is not a missed one.
        """
        self.last_rpdo_s = None
        self.rpdo_timed_out = False

    def event_timer_written(self) -> None:
        """0x1400:5 was written: the deadline monitoring starts again with the next RPDO1."""
        self.last_rpdo_s = None
        self.rpdo_timed_out = False

    @property
    def rpdo_timeout_s(self) -> float:
        """Return the RPDO1 deadline (event timer 0x1400:5) [s]; 0 when not monitored."""
        return (self._objects or self._read_objects())[2] / 1000.0

    def on_rpdo(self, values: dict[int, int], now_s: float) -> None:
        """Take RPDO1 (object index -> value), received at ``now_s``; applied at the next SYNC."""
        self.rpdos_received += 1
        self.last_rpdo_s = now_s
        self.rpdo_timed_out = False
        self.pending_rpdo = values

    def on_sync(self, now_s: float) -> dict[int, int] | None:
        """
        Take a SYNC at ``now_s``: apply the RPDO received since, return the TPDO values.

        Returns
        -------
        dict or None
            Object index -> value for the TPDOs of this SYNC; ``None`` out of NMT Operational.

        """
        self.syncs_received += 1
        if not self.nmt_operational:
            return None
        self.sync_count += 1
        pending, self.pending_rpdo = self.pending_rpdo, None
        if pending:
            if objects.TARGET_VELOCITY in pending:
                self.target_velocity_inc_s = pending[objects.TARGET_VELOCITY]
            if objects.TARGET_TORQUE in pending:
                self.target_torque_permille = pending[objects.TARGET_TORQUE]
            if objects.CONTROLWORD in pending:
                self.apply_controlword(pending[objects.CONTROLWORD])
        return self.live_values(now_s)

    def live_values(self, now_s: float) -> dict[int, int]:
        """Return the live objects that the TPDOs map, sampled at ``now_s``."""
        return {
            objects.STATUSWORD: self.statusword,
            objects.POSITION_ACTUAL: self.position_sampled_inc(now_s),
            objects.VELOCITY_ACTUAL: int(round(self.velocity_inc_s)),
            objects.MODES_DISPLAY: self.mode,
            objects.TORQUE_ACTUAL: self.torque_actual_permille,
        }

    def take_outbox(self) -> list[EmcyOut]:
        """Return and clear the EMCYs to send."""
        out, self.outbox = self.outbox, []
        return out

    # ---------------------------------------------------------------- CiA 402 state machine

    @property
    def mode(self) -> int:
        """Return the mode of operation (0x6060)."""
        return (self._objects or self._read_objects())[0]

    def _quick_stop_option(self) -> int:
        return self.stored(objects.QUICK_STOP_OPTION, 0)

    @property
    def statusword(self) -> int:
        """Return the current state's statusword, object 0x6041."""
        reached = abs(self.velocity_inc_s - self.target_velocity_inc_s) < 1.0
        held = self.disable_input
        return encode_statusword(
            self.state, target_reached=reached,
            voltage_enabled=held not in (DisableKind.STO, DisableKind.UNDERVOLTAGE),
            warning=held is DisableKind.UNDERVOLTAGE)

    @property
    def position_actual_inc(self) -> int:
        """Return the position actual value (0x6064) [inc], wrapped to int32."""
        return wrap_int32(self.position_inc)

    def position_sampled_inc(self, now_s: float) -> int:
        """
        Return the position at ``now_s``, as a real drive samples its encoder at the SYNC.

        The physics advances in steps; between two steps the wheel keeps turning, so the
        position is carried forward at the actual velocity to the moment of the sample.
        """
        position = self.position_inc
        if self.stepped_at_s is not None:
            actual = (self.velocity_inc_s if self.measured_velocity_inc_s is None
                      else self.measured_velocity_inc_s)
            position += actual * max(0.0, now_s - self.stepped_at_s)
        return wrap_int32(position)

    @property
    def torque_actual_permille(self) -> int:
        """Return the torque actual (0x6077) [per mille]: the commanded torque in mode 4."""
        if self.state is State.OPERATION_ENABLED and self.mode == Mode.PROFILE_TORQUE:
            return int(self.target_torque_permille)
        return 0

    def apply_controlword(self, controlword: int) -> None:
        """Walk the state machine for ``controlword`` (held inputs force their bits low)."""
        rising_reset = bool(controlword & CW_FAULT_RESET) and not self.controlword & CW_FAULT_RESET
        self.controlword = controlword
        if self.disable_input is DisableKind.QUICK_STOP_INPUT:
            controlword &= ~CW_QUICK_STOP
        elif self.disable_input is not None:
            controlword &= ~CW_ENABLE_VOLTAGE
        command = decode_controlword(controlword)
        s = self.state
        if s is State.FAULT:
            if rising_reset and not self.persistent_fault:
                self.active_fault = None
                self.error_code = 0
                self.error_register = 0
                self.outbox.append(EmcyOut(EMCY_ERROR_RESET, 0))
                self.state = State.SWITCH_ON_DISABLED
            return
        if s is State.FAULT_REACTION_ACTIVE or command is Command.FAULT_RESET:
            return
        if command is Command.DISABLE_VOLTAGE:
            self.state = State.SWITCH_ON_DISABLED
        elif command is Command.QUICK_STOP:
            if s is State.OPERATION_ENABLED:
                self.state = State.QUICK_STOP_ACTIVE
            elif s is not State.QUICK_STOP_ACTIVE:
                self.state = State.SWITCH_ON_DISABLED
        elif command is Command.SHUTDOWN:
            if s in (State.SWITCH_ON_DISABLED, State.SWITCHED_ON, State.OPERATION_ENABLED):
                self.state = State.READY_TO_SWITCH_ON
        elif command is Command.SWITCH_ON:
            if s is State.READY_TO_SWITCH_ON or s is State.OPERATION_ENABLED:
                self.state = State.SWITCHED_ON
        elif command is Command.ENABLE_OPERATION:
            if s is State.READY_TO_SWITCH_ON:
                self.state = State.SWITCHED_ON
            elif s is State.SWITCHED_ON:
                self.state = State.OPERATION_ENABLED
                self.reference_inc_s = self.velocity_inc_s
            elif s is State.QUICK_STOP_ACTIVE and 5 <= self._quick_stop_option() <= 8:
                self.state = State.OPERATION_ENABLED
                self.reference_inc_s = self.velocity_inc_s

    # ---------------------------------------------------------------- faults

    def send_emcy(self, code: int, register: int) -> None:
        """Queue an EMCY (``code``, error ``register``); the state does not change."""
        self.emcy_sent.append(code)
        self.outbox.append(EmcyOut(code, register))

    def inject_fault(self, kind: FaultKind, persistent: bool = False) -> None:
        """
        Trip a fault: Fault Reaction Active (stop on the quick-stop ramp), EMCY, then Fault.

        With ``persistent`` a fault reset does not clear it (until :meth:`clear_fault`).
        """
        self.active_fault = kind
        self.persistent_fault = persistent
        self.error_code = kind.code
        self.error_register = kind.register
        self.state = State.FAULT_REACTION_ACTIVE
        self.send_emcy(kind.code, kind.register)

    def clear_fault(self) -> None:
        """Let the next fault reset succeed."""
        self.persistent_fault = False

    def inject_disable(self, kind: DisableKind) -> None:
        """
        Take the drive out of Operation Enabled without a fault, and hold it there.

        The input acts at once, as if the controlword had its bit low (see
        :class:`DisableKind`): the wheel ramps to zero at the quick-stop deceleration (0x6085),
        no EMCY is sent, and until :meth:`release_disable` no controlword brings the drive back
        to Operation Enabled.
        """
        self.disable_input = kind
        if self.state not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            self.apply_controlword(self.controlword)

    def release_disable(self) -> None:
        """Release the held input; the drive stays where it is until the master enables it."""
        self.disable_input = None

    def _check_master_heartbeat(self, now_s: float) -> bool:
        """Return True when the master's heartbeat has just been found lost."""
        if not self.master_timeout_s or self.last_master_heartbeat_s is None:
            return False
        if self.heartbeat_lost or now_s - self.last_master_heartbeat_s <= self.master_timeout_s:
            return False
        self.heartbeat_lost = True
        self.abort_connection(EMCY_HEARTBEAT_LOST)
        return True

    def _check_rpdo_deadline(self, now_s: float) -> bool:
        """
        Return True when RPDO1 has just missed its deadline (CiA 301 RPDO deadline monitoring).

        Monitored in NMT Operational (where PDOs flow), from the first RPDO1 after the event
        timer was written; an event timer of 0 switches it off.
        """
        if self.last_rpdo_s is None or self.rpdo_timed_out:
            return False
        timer_ms = (self._objects or self._read_objects())[2]
        if not timer_ms or not self.nmt_operational or now_s - self.last_rpdo_s <= timer_ms / 1e3:
            return False
        self.rpdo_timed_out = True
        self.abort_connection(EMCY_RPDO_TIMEOUT)
        return True

    def abort_connection(self, code: int = EMCY_HEARTBEAT_LOST) -> None:
        """
        React to a lost connection as 0x6007 says, when in Operation Enabled (CiA 402).

        ``code`` is the error code that a fault (option 1) reports in 0x603F.
        """
        if self.state is not State.OPERATION_ENABLED:
            return
        option = self.stored(objects.ABORT_CONNECTION_OPTION, 0)
        if option == 1:
            self.active_fault = None
            self.error_code = code
            self.error_register = ERR_GENERIC | ERR_COMMUNICATION
            self.state = State.FAULT_REACTION_ACTIVE
        elif option == 2:
            self.state = State.SWITCH_ON_DISABLED
        elif option == 3:
            self.state = State.QUICK_STOP_ACTIVE

    # ---------------------------------------------------------------- motion

    @property
    def counts_per_wheel_rad(self) -> float:
        """Return encoder increments per wheel radian, from 0x608F and 0x6091 [inc/rad]."""
        return (self._objects or self._read_objects())[3]

    @property
    def sign(self) -> float:
        """Return -1 for a drive mounted inverted, else 1."""
        return -1.0 if self.params.mounted_inverted else 1.0

    @property
    def wheel_speed_rad_s(self) -> float:
        """Return the wheel speed that the drive produces [rad/s], positive forward."""
        return self.sign * self.velocity_inc_s / self.counts_per_wheel_rad

    @property
    def wheel_angle_rad(self) -> float:
        """Return the wheel angle [rad] from the (unwrapped) encoder position, positive forward."""
        return self.sign * self.position_inc / self.counts_per_wheel_rad

    def set_measured_wheel_speed(self, wheel_rad_s: float | None) -> None:
        """Impose the wheel speed that the encoder measures [rad/s]; ``None``: the loop's own."""
        if wheel_rad_s is None:
            self.measured_velocity_inc_s = None
        else:
            self.measured_velocity_inc_s = self.sign * wheel_rad_s * self.counts_per_wheel_rad

    def _reference_step(self, dt_s: float) -> None:
        s = self.state
        if s is not State.OPERATION_ENABLED:
            quick_stop = (self._objects or self._read_objects())[1]
            self.reference_inc_s = ramp(self.reference_inc_s, 0.0, quick_stop, quick_stop, dt_s)
            if s is State.FAULT_REACTION_ACTIVE and abs(self.velocity_inc_s) < 1.0:
                self.state = State.FAULT
            elif (s is State.QUICK_STOP_ACTIVE and self._quick_stop_option() <= 4
                  and abs(self.velocity_inc_s) < 1.0):
                self.state = State.SWITCH_ON_DISABLED
            if s in (State.FAULT_REACTION_ACTIVE, State.QUICK_STOP_ACTIVE):
                return
            # Disabled: the brake holds the wheel.
            self.velocity_inc_s = ramp(self.velocity_inc_s, 0.0, quick_stop, quick_stop, dt_s)
            return
        mode = (self._objects or self._read_objects())[0]
        if mode == Mode.CYCLIC_SYNC_VELOCITY:
            self.reference_inc_s = float(self.target_velocity_inc_s)
        elif mode == Mode.PROFILE_VELOCITY:
            accel = float(self.stored(objects.PROFILE_ACCELERATION, 0))
            decel = float(self.stored(objects.PROFILE_DECELERATION, 0))
            halt = bool(self.controlword & CW_HALT)
            target = 0.0 if halt else float(self.target_velocity_inc_s)
            self.reference_inc_s = ramp(self.reference_inc_s, target, accel, decel, dt_s)
        elif mode == Mode.PROFILE_TORQUE:
            accel = self.target_torque_permille * self.params.torque_to_acceleration_inc_s2
            self.reference_inc_s += accel * dt_s

    def step(self, dt_s: float, now_s: float) -> None:
        """
        Advance the drive by ``dt_s`` [s] to ``now_s``: supervision, state reactions, motion.

        Steps of 0 or less only run the supervision.  EMCYs go to :attr:`outbox`.
        """
        if self.master_timeout_s and self._check_master_heartbeat(now_s):
            self.send_emcy(EMCY_HEARTBEAT_LOST, ERR_GENERIC | ERR_COMMUNICATION)
        if self.last_rpdo_s is not None and self._check_rpdo_deadline(now_s):
            self.send_emcy(EMCY_RPDO_TIMEOUT, ERR_GENERIC | ERR_COMMUNICATION)
        if dt_s > 0.0:
            p = self.params
            state = self.state
            if (state is State.OPERATION_ENABLED
                    and (self._objects or self._read_objects())[0] == Mode.CYCLIC_SYNC_VELOCITY):
                # the common case, inline: the reference is the target
                self.reference_inc_s = reference = float(self.target_velocity_inc_s)
            else:
                self._reference_step(dt_s)
                reference = self.reference_inc_s
                state = self.state
            if state is not State.SWITCH_ON_DISABLED or self.mode == 0:
                alpha = min(1.0, dt_s / p.velocity_time_constant_s)
                self.velocity_inc_s += alpha * (p.velocity_gain * reference - self.velocity_inc_s)
                if (self.load_acceleration_inc_s2 and state is State.OPERATION_ENABLED
                        and self.mode == Mode.PROFILE_TORQUE):
                    self.velocity_inc_s += self.load_acceleration_inc_s2 * dt_s
            if reference == 0.0 and abs(self.velocity_inc_s) < VELOCITY_FLOOR_INC_S:
                self.velocity_inc_s = 0.0  # at rest, not a decay into subnormal floats
            if p.following_error_window_inc_s > 0.0:
                self._check_following_error(dt_s)
            else:
                self.following_error_s = 0.0
            measured = self.measured_velocity_inc_s
            self.position_inc += (self.velocity_inc_s if measured is None else measured) * dt_s
        self.stepped_at_s = now_s

    def _check_following_error(self, dt_s: float) -> None:
        window = self.params.following_error_window_inc_s
        if window <= 0.0 or self.state is not State.OPERATION_ENABLED:
            self.following_error_s = 0.0
            return
        actual = (self.velocity_inc_s if self.measured_velocity_inc_s is None
                  else self.measured_velocity_inc_s)
        if abs(self.reference_inc_s - actual) <= window:
            self.following_error_s = 0.0
            return
        self.following_error_s += dt_s
        if self.following_error_s < self.params.following_error_time_s:
            return
        kind = FaultKind.FOLLOWING_ERROR
        self.active_fault = kind
        self.error_code, self.error_register = kind.code, kind.register
        self.state = State.FAULT_REACTION_ACTIVE
        self.following_error_s = 0.0
        self.send_emcy(kind.code, kind.register)


class HeartbeatProducer:
    """
    When a drive sends its heartbeat (0x1017 [ms]; 0: never), for a shell without a producer.

    :meth:`due` returns True at most once per period, on a grid from :meth:`restart` (the
    boot-up of the drive); the shell then sends the frame with the drive's NMT state.
    """

    def __init__(self) -> None:
        self._next_s: float | None = None

    def restart(self, now_s: float) -> None:
        """Start the grid at ``now_s`` [s] (boot-up or a write of 0x1017)."""
        self._next_s = now_s

    def stop(self) -> None:
        """Send nothing until :meth:`restart`."""
        self._next_s = None

    def due(self, now_s: float, period_ms: int) -> bool:
        """Return True when a heartbeat is due at ``now_s`` [s] (then the next is scheduled)."""
        next_s = self._next_s
        if next_s is None or now_s < next_s - 1e-9 or period_ms <= 0:
            return False
        period_s = period_ms / 1000.0
        next_s += period_s
        if next_s <= now_s:  # after a stall: one frame, the grid restarts from it
            next_s = now_s + period_s
        self._next_s = next_s
        return True


__all__ = ['DisableKind', 'DriveModel', 'EDS_DEFAULTS', 'EMCY_ERROR_RESET', 'EMCY_HEARTBEAT_LOST',
           'EMCY_RPDO_TIMEOUT', 'EmcyOut', 'FaultKind', 'HeartbeatProducer', 'ObjectValues',
           'SimDriveParams', 'ramp', 'wrap_int32']

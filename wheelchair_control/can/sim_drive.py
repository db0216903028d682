"""
A simulated CiA 402 velocity drive on canopen's ``LocalNode``.

The drive answers SDO from this package's EDS, follows NMT commands (with boot-up after a reset),
produces its heartbeat (0x1017) and consumes the master's (0x1016), runs the CiA 402 power state
machine from the controlword of its RPDO, and answers each SYNC with its TPDOs, as the mapping that
the master wrote by SDO says.

Motion, in drive units (encoder increments [inc] of the motor):

- a velocity reference: the target (mode 9), the target ramped at the profile acceleration and
  deceleration (mode 3), or the integral of the target torque (mode 4); ramped to zero at the
  quick-stop deceleration in Quick Stop Active, Fault Reaction Active and every disabled state
  (a disabled chair drive holds its brake);
- a first-order velocity loop ``dv/dt = (gain * v_ref - v) / time_constant``;
- the encoder position, the integral of the velocity.

:meth:`SimDrive.step` advances the motion by an explicit ``dt``; a physics thread or a platform
model calls it.  A platform model reads :attr:`SimDrive.wheel_speed_rad_s` (what the drive drives)
and may impose what the wheel actually does with :meth:`SimDrive.set_measured_wheel_speed`.

Faults (:meth:`SimDrive.inject_fault`) and the loss of the master's heartbeat send an EMCY.
Inputs that take the drive out of Operation Enabled without a fault
(:meth:`SimDrive.inject_disable`: its quick-stop input, STO, undervoltage) send none and hold
until released.  :meth:`SimDrive.reboot` power-cycles it mid-run.

Supervision of the master, as a real drive is configured to do it: the consumer of the master's
heartbeat (0x1016) and the deadline of RPDO1 (its event timer 0x1400:5, CiA 301).  Each starts
with the first frame after it is configured; when it expires the drive reacts as on a lost
connection (0x6007, in Operation Enabled) and sends EMCY 0x8130 or 0x8250 with the
communication bit of the error register.  The arrival of every frame is timed on the drive's
clock (``time.monotonic`` unless a test injects a stepped one), the clock that :meth:`step`
checks the deadlines against.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import logging
import math
import struct
import threading
import time
from typing import Any, Callable

import canopen
from canopen.sdo import SdoVariable

from wheelchair_control.can import od as objects
from wheelchair_control.can.cia402 import (Command, decode_controlword, encode_statusword,
                                           Mode, State)

#: Controlword bits that a held input forces low (CiA 402: bit 1 enable voltage, bit 2 quick
#: stop, active low).
_CW_ENABLE_VOLTAGE, _CW_QUICK_STOP = 0x0002, 0x0004

logger = logging.getLogger(__name__)

#: NMT command codes handled by the simulated drive (CiA 301).
_NMT_START, _NMT_STOP, _NMT_PRE_OP, _NMT_RESET_NODE, _NMT_RESET_COMM = 0x01, 0x02, 0x80, 0x81, 0x82
#: EMCY code of a lost heartbeat (CiA 301).
EMCY_HEARTBEAT_LOST = 0x8130
#: EMCY code of an RPDO deadline missed (CiA 301: RPDO timeout).
EMCY_RPDO_TIMEOUT = 0x8250
#: Error register bits (0x1001).
_ERR_GENERIC, _ERR_CURRENT, _ERR_COMMUNICATION, _ERR_PROFILE = 0x01, 0x02, 0x10, 0x20


#: Objects whose value is the simulation's live state, not a stored parameter.
_LIVE_OBJECTS = frozenset((objects.STATUSWORD, objects.POSITION_ACTUAL, objects.VELOCITY_ACTUAL,
                           objects.MODES_DISPLAY, objects.TORQUE_ACTUAL, objects.ERROR_CODE,
                           objects.ERROR_REGISTER, objects.CONTROLWORD))


class FaultKind(enum.Enum):
    """Faults that can be injected, with their CiA 402 EMCY code and error register bits."""

    OVER_CURRENT = (0x2310, _ERR_GENERIC | _ERR_CURRENT)
    ENCODER = (0x7305, _ERR_GENERIC | _ERR_PROFILE)
    FOLLOWING_ERROR = (0x8611, _ERR_GENERIC | _ERR_PROFILE)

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


def _wrap_int32(position_inc: float) -> int:
    """Return a position [inc] as the int32 of 0x6064 (wrapping like a real encoder)."""
    return (int(math.floor(position_inc)) + (1 << 31)) % (1 << 32) - (1 << 31)


def _ramp(value: float, target: float, up_rate: float, down_rate: float, dt_s: float) -> float:
    """Move ``value`` towards ``target``: ``up_rate`` when |value| grows, else ``down_rate``."""
    growing = abs(target) > abs(value) and (value == 0.0 or (target > 0) == (value > 0))
    step = (up_rate if growing else down_rate) * dt_s
    if target > value:
        return min(value + step, target)
    return max(value - step, target)


class SimDrive:
    """
    One simulated drive on a canopen network (a ``LocalNode`` with this package's EDS).

    Parameters
    ----------
    network:
        A connected :class:`canopen.Network` (the simulator's own bus).
    node_id:
        CANopen node id.
    params:
        Motor and loop parameters.
    eds:
        Path of the EDS; the package's by default.
    clock:
        Monotonic clock [s] that times the arrival of frames (RPDO, master heartbeat) and is the
        default time of :meth:`step`; a test passes a stepped one.

    """

    def __init__(self, network: canopen.Network, node_id: int,
                 params: SimDriveParams | None = None, eds: str | None = None, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.params = params or SimDriveParams()
        self._clock = clock
        self.node_id = node_id
        self.network = network
        self.node = canopen.LocalNode(node_id, str(eds or objects.eds_path()))
        network.add_node(self.node)
        self._lock = threading.RLock()
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.controlword = 0
        self.target_velocity_inc_s = 0
        self.target_torque_permille = 0
        self.reference_inc_s = 0.0
        self.velocity_inc_s = 0.0
        self.position_inc = 0.0
        self._stepped_at_s: float | None = None
        self.measured_velocity_inc_s: float | None = None
        self.error_code = 0
        self.error_register = 0
        self.active_fault: FaultKind | None = None
        self.persistent_fault = False
        self.heartbeat_lost = False
        #: RPDO1 missed its deadline (0x1400:5) and no RPDO1 came since.
        self.rpdo_timed_out = False
        self.emcy_sent: list[int] = []
        #: Frames handled, for tests that wait for the bus: RPDO1, SYNC, master heartbeats.
        self.rpdos_received = 0
        self.syncs_received = 0
        self.master_heartbeats_received = 0
        self._last_rpdo_s: float | None = None
        #: The held input that keeps the drive out of Operation Enabled, if any.
        self.disable_input: DisableKind | None = None
        self._nonvolatile: dict[tuple[int, int], int] = {}
        self._pending_rpdo: dict[int, int] | None = None
        self._following_error_s = 0.0
        self._master_id = 0
        self._master_timeout_s = 0.0
        self._last_master_heartbeat_s: float | None = None
        self._sync_count = 0
        self._cache: dict[tuple[int, int], int] = {}
        self.node.add_read_callback(self._on_sdo_read)
        self.node.add_write_callback(self._on_sdo_write)
        network.subscribe(0, self._on_nmt)
        network.subscribe(0x80, self._on_sync)
        self._boot()

    # ---------------------------------------------------------------- NMT and communication

    def _boot(self) -> None:
        """Power-on or reset: boot-up frame, pre-operational, state machine to SOD."""
        with self._lock:
            self.state = (State.FAULT if self.active_fault is not None and self.persistent_fault
                          else State.SWITCH_ON_DISABLED)
            self.reference_inc_s = 0.0
            self.target_velocity_inc_s = 0
            self.target_torque_permille = 0
            self._pending_rpdo = None
        self.node.nmt.stop_heartbeat()
        self.node.nmt._state = 0  # canopen's NmtSlave has no public way back to INITIALISING
        self.node.nmt.send_command(_NMT_RESET_COMM)  # sends the boot-up frame
        self.node.nmt.send_command(_NMT_PRE_OP)  # starts the heartbeat from 0x1017

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        command, target = struct.unpack_from('BB', data)
        if target not in (0, self.node_id):
            return
        if command in (_NMT_RESET_NODE, _NMT_RESET_COMM):
            self._reset(application=command == _NMT_RESET_NODE)
        elif command in (_NMT_PRE_OP, _NMT_STOP):
            with self._lock:  # leaving Operational ends the RPDOs: stop as on a lost connection
                self._abort_connection()
        elif command == _NMT_START:
            # The master wrote the PDO mapping by SDO in pre-operational: take it now.
            self.node.tpdo.read()
            self.node.rpdo.read()
            if self._on_rpdo not in self.node.rpdo[1].callbacks:
                self.node.rpdo[1].add_callback(self._on_rpdo)

    def _reset(self, application: bool) -> None:
        """
        Reset communication (objects below 0x2000), or the node (every object), and boot.

        Objects return to their EDS defaults, except the drive's stored settings
        (:meth:`set_nonvolatile`).
        """
        with self._lock:
            for index in list(self.node.data_store):
                if index < 0x2000 or application:
                    del self.node.data_store[index]
            for (index, subindex), value in self._nonvolatile.items():
                self.node.set_data(index, subindex,
                                   self.sdo_variable(index, subindex).od.encode_raw(value))
            if self._master_id:
                self.network.unsubscribe(0x700 + self._master_id, self._on_master_heartbeat)
            self._master_id = 0
            self._master_timeout_s = 0.0
            self._last_master_heartbeat_s = None
            self.heartbeat_lost = False
            self._last_rpdo_s = None
            self.rpdo_timed_out = False
            self._cache.clear()
        self._boot()

    def reboot(self) -> None:
        """
        Power-cycle the drive mid-run: as an NMT reset node, without a command.

        The drive sends its boot-up frame and comes up pre-operational in Switch On Disabled
        (the brake stops the wheel); everything the master wrote by SDO is lost (heartbeats,
        RPDO deadline, mode, PDO mapping once started again), its stored settings are kept; a
        fault that is not persistent is gone.  The master must configure it again.
        """
        with self._lock:
            if not self.persistent_fault:
                self.active_fault = None
                self.error_code = 0
                self.error_register = 0
            self.controlword = 0
            self._sync_count = 0
            self._following_error_s = 0.0
        self._reset(application=True)

    def set_nonvolatile(self, index: int, subindex: int, value: int) -> None:
        """Set a stored setting of the drive (kept over resets and reboots, e.g. 0x608F)."""
        self.sdo_variable(index, subindex).raw = value
        self._nonvolatile[(index, subindex)] = int(value)

    @property
    def nmt_operational(self) -> bool:
        """Return True in NMT Operational (PDOs are processed)."""
        return self.node.nmt.state == 'OPERATIONAL'

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.master_heartbeats_received += 1
            self._last_master_heartbeat_s = self._clock()
            self.heartbeat_lost = False

    def _configure_consumer(self, value: int) -> None:
        master_id = (value >> 16) & 0x7F
        timeout_ms = value & 0xFFFF
        if self._master_id:
            self.network.unsubscribe(0x700 + self._master_id, self._on_master_heartbeat)
        with self._lock:
            self._master_id = master_id
            self._master_timeout_s = timeout_ms / 1000.0 if master_id else 0.0
            self._last_master_heartbeat_s = None
            self.heartbeat_lost = False
        if master_id and timeout_ms:
            self.network.subscribe(0x700 + master_id, self._on_master_heartbeat)

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        with self._lock:
            self._cache[(index, subindex)] = value
        if index == objects.CONSUMER_HEARTBEAT and subindex == 1:
            self._configure_consumer(int(value))
        elif index == objects.RPDO1_COMMUNICATION and subindex == objects.PDO_EVENT_TIMER:
            with self._lock:  # the deadline monitoring starts again with the next RPDO1
                self._last_rpdo_s = None
                self.rpdo_timed_out = False
        elif index == objects.CONTROLWORD:
            with self._lock:
                self._apply_controlword(int(value))

    def _on_sdo_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index not in _LIVE_OBJECTS:
            return None
        with self._lock:
            live = self._live_values()
            live.update({objects.ERROR_CODE: self.error_code,
                         objects.ERROR_REGISTER: self.error_register,
                         objects.CONTROLWORD: self.controlword})
        return live[index]

    def _stored(self, index: int, subindex: int = 0) -> int:
        """Return a parameter object's value (cached from SDO writes, else the EDS default)."""
        key = (index, subindex)
        value = self._cache.get(key)
        if value is None:
            value = self._cache[key] = int(self.sdo_variable(index, subindex).raw)
        return int(value)

    def sdo_variable(self, index: int, subindex: int = 0) -> SdoVariable:
        """Return the drive's own SDO variable at ``index``/``subindex`` (to read or set it)."""
        variable = self.node.sdo.get_variable(index, subindex)
        if variable is None:
            raise KeyError(f'object 0x{index:04X}:{subindex} is not in the EDS')
        return variable

    # ---------------------------------------------------------------- PDO and SYNC

    @property
    def rpdo_timeout_s(self) -> float:
        """Return the RPDO1 deadline (event timer 0x1400:5) [s]; 0 when not monitored."""
        with self._lock:
            return self._stored(objects.RPDO1_COMMUNICATION, objects.PDO_EVENT_TIMER) / 1000.0

    def _on_rpdo(self, pdo_map: Any) -> None:
        values = {var.index: int(var.raw) for var in pdo_map.map if var.length}
        with self._lock:
            self.rpdos_received += 1
            self._last_rpdo_s = self._clock()
            self.rpdo_timed_out = False
            self._pending_rpdo = values

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.syncs_received += 1
        if not self.nmt_operational:
            return
        with self._lock:
            self._sync_count += 1
            pending, self._pending_rpdo = self._pending_rpdo, None
            if pending:
                if objects.TARGET_VELOCITY in pending:
                    self.target_velocity_inc_s = pending[objects.TARGET_VELOCITY]
                if objects.TARGET_TORQUE in pending:
                    self.target_torque_permille = pending[objects.TARGET_TORQUE]
                if objects.CONTROLWORD in pending:
                    self._apply_controlword(pending[objects.CONTROLWORD])
            values = self._live_values()
        assert self.node.tpdo.map is not None
        for pdo_map in self.node.tpdo.map.values():
            if not pdo_map.enabled or not pdo_map.trans_type or pdo_map.trans_type > 240:
                continue
            if self._sync_count % pdo_map.trans_type:
                continue
            for var in pdo_map.map:
                if var.length and var.index in values:
                    var.raw = values[var.index]
            pdo_map.transmit()

    def _live_values(self) -> dict[int, int]:
        return {
            objects.STATUSWORD: self.statusword,
            objects.POSITION_ACTUAL: self._position_sampled_inc(self._clock()),
            objects.VELOCITY_ACTUAL: int(round(self.velocity_inc_s)),
            objects.MODES_DISPLAY: self.mode,
            objects.TORQUE_ACTUAL: self.torque_actual_permille,
        }

    # ---------------------------------------------------------------- CiA 402 state machine

    @property
    def mode(self) -> int:
        """Return the mode of operation (0x6060)."""
        return self._stored(objects.MODES_OF_OPERATION)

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
        return _wrap_int32(self.position_inc)

    def _position_sampled_inc(self, now_s: float) -> int:
        """
        Return the position at ``now_s``, as a real drive samples its encoder at the SYNC.

        The physics advances in steps; between two steps the wheel keeps turning, so the
        position is carried forward at the actual velocity to the moment of the sample.
        """
        position = self.position_inc
        if self._stepped_at_s is not None:
            actual = (self.velocity_inc_s if self.measured_velocity_inc_s is None
                      else self.measured_velocity_inc_s)
            position += actual * max(0.0, now_s - self._stepped_at_s)
        return _wrap_int32(position)

    @property
    def torque_actual_permille(self) -> int:
        """Return the torque actual (0x6077) [per mille]: the commanded torque in mode 4."""
        if self.state is State.OPERATION_ENABLED and self.mode == Mode.PROFILE_TORQUE:
            return int(self.target_torque_permille)
        return 0

    def _apply_controlword(self, controlword: int) -> None:
        rising_reset = bool(controlword & 0x80) and not self.controlword & 0x80
        self.controlword = controlword
        if self.disable_input is DisableKind.QUICK_STOP_INPUT:
            controlword &= ~_CW_QUICK_STOP
        elif self.disable_input is not None:
            controlword &= ~_CW_ENABLE_VOLTAGE
        command = decode_controlword(controlword)
        s = self.state
        if s is State.FAULT:
            if rising_reset and not self.persistent_fault:
                self.active_fault = None
                self.error_code = 0
                self.error_register = 0
                self.node.emcy.reset()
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

    def _quick_stop_option(self) -> int:
        return self._stored(objects.QUICK_STOP_OPTION)

    # ---------------------------------------------------------------- faults

    def inject_fault(self, kind: FaultKind, persistent: bool = False) -> None:
        """
        Trip a fault: Fault Reaction Active (stop on the quick-stop ramp), EMCY, then Fault.

        With ``persistent`` a fault reset does not clear it (until :meth:`clear_fault`).
        """
        with self._lock:
            self.active_fault = kind
            self.persistent_fault = persistent
            self.error_code = kind.code
            self.error_register = kind.register
            self.state = State.FAULT_REACTION_ACTIVE
        self._send_emcy(kind.code, kind.register)

    def clear_fault(self) -> None:
        """Let the next fault reset succeed."""
        with self._lock:
            self.persistent_fault = False

    def inject_disable(self, kind: DisableKind) -> None:
        """
        Take the drive out of Operation Enabled without a fault, and hold it there.

        The input acts at once, as if the controlword had its bit low (see
        :class:`DisableKind`): the wheel ramps to zero at the quick-stop deceleration (0x6085),
        no EMCY is sent, and until :meth:`release_disable` no controlword brings the drive back
        to Operation Enabled.
        """
        with self._lock:
            self.disable_input = kind
            if self.state not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                self._apply_controlword(self.controlword)

    def release_disable(self) -> None:
        """Release the held input; the drive stays where it is until the master enables it."""
        with self._lock:
            self.disable_input = None

    def _send_emcy(self, code: int, register: int) -> None:
        self.emcy_sent.append(code)
        try:
            self.node.emcy.send(code, register)
        except Exception as err:  # the simulated bus may be closing
            logger.warning('sim drive %d: EMCY 0x%04X not sent: %s', self.node_id, code, err)

    def _check_master_heartbeat(self, now_s: float) -> bool:
        """Return True when the master's heartbeat has just been found lost."""
        if not self._master_timeout_s or self._last_master_heartbeat_s is None:
            return False
        if self.heartbeat_lost or now_s - self._last_master_heartbeat_s <= self._master_timeout_s:
            return False
        self.heartbeat_lost = True
        self._abort_connection(EMCY_HEARTBEAT_LOST)
        return True

    def _check_rpdo_deadline(self, now_s: float) -> bool:
        """
        Return True when RPDO1 has just missed its deadline (CiA 301 RPDO deadline monitoring).

        Monitored in NMT Operational (where PDOs flow), from the first RPDO1 after the event
        timer was written; an event timer of 0 switches it off.
        """
        timer_ms = self._stored(objects.RPDO1_COMMUNICATION, objects.PDO_EVENT_TIMER)
        if not timer_ms or self._last_rpdo_s is None or self.rpdo_timed_out:
            return False
        if not self.nmt_operational or now_s - self._last_rpdo_s <= timer_ms / 1000.0:
            return False
        self.rpdo_timed_out = True
        self._abort_connection(EMCY_RPDO_TIMEOUT)
        return True

    def _abort_connection(self, code: int = EMCY_HEARTBEAT_LOST) -> None:
        """
        React to a lost connection as 0x6007 says, when in Operation Enabled (CiA 402).

        ``code`` is the error code that a fault (option 1) reports in 0x603F.
        """
        if self.state is not State.OPERATION_ENABLED:
            return
        option = self._stored(objects.ABORT_CONNECTION_OPTION)
        if option == 1:
            self.active_fault = None
            self.error_code = code
            self.error_register = _ERR_GENERIC | _ERR_COMMUNICATION
            self.state = State.FAULT_REACTION_ACTIVE
        elif option == 2:
            self.state = State.SWITCH_ON_DISABLED
        elif option == 3:
            self.state = State.QUICK_STOP_ACTIVE

    # ---------------------------------------------------------------- motion

    @property
    def counts_per_wheel_rad(self) -> float:
        """Return encoder increments per wheel radian, from 0x608F and 0x6091 [inc/rad]."""
        increments = self._stored(objects.ENCODER_RESOLUTION, 1)
        motor_revs = self._stored(objects.ENCODER_RESOLUTION, 2)
        gear_motor = self._stored(objects.GEAR_RATIO, 1)
        gear_shaft = self._stored(objects.GEAR_RATIO, 2)
        return increments / motor_revs * gear_motor / gear_shaft / (2.0 * math.pi)

    @property
    def _sign(self) -> float:
        return -1.0 if self.params.mounted_inverted else 1.0

    @property
    def wheel_speed_rad_s(self) -> float:
        """Return the wheel speed that the drive produces [rad/s], positive forward."""
        with self._lock:
            return self._sign * self.velocity_inc_s / self.counts_per_wheel_rad

    @property
    def wheel_angle_rad(self) -> float:
        """Return the wheel angle [rad] from the (unwrapped) encoder position, positive forward."""
        with self._lock:
            return self._sign * self.position_inc / self.counts_per_wheel_rad

    def set_measured_wheel_speed(self, wheel_rad_s: float | None) -> None:
        """
        Impose the wheel speed that the encoder measures [rad/s] (a platform model's output).

        ``None`` returns to the drive's own velocity loop.
        """
        with self._lock:
            if wheel_rad_s is None:
                self.measured_velocity_inc_s = None
            else:
                self.measured_velocity_inc_s = (self._sign * wheel_rad_s
                                                * self.counts_per_wheel_rad)

    def _reference_step(self, dt_s: float) -> None:
        s = self.state
        quick_stop = float(self._stored(objects.QUICK_STOP_DECELERATION))
        if s is not State.OPERATION_ENABLED:
            self.reference_inc_s = _ramp(self.reference_inc_s, 0.0, quick_stop, quick_stop,
                                         dt_s)
            if s is State.FAULT_REACTION_ACTIVE and abs(self.velocity_inc_s) < 1.0:
                self.state = State.FAULT
            elif (s is State.QUICK_STOP_ACTIVE and self._quick_stop_option() <= 4
                  and abs(self.velocity_inc_s) < 1.0):
                self.state = State.SWITCH_ON_DISABLED
            if s in (State.FAULT_REACTION_ACTIVE, State.QUICK_STOP_ACTIVE):
                return
            # Disabled: the brake holds the wheel.
            self.velocity_inc_s = _ramp(self.velocity_inc_s, 0.0, quick_stop, quick_stop, dt_s)
            return
        mode = self.mode
        if mode == Mode.CYCLIC_SYNC_VELOCITY:
            self.reference_inc_s = float(self.target_velocity_inc_s)
        elif mode == Mode.PROFILE_VELOCITY:
            accel = float(self._stored(objects.PROFILE_ACCELERATION))
            decel = float(self._stored(objects.PROFILE_DECELERATION))
            halt = bool(self.controlword & 0x100)
            target = 0.0 if halt else float(self.target_velocity_inc_s)
            self.reference_inc_s = _ramp(self.reference_inc_s, target, accel, decel, dt_s)
        elif mode == Mode.PROFILE_TORQUE:
            accel = self.target_torque_permille * self.params.torque_to_acceleration_inc_s2
            self.reference_inc_s += accel * dt_s

    def step(self, dt_s: float, now_monotonic_s: float | None = None) -> None:
        """
        Advance the drive by ``dt_s`` [s]: heartbeat consumer, state reactions, motion.

        Parameters
        ----------
        dt_s:
            Time step [s]; steps of 0 or less only run the heartbeat check.
        now_monotonic_s:
            Time for the heartbeat and RPDO deadline checks [s], on the drive's clock (by
            default its reading).

        """
        now = self._clock() if now_monotonic_s is None else now_monotonic_s
        emcys: list[tuple[int, int]] = []
        with self._lock:
            if self._check_master_heartbeat(now):
                emcys.append((EMCY_HEARTBEAT_LOST, _ERR_GENERIC | _ERR_COMMUNICATION))
            if self._check_rpdo_deadline(now):
                emcys.append((EMCY_RPDO_TIMEOUT, _ERR_GENERIC | _ERR_COMMUNICATION))
            if dt_s > 0.0:
                self._reference_step(dt_s)
                if self.state is not State.SWITCH_ON_DISABLED or self.mode == 0:
                    p = self.params
                    wanted = p.velocity_gain * self.reference_inc_s
                    alpha = min(1.0, dt_s / p.velocity_time_constant_s)
                    self.velocity_inc_s += alpha * (wanted - self.velocity_inc_s)
                following = self._check_following_error(dt_s)
                if following is not None:
                    emcys.append(following)
                actual = (self.velocity_inc_s if self.measured_velocity_inc_s is None
                          else self.measured_velocity_inc_s)
                self.position_inc += actual * dt_s
            self._stepped_at_s = now
        for emcy in emcys:
            self._send_emcy(*emcy)

    def _check_following_error(self, dt_s: float) -> tuple[int, int] | None:
        window = self.params.following_error_window_inc_s
        if window <= 0.0 or self.state is not State.OPERATION_ENABLED:
            self._following_error_s = 0.0
            return None
        actual = (self.velocity_inc_s if self.measured_velocity_inc_s is None
                  else self.measured_velocity_inc_s)
        if abs(self.reference_inc_s - actual) <= window:
            self._following_error_s = 0.0
            return None
        self._following_error_s += dt_s
        if self._following_error_s < self.params.following_error_time_s:
            return None
        kind = FaultKind.FOLLOWING_ERROR
        self.active_fault = kind
        self.error_code, self.error_register = kind.code, kind.register
        self.state = State.FAULT_REACTION_ACTIVE
        self._following_error_s = 0.0
        return kind.code, kind.register

    def close(self) -> None:
        """Stop the heartbeat and detach from the network."""
        self.node.nmt.stop_heartbeat()
        self.network.unsubscribe(0, self._on_nmt)
        self.network.unsubscribe(0x80, self._on_sync)
        if self._master_id:
            self.network.unsubscribe(0x700 + self._master_id, self._on_master_heartbeat)

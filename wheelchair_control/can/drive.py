"""
A CiA 402 velocity drive behind canopen's ``RemoteNode``.

:class:`Cia402Drive` owns one drive on a :class:`canopen.Network`:

- :meth:`Cia402Drive.configure` (blocking, SDO; call it outside control loops): NMT reset of
  communication and boot-up, identity and encoder checks, heartbeat producer (0x1017) and consumer
  of the master's heartbeat (0x1016), quick stop and abort-connection options, mode of operation,
  profile ramps, PDO mapping (RPDO1: controlword + target, its event timer the deadline of the
  command stream; TPDO1: statusword + position actual, TPDO2: velocity actual + mode display +
  torque actual, all synchronous), then NMT start.
- Non-blocking run-time API: :meth:`request_state` sets the wanted CiA 402 state,
  :meth:`send_setpoint` sends one RPDO whose controlword walks the state machine one transition
  towards it.  One call per SYNC period.
- Feedback (TPDOs, heartbeats, EMCYs) arrives on canopen's notifier thread; it is stored under a
  lock and posted as events on a queue, and ``wakeup()`` is called so that an executor can drain
  the queue without polling.  No callback of this class blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import logging
import queue
import threading
import time
from typing import Callable, Union

import can
import canopen
from canopen.pdo import PdoMap
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from wheelchair_control.can import od
from wheelchair_control.can.cia402 import (Controlword, decode_statusword, Mode,
                                           next_controlword, State)
from wheelchair_control.can.emcy import EmcyEvent
from wheelchair_control.can.errors import BusError, DriveConfigError, DriveTimeoutError
from wheelchair_control.core.errors import ConfigError

logger = logging.getLogger(__name__)

#: Time for a drive to send its boot-up message after an NMT reset [s].
BOOT_TIMEOUT_S = 2.0
#: Time for one SDO answer [s] (canopen's default is 0.3 s and 1 retry).
SDO_TIMEOUT_S = 0.5
#: NMT command codes (CiA 301).
NMT_START = 0x01
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_COMMUNICATION = 0x82
#: NMT state code of a boot-up message.
NMT_BOOTUP = 0x00
NMT_OPERATIONAL = 0x05
#: Largest RPDO event timer (0x1400:5 is UNSIGNED16) [ms].
RPDO_TIMEOUT_MAX_MS = 0xFFFF


@dataclass(frozen=True)
class DriveConfig:
    """
    Configuration written to one drive at configure time.

    Attributes
    ----------
    node_id:
        CANopen node id of the drive (1-127).
    name:
        Name used in logs and diagnostics (``'left'``, ``'right'``).
    mode:
        Mode of operation (0x6060).
    master_node_id:
        Node id whose heartbeat the drive consumes (the bridge).
    master_heartbeat_timeout_ms:
        Consumer time of the master's heartbeat on the drive (0x1016) [ms]; the drive stops by
        itself (0x6007) when it expires.
    heartbeat_period_ms:
        The drive's own heartbeat period (0x1017) [ms].
    profile_acceleration_inc_s2, profile_deceleration_inc_s2, quick_stop_deceleration_inc_s2:
        Ramps of profile velocity mode and of quick stop (0x6083, 0x6084, 0x6085) [inc/s^2].
    encoder_counts_per_rev:
        Expected encoder resolution [inc/rev]; configure fails if 0x608F disagrees.
    rpdo_timeout_ms:
        RPDO1 event timer (0x1400:5) [ms]: CiA 301 deadline monitoring of the command stream.
        When no RPDO1 came for this long the drive reacts as on a lost connection (0x6007)
        and sends EMCY 0x8250, so it stops by itself when the bridge stops sending setpoints,
        even while its heartbeat goes on.  1 to 65535; 0 (off) is refused.
    quick_stop_option:
        0x605A; 6 = stop on the quick-stop ramp and stay in Quick Stop Active.
    abort_connection_option:
        0x6007 on a lost connection (master heartbeat, RPDO deadline, NMT stop);
        1 = fault (the default: the drive stops on its fault reaction and stays in Fault
        until a fault reset, so late or stale RPDOs with Enable Operation cannot take it out
        of its stop, as they could from Quick Stop Active with 0x605A 5-8: issue 15's search),
        3 = quick stop.

    Raises
    ------
    ConfigError
        ``rpdo_timeout_ms`` is out of range (0 would switch the supervision off).

    """

    node_id: int
    name: str
    mode: Mode
    master_node_id: int
    master_heartbeat_timeout_ms: int
    heartbeat_period_ms: int
    profile_acceleration_inc_s2: int
    profile_deceleration_inc_s2: int
    quick_stop_deceleration_inc_s2: int
    encoder_counts_per_rev: int
    rpdo_timeout_ms: int
    quick_stop_option: int = 6
    abort_connection_option: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.rpdo_timeout_ms <= RPDO_TIMEOUT_MAX_MS:
            raise ConfigError(f'drive {self.name}: rpdo_timeout_ms must be 1 to '
                              f'{RPDO_TIMEOUT_MAX_MS} ms (the RPDO deadline cannot be switched '
                              f'off), got {self.rpdo_timeout_ms!r}')


@dataclass(frozen=True)
class Feedback:
    """
    One SYNC period of drive feedback (TPDO1, with the latest TPDO2 values).

    Attributes
    ----------
    node_id:
        Drive node id.
    statusword:
        Raw 0x6041.
    state:
        Decoded CiA 402 state.
    position_inc:
        Position actual value 0x6064 [inc].
    velocity_inc_s:
        Velocity actual value 0x606C [inc/s] (from TPDO2, may be one period older).
    torque_permille:
        Torque actual 0x6077 [per mille of rated torque].
    mode_display:
        0x6061.
    bus_timestamp_s:
        Reception time of the TPDO1 frame on the bus clock [s].
    received_monotonic_s:
        ``time.monotonic()`` when the notifier thread handled it [s].

    """

    node_id: int
    statusword: int
    state: State
    position_inc: int
    velocity_inc_s: int
    torque_permille: int
    mode_display: int
    bus_timestamp_s: float
    received_monotonic_s: float


class HeartbeatEventKind(enum.Enum):
    """What a heartbeat frame told about a drive."""

    BOOTUP = 'boot-up'
    STATE_CHANGE = 'NMT state change'


@dataclass(frozen=True)
class HeartbeatEvent:
    """A drive rebooted or changed NMT state."""

    node_id: int
    kind: HeartbeatEventKind
    nmt_state: int
    received_monotonic_s: float


DriveEvent = Union[Feedback, EmcyEvent, HeartbeatEvent]


def nmt_state_name(code: int | None) -> str:
    """Return the name of an NMT state code (``'none'`` before the first heartbeat)."""
    if code is None:
        return 'none'
    return canopen.nmt.NMT_STATES.get(code, f'unknown ({code})')


def controlword_towards(state: State, target: State, fault_reset_pending: bool,
                        last_controlword: int) -> tuple[int, bool]:
    """
    Return the next controlword of a master towards ``target``, and whether a reset is pending.

    A pending fault reset, while the drive reports Fault (or nothing yet), sends the rising
    edge of bit 7 (:attr:`Controlword.FAULT_RESET`), then, the period after it, Disable Voltage
    (the edge falls) and the request is consumed; otherwise :func:`next_controlword` walks the
    state machine and the request is dropped.
    """
    if fault_reset_pending and state in (State.FAULT, State.UNKNOWN):
        if last_controlword & Controlword.FAULT_RESET:
            return Controlword.DISABLE_VOLTAGE, False
        return Controlword.FAULT_RESET, True
    return next_controlword(state, target), False


class Cia402Drive:
    """
    One CiA 402 drive on a canopen network.

    Parameters
    ----------
    network:
        A connected :class:`canopen.Network`.
    config:
        What to write at configure time.
    events:
        Queue that receives :data:`DriveEvent` objects from the notifier thread.
    wakeup:
        Called with each event after it is queued (e.g. to trigger a ROS guard condition); runs
        on the notifier thread, must be thread-safe and must not block.
    eds:
        Path of the EDS; the package's by default.

    """

    def __init__(self, network: canopen.Network, config: DriveConfig,
                 events: queue.SimpleQueue[DriveEvent] | None = None,
                 wakeup: Callable[[DriveEvent], None] | None = None,
                 eds: str | None = None) -> None:
        self.config = config
        self.network = network
        self.events: queue.SimpleQueue[DriveEvent] = events or queue.SimpleQueue()
        self._wakeup = wakeup or (lambda event: None)
        self.node = canopen.RemoteNode(config.node_id, str(eds or od.eds_path()))
        self.node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        network.add_node(self.node)
        self._lock = threading.Lock()
        self._target_state = State.SWITCH_ON_DISABLED
        self._fault_reset_pending = False
        self._feedback: Feedback | None = None
        self._velocity_inc_s = 0
        self._torque_permille = 0
        self._mode_display = 0
        self._nmt_state: int | None = None
        self._last_heartbeat_monotonic_s: float | None = None
        self._booted = threading.Event()
        self.last_emcy: EmcyEvent | None = None
        self.last_controlword = 0
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)
        self._rpdo: PdoMap = self.node.rpdo[1]
        self._target_index = (od.TARGET_TORQUE if config.mode is Mode.PROFILE_TORQUE
                              else od.TARGET_VELOCITY)

    # ---------------------------------------------------------------- configure (blocking)

    def configure(self, boot_timeout_s: float = BOOT_TIMEOUT_S) -> None:
        """
        Boot and configure the drive by NMT and SDO, then start it (NMT Operational).

        Blocking: up to ``boot_timeout_s`` plus one SDO timeout per object.

        Raises
        ------
        DriveTimeoutError
            No boot-up message, or an SDO timed out.
        DriveConfigError
            The device is not a CiA 402 drive, its encoder resolution differs from the
            configuration, or it refused an object.

        """
        cfg = self.config
        self._booted.clear()
        try:
            self.node.nmt.send_command(NMT_RESET_COMMUNICATION)
        except can.CanError as err:
            raise BusError(f'drive {cfg.name}: cannot send NMT reset: {err}') from err
        if not self._booted.wait(boot_timeout_s):
            raise DriveTimeoutError(f'drive {cfg.name} (node {cfg.node_id}) sent no boot-up '
                                    f'within {boot_timeout_s:g} s of an NMT reset')
        try:
            self._check_identity()
            sdo = self.node.sdo
            sdo[od.PRODUCER_HEARTBEAT].raw = cfg.heartbeat_period_ms
            sdo[od.CONSUMER_HEARTBEAT][1].raw = ((cfg.master_node_id << 16)
                                                 | cfg.master_heartbeat_timeout_ms)
            sdo[od.QUICK_STOP_OPTION].raw = cfg.quick_stop_option
            sdo[od.ABORT_CONNECTION_OPTION].raw = cfg.abort_connection_option
            sdo[od.CONTROLWORD].raw = Controlword.DISABLE_VOLTAGE
            sdo[od.MODES_OF_OPERATION].raw = int(cfg.mode)
            sdo[od.PROFILE_ACCELERATION].raw = cfg.profile_acceleration_inc_s2
            sdo[od.PROFILE_DECELERATION].raw = cfg.profile_deceleration_inc_s2
            sdo[od.QUICK_STOP_DECELERATION].raw = cfg.quick_stop_deceleration_inc_s2
            self._map_pdos()
        except SdoCommunicationError as err:
            raise DriveTimeoutError(f'drive {cfg.name} (node {cfg.node_id}): SDO timeout: '
                                    f'{err}') from err
        except SdoAbortedError as err:
            raise DriveConfigError(f'drive {cfg.name} (node {cfg.node_id}) refused a '
                                   f'configuration object: {err}') from err
        with self._lock:
            self._target_state = State.SWITCH_ON_DISABLED
            self._fault_reset_pending = False
        self.node.nmt.send_command(NMT_START)
        logger.info('drive %s (node %d) configured in mode %s', cfg.name, cfg.node_id,
                    cfg.mode.name)

    def _check_identity(self) -> None:
        cfg = self.config
        device_type = self.node.sdo[od.DEVICE_TYPE].raw
        if device_type & 0xFFFF != od.PROFILE_402:
            raise DriveConfigError(f'drive {cfg.name} (node {cfg.node_id}) is not a CiA 402 '
                                   f'device: device type 0x{device_type:08X}')
        supported = self.node.sdo[od.SUPPORTED_MODES].raw
        if not supported & (1 << (int(cfg.mode) - 1)):
            raise DriveConfigError(f'drive {cfg.name} (node {cfg.node_id}) does not support '
                                   f'mode {cfg.mode.name} (0x6502 = 0x{supported:08X})')
        increments = self.node.sdo[od.ENCODER_RESOLUTION][1].raw
        revolutions = self.node.sdo[od.ENCODER_RESOLUTION][2].raw
        if revolutions <= 0 or increments != cfg.encoder_counts_per_rev * revolutions:
            raise DriveConfigError(
                f'drive {cfg.name} (node {cfg.node_id}): encoder resolution 0x608F is '
                f'{increments} inc per {revolutions} rev, the parameter '
                f'geometry.encoder_counts_per_rev says {cfg.encoder_counts_per_rev}')

    def _map_pdos(self) -> None:
        node_id = self.config.node_id
        rpdo, tpdo = self.node.rpdo, self.node.tpdo
        layouts = (
            (rpdo[1], 0x200, (od.CONTROLWORD, self._target_index)),
            (rpdo[2], 0x300, ()),
            (tpdo[1], 0x180, (od.STATUSWORD, od.POSITION_ACTUAL)),
            (tpdo[2], 0x280, (od.VELOCITY_ACTUAL, od.MODES_DISPLAY, od.TORQUE_ACTUAL)),
        )
        for pdo_map, cob_base, objects in layouts:
            pdo_map.clear()
            for index in objects:
                pdo_map.add_variable(index)
            pdo_map.cob_id = cob_base + node_id
            pdo_map.trans_type = 1  # synchronous, every SYNC
            pdo_map.enabled = bool(objects)
            if pdo_map is rpdo[1]:
                # The deadline of the command stream: canopen's save() writes sub 5 of an RPDO
                # as of a TPDO; read back below, since a drive may clamp it.
                pdo_map.event_timer = self.config.rpdo_timeout_ms
            pdo_map.save()
        written = int(rpdo[1].com_record[5].raw)
        if written != self.config.rpdo_timeout_ms:
            raise DriveConfigError(
                f'drive {self.config.name} (node {node_id}): RPDO1 event timer 0x1400:5 reads '
                f'{written} ms after {self.config.rpdo_timeout_ms} ms was written')
        tpdo[1].add_callback(self._on_tpdo1)
        tpdo[2].add_callback(self._on_tpdo2)

    # ---------------------------------------------------------------- notifier-thread callbacks

    def _post(self, event: DriveEvent) -> None:
        self.events.put(event)
        self._wakeup(event)

    def _on_heartbeat(self, nmt_state: int) -> None:
        now = time.monotonic()
        with self._lock:
            previous = self._nmt_state
            self._nmt_state = nmt_state
            self._last_heartbeat_monotonic_s = now
        if nmt_state == NMT_BOOTUP:
            self._booted.set()
            self._post(HeartbeatEvent(self.config.node_id, HeartbeatEventKind.BOOTUP,
                                      nmt_state, now))
        elif previous is not None and previous != nmt_state:
            self._post(HeartbeatEvent(self.config.node_id, HeartbeatEventKind.STATE_CHANGE,
                                      nmt_state, now))

    def _on_emcy(self, error: canopen.emcy.EmcyError) -> None:
        event = EmcyEvent(node_id=self.config.node_id, code=error.code,
                          register=error.register, vendor_data=bytes(error.data),
                          timestamp_s=error.timestamp)
        self.last_emcy = event
        self._post(event)

    def _on_tpdo2(self, pdo_map: PdoMap) -> None:
        with self._lock:
            self._velocity_inc_s = int(pdo_map[od.VELOCITY_ACTUAL].raw)
            self._mode_display = int(pdo_map[od.MODES_DISPLAY].raw)
            self._torque_permille = int(pdo_map[od.TORQUE_ACTUAL].raw)

    def _on_tpdo1(self, pdo_map: PdoMap) -> None:
        now = time.monotonic()
        statusword = int(pdo_map[od.STATUSWORD].raw)
        position = int(pdo_map[od.POSITION_ACTUAL].raw)
        with self._lock:
            feedback = Feedback(self.config.node_id, statusword, decode_statusword(statusword),
                                position, self._velocity_inc_s, self._torque_permille,
                                self._mode_display, float(pdo_map.timestamp or 0.0), now)
            self._feedback = feedback
        self._post(feedback)

    # ---------------------------------------------------------------- run time (non-blocking)

    @property
    def feedback(self) -> Feedback | None:
        """Return the latest TPDO1 feedback, or None before the first one."""
        with self._lock:
            return self._feedback

    @property
    def state(self) -> State:
        """Return the CiA 402 state of the latest feedback (UNKNOWN before any)."""
        feedback = self.feedback
        return feedback.state if feedback else State.UNKNOWN

    @property
    def nmt_state(self) -> str:
        """Return the NMT state of the latest heartbeat by name."""
        with self._lock:
            return nmt_state_name(self._nmt_state)

    @property
    def target_state(self) -> State:
        """Return the CiA 402 state that :meth:`send_setpoint` walks towards."""
        with self._lock:
            return self._target_state

    def heartbeat_age_s(self, now_monotonic_s: float | None = None) -> float:
        """Return the time since the last heartbeat [s] (inf before the first)."""
        with self._lock:
            last = self._last_heartbeat_monotonic_s
        if last is None:
            return float('inf')
        return (time.monotonic() if now_monotonic_s is None else now_monotonic_s) - last

    def request_state(self, target: State) -> None:
        """Set the state that the next controlwords walk towards (see :func:`next_controlword`)."""
        with self._lock:
            self._target_state = target

    def request_fault_reset(self) -> None:
        """Send a fault-reset edge (bit 7) with the next RPDO."""
        with self._lock:
            self._fault_reset_pending = True

    def next_controlword(self) -> int:
        """Return the controlword that the next RPDO carries (consumes a fault-reset request)."""
        with self._lock:
            state = self._feedback.state if self._feedback else State.UNKNOWN
            controlword, self._fault_reset_pending = controlword_towards(
                state, self._target_state, self._fault_reset_pending, self.last_controlword)
            return controlword

    def send_setpoint(self, target: int) -> int:
        """
        Send RPDO1: the next controlword and ``target`` (0x60FF [inc/s] or 0x6071 [per mille]).

        Returns
        -------
        int
            The controlword sent.

        Raises
        ------
        BusError
            The frame could not be sent (bus closed, bus-off, transmit buffer full).

        """
        controlword = self.next_controlword()
        if self._target_index == od.TARGET_TORQUE:
            target = max(-32768, min(32767, int(target)))
        else:
            target = max(-(1 << 31), min((1 << 31) - 1, int(target)))
        rpdo = self._rpdo
        rpdo[od.CONTROLWORD].raw = controlword
        rpdo[self._target_index].raw = target
        try:
            rpdo.transmit()
        except (can.CanError, RuntimeError) as err:
            raise BusError(f'drive {self.config.name}: RPDO not sent: {err}') from err
        self.last_controlword = controlword
        return controlword

    def start(self) -> None:
        """Send NMT Start (Operational: PDOs flow); configure() ends with it."""
        try:
            self.node.nmt.send_command(NMT_START)
        except (can.CanError, RuntimeError) as err:
            raise BusError(f'drive {self.config.name}: NMT command not sent: {err}') from err

    def enter_pre_operational(self) -> None:
        """Send NMT Pre-operational (PDOs stop; used on clean shutdown)."""
        try:
            self.node.nmt.send_command(NMT_PRE_OPERATIONAL)
        except (can.CanError, RuntimeError) as err:
            raise BusError(f'drive {self.config.name}: NMT command not sent: {err}') from err

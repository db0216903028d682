"""
The CAN side of the chain: frames, the bus, the drives' shells and the bridge's ports.

Frames are decoded values (no byte packing: the chain tests the protocol's behaviour, the byte
layout is :mod:`wheelchair_control.can.drive`'s and canopen's, tested on python-can's virtual
bus).  Each frame travels on one named stream of :class:`CanBus` (``sync``, ``rpdo.left``,
``tpdo.right``, ``heartbeat.left``, ``master_heartbeat``, ``emcy.right`` ...), so that a fault
can filter one stream (:mod:`~wheelchair_control.chain.streams`), or every frame (``bus``).

Drive side: :class:`ChainDrive` is the shell of one
:class:`~wheelchair_control.can.drive_model.DriveModel` (the drive :class:`SimDrive` runs too):
its object dictionary (:class:`~wheelchair_control.can.drive_model.ObjectValues`, written by
:meth:`ChainDrive.configure` as :meth:`Cia402Drive.configure
<wheelchair_control.can.drive.Cia402Drive.configure>` writes it by SDO), its heartbeat producer,
its frames in and out.  Master side: :class:`ChainDrivePort` and :class:`ChainMaster` implement
:class:`~wheelchair_control.can.bridge_core.DrivePort` and
:class:`~wheelchair_control.can.bridge_core.MasterPort` as :class:`Cia402Drive` and
:class:`~wheelchair_control.can.master.CanMaster` do: one controlword per RPDO walked by
:func:`~wheelchair_control.can.drive.controlword_towards`, feedback from TPDO1 with the latest
TPDO2 values, heartbeat events on boot-up and NMT state changes, the master heartbeat on its
grid.  Both sides time every frame on their own monotonic clock.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from wheelchair_control.can import od as objects
from wheelchair_control.can.cia402 import decode_statusword, Mode, State
from wheelchair_control.can.drive import (controlword_towards, DriveConfig, DriveEvent,
                                          Feedback, HeartbeatEvent, HeartbeatEventKind,
                                          NMT_BOOTUP)
from wheelchair_control.can.drive_model import (DriveModel, EmcyOut, HeartbeatProducer,
                                                NMT_OPERATIONAL, ObjectValues, SimDriveParams)
from wheelchair_control.can.emcy import EmcyEvent
from wheelchair_control.can.errors import BusError
from wheelchair_control.can.units import DriveGeometry
from wheelchair_control.chain.clocks import ComponentClock
from wheelchair_control.chain.streams import Stream, StreamFilter

#: Frame kinds.
SYNC, RPDO, TPDO1, TPDO2, EMCY, HEARTBEAT, MASTER_HEARTBEAT, NMT = (
    'sync', 'rpdo', 'tpdo1', 'tpdo2', 'emcy', 'heartbeat', 'master_heartbeat', 'nmt')
#: The NMT state the master's heartbeat reports (Operational).
MASTER_NMT_STATE = NMT_OPERATIONAL
#: Tolerance of the heartbeat grid (as :mod:`wheelchair_control.can.master`) [s].
HEARTBEAT_DUE_TOLERANCE_S = 1e-4
#: EMCY code of the ``emcy`` fault: DC link over-voltage (the campaign's).
EMCY_FAULT_CODE = 0x3210


@dataclass(frozen=True, slots=True)
class Frame:
    """
    One CAN frame, decoded.

    Attributes
    ----------
    kind:
        One of the frame kinds of this module.
    node_id:
        The drive it is from or for (0: broadcast, SYNC, the master's heartbeat).
    data:
        Its values: RPDO (controlword, target); TPDO1 (statusword, position); TPDO2
        (velocity, mode display, torque); EMCY (code, register); heartbeats (NMT state); NMT
        (command).

    """

    kind: str
    node_id: int
    data: tuple[int, ...]


def stream_name(frame: Frame, sides: dict[int, str]) -> str:
    """Return the name of the stream a frame travels on."""
    kind = frame.kind
    if kind in (SYNC, MASTER_HEARTBEAT, NMT):
        return kind
    side = sides.get(frame.node_id, str(frame.node_id))
    if kind in (TPDO1, TPDO2):
        return f'tpdo.{side}'
    return f'{kind}.{side}'


class CanBus:
    """
    The bus: every frame on its stream, delivered in the order sent (module docstring).

    Parameters
    ----------
    sides:
        Node id -> ``'left'``/``'right'`` (for the stream names).

    """

    def __init__(self, sides: dict[int, str]) -> None:
        self.sides = sides
        names = ['sync', 'master_heartbeat', 'nmt']
        for side in sides.values():
            names += [f'rpdo.{side}', f'tpdo.{side}', f'heartbeat.{side}', f'emcy.{side}']
        self.streams = {name: Stream(name) for name in names}
        #: One stream for delivery order; the per-stream filters act on it by name.
        self._wire = Stream('wire')
        #: The wire's delivery queue (the loop peeks at it before asking for frames).
        self.wire_heap = self._wire._heap
        self._filters: dict[str, list[StreamFilter]] = {}
        self.error_frames = 0
        self.frames = 0

    def add_filter(self, target: str, flt: StreamFilter) -> None:
        """Put a filter on the stream ``target`` (``bus``: every stream)."""
        self._filters.setdefault(target, []).append(flt)
        self._wire.filters = [f for fs in self._filters.values() for f in fs]

    def send(self, frame: Frame, now_ns: int) -> None:
        """Put ``frame`` on the wire at ``now_ns`` (through the filters of its stream)."""
        self.frames += 1
        if not self._filters:
            self._wire._push(now_ns + self._wire.latency_ns, frame)
            return
        name = stream_name(frame, self.sides)
        wanted = self._filters.get(name, []) + self._filters.get('bus', [])
        wire = self._wire
        wire.filters = wanted
        before = wire.lost
        wire.send(frame, now_ns)
        if wire.lost > before and any(f.mode == 'corrupt' and f.active(now_ns)
                                      for f in wanted):
            self.error_frames += 1

    def release_ended(self, now_ns: int) -> None:
        """Deliver what ended filters hold."""
        if self._filters:
            self._wire.filters = [f for fs in self._filters.values() for f in fs]
            self._wire.release_ended(now_ns)

    def due(self, now_ns: int) -> list[Frame]:
        """Return the frames to deliver at ``now_ns``, in order."""
        return self._wire.due(now_ns)


# ------------------------------------------------------------------------------ drive side

class ChainDrive:
    """
    The drive-side shell of one :class:`DriveModel` (module docstring).

    Parameters
    ----------
    node_id:
        CANopen node id.
    params:
        Motor and loop parameters.
    clock:
        The drive's clock (its monotonic reading times every frame).
    geometry:
        The chair's drive train: the drive's stored encoder resolution and gear ratio.

    """

    def __init__(self, node_id: int, params: SimDriveParams, clock: ComponentClock,
                 geometry: DriveGeometry) -> None:
        self.node_id = node_id
        self.clock = clock
        gear = geometry.gear_ratio
        nonvolatile = {(objects.ENCODER_RESOLUTION, 1): geometry.encoder_counts_per_rev,
                       (objects.ENCODER_RESOLUTION, 2): 1}
        if float(gear).is_integer():
            nonvolatile.update({(objects.GEAR_RATIO, 1): int(gear), (objects.GEAR_RATIO, 2): 1})
        else:  # 0x6091 is a ratio of integers
            nonvolatile.update({(objects.GEAR_RATIO, 1): int(round(gear * 1000)),
                                (objects.GEAR_RATIO, 2): 1000})
        self.objects = ObjectValues(nonvolatile)
        self.model = DriveModel(params, self.objects)
        self.producer = HeartbeatProducer()
        self.pdo_mapped = False
        self.model.boot()
        self._counts = self.model.sign / self.model.counts_per_wheel_rad

    def configure(self, config: DriveConfig) -> list[Frame]:
        """
        Write what the master writes by SDO at configure, then NMT start (no frames timed).

        Mirrors :meth:`Cia402Drive.configure <wheelchair_control.can.drive.Cia402Drive
        .configure>`: heartbeat producer, consumer of the master's heartbeat, quick stop and
        abort-connection options, Disable Voltage, mode, ramps, RPDO1 event timer, PDO mapping.
        """
        write = self.objects.write
        model = self.model
        now = self.clock.mono_s
        write(objects.PRODUCER_HEARTBEAT, 0, config.heartbeat_period_ms)
        self.producer.restart(now)
        consumer = (config.master_node_id << 16) | config.master_heartbeat_timeout_ms
        write(objects.CONSUMER_HEARTBEAT, 1, consumer)
        model.configure_consumer(consumer)
        write(objects.QUICK_STOP_OPTION, 0, config.quick_stop_option)
        write(objects.ABORT_CONNECTION_OPTION, 0, config.abort_connection_option)
        model.apply_controlword(0)
        write(objects.MODES_OF_OPERATION, 0, int(config.mode))
        write(objects.PROFILE_ACCELERATION, 0, config.profile_acceleration_inc_s2)
        write(objects.PROFILE_DECELERATION, 0, config.profile_deceleration_inc_s2)
        write(objects.QUICK_STOP_DECELERATION, 0, config.quick_stop_deceleration_inc_s2)
        write(objects.RPDO1_COMMUNICATION, objects.PDO_EVENT_TIMER, config.rpdo_timeout_ms)
        model.event_timer_written()
        self.pdo_mapped = True
        self.target_index = (objects.TARGET_TORQUE if config.mode is Mode.PROFILE_TORQUE
                             else objects.TARGET_VELOCITY)
        model.on_nmt_command(0x01)
        model.objects_changed()
        self._counts = model.sign / model.counts_per_wheel_rad
        return self._emcys()

    def _emcys(self) -> list[Frame]:
        out: list[EmcyOut] = self.model.take_outbox()
        return [Frame(EMCY, self.node_id, (e.code, e.register)) for e in out]

    def on_frame(self, frame: Frame, master_id: int) -> list[Frame]:
        """Take one frame off the bus; return the frames the drive sends in answer."""
        model = self.model
        now = self.clock.mono_s
        kind = frame.kind
        if kind == SYNC:
            values = model.on_sync(now)
            out = self._emcys()
            if values is not None and self.pdo_mapped:
                out.append(Frame(TPDO1, self.node_id, (values[objects.STATUSWORD],
                                                       values[objects.POSITION_ACTUAL])))
                out.append(Frame(TPDO2, self.node_id, (values[objects.VELOCITY_ACTUAL],
                                                       values[objects.MODES_DISPLAY],
                                                       values[objects.TORQUE_ACTUAL])))
            return out
        if kind == RPDO:
            if frame.node_id == self.node_id and self.pdo_mapped:
                model.on_rpdo({objects.CONTROLWORD: frame.data[0],
                               self.target_index: frame.data[1]}, now)
            return []
        if kind == MASTER_HEARTBEAT:
            if model.master_id and model.master_id == master_id and model.master_timeout_s:
                model.on_master_heartbeat(now)
            return []
        if kind == NMT and frame.node_id in (0, self.node_id):
            model.on_nmt_command(frame.data[0])
            return self._emcys()
        return []

    def step(self, dt_s: float) -> list[Frame]:
        """Advance the physics by ``dt_s`` [s]; return EMCYs and a heartbeat when due."""
        model = self.model
        now = self.clock.mono_s
        model.step(dt_s, now)
        out = self._emcys() if model.outbox else []
        if self.producer.due(now, self.objects.values[(objects.PRODUCER_HEARTBEAT, 0)]):
            out.append(Frame(HEARTBEAT, self.node_id, (model.nmt_state,)))
        return out

    def reboot(self) -> list[Frame]:
        """Power-cycle mid-run: the boot-up frame; SDO settings and PDO mapping lost."""
        model = self.model
        model.power_cycle()
        self.objects.reset(application=True)
        model.objects_changed()
        model.reset_communication()
        model.boot()
        self.pdo_mapped = False
        self.producer.restart(self.clock.mono_s)
        return [Frame(HEARTBEAT, self.node_id, (NMT_BOOTUP,))]

    def send_emcy(self, code: int, register: int = 0x01) -> list[Frame]:
        """Send an EMCY and keep driving (a drive reporting an error it rides through)."""
        self.model.emcy_sent.append(code)
        return [Frame(EMCY, self.node_id, (code, register))]

    @property
    def wheel_speed_rad_s(self) -> float:
        """Return the wheel's speed [rad/s], positive forward."""
        return self.model.velocity_inc_s * self._counts


# ------------------------------------------------------------------------------ master side

class ChainMaster:
    """
    The bridge's bus master (:class:`~wheelchair_control.can.bridge_core.MasterPort`).

    Parameters
    ----------
    bus:
        The bus.
    master_node_id:
        Node id of the heartbeat it produces.
    heartbeat_period_s:
        Its heartbeat period [s] (armed at once, as the node does at configure).
    clock:
        The bridge's clock (sends are timed on the sim clock).

    """

    def __init__(self, bus: CanBus, master_node_id: int, heartbeat_period_s: float,
                 clock: ComponentClock) -> None:
        self.bus = bus
        self.master_node_id = master_node_id
        self.clock = clock
        self._period_s = heartbeat_period_s
        self._due_s: float | None = None
        self._armed = True
        self.bus_off_fault = False
        self.send_error_fault = False
        self.received = 0
        self.frames_sent = 0
        self.send_errors = 0

    @property
    def bus_off(self) -> bool:
        """Return True while the CAN controller is bus-off."""
        return self.bus_off_fault

    @property
    def heartbeat_running(self) -> bool:
        """Return True while the heartbeat is armed."""
        return self._armed

    @property
    def frames_received(self) -> int:
        """Return the frames received (for the bus load)."""
        return self.received

    def send(self, frame: Frame) -> None:
        """Send a frame, or raise :class:`BusError` (bus-off, send errors)."""
        if self.bus_off_fault or self.send_error_fault:
            self.send_errors += 1
            raise BusError('frame not sent: ' + ('bus-off' if self.bus_off_fault
                                                 else 'transmit error'))
        self.frames_sent += 1
        self.bus.send(frame, self.clock.sim.now_ns)

    def send_sync(self) -> None:
        """Send SYNC."""
        self.send(Frame(SYNC, 0, ()))

    def arm_heartbeat(self, period_s: float | None = None) -> None:
        """Arm the heartbeat again (``period_s`` [s]: the bridge's; a reconfigure, a recovery)."""
        if period_s is not None:
            self._period_s = float(period_s)
        self._armed = True
        self._due_s = None

    def tick_heartbeat(self, now_monotonic_s: float) -> bool:
        """Send the heartbeat if a period is due (as :meth:`CanMaster.tick_heartbeat`)."""
        if not self._armed:
            return False
        due = self._due_s
        if due is not None and now_monotonic_s < due - HEARTBEAT_DUE_TOLERANCE_S:
            return False
        try:
            self.send(Frame(MASTER_HEARTBEAT, 0, (MASTER_NMT_STATE,)))
        except BusError as err:
            self._armed = False
            raise BusError(f'master heartbeat not sent (heartbeat stopped): {err}') from err
        period = self._period_s
        if due is None or now_monotonic_s - due > period:
            self._due_s = now_monotonic_s + period
        else:
            self._due_s = due + period
        return True

    def stop_heartbeat(self) -> None:
        """Disarm the heartbeat."""
        self._armed = False


class ChainDrivePort:
    """
    The bridge's view of one drive (:class:`~wheelchair_control.can.bridge_core.DrivePort`).

    Parameters
    ----------
    config:
        The drive's configuration.
    master:
        The master that sends its RPDOs.
    clock:
        The bridge's clock: frames are timed on its monotonic reading.

    """

    def __init__(self, config: DriveConfig, master: ChainMaster, clock: ComponentClock) -> None:
        self.config = config
        self.master = master
        self.clock = clock
        self._target_state = State.SWITCH_ON_DISABLED
        self._fault_reset_pending = False
        self._feedback: Feedback | None = None
        self._tpdo2 = (0, 0, 0)
        self._nmt_state: int | None = None
        self._last_heartbeat_s: float | None = None
        self.last_emcy: EmcyEvent | None = None
        self.last_controlword = 0
        self._torque = config.mode is Mode.PROFILE_TORQUE

    @property
    def state(self) -> State:
        """Return the CiA 402 state of the latest feedback (UNKNOWN before any)."""
        feedback = self._feedback
        return feedback.state if feedback else State.UNKNOWN

    @property
    def feedback(self) -> Feedback | None:
        """Return the latest feedback."""
        return self._feedback

    @property
    def target_state(self) -> State:
        """Return the state the controlwords walk towards."""
        return self._target_state

    def heartbeat_age_s(self, now_monotonic_s: float | None = None) -> float:
        """Return the time since the last heartbeat [s] (inf before the first)."""
        if self._last_heartbeat_s is None:
            return math.inf
        now = self.clock.mono_s if now_monotonic_s is None else now_monotonic_s
        return now - self._last_heartbeat_s

    def request_state(self, target: State) -> None:
        """Set the state the next controlwords walk towards."""
        self._target_state = target

    def request_fault_reset(self) -> None:
        """Send a fault-reset edge with the next RPDO."""
        self._fault_reset_pending = True

    def send_setpoint(self, target: int) -> int:
        """Send RPDO1 (the next controlword and ``target``); return the controlword."""
        controlword, self._fault_reset_pending = controlword_towards(
            self.state, self._target_state, self._fault_reset_pending, self.last_controlword)
        if self._torque:
            target = max(-32768, min(32767, int(target)))
        else:
            target = max(-(1 << 31), min((1 << 31) - 1, int(target)))
        self.master.send(Frame(RPDO, self.config.node_id, (controlword, target)))
        self.last_controlword = controlword
        return controlword

    def on_frame(self, frame: Frame) -> DriveEvent | None:
        """Take a frame from this drive; return the event it makes (as ``Cia402Drive``)."""
        now = self.clock.mono_s
        kind = frame.kind
        if kind == TPDO2:
            self._tpdo2 = (frame.data[0], frame.data[1], frame.data[2])
            return None
        if kind == TPDO1:
            statusword, position = frame.data
            velocity, mode, torque = self._tpdo2
            feedback = Feedback(self.config.node_id, statusword, decode_statusword(statusword),
                                position, velocity, torque, mode, now, now)
            self._feedback = feedback
            return feedback
        if kind == EMCY:
            event = EmcyEvent(node_id=self.config.node_id, code=frame.data[0],
                              register=frame.data[1], vendor_data=bytes(5), timestamp_s=now)
            self.last_emcy = event
            return event
        if kind == HEARTBEAT:
            nmt_state = frame.data[0]
            previous = self._nmt_state
            self._nmt_state = nmt_state
            self._last_heartbeat_s = now
            if nmt_state == NMT_BOOTUP:
                return HeartbeatEvent(self.config.node_id, HeartbeatEventKind.BOOTUP,
                                      nmt_state, now)
            if previous is not None and previous != nmt_state:
                return HeartbeatEvent(self.config.node_id, HeartbeatEventKind.STATE_CHANGE,
                                      nmt_state, now)
        return None


__all__ = ['CanBus', 'ChainDrive', 'ChainDrivePort', 'ChainMaster', 'EMCY_FAULT_CODE', 'Frame',
           'stream_name']

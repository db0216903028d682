"""
A simulated CiA 402 velocity drive on canopen's ``LocalNode``.

The drive answers SDO from this package's EDS, follows NMT commands (with boot-up after a reset),
produces its heartbeat (0x1017) and consumes the master's (0x1016), runs the CiA 402 power state
machine from the controlword of its RPDO, and answers each SYNC with its TPDOs, as the mapping that
the master wrote by SDO says.

Everything the drive *does* (state machine, motion, supervision of the master, the values of its
TPDOs) is :class:`~wheelchair_control.can.drive_model.DriveModel`, a canopen-free class that the
deterministic chain simulator (:mod:`wheelchair_control.chain`) runs too; :class:`SimDrive` is
the canopen shell around it: the object dictionary (SDO writes over the EDS defaults, stored
settings), NMT and the boot-up frame, canopen's heartbeat producer, the PDO mapping and the
transmission of TPDOs and EMCYs.  Its attributes (``state``, ``velocity_inc_s``, ``emcy_sent``
...) are the model's.

Motion, in drive units (encoder increments [inc] of the motor): see the model; a velocity
reference per mode, a first-order velocity loop, the encoder position.  :meth:`SimDrive.step`
advances the motion by an explicit ``dt``; a physics thread or a platform model calls it.  A
platform model reads :attr:`SimDrive.wheel_speed_rad_s` (what the drive drives) and may impose
what the wheel actually does with :meth:`SimDrive.set_measured_wheel_speed`.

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

import logging
import struct
import threading
import time
from typing import Any, Callable

import canopen
from canopen.sdo import SdoVariable

from wheelchair_control.can import od as objects
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.drive_model import (DisableKind, DriveModel, EMCY_ERROR_RESET,
                                                EMCY_HEARTBEAT_LOST, EMCY_RPDO_TIMEOUT,
                                                FaultKind, SimDriveParams)

logger = logging.getLogger(__name__)

#: NMT command codes handled by the simulated drive (CiA 301).
_NMT_START, _NMT_STOP, _NMT_PRE_OP, _NMT_RESET_NODE, _NMT_RESET_COMM = 0x01, 0x02, 0x80, 0x81, 0x82

#: Objects whose value is the simulation's live state, not a stored parameter.
_LIVE_OBJECTS = frozenset((objects.STATUSWORD, objects.POSITION_ACTUAL, objects.VELOCITY_ACTUAL,
                           objects.MODES_DISPLAY, objects.TORQUE_ACTUAL, objects.ERROR_CODE,
                           objects.ERROR_REGISTER, objects.CONTROLWORD))


def _delegated(name: str, doc: str) -> property:
    """Return a property that reads and writes the model's attribute ``name``."""
    def get(self: SimDrive) -> Any:
        return getattr(self.model, name)

    def put(self: SimDrive, value: Any) -> None:
        setattr(self.model, name, value)

    return property(get, put, doc=doc)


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

    state = _delegated('state', 'The CiA 402 state.')
    controlword = _delegated('controlword', 'The last controlword received.')
    target_velocity_inc_s = _delegated('target_velocity_inc_s', 'Target velocity [inc/s].')
    target_torque_permille = _delegated('target_torque_permille', 'Target torque [1/1000].')
    reference_inc_s = _delegated('reference_inc_s', 'Velocity loop reference [inc/s].')
    velocity_inc_s = _delegated('velocity_inc_s', 'Velocity actual [inc/s].')
    position_inc = _delegated('position_inc', 'Encoder position, unwrapped [inc].')
    measured_velocity_inc_s = _delegated('measured_velocity_inc_s',
                                         'Velocity imposed by a platform model [inc/s].')
    error_code = _delegated('error_code', 'Error code 0x603F.')
    error_register = _delegated('error_register', 'Error register 0x1001.')
    active_fault = _delegated('active_fault', 'The injected fault, if any.')
    persistent_fault = _delegated('persistent_fault', 'A fault reset does not clear it.')
    heartbeat_lost = _delegated('heartbeat_lost', "The master's heartbeat was found lost.")
    rpdo_timed_out = _delegated('rpdo_timed_out', 'RPDO1 missed its deadline (0x1400:5).')
    emcy_sent = _delegated('emcy_sent', 'EMCY codes sent.')
    rpdos_received = _delegated('rpdos_received', 'RPDO1 frames handled.')
    syncs_received = _delegated('syncs_received', 'SYNC frames handled.')
    master_heartbeats_received = _delegated('master_heartbeats_received',
                                            "The master's heartbeats handled.")
    disable_input = _delegated('disable_input', 'The held disable input, if any.')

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
        self._nonvolatile: dict[tuple[int, int], int] = {}
        self._cache: dict[tuple[int, int], int] = {}
        self.model = DriveModel(self.params, self._stored,
                                nmt_operational=lambda: self.node.nmt.state == 'OPERATIONAL')
        self._master_id = 0
        self.node.add_read_callback(self._on_sdo_read)
        self.node.add_write_callback(self._on_sdo_write)
        network.subscribe(0, self._on_nmt)
        network.subscribe(0x80, self._on_sync)
        self._boot()

    # ---------------------------------------------------------------- EMCY out

    def _flush(self) -> None:
        """Transmit the EMCYs the model queued (outside the lock)."""
        with self._lock:
            out = self.model.take_outbox()
        for emcy in out:
            try:
                if emcy.code == EMCY_ERROR_RESET:
                    self.node.emcy.reset()
                else:
                    self.node.emcy.send(emcy.code, emcy.register)
            except Exception as err:  # noqa: B902 - the simulated bus may be closing
                logger.warning('sim drive %d: EMCY 0x%04X not sent: %s', self.node_id,
                               emcy.code, err)

    # ---------------------------------------------------------------- NMT and communication

    def _boot(self) -> None:
        """Power-on or reset: boot-up frame, pre-operational, state machine to SOD."""
        with self._lock:
            self.model.boot()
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
                self.model.abort_connection()
        elif command == _NMT_START:
            with self._lock:  # the RPDO deadline starts again with the next RPDO1
                self.model.restart_rpdo_deadline()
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
            self.model.reset_communication()
            self._cache.clear()
            self.model.objects_changed()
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
            self.model.power_cycle()
        self._reset(application=True)

    def set_nonvolatile(self, index: int, subindex: int, value: int) -> None:
        """Set a stored setting of the drive (kept over resets and reboots, e.g. 0x608F)."""
        self.sdo_variable(index, subindex).raw = value
        self._nonvolatile[(index, subindex)] = int(value)
        with self._lock:
            self._cache[(index, subindex)] = int(value)
            self.model.objects_changed()

    @property
    def nmt_operational(self) -> bool:
        """Return True in NMT Operational (PDOs are processed)."""
        return self.node.nmt.state == 'OPERATIONAL'

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.model.on_master_heartbeat(self._clock())

    def _configure_consumer(self, value: int) -> None:
        if self._master_id:
            self.network.unsubscribe(0x700 + self._master_id, self._on_master_heartbeat)
        with self._lock:
            master_id, timeout_s = self.model.configure_consumer(value)
            self._master_id = master_id
        if master_id and timeout_s:
            self.network.subscribe(0x700 + master_id, self._on_master_heartbeat)

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        with self._lock:
            self._cache[(index, subindex)] = value
            self.model.objects_changed()
        if index == objects.CONSUMER_HEARTBEAT and subindex == 1:
            self._configure_consumer(int(value))
        elif index == objects.RPDO1_COMMUNICATION and subindex == objects.PDO_EVENT_TIMER:
            with self._lock:  # the deadline monitoring starts again with the next RPDO1
                self.model.event_timer_written()
        elif index == objects.CONTROLWORD:
            with self._lock:
                self.model.apply_controlword(int(value))
            self._flush()

    def _on_sdo_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index not in _LIVE_OBJECTS:
            return None
        with self._lock:
            model = self.model
            live = model.live_values(self._clock())
            live.update({objects.ERROR_CODE: model.error_code,
                         objects.ERROR_REGISTER: model.error_register,
                         objects.CONTROLWORD: model.controlword})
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
            return self.model.rpdo_timeout_s

    def _on_rpdo(self, pdo_map: Any) -> None:
        values = {var.index: int(var.raw) for var in pdo_map.map if var.length}
        with self._lock:
            self.model.on_rpdo(values, self._clock())

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            values = self.model.on_sync(self._clock())
            sync_count = self.model.sync_count
        self._flush()
        if values is None:
            return
        assert self.node.tpdo.map is not None
        for pdo_map in self.node.tpdo.map.values():
            if not pdo_map.enabled or not pdo_map.trans_type or pdo_map.trans_type > 240:
                continue
            if sync_count % pdo_map.trans_type:
                continue
            for var in pdo_map.map:
                if var.length and var.index in values:
                    var.raw = values[var.index]
            pdo_map.transmit()

    # ---------------------------------------------------------------- CiA 402 state machine

    @property
    def mode(self) -> int:
        """Return the mode of operation (0x6060)."""
        return self.model.mode

    @property
    def statusword(self) -> int:
        """Return the current state's statusword, object 0x6041."""
        return self.model.statusword

    @property
    def position_actual_inc(self) -> int:
        """Return the position actual value (0x6064) [inc], wrapped to int32."""
        return self.model.position_actual_inc

    @property
    def torque_actual_permille(self) -> int:
        """Return the torque actual (0x6077) [per mille]: the commanded torque in mode 4."""
        return self.model.torque_actual_permille

    # ---------------------------------------------------------------- faults

    def inject_fault(self, kind: FaultKind, persistent: bool = False) -> None:
        """
        Trip a fault: Fault Reaction Active (stop on the quick-stop ramp), EMCY, then Fault.

        With ``persistent`` a fault reset does not clear it (until :meth:`clear_fault`).
        """
        with self._lock:
            self.model.inject_fault(kind, persistent)
        self._flush()

    def send_emcy(self, code: int, register: int) -> None:
        """Send an EMCY (``code``, error ``register``) and carry on as before (no state change)."""
        with self._lock:
            self.model.send_emcy(code, register)
        self._flush()

    def clear_fault(self) -> None:
        """Let the next fault reset succeed."""
        with self._lock:
            self.model.clear_fault()

    def inject_disable(self, kind: DisableKind) -> None:
        """
        Take the drive out of Operation Enabled without a fault, and hold it there.

        See :meth:`DriveModel.inject_disable
        <wheelchair_control.can.drive_model.DriveModel.inject_disable>`.
        """
        with self._lock:
            self.model.inject_disable(kind)
        self._flush()

    def release_disable(self) -> None:
        """Release the held input; the drive stays where it is until the master enables it."""
        with self._lock:
            self.model.release_disable()

    # ---------------------------------------------------------------- motion

    @property
    def counts_per_wheel_rad(self) -> float:
        """Return encoder increments per wheel radian, from 0x608F and 0x6091 [inc/rad]."""
        return self.model.counts_per_wheel_rad

    @property
    def wheel_speed_rad_s(self) -> float:
        """Return the wheel speed that the drive produces [rad/s], positive forward."""
        with self._lock:
            return self.model.wheel_speed_rad_s

    @property
    def wheel_angle_rad(self) -> float:
        """Return the wheel angle [rad] from the (unwrapped) encoder position, positive forward."""
        with self._lock:
            return self.model.wheel_angle_rad

    def set_measured_wheel_speed(self, wheel_rad_s: float | None) -> None:
        """
        Impose the wheel speed that the encoder measures [rad/s] (a platform model's output).

        ``None`` returns to the drive's own velocity loop.
        """
        with self._lock:
            self.model.set_measured_wheel_speed(wheel_rad_s)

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
        with self._lock:
            self.model.step(dt_s, now)
        self._flush()

    def close(self) -> None:
        """Stop the heartbeat and detach from the network."""
        self.node.nmt.stop_heartbeat()
        self.network.unsubscribe(0, self._on_nmt)
        self.network.unsubscribe(0x80, self._on_sync)
        if self._master_id:
            self.network.unsubscribe(0x700 + self._master_id, self._on_master_heartbeat)


__all__ = ['DisableKind', 'EMCY_HEARTBEAT_LOST', 'EMCY_RPDO_TIMEOUT', 'FaultKind', 'SimDrive',
           'SimDriveParams', 'State']

"""
The CANopen master side of the bridge: bus, network, SYNC and the master's heartbeat.

:class:`CanMaster` opens a python-can bus (``socketcan`` on the chair, ``virtual`` in tests),
wraps it in a :class:`canopen.Network`, produces the master's heartbeat (so that the drives can
stop by themselves when it stops) and sends SYNC on demand (the bridge calls :meth:`send_sync`
once per control period, right after the RPDOs).  Error frames and the bus state are watched so
that the bridge can stop on bus-off.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import can
import canopen

from wheelchair_control.can.errors import BusError

logger = logging.getLogger(__name__)

#: NMT state byte of the master's heartbeat (Operational).
MASTER_NMT_STATE = 0x05
#: Time to stop the notifier thread on close [s].
NOTIFIER_STOP_TIMEOUT_S = 1.0
#: Longest blocking receive of the notifier thread [s] (bounds the time to close).
NOTIFIER_CYCLE_S = 0.1


class _BusMonitor(can.Listener):
    """Count frames and error frames; remember a bus-off (error class 0x40 of SocketCAN)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.frames = 0
        self.error_frames = 0
        self.bus_off = False

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            self.frames += 1  # one writer thread; read for statistics only
            return
        with self.lock:
            self.error_frames += 1
            # linux/can/error.h: CAN_ERR_BUSOFF is bit 0x40 of the error class in the CAN id.
            if msg.arbitration_id & 0x40:
                self.bus_off = True

    def on_error(self, exc: Exception) -> None:
        logger.error('CAN receive thread stopped: %s', exc)


class CanMaster:
    """
    Bus, canopen network, master heartbeat and SYNC.

    Parameters
    ----------
    interface, channel:
        python-can interface and channel (``'socketcan'``, ``'can0'``).
    bitrate:
        Bit rate [bit/s]; ignored by interfaces configured outside python-can (socketcan).
    master_node_id:
        Node id of the heartbeat this master produces (0x700 + id).
    bus_kwargs:
        Extra keyword arguments of :class:`can.Bus` (``receive_own_messages`` ...).
    """

    def __init__(self, interface: str, channel: str, bitrate: int, master_node_id: int,
                 **bus_kwargs: Any) -> None:
        self.interface = interface
        self.channel = channel
        self.master_node_id = master_node_id
        self._errors = _BusMonitor()
        self.frames_sent = 0
        self.send_errors = 0
        self._heartbeat_task: can.broadcastmanager.CyclicSendTaskABC | None = None
        try:
            kwargs = dict(bus_kwargs)
            if interface != 'socketcan':
                kwargs['bitrate'] = bitrate
            self.bus = can.Bus(interface=interface, channel=channel, **kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as err:
            raise BusError(f'cannot open CAN interface {interface!r} channel {channel!r}: '
                           f'{err}') from err
        self.network = canopen.Network(self.bus)
        self.network.NOTIFIER_SHUTDOWN_TIMEOUT = NOTIFIER_STOP_TIMEOUT_S
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        # canopen types its listener list narrowly; any can.Listener is accepted.
        self.network.listeners.append(self._errors)  # type: ignore[arg-type]
        self.network.connect()

    def start_heartbeat(self, period_s: float) -> None:
        """Start producing the master's heartbeat every ``period_s`` [s]."""
        self.stop_heartbeat()
        msg = can.Message(arbitration_id=0x700 + self.master_node_id,
                          data=[MASTER_NMT_STATE], is_extended_id=False)
        try:
            self._heartbeat_task = self.bus.send_periodic(msg, period_s)
        except can.CanError as err:
            raise BusError(f'cannot start the master heartbeat: {err}') from err

    def stop_heartbeat(self) -> None:
        """Stop the master's heartbeat (the drives then stop by themselves)."""
        if self._heartbeat_task is not None:
            self._heartbeat_task.stop()
            self._heartbeat_task = None

    @property
    def heartbeat_running(self) -> bool:
        """Return True while the master heartbeat is produced."""
        return self._heartbeat_task is not None

    def send_sync(self) -> None:
        """Send one SYNC frame; raise :class:`BusError` if it cannot be sent."""
        try:
            self.network.sync.transmit()
        except (can.CanError, RuntimeError) as err:
            self.send_errors += 1
            raise BusError(f'SYNC not sent: {err}') from err
        self.frames_sent += 1

    @property
    def frames_received(self) -> int:
        """Return the number of data frames received."""
        return self._errors.frames

    @property
    def error_frames(self) -> int:
        """Return the number of error frames received."""
        with self._errors.lock:
            return self._errors.error_frames

    @property
    def bus_off(self) -> bool:
        """Return True after a bus-off error frame, or when the driver reports ERROR state."""
        with self._errors.lock:
            if self._errors.bus_off:
                return True
        try:
            return self.bus.state is can.BusState.ERROR
        except (NotImplementedError, AttributeError, can.CanError):
            return False

    def close(self) -> None:
        """Stop the heartbeat and the notifier, and shut the bus down (idempotent)."""
        self.stop_heartbeat()
        if self.network.bus is None:
            return
        try:
            self.network.disconnect()
        except (can.CanError, RuntimeError, OSError) as err:
            logger.warning('closing CAN channel %s: %s', self.channel, err)
        finally:
            self.network.bus = None

"""
The CANopen master side of the bridge: bus, network, SYNC and the master's heartbeat.

:class:`CanMaster` opens a python-can bus (``socketcan`` on the chair, ``virtual`` in tests),
wraps it in a :class:`canopen.Network`, sends SYNC on demand (the bridge calls :meth:`send_sync`
once per control period, right after the RPDOs) and the master's heartbeat.  Error frames and the
bus state are watched so that the bridge can stop on bus-off.

The heartbeat is the drives' proof that the bridge's control loop runs: the drives consume it
(0x1016) and stop by themselves when it stops.  So it is produced by that loop and by nothing
else: :meth:`CanMaster.arm_heartbeat` sets the period, and the loop calls
:meth:`CanMaster.tick_heartbeat` once per control step, which sends the frame when a period is
due.  No kernel task (``send_periodic``, SocketCAN's broadcast manager) or thread sends it, so a
dead, deadlocked or hung loop, a killed process or a computer without power all stop it.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any
import warnings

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
#: A heartbeat is due this much before its instant [s]: the float rounding of a stepped clock
#: (10 ms steps summed), never a real loop's jitter.
HEARTBEAT_DUE_TOLERANCE_S = 1e-6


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
        self._heartbeat_armed = False
        self._heartbeat_period_s = 0.0
        self._heartbeat_due_s: float | None = None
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

    def arm_heartbeat(self, period_s: float) -> None:
        """
        Arm the master's heartbeat: from now on :meth:`tick_heartbeat` sends it every ``period_s``.

        Nothing is sent by this call or in the background; the first frame goes out at the next
        tick.  Arming again restarts the period and clears a stop after a send error.

        Parameters
        ----------
        period_s:
            Heartbeat period [s]; the drives' consumer time (0x1016) must be longer than the
            period plus one control period, since a frame goes out at the first tick at or after
            its instant.

        Raises
        ------
        ValueError
            ``period_s`` is not positive.

        """
        if not period_s > 0.0:
            raise ValueError(f'heartbeat period must be positive, got {period_s!r} s')
        self._heartbeat_period_s = float(period_s)
        self._heartbeat_due_s = None
        self._heartbeat_armed = True

    def tick_heartbeat(self, now_monotonic_s: float | None = None) -> bool:
        """
        Send the master's heartbeat (0x700 + id, NMT Operational) if a period is due.

        Call it from the control loop once per control step (next to :meth:`send_sync`): the
        heartbeat then lives exactly as long as the loop does.  The frames keep to a grid of
        ``period_s`` (no drift on a jittery loop); after a stall of more than a period one frame
        goes out and the grid restarts from it (no burst to catch up).

        Parameters
        ----------
        now_monotonic_s:
            The loop's time on a monotonic clock [s], ``time.monotonic()`` by default.

        Returns
        -------
        bool
            True when a frame was sent.

        Raises
        ------
        BusError
            The frame could not be sent; the heartbeat is stopped (:attr:`heartbeat_running`
            turns False) until :meth:`arm_heartbeat` is called again.

        """
        if not self._heartbeat_armed:
            return False
        now = time.monotonic() if now_monotonic_s is None else now_monotonic_s
        period = self._heartbeat_period_s
        due = self._heartbeat_due_s
        if due is not None and now < due - HEARTBEAT_DUE_TOLERANCE_S:
            return False
        try:
            self.network.send_message(0x700 + self.master_node_id, bytes([MASTER_NMT_STATE]))
        except (can.CanError, OSError, RuntimeError, AttributeError) as err:
            self.send_errors += 1
            self._heartbeat_armed = False
            raise BusError(f'master heartbeat not sent (heartbeat stopped): {err}') from err
        self.frames_sent += 1
        if due is None or now - due > period:
            self._heartbeat_due_s = now + period
        else:
            self._heartbeat_due_s = due + period
        return True

    def start_heartbeat(self, period_s: float) -> None:
        """
        Arm the heartbeat (deprecated name of :meth:`arm_heartbeat`).

        Unlike before, it sends nothing by itself: the control loop must call
        :meth:`tick_heartbeat`, else the drives stop.
        """
        warnings.warn('CanMaster.start_heartbeat is now arm_heartbeat: the frames come only from '
                      'tick_heartbeat, called by the control loop', DeprecationWarning,
                      stacklevel=2)
        self.arm_heartbeat(period_s)

    def stop_heartbeat(self) -> None:
        """Disarm the master's heartbeat: ticks send nothing (the drives then stop)."""
        self._heartbeat_armed = False

    @property
    def heartbeat_running(self) -> bool:
        """Return True while armed and not stopped (by :meth:`stop_heartbeat`, a send error)."""
        return self._heartbeat_armed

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
        """Disarm the heartbeat, stop the notifier and shut the bus down (idempotent)."""
        self.stop_heartbeat()
        if self.network.bus is None:
            return
        try:
            self.network.disconnect()
        except (can.CanError, RuntimeError, OSError) as err:
            logger.warning('closing CAN channel %s: %s', self.channel, err)
        finally:
            self.network.bus = None

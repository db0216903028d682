"""
Run simulated CiA 402 drives on a python-can bus: a library entry point and an executable.

:func:`start_sim_drives` builds one canopen network on its own bus connection, one
:class:`~wheelchair_control.can.sim_drive.SimDrive` per node id, and (unless a platform model
steps them itself) a physics thread that calls :meth:`SimDrive.step` at ``physics_rate_hz``.
It returns a :class:`SimDrivesHandle`; the same in-process set-up serves the tests, the
benchmark and a full-stack simulation.

Frame loss for fault injection: :meth:`SimDrivesHandle.set_frame_loss` drops, with a seeded
probability, frames that the drives receive (RPDO, SYNC, the master's heartbeat) and send
(TPDO, EMCY, their heartbeat).  SDO and NMT commands pass unless asked for, so that the master
can still configure the drives.  One decision per frame for all the drives of the handle (they
share one bus connection).

The executable ``sim_drives`` runs two drives until SIGINT::

    sim_drives --interface virtual --channel wheelchair --node-ids 1 2

``--serve PORT`` serves the bus to other processes on ``ws://127.0.0.1:PORT/`` (python-can's
``virtual`` bus is in-process only, and this kernel has no vcan): the chair's launch file then
runs against the simulated drives with ``can_interface:=remote can_channel:=ws://127.0.0.1:PORT/``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import logging
import random
import signal
import threading
import time
from typing import Any, Callable, Sequence

import can
import canopen

from wheelchair_control.can import od as objects
from wheelchair_control.can.errors import BusError
from wheelchair_control.can.sim_drive import SimDrive, SimDriveParams

logger = logging.getLogger(__name__)

#: Default rate of the physics thread [Hz].
PHYSICS_RATE_HZ = 500.0
#: Longest blocking receive of the notifier thread [s] (bounds the time to stop).
NOTIFIER_CYCLE_S = 0.1
#: Time to wait for the physics thread to stop [s].
THREAD_STOP_TIMEOUT_S = 2.0


def _configuration_frame(can_id: int) -> bool:
    """Return True for NMT commands (0x000) and SDO requests and responses (0x581-0x67F)."""
    return can_id == 0 or 0x580 < can_id < 0x680


class FrameLoss:
    """
    Seeded random loss of frames, one decision per frame and direction.

    Parameters
    ----------
    probability:
        Probability that a frame subject to loss is dropped [-], 0 to 1.
    seed:
        Seed of the two :class:`random.Random` streams (received and sent frames), so that the
        decisions for the same sequence of frames are the same in every run.
    receive, transmit:
        Drop frames that the drives receive / send.
    configuration:
        Drop NMT commands and SDO frames too (by default they pass: configuring must work).

    Attributes
    ----------
    received, received_dropped, sent, sent_dropped:
        Frames subject to loss in each direction, and how many of them were dropped.

    """

    def __init__(self, probability: float, seed: int = 0, *, receive: bool = True,
                 transmit: bool = True, configuration: bool = False) -> None:
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f'frame loss probability must be in [0, 1], got {probability!r}')
        self.probability = float(probability)
        self.seed = seed
        self.receive = receive
        self.transmit = transmit
        self.configuration = configuration
        self._rx = random.Random(f'{seed}-receive')
        self._tx = random.Random(f'{seed}-transmit')
        self._lock = threading.Lock()
        self.received = self.received_dropped = 0
        self.sent = self.sent_dropped = 0

    def _subject(self, can_id: int, direction: bool) -> bool:
        return direction and (self.configuration or not _configuration_frame(can_id))

    def drop_received(self, can_id: int) -> bool:
        """Return True when the received frame ``can_id`` is to be dropped (counted)."""
        if not self._subject(can_id, self.receive):
            return False
        with self._lock:
            self.received += 1
            dropped = self._rx.random() < self.probability
            self.received_dropped += dropped
        return dropped

    def drop_sent(self, can_id: int) -> bool:
        """Return True when the frame ``can_id`` about to be sent is to be dropped (counted)."""
        if not self._subject(can_id, self.transmit):
            return False
        with self._lock:
            self.sent += 1
            dropped = self._tx.random() < self.probability
            self.sent_dropped += dropped
        return dropped


class SimNetwork(canopen.Network):
    """
    The simulated drives' canopen network: frames pass through an optional :class:`FrameLoss`.

    Received frames are filtered before canopen dispatches them, sent ones before the bus, and
    the periodic heartbeats of the drives go through the same filter (a thread per heartbeat,
    named as python-can names its own).  :attr:`frames_handled` counts the received frames
    whose callbacks have run (dropped ones included), for tests that wait for the bus.
    """

    def __init__(self, bus: can.BusABC | None = None) -> None:
        super().__init__(bus)
        self.frame_loss: FrameLoss | None = None
        self.frames_handled = 0

    def notify(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """Dispatch a received frame unless it is lost."""
        loss = self.frame_loss
        if loss is None or not loss.drop_received(can_id):
            super().notify(can_id, data, timestamp)
        self.frames_handled += 1  # one notifier thread writes it

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        """Send a frame unless it is lost."""
        loss = self.frame_loss
        if loss is not None and loss.drop_sent(can_id):
            return
        super().send_message(can_id, data, remote)

    def send_periodic(self, can_id: int, data: bytes, period: float,
                      remote: bool = False) -> canopen.network.PeriodicMessageTask:
        """Start a periodic frame whose every transmission may be lost."""
        return _LossyPeriodicTask(self, can_id, data, period, remote)

    def send_lossy(self, msg: can.Message) -> None:
        """Send ``msg`` on the bus unless it is lost (the periodic tasks' transmit)."""
        loss = self.frame_loss
        if loss is not None and loss.drop_sent(msg.arbitration_id):
            return
        if self.bus is None:
            raise RuntimeError('not connected to a CAN bus')
        self.bus.send(msg)


class _LossyPeriodicTask(canopen.network.PeriodicMessageTask):
    """canopen's periodic task on a python-can thread that sends through the loss filter."""

    def __init__(self, network: SimNetwork, can_id: int, data: bytes, period: float,
                 remote: bool) -> None:
        self._network = network
        super().__init__(can_id, data, period, network.bus, remote)

    def _start(self) -> None:
        self._task = can.broadcastmanager.ThreadBasedCyclicSendTask(
            self, self._network.send_lock, self.msg, self.period)

    def send(self, msg: can.Message) -> None:
        """Send one transmission (called by the python-can thread under the send lock)."""
        self._network.send_lossy(msg)


@dataclass
class SimDrivesHandle:
    """
    Running simulated drives.

    Attributes
    ----------
    network:
        The simulator's canopen network (its own bus connection).
    drives:
        The drives by node id, in the order given.

    """

    network: canopen.Network
    drives: dict[int, SimDrive]
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _last_step_s: float | None = None

    def set_frame_loss(self, probability: float, seed: int = 0, *, receive: bool = True,
                       transmit: bool = True, configuration: bool = False) -> FrameLoss | None:
        """
        Drop the drives' frames at random from now on (see :class:`FrameLoss`); 0 stops it.

        Returns
        -------
        FrameLoss or None
            The filter in force, with its counters (None for ``probability`` 0).

        """
        loss = (FrameLoss(probability, seed, receive=receive, transmit=transmit,
                          configuration=configuration) if probability > 0.0 else None)
        assert isinstance(self.network, SimNetwork)
        self.network.frame_loss = loss
        return loss

    @property
    def frame_loss(self) -> FrameLoss | None:
        """Return the frame loss in force, if any."""
        return getattr(self.network, 'frame_loss', None)

    def step(self, dt_s: float) -> None:
        """Advance every drive by ``dt_s`` [s] (for a platform model that owns the clock)."""
        for drive in self.drives.values():
            drive.step(dt_s)

    def _run(self, period_s: float) -> None:
        last = time.monotonic()
        while not self._stop.wait(period_s):
            now = time.monotonic()
            self.step(now - last)
            last = now

    def stop(self) -> None:
        """Stop the physics thread and the drives, and close the bus (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(THREAD_STOP_TIMEOUT_S)
            self._thread = None
        for drive in self.drives.values():
            drive.close()
        if self.network.bus is not None:
            self.network.disconnect()
            self.network.bus = None

    def __enter__(self) -> SimDrivesHandle:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def start_sim_drives(channel: str, node_ids: Sequence[int], *, interface: str = 'virtual',
                     bitrate: int = 500000, params: Sequence[SimDriveParams] | None = None,
                     physics_rate_hz: float | None = PHYSICS_RATE_HZ,
                     encoder_counts_per_rev: int | None = None,
                     gear_ratio: int | None = None,
                     clock: Callable[[], float] = time.monotonic) -> SimDrivesHandle:
    """
    Start simulated drives on ``interface``/``channel``.

    Parameters
    ----------
    channel:
        python-can channel (a unique name per test on ``virtual``).
    node_ids:
        One drive per node id.
    interface:
        python-can interface.
    bitrate:
        Bit rate [bit/s] (ignored by ``virtual`` and ``socketcan``).
    params:
        One :class:`SimDriveParams` per drive; defaults otherwise.
    physics_rate_hz:
        Rate of the physics thread [Hz]; ``None`` when the caller steps the drives itself.
    encoder_counts_per_rev, gear_ratio:
        Override the EDS values of 0x608F:1 [inc/rev] and 0x6091:1 [motor rev per wheel rev].
    clock:
        The drives' monotonic clock [s] (see :class:`SimDrive`); a test that steps the drives
        itself (``physics_rate_hz=None``) passes a stepped one.

    """
    kwargs: dict[str, Any] = {}
    if interface == 'virtual':
        kwargs['receive_own_messages'] = False
    elif interface != 'socketcan':
        kwargs['bitrate'] = bitrate
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise BusError(f'cannot open CAN interface {interface!r} channel {channel!r}: '
                       f'{err}') from err
    network = SimNetwork(bus)
    network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
    network.connect()
    drives: dict[int, SimDrive] = {}
    for i, node_id in enumerate(node_ids):
        drive_params = params[i] if params is not None else SimDriveParams()
        drive = SimDrive(network, node_id, drive_params, clock=clock)
        if encoder_counts_per_rev is not None:
            drive.set_nonvolatile(objects.ENCODER_RESOLUTION, 1, encoder_counts_per_rev)
        if gear_ratio is not None:
            drive.set_nonvolatile(objects.GEAR_RATIO, 1, gear_ratio)
        drives[node_id] = drive
    handle = SimDrivesHandle(network, drives)
    if physics_rate_hz:
        handle._thread = threading.Thread(target=handle._run, args=(1.0 / physics_rate_hz,),
                                          name='sim-drives-physics', daemon=True)
        handle._thread.start()
    return handle


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``sim_drives``."""
    parser = argparse.ArgumentParser(prog='sim_drives', description=__doc__.split('\n')[1])
    parser.add_argument('--interface', default='virtual',
                        help='python-can interface (virtual, socketcan, ...)')
    parser.add_argument('--channel', default='wheelchair', help='python-can channel')
    parser.add_argument('--bitrate', type=int, default=500000, help='bit rate [bit/s]')
    parser.add_argument('--node-ids', type=int, nargs='+', default=[1, 2],
                        help='CANopen node ids, left then right')
    parser.add_argument('--physics-rate', type=float, default=PHYSICS_RATE_HZ,
                        help='physics step rate [Hz]')
    parser.add_argument('--time-constant', type=float, default=0.02,
                        help='velocity loop time constant [s]')
    parser.add_argument('--gain', type=float, default=1.0, help='velocity loop gain [-]')
    parser.add_argument('--encoder-counts', type=int, default=None,
                        help='encoder increments per motor revolution (0x608F:1)')
    parser.add_argument('--gear-ratio', type=int, default=None,
                        help='motor revolutions per wheel revolution (0x6091:1)')
    parser.add_argument('--invert-right', action='store_true',
                        help='the right drive counts backwards for a forward wheel')
    parser.add_argument('--serve', type=int, default=None, metavar='PORT',
                        help='serve a bus on ws://127.0.0.1:PORT/ (python-can-remote, '
                        'localhost only) and put the drives on it: a bridge in another '
                        'process takes can.interface:=remote can.channel:=ws://127.0.0.1:PORT/')
    parser.add_argument('--log-level', default='INFO', help='Python logging level')
    return parser


#: The only address a served bus listens on (never another machine).
SERVE_HOST = '127.0.0.1'


def serve_bus(port: int) -> tuple[Any, str]:
    """
    Serve a python-can ``virtual`` bus on ``ws://127.0.0.1:port/`` in a thread.

    Returns (the server, its URL); ``server.shutdown()`` ends it.  Raises :class:`BusError`
    when python-can-remote is not installed or the port is taken.
    """
    try:
        from can_remote.server import RemoteServer
    except ImportError as err:
        raise BusError(f'--serve needs python-can-remote (pip install python-can-remote): '
                       f'{err}') from err
    try:
        server = RemoteServer(SERVE_HOST, port, bustype='virtual', channel=f'sim-drives-{port}')
    except OSError as err:
        raise BusError(f'cannot serve a bus on {SERVE_HOST}:{port}: {err}') from err
    threading.Thread(target=server.serve_forever, name='sim-drives-bus', daemon=True).start()
    return server, f'ws://{SERVE_HOST}:{server.server_address[1]}/'


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulated drives until SIGINT or SIGTERM."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(),
                        format='%(asctime)s %(name)s %(levelname)s: %(message)s')
    params = []
    for i, _ in enumerate(args.node_ids):
        params.append(SimDriveParams(velocity_time_constant_s=args.time_constant,
                                     velocity_gain=args.gain,
                                     mounted_inverted=bool(args.invert_right and i == 1)))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):  # before the drives boot: a stop is never lost
        signal.signal(sig, lambda *_: stop.set())
    server = None
    try:
        if args.serve is not None:
            server, url = serve_bus(args.serve)
            args.interface, args.channel = 'remote', url
            logger.info('bus served on %s: run the bridge with -p can.interface:=remote '
                        '-p can.channel:=%s', url, url)
        handle = start_sim_drives(args.channel, args.node_ids, interface=args.interface,
                                  bitrate=args.bitrate, params=params,
                                  physics_rate_hz=args.physics_rate,
                                  encoder_counts_per_rev=args.encoder_counts,
                                  gear_ratio=args.gear_ratio)
    except BusError as err:
        logger.error('%s', err)
        if server is not None:
            server.shutdown()
        return 1
    logger.info('simulated drives %s on %s/%s', args.node_ids, args.interface, args.channel)
    try:
        stop.wait()
    finally:
        handle.stop()
        if server is not None:
            server.shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

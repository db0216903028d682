"""
The fault campaign's injectors: the faults, started and ended on a chain.

An injector is a small class with ``start(chain)``, ``stop(chain)`` and ``repair(chain)``
(what a supervisor would do after the measurement: restart a dead thread or a crashed node).
An input fault gives a stream of the interposer a
:class:`~wheelchair_control.faults.filters.Filter` (:class:`StreamFault`); the others act on
the chain's nodes, threads, clock, CAN buses or computer.  The seeded factories
(``seed -> Injector``) draw a fault's parameters for one injection.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import threading
from typing import Any, Callable

import can
from sensor_msgs.msg import Joy

from wheelchair_control.can.sim_drive import DisableKind, FaultKind
from wheelchair_control.faults.bus import normal_priority
from wheelchair_control.faults.chain import FaultChain
from wheelchair_control.faults.filters import (CorruptOnce, Drop, DropFor, Filter, Restamp,
                                               set_twist_v, Shift)


class Injector:
    """A fault: ``start`` injects it, ``stop`` ends it, ``repair`` restores the chain after."""

    def start(self, chain: FaultChain) -> None:
        """Inject the fault."""

    def stop(self, chain: FaultChain) -> None:
        """End the fault."""

    def repair(self, chain: FaultChain) -> None:
        """Do what a supervisor does after the fault (restart a thread, a node)."""


class StreamFault(Injector):
    """An input fault at the interposer: ``make()`` is the filter of ``stream``."""

    def __init__(self, stream: str, make: Callable[[], Filter],
                 restart_controller: bool = False) -> None:
        self.stream, self.make = stream, make
        self.restart_controller = restart_controller

    def start(self, chain: FaultChain) -> None:
        filt = self.make()
        chain.in_executor(lambda: chain.harness.set_filter(self.stream, filt))

    def stop(self, chain: FaultChain) -> None:
        chain.in_executor(lambda: chain.harness.set_filter(self.stream, None))

    def repair(self, chain: FaultChain) -> None:
        if self.restart_controller:
            chain.restart_controller()


class Together(Injector):
    """Several injectors as one fault: started in order, stopped and repaired in reverse."""

    def __init__(self, *parts: Injector) -> None:
        self.parts = parts

    def start(self, chain: FaultChain) -> None:
        for part in self.parts:
            part.start(chain)

    def stop(self, chain: FaultChain) -> None:
        for part in reversed(self.parts):
            part.stop(chain)

    def repair(self, chain: FaultChain) -> None:
        for part in reversed(self.parts):
            part.repair(chain)


class CpuStarvation(Injector):
    """
    A competing load on every core at a higher priority (nice -10) for ``duration_s``.

    One busy process per core (issue 16's CPU starvation: a chair's computer also runs
    localisation and a planner); the chain's nodes keep their normal priority.
    """

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self._procs: list[subprocess.Popen[bytes]] = []

    def start(self, chain: FaultChain) -> None:
        code = ('import os, time; os.nice(-10); end = time.monotonic() + %r\n'
                'while time.monotonic() < end: pass') % self.duration_s
        self._procs = [subprocess.Popen([sys.executable, '-c', code], preexec_fn=normal_priority)
                       for _ in range(os.cpu_count() or 1)]

    def stop(self, chain: FaultChain) -> None:
        for proc in self._procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=5.0)
        self._procs = []


def cpu_starvation_injector(seed: int) -> Injector:
    """Busy processes at nice -10 on every core for a seeded 1-3 s."""
    return CpuStarvation(random.Random(seed).uniform(1.0, 3.0))


def command_gap_injector(seed: int) -> Injector:
    """accel_cmd lost for a seeded 0.2-1.0 s, then back (a controller that hangs a moment)."""
    gap_s = random.Random(seed).uniform(0.2, 1.0)
    return StreamFault('accel_cmd', lambda: DropFor(gap_s))


def pose_jump_injector(seed: int) -> Injector:
    """Shift the pose 2 m ahead, 2 m behind or 5 m sideways (seeded) for the fault."""
    dx, dy = random.Random(seed).choice(((2.0, 0.0), (-2.0, 0.0), (0.0, 5.0)))
    return StreamFault('pose', lambda: Shift(dx, dy))


def odom_glitch_then_pose_lost_injector(seed: int) -> Injector:
    """One odometry sample of 1.5, 3 or 9 m/s (seeded), then every pose lost (a stop)."""
    v = random.Random(seed).choice((1.5, 3.0, 9.0))
    return Together(StreamFault('odom', lambda: CorruptOnce(set_twist_v, v)),
                    StreamFault('pose', Drop))


class ControllerCrash(Injector):
    """The controller node dies (destroyed); a supervisor restarts it disabled afterwards."""

    def start(self, chain: FaultChain) -> None:
        ctrl = chain.controller

        def crash() -> None:
            chain.controller = None
            if ctrl is not None:
                chain.remove_node(ctrl)
        chain.in_executor(crash)

    def repair(self, chain: FaultChain) -> None:
        chain.restart_controller()


class ControllerHang(Injector):
    """
    The controller stops producing anything (its outputs are swallowed while hung).

    A real blocking call would stop every node of this one-process chain (one executor); from
    outside, a hung controller is a controller that publishes nothing.
    """

    def start(self, chain: FaultChain) -> None:
        ctrl = chain.controller
        assert ctrl is not None
        ctrl.outputs_muted = True  # the node's public seam

    def stop(self, chain: FaultChain) -> None:
        ctrl = chain.controller
        if ctrl is not None:
            ctrl.outputs_muted = False


class SyncThreadDeath(BaseException):
    """
    Raised inside the bridge's SYNC step to end its thread.

    Not an ``Exception``: no guard catches it, as a thread killed by the interpreter or a
    native crash.
    """


class SyncLoopFault(Injector):
    """
    The bridge's SYNC loop hangs (``hang``) or its thread dies (``die``).

    ``hang``: the SYNC thread blocks in its period wait (as in a stuck system call), outside
    the bridge's lock.  (A deadlock with the lock held would also freeze this one-process
    chain's shared executor, and with it the simulated world; on the chair the bridge is a
    process of its own.)  ``die``: the core's step raises :class:`SyncThreadDeath`, which no
    guard catches, and the thread ends.  Either way the bridge heartbeat and the RPDOs stop;
    the drives must stop by themselves.
    """

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self._release = threading.Event()

    def start(self, chain: FaultChain) -> None:
        release = self._release
        release.clear()
        if self.mode == 'die':
            def broken_step(now_s: float, now_mono_s: float) -> None:
                raise SyncThreadDeath('injected: the SYNC thread dies')
            chain.bridge.core.step = broken_step
            return
        sync = chain.bridge.sync_thread
        assert sync is not None
        _, stop = sync
        real_wait = type(stop).wait.__get__(stop)

        def stuck_wait(timeout: float | None = None) -> bool:
            while not release.is_set() and not real_wait(0.05):
                pass
            return real_wait(timeout)

        stop.wait = stuck_wait  # type: ignore[method-assign]

    def stop(self, chain: FaultChain) -> None:
        if self.mode == 'hang':
            self._release_loop(chain)

    def _release_loop(self, chain: FaultChain) -> None:
        core = chain.bridge.core
        if core is not None and 'step' in vars(core):
            del core.step
        thread_stop = (chain.bridge.sync_thread or (None, None))[1]
        if thread_stop is not None and 'wait' in vars(thread_stop):
            del thread_stop.wait
        self._release.set()

    def repair(self, chain: FaultChain) -> None:
        bridge = chain.bridge
        self._release_loop(chain)
        if self.mode == 'die':
            # a supervisor restarting the dead thread (as a process restart would)
            bridge.restart_sync_loop()


class ClockStep(Injector):
    """
    The computer's clock steps by ``offset_s`` (an NTP/chrony step), through an injectable clock.

    The offset is added where the bridge, the controller and the trajectory publisher read
    their node clock (their public ``clock_offset_s``; the monotonic clock never steps),
    and the interposer adds it to the stamps of the pose (the localisation runs on the same
    computer; the bridge stamps the odometry with its own patched clock), so every node sees
    one stepped clock.  The rclpy timers keep their period (a
    steady timer).  It is undone (stepped back) after the measurement.
    """

    def __init__(self, offset_s: float) -> None:
        self.offset_s = offset_s
        self._stepped: list[Any] = []

    def start(self, chain: FaultChain) -> None:
        offset_s = self.offset_s
        self._stepped = [chain.bridge, chain.controller, chain.trajectory]
        for node in self._stepped:
            node.clock_offset_s = offset_s  # the nodes' public seam
        # the localisation is stamped by the same computer (the bridge stamps the odometry
        # with its own, stepped, clock)
        chain.in_executor(lambda: chain.harness.set_filter('pose', Restamp(offset_s)))

    def stop(self, chain: FaultChain) -> None:
        for node in self._stepped:
            node.clock_offset_s = 0.0
        self._stepped = []
        chain.in_executor(lambda: chain.harness.set_filter('pose', None))

    def repair(self, chain: FaultChain) -> None:
        chain.restart_controller()  # its last stamps are from the other side of the step


def left_drive(chain: FaultChain) -> Any:
    return chain.chair.drives.drives[chain.bridge_values['drives.left.node_id']]


class DriveHeartbeatLost(Injector):
    """One drive stops producing its heartbeat (it keeps driving)."""

    def start(self, chain: FaultChain) -> None:
        left_drive(chain).node.nmt.stop_heartbeat()

    def stop(self, chain: FaultChain) -> None:
        left_drive(chain).node.nmt.start_heartbeat(
            int(chain.bridge_values['drives.heartbeat_period_ms']))


class Emcy(Injector):
    """One drive sends an EMCY (DC link over-voltage) and carries on; EMCY reset at the end."""

    def start(self, chain: FaultChain) -> None:
        left_drive(chain).send_emcy(0x3210, 0x05)

    def stop(self, chain: FaultChain) -> None:
        left_drive(chain).node.emcy.reset()


class DriveFault(Injector):
    """One drive trips an over-current fault (Fault Reaction Active, EMCY, Fault)."""

    def start(self, chain: FaultChain) -> None:
        left_drive(chain).inject_fault(FaultKind.OVER_CURRENT)


class DriveDisable(Injector):
    """One drive leaves Operation Enabled without a fault (its STO / quick-stop input)."""

    def start(self, chain: FaultChain) -> None:
        left_drive(chain).inject_disable(DisableKind.STO)

    def stop(self, chain: FaultChain) -> None:
        left_drive(chain).release_disable()


class DriveReboot(Injector):
    """One drive reboots (power dip): NMT reset of itself, boot-up frame, pre-operational."""

    def start(self, chain: FaultChain) -> None:
        left_drive(chain).reboot()


class BusWrap(Injector):
    """
    Wrap ``send`` of the bridge's bus (and optionally of the drives' bus).

    ``loss``: drop each frame with this probability (seeded); ``fail``: every send raises
    ``CanOperationError``; ``bus_off``: a bus-off error frame reaches the bridge and its sends
    fail, as a CAN controller that went off the bus.
    """

    def __init__(self, loss: float = 0.0, fail: bool = False, bus_off: bool = False,
                 drives_too: bool = False, seed: int = 0) -> None:
        self.loss, self.fail, self.bus_off, self.drives_too = loss, fail, bus_off, drives_too
        self.rng = random.Random(seed)
        self._wrapped: list[Any] = []

    def _buses(self, chain: FaultChain) -> list[Any]:
        buses = [chain.bridge.master.bus]
        if self.drives_too:
            buses.append(chain.chair.drives.network.bus)
        return buses

    def start(self, chain: FaultChain) -> None:
        if self.bus_off:
            foreign = can.Bus(interface='virtual', channel=chain.bridge_values['can.channel'],
                              receive_own_messages=False)
            foreign.send(can.Message(arbitration_id=0x040, is_error_frame=True,
                                     is_extended_id=False, data=bytes(8)))
            foreign.shutdown()
        for bus in self._buses(chain):
            real = bus.send

            def send(msg: Any, timeout: float | None = None, _real: Any = real) -> None:
                if self.fail or self.bus_off:
                    raise can.CanOperationError('injected: send failed')
                if self.loss and self.rng.random() < self.loss:
                    return
                _real(msg, timeout)
            bus.send = send
            self._wrapped.append(bus)

    def stop(self, chain: FaultChain) -> None:
        for bus in self._wrapped:
            if 'send' in vars(bus):
                del bus.send
        self._wrapped = []


class Flood(Injector):
    """A foreign node floods the bus with high-priority frames (``rate_hz`` frames/s)."""

    def __init__(self, rate_hz: float = 3000.0) -> None:
        self.rate_hz = rate_hz
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, chain: FaultChain) -> None:
        self._stop.clear()
        bus = can.Bus(interface='virtual', channel=chain.bridge_values['can.channel'],
                      receive_own_messages=False)

        def run() -> None:
            msg = can.Message(arbitration_id=0x001, data=bytes(8), is_extended_id=False)
            burst = max(1, int(self.rate_hz / 100.0))
            try:
                while not self._stop.wait(0.01):
                    for _ in range(burst):
                        bus.send(msg)
            finally:
                bus.shutdown()
        self._thread = threading.Thread(target=run, name='faults-flood', daemon=True)
        self._thread.start()

    def stop(self, chain: FaultChain) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


class JoystickTakeover(Injector):
    """
    The occupant takes over mid-trajectory: pulls the joystick back until the chair stops.

    A thread publishes ``sensor_msgs/Joy`` at :data:`JOY_RATE_HZ` (as joy_node's autorepeat
    does): the forward axis pulled back to ``pull`` (beyond the deadband: a deflection) while
    the chair moves forward faster than :data:`JOY_RELEASE_MPS`, then neutral (released: the
    occupant lets go once the chair stands or starts to back up).  The bridge must switch to
    ``manual`` at once (the controller idles), brake the chair through its limiter towards the
    joystick's reverse command, hold it at rest once released, and give nothing back to
    autonomy without an ``~/enable``.  ``stop`` ends the messages (a silent joystick is no input).
    """

    def __init__(self, pull: float = -0.5) -> None:
        self.pull = pull
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, chain: FaultChain) -> None:
        self._stop.clear()
        harness = chain.harness
        axes = chain.bridge_values['joystick.axis_linear'], chain.bridge_values[
            'joystick.axis_angular']

        def run() -> None:
            released = False
            while not self._stop.is_set():
                released = released or chain.velocity_now()[0] < JOY_RELEASE_MPS
                msg = Joy()
                msg.header.stamp = harness.get_clock().now().to_msg()
                msg.axes = [0.0] * (max(axes) + 1)
                msg.axes[axes[0]] = 0.0 if released else self.pull
                harness.joy_pub.publish(msg)
                self._stop.wait(1.0 / JOY_RATE_HZ)
        self._thread = threading.Thread(target=run, name='faults-joystick', daemon=True)
        self._thread.start()

    def stop(self, chain: FaultChain) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


#: Rate of the joystick messages of :class:`JoystickTakeover` [Hz] (joy_node's default 20 Hz
#: autorepeat; faster, as a USB joystick moving).
JOY_RATE_HZ = 50.0
#: Speed under which the occupant of :class:`JoystickTakeover` lets the stick go [m/s].
JOY_RELEASE_MPS = 0.02

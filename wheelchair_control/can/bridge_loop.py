"""
The threads around :class:`~wheelchair_control.can.bridge_core.BridgeCore` (no ROS in here).

:func:`run_every` is the SYNC thread's timing (:class:`LoopTiming` its overruns),
:func:`stop_drives` the blocking stop of the lifecycle transitions,
:class:`BoundedEventQueue` the hand-over from canopen's notifier thread to the feedback thread.
"""

from __future__ import annotations

from collections import deque
import threading
import time
from typing import Callable, Generic, Sequence, TypeVar

from wheelchair_control.can.bridge_core import BridgeCore, RunState
from wheelchair_control.can.cia402 import State

#: Longest controlled ramp to zero when stopping the bridge [s] (1.2 m/s at 1.5 m/s^2: 0.8 s).
RAMP_TIMEOUT_S = 3.0
#: Longest time to bring the wheels to rest by quick stop when stopping the bridge [s].
STOP_TIMEOUT_S = 1.5
#: Number of SYNC periods of DISABLE VOLTAGE sent after a stop.
DISABLE_PERIODS = 3


E = TypeVar('E')


class BoundedEventQueue(Generic[E]):
    """
    A queue whose ``put`` never blocks (a CAN notifier thread calls it).

    When full, the oldest event is dropped and counted in :attr:`dropped`.
    """

    def __init__(self, maxlen: int) -> None:
        self._items: deque[E] = deque()
        self._maxlen = maxlen
        self._ready = threading.Condition()
        self.dropped = 0

    def put(self, item: E) -> None:
        """Add ``item``; drop the oldest if full."""
        with self._ready:
            if len(self._items) >= self._maxlen:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._ready.notify()

    def get(self, timeout: float) -> E | None:
        """Return the oldest item, or ``None`` after ``timeout`` [s]."""
        with self._ready:
            if not self._items:
                self._ready.wait(timeout)
            return self._items.popleft() if self._items else None


class LoopTiming:
    """
    How late a periodic loop's steps start against their slots, and how long they take.

    As ros2_control's controller manager reports an overrun of its update loop: a step that
    starts more than one period after its slot (:attr:`late_steps`) means the drives saw no
    SYNC for two periods or more.  Plain counters, written by the loop's thread only; a reader
    in another thread sees each one whole (a Python int or float).
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        #: steps run
        self.steps = 0
        #: steps that started more than one period after their slot
        self.late_steps = 0
        #: latest start of a step after its slot [s]
        self.max_late_s = 0.0
        #: longest step [s]
        self.max_step_s = 0.0
        #: the latest step's start after its slot [s]
        self.last_late_s = 0.0

    def record(self, late_s: float, step_s: float) -> None:
        """Count one step that started ``late_s`` [s] after its slot and took ``step_s`` [s]."""
        self.steps += 1
        self.last_late_s = max(0.0, late_s)
        if late_s > self.period_s:
            self.late_steps += 1
        self.max_late_s = max(self.max_late_s, late_s)
        self.max_step_s = max(self.max_step_s, step_s)

    def values(self, prefix: str) -> dict[str, str | int]:
        """Return the figures as diagnostics values, keys starting with ``prefix``."""
        return {f'{prefix}steps': self.steps, f'{prefix}late_steps': self.late_steps,
                f'{prefix}max_late_ms': f'{1e3 * self.max_late_s:.1f}',
                f'{prefix}max_step_ms': f'{1e3 * self.max_step_s:.1f}'}


def run_every(period_s: float, stop: threading.Event, step: Callable[[], None],
              monotonic: Callable[[], float] = time.monotonic,
              timing: LoopTiming | None = None) -> None:
    """
    Call ``step`` every ``period_s`` [s] until ``stop`` is set (the bridge's SYNC thread).

    An overrun by more than a period does not catch up: the next step comes one period later.
    ``timing``, if given, records each step's lateness against its slot and its duration.
    """
    next_s = monotonic()
    while not stop.is_set():
        next_s += period_s
        delay = next_s - monotonic()
        slot_s = next_s
        if delay < -period_s:
            next_s = monotonic()
        elif delay > 0.0 and stop.wait(delay):
            return
        start_s = monotonic()
        step()
        if timing is not None:
            timing.record(start_s - slot_s, monotonic() - start_s)


def stop_drives(core: BridgeCore, timeout_s: float = STOP_TIMEOUT_S,
                ramp_timeout_s: float = RAMP_TIMEOUT_S, disable_periods: int = DISABLE_PERIODS,
                sleep: Callable[[float], None] = time.sleep,
                monotonic: Callable[[], float] = time.monotonic) -> bool:
    """
    Bring both drives to a stop and disable them (blocking, each phase bounded).

    Unless in FAULT, the setpoint first ramps to zero at the deceleration limits (for at most
    ``ramp_timeout_s``), as a person on the chair expects.  Then a zero setpoint with QUICK
    STOP is sent each SYNC period until both wheels are at rest or ``timeout_s`` [s] passes,
    then DISABLE VOLTAGE for ``disable_periods``.  The bridge heartbeat is ticked throughout.
    Returns True when the wheels were seen at rest.  Raises :class:`CanLayerError` when the
    bus cannot send (the drives then stop by themselves: no heartbeat, no RPDO).
    """
    period = core.config.sync_period_s
    master, drives = core.master, core.drives

    def send(targets: Sequence[int]) -> None:
        for drive, value in zip(drives, targets):
            drive.send_setpoint(value)
        master.send_sync()
        master.tick_heartbeat(monotonic())

    limiter = core.limiter
    deadline = monotonic() + ramp_timeout_s
    last = monotonic()
    while (core.run_state is not RunState.FAULT and not limiter.at_rest
           and monotonic() < deadline and core._drives_enabled()):
        sleep(period)
        now = monotonic()
        core.setpoint = limiter.step_towards(now - last, 0.0, 0.0, stop=True)
        last = now
        send(core.drive_targets())
    for drive in drives:
        drive.request_state(State.QUICK_STOP_ACTIVE)
    stopped = False
    deadline = monotonic() + timeout_s
    while monotonic() < deadline:
        send((0, 0))
        stopped = core.wheels_at_rest()
        if stopped:
            break
        sleep(period)
    for drive in drives:
        drive.request_state(State.SWITCH_ON_DISABLED)
    disabled = 0
    while disabled < disable_periods and monotonic() < deadline + timeout_s:
        send((0, 0))
        sleep(period)
        if all(d.state in (State.SWITCH_ON_DISABLED, State.FAULT) for d in drives):
            disabled += 1
    core._reset_motion()
    return stopped


__all__ = ['BoundedEventQueue', 'DISABLE_PERIODS', 'LoopTiming', 'RAMP_TIMEOUT_S', 'run_every',
           'STOP_TIMEOUT_S', 'stop_drives']

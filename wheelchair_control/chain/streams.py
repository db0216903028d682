"""
Streams between the chain's components, and the filters that faults put on them.

A :class:`Stream` carries items (ROS messages as :class:`Msg`, CAN frames) from a sender to a
receiver with a latency of one tick by default; the items sent in a tick are delivered, in the
order sent, at the first tick at or after their delivery time.  A fault puts a
:class:`StreamFilter` on a stream for its window (intermittent faults: in their on phases
only); while it acts, each item sent goes through it:

``drop`` / ``corrupt``
    Lost (a corrupted CAN frame fails its CRC: the receivers see an error frame, counted).
``lossy``
    Lost with probability ``value`` (a seeded :class:`random.Random` per filter).
``delay``
    Delivered ``value`` s later (items keep their order among themselves).
``duplicate``
    Delivered ``1 + value`` times, the copies in the same tick.
``reorder``
    Consecutive pairs swapped: the first of a pair is held until the second has gone.
``hold``
    Held until the filter ends, then delivered at once (a backlog).
``nan``, ``absurd``, ``glitch``, ``restamp``, ``jump``
    ROS messages only: the first value NaN, 1e6, or plus ``value``; the stamp plus ``value``
    s; a pose moved by ``value`` m in x and y.

Items still held when a filter ends (``hold``, an unpaired ``reorder``) are delivered then.
"""

from __future__ import annotations

from dataclasses import dataclass
import heapq
import math
import random
from typing import Any

from wheelchair_control.chain.clocks import NS_PER_S
from wheelchair_control.chain.schedule import Fault

#: One tick of the chain [ns].
TICK_NS = 1_000_000
#: The value of an ``absurd`` corruption.
ABSURD_VALUE = 1.0e6


@dataclass(frozen=True, slots=True)
class Msg:
    """A ROS message: its header stamp [s] (sender's node clock) and its values."""

    stamp_s: float
    values: tuple[float, ...]


class StreamFilter:
    """
    What one fault does to one stream (module docstring).

    Parameters
    ----------
    fault:
        The fault (its mode, value, window and phases).
    seed:
        Seed of the ``lossy`` decisions.

    """

    def __init__(self, fault: Fault, seed: int) -> None:
        self.fault = fault
        self.mode = fault.mode
        self.onset_ns = int(round(fault.onset_s * NS_PER_S))
        self.end_ns = int(round(fault.end_s * NS_PER_S))
        self.delay_ns = int(round(max(0.0, fault.value) * NS_PER_S))
        self._rng = random.Random(seed)
        self.held: list[Any] = []
        self.affected = 0

    def active(self, now_ns: int) -> bool:
        """Return True while the filter acts at ``now_ns``."""
        if not self.onset_ns <= now_ns < self.end_ns:
            return False
        return self.fault.period_s <= 0.0 or self.fault.active(now_ns / NS_PER_S)

    def apply(self, item: Any, now_ns: int, deliver_ns: int) -> list[tuple[int, Any]]:
        """Return the (delivery time, item) pairs for ``item`` sent at ``now_ns``."""
        mode = self.mode
        self.affected += 1
        if mode in ('drop', 'corrupt'):
            return []
        if mode == 'lossy':
            return [] if self._rng.random() < self.fault.value else [(deliver_ns, item)]
        if mode == 'delay':
            return [(deliver_ns + self.delay_ns, item)]
        if mode == 'duplicate':
            return [(deliver_ns, item)] * (1 + max(0, int(self.fault.value)))
        if mode == 'hold':
            self.held.append(item)
            return []
        if mode == 'reorder':
            if not self.held:
                self.held.append(item)
                return []
            first = self.held.pop()
            return [(deliver_ns, item), (deliver_ns, first)]
        if isinstance(item, Msg):
            return [(deliver_ns, corrupt(item, mode, self.fault.value))]
        return [(deliver_ns, item)]

    def release(self) -> list[Any]:
        """Return and forget the held items (the filter ended)."""
        held, self.held = self.held, []
        return held


def corrupt(msg: Msg, mode: str, value: float) -> Msg:
    """Return ``msg`` corrupted by ``mode`` (module docstring)."""
    values = list(msg.values)
    stamp = msg.stamp_s
    if mode == 'nan':
        values[0] = math.nan
    elif mode == 'absurd':
        values[0] = ABSURD_VALUE
    elif mode == 'glitch':
        values[0] += value
    elif mode == 'restamp':
        stamp += value
    elif mode == 'jump':
        values[0] += value
        if len(values) > 1:
            values[1] += value
    return Msg(stamp, tuple(values))


class Stream:
    """
    A stream of items from one sender to one receiver (module docstring).

    Parameters
    ----------
    name:
        Its name (a key of the faults' targets).
    latency_ns:
        Delivery latency without a filter [ns].

    """

    def __init__(self, name: str, latency_ns: int = TICK_NS) -> None:
        self.name = name
        self.latency_ns = latency_ns
        self.filters: list[StreamFilter] = []
        self._heap: list[tuple[int, int, Any]] = []
        self._seq = 0
        self.sent = 0
        self.lost = 0

    def add_filter(self, flt: StreamFilter) -> None:
        """Put a fault's filter on the stream."""
        self.filters.append(flt)

    def _push(self, deliver_ns: int, item: Any) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (deliver_ns, self._seq, item))

    def send(self, item: Any, now_ns: int) -> None:
        """Send ``item`` at ``now_ns``: through the filters that act now."""
        self.sent += 1
        deliver = now_ns + self.latency_ns
        if not self.filters:
            self._push(deliver, item)
            return
        pending: list[tuple[int, Any]] = [(deliver, item)]
        for flt in self.filters:
            if not flt.active(now_ns):
                continue
            out: list[tuple[int, Any]] = []
            for when, it in pending:
                out.extend(flt.apply(it, now_ns, when))
            pending = out
        if not pending:
            self.lost += 1
        for when, it in pending:
            self._push(when, it)

    def release_ended(self, now_ns: int) -> None:
        """Deliver what filters that ended by ``now_ns`` still hold."""
        for flt in self.filters:
            ended = now_ns >= flt.end_ns or flt.mode == 'hold'
            if flt.held and ended and not flt.active(now_ns):
                for item in flt.release():
                    self._push(now_ns + self.latency_ns, item)

    def due(self, now_ns: int) -> list[Any]:
        """Return the items to deliver at ``now_ns``, in order."""
        heap = self._heap
        if not heap or heap[0][0] > now_ns:
            return []
        out = []
        while heap and heap[0][0] <= now_ns:
            out.append(heapq.heappop(heap)[2])
        return out

    @property
    def pending(self) -> int:
        """Return the number of items in flight."""
        return len(self._heap)


__all__ = ['ABSURD_VALUE', 'Msg', 'Stream', 'StreamFilter', 'TICK_NS', 'corrupt']

"""
The interposer's filters: what becomes of each message of an interposed stream.

A :class:`Filter` passes every message on unchanged; its subclasses drop, delay, hold,
corrupt, reorder, re-stamp, shift or repeat them.  The harness node
(:class:`~wheelchair_control.faults.harness_node.HarnessNode`) runs each stream through one,
and an injector (:class:`~wheelchair_control.faults.injectors.StreamFault`) swaps it in and
out.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Callable

from nav_msgs.msg import Odometry


class Filter:
    """Pass-through: what an injector's filter replaces.  ``due`` releases held messages."""

    def process(self, msg: Any, now_s: float) -> list[Any]:
        """Return the messages to publish now for ``msg``."""
        return [msg]

    def due(self, now_s: float) -> list[Any]:
        """Return held messages whose time has come."""
        return []

    def flush(self) -> list[Any]:
        """Return every held message (the fault ends)."""
        return []


class Drop(Filter):
    """Lose every message."""

    def process(self, msg: Any, now_s: float) -> list[Any]:
        return []


class Delay(Filter):
    """Deliver every message ``delay_s`` late (stamps unchanged)."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.held: deque[tuple[float, Any]] = deque()

    def process(self, msg: Any, now_s: float) -> list[Any]:
        self.held.append((now_s + self.delay_s, msg))
        return self.due(now_s)

    def due(self, now_s: float) -> list[Any]:
        out = []
        while self.held and self.held[0][0] <= now_s:
            out.append(self.held.popleft()[1])
        return out

    def flush(self) -> list[Any]:
        out = [m for _, m in self.held]
        self.held.clear()
        return out


class Hold(Filter):
    """Hold every message; deliver them all at once when the fault ends (a late backlog)."""

    def __init__(self) -> None:
        self.held: list[Any] = []

    def process(self, msg: Any, now_s: float) -> list[Any]:
        self.held.append(msg)
        return []

    def flush(self) -> list[Any]:
        out, self.held = self.held, []
        return out


class Corrupt(Filter):
    """Set a field of every message to ``value`` (NaN, inf)."""

    def __init__(self, setter: Callable[[Any, float], None], value: float) -> None:
        self.setter, self.value = setter, value

    def process(self, msg: Any, now_s: float) -> list[Any]:
        self.setter(msg, self.value)
        return [msg]


class Swap(Filter):
    """Deliver the messages in pairs, the later one first (out of order)."""

    def __init__(self) -> None:
        self.held: Any = None

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if self.held is None:
            self.held = msg
            return []
        first, self.held = self.held, None
        return [msg, first]

    def flush(self) -> list[Any]:
        out = [] if self.held is None else [self.held]
        self.held = None
        return out


class FutureStamp(Filter):
    """Stamp the next ``count`` messages ``offset_s`` in the future, then pass."""

    def __init__(self, offset_s: float, count: int = 1) -> None:
        self.offset_ns, self.count = int(offset_s * 1e9), count

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if self.count > 0:
            self.count -= 1
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + self.offset_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return [msg]


class Restamp(FutureStamp):
    """Add ``offset_s`` to the stamp of every message (a clock stepped under its source)."""

    def __init__(self, offset_s: float) -> None:
        super().__init__(offset_s, count=1 << 62)


class DropFor(Filter):
    """Lose every message for ``duration_s`` from the first one, then pass (a gap, then back)."""

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self.since_s: float | None = None

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if self.since_s is None:
            self.since_s = now_s
        return [msg] if now_s - self.since_s >= self.duration_s else []


class Shift(Filter):
    """Move every pose by ``dx_m``, ``dy_m`` (a localisation jump; stamps unchanged)."""

    def __init__(self, dx_m: float, dy_m: float) -> None:
        self.dx_m, self.dy_m = dx_m, dy_m

    def process(self, msg: Any, now_s: float) -> list[Any]:
        msg.pose.pose.position.x += self.dx_m
        msg.pose.pose.position.y += self.dy_m
        return [msg]


class CorruptOnce(Corrupt):
    """Set a field of the first message to ``value`` (one glitch), then pass."""

    def __init__(self, setter: Callable[[Any, float], None], value: float) -> None:
        super().__init__(setter, value)
        self.done = False

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if not self.done:
            self.done = True
            self.setter(msg, self.value)
        return [msg]


class Repeat(Filter):
    """Deliver every message ``times`` times (a command storm)."""

    def __init__(self, times: int) -> None:
        self.times = times

    def process(self, msg: Any, now_s: float) -> list[Any]:
        return [msg] * self.times


def set_pose_x(msg: Odometry, value: float) -> None:
    """Corrupt the position of a pose."""
    msg.pose.pose.position.x = value


def set_twist_v(msg: Odometry, value: float) -> None:
    """Corrupt the velocity of an odometry."""
    msg.twist.twist.linear.x = value

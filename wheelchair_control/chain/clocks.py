"""
The chain simulator's clocks: one integer-nanosecond sim clock, and per component two readings.

:class:`SimClock` is the one time base [ns] that every tick advances.  Each component of the
chain (the trajectory publisher, the controller, the bridge, the localisation, the joystick
driver, each drive) reads it through a :class:`ComponentClock`:

- a **node clock** (ROS time, the clock of the stamps): the sim time plus the component's
  constant offset plus every clock step that has happened to it (an NTP or chrony step, a user
  setting the date); it can step forward and back;
- a **monotonic clock** (``time.monotonic()``): the sim time plus a constant offset of its own
  (every process has its own monotonic epoch, so a component that mixed up clocks would show);
  it never steps.

Readings are floats in seconds, as the cores take them; the sim clock itself stays integer so
that a run is exactly reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Nanoseconds per second.
NS_PER_S = 1_000_000_000


@dataclass
class SimClock:
    """The simulation's time [ns], advanced by the loop only."""

    now_ns: int = 0

    @property
    def now_s(self) -> float:
        """Return the sim time [s]."""
        return self.now_ns / NS_PER_S


class ComponentClock:
    """
    The node clock and the monotonic clock of one component (module docstring).

    Parameters
    ----------
    sim:
        The simulation clock.
    node_offset_s:
        Constant offset of the node clock from the sim time [s].
    mono_offset_s:
        Constant offset of the monotonic clock [s] (its epoch).

    """

    def __init__(self, sim: SimClock, node_offset_s: float = 0.0,
                 mono_offset_s: float = 0.0) -> None:
        self.sim = sim
        self.node_offset_ns = int(round(node_offset_s * NS_PER_S))
        self.mono_offset_ns = int(round(mono_offset_s * NS_PER_S))
        #: Sum of the steps so far [ns].
        self.stepped_ns = 0
        self.steps = 0

    def step(self, delta_s: float) -> None:
        """Step the node clock by ``delta_s`` [s] from now on (forward or back)."""
        self.stepped_ns += int(round(delta_s * NS_PER_S))
        self.steps += 1

    @property
    def node_ns(self) -> int:
        """Return the node clock [ns]."""
        return self.sim.now_ns + self.node_offset_ns + self.stepped_ns

    @property
    def now_s(self) -> float:
        """Return the node clock [s]."""
        return (self.sim.now_ns + self.node_offset_ns + self.stepped_ns) / NS_PER_S

    @property
    def mono_s(self) -> float:
        """Return the monotonic clock [s]."""
        return (self.sim.now_ns + self.mono_offset_ns) / NS_PER_S

    def times(self) -> tuple[float, float]:
        """Return (node clock, monotonic clock) [s]."""
        now = self.sim.now_ns
        return ((now + self.node_offset_ns + self.stepped_ns) / NS_PER_S,
                (now + self.mono_offset_ns) / NS_PER_S)


__all__ = ['ComponentClock', 'NS_PER_S', 'SimClock']

"""
One gate for every stamped input: whether a message is usable and the latest still fresh.

The controller (:class:`~wheelchair_control.core.control_loop.ControlLoop`) and the CAN bridge
(:class:`~wheelchair_control.can.bridge_core.BridgeCore`) both admit their inputs through
:class:`InputGate`, so that the two cannot drift apart.  No ROS in here; every time is passed in.

Two clocks are passed to every call:

``now_s``
    The node clock [s] (ROS time: wall clock, or ``/clock`` under ``use_sim_time``).  Stamps
    are on this clock.  It can step (NTP, chrony, a user setting the date).
``now_mono_s``
    A monotonic clock [s] (``time.monotonic()``).  It never steps, so it bounds how long an
    input can stay fresh whatever the node clock does.

Admission (:meth:`InputGate.admit`) drops a message, and counts it under the reason, when

- a value or the stamp is NaN/inf (``nonfinite``), or a value is beyond its bound (``absurd``);
- it carries no stamp (stamp 0) and the policy is :attr:`Unstamped.DROP` (``unstamped``);
- its stamp is more than ``max_future_s`` ahead of ``now_s`` (``future``): one message from the
  future must not make every later real one look out of order;
- its stamp equals the last admitted one within :data:`STAMP_TOLERANCE_S` (``duplicate``) or is
  older (``out_of_order``);
- it arrives already older than ``max_age_s`` (``stale_on_arrival``): it would never be fresh,
  and a backlog delivered late must not look like a command sent now.

Freshness (:meth:`InputGate.age_s`): the age of the last admitted message is the larger of

- its age on the node clock, ``now_s - stamp_s``, and
- its age when it arrived (at least 0) plus the monotonic time since it arrived.

A clock step back therefore cannot keep an input fresh (the monotonic age grows regardless),
and a clock step forward only makes it stale sooner.  A stamp a little ahead of the node clock
(within ``max_future_s``) counts as age 0 on arrival, never as negative age.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import enum
import math
from typing import Sequence

#: Two stamps closer than this are the same instant [s].
STAMP_TOLERANCE_S = 1e-6


class DropReason(str, enum.Enum):
    """Why a message was not admitted (the counter names)."""

    NONFINITE = 'nonfinite'
    ABSURD = 'absurd'
    UNSTAMPED = 'unstamped'
    FUTURE = 'future'
    DUPLICATE = 'duplicate'
    OUT_OF_ORDER = 'out_of_order'
    STALE_ON_ARRIVAL = 'stale_on_arrival'


#: Drops that mean something is wrong upstream (duplicates are normal in lockstep).
FAULT_REASONS = frozenset({DropReason.NONFINITE, DropReason.ABSURD, DropReason.UNSTAMPED,
                           DropReason.FUTURE, DropReason.OUT_OF_ORDER,
                           DropReason.STALE_ON_ARRIVAL})


class Unstamped(enum.Enum):
    """What to do with a message whose stamp is 0 (never set)."""

    #: Drop it (the default everywhere: a message that does not say when it is from is unusable).
    DROP = 'drop'
    #: Take the node time of its arrival as its stamp.
    ARRIVAL = 'arrival'


@dataclass(frozen=True)
class GateConfig:
    """
    Admission rules of one input.

    Attributes
    ----------
    max_age_s:
        A message older than this on arrival (``now_s - stamp_s``) is dropped [s].
    max_future_s:
        A message stamped more than this ahead of ``now_s`` is dropped [s].
    bounds:
        Largest plausible absolute value of each value passed to :meth:`InputGate.admit`, in
        order; ``()`` checks none.
    unstamped:
        Policy for stamp 0.

    """

    max_age_s: float
    max_future_s: float
    bounds: tuple[float, ...] = ()
    unstamped: Unstamped = Unstamped.DROP

    def __post_init__(self) -> None:
        if not (self.max_age_s > 0.0 and math.isfinite(self.max_age_s)):
            raise ValueError(f'max_age_s must be finite and > 0, not {self.max_age_s!r}')
        if not (self.max_future_s >= 0.0 and math.isfinite(self.max_future_s)):
            raise ValueError(f'max_future_s must be finite and >= 0, not {self.max_future_s!r}')


@dataclass(frozen=True, slots=True)
class Admitted:
    """
    A message the gate let through.

    Attributes
    ----------
    stamp_s:
        Its stamp on the node clock [s] (the arrival time for an unstamped one admitted by
        :attr:`Unstamped.ARRIVAL`).
    arrival_s:
        Node time of its arrival [s].
    arrival_mono_s:
        Monotonic time of its arrival [s].

    """

    stamp_s: float
    arrival_s: float
    arrival_mono_s: float

    @property
    def age_on_arrival_s(self) -> float:
        """Return its age when it arrived [s], never negative."""
        return max(0.0, self.arrival_s - self.stamp_s)

    def age_s(self, now_s: float, now_mono_s: float) -> float:
        """Return its age [s]: the larger of the node-clock and the monotonic age."""
        mono_age = self.age_on_arrival_s + (now_mono_s - self.arrival_mono_s)
        return max(now_s - self.stamp_s, mono_age)


class InputGate:
    """
    Admission and freshness of one stamped input (module docstring).

    Parameters
    ----------
    name:
        Input name, the prefix of the counters (``'pose'``, ``'accel_cmd'``).
    config:
        Its rules.

    """

    def __init__(self, name: str, config: GateConfig) -> None:
        self.name = name
        self.config = config
        self.dropped: Counter[DropReason] = Counter()
        self.admitted = 0
        self.last: Admitted | None = None
        #: Why the latest message was dropped (``None`` when it was admitted).
        self.last_drop: DropReason | None = None

    def admit(self, stamp_s: float, values: Sequence[float], now_s: float,
              now_mono_s: float) -> Admitted | None:
        """
        Admit a message stamped ``stamp_s`` [s] with ``values``, arrived at the times given.

        Returns
        -------
        Admitted or None
            The admitted message (also kept as :attr:`last`), or ``None``: dropped and counted.

        """
        reason = self._check(stamp_s, values, now_s)
        if isinstance(reason, DropReason):
            self.dropped[reason] += 1
            self.last_drop = reason
            return None
        self.last_drop = None
        admitted = Admitted(reason, now_s, now_mono_s)
        self.last = admitted
        self.admitted += 1
        return admitted

    def _check(self, stamp_s: float, values: Sequence[float], now_s: float
               ) -> DropReason | float:
        """Return the drop reason, or the stamp to use."""
        cfg = self.config
        if not math.isfinite(stamp_s) or not all(math.isfinite(v) for v in values):
            return DropReason.NONFINITE
        if any(abs(v) > b for v, b in zip(values, cfg.bounds)):
            return DropReason.ABSURD
        if stamp_s == 0.0:
            if cfg.unstamped is Unstamped.DROP:
                return DropReason.UNSTAMPED
            stamp_s = now_s
        if stamp_s - now_s > cfg.max_future_s:
            return DropReason.FUTURE
        if self.last is not None:
            if abs(stamp_s - self.last.stamp_s) <= STAMP_TOLERANCE_S:
                return DropReason.DUPLICATE
            if stamp_s < self.last.stamp_s:
                return DropReason.OUT_OF_ORDER
        if now_s - stamp_s > cfg.max_age_s:
            return DropReason.STALE_ON_ARRIVAL
        return stamp_s

    def age_s(self, now_s: float, now_mono_s: float) -> float:
        """Return the age of the last admitted message [s] (``inf`` before the first)."""
        if self.last is None:
            return math.inf
        return self.last.age_s(now_s, now_mono_s)

    def fresh(self, timeout_s: float, now_s: float, now_mono_s: float) -> bool:
        """Return True if the last admitted message is at most ``timeout_s`` old."""
        return self.age_s(now_s, now_mono_s) <= timeout_s

    def rearm(self) -> None:
        """
        Forget the last admitted message (an explicit request to start again).

        Only on an explicit request (enable, reset, recover): after a clock step back every new
        stamp is older than the last admitted one and stays out of order until then.
        """
        self.last = None

    def counters(self) -> dict[str, int]:
        """Return ``'<name>.<reason>'`` -> count for every reason (zeros included)."""
        return {f'{self.name}.{r.value}': self.dropped[r] for r in DropReason}

    @property
    def faults(self) -> int:
        """Return the number of drops that mean something upstream is wrong."""
        return sum(self.dropped[r] for r in FAULT_REASONS)


__all__ = ['Admitted', 'DropReason', 'FAULT_REASONS', 'GateConfig', 'InputGate',
           'STAMP_TOLERANCE_S', 'Unstamped']

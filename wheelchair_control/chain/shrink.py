"""
Shrink a schedule that breaks an invariant to a smaller one that still breaks it.

Greedy and deterministic (the search's counterpart of hypothesis's shrinking, for schedules
drawn by :func:`~wheelchair_control.chain.schedule.random_schedule`): one candidate at a time,
each a simpler schedule; a candidate that still breaks the invariant is kept, and the passes
repeat until none helps or the budget of runs is spent.  The candidates, in order: cut the run
to shortly after the first violation; drop each fault, request, parameter change, joystick move
and clock offset; make intermittent faults continuous; halve fault durations; a single
joystick source; round onsets and values.
"""

from __future__ import annotations

from dataclasses import replace
import math
from typing import Any, Callable, Iterator

from wheelchair_control.chain.schedule import Schedule

#: Time kept after the first violation when the run is cut [s].
AFTER_VIOLATION_S = 0.5


def breaks(schedule: Schedule, invariant: str, **kwargs: Any) -> float | None:
    """Return when ``schedule`` first breaks ``invariant`` [s], or None."""
    from wheelchair_control.chain.sim import ChainSim

    report = ChainSim(schedule, **kwargs).run()
    violation = report.violations.get(invariant)
    return None if violation is None else violation.t_s


def _without(items: tuple[Any, ...], index: int) -> tuple[Any, ...]:
    return items[:index] + items[index + 1:]


def _candidates(schedule: Schedule, t_violation: float) -> Iterator[Schedule]:
    cut = math.ceil((t_violation + AFTER_VIOLATION_S) * 10.0) / 10.0
    if cut < schedule.duration_s:
        yield replace(schedule, duration_s=cut)
    for name in ('faults', 'requests', 'params', 'joystick', 'clock_offsets'):
        items = getattr(schedule, name)
        for i in range(len(items)):
            changes: dict[str, Any] = {name: _without(items, i)}
            yield replace(schedule, **changes)
    if len(schedule.joystick_sources) > 1:
        for source in schedule.joystick_sources:
            yield replace(schedule, joystick_sources=(source,))
    for i, fault in enumerate(schedule.faults):
        if fault.period_s > 0.0:
            yield replace(schedule, faults=schedule.faults[:i] + (
                replace(fault, period_s=0.0, duty=1.0),) + schedule.faults[i + 1:])
        if fault.duration_s > 0.02:
            yield replace(schedule, faults=schedule.faults[:i] + (
                replace(fault, duration_s=round(fault.duration_s / 2.0, 3)),)
                + schedule.faults[i + 1:])
        rounded = replace(fault, onset_s=round(fault.onset_s, 1),
                          value=round(fault.value, 1) if fault.value else 0.0)
        if rounded != fault:
            yield replace(schedule, faults=schedule.faults[:i] + (rounded,)
                          + schedule.faults[i + 1:])


def shrink(schedule: Schedule, invariant: str, *, budget: int = 80,
           log: Callable[[str], None] | None = None, **kwargs: Any) -> Schedule:
    """
    Return a smaller schedule that still breaks ``invariant`` (``schedule`` if none is found).

    ``budget`` bounds the runs; keyword arguments go to :class:`~.sim.ChainSim`.
    """
    t = breaks(schedule, invariant, **kwargs)
    if t is None:
        return schedule
    runs = 1
    improved = True
    while improved and runs < budget:
        improved = False
        for candidate in _candidates(schedule, t):
            if runs >= budget:
                break
            runs += 1
            t_new = breaks(candidate, invariant, **kwargs)
            if t_new is not None:
                schedule, t = candidate, t_new
                improved = True
                if log is not None:
                    log(f'shrunk: {len(schedule.faults)} faults, {len(schedule.requests)} '
                        f'requests, {schedule.duration_s:g} s ({runs} runs)')
                break
    return schedule


__all__ = ['breaks', 'shrink']

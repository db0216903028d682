"""
The search over fault schedules: N random schedules, tallies of the invariants, worst margins.

:func:`search` draws schedule ``i`` of a search from ``random.Random(f'{seed}-{i}')`` (so a
schedule depends on the seed and its index only, whatever the number of jobs), runs each
through :class:`~wheelchair_control.chain.sim.ChainSim` in ``jobs`` processes, and returns a
:class:`SearchResult`: per invariant the number of schedules that broke it, the worst margin
over all schedules, the violating schedules themselves (to print, or to save as regression
cases with :func:`save_case`), the simulated seconds and the CPU seconds of the runs.

A schedule whose run raised inside the simulator itself (not at a component's callback
boundary, which the ``no_exception`` invariant counts) is reported as ``chain_error``.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import json
import logging
import math
from pathlib import Path
import random
import time
import traceback
from typing import Any, Iterable

from wheelchair_control.chain.invariants import NAMES
from wheelchair_control.chain.schedule import random_schedule, Schedule

#: The name under which a run that crashed the simulator is counted.
CHAIN_ERROR = 'chain_error'
#: Schedules a worker runs per task.
CHUNK = 8


@dataclass
class Case:
    """A schedule that broke an invariant, with what broke."""

    index: int
    schedule: Schedule
    violations: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict (a regression case file's content)."""
        return {'index': self.index, 'violations': self.violations,
                'schedule': self.schedule.to_dict()}


@dataclass
class SearchResult:
    """What a search found."""

    schedules: int = 0
    violations: dict[str, int] = field(default_factory=lambda: dict.fromkeys(NAMES, 0))
    worst_margins: dict[str, float] = field(default_factory=dict)
    cases: list[Case] = field(default_factory=list)
    simulated_s: float = 0.0
    cpu_s: float = 0.0
    wall_s: float = 0.0
    stops_checked: int = 0

    @property
    def violated(self) -> int:
        """Return the number of schedules that broke an invariant."""
        return len(self.cases)

    def as_json(self) -> dict[str, Any]:
        """Return the ``--json`` document: ``{"search": {...}}``."""
        return {'search': {
            'schedules': self.schedules,
            'violations': dict(self.violations),
            'simulated_s': round(self.simulated_s, 3),
            'cpu_s': round(self.cpu_s, 3),
            'wall_s': round(self.wall_s, 3),
            'real_time_factor': round(self.simulated_s / self.cpu_s, 2) if self.cpu_s else None,
            'worst_margins': {k: round(v, 6) for k, v in self.worst_margins.items()},
            'stops_checked': self.stops_checked,
            'violating_schedules': [c.index for c in self.cases],
        }}


def schedule_for(seed: int, index: int) -> Schedule:
    """Return schedule ``index`` of the search with ``seed``."""
    return random_schedule(random.Random(f'{seed}-{index}'))


def quiet() -> None:
    """Silence the cores' logging (a search logs thousands of stops; errors still show)."""
    logging.getLogger('wheelchair_control').setLevel(logging.CRITICAL)


def run_one(schedule: Schedule) -> dict[str, Any]:
    """Run one schedule; return its report as a dict (or the simulator's error)."""
    from wheelchair_control.chain.sim import ChainSim

    quiet()
    start = time.process_time()
    try:
        report = ChainSim(schedule).run()
    except Exception as err:  # noqa: B902 - a simulator bug is reported, not raised
        return {'violations': {CHAIN_ERROR: {'invariant': CHAIN_ERROR, 't_s': math.nan,
                                             'margin': -1.0,
                                             'detail': ''.join(traceback.format_exception(
                                                 type(err), err, err.__traceback__))[-2000:]}},
                'margins': {}, 'simulated_s': 0.0, 'cpu_s': time.process_time() - start,
                'stops_checked': 0}
    return report.as_dict()


def _run_chunk(seed: int, indices: list[int]) -> list[tuple[int, dict[str, Any]]]:
    return [(i, run_one(schedule_for(seed, i))) for i in indices]


def _merge(result: SearchResult, index: int, report: dict[str, Any], seed: int) -> None:
    result.schedules += 1
    result.simulated_s += report['simulated_s']
    result.cpu_s += report['cpu_s']
    result.stops_checked += report.get('stops_checked', 0)
    for name, margin in report['margins'].items():
        if name not in result.worst_margins or margin < result.worst_margins[name]:
            result.worst_margins[name] = margin
    if report['violations']:
        for name in report['violations']:
            result.violations[name] = result.violations.get(name, 0) + 1
        result.cases.append(Case(index, schedule_for(seed, index), report['violations']))


def search(count: int, seed: int = 0, jobs: int = 1,
           indices: Iterable[int] | None = None) -> SearchResult:
    """
    Run ``count`` schedules of the search ``seed`` in ``jobs`` processes.

    Parameters
    ----------
    count:
        Number of schedules (``indices`` 0 to count - 1 unless ``indices`` is given).
    seed:
        Seed of the search.
    jobs:
        Worker processes (1: in this process).
    indices:
        The schedule indices to run instead.

    """
    wanted = list(indices) if indices is not None else list(range(count))
    result = SearchResult()
    start = time.monotonic()
    if jobs <= 1:
        for index in wanted:
            _merge(result, index, run_one(schedule_for(seed, index)), seed)
    else:
        chunks = [wanted[i:i + CHUNK] for i in range(0, len(wanted), CHUNK)]
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for done in pool.map(_run_chunk, [seed] * len(chunks), chunks):
                for index, report in done:
                    _merge(result, index, report, seed)
    result.cases.sort(key=lambda c: c.index)
    result.wall_s = time.monotonic() - start
    return result


def save_case(directory: Path, case: Case, seed: int) -> Path:
    """Write ``case`` as a regression case file ``seed<S>-<index>.json`` in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f'seed{seed}-{case.index}.json'
    path.write_text(json.dumps(case.as_dict(), indent=1, sort_keys=True) + '\n',
                    encoding='utf-8')
    return path


def load_case(path: Path) -> tuple[Schedule, dict[str, Any]]:
    """Return the schedule of a regression case file and what it recorded."""
    data = json.loads(Path(path).read_text(encoding='utf-8'))
    return Schedule.from_dict(data['schedule']), data


def summary_lines(result: SearchResult) -> list[str]:
    """Return the tallies and worst margins as text lines."""
    rtf = result.simulated_s / result.cpu_s if result.cpu_s else math.nan
    lines = [f'{result.schedules} schedules, {result.simulated_s:.0f} s simulated in '
             f'{result.cpu_s:.1f} s CPU ({rtf:.1f}x real time), {result.wall_s:.1f} s wall; '
             f'{result.stops_checked} expected stops checked; '
             f'{result.violated} schedules broke an invariant']
    lines.append(f'{"invariant":32s} {"schedules":>9s} {"worst margin":>13s}')
    for name in (*NAMES, CHAIN_ERROR):
        count = result.violations.get(name, 0)
        if name == CHAIN_ERROR and not count:
            continue
        margin = result.worst_margins.get(name)
        text = f'{margin:13.4f}' if margin is not None else f'{"-":>13s}'
        lines.append(f'{name:32s} {count:9d} {text}')
    return lines


__all__ = ['CHAIN_ERROR', 'Case', 'SearchResult', 'load_case', 'run_one', 'save_case',
           'schedule_for', 'search', 'summary_lines']

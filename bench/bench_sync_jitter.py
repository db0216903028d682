"""
Benchmark: the SYNC loop's period jitter, normal scheduling against ``realtime.priority``.

Run (root, or a user with rtprio): ``.venv/bin/python bench/bench_sync_jitter.py [--seconds 10]``.

The bridge's own loop (``can.bridge_loop.run_every``, 100 Hz) runs a light step (time stamps
only: what is measured is the scheduling, not the bus) in a thread, first at normal priority,
then under ``SCHED_FIFO`` (``can.realtime.apply_realtime``, priority 80), each while a
competing load runs: one busy process per core at nice -10, a higher priority than the loop's
normal one (the issue's CPU starvation).  Both variants run in the same run, alternating in
windows of ``--seconds / 4``, so that they see the same machine.  Reported per variant: the
period's deviation from 10 ms, p50 / p99 / max [ms], and the periods longer than 2 (late
SYNCs the drives' RPDO deadline would see).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import threading
import time

import numpy as np

from wheelchair_control.can.bridge_loop import run_every
from wheelchair_control.can.realtime import apply_realtime

PERIOD_S = 0.01
#: SCHED_FIFO priority of the real-time variant.
PRIORITY = 80
#: Niceness of the competing load (a higher priority than the loop's normal one).
LOAD_NICE = -10


def _burn(stop: multiprocessing.synchronize.Event) -> None:  # type: ignore[name-defined]
    os.nice(LOAD_NICE)
    while not stop.is_set():
        for _ in range(10000):
            pass


def _window(seconds: float, priority: int) -> np.ndarray:
    """Return the periods [s] of the loop over one window (its own thread)."""
    stamps: list[float] = []
    stop = threading.Event()
    warnings: list[str] = []

    def loop() -> None:
        if priority:
            warnings.extend(apply_realtime(priority))
        run_every(PERIOD_S, stop, lambda: stamps.append(time.monotonic()))

    thread = threading.Thread(target=loop)
    thread.start()
    time.sleep(seconds)
    stop.set()
    thread.join()
    if warnings:
        raise SystemExit('bench_sync_jitter: ' + '; '.join(warnings))
    return np.diff(np.array(stamps))


def main() -> None:
    """Run the two variants under load and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    stop = multiprocessing.Event()
    burners = [multiprocessing.Process(target=_burn, args=(stop,), daemon=True)
               for _ in range(os.cpu_count() or 1)]
    for p in burners:
        p.start()
    periods: dict[str, list[np.ndarray]] = {'normal': [], f'SCHED_FIFO {PRIORITY}': []}
    try:
        time.sleep(0.5)
        for _ in range(2):
            for name in periods:
                periods[name].append(_window(args.seconds / 4,
                                             PRIORITY if name != 'normal' else 0))
    finally:
        stop.set()
        for p in burners:
            p.join(timeout=2.0)
    print(f'SYNC loop at 100 Hz, {len(burners)} busy processes at nice {LOAD_NICE}, '
          f'{args.seconds:g} s in all')
    print(f'{"variant":16s} {"periods":>8s} {"p50 [ms]":>9s} {"p99 [ms]":>9s} {"max [ms]":>9s}'
          f' {"> 2 periods":>12s}')
    for name, parts in periods.items():
        p = np.concatenate(parts)
        dev = np.abs(p - PERIOD_S) * 1e3
        late = int(np.sum(p > 2 * PERIOD_S))
        print(f'{name:16s} {len(p):8d} {np.percentile(dev, 50):9.3f} '
              f'{np.percentile(dev, 99):9.3f} {dev.max():9.3f} {late:12d}')


if __name__ == '__main__':
    main()

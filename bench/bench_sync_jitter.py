"""
Benchmark: the SYNC loop's period jitter, normal scheduling against ``realtime.priority``.

Run (root, or a user with rtprio): ``.venv/bin/python bench/bench_sync_jitter.py [--seconds 10]``.

The bridge's own loop (``can.bridge_loop.run_every``, 100 Hz) runs a light step (time stamps
only: what is measured is the scheduling, not the bus) in a thread, first at normal priority,
then under ``SCHED_FIFO`` (``can.realtime.apply_realtime``, priority 80), each while a
competing load runs: one busy process per core at nice -10, a higher priority than the loop's
normal one (the issue's CPU starvation).  Two more variants have a **busy neighbour**: another
thread of the same process doing Python work (an executor's callbacks: it holds the GIL the
loop's step needs), with the SYNC thread alone under ``SCHED_FIFO`` (the neighbour starves with
the GIL held: a priority inversion) and with the process's other threads one below it
(``apply_realtime``'s ``others_priority``, what the bridge does).  Each window runs in a
process of its own (a FIFO setting must not outlive it); the variants alternate in windows of
``--seconds / (2 * variants)``, so that they see the same machine.  Reported per variant: the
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


#: Variants: name -> (SYNC thread priority, others' priority or None, busy neighbour).
VARIANTS = {'normal': (0, None, False),
            f'SCHED_FIFO {PRIORITY}': (PRIORITY, None, False),
            f'FIFO {PRIORITY}, busy neighbour': (PRIORITY, None, True),
            f'FIFO {PRIORITY}+{PRIORITY - 1}, neighbour': (PRIORITY, PRIORITY - 1, True)}


def _neighbour(stop: threading.Event) -> None:
    """Python work with the GIL, a millisecond's rest between (an executor's callbacks)."""
    while not stop.is_set():
        sum(i * i for i in range(2000))
        time.sleep(0.001)


def _window_in_process(seconds: float, priority: int, others: int | None, busy: bool,
                       out: multiprocessing.Queue) -> None:  # type: ignore[type-arg]
    stamps: list[float] = []
    stop = threading.Event()
    warnings: list[str] = []
    if busy:
        threading.Thread(target=_neighbour, args=(stop,), daemon=True).start()

    def loop() -> None:
        if priority:
            warnings.extend(apply_realtime(priority, (), others))
        run_every(PERIOD_S, stop, lambda: stamps.append(time.monotonic()))

    thread = threading.Thread(target=loop)
    thread.start()
    time.sleep(seconds)
    stop.set()
    thread.join()
    out.put((warnings, stamps))


def _window(seconds: float, priority: int, others: int | None = None,
            busy: bool = False) -> np.ndarray:
    """Return the periods [s] of the loop over one window (in a process of its own)."""
    queue: multiprocessing.Queue = multiprocessing.Queue()  # type: ignore[type-arg]
    proc = multiprocessing.Process(target=_window_in_process,
                                   args=(seconds, priority, others, busy, queue))
    proc.start()
    warnings, stamps = queue.get(timeout=seconds + 30.0)
    proc.join(10.0)
    if warnings:
        raise SystemExit('bench_sync_jitter: ' + '; '.join(warnings))
    return np.diff(np.array(stamps))


def main() -> None:
    """Run the variants under load and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    stop = multiprocessing.Event()
    burners = [multiprocessing.Process(target=_burn, args=(stop,), daemon=True)
               for _ in range(os.cpu_count() or 1)]
    for p in burners:
        p.start()
    periods: dict[str, list[np.ndarray]] = {name: [] for name in VARIANTS}
    try:
        time.sleep(0.5)
        for _ in range(2):
            for name, (priority, others, busy) in VARIANTS.items():
                periods[name].append(_window(args.seconds / (2 * len(VARIANTS)), priority,
                                             others, busy))
    finally:
        stop.set()
        for p in burners:
            p.join(timeout=2.0)
    print(f'SYNC loop at 100 Hz, {len(burners)} busy processes at nice {LOAD_NICE}, '
          f'{args.seconds:g} s in all')
    print(f'{"variant":30s} {"periods":>8s} {"p50 [ms]":>9s} {"p99 [ms]":>9s} {"max [ms]":>9s}'
          f' {"> 2 periods":>12s}')
    for name, parts in periods.items():
        p = np.concatenate(parts)
        dev = np.abs(p - PERIOD_S) * 1e3
        late = int(np.sum(p > 2 * PERIOD_S))
        print(f'{name:30s} {len(p):8d} {np.percentile(dev, 50):9.3f} '
              f'{np.percentile(dev, 99):9.3f} {dev.max():9.3f} {late:12d}')


if __name__ == '__main__':
    main()

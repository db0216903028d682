"""
Benchmark: the localhost bus path alone, under the availability run's competing load.

Run (root, or a user with rtprio): ``.venv/bin/python bench/bench_bus_path.py [--seconds 240]``.

The availability run (``wheelchair-faults --availability``, BENCHMARKS.md) times SYNC and RPDO
arrivals at the simulated drives, behind the fault campaign's localhost bus server
(python-can-remote, a websocket server at ``SCHED_FIFO`` 90).  This takes the chair's stack out
of that path to see what the path itself costs: a **bare sender** in a process of its own (a
SYNC and the two RPDOs every 10 ms on an absolute schedule, :func:`run_every` as the bridge's
SYNC loop, no Python work between) sends through the same server to a receiver at the drives'
priority, timed as the drives are timed.  Variants, alternating in windows so that all see the
same machine: the sender at ``SCHED_FIFO`` 80 (the bridge's ``realtime.priority``) without and
with the load (one busy process per core at nice -10 in seeded bursts of 1-3 s, the
availability run's :class:`BurstLoad`), and the sender at normal priority with the load.
Reported per variant: the SYNC period's deviation from 10 ms and the SYNC-to-RPDO latency (a
SYNC to each drive's next set-point), p50 / p99 / max [ms].  If the bare sender's figures match
the stack's, the stalls are the bus server's, which a chair (SocketCAN) does not have.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import can
import numpy as np

from wheelchair_control.faults.availability import BurstLoad
from wheelchair_control.faults.bus import enter_world_priority, LocalBusServer

SYNC_ID = 0x080
RPDO_IDS = (0x201, 0x202)
PERIOD_S = 0.01

#: The bare sender (run in its own process): SYNC and two RPDOs every 10 ms until killed.
SENDER = r"""
import os, sys, threading, can
from wheelchair_control.can.bridge_loop import run_every
priority = int(sys.argv[2])
if priority > 0:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
else:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
bus = can.Bus(interface='remote', channel=sys.argv[1])
sync = can.Message(arbitration_id=0x080, data=b'', is_extended_id=False)
rpdos = [can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False)
         for i in (0x201, 0x202)]
def step():
    bus.send(sync)
    for m in rpdos:
        bus.send(m)
run_every(0.01, threading.Event(), step)
"""

#: Variants: name -> (sender's SCHED_FIFO priority or 0, competing load).
VARIANTS = {'sender FIFO 80, no load': (80, False),
            'sender FIFO 80, load': (80, True),
            'sender normal priority, load': (0, True)}


class Receiver:
    """Times SYNC and RPDO arrivals (monotonic) in a thread at the world's priority."""

    def __init__(self, url: str) -> None:
        self.bus = can.Bus(interface='remote', channel=url)
        self.window: list[tuple[int, float]] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.1)
            if msg is not None and self.window is not None:
                self.window.append((msg.arbitration_id, time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.shutdown()


def figures(frames: list[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Return (|SYNC period - 10 ms|, SYNC-to-next-RPDO latencies) [ms] of one window."""
    syncs = np.array([t for i, t in frames if i == SYNC_ID])
    period_dev = np.abs(np.diff(syncs) - PERIOD_S) * 1e3
    latencies = []
    for rid in RPDO_IDS:
        rpdos = np.array([t for i, t in frames if i == rid])
        idx = np.searchsorted(rpdos, syncs[:-1], side='right')
        ok = idx < len(rpdos)
        latencies.append((rpdos[idx[ok]] - syncs[:-1][ok]) * 1e3)
    return period_dev, np.concatenate(latencies)


def _pct(values: np.ndarray) -> str:
    return ' | '.join(f'{np.percentile(values, q):.3f}' for q in (50, 99)) + \
        f' | {np.max(values):.1f}'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=240.0, help='total run time [s]')
    parser.add_argument('--windows', type=int, default=4, help='windows per variant')
    parser.add_argument('--seed', type=int, default=0, help="the load's bursts")
    args = parser.parse_args()
    if not enter_world_priority():
        sys.exit('bench_bus_path: needs SCHED_FIFO (root or rtprio)')
    server = LocalBusServer()
    receiver = Receiver(server.url)
    window_s = args.seconds / (len(VARIANTS) * args.windows)
    results: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {v: [] for v in VARIANTS}
    try:
        for w in range(args.windows):
            for name, (priority, load) in VARIANTS.items():
                sender = subprocess.Popen([sys.executable, '-c', SENDER, server.url,
                                           str(priority)],
                                          preexec_fn=lambda: os.sched_setscheduler(
                                              0, os.SCHED_OTHER, os.sched_param(0)))
                time.sleep(1.0)  # connected and running
                burst = BurstLoad(args.seed * 100 + w) if load else None
                receiver.window = []
                if burst is not None:
                    burst.start()
                time.sleep(window_s)
                frames, receiver.window = receiver.window, None
                if burst is not None:
                    burst.stop()
                sender.kill()
                sender.wait()
                results[name].append(figures(frames))
                print(f'window {w + 1}/{args.windows} {name}: {len(frames)} frames',
                      flush=True)
    finally:
        receiver.close()
        server.close()
    print('\n| variant | SYNC periods | period deviation p50 / p99 / max [ms] | '
          'SYNC-to-RPDO p50 / p99 / max [ms] |')
    print('|---|---:|---:|---:|')
    for name, windows in results.items():
        dev = np.concatenate([d for d, _ in windows])
        lat = np.concatenate([lt for _, lt in windows])
        print(f'| {name} | {len(dev)} | {_pct(dev)} | {_pct(lat)} |')


if __name__ == '__main__':
    main()

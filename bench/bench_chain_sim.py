"""
Benchmark of the deterministic chain simulator (``wheelchair_control.chain``): speed.

Run: ``.venv/bin/python bench/bench_chain_sim.py [--schedules 40] [--jobs 2] [--parallel 40]``.
Everything is ROS-free and in this process (and ``--jobs`` worker processes):

- **real-time factor** on one core: simulated seconds / CPU seconds of the first
  ``--schedules`` schedules of the search with seed 0 (faults, twins of the runs whose fault
  bounds were breached, everything a search does);
- **schedules per 10 minutes** with ``--jobs`` processes: the wall time of ``--parallel``
  schedules of the same search, extrapolated;
- **where the time goes**: one fault-free 6 s line under cProfile, the share of the cores
  (``BridgeCore``, ``ControlLoop``, the trajectory publisher) against the simulator's own work
  (drives, chair, bus, streams, invariants).  cProfile slows everything; the shares are what
  it tells.

The machine may be shared: CPU seconds (``time.process_time``) are what the factor divides by,
so other load slows the wall-clock figure only.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from wheelchair_control.chain.schedule import Schedule, TrajectorySpec
from wheelchair_control.chain.search import quiet, search
from wheelchair_control.chain.sim import ChainSim

#: The cores' entry points in the simulator (their cumulative time is the cores').
CORE_ENTRIES = ('_guard_bridge', '_guard_controller', 'tick')


def profile_shares() -> tuple[float, dict[str, float]]:
    """Return (total s, share by part) of a fault-free 6 s line under cProfile."""
    sim = ChainSim(Schedule(6.0, TrajectorySpec('line', 0.8, 0.0, 8.0, 1.0)))
    profiler = cProfile.Profile()
    profiler.enable()
    sim.run()
    profiler.disable()
    stats = pstats.Stats(profiler)
    total = max(v[3] for v in stats.stats.values())  # type: ignore[attr-defined]
    parts: dict[str, float] = {}
    for (filename, _, name), (_, _, _, cumtime, _) in stats.stats.items():  # type: ignore
        if filename.endswith('chain/sim.py') and name in ('_guard_bridge', '_guard_controller'):
            parts['bridge core' if 'bridge' in name else 'controller core'] = cumtime
        elif filename.endswith('core/reference_publisher.py') and name == 'tick':
            parts['trajectory publisher'] = cumtime
        elif filename.endswith('chain/bus.py') and name in ('step', 'on_frame'):
            parts['drives (physics, frames)'] = parts.get('drives (physics, frames)', 0.0) \
                + cumtime
        elif filename.endswith('chain/invariants.py') and name == 'check':
            parts['invariants'] = cumtime
        elif filename.endswith('chain/sim.py') and name == 'step':
            parts['chair'] = cumtime
    parts['simulator loop, streams, rest'] = total - sum(parts.values())
    return total, {k: v / total for k, v in parts.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--schedules', type=int, default=40,
                        help='schedules for the real-time factor (one core)')
    parser.add_argument('--jobs', type=int, default=2, help='processes for the throughput')
    parser.add_argument('--parallel', type=int, default=40,
                        help='schedules for the throughput with --jobs')
    parser.add_argument('--seed', type=int, default=0, help='search seed')
    args = parser.parse_args()
    quiet()
    one = search(args.schedules, seed=args.seed, jobs=1)
    rtf = one.simulated_s / one.cpu_s
    print(f'real-time factor, one core: {rtf:.1f}x ({one.simulated_s:.0f} s simulated in '
          f'{one.cpu_s:.1f} s CPU, {args.schedules} schedules of seed {args.seed}, '
          f'{one.simulated_s / args.schedules:.1f} s each; {one.violated} broke an invariant)')
    start = time.monotonic()
    many = search(args.parallel, seed=args.seed + 1, jobs=args.jobs)
    wall = time.monotonic() - start
    per_10_min = args.parallel / wall * 600.0
    print(f'throughput, --jobs {args.jobs}: {args.parallel} schedules in {wall:.1f} s wall = '
          f'{per_10_min:.0f} schedules per 10 min (CPU {many.cpu_s:.1f} s, '
          f'{many.simulated_s / many.cpu_s:.1f}x real time per process)')
    total, shares = profile_shares()
    print(f'where the time goes (a fault-free 6 s line under cProfile, {total:.2f} s):')
    for name, share in sorted(shares.items(), key=lambda kv: -kv[1]):
        print(f'  {name:32s} {100.0 * share:5.1f} %')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""
Benchmark: a full garbage collection in the chair stack's process, before and after the freeze.

Run: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=47 .venv/bin/python
bench/bench_gc_pause.py [--collections 10]``.

A full (generation 2) collection walks every object the collector tracks, with the GIL held,
in whichever thread allocated last; in the bridge that may be the SYNC thread, and every other
thread waits for the GIL meanwhile.  ``nodes.common.spin_nodes`` therefore calls
:func:`~wheelchair_control.nodes.common.freeze_heap` once the nodes are built.  This builds the
chair's three nodes in one process as ``chair_stack`` does (the chair's params files; the bridge
on python-can's ``virtual`` bus with the two simulated drives in the same process, which add
their own objects), spins them for ``--spin-s`` so that the drives are enabled and the caches
filled, then times ``--collections`` full collections, freezes the heap as the executables do,
spins again and times as many.  Reported: the tracked objects and the collections' p50 / max
[ms] before and after, and the ratio of the medians (after / before, in the same process).
"""

from __future__ import annotations

import argparse
import gc
from pathlib import Path
import threading
import time
import uuid

import numpy as np
import rclpy

from wheelchair_control.can.sim_drive import SimDriveParams
from wheelchair_control.can.sim_drives import start_sim_drives
from wheelchair_control.nodes.chair_stack import ChairStack
from wheelchair_control.nodes.common import freeze_heap, make_executor

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FILES = ('can_bridge_sim.yaml', 'controller_chair.yaml', 'trajectory_publisher_chair.yaml')


def time_collections(count: int) -> np.ndarray:
    """Return the durations of ``count`` full collections [ms]."""
    out = []
    for _ in range(count):
        t0 = time.perf_counter()
        gc.collect()
        out.append((time.perf_counter() - t0) * 1e3)
        time.sleep(0.05)
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--collections', type=int, default=10, help='per phase')
    parser.add_argument('--spin-s', type=float, default=3.0, help='spin before each phase [s]')
    args = parser.parse_args()
    channel = f'bench-gc-{uuid.uuid4().hex}'
    argv = ['bench_gc_pause', '--ros-args']
    for name in FILES:
        argv += ['--params-file', str(CONFIG / name)]
    rclpy.init(args=argv)
    drives = [SimDriveParams(), SimDriveParams(mounted_inverted=True)]
    sim = start_sim_drives(channel, [1, 2], params=drives)
    stack = ChairStack(overrides={'can_bridge': {'can.interface': 'virtual',
                                                 'can.channel': channel}})
    executor = make_executor()
    for node in stack.nodes:
        executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        time.sleep(args.spin_s)
        objects_before = len(gc.get_objects())
        before = time_collections(args.collections)
        frozen = freeze_heap()
        time.sleep(args.spin_s)
        objects_after = len(gc.get_objects())
        after = time_collections(args.collections)
    finally:
        executor.shutdown()
        stack.destroy()
        sim.stop()
        rclpy.try_shutdown()
    print('| phase | objects the collector walks | full collection p50 / max [ms] |')
    print('|---|---:|---:|')
    print(f'| built and spinning | {objects_before:,} | {np.median(before):.2f} / '
          f'{np.max(before):.2f} |')
    print(f'| after `freeze_heap()` ({frozen:,} frozen) | {objects_after:,} | '
          f'{np.median(after):.2f} / {np.max(after):.2f} |')
    print(f'ratio of medians (after / before): {np.median(after) / np.median(before):.3f}')


if __name__ == '__main__':
    main()

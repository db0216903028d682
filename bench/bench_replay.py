"""
Benchmark of bag replay: messages per second, against rosbags' own read and deserialise.

Run: ``.venv/bin/python bench/bench_replay.py``.  A long simulated bag (paper-table1 with 20
circles, ITC, written ROS-free with the bring-up's topics) is made in a temporary directory.
Baseline, in the same run: rosbags ``AnyReader.messages`` + ``deserialize`` of every message
on the replay's four topics (pose, odom, reference, accel_cmd).  Measured on the same
messages:

- read with the fast field decoder (no controller): the fast path alone;
- read (fast path) + open-loop replay through ``ControlLoop`` + accel_cmd comparison;
- read (deserialising every message) + the same replay.

Figures are medians of REPEATS runs; ratios > 1 mean faster than the baseline.
"""

from __future__ import annotations

from pathlib import Path
import statistics
import tempfile
import time

from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores

from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import bag_reader, bag_writer, replay

REPEATS = 5
CIRCLES = 20.0
ROLES = bag_reader.CONTROLLER_INPUTS + ('accel_cmd',)
TOPICS = ('/ground_truth', '/odom', '/reference', '/accel_cmd')


def make_bag(directory: Path) -> tuple[Path, dict]:
    params = resolve_scenario(get_scenario('paper-table1'), extra={
        'trajectory_publisher': {'trajectory.circles': CIRCLES}})
    result = run_once(params, 'itc', 0)
    path = bag_writer.write_messages(directory / 'long',
                                     bag_writer.sim_run_messages(result, 0.1))
    return path, params['controller']


def baseline(path: Path) -> int:
    store = get_typestore(Stores.ROS2_JAZZY)
    count = 0
    with AnyReader([path], default_typestore=store) as reader:
        connections = [c for c in reader.connections if c.topic in TOPICS]
        for con, _, raw in reader.messages(connections=connections):
            reader.deserialize(raw, con.msgtype)
            count += 1
    return count


def fast_read(path: Path) -> int:
    bag = bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, ('accel_cmd',))
    return sum(len(s) for s in bag.series.values())


def replay_with(fast: bool):
    def run(path: Path, controller: dict) -> int:
        bag = bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, ('accel_cmd',),
                                  fast=fast)
        result = replay.replay_open_loop(bag, controller)
        assert result.summary['accel_cmd_max_abs_diff'] <= 1e-9
        return sum(len(s) for s in bag.series.values())
    return run


def rate(fn, *args) -> tuple[float, int]:
    """Return the median messages per second of ``fn(*args)`` and its message count."""
    rates = []
    count = 0
    for _ in range(REPEATS):
        start = time.perf_counter()
        count = fn(*args)
        rates.append(count / (time.perf_counter() - start))
    return statistics.median(rates), count


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path, controller = make_bag(Path(tmp))
        base, n = rate(baseline, path)
        rows = [
            ('fast field decoder, no controller', rate(fast_read, path)[0]),
            ('fast decoder + ControlLoop replay', rate(replay_with(True), path, controller)[0]),
            ('deserialise + ControlLoop replay', rate(replay_with(False), path, controller)[0]),
        ]
    print(f'{n} messages on {len(TOPICS)} topics, median of {REPEATS} runs\n')
    print('| benchmark | messages/s | baseline: rosbags read + deserialise | ratio |')
    print('|---|---|---|---|')
    for name, value in rows:
        print(f'| {name} | {value:,.0f} | {base:,.0f} | {value / base:.2f}x |')


if __name__ == '__main__':
    main()

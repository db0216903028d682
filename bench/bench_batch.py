"""
Benchmark of the batch simulator: candidate-steps per second against the scalar core loop.

Run: ``.venv/bin/python bench/bench_batch.py``.  paper-table1, ITC.  Baseline, in the same run:
``core.runner.run_once`` over SEEDS seeds (one candidate, one seed at a time).  Measured:
``offline.batch_sim.simulate_batch`` with C candidates (gains spread over their search
ranges) by the same SEEDS seeds, for a few C.  A candidate-step is one control step of one
candidate with one seed.  Medians of REPEATS runs.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline.batch_sim import PlantBatch, ReferenceSeries, simulate_batch

REPEATS = 5
SEEDS = tuple(range(20))
CANDIDATES = (1, 10, 100, 500)


def median_time(fn) -> float:
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    params = resolve_scenario(get_scenario('paper-table1'))
    dt = params['controller']['control_period_s']
    reference = ReferenceSeries.from_trajectory(make_trajectory(params['trajectory_publisher']),
                                                dt)
    steps = len(reference)
    plant = PlantBatch.from_params(params['sim_platform'], SEEDS, steps, dt)

    def scalar():
        for seed in SEEDS:
            run_once(params, 'itc', seed)

    base = len(SEEDS) * steps / median_time(scalar)
    print(f'paper-table1 ITC, {steps} steps, {len(SEEDS)} seeds, median of {REPEATS} runs\n')
    print('| candidates x seeds | candidate-steps/s | baseline: scalar run_once | ratio |')
    print('|---|---|---|---|')
    for count in CANDIDATES:
        candidates = {'itc.k_x': np.geomspace(0.1, 19.0, count),
                      'itc.k_y': np.geomspace(0.1, 40.0, count)[::-1]}

        def batch(c=candidates):
            simulate_batch(params['controller'], 'itc', reference, plant, dt, c)

        value = count * len(SEEDS) * steps / median_time(batch)
        print(f'| {count} x {len(SEEDS)} | {value:,.0f} | {base:,.0f} | {value / base:.1f}x |')


if __name__ == '__main__':
    main()

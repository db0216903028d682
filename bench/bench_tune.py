"""
Benchmark of tuning ``paper-table1`` (ITC, the wheelchair-tune defaults): wall time.

Run: ``.venv/bin/python bench/bench_tune.py``.  The budget is 60 s.  Baseline, in the same
run: the time the scalar core loop (``core.runner.run_once``) would take for the same number
of simulations (candidates evaluated x training seeds, plus the validation runs), estimated
from timing it on 20 seeds.
"""

from __future__ import annotations

import statistics
import time

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import tuner
from wheelchair_control.offline.batch_sim import ReferenceSeries

BUDGET_S = 60.0
TRAIN_SEEDS = 20
TEST_SEEDS = 20


def main() -> None:
    scenario = get_scenario('paper-table1')
    start = time.perf_counter()
    params = resolve_scenario(scenario)
    dt = params['controller']['control_period_s']
    reference = ReferenceSeries.from_trajectory(make_trajectory(params['trajectory_publisher']),
                                                dt)
    problem = tuner.TuneProblem(
        params['controller'], 'itc', reference, params['sim_platform'], dt,
        tuple(range(tuner.TRAIN_SEED_BASE, tuner.TRAIN_SEED_BASE + TRAIN_SEEDS)),
        tuple(range(TEST_SEEDS)), tuner.default_names('itc', params['controller']),
        source='paper-table1', paper=scenario.paper['itc'])
    result = tuner.tune(problem)
    elapsed = time.perf_counter() - start

    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        for seed in range(20):
            run_once(params, 'itc', seed)
        times.append((time.perf_counter() - t0) / 20)
    per_run = statistics.median(times)
    simulations = result.evaluations * TRAIN_SEEDS + 2 * (TRAIN_SEEDS + TEST_SEEDS)
    scalar = simulations * per_run
    held = result.metrics['tuned']['held_out']
    paper = scenario.paper['itc']
    print(f'{result.generations} generations, {result.evaluations} candidates, '
          f'{simulations} simulations of {len(reference)} steps\n')
    print('| benchmark | wall time | baseline: scalar loop, same simulations | ratio | budget |')
    print('|---|---|---|---|---|')
    print(f'| wheelchair-tune paper-table1 (ITC, 6 parameters) | {elapsed:.1f} s | '
          f'{scalar:.0f} s | {scalar / elapsed:.0f}x faster | '
          f'{"within" if elapsed <= BUDGET_S else "OVER"} {BUDGET_S:.0f} s |')
    print(f'\nheld-out MSE_x {held["mse_x"]:.3e} (paper {paper["mse_x"]:.3e}), '
          f'MSE_y {held["mse_y"]:.3e} (paper {paper["mse_y"]:.3e})')


if __name__ == '__main__':
    main()

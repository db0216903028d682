"""
Benchmark of the algorithm layer: one control step, and whole-scenario simulation speed.

Run: ``.venv/bin/python bench/bench_core.py`` (or ``make bench``).  Each figure is measured
against a baseline in the same process and reported as a ratio, because these machines are
shared and absolute times wander:

- control step (ITC + MRAC, with limits), microseconds per call, against a baseline of one
  plain-Python unicycle Euler update with the same inputs (the least any control loop does);
- ``paper-table1`` simulated seconds per wall second, closed loop, against the open loop (the
  same trajectory and platform, no controller).
"""

from __future__ import annotations

import math
import statistics
import time

from wheelchair_control.core.config import make_controller, make_platform, make_trajectory
from wheelchair_control.core.controller import Command, Measurement
from wheelchair_control.core.runner import control_period, run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.core.simulate import step_count

REPEATS = 7
STEPS = 20000


def per_call_us(fn, n: int) -> float:
    """Return the median over REPEATS of the time per call of ``fn(i)`` [us]."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        for i in range(n):
            fn(i)
        times.append((time.perf_counter() - start) / n * 1e6)
    return statistics.median(times)


def bench_step() -> dict[str, float]:
    params = resolve_scenario(get_scenario('paper-table1'))
    trajectory = make_trajectory(params['trajectory_publisher'])
    refs = [trajectory.sample(0.1 * k) for k in range(262)]
    meas = [Measurement(r.x_c + 0.01, r.y_c - 0.01, r.theta + 0.01, r.v, r.omega) for r in refs]
    out = {}
    for ctrl in ('itc', 'ktc'):
        controller = make_controller(params['controller'], ctrl)

        def step(i, c=controller):
            k = i % 262
            if k == 0:
                c.reset()
            c.step(0.1, meas[k], refs[k])

        out[f'{ctrl}_us'] = per_call_us(step, STEPS)
    state = [0.0, 0.0, 0.0]

    def baseline(i):
        m = meas[i % 262]
        state[0] += m.v * math.cos(m.theta) * 0.1
        state[1] += m.v * math.sin(m.theta) * 0.1
        state[2] += m.omega * 0.1

    out['baseline_us'] = per_call_us(baseline, STEPS)
    return out


def bench_simulation() -> dict[str, float]:
    params = resolve_scenario(get_scenario('paper-table1'))
    dt = control_period(params)
    duration = make_trajectory(params['trajectory_publisher']).duration_s
    runs = 20

    def closed():
        for seed in range(runs):
            run_once(params, 'itc', seed)

    def open_loop():
        for seed in range(runs):
            trajectory = make_trajectory(params['trajectory_publisher'])
            platform = make_platform(params['sim_platform'], seed)
            for k in range(step_count(duration, dt)):
                trajectory.sample(k * dt)
                platform.measurement()
                platform.step(dt, Command(0.0, 0.0))

    out = {}
    for name, fn in (('closed', closed), ('open', open_loop)):
        times = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        out[f'{name}_sim_s_per_wall_s'] = runs * duration / statistics.median(times)
    return out


def main() -> None:
    step = bench_step()
    sim = bench_simulation()
    print('| benchmark | figure | baseline (same run) | ratio |')
    print('|---|---|---|---|')
    for ctrl in ('itc', 'ktc'):
        print(f'| {ctrl.upper()} + MRAC control step | {step[ctrl + "_us"]:.2f} us | '
              f'unicycle Euler update {step["baseline_us"]:.2f} us | '
              f'{step[ctrl + "_us"] / step["baseline_us"]:.1f}x |')
    print(f'| paper-table1 closed loop (ITC) | {sim["closed_sim_s_per_wall_s"]:.0f} sim s / s '
          f'| open loop {sim["open_sim_s_per_wall_s"]:.0f} sim s / s | '
          f'{sim["closed_sim_s_per_wall_s"] / sim["open_sim_s_per_wall_s"]:.2f}x |')


if __name__ == '__main__':
    main()

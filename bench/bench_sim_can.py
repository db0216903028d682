"""
Tracking through the bus: ``wheelchair-bringup sim-can`` against ``sim``, same params and seeds.

Run: ``.venv/bin/python bench/bench_sim_can.py [--seeds 3]``.  Both back-ends run the paper's
line-then-circle scenario on the wall clock with ``config/controller_sim_can.yaml`` added to the
simulation files; the figure is each MSE's mean over seeds for ``sim-can`` (controller -> CAN
bridge -> simulated CiA 402 drives -> chair) as a ratio to the ``sim_platform`` closed loop
measured in the same run (the issue's aim: within 50 %), on the wall clock and in lockstep (the
core simulator, which lockstep ``sim`` equals), with the worst seed's ratio to the latter.
"""

from __future__ import annotations

import argparse
import os
import random

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))

import rclpy  # noqa: E402

from wheelchair_control.core.runner import run_once  # noqa: E402
from wheelchair_control.nodes import bringup  # noqa: E402

MSE = ('mse_x', 'mse_y', 'mse_theta')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=3)
    args = parser.parse_args()
    files = bringup.default_params_files() + [bringup.config_dir() / 'controller_sim_can.yaml']
    runs: dict[str, list] = {'sim-can': [], 'sim': []}
    rclpy.init()
    try:
        for seed in range(args.seeds):
            for backend in runs:
                setup = bringup.resolve(backend, files, seed=seed, realtime=True)
                runs[backend].append(bringup.run(setup, timeout_s=120.0).metrics)
    finally:
        rclpy.try_shutdown()
    lockstep = [run_once(bringup.resolve('sim', files, seed=seed).params, 'itc', seed).metrics
                for seed in range(args.seeds)]
    print(f'paper line-then-circle, ITC, seeds 0-{args.seeds - 1}, wall clock\n')
    for backend, metrics in runs.items():
        per_seed = ', '.join(f'({m.mse_x:.2e}, {m.mse_y:.2e}, {m.mse_theta:.2e})'
                             for m in metrics)
        print(f'{backend} per seed (MSE_x, MSE_y, MSE_theta): {per_seed}')
    print()
    print('| MSE | sim-can | baseline: sim, wall clock | ratio | baseline: sim, lockstep '
          '| ratio | worst seed | aim |')
    print('|---|---|---|---|---|---|---|---|')
    for key in MSE:
        can = sum(getattr(m, key) for m in runs['sim-can']) / args.seeds
        sim = sum(getattr(m, key) for m in runs['sim']) / args.seeds
        core = sum(getattr(m, key) for m in lockstep) / args.seeds
        worst = max(getattr(m, key) / getattr(c, key) for m, c in zip(runs['sim-can'], lockstep))
        verdict = 'met' if max(can / sim, can / core, worst) <= 1.5 else 'missed'
        print(f'| {key} | {can:.3e} | {sim:.3e} | {can / sim:.2f}x | {core:.3e} | '
              f'{can / core:.2f}x | {worst:.2f}x | <= 1.5x: {verdict} |')


if __name__ == '__main__':
    main()

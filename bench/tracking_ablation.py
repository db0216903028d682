"""
What sets ITC's lateral error on the chair's trajectories: one factor changed at a time.

    PYTHONPATH=. python bench/tracking_ablation.py [--seeds N] [--jobs 2]

Each variant runs the five chair trajectories (``line``, ``arc``, ``figure-eight``,
``reversing``, ``waypoints``) on the chair plant as ``wheelchair-sim --scenario NAME
--controllers itc`` does, with ``config/controller_chair.yaml`` and some values changed
(controller, plant or trajectory); it prints, per trajectory, the max lateral error of G
(mean over the seeds / worst seed, in cm).  ``before`` is the chair file of issue 10 (K_y = 2,
theta(0) = (1, 1, 1, 1), no drive-lag model, no lead); the variants below it
change one thing of ``before``: the limits, the MRAC's adaptation and initial values, the
feed-forward, the reference's smoothness, the drives.  BENCHMARKS.md ("Lateral error on the
chair's trajectories") quotes this run.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import sys
from typing import Any

import numpy as np

from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario

TRAJECTORIES = ('line', 'arc', 'figure-eight', 'reversing', 'waypoints')

#: The chair file of issue 10, before issue 18, as values over the shipped file.
BEFORE = {'itc.k_y': 2.0, 'itc.theta_init': [1.0, 1.0, 1.0, 1.0],
          'mrac.linear.drive_tau_s': 0.0, 'mrac.angular.drive_tau_s': 0.0,
          'feedforward.linear.lead_s': 0.0, 'feedforward.angular.lead_s': 0.0}
_NO_LIMITS = {'limits.linear.max_acceleration': 20.0, 'limits.linear.max_deceleration': 20.0,
              'limits.angular.max_acceleration': 30.0}
_MODEL = {'mrac.linear.drive_tau_s': 0.15, 'mrac.angular.drive_tau_s': 0.3}
_LEAD = {'feedforward.linear.lead_s': 0.2, 'feedforward.angular.lead_s': 0.2}

#: name -> (what it changes, {node: values}); nodes: controller, sim_platform,
#: trajectory_publisher.
VARIANTS: dict[str, tuple[str, dict[str, dict[str, Any]]]] = {
    'before': ('the chair file of issue 10', {'controller': BEFORE}),
    'no-limits': ('before, acceleration limits 20 m/s^2, 30 rad/s^2',
                  {'controller': {**BEFORE, **_NO_LIMITS}}),
    'no-adaptation': ('before, gamma = 0 (theta stays theta(0))',
                      {'controller': {**BEFORE, 'mrac.linear.gamma': 0.0,
                                      'mrac.angular.gamma': 0.0}}),
    'theta0-paper': ("before, the paper's theta(0) = (1, 0)",
                     {'controller': {**BEFORE, 'itc.theta_init': [1.0, 0.0, 1.0, 0.0]}}),
    'lambda-3': ('before, lambda = theta2(0) = 3 on both axes (a stiffer velocity loop)',
                 {'controller': {**BEFORE, 'itc.theta_init': [1.0, 3.0, 1.0, 3.0],
                                 'mrac.linear.lambda': 3.0, 'mrac.angular.lambda': 3.0}}),
    'lead-only': ("before, feed-forward lead 0.2 s on the reference's accelerations",
                  {'controller': {**BEFORE, **_LEAD}}),
    'smooth-reference': ('before, the figure-eight turn reversal over 3 s instead of 1 s',
                         {'controller': BEFORE,
                          'trajectory_publisher': {'trajectory.blend_s': 3.0}}),
    'ideal-drives': ("before on the paper's plant (v' = u: no drive dynamics)",
                     {'controller': BEFORE, 'sim_platform': {'model': 'paper'}}),
    'fast-drives': ('before, drive loops of 0.03 s instead of 0.15 / 0.12 s',
                    {'controller': BEFORE,
                     'sim_platform': {'physical.motor_tau_left_s': 0.03,
                                      'physical.motor_tau_right_s': 0.03}}),
    'low-inertia': ('before, yaw inertia 4 kg m^2 instead of 12',
                    {'controller': BEFORE, 'sim_platform': {'physical.inertia_kgm2': 4.0}}),
    'drive-model': ('before, drive-lag model 0.15 / 0.3 s in the velocity feedback',
                    {'controller': {**BEFORE, **_MODEL}}),
    'model+lead': ('before, drive-lag model and lead', {'controller': {**BEFORE, **_MODEL,
                                                                       **_LEAD}}),
    'shipped': ('config/controller_chair.yaml as shipped (model, lead, K_y 3, theta_w2(0) 3)', {}),
}


def _run(task: tuple[str, str, int]) -> tuple[str, str, int, float]:
    variant, trajectory, seed = task
    extra = VARIANTS[variant][1]
    params = resolve_scenario(get_scenario(trajectory), extra=extra)
    return variant, trajectory, seed, run_once(params, 'itc', seed).metrics.max_lateral_error


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seeds', type=int, default=3)
    parser.add_argument('--jobs', type=int, default=2, choices=(1, 2))
    parser.add_argument('--variants', default=','.join(VARIANTS))
    args = parser.parse_args(argv)
    names = args.variants.split(',')
    todo = [(v, t, s) for v in names for t in TRAJECTORIES for s in range(args.seeds)]
    if args.jobs == 1:
        results = [_run(task) for task in todo]
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(_run, todo))
    print(f'max lateral error of G [cm], mean / worst of seeds 0-{args.seeds - 1}')
    print(f'{"variant":17s} ' + ' '.join(f'{t:>13s}' for t in TRAJECTORIES) + '  what')
    for name in names:
        cells = []
        for t in TRAJECTORIES:
            lat = np.array([r[3] for r in results if r[0] == name and r[1] == t]) * 100.0
            cells.append(f'{lat.mean():6.2f}/{lat.max():5.2f}')
        print(f'{name:17s} ' + ' '.join(f'{c:>13s}' for c in cells) + f'  {VARIANTS[name][0]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""The paper's simulation study (Table 1) and the convergence of its Figure 7, reproduced."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario

MSE = ('mse_x', 'mse_y', 'mse_theta')


@pytest.fixture(scope='module')
def table1():
    scenario = get_scenario('paper-table1')
    params = resolve_scenario(scenario)
    means = {}
    for ctrl in ('itc', 'ktc'):
        runs = [run_once(params, ctrl, seed).metrics for seed in range(20)]
        means[ctrl] = {k: float(np.mean([getattr(m, k) for m in runs])) for k in MSE}
    return scenario, means


@pytest.mark.parametrize('key', MSE)
def test_itc_is_within_a_factor_3_of_table_1(table1, key):
    scenario, means = table1
    paper = scenario.paper['itc'][key]
    assert paper / 3.0 <= means['itc'][key] <= paper * 3.0


@pytest.mark.parametrize('key', MSE)
def test_ktc_is_at_least_ten_times_worse_than_itc(table1, key):
    _, means = table1
    assert means['ktc'][key] / means['itc'][key] >= 10.0


@pytest.mark.parametrize('pose', [(1.0, 1.0, -1.0), (0.5, 0.5, -0.5), (0.25, 0.25, -0.25),
                                  (-1.0, -1.0, 0.75)])
def test_itc_converges_on_a_line_from_the_figure_7_poses(pose):
    """
    Section 4.2.2: from each initial configuration ITC reaches the 0.45 m/s line.

    Table 2 gains: the lateral error decays at about a K_y = 0.125 1/s, so the line lasts 80 s.
    theta(0) = (1, lambda): velocity feedback from the start, as the chair configuration has
    it (the paper's section 3.4 item 4); with the simulation's theta2(0) = 0 a velocity offset
    left by the start transient is only slowly adapted away.
    """
    extra = {'controller': {'itc.k_x': 0.5, 'itc.k_y': 0.5, 'bias.omega_b_radps': 0.0,
                            'itc.theta_init': [1.0, 1.0, 1.0, 1.0]},
             'trajectory_publisher': {'trajectory.type': 'line', 'trajectory.speed_mps': 0.45,
                                      'trajectory.length_m': 36.0},
             'sim_platform': {'model': 'paper', 'bias.kind': 'none'}}
    params = resolve_scenario(get_scenario('paper-table1'), initial_pose=pose, extra=extra)
    result = run_once(params, 'itc', 0)
    errors = result.series[:, 15:18]
    start = np.abs(errors[:10]).max()
    middle_5s = np.abs(errors[len(errors) // 2:len(errors) // 2 + 50]).max(axis=0)
    last_5s = np.abs(errors[-50:]).max(axis=0)
    assert start > 0.2
    assert np.all(last_5s < [0.01, 0.01, 0.01])
    assert np.all(last_5s <= middle_5s)         # still decaying, not a passing crossing
    assert math.isfinite(result.metrics.time_to_converge_s)

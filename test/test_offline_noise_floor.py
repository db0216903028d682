"""The white-bias floor: no controller beats it, and it sits above a quarter of Table 1's MSE_y."""

from __future__ import annotations

import pytest

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.runner import control_period, run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline.errors import TuningError
from wheelchair_control.offline.noise_floor import white_bias_floor

SEEDS = range(4)


@pytest.fixture(scope='module')
def table1():
    scenario = get_scenario('paper-table1')
    params = resolve_scenario(scenario)
    floor = white_bias_floor(make_trajectory(params['trajectory_publisher']),
                             params['sim_platform'], control_period(params), SEEDS)
    return scenario, params, floor


def test_a_quarter_of_the_paper_mse_y_is_below_the_floor(table1):
    scenario, _, floor = table1
    paper = scenario.paper['itc']
    assert floor.mse_y > paper['mse_y'] / 4.0
    assert floor.mse_x < paper['mse_x'] / 4.0


@pytest.mark.parametrize('gains', [(1.0, 1.0), (8.0, 22.0)])
def test_no_gains_beat_the_floor(table1, gains):
    _, params, floor = table1
    params = {node: dict(values) for node, values in params.items()}
    params['controller']['itc.k_x'], params['controller']['itc.k_y'] = gains
    trajectory = make_trajectory(params['trajectory_publisher'])
    for seed in SEEDS:
        metrics = run_once(params, 'itc', seed).metrics
        own = white_bias_floor(trajectory, params['sim_platform'], 0.1, [seed])
        # the floor is first order in dt: a 10 % allowance for the terms it leaves out
        assert metrics.mse_x > 0.9 * own.mse_x
        assert metrics.mse_y > 0.9 * own.mse_y


def test_floor_needs_white_bias(table1):
    _, params, _ = table1
    platform = dict(params['sim_platform'], **{'bias.kind': 'constant'})
    with pytest.raises((TuningError, ConfigError)):
        white_bias_floor(make_trajectory(params['trajectory_publisher']), platform, 0.1, SEEDS)

"""The comfort floor: the white floor within an acceleration budget, and no controller beats it."""

from __future__ import annotations

import pytest

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline.comfort_floor import (comfort_floor, lateral_model,
                                                      longitudinal_model, regulator_front)
from wheelchair_control.offline.errors import TuningError

DT_S = 0.1


@pytest.fixture(scope='module')
def table1():
    params = resolve_scenario(get_scenario('paper-table1'))
    return params, make_trajectory(params['trajectory_publisher'])


def test_without_a_budget_it_is_the_white_floor(table1):
    params, trajectory = table1
    floor = comfort_floor(trajectory, params['sim_platform'], DT_S, range(4), 1e3, 1e3)
    assert floor.ratio_x == pytest.approx(1.0, abs=1e-3)
    assert floor.ratio_y == pytest.approx(1.0, abs=1e-3)


def test_a_smaller_budget_raises_it(table1):
    params, trajectory = table1
    floors = [comfort_floor(trajectory, params['sim_platform'], DT_S, range(2), v, w)
              for v, w in ((2.0, 2.0), (1.0, 1.0), (0.6, 0.6))]
    assert floors[0].mse_x < floors[1].mse_x < floors[2].mse_x
    assert floors[0].mse_y < floors[1].mse_y < floors[2].mse_y


def test_the_double_integrator_front_by_hand():
    front = regulator_front(*longitudinal_model(DT_S), rhos=[1e-14, 1.0])
    # no weight on the acceleration: the error is the draw of the step alone (dt^2 per unit)
    assert front.mse[0] == pytest.approx(DT_S ** 2, rel=1e-3)
    # a heavy weight: hardly any acceleration, and the error grows far beyond the draw
    assert front.accel_rms[1] < 1e-2 * front.accel_rms[0]
    assert front.mse[1] > 10.0 * DT_S ** 2


def test_the_lateral_model_integrates_the_heading():
    a, b, g = lateral_model(DT_S, 0.4, 0.25)
    # one step from a heading error alone moves G across by v dt theta
    assert a[0, 1] == pytest.approx(0.4 * DT_S)
    # omega_dot over one step: a dt^2 / 2 across, plus v dt^3 / 6 through the heading
    assert b[0, 0] == pytest.approx(0.25 * DT_S ** 2 / 2 + 0.4 * DT_S ** 3 / 6)
    assert g[0, 0] == pytest.approx(0.25 * DT_S + 0.4 * DT_S ** 2 / 2)


@pytest.mark.parametrize('gains', [(1.0, 1.0), (8.0, 22.0)])
def test_no_gains_beat_the_floor_at_their_own_accelerations(table1, gains):
    params, trajectory = table1
    params = {node: dict(values) for node, values in params.items()}
    params['controller']['itc.k_x'], params['controller']['itc.k_y'] = gains
    for seed in range(2):
        metrics = run_once(params, 'itc', seed).metrics
        floor = comfort_floor(trajectory, params['sim_platform'], DT_S, [seed],
                              *metrics.rms_accel)
        # linearised and first order in dt, as the white floor: a 10 % allowance
        assert metrics.mse_x > 0.9 * floor.mse_x
        assert metrics.mse_y > 0.9 * floor.mse_y
        assert floor.ratio_x > 1.0 and floor.ratio_y > 1.0


def test_a_bound_the_reference_alone_breaks_is_refused(table1):
    params, trajectory = table1
    # the line's turn into the circle alone needs 0.18 rad/s^2 RMS
    with pytest.raises(TuningError, match='reference alone'):
        comfort_floor(trajectory, params['sim_platform'], DT_S, range(1), 1.0, 1e-3)

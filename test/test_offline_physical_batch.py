"""The vectorised physical chair model against the core PhysicalPlatform, lane by lane."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from wheelchair_control.core.config import make_trajectory, physical_config
from wheelchair_control.core.controller import Command
from wheelchair_control.core.physical_platform import PhysicalPlatform
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline.batch_sim import (plant_from_params, ReferenceSeries,
                                                  simulate_batch)
from wheelchair_control.offline.physical_batch import PhysicalPlantBatch

SEEDS = (0, 5)


@pytest.mark.parametrize('scenario,extra', [
    ('line', {}),
    ('incline', {}),
    ('arc', {'sim_platform': {'bias.kind': 'white', 'physical.user_mass_kg': 120.0,
                              'physical.motor_tau_left_s': 0.3,
                              'physical.max_wheel_force_n': 120.0}}),
    ('waypoints', {'sim_platform': {'physical.inertia_factor': 2.5}}),
])
def test_closed_loop_batch_matches_run_once_on_the_physical_model(scenario, extra):
    params = resolve_scenario(get_scenario(scenario), extra=extra)
    assert params['sim_platform']['model'] == 'physical'
    dt = params['controller']['control_period_s']
    reference = ReferenceSeries.from_trajectory(
        make_trajectory(params['trajectory_publisher']), dt)
    plant = plant_from_params(params['sim_platform'], SEEDS, len(reference), dt)
    assert isinstance(plant, PhysicalPlantBatch)
    k_x = params['controller']['itc.k_x']
    result = simulate_batch(params['controller'], 'itc', reference, plant, dt,
                            {'itc.k_x': np.array([k_x, 2.0 * k_x])}, record=True)
    for j, seed in enumerate(SEEDS):
        core = run_once(params, 'itc', seed)
        m = core.metrics
        for name, value in (('mse_x', m.mse_x), ('mse_y', m.mse_y),
                            ('mse_theta', m.mse_theta), ('rms_accel_v', m.rms_accel[0]),
                            ('rms_jerk_omega', m.rms_jerk[1])):
            np.testing.assert_allclose(result.metrics[name][0, j], value, rtol=1e-9,
                                       atol=1e-14, err_msg=name)
        for name in ('x_g', 'y_g', 'theta', 'v_dot', 'omega_dot'):
            # to rounding: closed loop, rounding grows with the signal's scale (a robust-mode
            # MRAC and the bias estimator amplify it to a few 1e-12 over 90 steps)
            scale = float(np.max(np.abs(core.column(name))))
            np.testing.assert_allclose(result.history[name][:, 0, j], core.column(name),
                                       rtol=1e-9, atol=1e-9 * scale, err_msg=name)
    assert not np.allclose(result.metrics['mse_x'][1], result.metrics['mse_x'][0])


def test_varied_drive_values_match_core_platforms_with_those_values():
    params = resolve_scenario(get_scenario('line'))
    config = physical_config(params['sim_platform'])
    dt, steps = 0.1, 60
    gains = np.array([0.8, 1.0, 1.25])
    taus = np.array([0.08, 0.15, 0.4])
    plant = PhysicalPlantBatch(config, (2,), steps, dt, values={
        'motor_gain_left': gains[:, None], 'motor_tau_right_s': taus[:, None]})
    state = plant.start((3, 1))
    rng = np.random.default_rng(1)
    commands = rng.uniform(-0.5, 0.5, size=(steps, 2))
    cores = [PhysicalPlatform(replace(config, motor_gain_left=float(g),
                                      motor_tau_right_s=float(t)), 2)
             for g, t in zip(gains, taus)]
    for core in cores:
        core.reset()
    for k in range(steps):
        plant.step(state, k, commands[k, 0], commands[k, 1], dt)
        for i, core in enumerate(cores):
            core.step(dt, Command(commands[k, 0], commands[k, 1]))
            meas = core.measurement()
            np.testing.assert_allclose(
                [state.x[i, 0], state.y[i, 0], state.theta[i, 0], state.enc_v[i, 0],
                 state.enc_w[i, 0]], [meas.x, meas.y, meas.theta, meas.v, meas.omega],
                rtol=1e-9, atol=1e-12)


def test_paper_model_and_unknown_fields_are_refused():
    params = resolve_scenario(get_scenario('paper-table1'))
    with pytest.raises(ValueError, match='physical model'):
        PhysicalPlantBatch.from_params(params['sim_platform'], (0,), 10, 0.1)
    config = physical_config(resolve_scenario(get_scenario('line'))['sim_platform'])
    with pytest.raises(ValueError, match='cannot vary'):
        PhysicalPlantBatch(config, (0,), 10, 0.1, values={'course': np.ones(2)})

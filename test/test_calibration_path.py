"""
The calibration path of README, end to end, on a simulated chair the tools are not told.

``test/data/unknown_chair.yaml`` (masses, drive gains and loop time constants, radii,
resistance, bias all unlike the defaults) only generates the recording: the calibration
manoeuvre driven by the real nodes over DDS (``wheelchair-bringup sim --record``, MCAP).
Then, as README's commands do: ``wheelchair-identify --model physical`` (within 10 % of the
truth), ``wheelchair-tune --bag ... --platform identified.yaml`` on the first half, and
``wheelchair-replay --mode closed-loop --from-s`` on the held-out half; the tuned file must
beat the shipped ``config/controller_chair.yaml`` (read as it is now) on the true chair, on
held-out seeds, on the held-out half and on the chair's line.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess

import numpy as np
import pytest

from test_node_support import find_executable, fresh_domain, ros_env
from wheelchair_control.cli import identify as identify_cli
from wheelchair_control.cli import replay as replay_cli
from wheelchair_control.cli import tune as tune_cli
from wheelchair_control.core.calibration_trajectory import CalibrationTrajectory
from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.param_specs import NODE_SPECS, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.runner import run_once

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
CHAIR = CONFIG / 'controller_chair.yaml'
TRUTH_FILES = [CONFIG / 'sim_platform_chair.yaml', ROOT / 'test' / 'data' / 'unknown_chair.yaml']
CALIBRATION = CONFIG / 'trajectory_publisher_calibration.yaml'
HELD_OUT_SEEDS = (0, 1, 2)
#: Identified values against the truth: within this fraction.
TOLERANCE = 0.10


def _truth() -> dict:
    return SIM_PLATFORM.resolve(params_for_node(TRUTH_FILES, 'sim_platform'))


@pytest.fixture(scope='module')
def path(tmp_path_factory):
    out = tmp_path_factory.mktemp('calibration')
    bag = out / 'calibration'
    cmd = [str(find_executable('wheelchair-bringup')), 'sim', '--params', str(CHAIR), '--params',
           str(CALIBRATION), *[a for f in TRUTH_FILES for a in ('--params', str(f))],
           '--record', str(bag)]
    proc = subprocess.run(cmd, env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    identified = out / 'chair.yaml'
    assert identify_cli.main([str(bag), '--model', 'physical', '--out', str(identified),
                              '--plot', str(out / 'fit.png'), '--json',
                              str(out / 'fit.json')]) == 0
    split = CalibrationTrajectory('calibration_floor', 0.25, 0.45, 0.3, 1.0, 0.8).split_s
    tuned = out / 'tuned.yaml'
    assert tune_cli.main(['--bag', str(bag), '--platform', str(identified), '--params',
                          str(CHAIR), '--params', str(identified), '--bag-until-s',
                          f'{split:.1f}', '--seeds', '4', '--test-seeds', '4',
                          '--generations', '15', '--out', str(tuned), '--quiet']) == 0
    return bag, identified, tuned, split, out


def test_identified_values_are_within_ten_percent_of_the_unknown_chair(path):
    _, identified, _, _, out = path
    truth = _truth()
    found = SIM_PLATFORM.resolve(params_for_node([identified], 'sim_platform'))
    assert found['model'] == 'physical'
    for name in ('physical.motor_gain_left', 'physical.motor_gain_right',
                 'physical.motor_tau_left_s', 'physical.motor_tau_right_s',
                 'physical.wheel_radius_left_m', 'physical.wheel_radius_right_m',
                 'bias.mean_v_mps', 'bias.mean_omega_radps'):
        error = found[name] / truth[name] - 1.0
        assert abs(error) < TOLERANCE, (name, found[name], truth[name])

    # the yaw response fixes (I_G + m a^2) / m; the mass is the one given (module docstring)
    def ratio(v):
        m = v['physical.user_mass_kg'] + v['physical.chair_mass_kg']
        return (v['physical.inertia_kgm2'] + m * v['geometry.a_m'] ** 2) / m
    assert abs(ratio(found) / ratio(truth) - 1.0) < TOLERANCE
    controller = params_for_node([identified], 'controller')
    assert controller['bias.v_b_mps'] == found['bias.mean_v_mps']
    # fit quality on the held-out half, and the plot
    quality = json.loads((out / 'fit.json').read_text())['quality']
    for axis in ('v', 'omega'):
        assert quality[f'held_out.{axis}']['r2'] > 0.99, quality
    assert (out / 'fit.png').stat().st_size > 10_000


def test_tuned_file_beats_the_shipped_chair_file_on_the_held_out_half(path, capsys):
    bag, identified, tuned, split, out = path
    truth_file = out / 'truth.yaml'
    # the true chair, for validation only
    truth_file.write_text('\n'.join(f.read_text() for f in TRUTH_FILES[1:]))
    report = out / 'replay.json'
    assert replay_cli.main([str(bag), '--mode', 'closed-loop', '--params', str(CHAIR),
                            '--params', str(tuned), '--before', str(CHAIR),
                            '--platform', str(TRUTH_FILES[0]), '--platform', str(truth_file),
                            '--from-s', f'{split:.1f}', '--seed', str(HELD_OUT_SEEDS[0]),
                            '--seeds', str(len(HELD_OUT_SEEDS)), '--json', str(report),
                            '--quiet']) == 0
    table = json.loads(report.read_text())['before_after']
    assert 'after/before' in capsys.readouterr().out
    for key in ('mse_x', 'mse_y', 'mse_theta', 'max_lateral_error'):
        assert table['after'][key] < table['before'][key], (key, table)


def test_tuned_file_beats_the_shipped_chair_file_on_the_chairs_line(path):
    _, _, tuned, _, _ = path
    files = [CHAIR, CONFIG / 'trajectory_publisher_chair.yaml', *TRUTH_FILES]
    shipped = {n: s.resolve(params_for_node(files, n)) for n, s in NODE_SPECS.items()}
    mine = dict(shipped, controller=NODE_SPECS['controller'].resolve(
        params_for_node([CHAIR, tuned], 'controller')))
    assert make_trajectory(shipped['trajectory_publisher']).duration_s > 10.0
    for key in ('mse_x', 'mse_y'):
        before = np.mean([getattr(run_once(shipped, 'itc', s).metrics, key)
                          for s in HELD_OUT_SEEDS])
        after = np.mean([getattr(run_once(mine, 'itc', s).metrics, key)
                         for s in HELD_OUT_SEEDS])
        assert after < before, (key, after, before)

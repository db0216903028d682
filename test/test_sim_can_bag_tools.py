"""
A bag of ``wheelchair-bringup sim-can --record`` goes through the offline tools (issue 17, item 7).

Before: ``wheelchair-replay`` refused it ("stamps on '/reference' go back in time") and
``wheelchair-identify`` found "only 0 steps with a command and an encoder velocity".  One
real-time sim-can run (the nodes, the CAN bridge and the simulated drives on the wall clock,
about 26 s) is recorded for the module; both tools read it back.
"""

from __future__ import annotations

import json
import subprocess

import pytest
from test_node_support import find_executable, fresh_domain, ros_env

from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.params import read_params_file

RUN_TIMEOUT_S = 240.0


@pytest.fixture(scope='module')
def sim_can_bag(tmp_path_factory):
    """Record one sim-can run; return (bag, metrics JSON, environment)."""
    out = tmp_path_factory.mktemp('sim_can_bag')
    bag, report = out / 'bag', out / 'metrics.json'
    env = ros_env(fresh_domain())
    cmd = [str(find_executable('wheelchair-bringup')), 'sim-can', '--record', str(bag),
           '--json', str(report)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return bag, report, env


@pytest.mark.slow
@pytest.mark.realtime
def test_replay_reads_a_sim_can_bag_and_gives_the_run_s_figures(sim_can_bag):
    bag, report, env = sim_can_bag
    proc = subprocess.run([str(find_executable('wheelchair-replay')), str(bag)], env=env,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (row,) = [line.split() for line in proc.stdout.splitlines() if line.startswith('run ')]
    mse_x, mse_y = float(row[3]), float(row[4])
    recorded = json.loads(report.read_text())['results']['itc']
    # the replay measures the recorded poses against the recorded reference: the run's figures
    # (the bringup's are on its ground truth, 1-2 samples apart at the ends)
    assert mse_x == pytest.approx(recorded['mse_x'], rel=0.05)
    assert mse_y == pytest.approx(recorded['mse_y'], rel=0.05)


@pytest.mark.slow
@pytest.mark.realtime
def test_identify_reads_a_sim_can_bag_and_finds_the_simulated_bias(sim_can_bag, tmp_path):
    bag, _, env = sim_can_bag
    out = tmp_path / 'identified.yaml'
    proc = subprocess.run([str(find_executable('wheelchair-identify')), str(bag), '--out',
                           str(out)], env=env, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    found = read_params_file(out)['sim_platform']
    truth = read_params_file(config_dir() / 'sim_platform.yaml')['sim_platform']
    # white bias of std 0.1 rad/s over ~2,500 steps: a standard error of about 0.006 rad/s
    assert found['bias.mean_omega_radps'] == pytest.approx(truth['bias.mean_omega_radps'],
                                                           abs=0.02)
    assert found['bias.std_omega_radps'] == pytest.approx(truth['bias.std_omega_radps'],
                                                          rel=0.1)

"""
What ships is what is tested.

Every shipped params file runs through its scenarios within the stated bounds, README's chair
figures are the shipped files' own, and config/ is found when installed.
"""

from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from wheelchair_control.cli import chair_docs
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.param_specs import NODE_SPECS
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.scenarios import (CHAIR_FILES, get_scenario, PAPER_FILES,
                                               resolve_scenario, SCENARIOS)
from wheelchair_control.offline import matrix

ROOT = Path(__file__).resolve().parent.parent
CHAIR_SCENARIOS = sorted(n for n, s in SCENARIOS.items() if s.for_chair)


def test_every_scenario_runs_shipped_files_and_carries_no_controller_values():
    for scenario in SCENARIOS.values():
        assert scenario.files in (CHAIR_FILES, PAPER_FILES), scenario.name
        params = resolve_scenario(scenario)
        shipped = [config_dir() / name for name in scenario.files]
        for node in ('controller', 'sim_platform'):
            expected = params_for_node(shipped, node)
            if node == 'sim_platform' and scenario.plant:
                from wheelchair_control.core.plants import get_plant
                expected.update(get_plant(scenario.plant).overrides)
            assert params[node] == NODE_SPECS[node].resolve(expected), (scenario.name, node)
    assert get_scenario('paper-table1').files == PAPER_FILES
    assert all(get_scenario(n).files == CHAIR_FILES for n in CHAIR_SCENARIOS)


def test_every_shipped_node_file_is_run_by_a_scenario():
    used = {name for s in SCENARIOS.values() for name in s.files}
    for node in ('controller', 'trajectory_publisher', 'sim_platform'):
        assert f'{node}.yaml' in used and f'{node}_chair.yaml' in used


@pytest.mark.parametrize('name', CHAIR_SCENARIOS)
def test_the_shipped_chair_file_meets_the_aim_on_every_chair_scenario(name):
    # the scenario's own plant (the chair; the paper's course for `incline`), seeds 0-2
    scenario = get_scenario(name)
    cell = matrix.run_cell(matrix.CellTask(matrix.ParamsSet('chair', ()), scenario.plant,
                                           name, (0, 1, 2)))
    assert cell.mean['mse_x'] <= matrix.AIM_MSE_M2, cell.mean
    assert cell.mean['mse_y'] <= matrix.AIM_MSE_M2, cell.mean
    assert not cell.diverged and cell.within_limits, (cell.worst, cell.limits)
    # adaptation stays inside the robust mode's box
    assert cell.worst['theta_abs_max'] <= 20.0


def test_readme_chair_figures_are_the_shipped_files():
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    assert chair_docs.updated(text) == text, (
        'README chair figures disagree with config/*_chair.yaml: run '
        '`.venv/bin/python -m wheelchair_control.cli.chair_docs README.md`')


def test_readme_states_theta0_as_the_file_has_it():
    from wheelchair_control.core.param_specs import CONTROLLER
    values = CONTROLLER.resolve(params_for_node([config_dir() / 'controller_chair.yaml'],
                                                'controller'))
    sentence = chair_docs.describe_controller(values)
    theta = values['itc.theta_init']
    if theta[1] == values['mrac.linear.lambda'] and theta[3] == values['mrac.angular.lambda']:
        assert '(1, λ) on both axes' in sentence
    else:
        assert '(1, λ)' not in sentence
    # and a file with the paper's theta(0) is described as such, not as (1, lambda)
    paper_theta = dict(values, **{'itc.theta_init': [1.0, 0.0, 1.0, 0.0]})
    assert '(1, λ)' not in chair_docs.describe_controller(paper_theta)


def test_config_is_found_from_an_installed_package(tmp_path):
    # an install: the package in site-packages, config/ in <prefix>/share (setup.py data_files)
    site = tmp_path / 'lib'
    shutil.copytree(ROOT / 'wheelchair_control', site / 'wheelchair_control',
                    ignore=shutil.ignore_patterns('__pycache__'))
    share = tmp_path / 'prefix' / 'share' / 'wheelchair_control' / 'config'
    shutil.copytree(ROOT / 'config', share)
    code = ('import sys; sys.prefix = sys.argv[1]\n'
            'from wheelchair_control.core.config_files import config_dir\n'
            'from wheelchair_control.core.scenarios import get_scenario, resolve_scenario\n'
            'print(config_dir())\n'
            'print(resolve_scenario(get_scenario("line"))["controller"]["itc.k_y"])\n')
    env = {'PYTHONPATH': str(site), 'PATH': '/usr/bin:/bin', 'AMENT_PREFIX_PATH': ''}
    result = subprocess.run([sys.executable, '-c', code, str(tmp_path / 'prefix')],
                            capture_output=True, text=True, env=env, timeout=120,
                            cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    found, k_y = result.stdout.split()
    assert Path(found) == share
    assert float(k_y) == resolve_scenario(get_scenario('line'))['controller']['itc.k_y']

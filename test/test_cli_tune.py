"""wheelchair-tune: beats the paper's ITC on held-out seeds; wheelchair-sim agrees with it."""

from __future__ import annotations

import json
from pathlib import Path
import re

import pytest

from wheelchair_control.cli import sim as sim_cli
from wheelchair_control.cli import tune as cli
from wheelchair_control.core.param_specs import CONTROLLER, MAX_A_KY_DT, MAX_KX_DT
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.scenarios import get_scenario

BAGS = Path(__file__).resolve().parent.parent / 'bags'


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def expected_from_comments(path: Path) -> dict[str, float]:
    found = re.findall(r'^#\s+(mse_\w+) = (\S+)', path.read_text(), flags=re.M)
    return {k: float(v) for k, v in found}


@pytest.fixture(scope='module')
def tuned_paper(tmp_path_factory):
    directory = tmp_path_factory.mktemp('tune')
    out = directory / 'tuned.yaml'
    code = cli.main(['--scenario', 'paper-table1', '--out', str(out), '--json',
                     str(directory / 'tune.json'), '--quiet'])
    assert code == 0
    return directory, out


def test_paper_table1_beats_the_paper_itc_on_held_out_seeds(tuned_paper):
    directory, out = tuned_paper
    doc = json.loads((directory / 'tune.json').read_text())
    paper = get_scenario('paper-table1').paper['itc']
    held = doc['metrics']['tuned']['held_out']
    assert held['mse_x'] < paper['mse_x']
    assert held['mse_y'] < paper['mse_y']
    assert set(doc['test_seeds']).isdisjoint(doc['train_seeds'])
    values = CONTROLLER.resolve(params_for_node([out], 'controller'))
    assert values['itc.k_x'] * values['control_period_s'] <= MAX_KX_DT
    assert values['geometry.a_m'] * values['itc.k_y'] * values['control_period_s'] \
        <= MAX_A_KY_DT


def test_wheelchair_sim_with_the_tuned_yaml_gives_the_expected_numbers(tuned_paper, capsys):
    directory, out = tuned_paper
    expected = expected_from_comments(out)
    assert set(expected) == {'mse_x', 'mse_y', 'mse_theta'}
    reproduce = re.search(r'^# Reproduce: (.*)$', out.read_text(), flags=re.M).group(1)
    argv = reproduce.split()[1:] + ['--json', str(directory / 'sim.json'), '--quiet']
    assert sim_cli.main(argv) == 0
    capsys.readouterr()
    got = json.loads((directory / 'sim.json').read_text())['results']['itc']
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-9)


def test_yaml_is_a_ros_params_file_with_only_controller_values(tuned_paper):
    _, out = tuned_paper
    text = out.read_text()
    assert re.search(r'^controller:\n  ros__parameters:\n', text, flags=re.M)
    values = params_for_node([out], 'controller')
    assert values['controller_type'] == 'itc'
    assert all(isinstance(v, float) for k, v in values.items() if k != 'controller_type')


def test_bag_source_and_no_overwrite(capsys, tmp_path):
    out = tmp_path / 'bag_tuned.yaml'
    code, stdout, _ = run(capsys, '--bag', BAGS / 'paper_itc_line_circle', '--out', out,
                          '--tune', 'itc.k_x,itc.k_y', '--generations', '5', '--seeds', '4',
                          '--test-seeds', '4', '--quiet')
    assert code == 0 and 'tuned held' in stdout
    assert 'wheelchair-replay' in out.read_text()
    code, _, err = run(capsys, '--bag', BAGS / 'paper_itc_line_circle', '--out', out,
                       '--quiet')
    assert code == 2 and 'exists' in err


@pytest.mark.parametrize('argv,fragment', [
    (['--scenario', 'line', '--bag-until-s', '10'], '--bag-until-s goes with --bag'),
    (['--scenario', 'paper-table1', '--tune', 'geometry.a_m'], 'cannot be tuned'),
    (['--scenario', 'paper-table1', '--seeds', '0'], '--seeds must be >= 1'),
    (['--bag', 'no/such/bag'], 'no bag at'),
])
def test_bad_requests_are_one_line_errors(capsys, tmp_path, argv, fragment):
    code, _, err = run(capsys, *argv, '--out', tmp_path / 'x.yaml', '--quiet')
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and fragment in lines[0], err
    assert not (tmp_path / 'x.yaml').exists()


def test_bad_start_params_file(capsys, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller:\n  ros__parameters:\n    itc: {k_x: 1.0, gain: 2.0}\n')
    code, _, err = run(capsys, '--scenario', 'paper-table1', '--params', bad, '--out',
                       tmp_path / 'x.yaml', '--quiet')
    assert code == 2 and "unknown parameter 'itc.gain'" in err


def test_comfort_bound_of_readme_holds_and_is_printed(capsys, tmp_path):
    """README: with --max-accel-rms-ratio 3, MSE_x under a quarter of Table 1, MSE_y not."""
    out = tmp_path / 'comfort.yaml'
    code, stdout, _ = run(capsys, '--scenario', 'paper-table1', '--max-accel-rms-ratio', '3',
                          '--pareto', '4', '--out', out, '--json', tmp_path / 'c.json',
                          '--quiet')
    assert code == 0
    assert 'tuned comfort' in stdout and 'accel RMS <= 3x start' in stdout
    assert 'Pareto front' in stdout
    doc = json.loads((tmp_path / 'c.json').read_text())
    ratios = doc['comfort_ratios']['tuned']
    assert ratios['accel_rms_ratio'] <= 3.0
    paper = get_scenario('paper-table1').paper['itc']
    held = doc['metrics']['tuned']['held_out']
    assert held['mse_x'] <= paper['mse_x'] / 4.0
    # the quarter of the paper's MSE_y lies under the white-bias floor (test_offline_noise_floor)
    assert held['mse_y'] > paper['mse_y'] / 4.0
    assert 1 <= len(doc['pareto_front']) <= 4
    assert 'accel RMS' in out.read_text()


def test_a_bound_the_tuned_values_cannot_meet_writes_nothing(capsys, tmp_path):
    out = tmp_path / 'never.yaml'
    code, _, err = run(capsys, '--scenario', 'paper-table1', '--max-accel-rms-ratio', '0.5',
                       '--tune', 'itc.k_x,itc.k_y', '--generations', '3', '--out', out,
                       '--quiet')
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert not out.exists()

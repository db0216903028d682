"""The robustness matrix: a quick subset from the command line, its JSON, heat map and input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from wheelchair_control.cli import sim
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import matrix


def test_quick_subset_from_the_command_line(tmp_path, capsys):
    out, png = tmp_path / 'm.json', tmp_path / 'm.png'
    tuned = tmp_path / 'tuned.yaml'
    # Table 2's gains on the chair file without its drive-lag model and lead (issue 18)
    tuned.write_text('controller:\n  ros__parameters:\n    itc: {k_x: 0.5, k_y: 0.5}\n'
                     '    mrac:\n      linear: {drive_tau_s: 0.0}\n'
                     '      angular: {drive_tau_s: 0.0}\n'
                     '    feedforward:\n      linear: {lead_s: 0.0}\n'
                     '      angular: {lead_s: 0.0}\n', encoding='utf-8')
    assert sim.main(['--matrix', '--plants', 'chair,lag-0.4,slip-casters', '--trajectories',
                     'line,waypoints', '--seeds', '1', '--jobs', '2',
                     '--matrix-set', f'table2={tuned}', '--json', str(out), '--plot', str(png),
                     '--quiet']) == 0
    text = capsys.readouterr().out
    assert 'chair: 6/6 cells meet the aim' in text
    doc = json.loads(out.read_text(encoding='utf-8'))
    assert list(doc['sets']) == ['chair', 'paper', 'table2']
    assert len(doc['cells']) == 3 * 3 * 2
    assert doc['summary']['chair']['meet_aim'] == 6
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # a cell is the plain simulation of its scenario on its plant, with the set's files
    cell = next(c for c in doc['cells'] if (c['set'], c['plant'], c['trajectory'])
                == ('table2', 'lag-0.4', 'line'))
    params = resolve_scenario(get_scenario('line'), [str(tuned)], plant='lag-0.4')
    assert params['controller']['itc.k_x'] == 0.5
    direct = run_once(params, 'itc', 0).metrics
    assert cell['mean']['mse_x'] == pytest.approx(direct.mse_x, rel=1e-12)
    assert cell['mean']['mse_y'] == pytest.approx(direct.mse_y, rel=1e-12)
    # those miss on the 0.4 s lag (README), the shipped file does not
    assert not cell['meets_aim'] and cell['mean']['mse_x'] > matrix.AIM_MSE_M2
    assert all(c['meets_aim'] for c in doc['cells'] if c['set'] == 'chair')


def test_one_process_gives_the_same_cells_as_two():
    sets = [matrix.ParamsSet('chair', ())]
    one = matrix.run_matrix(sets, ['bias-drift'], ['arc'], [0, 1], jobs=1)
    two = matrix.run_matrix(sets, ['bias-drift'], ['arc'], [0, 1], jobs=2)
    assert [c.mean for c in one] == [c.mean for c in two]


def test_a_diverging_run_is_called_so():
    figures = {'mse_x': 1e-4, 'mse_y': 1e-4, 'max_lateral_error': 0.01, 'rms_accel_v': 0.1,
               'rms_accel_omega': 0.1, 'peak_accel_v': 0.5, 'peak_accel_omega': 0.5,
               'theta_abs_max': 1.2, 'final_position_error': 0.01}
    assert not matrix._diverged(figures)
    assert matrix._diverged(dict(figures, theta_abs_max=matrix.THETA_BOUND + 1))
    assert matrix._diverged(dict(figures, final_position_error=2.0))
    assert matrix._diverged(dict(figures, mse_x=float('nan')))


@pytest.mark.parametrize('args, words', [
    (['--matrix', '--matrix-set', 'nolabel'], ['LABEL=FILE']),
    (['--matrix', '--matrix-set', 'x=/no/such.yaml'], ['no such file']),
    (['--matrix', '--jobs', '3'], ['--jobs']),
    (['--matrix', '--plants', 'nope'], ['unknown plant', 'lag-0.4']),
    (['--matrix', '--trajectories', 'paper-table1'], ['not a chair scenario']),
    (['--matrix', '--params', 'config/controller.yaml'], ['--matrix-set']),
])
def test_bad_matrix_input_is_one_line_and_non_zero(args, words):
    result = subprocess.run([sys.executable, '-m', 'wheelchair_control.cli.sim', *args,
                             '--quiet'], capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'error:' in lines[0], result.stderr
    for word in words:
        assert word in lines[0]


def test_the_matrix_does_not_overwrite_outputs(tmp_path):
    out = tmp_path / 'm.json'
    out.write_text('{}', encoding='utf-8')
    result = subprocess.run([sys.executable, '-m', 'wheelchair_control.cli.sim', '--matrix',
                             '--json', str(out), '--quiet'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode != 0 and '--force' in result.stderr
    assert out.read_text(encoding='utf-8') == '{}'


def test_plant_option_and_list(capsys):
    assert sim.main(['--list-plants']) == 0
    listing = capsys.readouterr().out
    assert 'lag-0.4' in listing and 'paper.tau_v_s: 0.4' in listing
    assert sim.main(['--scenario', 'line', '--plant', 'lag-0.4', '--controllers', 'itc',
                     '--quiet']) == 0
    lagged = capsys.readouterr().out
    assert sim.main(['--scenario', 'line', '--controllers', 'itc', '--quiet']) == 0
    assert capsys.readouterr().out != lagged

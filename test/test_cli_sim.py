"""wheelchair-sim: the table, the JSON schema, the plot, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from wheelchair_control.cli import sim


def test_json_schema_and_paper_figures(tmp_path, capsys):
    out = tmp_path / 'r.json'
    assert sim.main(['--scenario', 'paper-table1', '--seeds', '3', '--json', str(out),
                     '--quiet']) == 0
    table = capsys.readouterr().out
    assert 'itc    mse_x' in table and 'KTC/ITC' in table and '5.530e-04' in table
    doc = json.loads(out.read_text())
    assert doc['scenario'] == 'paper-table1' and doc['dt'] == 0.1 and doc['seeds'] == 3
    for ctrl in ('itc', 'ktc'):
        result = doc['results'][ctrl]
        for key in ('mse_x', 'mse_y', 'mse_theta', 'max_lateral_error'):
            assert result[key] > 0.0
        assert len(result['rms_accel']) == 2 and len(result['final_pose_error']) == 3
        assert len(result['per_seed']) == 3
        mean_x = sum(s['mse_x'] for s in result['per_seed']) / 3
        assert result['mse_x'] == pytest.approx(mean_x)
    assert doc['paper']['itc']['mse_x'] == 5.53e-4


def test_params_file_changes_the_run(tmp_path):
    params = tmp_path / 'gains.yaml'
    params.write_text('controller:\n  ros__parameters:\n    itc:\n'
                      '      k_x: 3.0\n      k_y: 3.0\n')
    base, tuned = tmp_path / 'a.json', tmp_path / 'b.json'
    sim.main(['--controllers', 'itc', '--json', str(base), '--quiet'])
    sim.main(['--controllers', 'itc', '--json', str(tuned), '--params', str(params), '--quiet'])
    a = json.loads(base.read_text())['results']['itc']['mse_x']
    b = json.loads(tuned.read_text())['results']['itc']['mse_x']
    assert a != b


def test_plot_is_written(tmp_path):
    out = tmp_path / 'p.png'
    assert sim.main(['--scenario', 'line', '--plot', str(out), '--quiet']) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('args,words', [
    (['--params', 'MISSING.yaml'], ['cannot read params file']),
    (['--controllers', 'pid'], ['unknown controller']),
    (['--initial-pose', '1,2'], ['X,Y,THETA']),
    (['--dt', '-1'], ['--dt']),
    (['--dt', '0.5'], ['limits.linear.max_velocity']),
])
def test_bad_input_is_one_line_and_non_zero(args, words, tmp_path):
    result = subprocess.run([sys.executable, '-m', 'wheelchair_control.cli.sim', *args],
                            capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'error:' in lines[0]
    for word in words:
        assert word in lines[0]


def test_bad_yaml_values_name_the_parameter(tmp_path):
    params = tmp_path / 'bad.yaml'
    params.write_text('controller:\n  ros__parameters:\n    itc:\n      k_x: -1.0\n')
    result = subprocess.run([sys.executable, '-m', 'wheelchair_control.cli.sim', '--params',
                             str(params)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "'itc.k_x'" in result.stderr


def test_existing_outputs_are_not_overwritten(tmp_path):
    out = tmp_path / 'r.json'
    out.write_text('precious')
    assert sim.main(['--json', str(out), '--quiet']) == 2
    assert out.read_text() == 'precious'
    assert sim.main(['--json', str(out), '--quiet', '--force']) == 0
    assert out.read_text() != 'precious'

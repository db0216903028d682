"""Reports: segments of the reference, per-segment metrics, CSV round trip, JSON safety."""

from __future__ import annotations

import csv
import json
import math

import numpy as np

from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.core.simulate import COLUMN, SERIES_COLUMNS
from wheelchair_control.offline import report


def _run():
    params = resolve_scenario(get_scenario('paper-table1'))
    return params, run_once(params, 'itc', 2)


def test_segments_follow_the_line_and_the_circle():
    params, result = _run()
    parts = report.segments(result.series)
    assert [kind for kind, _, _ in parts] == ['line', 'arc']
    line_s = params['trajectory_publisher']['trajectory.line_s']
    dt = params['controller']['control_period_s']
    assert parts[0][2] == round(line_s / dt)
    assert parts[-1][2] == len(result.series)


def test_segment_kinds():
    kinds = report.segment_kinds(np.array([0.0, 0.4, 0.4, -0.3, 0.0]),
                                 np.array([0.0, 0.0, 0.4, 0.0, 0.5]))
    assert kinds.tolist() == ['stop', 'line', 'arc', 'reverse', 'arc']


def test_summary_matches_the_core_metrics_and_weights_the_segments():
    _, result = _run()
    summary = report.summarise(result.series)
    assert summary['run']['mse_x'] == result.metrics.mse_x
    weighted = sum(s['mse_y'] * s['samples'] for s in summary['segments']) / \
        summary['run']['samples']
    assert math.isclose(weighted, result.metrics.mse_y, rel_tol=1e-12)
    table = report.format_table(summary)
    assert table.splitlines()[2].startswith('run') and '1: line' in table


def test_csv_round_trip_and_json_without_nan(tmp_path):
    _, result = _run()
    stamp = 1.0 + result.column('t')
    report.write_csv(tmp_path / 's.csv', result.series, stamp)
    with open(tmp_path / 's.csv', newline='') as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ['stamp'] + list(SERIES_COLUMNS)
    back = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(back[:, 1:], result.series)
    np.testing.assert_array_equal(back[:, 0], stamp)
    document = {'x': math.nan, 'y': [1.0, math.inf], 'z': np.float64(2.0)}
    report.write_json(tmp_path / 'a.json', document)
    expected = {'x': None, 'y': [1.0, None], 'z': 2.0}
    assert json.loads((tmp_path / 'a.json').read_text()) == expected


def test_plots_are_written(tmp_path):
    _, result = _run()
    recorded = result.series[:, [COLUMN['v_dot'], COLUMN['omega_dot']]]
    paths = report.write_plots(tmp_path, result.series, recorded, 'test')
    assert sorted(p.name for p in paths) == sorted(n for n in report.REPORT_FILES
                                                   if n.endswith('.png'))
    assert all(p.stat().st_size > 1000 for p in paths)

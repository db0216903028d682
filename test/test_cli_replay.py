"""wheelchair-replay: reproduction, reports, and one-line errors for every bad input."""

from __future__ import annotations

import json
from pathlib import Path
import shutil

import pytest

from wheelchair_control.cli import replay as cli
from wheelchair_control.offline import bag_reader, bag_writer
from wheelchair_control.offline.report import REPORT_FILES

BAGS = Path(__file__).resolve().parent.parent / 'bags'
ITC = BAGS / 'paper_itc_line_circle'
ITC_PARAMS = BAGS / 'paper_itc_line_circle.params.yaml'


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *fragments: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert ': error: ' in lines[0]
    assert 'Traceback' not in err
    for fragment in fragments:
        assert fragment in lines[0]


@pytest.mark.parametrize('name', ['paper_itc_line_circle', 'paper_ktc_line_circle',
                                  'chair_itc_line_humble'])
def test_json_reports_the_reproduced_accel_cmd(capsys, tmp_path, name):
    out_json = tmp_path / 'replay.json'
    code, out, _ = run(capsys, BAGS / name, '--params', BAGS / f'{name}.params.yaml',
                       '--json', out_json)
    assert code == 0
    doc = json.loads(out_json.read_text())
    assert doc['accel_cmd_max_abs_diff'] <= 1e-9
    assert doc['replay']['accel_cmd_matched'] == doc['replay']['accel_cmd_recorded']
    assert doc['metrics']['run']['samples'] == doc['replay']['steps']
    assert 'line' in [s['kind'] for s in doc['metrics']['segments']]
    assert 'accel_cmd:' in out and 'MSE_x' in out


def test_report_directory_and_no_overwrite_without_force(capsys, tmp_path):
    report = tmp_path / 'report'
    code, _, _ = run(capsys, ITC, '--params', ITC_PARAMS, '--report', report)
    assert code == 0
    assert sorted(p.name for p in report.iterdir()) == sorted(REPORT_FILES)
    header = (report / 'series.csv').read_text().splitlines()[0].split(',')
    assert header[:3] == ['stamp', 't', 'ref_x'] and header[-1] == 'recorded_omega_dot'
    for png in ('path.png', 'errors.png', 'adaptation.png', 'commands.png'):
        assert (report / png).read_bytes()[:4] == b'\x89PNG'
    before = (report / 'summary.json').read_text()
    code, _, err = run(capsys, ITC, '--params', ITC_PARAMS, '--report', report,
                       '--controller', 'ktc')
    assert_one_line_error(code, err, 'exists', '--force')
    assert (report / 'summary.json').read_text() == before
    code, _, _ = run(capsys, ITC, '--params', ITC_PARAMS, '--report', report,
                     '--controller', 'ktc', '--force')
    assert code == 0
    assert json.loads((report / 'summary.json').read_text())['controller_type'] == 'ktc'


def test_closed_loop_with_identified_or_given_platform(capsys, tmp_path):
    out = tmp_path / 'a.json'
    code, _, _ = run(capsys, ITC, '--params', ITC_PARAMS, '--mode', 'closed-loop',
                     '--json', out)
    assert code == 0
    identified = json.loads(out.read_text())
    assert identified['platform'] == 'identified from the bag'
    out2 = tmp_path / 'b.json'
    code, _, _ = run(capsys, ITC, '--params', ITC_PARAMS, '--mode', 'closed-loop',
                     '--platform', ITC_PARAMS, '--json', out2)
    given = json.loads(out2.read_text())
    recorded = json.loads(_open_loop_json(capsys, tmp_path))
    for key in ('mse_x', 'mse_y', 'mse_theta'):
        assert given['metrics']['run'][key] == pytest.approx(recorded['metrics']['run'][key],
                                                             rel=1e-9)


def _open_loop_json(capsys, tmp_path: Path) -> str:
    out = tmp_path / 'open.json'
    assert run(capsys, ITC, '--params', ITC_PARAMS, '--json', out)[0] == 0
    return out.read_text()


def _damaged(tmp_path: Path, how: str) -> Path:
    copy = Path(shutil.copytree(ITC, tmp_path / 'bag'))
    data = copy / 'paper_itc_line_circle.mcap'
    size = data.stat().st_size
    with open(data, 'r+b') as handle:
        if how == 'truncated':
            handle.truncate(size // 2)
        else:
            handle.seek(size // 3)
            handle.write(b'\xff' * 3000)
    return copy


@pytest.mark.parametrize('how', ['truncated', 'corrupted'])
def test_damaged_bag(capsys, tmp_path, how):
    code, _, err = run(capsys, _damaged(tmp_path, how))
    assert_one_line_error(code, err, 'bag')


def test_empty_bag(capsys, tmp_path):
    path = bag_writer.write_messages(tmp_path / 'empty', [])
    code, _, err = run(capsys, path)
    assert_one_line_error(code, err, 'holds no messages')


def test_missing_topics_say_what_the_bag_has(capsys):
    code, _, err = run(capsys, BAGS / 'calibration_lifted')
    assert_one_line_error(code, err, 'no topic for pose', 'it has: /accel_cmd', '/odom')


def test_wrong_message_type(capsys, tmp_path):
    f = bag_writer.MessageFactory()
    messages = [('/odom', bag_reader.ACCEL_STAMPED, i, f.accel(i, 0.0, 0.0)) for i in range(3)]
    messages += [(t, bag_reader.ODOMETRY, 10 + i, f.odometry(i, 0, 0, 0, 0, 0))
                 for i, t in enumerate(('/reference', '/ground_truth'))]
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    code, _, err = run(capsys, path)
    assert_one_line_error(code, err, "'/odom' is geometry_msgs/msg/AccelStamped")


def test_stamps_jumping_back(capsys, tmp_path):
    f = bag_writer.MessageFactory()
    stamps = [0, 10**8, 2 * 10**8, 10**8 // 2, 3 * 10**8]
    messages = []
    for i, s in enumerate(stamps):
        for j, topic in enumerate(('/reference', '/odom', '/ground_truth')):
            stamp = s if topic == '/ground_truth' else i * 10**8
            messages.append((topic, bag_reader.ODOMETRY, 10 * i + j,
                             f.odometry(stamp, 0.0, 0.0, 0.0, 0.1, 0.0)))
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    code, _, err = run(capsys, path)
    assert_one_line_error(code, err, "'/ground_truth' go back in time", '--allow-stamp-jumps')
    code, out, _ = run(capsys, path, '--allow-stamp-jumps')
    assert code == 0 and 'pose.out_of_order 1' in out


@pytest.mark.parametrize('yaml_text,fragment', [
    ('controller:\n  ros__parameters:\n    itc:\n      k_z: 1.0\n', "unknown parameter 'itc.k_z'"),
    ('controller:\n  ros__parameters:\n    itc:\n      k_x: -1.0\n', 'below the minimum'),
    ('controller:\n  ros__parameters:\n    itc:\n      k_x: 25.0\n', 'sampled-loop limit'),
    ('controller:\n  ros__parameters: [1, 2\n', 'not valid YAML'),
    ('controller:\n  k_x: 1.0\n', 'ros__parameters'),
])
def test_bad_params_file(capsys, tmp_path, yaml_text, fragment):
    params = tmp_path / 'bad.yaml'
    params.write_text(yaml_text)
    code, _, err = run(capsys, ITC, '--params', params)
    assert_one_line_error(code, err, fragment)


def test_bad_topics_option_and_missing_bag(capsys, tmp_path):
    code, _, err = run(capsys, ITC, '--topics', 'speed=/x')
    assert_one_line_error(code, err, 'unknown role')
    code, _, err = run(capsys, tmp_path / 'nothing')
    assert_one_line_error(code, err, 'no bag at')


def test_progress_bar_on_long_inputs(capsys):
    progress = cli._Progress('reading', enabled=True)
    total = cli.PROGRESS_MIN_MESSAGES
    for done in range(0, total + 1, total // 4):
        progress(done, total)
    err = capsys.readouterr().err
    assert 'reading [' in err and f'{total}/{total}' in err
    quiet = cli._Progress('reading', enabled=False)
    quiet(total, total)
    short = cli._Progress('reading', enabled=True)
    short(10, 10)
    assert capsys.readouterr().err == ''

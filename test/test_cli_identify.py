"""wheelchair-identify: the params file it writes, and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from wheelchair_control.cli import identify as cli
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node
from wheelchair_control.offline import bag_writer
from wheelchair_control.offline.sample_bags import CALIBRATION

BAGS = Path(__file__).resolve().parent.parent / 'bags'


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_calibration_bag_gives_params_for_sim_platform_and_controller(capsys, tmp_path):
    out = tmp_path / 'platform.yaml'
    code, stdout, _ = run(capsys, BAGS / 'calibration_lifted', '--out', out, '--json',
                          tmp_path / 'fit.json')
    assert code == 0 and 'calibration run' in stdout
    text = out.read_text()
    assert text.startswith('# Identified by wheelchair-identify')
    assert '+/-' in text.split('sim_platform:')[0]
    platform = SIM_PLATFORM.resolve(params_for_node([out], 'sim_platform'))
    controller = CONTROLLER.resolve(params_for_node([out], 'controller'))
    assert platform['paper.k_v'] == pytest.approx(CALIBRATION['k_v'], rel=0.10)
    assert platform['paper.k_w'] == pytest.approx(CALIBRATION['k_w'], rel=0.10)
    assert controller['bias.omega_b_radps'] == pytest.approx(CALIBRATION['omega_b_radps'],
                                                             rel=0.10)
    assert platform['bias.mean_v_mps'] == controller['bias.v_b_mps']


def test_tracking_bag_and_forced_method(capsys, tmp_path):
    out = tmp_path / 'p.yaml'
    code, stdout, _ = run(capsys, BAGS / 'paper_itc_line_circle', '--out', out)
    assert code == 0 and 'tracking run' in stdout
    platform = SIM_PLATFORM.resolve(params_for_node([out], 'sim_platform'))
    recorded = SIM_PLATFORM.resolve(params_for_node(
        [BAGS / 'paper_itc_line_circle.params.yaml'], 'sim_platform'))
    assert platform['paper.k_v'] == pytest.approx(recorded['paper.k_v'], abs=1e-9)
    assert platform['paper.k_w'] == pytest.approx(recorded['paper.k_w'], abs=1e-9)
    assert platform['rate_hz'] == recorded['rate_hz']
    code, _, err = run(capsys, BAGS / 'calibration_lifted', '--out', tmp_path / 'q.yaml',
                       '--method', 'tracking')
    assert code == 2 and 'no topic for pose' in err


def test_no_overwrite_without_force(capsys, tmp_path):
    out = tmp_path / 'p.yaml'
    out.write_text('keep me\n')
    code, _, err = run(capsys, BAGS / 'calibration_lifted', '--out', out)
    assert code == 2 and 'exists' in err and out.read_text() == 'keep me\n'
    assert run(capsys, BAGS / 'calibration_lifted', '--out', out, '--force')[0] == 0


def test_bad_bags_are_one_line_errors(capsys, tmp_path):
    empty = bag_writer.write_messages(tmp_path / 'empty', [])
    for bag, fragment in ((empty, 'holds no messages'), (tmp_path / 'none', 'no bag at')):
        code, _, err = run(capsys, bag, '--out', tmp_path / 'x.yaml')
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and fragment in lines[0]
        assert 'Traceback' not in err

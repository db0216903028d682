"""Replay: open loop through ControlLoop reproduces accel_cmd; closed loop re-simulates."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import bag_reader, bag_writer, replay
from wheelchair_control.offline.errors import BagError

BAGS = Path(__file__).resolve().parent.parent / 'bags'
SAMPLES = ('paper_itc_line_circle', 'paper_ktc_line_circle', 'chair_itc_line_humble',
           'chair_itc_arc')


def _values(name: str) -> tuple[dict, dict]:
    files = [BAGS / f'{name}.params.yaml']
    return (CONTROLLER.resolve(params_for_node(files, 'controller')),
            SIM_PLATFORM.resolve(params_for_node(files, 'sim_platform')))


def _read(path: Path, **kwargs) -> bag_reader.BagData:
    return bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, ('accel_cmd', 'clock'),
                               **kwargs)


def _open_loop(bag: bag_reader.BagData, controller: dict) -> replay.Replay:
    return replay.replay_open_loop(bag, replay.lockstep_values(bag, controller)[0])


@pytest.mark.parametrize('name', SAMPLES)
def test_open_loop_reproduces_the_recorded_accel_cmd(name):
    controller, _ = _values(name)
    bag = _read(BAGS / name)
    result = _open_loop(bag, controller)
    # the bring-up's bags are lockstep runs on simulated time: replayed with its sync wait
    assert replay.lockstep_values(bag, controller)[1] == bag.has('clock')
    s = result.summary
    assert s['accel_cmd_matched'] == s['accel_cmd_recorded'] == s['steps']
    assert s['accel_cmd_unmatched_recorded'] == 0 == s['accel_cmd_unmatched_replayed']
    assert s['accel_cmd_max_abs_diff'] <= 1e-9
    assert s['dropped'] == {}
    np.testing.assert_allclose(result.recorded_accel[:, 0], result.column('v_dot'), atol=1e-9)


def test_open_loop_matches_the_simulated_series_column_by_column(tmp_path):
    params = resolve_scenario(get_scenario('paper-table1'))
    core = run_once(params, 'itc', 5)
    path = bag_writer.write_messages(tmp_path / 'bag', bag_writer.sim_run_messages(core, 0.1))
    result = replay.replay_open_loop(_read(path), params['controller'])
    for name in ('ref_x', 'x_g', 'v_enc', 'x_e', 'y_e', 'v_target', 'theta_w1', 'v_model',
                 'v_dot', 'omega_dot'):
        np.testing.assert_allclose(result.column(name), core.column(name), rtol=0,
                                   atol=1e-9, err_msg=name)
    np.testing.assert_allclose(result.stamp_s, 1.0 + core.column('t'), atol=1e-9)


def test_open_loop_with_other_gains_shows_other_commands():
    controller, _ = _values('paper_itc_line_circle')
    controller = CONTROLLER.resolve(dict(controller, **{'itc.k_x': 3.0}))
    result = _open_loop(_read(BAGS / 'paper_itc_line_circle'), controller)
    assert result.summary['accel_cmd_max_abs_diff'] > 0.1


def test_out_of_order_poses_are_dropped_as_the_node_drops_them(tmp_path):
    params = resolve_scenario(get_scenario('paper-table1'))
    core = run_once(params, 'itc', 1)
    messages = list(bag_writer.sim_run_messages(core, 0.1))
    poses = [i for i, m in enumerate(messages) if m[0] == '/ground_truth']
    a, b = poses[50], poses[51]
    # the recorder got pose 51 before pose 50: swap their places (log times stay increasing)
    messages[a], messages[b] = ((messages[b][0], messages[b][1], messages[a][2], messages[b][3]),
                                (messages[a][0], messages[a][1], messages[b][2], messages[a][3]))
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    with pytest.raises(BagError, match='go back in time'):
        _read(path)
    result = replay.replay_open_loop(_read(path, check_order=False), params['controller'])
    assert result.summary['dropped'] == {'pose.out_of_order': 1}
    assert result.summary['accel_cmd_unmatched_recorded'] == 1


def test_no_step_at_all_is_an_error(tmp_path):
    params = resolve_scenario(get_scenario('paper-table1'))
    core = run_once(params, 'itc', 1)
    path = bag_writer.write_messages(tmp_path / 'bag', bag_writer.sim_run_messages(core, 0.1))
    controller = CONTROLLER.resolve({'enabled': False})
    with pytest.raises(BagError, match='no control step ran'):
        replay.replay_open_loop(_read(path), controller)


def test_closed_loop_with_the_recording_platform_reproduces_the_run():
    controller, platform = _values('paper_itc_line_circle')
    bag = _read(BAGS / 'paper_itc_line_circle')
    result = replay.replay_closed_loop(bag, controller, platform, seed=platform['seed'])
    recorded = _open_loop(bag, controller)
    assert len(result.series) == len(recorded.series)
    for name in ('x_g', 'y_g', 'v_dot', 'omega_dot', 'ref_x', 'ref_y'):
        np.testing.assert_allclose(result.column(name), recorded.column(name), rtol=0,
                                   atol=1e-9, err_msg=name)


def test_recorded_trajectory_moves_the_reference_between_messages():
    bag = _read(BAGS / 'paper_itc_line_circle')
    trajectory = replay.RecordedTrajectory(bag['reference'], 0.25)
    ref = bag['reference']
    mid = trajectory.sample(12.05)
    before = trajectory.sample(12.0)
    assert before.x == pytest.approx(ref['x'][120], abs=1e-12)
    assert mid.theta == pytest.approx(before.theta + 0.05 * ref['omega'][120], abs=1e-9)
    end = trajectory.sample(trajectory.duration_s + 5.0)
    assert end.v == 0.0 and end.x == pytest.approx(ref['x'][-1], abs=1e-12)


def test_recorded_trajectory_has_the_accelerations_the_node_estimates():
    # for a feed-forward lead (issue 18): as ControlLoop, from each message and the one before
    bag = _read(BAGS / 'paper_itc_line_circle')
    ref = bag['reference']
    trajectory = replay.RecordedTrajectory(bag['reference'], 0.25, max_gap_s=0.5)
    t = ref.stamp_s - ref.stamp_s[0]
    moving = 0
    for i in range(1, len(ref), 7):
        sample = trajectory.sample(float(t[i]) + 0.04)  # between messages: message i's
        gap = ref.stamp_s[i] - ref.stamp_s[i - 1]
        if ref['v'][i] == 0.0 and ref['omega'][i] == 0.0:
            assert (sample.v_dot, sample.omega_dot) == (0.0, 0.0)
            continue
        moving += 1
        assert sample.v_dot == pytest.approx((ref['v'][i] - ref['v'][i - 1]) / gap, abs=1e-12)
        assert sample.omega_dot == pytest.approx((ref['omega'][i] - ref['omega'][i - 1]) / gap,
                                                 abs=1e-12)
    assert moving > 10
    # the line turns into the circle between two messages: omega steps there
    i = 1 + int(np.flatnonzero(np.diff(ref['omega']))[0])
    step = (ref['omega'][i] - ref['omega'][i - 1]) / (ref.stamp_s[i] - ref.stamp_s[i - 1])
    assert step != 0.0
    assert trajectory.sample(float(t[i])).omega_dot == pytest.approx(step, abs=1e-12)
    assert trajectory.sample(float(t[i + 1])).omega_dot == 0.0
    assert trajectory.sample(trajectory.duration_s + 5.0).v_dot == 0.0
    # messages further apart than max_gap_s carry none
    apart = replay.RecordedTrajectory(bag['reference'], 0.25, max_gap_s=0.01)
    assert apart.sample(float(t[i])).omega_dot == 0.0


def test_open_loop_on_a_bag_recorded_on_another_clock_takes_the_stamps_as_arrivals():
    """A simulation recorded without use_sim_time: log times on the wall clock, stamps not."""
    controller, _ = _values('paper_itc_line_circle')
    bag = _read(BAGS / 'paper_itc_line_circle')
    wall = bag_reader.BagData(bag.info, {
        role: dataclasses.replace(series, log_ns=series.log_ns + 1_700_000_000 * 10 ** 9)
        for role, series in bag.series.items()})
    values = replay.lockstep_values(wall, controller)[0]
    arrivals = replay.arrival_times(wall, ('pose', 'clock'), values)
    np.testing.assert_array_equal(arrivals['pose'], wall['pose'].stamp_s)
    assert replay.arrival_times(bag, ('pose',), values)['pose'] == \
        (bag['pose'].log_ns * 1e-9).tolist()
    s = _open_loop(wall, controller).summary
    assert s['accel_cmd_matched'] == s['accel_cmd_recorded'] == s['steps']
    assert s['accel_cmd_max_abs_diff'] <= 1e-9 and s['dropped'] == {}

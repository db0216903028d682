"""Identification recovers the bias and actuator gains of simulated chairs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wheelchair_control.core.bias import BiasProcess
from wheelchair_control.core.config import bias_config
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import bag_reader, bag_writer, identify
from wheelchair_control.offline.errors import IdentificationError

BAGS = Path(__file__).resolve().parent.parent / 'bags'
CHAIR = {'paper.k_v': 1.3, 'paper.k_w': 0.8, 'bias.mean_v_mps': 0.05,
         'bias.mean_omega_radps': 0.12, 'bias.std_v_mps': 0.02, 'bias.std_omega_radps': 0.02}


def _tracking_bag(tmp_path: Path, seed: int = 2):
    params = resolve_scenario(get_scenario('paper-table1'), extra={
        'sim_platform': CHAIR, 'trajectory_publisher': {'trajectory.circles': 2.0}})
    core = run_once(params, 'itc', seed)
    path = bag_writer.write_messages(tmp_path / 'bag', bag_writer.sim_run_messages(core, 0.1))
    return params, bag_reader.read_bag(path, ('odom', 'accel_cmd'), ('pose',))


def within(value: float, truth: float, fraction: float = 0.10) -> bool:
    return abs(value - truth) <= fraction * abs(truth)


def test_tracking_run_recovers_bias_and_gains_within_ten_percent(tmp_path):
    params, bag = _tracking_bag(tmp_path)
    found = identify.identify_bag(bag)
    assert found.method is identify.Method.TRACKING
    assert within(found.linear.gain.value, CHAIR['paper.k_v'])
    assert within(found.angular.gain.value, CHAIR['paper.k_w'])
    assert within(found.v_b.value, CHAIR['bias.mean_v_mps'])
    assert within(found.omega_b.value, CHAIR['bias.mean_omega_radps'])
    assert within(found.v_b_std, CHAIR['bias.std_v_mps'])
    assert found.dt_s == 0.1
    # the paper model's motion is exactly encoders + bias: the estimate is the draws' mean
    process = BiasProcess(bias_config(params['sim_platform']), 2)
    draws = np.array([process.sample(0.1) for _ in range(len(bag['pose']))])[:-1]
    np.testing.assert_allclose(found.v_b.value, draws[:, 0].mean(), atol=1e-9)
    np.testing.assert_allclose(found.omega_b.value, draws[:, 1].mean(), atol=1e-9)
    assert found.v_b.std_error == pytest.approx(draws[:, 0].std(ddof=1) / np.sqrt(len(draws)),
                                                rel=1e-6)


@pytest.mark.parametrize('scenario,extra', [
    ('line', {'trajectory.length_m': 20.0}), ('arc', {'trajectory.duration_s': 40.0})])
def test_physical_chair_bias_within_ten_percent(tmp_path, scenario, extra):
    bias = {'bias.kind': 'constant', 'bias.std_v_mps': 0.0, 'bias.std_omega_radps': 0.0,
            'bias.mean_v_mps': 0.02, 'bias.mean_omega_radps': 0.11}
    params = resolve_scenario(get_scenario(scenario), extra={
        'trajectory_publisher': extra, 'sim_platform': bias})
    core = run_once(params, 'itc', 1)
    path = bag_writer.write_messages(tmp_path / 'bag', bag_writer.sim_run_messages(core, 0.1))
    bag = bag_reader.read_bag(path, ('odom', 'accel_cmd'), ('pose',))
    found = identify.identify_bag(bag)
    assert within(found.v_b.value, bias['bias.mean_v_mps'])
    assert within(found.omega_b.value, bias['bias.mean_omega_radps'])


def test_calibration_run_recovers_gains_time_constants_and_bias():
    from wheelchair_control.offline.sample_bags import CALIBRATION as truth
    bag = bag_reader.read_bag(BAGS / 'calibration_lifted', ('odom', 'accel_cmd'), ('pose',))
    found = identify.identify_bag(bag)
    assert found.method is identify.Method.CALIBRATION
    assert within(found.linear.gain.value, truth['k_v'])
    assert within(found.angular.gain.value, truth['k_w'])
    assert within(found.linear.tau_s.value, truth['tau_s'])
    assert within(found.angular.tau_s.value, truth['tau_s'])
    assert within(found.v_b.value, truth['v_b_mps'])
    assert within(found.omega_b.value, truth['omega_b_radps'])
    assert 0.0 < found.linear.gain.std_error < 0.01


def test_motion_from_poses_inverts_the_arc():
    from wheelchair_control.core.geometry import integrate_arc
    rng = np.random.default_rng(3)
    v = rng.uniform(-0.5, 0.5, 50)
    w = rng.uniform(-1.0, 1.0, 50)
    w[::7] = 0.0
    poses = [(0.0, 0.0, 3.0)]
    for vk, wk in zip(v, w):
        poses.append(integrate_arc(*poses[-1], vk, wk, 0.1))
    x, y, theta = (np.array(c) for c in zip(*poses))
    theta = (theta + np.pi) % (2 * np.pi) - np.pi
    got_v, got_w = identify.motion_from_poses(x, y, theta, np.full(50, 0.1))
    np.testing.assert_allclose(got_v, v, atol=1e-9)
    np.testing.assert_allclose(got_w, w, atol=1e-9)


def test_no_excitation_is_an_identification_error(tmp_path):
    f = bag_writer.MessageFactory()
    messages = []
    for k in range(50):
        messages.append(('/odom', bag_reader.ODOMETRY, 2 * k, f.odometry(k * 10**8, 0, 0, 0,
                                                                         0.0, 0.0)))
        messages.append(('/accel_cmd', bag_reader.ACCEL_STAMPED, 2 * k + 1,
                         f.accel(k * 10**8, 0.0, 0.0)))
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    bag = bag_reader.read_bag(path, ('odom', 'accel_cmd'))
    with pytest.raises(IdentificationError, match='never changes the velocity setpoint'):
        identify.identify_bag(bag)


def test_tracking_method_needs_a_pose(tmp_path):
    bag = bag_reader.read_bag(BAGS / 'calibration_lifted', ('odom', 'accel_cmd'))
    with pytest.raises(IdentificationError, match='needs a pose topic'):
        identify.identify_bag(bag, method=identify.Method.TRACKING)


def test_odometry_on_its_own_stamps_as_from_a_bus(tmp_path):
    """
    Identify from odometry on stamps of its own, as on a bus.

    Issue 17 item 7: a sim-can bag (odometry at the SYNC rate, stamped by the SYNC) gave
    "only 0 steps with a command and an encoder velocity": none shared a stamp.
    """
    params = resolve_scenario(get_scenario('paper-table1'), extra={
        'sim_platform': CHAIR, 'trajectory_publisher': {'trajectory.circles': 2.0}})
    core = run_once(params, 'itc', 2)
    shift_ns = 5_000_000  # the odometry 5 ms after the pose and the command

    def shifted():
        for topic, msgtype, log_ns, msg in bag_writer.sim_run_messages(core, 0.1):
            if topic == '/odom':
                ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec + shift_ns
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
            yield topic, msgtype, log_ns, msg

    path = bag_writer.write_messages(tmp_path / 'bag', shifted())
    bag = bag_reader.read_bag(path, ('odom', 'accel_cmd'), ('pose',))
    assert not np.intersect1d(bag['odom'].stamp_ns, bag['pose'].stamp_ns).size
    found = identify.identify_bag(bag)
    assert found.linear.steps > 100
    assert within(found.linear.gain.value, CHAIR['paper.k_v'])
    assert within(found.angular.gain.value, CHAIR['paper.k_w'])
    assert within(found.v_b.value, CHAIR['bias.mean_v_mps'], 0.2)
    assert within(found.omega_b.value, CHAIR['bias.mean_omega_radps'], 0.2)

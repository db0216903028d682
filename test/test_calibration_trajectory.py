"""The calibration manoeuvre: inside the chair's limits, continuous, two halves around a rest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.core.calibration_trajectory import (CalibrationTrajectory,
                                                            chirp_duration_s, CHIRP_START_HZ,
                                                            VARIANTS)
from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.param_specs import CONTROLLER, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node

CONFIG = Path(__file__).resolve().parent.parent / 'config'
CALIBRATION_FILE = CONFIG / 'trajectory_publisher_calibration.yaml'


def _shipped(variant: str) -> CalibrationTrajectory:
    values = params_for_node([CALIBRATION_FILE], 'trajectory_publisher')
    values['trajectory.type'] = variant
    trajectory = make_trajectory(TRAJECTORY_PUBLISHER.resolve(values))
    assert isinstance(trajectory, CalibrationTrajectory)
    return trajectory


@pytest.mark.parametrize('variant', VARIANTS)
def test_shipped_manoeuvre_stays_inside_the_chair_files_limits(variant):
    trajectory = _shipped(variant)
    bridge = CAN_BRIDGE.resolve(params_for_node([CONFIG / 'can_bridge.yaml'], 'can_bridge'))
    chair = CONTROLLER.resolve(params_for_node([CONFIG / 'controller_chair.yaml'], 'controller'))
    acc, alpha = trajectory.peak_accelerations()
    v_hi, v_lo, w_abs = trajectory.peak_velocities()
    assert acc <= min(bridge['limits.linear.x.max_acceleration'],
                      chair['limits.linear.max_acceleration'])
    assert alpha <= min(bridge['limits.angular.z.max_acceleration'],
                        chair['limits.angular.max_acceleration'])
    assert v_hi <= min(bridge['limits.linear.x.max_velocity'],
                       chair['limits.linear.max_velocity'])
    assert v_lo >= max(bridge['limits.linear.x.min_velocity'],
                       chair['limits.linear.min_velocity'])
    assert w_abs <= min(bridge['limits.angular.z.max_velocity'],
                        chair['limits.angular.max_velocity'])
    # what the file's comment claims
    if variant == 'calibration_floor':
        assert (round(acc, 2), round(alpha, 2)) == (0.46, 1.24)
        assert v_lo == 0.0  # forward only
        length, width = trajectory.extent_m()
        assert length < 6.5 and width < 0.75
        assert round(trajectory.duration_s, 1) == 62.7
        assert round(trajectory.split_s, 1) == 31.3
    else:
        assert v_lo < 0.0  # lifted: both directions


@pytest.mark.parametrize('variant', VARIANTS)
def test_profile_is_continuous_and_its_derivatives_are_the_rates(variant):
    trajectory = _shipped(variant)
    dt = 1e-3
    t = np.arange(0.0, trajectory.duration_s, dt)
    rows = np.array([trajectory.velocities(float(s)) for s in t])
    # no jump in v or omega: a step is at most a peak acceleration x dt
    acc, alpha = trajectory.peak_accelerations()
    assert np.abs(np.diff(rows[:, 0])).max() <= acc * dt * 1.01
    assert np.abs(np.diff(rows[:, 1])).max() <= alpha * dt * 1.01
    np.testing.assert_allclose(np.gradient(rows[:, 0], dt)[5:-5], rows[5:-5, 2], atol=2e-3)
    np.testing.assert_allclose(np.gradient(rows[:, 1], dt)[5:-5], rows[5:-5, 3], atol=5e-3)
    # both halves excite both axes, and the chair is at rest at the split and at the ends
    for lo, hi in ((0.0, trajectory.split_s), (trajectory.split_s, trajectory.duration_s)):
        part = rows[(t >= lo) & (t < hi)]
        assert np.ptp(part[:, 0]) > 0.1 and np.ptp(part[:, 1]) > 0.3
    for at in (0.0, trajectory.split_s, trajectory.duration_s):
        assert trajectory.velocities(at)[:2] == (0.0, 0.0)


def test_pose_is_the_integral_of_the_velocities():
    trajectory = CalibrationTrajectory('calibration_floor', 0.25, 0.45, 0.3)
    ref = trajectory.sample(trajectory.duration_s)
    t = np.arange(0.0, trajectory.duration_s, 1e-4)
    vw = np.array([trajectory.velocities(float(s))[:2] for s in t])
    theta = np.concatenate([[0.0], np.cumsum(vw[:-1, 1] * 1e-4)])
    x = np.sum(vw[:, 0] * np.cos(theta)) * 1e-4
    y = np.sum(vw[:, 0] * np.sin(theta)) * 1e-4
    assert abs(ref.x_c - x) < 2e-3 and abs(ref.y_c - y) < 2e-3
    assert abs(ref.x - (ref.x_c + 0.25 * np.cos(ref.theta))) < 1e-12


def test_chirps_end_on_whole_cycles_and_bad_values_are_refused():
    for f1 in (0.3, 0.8, 2.0):
        d = chirp_duration_s(f1, 6.0)
        cycles = 0.5 * (CHIRP_START_HZ + f1) * d
        assert d >= 6.0 and abs(cycles - round(cycles)) < 1e-9
    with pytest.raises(TrajectoryError, match='variant'):
        CalibrationTrajectory('calibration_moon', 0.25, 0.45, 0.3)
    with pytest.raises(TrajectoryError, match='chirp_max_hz'):
        CalibrationTrajectory('calibration_floor', 0.25, 0.45, 0.3, chirp_max_hz=0.05)

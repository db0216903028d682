"""Simulated platforms: the paper's model step by step, bias processes, the physical chair."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core.bias import BiasConfig, BiasKind, BiasProcess
from wheelchair_control.core.controller import Command
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.paper_platform import PaperPlatform, PaperPlatformConfig
from wheelchair_control.core.param_specs import SIM_PLATFORM
from wheelchair_control.core.physical_platform import (course_slope, PhysicalConfig,
                                                       PhysicalPlatform)

NO_BIAS = BiasConfig(kind=BiasKind.NONE)


def test_paper_platform_integrates_the_command_then_moves_with_the_bias():
    bias = BiasConfig(kind=BiasKind.CONSTANT, mean_v_mps=0.05, mean_omega_radps=0.1,
                      std_v_mps=0.0, std_omega_radps=0.0)
    p = PaperPlatform(PaperPlatformConfig(k_v=0.8, k_w=1.0, bias=bias), seed=1)
    p.step(0.1, Command(1.0, 0.0))
    # encoders: v_m = k_v u dt = 0.08; motion: mean actuator velocity 0.04 plus the bias 0.05
    assert p.encoder_velocity() == pytest.approx((0.08, 0.0))
    assert p.true_velocity() == pytest.approx((0.09, 0.1))
    x, y, th = p.true_pose()
    assert th == pytest.approx(0.01)
    assert math.hypot(x, y) == pytest.approx(0.009, rel=1e-4)
    # the encoder odometry does not see the bias
    ex, ey, eth = p.encoder_pose()
    assert (ex, ey, eth) == pytest.approx((0.004, 0.0, 0.0))
    assert p.measurement().v == pytest.approx(0.08)


def test_paper_platform_is_deterministic_per_seed_and_resets():
    cfg = PaperPlatformConfig()
    a, b = PaperPlatform(cfg, 7), PaperPlatform(cfg, 7)
    for _ in range(50):
        a.step(0.1, Command(0.1, 0.05))
        b.step(0.1, Command(0.1, 0.05))
    assert a.true_pose() == b.true_pose()
    first = a.true_pose()
    a.reset()
    for _ in range(50):
        a.step(0.1, Command(0.1, 0.05))
    assert a.true_pose() == first


@pytest.mark.parametrize('kind', list(BiasKind))
def test_bias_processes_have_their_mean_and_spread(kind):
    cfg = BiasConfig(kind=kind, mean_v_mps=0.02, mean_omega_radps=0.1, std_v_mps=0.1,
                     std_omega_radps=0.05, hold_s=0.5, ou_tau_s=0.5)
    values = []
    for seed in range(40 if kind is BiasKind.CONSTANT else 1):
        process = BiasProcess(cfg, seed)
        steps = 1 if kind is BiasKind.CONSTANT else 4000
        values += [process.sample(0.1) for _ in range(steps)]
    values = np.array(values)
    if kind is BiasKind.NONE:
        assert np.all(values == 0.0)
        return
    assert_allclose(values.mean(axis=0), [0.02, 0.1], atol=0.04)
    assert_allclose(values.std(axis=0), [0.1, 0.05], rtol=0.35)
    changes = np.count_nonzero(np.diff(values[:, 0]))
    expected = {BiasKind.WHITE: len(values) - 1, BiasKind.OU: len(values) - 1,
                BiasKind.HELD: len(values) // 5, BiasKind.CONSTANT: len(values) - 1}[kind]
    assert changes == pytest.approx(expected, abs=2)


def test_white_bias_is_uncorrelated_and_ou_is_correlated():
    def lag1(kind):
        process = BiasProcess(BiasConfig(kind=kind, ou_tau_s=2.0), 3)
        v = np.array([process.sample(0.1)[0] for _ in range(20000)])
        return np.corrcoef(v[:-1], v[1:])[0, 1]

    assert abs(lag1(BiasKind.WHITE)) < 0.03
    assert lag1(BiasKind.OU) == pytest.approx(math.exp(-0.1 / 2.0), abs=0.02)


def matched_chair(**changes):
    base = {'wheel_radius_left_m': 0.17, 'wheel_radius_right_m': 0.17, 'motor_gain_left': 1.0,
            'motor_gain_right': 1.0, 'motor_tau_left_s': 0.12, 'motor_tau_right_s': 0.12,
            'caster_torque_nm': 0.0, 'encoder_noise_counts': 0.0, 'bias': NO_BIAS}
    base.update(changes)
    return PhysicalPlatform(PhysicalConfig(**base), seed=0)


def drive(platform, seconds, v_dot=0.5, ramp_s=1.0, dt=0.05):
    for k in range(int(seconds / dt)):
        platform.step(dt, Command(v_dot if k * dt < ramp_s else 0.0, 0.0))


def test_matched_chair_drives_straight_and_encoders_agree_with_the_truth():
    chair = matched_chair()
    drive(chair, 8.0)
    x, y, th = chair.true_pose()
    assert abs(y) < 1e-6 and abs(th) < 1e-6
    v, w = chair.encoder_velocity()
    assert v == pytest.approx(0.5, abs=0.01)   # PI loops settle on the setpoint despite drag
    ex, ey, _ = chair.encoder_pose()
    assert ex == pytest.approx(x, rel=2e-3)


def test_unmatched_drives_and_radii_turn_the_chair():
    chair = matched_chair(motor_gain_left=0.97, motor_gain_right=1.03)
    drive(chair, 8.0)
    assert chair.true_pose().theta > 0.1          # the stronger right drive turns it left
    # a radius mismatch is (but for the transients of the drive loops) invisible to the
    # encoders: they report nearly straight driving while the chair turns
    chair = matched_chair(wheel_radius_left_m=0.168, wheel_radius_right_m=0.172)
    drive(chair, 8.0)
    assert chair.true_pose().theta > 0.05
    assert abs(chair.encoder_pose().theta) < 0.25 * chair.true_pose().theta


def test_encoders_are_quantised():
    chair = matched_chair(encoder_counts_per_rev=64)
    drive(chair, 2.0, v_dot=0.05, ramp_s=0.5)
    left, right, vl, vr = chair.wheels()
    step = 2.0 * math.pi / 64
    assert left / step == pytest.approx(round(left / step), abs=1e-9)
    assert vl * 0.05 / step == pytest.approx(round(vl * 0.05 / step), abs=1e-9)


def test_inclined_course_slows_the_chair_on_the_way_up():
    assert course_slope('incline', 1.0) == 0.0
    assert course_slope('incline', 3.0) == pytest.approx(0.1)
    assert course_slope('incline', 5.5) == pytest.approx(-0.1)
    assert course_slope('flat', 3.0) == 0.0
    flat = matched_chair()
    hill = matched_chair(course='incline')
    speeds_flat, speeds_hill = [], []
    for k in range(int(12.0 / 0.05)):
        cmd = Command(0.5 if k * 0.05 < 1.0 else 0.0, 0.0)
        flat.step(0.05, cmd)
        hill.step(0.05, cmd)
        if 2.4 < hill.distance_m() < 3.9:   # the step, then the +10 % incline
            speeds_flat.append(flat.true_velocity()[0])
            speeds_hill.append(hill.true_velocity()[0])
    assert speeds_hill and min(speeds_hill) < min(speeds_flat) - 1e-3


def test_casters_perpendicular_at_start_turn_the_chair():
    quiet = matched_chair()
    casters = matched_chair(caster_torque_nm=6.0)
    drive(quiet, 4.0)
    drive(casters, 4.0)
    assert abs(casters.true_pose().theta) > abs(quiet.true_pose().theta) + 1e-3


# -- physical.inertia_factor (issue 18): mass and yaw inertia the drives are not tuned for

def test_inertia_factor_divides_the_first_acceleration_of_the_same_drive_forces():
    # from rest the PI loops push with the same forces whatever the inertia (their gains are
    # the nominal mass's) and nothing resists yet: v' = F / (f m), w' = T / (f (I_G + m a^2))
    h = PhysicalConfig().substep_s
    firsts = {}
    for factor in (1.0, 2.5):
        chair = matched_chair(inertia_factor=factor, motor_gain_right=1.2)
        chair.step(h, Command(1.0, 2.0))
        firsts[factor] = chair.true_velocity()
    v1, w1 = firsts[1.0]
    assert v1 > 0.0 and w1 > 0.0
    assert firsts[2.5] == pytest.approx((v1 / 2.5, w1 / 2.5), rel=1e-12)


def test_inertia_factor_slows_the_drives_but_not_where_they_settle():
    nominal, heavy = matched_chair(), matched_chair(inertia_factor=2.5)
    for chair in (nominal, heavy):
        drive(chair, 1.0)                                 # the ramp to 0.5 m/s only
    assert heavy.true_velocity()[0] < nominal.true_velocity()[0] - 0.01
    for chair in (nominal, heavy):
        drive(chair, 8.0, v_dot=0.0)
    # weight and resistance are unchanged: the PI loops settle on the same set-point
    assert heavy.true_velocity()[0] == pytest.approx(nominal.true_velocity()[0], abs=1e-3)
    assert heavy.true_velocity()[0] == pytest.approx(0.5, abs=0.01)
    with pytest.raises(ConfigError, match='inertia_factor'):
        SIM_PLATFORM.resolve({'physical.inertia_factor': 0.0})

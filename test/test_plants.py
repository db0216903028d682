"""Plant variants: each new model feature does what it says, deterministically, off by default."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core.bias import BiasConfig, BiasKind, BiasProcess
from wheelchair_control.core.config import make_platform
from wheelchair_control.core.config_files import config_path
from wheelchair_control.core.controller import Command
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.latency import LatencyConfig, LatentPlatform
from wheelchair_control.core.paper_platform import (lag_step, PaperPlatform,
                                                    PaperPlatformConfig)
from wheelchair_control.core.param_specs import SIM_PLATFORM
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.physical_platform import PhysicalConfig, PhysicalPlatform
from wheelchair_control.core.plants import get_plant, PLANTS

NO_BIAS = BiasConfig(kind=BiasKind.NONE)


def chair_platform_values(plant: str) -> dict:
    values = params_for_node([config_path('sim_platform_chair.yaml')], 'sim_platform')
    values.update(get_plant(plant).overrides)
    return SIM_PLATFORM.resolve(values)


# -- velocity-controlled drives: a first-order lag behind the integrated command --

def test_lag_step_is_the_exact_solution_of_the_lag():
    v_set, v, rate, tau, dt = 0.2, 0.05, 1.5, 0.3, 0.1
    # fine Euler integration of v' = (v_set(t) - v) / tau with v_set ramping at `rate`
    n = 100_000
    h = dt / n
    x, area, s = v, 0.0, v_set
    for _ in range(n):
        area += x * h
        x += (s - x) / tau * h
        s += rate * h
    set_end, v_end, v_mean = lag_step(v_set, v, rate, tau, dt)
    assert set_end == pytest.approx(v_set + rate * dt)
    assert v_end == pytest.approx(x, rel=1e-4)
    assert v_mean == pytest.approx(area / dt, rel=1e-4)


def test_without_lag_the_paper_plant_is_unchanged():
    plain = PaperPlatform(PaperPlatformConfig(k_v=0.8, bias=NO_BIAS))
    lag0 = PaperPlatform(PaperPlatformConfig(k_v=0.8, bias=NO_BIAS, tau_v_s=0.0))
    for k in range(30):
        cmd = Command(math.sin(k / 5.0), 0.3 * math.cos(k / 7.0))
        plain.step(0.1, cmd)
        lag0.step(0.1, cmd)
    assert plain.true_pose() == lag0.true_pose()
    assert plain.encoder_velocity() == lag0.encoder_velocity()


def test_a_lagged_drive_reaches_63_percent_of_a_set_point_step_after_tau():
    tau = 0.4
    p = PaperPlatform(PaperPlatformConfig(bias=NO_BIAS, tau_v_s=tau, tau_omega_s=0.2))
    p.step(0.1, Command(5.0, 2.0))          # set-points 0.5 m/s, 0.2 rad/s after one step
    v_first, w_first = p.encoder_velocity()
    assert 0.0 < v_first < 0.5 and 0.0 < w_first < 0.2
    for _ in range(3):                      # hold: 0.4 s after the set-point step
        p.step(0.1, Command(0.0, 0.0))
    v, _ = p.encoder_velocity()
    # the ramp over the first step shifts the exponential by about half a step
    expected = 0.5 * (1.0 - math.exp(-(0.4 - 0.05) / tau))
    assert v == pytest.approx(expected, rel=0.02)
    for _ in range(40):
        p.step(0.1, Command(0.0, 0.0))
    assert_allclose(p.encoder_velocity(), (0.5, 0.2), rtol=1e-3)


# -- wheel slip and caster flutter --

def straight_run(config: PhysicalConfig, seconds: float = 6.0, seed: int = 0):
    p = PhysicalPlatform(config, seed)
    headings, enc_v = [], []
    for k in range(int(seconds / 0.1)):
        p.step(0.1, Command(0.5 if k < 10 else 0.0, 0.0))     # 0.5 m/s, straight
        headings.append(p.true_pose().theta)
        enc_v.append(p.wheels().velocity_left)
    return p, np.array(headings), np.array(enc_v)


MATCHED = {'wheel_radius_left_m': 0.17, 'wheel_radius_right_m': 0.17, 'motor_gain_left': 1.0,
           'motor_gain_right': 1.0, 'motor_tau_left_s': 0.12, 'motor_tau_right_s': 0.12,
           'caster_torque_nm': 0.0, 'encoder_noise_counts': 0.0, 'bias': NO_BIAS}


def test_a_slipping_left_wheel_on_the_patch_turns_the_chair_left():
    _, straight, _ = straight_run(PhysicalConfig(**MATCHED))
    assert np.max(np.abs(straight)) < 1e-6
    slip, heading, _ = straight_run(PhysicalConfig(**MATCHED, slip_left=0.2, slip_from_m=0.5,
                                                   slip_to_m=1.0))
    assert heading[-1] > 0.05                      # the left side moved less: turned left
    before = heading[:4]                           # under 0.5 m travelled
    assert np.max(np.abs(before)) < 1e-6
    # past the patch the heading stops changing (the drives' loops hold equal wheel speeds)
    assert heading[-1] == pytest.approx(heading[-10], abs=2e-3)


def test_a_slipping_wheel_turns_faster_than_the_ground_under_it():
    config = PhysicalConfig(**MATCHED, slip_left=0.2, slip_right=0.2)
    p, heading, left = straight_run(config, seconds=3.0)
    v, _ = p.true_velocity()
    # the drives hold the wheel speed; the chair moves at (1 - s) of it
    assert np.max(np.abs(heading)) < 1e-6
    assert v == pytest.approx(0.8 * 0.5, rel=0.03)
    assert left[-1] * 0.17 == pytest.approx(0.5, rel=0.03)


def test_caster_flutter_disturbs_the_heading_and_is_seeded():
    quiet = straight_run(PhysicalConfig(**MATCHED))[1]
    a = straight_run(PhysicalConfig(**MATCHED, caster_flutter_nm=3.0), seed=4)[1]
    b = straight_run(PhysicalConfig(**MATCHED, caster_flutter_nm=3.0), seed=4)[1]
    c = straight_run(PhysicalConfig(**MATCHED, caster_flutter_nm=3.0), seed=5)[1]
    assert np.max(np.abs(quiet)) < 1e-6
    assert np.max(np.abs(a)) > 1e-3
    assert_allclose(a, b)
    assert not np.allclose(a, c)


# -- drifting bias --

def test_a_drifting_bias_mean_moves_linearly():
    cfg = BiasConfig(kind=BiasKind.CONSTANT, mean_v_mps=0.01, mean_omega_radps=0.1,
                     std_v_mps=0.0, std_omega_radps=0.0, drift_v_mps_per_s=0.002,
                     drift_omega_radps_per_s=-0.005)
    process = BiasProcess(cfg, 0)
    samples = np.array([process.sample(0.1) for _ in range(100)])
    t = 0.1 * np.arange(1, 101)
    assert_allclose(samples[:, 0], 0.01 + 0.002 * t, atol=1e-12)
    assert_allclose(samples[:, 1], 0.1 - 0.005 * t, atol=1e-12)


def test_a_drifting_ou_bias_is_the_steady_one_plus_the_drift():
    steady = BiasConfig(kind=BiasKind.OU, mean_v_mps=0.01, mean_omega_radps=0.11,
                        std_v_mps=0.01, std_omega_radps=0.02)
    drifting = BiasConfig(kind=BiasKind.OU, mean_v_mps=0.01, mean_omega_radps=0.11,
                          std_v_mps=0.01, std_omega_radps=0.02, drift_omega_radps_per_s=0.005)
    a, b = BiasProcess(steady, 3), BiasProcess(drifting, 3)
    for k in range(1, 201):
        wa = a.sample(0.1)[1]
        wb = b.sample(0.1)[1]
        assert wb == pytest.approx(wa + 0.005 * 0.1 * k, abs=1e-12)


# -- latency --

def paper_pair(latency: LatencyConfig):
    cfg = PaperPlatformConfig(bias=NO_BIAS)
    return PaperPlatform(cfg), LatentPlatform(PaperPlatform(cfg), latency)


def test_latency_of_whole_steps_reports_the_state_of_steps_ago():
    ref, late = paper_pair(LatencyConfig(pose_latency_s=0.2, odom_latency_s=0.1))
    poses, velocities = [ref.true_pose()], [ref.encoder_velocity()]
    for k in range(30):
        cmd = Command(0.5 * math.cos(k / 4.0), 0.4 * math.sin(k / 3.0))
        ref.step(0.1, cmd)
        late.step(0.1, cmd)
        poses.append(ref.true_pose())
        velocities.append(ref.encoder_velocity())
        m = late.measurement()
        assert late.true_pose() == ref.true_pose()          # the truth is the present
        assert_allclose((m.x, m.y, m.theta), poses[max(0, k + 1 - 2)], atol=1e-12)
        assert_allclose((m.v, m.omega), velocities[max(0, k + 1 - 1)], atol=1e-12)
        assert_allclose(late.encoder_velocity(), velocities[max(0, k + 1 - 1)], atol=1e-12)


def test_latency_within_a_step_interpolates_between_samples():
    ref, late = paper_pair(LatencyConfig(pose_latency_s=0.05, odom_latency_s=0.025))
    for k in range(10):
        before_pose, before_v = ref.true_pose(), ref.encoder_velocity()
        ref.step(0.1, Command(1.0, 0.5))
        late.step(0.1, Command(1.0, 0.5))
        now_pose, now_v = ref.true_pose(), ref.encoder_velocity()
        m = late.measurement()
        assert_allclose((m.x, m.y, m.theta), 0.5 * (np.array(before_pose) + now_pose),
                        atol=1e-12)
        assert_allclose((m.v, m.omega), 0.25 * np.array(before_v) + 0.75 * np.array(now_v),
                        atol=1e-12)


def test_no_latency_means_no_wrapper():
    values = chair_platform_values('chair')
    assert not isinstance(make_platform(values), LatentPlatform)
    values = chair_platform_values('latency-50ms')
    platform = make_platform(values)
    assert isinstance(platform, LatentPlatform)
    assert platform.config == LatencyConfig(0.05, 0.05)


# -- the named plants --

@pytest.mark.parametrize('name', sorted(PLANTS))
def test_every_plant_is_sim_platform_params_the_node_accepts(name):
    # the node builds its model with make_platform from the same resolved values
    values = chair_platform_values(name)
    platform = make_platform(values, seed=1)
    for _ in range(20):
        platform.step(0.1, Command(0.5, 0.1))
    v, w = platform.true_velocity()
    assert math.isfinite(v) and math.isfinite(w) and v > 0.1


def test_plants_change_what_they_name_and_nothing_else():
    base = chair_platform_values('chair')
    for name, plant in PLANTS.items():
        values = chair_platform_values(name)
        changed = {k for k in values if values[k] != base[k]}
        assert changed == {k for k, v in plant.overrides.items() if base[k] != v}, name


def test_unknown_plant_lists_the_plants():
    with pytest.raises(ConfigError, match='lag-0.4'):
        get_plant('nope')

"""
The full chain in simulation: controller -> CAN bridge -> simulated CiA 402 drives -> chair.

``wheelchair-bringup sim-can`` runs the paper's line-then-circle scenario end to end over a
virtual CAN bus and must track it like the core closed loop of the same seed: each MSE within
a factor 3 of it, the lateral error under 10 cm.  The issue's aim, within 50 % of the
``sim_platform`` closed loop, is measured by ``bench/bench_sim_can.py`` (BENCHMARKS.md): it is
met in some runs and missed by up to 1.8x in others (wall-clock timing on a shared machine), so
it is not asserted here.
"""

from __future__ import annotations

import math

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from wheelchair_control.can.odometry import EncoderOdometry
from wheelchair_control.core.bias import BiasConfig, BiasKind
from wheelchair_control.core.wheel_platform import WheelDrivenPlatform, WheelPlatformConfig
from wheelchair_control.core.runner import run_once
from wheelchair_control.nodes import bringup

MSE = ('mse_x', 'mse_y', 'mse_theta')


def test_wheel_platform_moves_with_true_radii_and_bias():
    bias = BiasConfig(kind=BiasKind.CONSTANT, mean_v_mps=0.0, mean_omega_radps=0.1,
                      std_v_mps=0.0, std_omega_radps=0.0)
    chair = WheelDrivenPlatform(WheelPlatformConfig(0.17, 0.18, 0.5, bias, 0.1))
    for _ in range(100):
        chair.step(0.01, 2.0, 2.0)
    v, w = chair.true_velocity()
    assert v == pytest.approx(0.5 * (0.34 + 0.36))
    assert w == pytest.approx((0.36 - 0.34) / 0.5 + 0.1)
    assert chair.true_pose().theta == pytest.approx(w * 1.0)


def test_white_bias_is_redrawn_once_per_period():
    chair = WheelDrivenPlatform(WheelPlatformConfig(bias=BiasConfig(kind=BiasKind.WHITE),
                                                    bias_period_s=0.1), seed=3)
    seen = []
    for _ in range(50):
        chair.step(0.02, 1.0, 1.0)
        seen.append(chair.true_velocity())
    assert len(set(seen)) == 10                  # 50 steps of 20 ms: 10 draws


def test_odometry_twist_from_the_drives_measured_rates():
    odometry = EncoderOdometry(0.17, 0.17, 0.5)
    state = odometry.update(0.02, 0.02, 0.013, wheel_rates_radps=(2.0, 2.2))
    assert state.x_m == pytest.approx(0.0034)                # pose from the increments
    assert state.v_m_s == pytest.approx(0.17 * 2.1)           # twist from the rates
    assert state.omega_rad_s == pytest.approx(0.17 * 0.2 / 0.5)
    assert math.isclose(odometry.update(0.02, 0.02, 0.01).v_m_s, 0.34)


def test_a_chair_with_still_wheels_does_not_drift():
    chair = WheelDrivenPlatform(WheelPlatformConfig(bias=BiasConfig(kind=BiasKind.WHITE)), 1)
    for _ in range(100):
        chair.step(0.01, 0.0, 0.0)
    assert chair.true_pose() == (0.0, 0.0, 0.0)
    chair.step(0.01, 1.0, 1.0)
    assert chair.true_pose() != (0.0, 0.0, 0.0)


@pytest.mark.slow
@pytest.mark.ros
def test_sim_can_tracks_the_paper_scenario_end_to_end():
    files = bringup.default_params_files() + [bringup.config_dir() / 'controller_sim_can.yaml']
    setup = bringup.resolve('sim-can', files, seed=0)
    assert setup.realtime                       # the bus runs on the wall clock
    core = run_once(setup.params, 'itc', 0).metrics
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        executor = SingleThreadedExecutor(context=context)
        metrics = bringup.run(setup, timeout_s=120.0, executor=executor,
                              context=context).metrics
        executor.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
    assert abs(metrics.samples - core.samples) <= 3
    assert metrics.max_lateral_error < 0.1
    for key in MSE:
        sim_can, simulated = getattr(metrics, key), getattr(core, key)
        assert sim_can < 3.0 * simulated, f'{key}: sim-can {sim_can:.3e}, core {simulated:.3e}'

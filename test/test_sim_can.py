"""
The full chain in simulation: controller -> CAN bridge -> simulated CiA 402 drives -> chair.

``wheelchair-bringup sim-can`` runs the paper's line-then-circle scenario end to end over a
virtual CAN bus.  Its MSEs (means over three seeds, as ``wheelchair-sim`` reports them) must be
within 50 % of the ``sim_platform`` closed loop with the same parameters and seeds, both on the
wall clock.
"""

from __future__ import annotations

import math

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from wheelchair_control.can.odometry import EncoderOdometry
from wheelchair_control.core.bias import BiasConfig, BiasKind
from wheelchair_control.core.wheel_platform import WheelDrivenPlatform, WheelPlatformConfig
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


@pytest.mark.slow
@pytest.mark.ros
def test_sim_can_tracks_the_paper_scenario_like_sim_platform():
    files = bringup.default_params_files() + [bringup.config_dir() / 'controller_sim_can.yaml']
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        runs: dict[str, list] = {'sim-can': [], 'sim': []}
        for seed in (0, 1, 2):
            for backend in runs:
                setup = bringup.resolve(backend, files, seed=seed, realtime=True)
                executor = SingleThreadedExecutor(context=context)
                runs[backend].append(bringup.run(setup, timeout_s=120.0, executor=executor,
                                                 context=context).metrics)
                executor.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
    assert all(m.samples > 240 for metrics in runs.values() for m in metrics)
    for key in MSE:
        can = sum(getattr(m, key) for m in runs['sim-can']) / 3
        sim = sum(getattr(m, key) for m in runs['sim']) / 3
        message = f'{key}: sim-can {can:.3e}, sim {sim:.3e} ({can / sim:.2f}x)'
        assert 0.5 <= can / sim <= 1.5, message

"""
The full chain in simulation: controller -> CAN bridge -> simulated CiA 402 drives -> chair.

``wheelchair-bringup sim-can`` runs the paper's line-then-circle scenario end to end over a
virtual CAN bus and must track it within 50 % of the ``sim_platform`` closed loop with the same
seeds and parameters (the issue's aim): every MSE, as a mean over three seeds like the paper's
Table 1.  ``bench/bench_sim_can.py`` measures the same against the wall-clock loop too
(BENCHMARKS.md).
"""

from __future__ import annotations

import math

import pytest
import rclpy

from wheelchair_control.can.odometry import EncoderOdometry
from wheelchair_control.core.bias import BiasConfig, BiasKind
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.wheel_platform import WheelDrivenPlatform, WheelPlatformConfig
from wheelchair_control.nodes import bringup, sim_can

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


def test_an_external_bias_clock_draws_at_the_callers_instants_once_the_wheels_turned():
    config = WheelPlatformConfig(bias=BiasConfig(kind=BiasKind.WHITE), external_bias_clock=True)
    chair = WheelDrivenPlatform(config, seed=4)
    first = (chair._v_b, chair._w_b)
    chair.start_bias_period()                    # wheels never turned: the first draw stays
    assert (chair._v_b, chair._w_b) == first
    for _ in range(30):                          # 0.3 s in motion: the platform draws nothing
        chair.step(0.01, 1.0, 1.0)
    assert (chair._v_b, chair._w_b) == first
    chair.start_bias_period()
    assert (chair._v_b, chair._w_b) != first
    reference = WheelDrivenPlatform(WheelPlatformConfig(bias=config.bias), seed=4)
    reference.step(0.1, 1.0, 1.0)
    reference.step(0.1, 1.0, 1.0)                # the platform's clock: the second draw
    assert (chair._v_b, chair._w_b) == (reference._v_b, reference._w_b)


def test_the_simulated_bring_up_widens_the_timeouts_a_process_stall_would_trip():
    values = sim_can.bridge_values([], bringup.config_dir(), bringup.resolve('sim').params[
        'controller'])
    assert values['cmd_timeout_s'] >= sim_can.SIM_CMD_TIMEOUT_S
    assert values['drives.heartbeat_timeout_s'] >= sim_can.SIM_HEARTBEAT_TIMEOUT_S
    assert values['drives.master_heartbeat_timeout_ms'] >= 1000 * sim_can.SIM_HEARTBEAT_TIMEOUT_S
    chair_values = params_for_node([bringup.config_dir() / 'can_bridge.yaml'], 'can_bridge')
    assert chair_values['drives.heartbeat_timeout_s'] < sim_can.SIM_HEARTBEAT_TIMEOUT_S


def test_a_chair_with_still_wheels_does_not_drift():
    chair = WheelDrivenPlatform(WheelPlatformConfig(bias=BiasConfig(kind=BiasKind.WHITE)), 1)
    for _ in range(100):
        chair.step(0.01, 0.0, 0.0)
    assert chair.true_pose() == (0.0, 0.0, 0.0)
    chair.step(0.01, 1.0, 1.0)
    assert chair.true_pose() != (0.0, 0.0, 0.0)


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.ros
def test_sim_can_tracks_the_paper_scenario_within_50_percent_of_the_sim_platform_loop():
    files = bringup.default_params_files() + [bringup.config_dir() / 'controller_sim_can.yaml']
    seeds = (0, 1, 2)
    runs, cores = [], []
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        for seed in seeds:
            setup = bringup.resolve('sim-can', files, seed=seed)
            assert setup.realtime                       # the bus runs on the wall clock
            # the sim_platform closed loop: lockstep ``wheelchair-bringup sim`` gives these
            # metrics (test_bringup.py)
            cores.append(run_once(setup.params, 'itc', seed).metrics)
            runs.append(bringup.run(setup, timeout_s=120.0, context=context))
    finally:
        rclpy.try_shutdown(context=context)
    for result, core in zip(runs, cores):
        stamps_ns = sorted(result.samples.truth)
        periods = [(b - a) / 1e8 for a, b in zip(stamps_ns, stamps_ns[1:])]
        assert all(abs(p - round(p)) < 1e-6 for p in periods)  # the truth is on a 0.1 s grid
        assert abs(result.metrics.samples - core.samples) <= 3
        assert result.metrics.max_lateral_error < 0.1
    # What a failure needs to be read: how each run started, and how the commands arrived.
    # The bridge gives each acceleration the time to the next command's stamp (at most
    # accel_cmd.period_s), carrying into the next command what one still owed when the next
    # came early; before that carry, a second command 50 ms after the first cut the 4.4 m/s^2
    # start step short and gave 2.7-5x that seed's MSE_x (CI, 2026-12-25).  The stamps are
    # on the pose grid whatever the delays; the arrivals show them.
    timing = []
    for result in runs:
        stamps_ns = sorted(result.samples.accel)
        arrivals = [result.samples.arrival_s[s] for s in stamps_ns]
        gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
        timing.append(f'reference {(stamps_ns[0] - min(result.samples.reference)) / 1e9:.3f} s '
                      f'before the first command, which acted {gaps[0]:.3f} s, largest gap '
                      f'between command arrivals {max(gaps):.3f} s at '
                      f't = {(stamps_ns[gaps.index(max(gaps))] - stamps_ns[0]) / 1e9:.1f} s')
    # the paper's MSEs are means over runs (Table 1); so are these, over three seeds
    for key in MSE:
        sim_can = sum(getattr(r.metrics, key) for r in runs) / len(seeds)
        simulated = sum(getattr(c, key) for c in cores) / len(seeds)
        per_seed = ', '.join(f'{getattr(r.metrics, key) / getattr(c, key):.2f}x'
                             for r, c in zip(runs, cores))
        assert sim_can <= 1.5 * simulated, (
            f'{key}: sim-can {sim_can:.3e}, closed loop {simulated:.3e} (per seed {per_seed}; '
            f'{"; ".join(timing)})')


@pytest.mark.ros
def test_the_simulated_chair_reports_a_stall_of_its_physics():
    """The deployment campaign says when the rig itself stalled (its drives wait with it)."""
    import time

    from wheelchair_control.can.bridge_params import CAN_BRIDGE
    from wheelchair_control.core.param_specs import SIM_PLATFORM

    values = CAN_BRIDGE.resolve(sim_can.bridge_values([], bringup.config_dir(), bringup.resolve(
        'sim').params['controller']))
    platform = SIM_PLATFORM.resolve(params_for_node([bringup.config_dir() / 'sim_platform.yaml'],
                                                    SIM_PLATFORM.node_name))
    context = rclpy.Context()
    rclpy.init(context=context)
    chair = sim_can.SimChair(platform, values, context=context)

    def until(condition) -> bool:
        deadline = time.monotonic() + 10.0  # a wait for the thread, not a measurement
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.01)
        return condition()

    try:
        assert until(lambda: chair.physics_gap_max_s > 0.0)  # the thread runs
        chair.reset_physics_gap()
        # the physics thread blocks on the lock for the whole hold (a lower bound of the gap
        # it records, however the threads are scheduled), as in a stalled process
        with chair._lock:
            time.sleep(0.25)
        assert until(lambda: chair.physics_gap_max_s >= 0.24)
        chair.reset_physics_gap()
        assert chair.physics_gap_max_s < 0.24  # the stall is forgotten (wake-ups go on)
    finally:
        chair.destroy_node()
        rclpy.shutdown(context=context)

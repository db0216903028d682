"""The velocity-level platform (De La Cruz and Carelli 2008): its equations, steady state, pose."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from wheelchair_control.core.bias import BiasConfig, BiasKind
from wheelchair_control.core.config import make_platform
from wheelchair_control.core.controller import Command
from wheelchair_control.core.geometry import integrate_arc
from wheelchair_control.core.param_specs import SIM_PLATFORM
from wheelchair_control.core.velocity_platform import (CARELLI_THETA, velocity_derivative,
                                                       VelocityPlatform,
                                                       VelocityPlatformConfig)

NO_BIAS = BiasConfig(kind=BiasKind.NONE)


def test_derivative_by_hand():
    # u' = (theta3 w^2 - theta4 u + u_ref) / theta1, w' = (-theta5 u w - theta6 w + w_ref) / theta2
    theta = (0.2604, 0.2509, -0.000499, 0.9965, 0.00263, 1.0768)
    u_dot, w_dot = velocity_derivative(0.5, 0.4, 0.7, 0.3, theta)
    assert u_dot == pytest.approx((-0.000499 * 0.16 - 0.9965 * 0.5 + 0.7) / 0.2604, rel=1e-14)
    assert w_dot == pytest.approx((-0.00263 * 0.2 - 1.0768 * 0.4 + 0.3) / 0.2509, rel=1e-14)
    # worked: (0.7 - 0.49825 - 0.0000798) / 0.2604 = 0.774463,
    # (0.3 - 0.43072 - 0.000526) / 0.2509 = -0.523101
    assert u_dot == pytest.approx(0.774463, abs=1e-6)
    assert w_dot == pytest.approx(-0.523101, abs=1e-6)


def _exact(theta, u0, w0, ur0, wr0, a, alpha, t_s):
    """Return the model integrated by scipy to 1e-12, the references ramping at (a, alpha)."""
    def rhs(t, y):
        return velocity_derivative(y[0], y[1], ur0 + a * t, wr0 + alpha * t, theta)
    sol = solve_ivp(rhs, (0.0, t_s), [u0, w0], method='DOP853', rtol=1e-12, atol=1e-14)
    return sol.y[0, -1], sol.y[1, -1]


def test_one_step_against_an_independent_integration():
    platform = VelocityPlatform(VelocityPlatformConfig(bias=NO_BIAS))
    # from rest the command is integrated into the references: u_ref = 1.2 t, w_ref = -0.8 t
    platform.step(0.1, Command(1.2, -0.8))
    u, w = platform.encoder_velocity()
    assert (u, w) == pytest.approx(_exact(CARELLI_THETA, 0.0, 0.0, 0.0, 0.0, 1.2, -0.8, 0.1),
                                   abs=1e-10)
    # and a second step goes on from that state and the references reached (0.12, -0.08)
    platform.step(0.1, Command(-0.5, 0.3))
    assert platform.encoder_velocity() == pytest.approx(
        _exact(CARELLI_THETA, u, w, 0.12, -0.08, -0.5, 0.3, 0.1), abs=1e-10)
    # a small first step by hand: u' = u_ref / theta1 at rest, u(h) ~ a h^2 / (2 theta1)
    small = VelocityPlatform(VelocityPlatformConfig(bias=NO_BIAS))
    small.step(0.005, Command(1.0, 0.0))
    assert small.encoder_velocity()[0] == pytest.approx(0.005 ** 2 / (2 * 0.2604), rel=1e-2)


def _steady(theta, u_ref, w_ref):
    """Solve theta3 w^2 - theta4 u + u_ref = 0, -theta5 u w - theta6 w + w_ref = 0."""
    t1, t2, t3, t4, t5, t6 = theta
    u, w = u_ref / t4, w_ref / t6
    for _ in range(100):  # a contraction: the couplings theta3, theta5 are weak
        u = (t3 * w * w + u_ref) / t4
        w = w_ref / (t5 * u + t6)
    return u, w


def test_constant_references_settle_on_the_models_steady_state():
    platform = VelocityPlatform(VelocityPlatformConfig(bias=NO_BIAS))
    platform.step(0.5, Command(1.0, 1.2))    # references ramp to (0.5, 0.6), then held
    for _ in range(100):
        platform.step(0.1, Command(0.0, 0.0))
    u, w = platform.encoder_velocity()
    expected = _steady(CARELLI_THETA, 0.5, 0.6)
    assert (u, w) == pytest.approx(expected, rel=1e-9)
    # the identified static gains: 1 / theta4 = 1.0035 in v, about 1 / theta6 = 0.93 in yaw
    assert u / 0.5 == pytest.approx(1.0 / 0.9965, rel=1e-3)
    assert w / 0.6 == pytest.approx(0.93, abs=0.01)
    # the time constants theta1 / theta4 = 0.26 s, theta2 / theta6 = 0.23 s: a step settles to
    # 1 - e^-1 of its change in that time
    step = VelocityPlatform(VelocityPlatformConfig(bias=NO_BIAS))
    step._u_ref = 0.5          # a set-point step (the bridge's integral jumped), from rest
    step.step(0.2613, Command(0.0, 0.0))
    assert step.encoder_velocity()[0] == pytest.approx((1 - math.exp(-1)) * 0.5 / 0.9965,
                                                       rel=1e-3)


def test_the_pose_follows_the_velocities_and_the_bias_moves_the_truth_only():
    bias = BiasConfig(kind=BiasKind.CONSTANT, mean_v_mps=0.02, mean_omega_radps=-0.05,
                      std_v_mps=0.0, std_omega_radps=0.0)
    platform = VelocityPlatform(VelocityPlatformConfig(bias=bias), seed=3)
    platform.reset((1.0, 2.0, 0.3))
    platform.step(0.4, Command(1.0, 0.5))
    for _ in range(150):                      # settle at constant references
        platform.step(0.1, Command(0.0, 0.0))
    u, w = platform.encoder_velocity()
    ex, ey, eth = platform.encoder_pose()
    tx, ty, tth = platform.true_pose()
    platform.step(1.0, Command(0.0, 0.0))
    # at steady state: exact arcs, the encoders' at (u, w), the truth's at (u + v_b, w + w_b)
    assert platform.encoder_pose() == pytest.approx(integrate_arc(ex, ey, eth, u, w, 1.0),
                                                    abs=1e-9)
    assert platform.true_pose() == pytest.approx(
        integrate_arc(tx, ty, tth, u + 0.02, w - 0.05, 1.0), abs=1e-9)
    assert platform.true_velocity() == pytest.approx((u + 0.02, w - 0.05), abs=1e-12)
    meas = platform.measurement()
    assert (meas.v, meas.omega) == (u, w)
    assert (meas.x, meas.y, meas.theta) == tuple(platform.true_pose())
    # the wheels turn with the platform velocities
    wheels = platform.wheels()
    assert wheels.velocity_left == pytest.approx((u - 0.28 * w) / 0.17)
    assert wheels.velocity_right == pytest.approx((u + 0.28 * w) / 0.17)


def test_deterministic_per_seed_and_reset():
    def run(seed):
        p = VelocityPlatform(VelocityPlatformConfig(), seed=seed)
        for k in range(20):
            p.step(0.1, Command(0.3 * math.sin(k), 0.4 * math.cos(k)))
        return tuple(p.true_pose())
    assert run(4) == run(4)
    assert run(4) != run(5)            # the white bias of the default config
    p = VelocityPlatform(VelocityPlatformConfig(), seed=4)
    p.step(0.1, Command(1.0, 1.0))
    p.reset()
    assert p.encoder_velocity() == (0.0, 0.0) and tuple(p.true_pose()) == (0.0, 0.0, 0.0)


def test_sim_platform_model_velocity_builds_it_and_refuses_bad_theta():
    values = SIM_PLATFORM.resolve({'model': 'velocity', 'initial_pose': [0.5, 0.0, 0.1]})
    platform = make_platform(values, seed=0)
    assert isinstance(platform, VelocityPlatform)
    assert platform.config.theta == CARELLI_THETA
    assert tuple(platform.true_pose()) == (0.5, 0.0, 0.1)
    with pytest.raises(ValueError, match='theta1 and theta2'):
        VelocityPlatformConfig(theta=(0.0, 0.25, 0.0, 1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match='six finite'):
        VelocityPlatformConfig(theta=(0.26, 0.25, 0.0, 1.0, 0.0, math.nan))
    with pytest.raises(Exception, match='theta1 and theta2'):
        SIM_PLATFORM.resolve({'model': 'velocity', 'velocity.theta': [0.2, -0.1, 0, 1, 0, 1]})
    assert np.isfinite(platform.encoder_velocity()).all()

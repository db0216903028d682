"""ITC and KTC laws: hand-computed values, the Lyapunov derivative, eq. (31), reversing."""

from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st
import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core.geometry import wrap_angle
from wheelchair_control.core.kinematic import (BiasEstimatorConfig, itc_error, itc_law,
                                               ItcGains, ItcLaw, ktc_error, ktc_law, KtcGains,
                                               TrackingError)
from wheelchair_control.core.trajectories import Reference

A = 0.25


def ref_at(x_g, y_g, theta, v, omega):
    return Reference(0.0, x_g, y_g, theta, v, omega, 0.0, 0.0,
                     x_g - A * math.cos(theta), y_g - A * math.sin(theta))


def test_itc_error_and_law_against_hand_computed_values():
    # platform C at the origin heading 0: G = (0.25, 0).  Reference G at (1.25, 0.5), 0.3 rad.
    ref = ref_at(1.25, 0.5, 0.3, 0.4, 0.2)
    err = itc_error(0.0, 0.0, 0.0, ref, A, A)
    assert (err.x_e, err.y_e, err.theta_e) == pytest.approx((1.0, 0.5, 0.3))
    v_t, w_t = itc_law(err, ref, A, ItcGains(1.0, 2.0), 0.01, 0.1)
    # v_T = v_R cos 0.3 - a w_R sin 0.3 + K_x x_e - v_b
    assert v_t == pytest.approx(0.4 * math.cos(0.3) - 0.25 * 0.2 * math.sin(0.3) + 1.0 - 0.01)
    # w_T = w_R cos 0.3 + v_R / a sin 0.3 + K_y y_e - w_b
    assert w_t == pytest.approx(0.2 * math.cos(0.3) + 0.4 / 0.25 * math.sin(0.3) + 1.0 - 0.1)


def test_itc_error_is_rotated_into_the_platform_frame():
    ref = ref_at(0.0, 1.0 + A, math.pi / 2, 0.4, 0.0)
    # platform at the origin heading +90 deg: G at (0, 0.25); reference G 1 m ahead of it
    err = itc_error(0.0, 0.0, math.pi / 2, ref, A, A)
    assert (err.x_e, err.y_e, err.theta_e) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_ktc_error_and_law_against_hand_computed_values():
    ref = ref_at(1.25, 0.5, 0.3, 0.4, 0.2)
    err = ktc_error(0.0, 0.0, 0.0, ref, A)
    x_rc = 1.25 - A * math.cos(0.3)
    y_rc = 0.5 - A * math.sin(0.3)
    assert (err.x_e, err.y_e, err.theta_e) == pytest.approx((x_rc, y_rc, 0.3))
    v, w = ktc_law(err, ref, KtcGains(1.0, 2.0, 3.0))
    assert v == pytest.approx(0.4 * math.cos(0.3) + 1.0 * x_rc)
    assert w == pytest.approx(0.2 + 0.4 * (3.0 * math.sin(0.3) + 2.0 * y_rc))


def error_rates(err, v, w, ref, a):
    """Return the paper's eq. (12)/(26): the G-point error's derivative for (v, w) at C."""
    return (err.y_e * w - v + ref.v * math.cos(err.theta_e)
            - a * ref.omega * math.sin(err.theta_e),
            -err.x_e * w + ref.v * math.sin(err.theta_e) - a * w
            + a * ref.omega * math.cos(err.theta_e),
            ref.omega - w)


finite = st.floats(-2.0, 2.0)


@settings(max_examples=200, deadline=None)
@given(x_e=finite, y_e=finite, theta_e=st.floats(-3.1, 3.1), v_r=st.floats(-1.0, 1.0),
       w_r=st.floats(-1.0, 1.0), k_x=st.floats(0.1, 5.0), k_y=st.floats(0.1, 5.0),
       v_b=st.floats(-0.2, 0.2), w_b=st.floats(-0.3, 0.3))
def test_lyapunov_derivative_under_perfect_velocity_tracking(x_e, y_e, theta_e, v_r, w_r, k_x,
                                                             k_y, v_b, w_b):
    """V = (x_e^2 + y_e^2)/2 has V' = -K_x x_e^2 - a K_y y_e^2 when the bias is known."""
    err = TrackingError(x_e, y_e, theta_e)
    ref = Reference(0.0, 0.0, 0.0, 0.0, v_r, w_r)
    v_t, w_t = itc_law(err, ref, A, ItcGains(k_x, k_y), v_b, w_b)
    # perfect velocity tracking: the motion is the target plus the (known) bias, eqs. (5)-(6)
    dx, dy, _ = error_rates(err, v_t + v_b, w_t + w_b, ref, A)
    v_dot = x_e * dx + y_e * dy
    assert v_dot == pytest.approx(-k_x * x_e ** 2 - A * k_y * y_e ** 2, abs=1e-9)


def closed_loop_jacobian(v_r, w_r, k_x, k_y, offset, h=1e-6):
    """Numerical Jacobian of (x_e, y_e, theta_e)' at zero error for the law at ``offset``."""
    ref = Reference(0.0, 0.0, 0.0, 0.0, v_r, w_r)

    def f(state):
        err = TrackingError(*state)
        v, w = itc_law(err, ref, offset, ItcGains(k_x, k_y), 0.0, 0.0)
        return np.array(error_rates(err, v, w, ref, offset))

    jac = np.empty((3, 3))
    for i in range(3):
        step = np.zeros(3)
        step[i] = h
        jac[:, i] = (f(step) - f(-step)) / (2 * h)
    return jac


@pytest.mark.parametrize('v_r,w_r,k_x,k_y', [(0.4, 0.4, 1.0, 1.0), (0.45, 0.0, 0.5, 0.5),
                                             (1.0, -0.3, 2.0, 4.0)])
def test_linearisation_matches_eq_31(v_r, w_r, k_x, k_y):
    jac = closed_loop_jacobian(v_r, w_r, k_x, k_y, A)
    expected = np.array([[-k_x, w_r, 0.0], [-w_r, -A * k_y, 0.0], [0.0, -k_y, -v_r / A]])
    assert_allclose(jac, expected, atol=1e-6)
    eig = np.sort_complex(np.linalg.eigvals(jac))
    # f(l) = (l + v_R/a)(l^2 + (K_x + a K_y) l + a K_x K_y + w_R^2)
    roots = np.concatenate([[-v_r / A], np.roots([1.0, k_x + A * k_y, A * k_x * k_y + w_r ** 2])])
    assert_allclose(eig, np.sort_complex(roots), atol=1e-6)
    assert np.all(eig.real < 0)


def test_papers_law_is_unstable_when_reversing_and_the_fix_is_stable():
    paper = np.linalg.eigvals(closed_loop_jacobian(-0.3, 0.0, 0.5, 0.5, A))
    assert paper.real.max() == pytest.approx(0.3 / A, rel=1e-6)   # +|v_R| / a
    fixed = np.linalg.eigvals(closed_loop_jacobian(-0.3, 0.0, 0.5, 0.5, -A))
    assert fixed.real.max() < 0


def test_itc_law_switches_to_the_rear_point_with_hysteresis():
    law = ItcLaw(A, ItcGains(1.0, 1.0), reverse_offset_m=0.3, reverse_hysteresis_mps=0.02)
    ref = ref_at(A, 0.0, 0.0, -0.01, 0.0)
    law.step(0.1, 0.0, 0.0, 0.0, ref)
    assert not law.reversing                      # inside the hysteresis band
    law.step(0.1, 0.0, 0.0, 0.0, ref_at(A, 0.0, 0.0, -0.05, 0.0))
    assert law.reversing and law.offset_m == -0.3
    law.step(0.1, 0.0, 0.0, 0.0, ref_at(A, 0.0, 0.0, 0.01, 0.0))
    assert law.reversing
    law.step(0.1, 0.0, 0.0, 0.0, ref_at(A, 0.0, 0.0, 0.05, 0.0))
    assert not law.reversing


def test_rear_point_error_compares_like_with_like():
    # platform exactly on the reference: the rear point error is zero too
    ref = ref_at(1.0 + A * math.cos(0.4), 2.0 + A * math.sin(0.4), 0.4, -0.3, 0.0)
    err = itc_error(1.0, 2.0, 0.4, ref, -0.3, A)
    assert (err.x_e, err.y_e, err.theta_e) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_bias_estimator_converges_to_a_constant_bias():
    """Kinematic loop with an unknown constant bias: the estimate converges, errors vanish."""
    true_v_b, true_w_b = 0.03, 0.15
    law = ItcLaw(A, ItcGains(1.0, 1.0), 0.0, 0.0,
                 BiasEstimatorConfig(enabled=True, gamma_v=1.0, gamma_omega=2.0))
    x, y, th = 0.0, 0.0, 0.0
    dt = 0.01
    for k in range(int(120 / dt)):
        t = k * dt
        ref = ref_at(A + 0.4 * t, 0.0, 0.0, 0.4, 0.0)
        v_t, w_t, err = law.step(dt, x, y, th, ref)
        v, w = v_t + true_v_b, w_t + true_w_b
        x += v * math.cos(th) * dt
        y += v * math.sin(th) * dt
        th = wrap_angle(th + w * dt)
    assert law.v_b_hat == pytest.approx(true_v_b, abs=2e-3)
    assert law.omega_b_hat == pytest.approx(true_w_b, abs=5e-3)
    assert abs(err.x_e) < 1e-3 and abs(err.y_e) < 1e-3


# -- a reference that turns on the spot (v_R = 0, omega_R != 0): C goes to the reference's C

def _spin_reference(theta_r: float, a_m: float = 0.25, omega: float = 0.63) -> Reference:
    """Return a reference whose C is at the origin, turning on the spot at ``theta_r``."""
    return Reference(0.0, a_m * math.cos(theta_r), a_m * math.sin(theta_r), theta_r, 0.0, omega)


@pytest.mark.parametrize('theta_e', [0.3, 0.8, -0.8])
def test_a_turn_on_the_spot_does_not_back_the_chair_up(theta_e):
    """
    Keep C with the reference's C while the reference turns on the spot.

    The search's finding: with the heading behind a reference that turned on the spot, eq. (13)
    backed C up (G follows the reference's G round its circle).
    """
    law = ItcLaw(0.25, ItcGains(1.0, 3.0), 0.0, 0.0, BiasEstimatorConfig(enabled=False))
    ref = _spin_reference(theta_e)
    paper_v, _ = itc_law(itc_error(0.0, 0.0, 0.0, ref, 0.25, 0.25), ref, 0.25, law.gains, 0.0, 0.0)
    v_t, w_t, _ = law.step(0.1, 0.0, 0.0, 0.0, ref)  # the chair's C on the reference's C
    assert paper_v < -0.05 if theta_e > 0 else paper_v > -0.05  # what eq. (13) asked for
    assert v_t == 0.0
    assert w_t * theta_e > 0.0  # it turns towards the reference's heading


def test_on_the_spot_the_linear_target_is_k_x_times_the_distance_to_the_reference_c():
    law = ItcLaw(0.25, ItcGains(1.5, 3.0), 0.02, 0.0, BiasEstimatorConfig(enabled=False))
    ref = _spin_reference(0.5)
    # the chair's C 4 cm behind the reference's C along its heading 0.2 rad
    theta = 0.2
    x_c, y_c = -0.04 * math.cos(theta), -0.04 * math.sin(theta)
    v_t, _, _ = law.step(0.1, x_c, y_c, theta, ref)
    assert v_t == pytest.approx(1.5 * 0.04 - 0.02, abs=1e-12)  # less the bias


def test_a_moving_or_standing_reference_keeps_the_papers_law():
    law = ItcLaw(0.25, ItcGains(1.0, 3.0), 0.0, 0.0, BiasEstimatorConfig(enabled=False))
    for ref in (Reference(0.0, 0.25, 0.05, 0.4, 0.3, 0.63),
                Reference(0.0, 0.25, 0.05, 0.4, 0.0, 0.0)):
        expected, _ = itc_law(itc_error(0.0, 0.0, 0.0, ref, 0.25, 0.25), ref, 0.25, law.gains,
                              0.0, 0.0)
        assert law.step(0.1, 0.0, 0.0, 0.0, ref)[0] == expected


@pytest.mark.parametrize('x_e_m, learns', [(0.05, True), (0.25, False)])
def test_the_bias_estimator_learns_only_within_its_band(x_e_m, learns):
    """
    A catch-up is not a bias: learned as one it wound the estimate to its bound (the search).

    seed2_337: resumed 0.18-0.27 m behind, v_b_hat reached -0.2 m/s and sped the chair 0.2 m/s
    past its reference.
    """
    est = BiasEstimatorConfig(enabled=True, gamma_v=0.5, gamma_omega=0.5, max_error_m=0.1)
    law = ItcLaw(0.25, ItcGains(1.0, 3.0), 0.01, 0.0, est)
    ref = Reference(0.0, 0.25 + x_e_m, 0.0, 0.0, 0.25, 0.0)  # G x_e_m ahead, heading 0
    for _ in range(20):
        law.step(0.1, 0.0, 0.0, 0.0, ref)
    if learns:
        assert law.v_b_hat == pytest.approx(0.01 - 0.5 * x_e_m * 0.1 * 20)
    else:
        assert law.v_b_hat == 0.01


def test_once_settled_the_bias_estimator_learns_whatever_the_error():
    """A bias set with the wrong sign is unlearnt through errors beyond the band (calibration)."""
    est = BiasEstimatorConfig(enabled=True, gamma_v=0.5, gamma_omega=0.5, max_error_m=0.1)
    law = ItcLaw(0.25, ItcGains(1.0, 3.0), 0.01, 0.0, est)
    law.step(0.1, 0.0, 0.0, 0.0, Reference(0.0, 0.25, 0.0, 0.0, 0.25, 0.0))  # on it: settled
    far = Reference(0.0, 0.25 + 0.25, 0.0, 0.0, 0.25, 0.0)  # then 0.25 m behind
    law.step(0.1, 0.0, 0.0, 0.0, far)
    assert law.v_b_hat == pytest.approx(0.01 - 0.5 * 0.25 * 0.1)
    law.reset()  # a restart 0.25 m behind: frozen until it comes within the band
    law.step(0.1, 0.0, 0.0, 0.0, far)
    assert law.v_b_hat == 0.01

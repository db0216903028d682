"""One geometry (core.geometry): the one angle wrap and the one arc step, also the odometry's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wheelchair_control.can import odometry
from wheelchair_control.core import geometry
from wheelchair_control.core.geometry import (ARC_SERIES_RAD, arc_step, integrate_arc,
                                              integrate_arcs, wrap_angle, wrap_angles)


def test_the_odometry_uses_the_core_wrap_and_arc_step():
    assert odometry.wrap_angle is geometry.wrap_angle
    assert odometry.arc_step is geometry.arc_step


@pytest.mark.parametrize('angle, wrapped', [
    (0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3.0 * math.pi, -math.pi),
    (2.0 * math.pi + 0.5, 0.5), (-2.0 * math.pi - 0.5, -0.5)])
def test_wrap_angle_is_minus_pi_to_pi_open_above(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi <= wrap_angle(angle) < math.pi


def test_wrap_angles_is_wrap_angle_bit_for_bit():
    angles = np.random.default_rng(0).uniform(-50.0, 50.0, 1000)
    angles[:4] = (math.pi, -math.pi, 3.0 * math.pi, 0.0)
    assert wrap_angles(angles).tolist() == [wrap_angle(a) for a in angles.tolist()]


def test_arc_step_is_integrate_arc_over_a_unit_time():
    rng = np.random.default_rng(1)
    for ds, dtheta in zip(rng.uniform(-0.1, 0.1, 200), rng.uniform(-0.3, 0.3, 200)):
        expected = integrate_arc(0.3, -0.2, 1.1, ds, dtheta, 1.0)
        assert arc_step(0.3, -0.2, 1.1, ds, dtheta) == expected


@pytest.mark.parametrize('dtheta', [0.0, 1e-12, 1e-9, 5e-7, -5e-7, 2e-6, 1e-3])
def test_the_arc_step_is_the_exact_arc_on_both_sides_of_its_series_threshold(dtheta):
    x0, y0, theta0, ds = 1.0, 2.0, 0.7, 0.05
    x, y, theta = arc_step(x0, y0, theta0, ds, dtheta)
    # the exact chord: length 2 sin(d/2)/d ds, along the mid heading
    chord = ds if dtheta == 0.0 else 2.0 * math.sin(0.5 * dtheta) / dtheta * ds
    mid = theta0 + 0.5 * dtheta
    tol = 1e-15 if abs(dtheta) < ARC_SERIES_RAD else 1e-15 / abs(dtheta) * ds
    assert x == pytest.approx(x0 + chord * math.cos(mid), abs=max(tol, 1e-15))
    assert y == pytest.approx(y0 + chord * math.sin(mid), abs=max(tol, 1e-15))
    assert theta == theta0 + dtheta
    # and the vectorised step takes the same branch with the same formulas
    xs, ys, ts = integrate_arcs(np.array([x0]), np.array([y0]), np.array([theta0]),
                                np.array([ds]), np.array([dtheta]), 1.0)
    assert (float(xs[0]), float(ys[0]), float(ts[0])) == pytest.approx((x, y, theta),
                                                                       abs=1e-15)

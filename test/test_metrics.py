"""Tracking metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wheelchair_control.core.metrics import tracking_metrics


def test_metrics_by_hand():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    ref = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]])
    g = ref + np.array([[0.2, 0.1, 0.1], [0.1, -0.2, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.0]])
    accel = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 2.0], [1.0, 0.0]])
    m = tracking_metrics(t, ref, g, accel)
    assert m.mse_x == pytest.approx((0.04 + 0.01) / 4)
    assert m.mse_y == pytest.approx((0.01 + 0.04 + 0.0001) / 4)
    assert m.mse_theta == pytest.approx(0.01 / 4)
    assert m.max_lateral_error == pytest.approx(0.2)
    assert m.rms_accel == pytest.approx((1.0, math.sqrt(4.0 / 4)))
    # jerk: diffs (0, -2, 2) / 0.1 and (0, 2, -2) / 0.1
    assert m.rms_jerk == pytest.approx((math.sqrt(800 / 3), math.sqrt(800 / 3)))
    assert m.time_to_converge_s == pytest.approx(0.2)
    assert m.final_pose_error == pytest.approx((0.0, 0.0, 0.0))
    assert m.samples == 4


def test_never_converging_run_and_heading_wrap():
    t = np.array([0.0, 1.0])
    ref = np.array([[0.0, 0.0, math.pi - 0.01], [0.0, 0.0, math.pi - 0.01]])
    g = np.array([[0.0, 0.0, -math.pi + 0.01], [1.0, 0.0, -math.pi + 0.01]])
    m = tracking_metrics(t, ref, g, np.zeros((2, 2)))
    assert m.mse_theta == pytest.approx(0.02 ** 2)      # across the +-pi seam
    assert math.isnan(m.time_to_converge_s)

"""Message conversions: a quaternion that is not a rotation gives no heading."""

from __future__ import annotations

import math

from geometry_msgs.msg import Quaternion
import pytest

from wheelchair_control.nodes.conversions import quaternion_to_yaw, yaw_to_quaternion


@pytest.mark.parametrize('yaw', [0.0, 0.3, -2.0, math.pi - 1e-9])
def test_yaw_round_trip(yaw):
    assert quaternion_to_yaw(yaw_to_quaternion(yaw)) == pytest.approx(yaw, abs=1e-12)


@pytest.mark.parametrize('q', [
    Quaternion(x=0.0, y=0.0, z=0.0, w=0.0),  # never set: was heading 0
    Quaternion(x=0.0, y=0.0, z=0.0, w=math.nan),
    Quaternion(x=0.0, y=0.0, z=math.inf, w=1.0),
    Quaternion(x=0.0, y=0.0, z=0.0, w=2.0),
    Quaternion(x=0.0, y=0.0, z=0.5, w=0.5),  # norm 0.71
])
def test_a_quaternion_that_is_not_a_rotation_gives_nan(q):
    """Defect 8: an all-zero quaternion was accepted as heading 0."""
    assert math.isnan(quaternion_to_yaw(q))


def test_a_nearly_unit_quaternion_is_accepted():
    q = yaw_to_quaternion(1.0)
    q.w *= 1.001
    assert quaternion_to_yaw(q) == pytest.approx(1.0, abs=2e-3)

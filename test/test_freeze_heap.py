"""The executables freeze their start-up heap: a full collection no longer walks it (issue 16)."""

from __future__ import annotations

import gc

import pytest
import rclpy
from rclpy.node import Node

from wheelchair_control.nodes.common import freeze_heap, spin_nodes

pytestmark = pytest.mark.ros


@pytest.fixture(autouse=True)
def unfrozen():
    """Each test starts and ends with nothing frozen (the session collects as usual)."""
    gc.unfreeze()
    yield
    gc.unfreeze()


def test_freeze_heap_takes_the_live_objects_out_of_the_collectors_walk():
    keep = [[i] for i in range(20000)]  # long-lived objects, as rclpy and canopen leave
    walked_before = len(gc.get_objects())
    frozen = freeze_heap()
    walked_after = len(gc.get_objects())
    assert frozen == gc.get_freeze_count() >= len(keep)
    assert walked_before >= len(keep)
    assert walked_after < walked_before - len(keep)
    assert keep[-1] == [19999]  # frozen objects stay alive and usable


def test_spin_nodes_freezes_once_the_nodes_are_built():
    seen: list[int] = []

    def build() -> list[Node]:
        node = Node('freeze_probe')
        seen.append(gc.get_freeze_count())  # while building: nothing frozen yet

        def once() -> None:
            seen.append(gc.get_freeze_count())
            rclpy.shutdown()  # spin_nodes returns 0 on an external shutdown
        node.create_timer(0.01, once)
        return [node]

    assert spin_nodes(['test_freeze_heap'], build) == 0
    assert seen[0] == 0
    assert seen[1] > 1000  # rclpy's and this test session's objects, frozen before spinning

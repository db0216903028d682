"""The fault campaign's stream filters and seeded injectors (issue 15's new classes), no DDS."""

from __future__ import annotations

import math
import os

from nav_msgs.msg import Odometry
import pytest

from wheelchair_control.faults import catalogue, filters, injectors


def _odom(x: float = 0.0, v: float = 0.0) -> Odometry:
    msg = Odometry()
    msg.pose.pose.position.x = x
    msg.twist.twist.linear.x = v
    return msg


def test_drop_for_loses_the_gap_then_passes():
    f = filters.DropFor(0.5)
    assert f.process(_odom(), 10.0) == []
    assert f.process(_odom(), 10.49) == []
    assert len(f.process(_odom(), 10.5)) == 1
    assert len(f.process(_odom(), 11.0)) == 1


def test_shift_moves_every_pose_and_keeps_the_rest():
    f = filters.Shift(2.0, -1.0)
    out = f.process(_odom(x=0.5, v=0.3), 0.0)[0]
    assert out.pose.pose.position.x == pytest.approx(2.5)
    assert out.pose.pose.position.y == pytest.approx(-1.0)
    assert out.twist.twist.linear.x == pytest.approx(0.3)


def test_corrupt_once_glitches_one_sample():
    f = filters.CorruptOnce(filters.set_twist_v, 9.0)
    first = f.process(_odom(v=0.4), 0.0)[0]
    second = f.process(_odom(v=0.4), 0.01)[0]
    assert first.twist.twist.linear.x == 9.0 and second.twist.twist.linear.x == 0.4


def test_new_classes_are_seeded_and_within_their_ranges():
    for seed in range(50):
        gap = injectors.command_gap_injector(seed)
        assert isinstance(gap, injectors.StreamFault) and gap.stream == 'accel_cmd'
        drop = gap.make()
        assert 0.2 <= drop.duration_s <= 1.0
        assert drop.duration_s == injectors.command_gap_injector(seed).make().duration_s
        jump = injectors.pose_jump_injector(seed).make()
        assert math.hypot(jump.dx_m, jump.dy_m) >= 2.0
        both = injectors.odom_glitch_then_pose_lost_injector(seed)
        assert [p.stream for p in both.parts] == ['odom', 'pose']
        assert both.parts[0].make().value in (1.5, 3.0, 9.0)
        assert 1.0 <= injectors.cpu_starvation_injector(seed).duration_s <= 3.0
    for name in ('command_gap', 'pose_jump', 'odom_glitch_before_stop', 'cpu_starvation'):
        assert name in catalogue.CLASSES


class _Recorder(injectors.Injector):

    def __init__(self, log: list[str], name: str) -> None:
        self.log, self.name = log, name

    def start(self, chain) -> None:
        self.log.append(f'start {self.name}')

    def stop(self, chain) -> None:
        self.log.append(f'stop {self.name}')

    def repair(self, chain) -> None:
        self.log.append(f'repair {self.name}')


def test_together_starts_in_order_and_stops_in_reverse():
    log: list[str] = []
    both = injectors.Together(_Recorder(log, 'a'), _Recorder(log, 'b'))
    both.start(None)
    both.stop(None)
    both.repair(None)
    assert log == ['start a', 'start b', 'stop b', 'stop a', 'repair b', 'repair a']


def test_cpu_starvation_runs_a_busy_process_per_core_and_ends_them():
    load = injectors.CpuStarvation(5.0)
    load.start(None)
    try:
        assert len(load._procs) == (os.cpu_count() or 1)
        assert all(p.poll() is None for p in load._procs)
    finally:
        procs = list(load._procs)
        load.stop(None)
    assert all(p.returncode is not None for p in procs) and load._procs == []

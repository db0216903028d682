"""Tests of core.control_loop: the controller node's step semantics, without ROS."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core.config import make_platform, make_trajectory
from wheelchair_control.core.control_loop import ControlLoop, Level, Mode, reference_at
from wheelchair_control.core.param_specs import CONTROLLER
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.core.simulate import COLUMN, step_count

T0 = 1000.0  # an arbitrary clock origin [s]: the loop only sees stamps


@pytest.fixture(scope='module')
def params():
    return resolve_scenario(get_scenario('paper-table1'))


def _feed_loop(params, controller_type, seed, order, sync_wait_s):
    """Run the scenario through ControlLoop the way the nodes do; return the accel rows."""
    values = dict(params['controller'], controller_type=controller_type,
                  sync_wait_s=sync_wait_s)
    loop = ControlLoop(values)
    trajectory = make_trajectory(params['trajectory_publisher'])
    platform = make_platform(params['sim_platform'], seed)
    dt = params['controller']['control_period_s']
    rows = []
    for k in range(step_count(trajectory.duration_s, dt)):
        stamp = T0 + k * dt
        ref = trajectory.sample(k * dt)
        meas = platform.measurement()
        feeds = {'ref': lambda: loop.on_reference(stamp, ref.x, ref.y, ref.theta, ref.v,
                                                  ref.omega),
                 'odom': lambda: loop.on_odom(stamp, meas.v, meas.omega),
                 'pose': lambda: loop.on_pose(stamp, meas.x, meas.y, meas.theta)}
        outputs = [feeds[name]() for name in order]
        produced = [o for o in outputs if o is not None]
        assert len(produced) == 1, f'step {k}: {len(produced)} outputs'
        out = produced[0]
        rows.append((out.command.v_dot, out.command.omega_dot))
        platform.step(dt, out.command)
    return np.array(rows), loop


@pytest.mark.parametrize('controller_type', ['itc', 'ktc'])
@pytest.mark.parametrize('order', [('ref', 'odom', 'pose'), ('pose', 'odom', 'ref'),
                                   ('odom', 'pose', 'ref')])
def test_lockstep_feed_reproduces_core_run(params, controller_type, order):
    core = run_once(params, controller_type, seed=3)
    accel, loop = _feed_loop(params, controller_type, 3, order, sync_wait_s=1.0)
    expected = core.series[:, [COLUMN['v_dot'], COLUMN['omega_dot']]]
    assert accel.shape == expected.shape
    assert_allclose(accel, expected, rtol=1e-9, atol=1e-9)
    assert loop.mode is Mode.TRACKING
    assert loop.status(T0 + 25.6).level is Level.OK


def test_real_time_feed_with_inputs_first_matches_core(params):
    core = run_once(params, 'itc', seed=1)
    accel, _ = _feed_loop(params, 'itc', 1, ('ref', 'odom', 'pose'), sync_wait_s=0.0)
    expected = core.series[:, [COLUMN['v_dot'], COLUMN['omega_dot']]]
    assert_allclose(accel, expected, rtol=1e-9, atol=1e-9)


def _values(**overrides):
    return CONTROLLER.resolve(overrides)


def _prime(loop, stamp, v=0.0):
    """Give the loop a reference, odometry and a pose at ``stamp``; return the output."""
    loop.on_reference(stamp, 0.25 + v * 0.0, 0.0, 0.0, 0.4, 0.0)
    loop.on_odom(stamp, v, 0.0)
    return loop.on_pose(stamp, 0.0, 0.0, 0.0)


def test_first_step_uses_control_period_then_stamps():
    loop = ControlLoop(_values(control_period_s=0.05))
    first = _prime(loop, 10.0)
    assert first is not None and first.dt_s == 0.05
    second = _prime(loop, 10.08)
    assert second is not None
    assert second.dt_s == pytest.approx(0.08)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_nonfinite_inputs_are_dropped_and_counted(bad):
    loop = ControlLoop(_values())
    _prime(loop, 1.0)
    assert loop.on_pose(1.1, bad, 0.0, 0.0) is None
    assert loop.on_odom(1.1, bad, 0.0) is None
    assert loop.on_reference(1.1, 0.0, 0.0, bad, 0.4, 0.0) is None
    counts = loop.counters()
    assert counts['pose.nonfinite'] == 1
    assert counts['odom.nonfinite'] == 1
    assert counts['reference.nonfinite'] == 1
    # the loop goes on with the next good message
    assert _prime(loop, 1.2) is not None
    assert loop.status(1.2).level is Level.WARN


def test_out_of_order_duplicate_and_absurd_inputs_are_dropped():
    loop = ControlLoop(_values())
    _prime(loop, 2.0)
    assert loop.on_pose(1.9, 0.0, 0.0, 0.0) is None
    assert loop.on_pose(2.0, 0.0, 0.0, 0.0) is None
    assert loop.on_odom(2.1, 50.0, 0.0) is None
    counts = loop.counters()
    assert counts['pose.out_of_order'] == 1
    assert counts['pose.duplicate'] == 1
    assert counts['odom.absurd'] == 1


def test_reference_is_moved_to_the_pose_stamp_along_its_arc():
    ref = reference_at(2.0, 1.0, 0.25, 0.0, 0.0, 0.4, 0.0, 0.25)
    assert (ref.x, ref.y, ref.x_c) == pytest.approx((0.65, 0.0, 0.4))
    exact = reference_at(1.0, 1.0, 0.25, 0.0, 0.0, 0.4, 0.0, 0.25)
    assert exact.x == 0.25


def test_stale_pose_brakes_to_standstill_with_error_then_idles():
    loop = ControlLoop(_values())
    stamp = 5.0
    for _ in range(20):
        out = _prime(loop, stamp, v=0.3)
        stamp += 0.1
    assert out is not None and out.mode is Mode.TRACKING
    # the pose stops; the odometry keeps coming and shows the chair slowing down
    now = stamp + 0.6
    out = loop.check_timeouts(now)
    assert loop.mode is Mode.BRAKING
    assert out is not None and out.command.v_dot < 0.0 and out.diagnostics is None
    assert loop.status(now).level is Level.ERROR
    assert 'pose' in loop.status(now).message
    # without odometry the loop integrates its own braking to standstill, then goes quiet
    outputs = [loop.check_timeouts(now + 0.1 * i) for i in range(1, 50)]
    assert outputs[-1] is None and loop.mode is Mode.IDLE
    assert loop.status(now + 5.0).level is Level.ERROR


def test_resume_only_when_pose_agrees_with_reference():
    loop = ControlLoop(_values(resume_position_tolerance_m=0.3))
    loop.on_reference(1.0, 5.25, 0.0, 0.0, 0.4, 0.0)
    loop.on_odom(1.0, 0.0, 0.0)
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0) is None
    assert loop.mode is Mode.IDLE
    assert 'waiting' in loop.status(1.0).message
    loop.on_reference(1.1, 0.45, 0.0, 0.0, 0.4, 0.0)
    loop.on_odom(1.1, 0.0, 0.0)
    out = loop.on_pose(1.1, 0.0, 0.0, 0.0)
    assert out is not None and loop.mode is Mode.TRACKING


def test_disable_brakes_then_silence_and_enable_resumes():
    loop = ControlLoop(_values())
    _prime(loop, 1.0)
    loop.set_enabled(False)
    out = _prime(loop, 1.1, v=0.3)
    assert out is not None and out.mode is Mode.BRAKING and out.command.v_dot < 0.0
    assert _prime(loop, 1.2, v=0.0) is None
    assert loop.mode is Mode.IDLE
    assert _prime(loop, 1.3) is None
    loop.set_enabled(True)
    assert _prime(loop, 1.4) is not None


def test_gain_change_keeps_state_and_type_change_restarts():
    loop = ControlLoop(_values())
    for k in range(10):
        _prime(loop, 1.0 + 0.1 * k, v=0.1 * k)
    theta = (loop.controller.mrac_v.theta1, loop.controller.mrac_v.theta2)
    loop.update_values(_values(**{'itc.k_x': 2.0}))
    assert loop.controller.config.itc_gains.k_x == 2.0
    assert (loop.controller.mrac_v.theta1, loop.controller.mrac_v.theta2) == theta
    out = _prime(loop, 2.0, v=0.9)
    assert out is not None and out.dt_s == pytest.approx(0.1)
    loop.update_values(_values(controller_type='ktc'))
    out = _prime(loop, 2.1, v=0.9)
    assert out is not None and out.dt_s == loop.values['control_period_s']
    assert loop.controller.mrac_v.theta2 == 1.0  # KTC's theta(0)


def test_pending_pose_gives_up_waiting_after_sync_wait():
    loop = ControlLoop(_values(sync_wait_s=0.05))
    loop.on_reference(1.0, 0.25, 0.0, 0.0, 0.4, 0.0)
    loop.on_odom(1.0, 0.0, 0.0)
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0) is not None
    loop.on_odom(1.1, 0.0, 0.0)
    assert loop.on_pose(1.1, 0.0, 0.0, 0.0) is None  # waits for the reference at 1.1
    assert loop.check_timeouts(1.12) is None
    out = loop.check_timeouts(1.16)
    assert out is not None and out.reference_stamp_s == 1.0


def test_control_loop_imports_no_ros():
    code = ('import sys\n'
            'class Block:\n'
            '    def find_spec(self, name, path=None, target=None):\n'
            '        if name.split(".")[0] in ("rclpy", "nav_msgs", "geometry_msgs",\n'
            '                                  "std_msgs", "builtin_interfaces"):\n'
            '            raise ImportError("blocked: " + name)\n'
            'sys.meta_path.insert(0, Block())\n'
            'import wheelchair_control.core.control_loop\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_fault_brakes_and_reports_error_until_tracking_resumes():
    loop = ControlLoop(_values())
    _prime(loop, 1.0, v=0.3)
    loop.fault('ValueError: boom')
    assert loop.mode is Mode.BRAKING
    assert loop.status(1.0).level is Level.ERROR
    assert 'boom' in loop.status(1.0).message
    out = _prime(loop, 1.1, v=0.3)
    assert out is not None and out.mode is Mode.TRACKING  # fresh, agreeing inputs
    assert loop.status(1.1).level is Level.OK

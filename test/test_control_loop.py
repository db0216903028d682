"""Tests of core.control_loop: the controller node's step semantics, without ROS."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
import pytest

from wheelchair_control.core.config import make_controller, make_platform, make_trajectory
from wheelchair_control.core.control_loop import (ControlLoop, ForwardClock, Level, Mode,
                                                  reference_acceleration, reference_at)
from wheelchair_control.core.controller import Measurement
from wheelchair_control.core.param_specs import CONTROLLER
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.core.simulate import COLUMN, step_count

T0 = 1000.0  # an arbitrary clock origin [s]: the loop only sees stamps
MONO0 = 37.0  # the monotonic clock's origin differs from the node clock's [s]


def at(t_s, mono_s=None):
    """Return the arrival times of a message at node time ``t_s`` (monotonic: + MONO0)."""
    return {'now_s': t_s, 'now_mono_s': t_s + MONO0 if mono_s is None else mono_s}


def clock(t_s, mono_s=None):
    """Return ``(now_s, now_mono_s)`` for check_timeouts / status at node time ``t_s``."""
    times = at(t_s, mono_s)
    return times['now_s'], times['now_mono_s']


@pytest.fixture(scope='module')
def params():
    return resolve_scenario(get_scenario('paper-table1'))


def _feed_loop(params, controller_type, seed, order, sync_wait_s):
    """Run the scenario through ControlLoop the way the nodes do; return the accel rows."""
    values = dict(params['controller'], controller_type=controller_type,
                  sync_wait_s=sync_wait_s)
    loop = ControlLoop(values)
    assert loop.on_bridge_state('enabled', **at(T0)) is None
    trajectory = make_trajectory(params['trajectory_publisher'])
    platform = make_platform(params['sim_platform'], seed)
    dt = params['controller']['control_period_s']
    rows = []
    for k in range(step_count(trajectory.duration_s, dt)):
        stamp = T0 + k * dt
        ref = trajectory.sample(k * dt)
        meas = platform.measurement()
        feeds = {'ref': lambda: loop.on_reference(stamp, ref.x, ref.y, ref.theta, ref.v,
                                                  ref.omega, **at(stamp)),
                 'odom': lambda: loop.on_odom(stamp, meas.v, meas.omega, **at(stamp)),
                 'pose': lambda: loop.on_pose(stamp, meas.x, meas.y, meas.theta,
                                              **at(stamp))}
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
    assert loop.status(*clock(T0 + 25.6)).level is Level.OK


def test_real_time_feed_with_inputs_first_matches_core(params):
    core = run_once(params, 'itc', seed=1)
    accel, _ = _feed_loop(params, 'itc', 1, ('ref', 'odom', 'pose'), sync_wait_s=0.0)
    expected = core.series[:, [COLUMN['v_dot'], COLUMN['omega_dot']]]
    assert_allclose(accel, expected, rtol=1e-9, atol=1e-9)


def _values(**overrides):
    return CONTROLLER.resolve(overrides)


def _loop(**overrides):
    """Return a loop without a bridge state input (as replay), with these parameters."""
    return ControlLoop(_values(**overrides), bridge_state_input=False)


def _prime(loop, stamp, v=0.0, now_s=None, mono_s=None):
    """Give the loop a reference, odometry and a pose at ``stamp``; return the output."""
    times = at(stamp if now_s is None else now_s, mono_s)
    loop.on_reference(stamp, 0.25, 0.0, 0.0, 0.4, 0.0, **times)
    loop.on_odom(stamp, v, 0.0, **times)
    return loop.on_pose(stamp, 0.0, 0.0, 0.0, **times)


def test_first_step_uses_control_period_then_stamps():
    loop = _loop(control_period_s=0.05)
    first = _prime(loop, 10.0)
    assert first is not None and first.dt_s == 0.05
    second = _prime(loop, 10.08)
    assert second is not None
    assert second.dt_s == pytest.approx(0.08)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_nonfinite_inputs_are_dropped_and_counted(bad):
    loop = _loop()
    _prime(loop, 1.0)
    assert loop.on_pose(1.1, bad, 0.0, 0.0, **at(1.1)) is None
    assert loop.on_odom(1.1, bad, 0.0, **at(1.1)) is None
    assert loop.on_reference(1.1, 0.0, 0.0, bad, 0.4, 0.0, **at(1.1)) is None
    counts = loop.counters()
    assert counts['pose.nonfinite'] == 1
    assert counts['odom.nonfinite'] == 1
    assert counts['reference.nonfinite'] == 1
    # the loop goes on with the next good message
    assert _prime(loop, 1.2) is not None
    assert loop.status(*clock(1.2)).level is Level.WARN


def test_out_of_order_duplicate_and_absurd_inputs_are_dropped():
    loop = _loop()
    _prime(loop, 2.0)
    assert loop.on_pose(1.9, 0.0, 0.0, 0.0, **at(2.0)) is None
    assert loop.on_pose(2.0, 0.0, 0.0, 0.0, **at(2.0)) is None
    assert loop.on_odom(2.1, 50.0, 0.0, **at(2.1)) is None
    counts = loop.counters()
    assert counts['pose.out_of_order'] == 1
    assert counts['pose.duplicate'] == 1
    assert counts['odom.absurd'] == 1


def test_counters_name_every_reason_of_the_gate_and_superseded():
    counts = _loop().counters()
    for name in ('pose', 'odom', 'reference'):
        for reason in ('nonfinite', 'absurd', 'unstamped', 'future', 'duplicate',
                       'out_of_order', 'stale_on_arrival', 'superseded'):
            assert counts[f'{name}.{reason}'] == 0


@pytest.mark.parametrize('stamp, now, reason', [
    (0.0, 5.0, 'unstamped'),
    (5.0 + 0.25, 5.0, 'future'),
    (5.0 - 0.6, 5.0, 'stale_on_arrival'),
])
def test_unstamped_future_and_late_inputs_are_dropped_by_the_gate(stamp, now, reason):
    loop = _loop()
    assert loop.on_pose(stamp, 0.0, 0.0, 0.0, **at(now)) is None
    assert loop.on_odom(stamp, 0.0, 0.0, **at(now)) is None
    assert loop.on_reference(stamp, 0.0, 0.0, 0.0, 0.4, 0.0, **at(now)) is None
    counts = loop.counters()
    for name in ('pose', 'odom', 'reference'):
        assert counts[f'{name}.{reason}'] == 1


def test_reference_is_moved_to_the_pose_stamp_along_its_arc():
    ref = reference_at(2.0, 1.0, 0.25, 0.0, 0.0, 0.4, 0.0, 0.25)
    assert (ref.x, ref.y, ref.x_c) == pytest.approx((0.65, 0.0, 0.4))
    exact = reference_at(1.0, 1.0, 0.25, 0.0, 0.0, 0.4, 0.0, 0.25)
    assert exact.x == 0.25


def _track_for(loop, start_s, steps, v=0.3, period_s=0.1):
    """Track ``steps`` periods from ``start_s`` (arrival at the stamp); return the next stamp."""
    stamp = start_s
    for _ in range(steps):
        out = _prime(loop, stamp, v=v)
        assert out is not None and out.mode is Mode.TRACKING
        stamp += period_s
    return stamp


def test_stale_pose_brakes_to_standstill_with_error_then_idles():
    loop = _loop()
    stamp = _track_for(loop, 5.0, 20)
    # the pose stops; the odometry keeps coming and shows the chair slowing down
    now = stamp + 0.6
    out = loop.check_timeouts(*clock(now))
    assert loop.mode is Mode.BRAKING
    assert out is not None and out.command.v_dot < 0.0 and out.diagnostics is None
    assert loop.status(*clock(now)).level is Level.ERROR
    assert 'pose' in loop.status(*clock(now)).message
    # without odometry the loop integrates its own braking to standstill, then goes quiet
    outputs = [loop.check_timeouts(*clock(now + 0.1 * i)) for i in range(1, 50)]
    assert outputs[-1] is None and loop.mode is Mode.IDLE
    assert loop.status(*clock(now + 5.0)).level is Level.ERROR


def test_clock_stepped_back_still_brakes_on_the_monotonic_age():
    """Defect 2: with the node clock stepped back 5 s, a negative pose age was never stale."""
    loop = _loop()
    _track_for(loop, 5.0, 20)  # the last pose is stamped 6.9, arrived at 6.9
    mono_last = 6.9 + MONO0
    outputs = []
    for k in range(1, 60):
        # the node clock stepped back 5 s right after the last pose; monotonic time goes on
        outputs.append(loop.check_timeouts(6.9 - 5.0 + 0.1 * k, mono_last + 0.1 * k))
        if k == 4:  # 0.4 s after the last pose: not yet stale
            assert loop.mode is Mode.TRACKING and outputs[-1] is None
    braking = [o for o in outputs if o is not None]
    assert braking and all(o.mode is Mode.BRAKING and o.command.v_dot < 0.0 for o in braking)
    assert outputs[5] is not None  # 0.6 s after the last pose: the first braking command
    assert loop.mode is Mode.IDLE
    assert loop.stale_inputs(6.9 - 5.0 + 6.0, mono_last + 6.0) == ['pose', 'odom', 'reference']
    assert loop.status(6.9 - 5.0 + 6.0, mono_last + 6.0).level is Level.ERROR


def test_after_a_clock_step_back_only_an_explicit_request_accepts_the_new_stamps():
    loop = _loop()
    _track_for(loop, 5.0, 20)
    mono = 6.9 + MONO0
    # the clock steps back 5 s: every new stamp is older than the last accepted one
    for k in range(1, 20):
        assert _prime(loop, 1.9 + 0.1 * k, mono_s=mono + 0.1 * k) is None or \
            loop.mode is not Mode.TRACKING
        loop.check_timeouts(1.9 + 0.1 * k, mono + 0.1 * k)
    assert loop.counters()['pose.out_of_order'] == 19
    assert loop.mode is not Mode.TRACKING
    assert loop.status(3.8, mono + 1.9).level is Level.ERROR
    loop.set_enabled(True)  # the request: forget the stamps of the old time base
    out = _prime(loop, 4.0, mono_s=mono + 2.1)
    assert out is not None and out.mode is Mode.TRACKING
    assert out.dt_s == loop.values['control_period_s']  # started afresh


def test_one_future_pose_does_not_silence_the_real_ones():
    """Defect 3: after one pose stamped +1000 s every real pose was dropped as out of order."""
    loop = _loop()
    stamp = _track_for(loop, 5.0, 20)
    assert loop.on_pose(stamp + 1000.0, 0.0, 0.0, 0.0, **at(stamp)) is None
    assert loop.counters()['pose.future'] == 1
    stamp = _track_for(loop, stamp + 0.1, 20)  # every real pose steps
    assert loop.counters()['pose.out_of_order'] == 0
    assert loop.status(*clock(stamp)).level is Level.WARN  # tracking; one drop reported


def test_future_poses_only_brake_with_error():
    """Defect 3: a pose source whose clock runs ahead: the timer brakes, the status is ERROR."""
    loop = _loop()
    stamp = _track_for(loop, 5.0, 20)
    outputs = []
    for k in range(30):
        now = stamp + 0.1 * k
        loop.on_odom(now, 0.3, 0.0, **at(now))
        loop.on_reference(now, 0.25, 0.0, 0.0, 0.4, 0.0, **at(now))
        assert loop.on_pose(now + 1000.0, 0.0, 0.0, 0.0, **at(now)) is None
        outputs.append(loop.check_timeouts(*clock(now)))
    assert loop.counters()['pose.future'] == 30
    assert any(o is not None and o.mode is Mode.BRAKING for o in outputs)
    assert loop.status(*clock(stamp + 3.0)).level is Level.ERROR


def test_a_stream_of_dropped_poses_before_any_step_is_an_error():
    """Fault-class drops while the loop cannot track are ERROR, not 'waiting' (WARN)."""
    loop = _loop()
    for k in range(5):
        t = 1.0 + 0.1 * k
        loop.on_reference(t, 0.25, 0.0, 0.0, 0.4, 0.0, **at(t))
        loop.on_odom(t, 0.0, 0.0, **at(t))
        assert loop.on_pose(t, 0.0, 0.0, math.nan, **at(t)) is None  # a zero quaternion
    status = loop.status(*clock(1.4))
    assert status.level is Level.ERROR and 'pose nonfinite' in status.message
    assert _prime(loop, 1.5) is not None  # one good pose: tracking, the drop is history
    assert loop.status(*clock(1.5)).level is Level.WARN


def test_resume_only_when_pose_agrees_with_reference():
    loop = _loop(resume_position_tolerance_m=0.3)
    loop.on_reference(1.0, 5.25, 0.0, 0.0, 0.4, 0.0, **at(1.0))
    loop.on_odom(1.0, 0.0, 0.0, **at(1.0))
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0, **at(1.0)) is None
    assert loop.mode is Mode.IDLE
    assert 'waiting' in loop.status(*clock(1.0)).message
    loop.on_reference(1.1, 0.45, 0.0, 0.0, 0.4, 0.0, **at(1.1))
    loop.on_odom(1.1, 0.0, 0.0, **at(1.1))
    out = loop.on_pose(1.1, 0.0, 0.0, 0.0, **at(1.1))
    assert out is not None and loop.mode is Mode.TRACKING


def test_disable_brakes_then_silence_and_enable_resumes():
    loop = _loop()
    _prime(loop, 1.0)
    loop.set_enabled(False)
    out = _prime(loop, 1.1, v=0.3)
    assert out is not None and out.mode is Mode.BRAKING and out.command.v_dot < 0.0
    assert _prime(loop, 1.2, v=0.0) is None
    assert loop.mode is Mode.IDLE
    assert _prime(loop, 1.3) is None
    loop.set_enabled(True)
    assert _prime(loop, 1.4) is not None


def test_disable_between_periods_brakes_at_once():
    """Issue 18's search: the first braking command waited for the next period (0.1 s)."""
    loop = _loop(control_period_s=0.1)
    _prime(loop, 1.0, v=0.3)
    out = loop.disable(*clock(1.025))
    assert out is not None and out.mode is Mode.BRAKING and out.command.v_dot < 0.0
    assert loop.mode is Mode.BRAKING and not loop.enabled


def test_disable_while_idle_sends_nothing():
    loop = _loop()
    assert loop.disable(*clock(1.0)) is None
    assert loop.mode is Mode.IDLE and not loop.enabled


def test_gain_change_keeps_state_and_type_change_restarts():
    loop = _loop()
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


def test_gate_bounds_follow_runtime_parameter_changes():
    loop = _loop()
    loop.on_odom(4.2, 0.0, 0.0, **at(5.0))  # 0.8 s old on arrival
    loop.on_pose(5.4, 0.0, 0.0, 0.0, **at(5.0))  # 0.4 s ahead
    assert loop.counters()['odom.stale_on_arrival'] == 1
    assert loop.counters()['pose.future'] == 1
    loop.update_values(_values(input_max_future_s=0.5, input_timeout_s=1.0))
    loop.on_odom(4.3, 0.0, 0.0, **at(5.0))
    loop.on_pose(5.4, 0.0, 0.0, 0.0, **at(5.0))
    assert loop.counters()['odom.stale_on_arrival'] == 1
    assert loop.counters()['pose.future'] == 1


def test_a_repeated_first_pose_steps_once_a_late_reference_arrives():
    # a lockstep platform repeats its first state until the first command, /clock paused
    # (the forward clock too: every message arrives at node time 1.0, monotonic 0.0); the
    # first pose found no reference (the trajectory publisher's first one lost in discovery)
    paused = at(1.0, 0.0)
    loop = _loop(sync_wait_s=0.0)
    loop.on_odom(1.0, 0.0, 0.0, **paused)
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0, **paused) is None
    assert loop.mode is Mode.IDLE and 'reference missing' in loop.reason
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0, **paused) is None   # repeated, still none
    assert loop.on_reference(1.0, 0.25, 0.0, 0.0, 0.4, 0.0, **paused) is None
    out = loop.on_pose(1.0, 0.0, 0.0, 0.0, **paused)   # the next repetition steps
    assert out is not None and out.stamp_s == 1.0 and loop.mode is Mode.TRACKING
    assert loop.steps == 1
    assert loop.counters()['pose.duplicate'] == 2   # still counted
    # while tracking a duplicate is only dropped
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0, **paused) is None
    assert loop.steps == 1
    # a repetition with other values is not the same pose: dropped
    other = _loop(sync_wait_s=0.0)
    other.on_odom(1.0, 0.0, 0.0, **paused)
    other.on_pose(1.0, 0.0, 0.0, 0.0, **paused)
    other.on_reference(1.0, 0.25, 0.0, 0.0, 0.4, 0.0, **paused)
    assert other.on_pose(1.0, 0.1, 0.0, 0.0, **paused) is None
    assert other.check_timeouts(1.0, 0.0) is None and other.steps == 0


def test_pending_pose_gives_up_waiting_after_sync_wait():
    loop = _loop(sync_wait_s=0.05)
    loop.on_reference(1.0, 0.25, 0.0, 0.0, 0.4, 0.0, **at(1.0))
    loop.on_odom(1.0, 0.0, 0.0, **at(1.0))
    assert loop.on_pose(1.0, 0.0, 0.0, 0.0, **at(1.0)) is not None
    loop.on_odom(1.1, 0.0, 0.0, **at(1.1))
    assert loop.on_pose(1.1, 0.0, 0.0, 0.0, **at(1.1)) is None  # waits for the reference
    assert loop.check_timeouts(*clock(1.12)) is None
    out = loop.check_timeouts(*clock(1.16))
    assert out is not None and out.reference_stamp_s == 1.0


def test_a_paused_clock_ages_nothing_under_the_forward_clock():
    """use_sim_time: the monotonic clock is the forward steps of /clock (a lockstep pause)."""
    forward = ForwardClock()
    assert forward.read(0.0) == 0.0  # no /clock yet
    assert forward.read(1.0) == 0.0
    assert forward.read(1.1) == pytest.approx(0.1)
    assert forward.read(1.1) == pytest.approx(0.1)  # paused (wall time passes)
    assert forward.read(0.5) == pytest.approx(0.1)  # stepped back: no step back here
    assert forward.read(0.7) == pytest.approx(0.3)  # but the forward steps add up
    loop = _loop(sync_wait_s=1.0)
    forward = ForwardClock()
    t = 1.0
    m = forward.read(t)
    _prime(loop, t, now_s=t, mono_s=m)
    # the simulation waits for a slow machine: /clock stays at t for ever, nothing is stale
    assert loop.check_timeouts(t, forward.read(t)) is None
    assert loop.mode is Mode.TRACKING and loop.stale_inputs(t, forward.read(t)) == []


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


# -- defect 4: a fault commands a stop and latches ---------------------------------------------

def test_fault_brakes_at_once_and_latches_until_an_explicit_request():
    """Defect 4: a one-off exception: the next pose resumed tracking and cleared the ERROR."""
    loop = _loop()
    stamp = _track_for(loop, 1.0, 10, v=0.3)
    out = loop.fault('ValueError: boom', *clock(stamp))
    assert out is not None and out.mode is Mode.BRAKING and out.command.v_dot < 0.0
    assert loop.mode is Mode.BRAKING
    status = loop.status(*clock(stamp))
    assert status.level is Level.ERROR and 'boom' in status.message
    # fresh, agreeing inputs: still only braking, then idle; the ERROR stays
    velocities = [0.2, 0.1, 0.0, 0.0, 0.0]
    outs = [_prime(loop, stamp + 0.1 * (k + 1), v=v) for k, v in enumerate(velocities)]
    assert all(o.mode is Mode.BRAKING for o in outs[:2])
    assert outs[2:] == [None, None, None] and loop.mode is Mode.IDLE
    assert loop.status(*clock(stamp + 0.5)).level is Level.ERROR
    assert 'latched' in loop.status(*clock(stamp + 0.5)).message
    # the explicit request, then the normal resume check
    loop.set_enabled(True)
    out = _prime(loop, stamp + 0.6)
    assert out is not None and out.mode is Mode.TRACKING
    assert loop.status(*clock(stamp + 0.6)).level is not Level.ERROR


def test_reset_clears_a_latched_fault():
    loop = _loop()
    _track_for(loop, 1.0, 3, v=0.0)
    assert loop.fault('RuntimeError: x', *clock(1.3)) is None  # at a standstill: no command
    assert _prime(loop, 1.4) is None and loop.mode is Mode.IDLE
    loop.reset()
    assert _prime(loop, 1.5) is not None


def test_a_persistent_exception_in_the_tracking_code_never_runs_it_again(monkeypatch):
    """Defect 4: with a persistent exception there was no command at all."""
    loop = _loop()
    stamp = _track_for(loop, 1.0, 10, v=0.3)

    def boom(*args, **kwargs):
        raise ZeroDivisionError('persistent')

    monkeypatch.setattr(loop.controller, 'step', boom)
    with pytest.raises(ZeroDivisionError):
        _prime(loop, stamp, v=0.3)
    out = loop.fault('ZeroDivisionError: persistent', *clock(stamp))
    assert out is not None and out.mode is Mode.BRAKING
    for k in range(1, 4):  # later poses brake with braking_command only: no exception
        out = _prime(loop, stamp + 0.1 * k, v=0.3 - 0.1 * k)
        assert out is None or out.mode is Mode.BRAKING
    assert loop.mode is Mode.IDLE


def _raise(*args, **kwargs):
    raise KeyError('persistent')


def test_a_persistent_exception_in_the_pose_path_still_brakes_to_a_standstill():
    """Every pose raises before it reaches the loop and the node reports each: braking goes on."""
    loop = _loop(**{'limits.linear.max_deceleration': 1.0})  # 0.1 m/s per period
    stamp = _track_for(loop, 1.0, 10, v=0.3)
    commands = []
    v = 0.3
    for k in range(12):
        t = stamp + 0.1 * k
        loop.on_odom(t, v, 0.0, **at(t))
        # the pose callback raised (say in its conversion): the node reports it
        for out in (loop.fault("KeyError: 'persistent'", *clock(t)),
                    loop.check_timeouts(*clock(t))):
            if out is not None:
                assert out.mode is Mode.BRAKING
                commands.append(out)
                v = max(0.0, v + out.command.v_dot * out.dt_s)
    assert len(commands) >= 3 and 0.0 <= v <= loop.values['standstill_velocity']
    assert loop.mode is Mode.IDLE
    assert loop.status(*clock(stamp + 1.2)).level is Level.ERROR


def test_with_a_latched_fault_the_timer_brakes_while_fresh_poses_bring_no_command(monkeypatch):
    """The pose path fails after admission and nothing reports it again: the timer brakes."""
    loop = _loop()
    stamp = _track_for(loop, 1.0, 10, v=0.3)
    assert loop.fault('KeyError: pose path', *clock(stamp)) is not None
    monkeypatch.setattr(loop, '_try_pending', _raise)
    outputs = []
    for k in range(1, 9):
        t = stamp + 0.05 * k
        with pytest.raises(KeyError):  # the chair has not slowed yet: keep braking
            loop.on_odom(t, 0.3, 0.0, **at(t))
        with pytest.raises(KeyError):
            loop.on_pose(t, 0.0, 0.0, 0.0, **at(t))
        assert loop.stale_inputs(*clock(t)) == []
        outputs.append(loop.check_timeouts(*clock(t)))
    braking = [o for o in outputs if o is not None]
    assert len(braking) >= 2 and all(o.mode is Mode.BRAKING for o in braking)


# -- defect 5: the bridge's state ---------------------------------------------------------------

def _bridge_loop(**overrides):
    return ControlLoop(_values(**overrides))


def test_nothing_is_commanded_before_the_bridge_state_says_enabled():
    loop = _bridge_loop()
    assert _prime(loop, 1.0) is None and loop.mode is Mode.IDLE
    assert loop.check_timeouts(*clock(1.6)) is None
    assert 'bridge_state' in loop.status(*clock(1.0)).message
    assert loop.counters()['pose.superseded'] == 0
    # the latched state arrives after the pose: the held pose steps through the resume check
    out = loop.on_bridge_state('enabled', **at(1.05))
    assert out is not None and out.mode is Mode.TRACKING and out.stamp_s == 1.0


@pytest.mark.parametrize('state', ['disabled', 'halted', 'fault', 'recovering', 'stopped',
                                   'manual'])
def test_a_bridge_stop_ends_tracking_at_once_and_resumes_only_through_the_check(state):
    """Defect 5: the controller tracked on while the bridge held the wheels, then lurched."""
    loop = _bridge_loop()
    loop.on_bridge_state('enabled', **at(1.0))
    _track_for(loop, 1.0, 10, v=0.3)
    assert loop.on_bridge_state(state, **at(2.0)) is None
    assert loop.mode is Mode.IDLE and state in loop.reason
    expected = Level.ERROR if state == 'fault' else Level.WARN
    assert loop.status(*clock(2.0)).level is expected
    # the wheels stand; the reference goes on: no output at all, not even braking
    for k in range(30):
        t = 2.0 + 0.1 * k
        loop.on_reference(t, 0.25 + 0.4 * (t - 2.0), 0.0, 0.0, 0.4, 0.0, **at(t))
        loop.on_odom(t, 0.0, 0.0, **at(t))
        assert loop.on_pose(t, 0.0, 0.0, 0.0, **at(t)) is None
        assert loop.check_timeouts(*clock(t)) is None
    # 'enabled' again: the pose is 1.2 m behind the reference: no resume
    assert loop.on_bridge_state('enabled', **at(4.95)) is None
    t = 5.0
    loop.on_reference(t, 0.25 + 1.2, 0.0, 0.0, 0.4, 0.0, **at(t))
    loop.on_odom(t, 0.0, 0.0, **at(t))
    assert loop.on_pose(t, 0.0, 0.0, 0.0, **at(t)) is None
    assert 'waiting' in loop.reason
    # the reference comes back to the chair: resume from a fresh controller at the measured v
    out = _prime(loop, 5.1, v=0.05)
    assert out is not None and out.mode is Mode.TRACKING
    fresh = make_controller(loop.values)
    fresh.reset(0.05, 0.0)
    expected, _ = fresh.step(loop.values['control_period_s'],
                             Measurement(0.0, 0.0, 0.0, 0.05, 0.0), out.reference)
    assert out.dt_s == loop.values['control_period_s']
    assert (out.command.v_dot, out.command.omega_dot) == pytest.approx(
        (expected.v_dot, expected.omega_dot), abs=1e-12)


def test_a_bridge_stop_while_braking_ends_the_braking_commands():
    loop = _bridge_loop()
    loop.on_bridge_state('enabled', **at(1.0))
    stamp = _track_for(loop, 1.0, 10, v=0.3)
    assert loop.check_timeouts(*clock(stamp + 0.6)) is not None  # braking: pose stale
    loop.on_bridge_state('halted', **at(stamp + 0.65))
    assert loop.mode is Mode.IDLE
    assert loop.check_timeouts(*clock(stamp + 0.7)) is None
    assert loop.fault('ValueError: x', *clock(stamp + 0.7)) is None  # latched, no output


def test_replay_switch_needs_no_bridge_state():
    loop = _loop()
    assert loop.bridge_state == 'enabled'
    assert _prime(loop, 1.0) is not None


def test_after_a_stale_pose_stop_a_returning_pose_does_not_restart_the_chair():
    """Issue 9: after any stop the chair moves again only on an explicit request."""
    loop = _loop()
    stamp = _track_for(loop, 5.0, 20)
    now = stamp + 0.6
    loop.check_timeouts(*clock(now))
    for i in range(1, 50):
        loop.check_timeouts(*clock(now + 0.1 * i))
    assert loop.mode is Mode.IDLE
    # the pose comes back, on the reference: no tracking without a request
    t = now + 5.0
    for k in range(5):
        assert _prime(loop, t + 0.1 * k) is None
    assert loop.mode is Mode.IDLE and 'stopped: pose stale' in loop.reason
    loop.set_enabled(True)  # ~/enable: the explicit request
    out = _prime(loop, t + 0.6)
    assert out is not None and loop.mode is Mode.TRACKING


@pytest.mark.parametrize('delay_periods', [1, 2, 3])
def test_braking_on_late_odometry_does_not_reverse_the_chair(delay_periods):
    """The fault campaign saw the chair swing +-0.4 m/s while braking on late odometry."""
    loop = _loop(**{'limits.linear.max_deceleration': 10.0})
    stamp = _track_for(loop, 1.0, 10, v=1.3)
    history = [(stamp - 0.1 * (delay_periods + 1 - i), 1.3) for i in range(delay_periods + 1)]
    v, lowest = 1.3, 1.3
    for k in range(40):
        t = stamp + 0.6 + 0.1 * k  # the pose is stale from here: braking
        sampled_s, sampled_v = history[-1 - delay_periods]  # sampled then, arrives now
        loop.on_odom(sampled_s, sampled_v, 0.0, **at(t))
        out = loop.check_timeouts(*clock(t))
        if out is not None:
            v += out.command.v_dot * 0.1
        history.append((t + 0.1, v))  # the velocity at the end of the command's period
        lowest = min(lowest, v)
    assert lowest > -0.05 and abs(v) <= loop.values['standstill_velocity']
    assert loop.mode is Mode.IDLE


def test_braking_finishes_on_the_encoders_when_the_chair_lagged_the_commands():
    """The wheels follow the braking commands at half the rate: the encoders finish the stop."""
    loop = _loop(**{'limits.linear.max_deceleration': 2.0})
    stamp = _track_for(loop, 1.0, 10, v=1.0)
    v = 1.0
    for k in range(80):
        t = stamp + 0.6 + 0.1 * k
        loop.on_odom(t, v, 0.0, **at(t))
        out = loop.check_timeouts(*clock(t))
        if out is not None:
            v = max(0.0, v + 0.5 * out.command.v_dot * 0.1)
        if loop.mode is Mode.IDLE:
            break
    assert loop.mode is Mode.IDLE and v <= loop.values['standstill_velocity']


def test_a_clock_step_forward_while_tracking_steps_on_without_a_restart():
    """A stamp gap the monotonic clock did not see: no restart (it jolted the chair)."""
    loop = _loop()
    stamp = _track_for(loop, 5.0, 20)
    restarts = loop.restarts
    # the node clock and every stamp jump 5 s; the monotonic clock goes on by a period
    t = stamp + 5.0
    out = _prime(loop, t, v=0.3, now_s=t, mono_s=stamp - 0.1 + MONO0 + 0.1)
    assert out is not None and out.mode is Mode.TRACKING
    assert loop.restarts == restarts and loop.clock_steps == 1
    assert out.dt_s == pytest.approx(0.1)
    # a real gap (the poses were lost for 5 s, on both clocks) still restarts
    out = _prime(loop, t + 5.0, v=0.3, now_s=t + 5.0, mono_s=stamp + 5.1 + MONO0)
    assert out is not None and loop.restarts == restarts + 1 and loop.clock_steps == 1


def test_one_dropped_message_warns_for_a_while_not_for_the_whole_run():
    """Issue 17 item 4: one dropped reference at the start kept the controller WARN all run."""
    from wheelchair_control.core.control_loop import DROP_WARN_S
    loop = _loop()
    stamp = _track_for(loop, 5.0, 5)
    loop.on_reference(stamp, math.nan, 0.0, 0.0, 0.4, 0.0, **at(stamp))  # dropped
    assert loop.counters()['reference.nonfinite'] == 1
    stamp = _track_for(loop, stamp + 0.1, 5)
    assert loop.status(*clock(stamp)).level is Level.WARN
    stamp = _track_for(loop, stamp, round(DROP_WARN_S / 0.1) + 5)
    status = loop.status(*clock(stamp))
    assert status.level is Level.OK, status.message
    assert status.values['dropped.reference.nonfinite'] == '1'  # the count stays


# -- the reference accelerations for a feed-forward lead (issue 18)

LEAD = {'feedforward.linear.lead_s': 0.2, 'feedforward.angular.lead_s': 0.3}


def _feed(loop, t, v, w, x):
    """Give the loop a reference (v, w) with the chair on it at ``x``; return the output."""
    times = at(t)
    loop.on_reference(t, x + 0.25, 0.0, 0.0, v, w, **times)
    loop.on_odom(t, v, w, **times)
    return loop.on_pose(t, x, 0.0, 0.0, **times)


def _accelerating(loop, start_s, steps, a=0.5, alpha=0.3, v0=0.1, w0=0.2, x0=0.0,
                  period_s=0.1):
    """Feed references of constant accelerations (a, alpha); return the outputs and x, v, w."""
    outs = []
    x, v, w = x0, v0, w0
    for k in range(steps):
        v, w = v0 + a * period_s * k, w0 + alpha * period_s * k
        outs.append(_feed(loop, start_s + period_s * k, v, w, x))
        x += v * period_s
    return outs, x, v, w


def test_constant_acceleration_references_give_that_acceleration():
    outs, _, _, _ = _accelerating(_loop(**LEAD), 3.0, 8)
    assert all(o is not None and o.mode is Mode.TRACKING for o in outs)
    # the first message has none before it
    assert (outs[0].reference.v_dot, outs[0].reference.omega_dot) == (0.0, 0.0)
    for out in outs[1:]:
        assert out.reference.v_dot == pytest.approx(0.5, rel=1e-9)
        assert out.reference.omega_dot == pytest.approx(0.3, rel=1e-9)


def test_without_a_lead_the_references_keep_no_acceleration():
    outs, _, _, _ = _accelerating(_loop(), 3.0, 5)
    assert all((o.reference.v_dot, o.reference.omega_dot) == (0.0, 0.0) for o in outs)


def test_a_gap_in_the_references_gives_no_spike():
    loop = _loop(**LEAD)
    _, x, v, w = _accelerating(loop, 3.0, 5)
    # 0.3 s without a message (within input_timeout_s): the mean over the gap, not a spike
    out = _feed(loop, 3.4 + 0.3, v + 0.15, w + 0.09, x + v * 0.3)
    assert out is not None and out.mode is Mode.TRACKING
    assert out.reference.v_dot == pytest.approx(0.5, rel=1e-9)
    assert out.reference.omega_dot == pytest.approx(0.3, rel=1e-9)
    # 0.6 s (more than input_timeout_s = 0.5 s): the stream restarted, no acceleration
    loop = _loop(**LEAD)
    _, x, v, w = _accelerating(loop, 3.0, 5)
    out = _feed(loop, 3.4 + 0.6, v + 0.6, w + 0.5, x + v * 0.6)
    assert out is not None and out.mode is Mode.TRACKING
    assert (out.reference.v_dot, out.reference.omega_dot) == (0.0, 0.0)


def test_a_rearm_forgets_the_references_before_it():
    loop = _loop(**LEAD)
    _, x, _, _ = _accelerating(loop, 3.0, 5)
    loop.set_enabled(False)
    assert _feed(loop, 3.5, 0.3, 0.0, x).mode is Mode.BRAKING
    assert _feed(loop, 3.6, 0.0, 0.0, x) is None and loop.mode is Mode.IDLE
    loop.set_enabled(True)                    # an explicit request: the buffers start afresh
    first = _feed(loop, 3.7, 0.8, 0.4, x)
    assert first is not None and first.mode is Mode.TRACKING
    # 0.8 m/s against the 0 of the message before the re-arm would be 8 m/s^2
    assert (first.reference.v_dot, first.reference.omega_dot) == (0.0, 0.0)
    second = _feed(loop, 3.8, 0.85, 0.4, x + 0.08)
    assert second.reference.v_dot == pytest.approx(0.5, rel=1e-9)


def test_a_reset_while_tracking_keeps_the_streams_acceleration():
    loop = _loop(**LEAD)
    _, x, v, w = _accelerating(loop, 3.0, 5)
    loop.reset()                              # theta(0) again; the reference stream goes on
    out = _feed(loop, 3.5, v + 0.05, w + 0.03, x)
    assert out is not None and out.mode is Mode.TRACKING
    assert out.reference.v_dot == pytest.approx(0.5, rel=1e-9)
    assert out.reference.omega_dot == pytest.approx(0.3, rel=1e-9)


def test_a_reference_that_stops_has_no_acceleration():
    # the trajectory publisher's ~/stop holds the reference at rest at once: 0.3 m/s to 0 in
    # one message is no deceleration ahead, and must not lead the target past zero
    led, plain = _loop(**LEAD), _loop()
    for loop in (led, plain):
        _, x, v, w = _accelerating(loop, 3.0, 5)
    stops = [_feed(loop, 3.5, 0.0, 0.0, x) for loop in (led, plain)]
    for out in stops:
        assert out is not None and out.mode is Mode.TRACKING
        assert (out.reference.v_dot, out.reference.omega_dot) == (0.0, 0.0)
    assert stops[0].diagnostics.v_target == stops[1].diagnostics.v_target
    assert stops[0].diagnostics.omega_target == stops[1].diagnostics.omega_target
    # and a stream that starts from rest has its acceleration at once
    loop = _loop(**LEAD)
    _feed(loop, 3.0, 0.0, 0.0, 0.0)
    assert _feed(loop, 3.1, 0.05, 0.0, 0.0).reference.v_dot == pytest.approx(0.5, rel=1e-9)


def test_reference_acceleration_by_hand():
    assert reference_acceleration(2.0, 0.6, -0.1, 1.8, 0.5, 0.1, 0.5) == pytest.approx(
        (0.5, -1.0))
    assert reference_acceleration(2.0, 0.6, 0.1, 1.4, 0.5, 0.1, 0.5) == (0.0, 0.0)  # a gap
    assert reference_acceleration(2.0, 0.6, 0.1, 2.0, 0.5, 0.1, 0.5) == (0.0, 0.0)  # no time
    assert reference_acceleration(2.0, 0.0, 0.0, 1.9, 0.5, 0.1, 0.5) == (0.0, 0.0)  # at rest
    assert reference_acceleration(2.0, 0.0, 0.2, 1.9, 0.5, 0.1, 0.5) == pytest.approx(
        (-5.0, 1.0))                                                         # turning on the spot

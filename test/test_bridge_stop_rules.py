"""
Issue 15's defects in the CAN bridge, each on a fake clock (no ROS, no bus, no sleeping).

A stop latches at the first SYNC step that finds the command stream stale while the chair
moves, and only an explicit request leaves it; every ramp has a time bound; the limits that a
stop depends on have floors; the joystick's mapping cannot change under a held stick; a stick
drives only after it was seen neutral; one gate per joystick source; a deadman button; a drive
dropping out during ``~/halt`` latches a fault; odometry beyond what the wheels can do is
refused.  Every test here failed on the bridge before issue 15 (see each docstring).
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from test_bridge_core import PERIOD_S, Rig
from test_bridge_joystick import JoyRig

from wheelchair_control.can.bridge_core import RunState
from wheelchair_control.can.bridge_params import (bridge_config, CAN_BRIDGE, MIN_DECELERATION,
                                                  MIN_JERK)
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.drive import Feedback
from wheelchair_control.can.joystick import JoystickCommand
from wheelchair_control.core.errors import ConfigError

#: The bridge's cmd_timeout_s default [s].
CMD_TIMEOUT_S = 0.25
#: Speed above which a chair at rest has moved again [m/s] (the search's invariant).
RESUME_MPS = 0.05


def cruise(rig: Rig, v_target: float) -> None:
    """Accelerate at 0.8 m/s^2 to about ``v_target``, then hold it with zero commands."""
    rig.tick(3)
    while rig.v < v_target:
        rig.accel(0.8)
        rig.tick()
    for _ in range(30):  # the jerk limit unwinds: cruise
        rig.accel(0.0)
        rig.tick()


def idle(rig: Rig, seconds: float) -> list[float]:
    """Step without commands; return the setpoint speed of each step."""
    speeds = []
    for _ in range(round(seconds / PERIOD_S)):
        rig.tick()
        speeds.append(rig.v)
    return speeds


@pytest.mark.parametrize('gap_s', [0.3, 0.5, 1.0])
def test_a_command_gap_latches_a_stop_that_fresh_commands_do_not_end(gap_s):
    """
    Item 1: accel_cmd gone 0.3-1.0 s, then back (a controller that hung for a moment).

    Before: the watchdog ramped but stayed ``enabled``, and the first fresh command took over
    mid-ramp (39/100 ended faster than at the fault, 31/100 drove off again from rest).
    """
    rig = Rig()
    cruise(rig, 0.57)
    v_fault = rig.v
    speeds = idle(rig, gap_s)
    assert rig.core.run_state is RunState.STOPPED
    # latched at the first stale step: cmd_timeout_s after the last command, not at rest
    stale_steps = round(CMD_TIMEOUT_S / PERIOD_S) + 1
    assert speeds[stale_steps - 1] > 0.3
    after = []
    for _ in range(300):  # the controller is back, asking for 0.8 m/s^2
        rig.accel(0.8)
        rig.tick()
        after.append(rig.v)
        assert rig.core.run_state is RunState.STOPPED
    assert max(after) <= v_fault + 1e-9  # never faster than at the fault
    assert after[-1] == 0.0 and rig.left.target_state is State.QUICK_STOP_ACTIVE
    assert rig.core.counter_values()['watchdog_stops'] == 1
    assert rig.core.request_enable(rig.mono_s, rig.now_s)[0]
    rig.tick(2)
    rig.drive_at(0.5, 0.5)
    assert rig.v > 0.1  # only the explicit request restarts motion


def test_a_stale_stream_at_rest_with_zero_commanded_does_not_latch():
    """Nav2 stops publishing between goals: at rest with zero commanded, the bridge stays on."""
    rig = Rig()
    rig.tick(3)
    for _ in range(10):
        rig.core.on_cmd_vel(rig.now_s, 0.0, 0.0, rig.now_s, rig.mono_s)
        rig.tick()
    idle(rig, 2.0)
    assert rig.core.run_state is RunState.ENABLED and rig.v == 0.0
    for _ in range(50):  # the next goal
        rig.core.on_cmd_vel(rig.now_s, 0.3, 0.0, rig.now_s, rig.mono_s)
        rig.tick()
    assert rig.v == pytest.approx(0.3, abs=0.01)


def test_a_clock_step_forward_latches_a_stop():
    """
    Item 1 (``clock_step_forward``): after a +5 s step the last command is 5 s old.

    Before: the ramp started, and the next command, stamped after the step, was fresh and
    took over mid-ramp (12 % of 200 random phases sped up, worst +16 %).
    """
    rig = Rig()
    cruise(rig, 0.8)
    v_fault = rig.v
    rig.now_s += 5.0
    rig.tick()  # the bridge's SYNC step comes first: the last command is 5 s old
    speeds = []
    for _ in range(200):
        rig.accel(0.8)  # stamped on the stepped clock: fresh
        rig.tick()
        speeds.append(rig.v)
    assert rig.core.run_state is RunState.STOPPED
    assert max(speeds) <= v_fault + 1e-9 and speeds[-1] == 0.0


def test_limits_that_a_stop_depends_on_have_floors():
    """Item 2: a deceleration of 0.001 (a 120 s stop) or a jerk of 0.001 are refused."""
    for axis in ('linear.x', 'angular.z'):
        for name, floor in ((f'limits.{axis}.max_deceleration', MIN_DECELERATION[axis]),
                            (f'limits.{axis}.max_jerk', MIN_JERK[axis])):
            with pytest.raises(ConfigError, match=name):
                bridge_config({'can.interface': 'virtual', name: 0.001})
            bridge_config({'can.interface': 'virtual', name: floor})
    spec = CAN_BRIDGE.by_name()['cmd_timeout_s']
    assert spec.read_only and spec.max_value <= 1.0  # the watchdog's detection time


def test_a_ramp_has_a_time_bound_that_a_later_limit_cannot_stretch():
    """
    Item 2: every ramp is bounded in time; past the bound the drives quick-stop.

    Before: lowering the deceleration during ~/halt stretched the ramp without bound.
    """
    rig = Rig()
    cruise(rig, 1.0)
    v_halt = rig.v
    rig.core.request_halt()
    rig.tick()
    slow = replace(rig.config.limits, linear=replace(rig.config.limits.linear,
                                                     max_deceleration=0.5))
    rig.core.update_config(replace(rig.config, limits=slow))  # at the floor, mid-ramp
    # the bound set at the ramp's start: (a + d) / j + v / d with d = 1.5 m/s^2, j = 5 m/s^3
    bound_s = (0.0 + 1.5) / 5.0 + v_halt / 1.5 + 3 * PERIOD_S
    steps = 0
    while rig.left.target_state is not State.QUICK_STOP_ACTIVE:
        before = rig.v
        rig.tick()
        steps += 1
        assert steps * PERIOD_S <= bound_s + PERIOD_S
    assert before > 0.1  # the slow ramp had not reached rest: the drives quick-stop instead
    assert rig.core.counter_values()['ramp_timeouts'] == 1
    assert rig.core.run_state is RunState.HALTED


def test_the_joystick_mapping_cannot_change_while_it_drives():
    """Item 2: joystick.scale_linear = -1 set while driving turned forward into reversing."""
    rig = JoyRig()
    rig.tick(3)
    rig.centre()
    flipped = bridge_config({'can.interface': 'virtual', 'joystick.scale_linear': -1.0})
    assert rig.core.refuse_update(flipped, rig.now_s, rig.mono_s) is None  # at rest: fine
    rig.tick()
    rig.joy(forward=1.0)
    rig.tick()
    reason = rig.core.refuse_update(flipped, rig.now_s, rig.mono_s)
    assert reason and 'joystick' in reason
    other = bridge_config({'can.interface': 'virtual', 'limits.linear.x.max_velocity': 0.8})
    assert rig.core.refuse_update(other, rig.now_s, rig.mono_s) is None


def test_a_stick_held_through_a_fault_does_not_drive_after_recover():
    """
    Item 3a: the stick held forward through a fault.

    Before: ``~/recover`` put the chair in ``manual`` at 0.6 m/s within 2 s.
    """
    rig = JoyRig()
    rig.tick(3)
    rig.centre()
    for _ in range(50):
        rig.joy(forward=1.0)
        rig.tick()
    assert rig.core.run_state is RunState.MANUAL and rig.v > 0.3
    rig.core.latch_fault('test: a drive EMCY')
    for _ in range(100):
        rig.joy(forward=1.0)
        rig.tick()
    ok, message = rig.core.request_recover(rig.mono_s, rig.now_s)
    assert not ok and 'deflected' in message  # refused while held, as ~/enable is
    # The stick goes silent (its driver restarts), ~/recover, then the held stick is back.
    rig.tick(50)
    assert rig.core.request_recover(rig.mono_s, rig.now_s)[0]
    speeds = []
    for _ in range(300):
        rig.joy(forward=1.0)
        rig.tick()
        speeds.append(rig.v)
    assert rig.core.run_state is RunState.MANUAL  # autonomy is cancelled, the chair holds
    assert max(speeds) == 0.0
    assert rig.core.status().level == 'WARN'
    rig.joy()  # centred: from now on it drives
    rig.tick()
    for _ in range(50):
        rig.joy(forward=1.0)
        rig.tick()
    assert rig.v > 0.3


def test_autostart_with_the_stick_held_does_not_drive():
    """Item 3a: autostart with the stick held drove the chair (``~/enable`` refused it)."""
    rig = JoyRig()
    speeds = []
    for _ in range(300):
        rig.joy(forward=1.0)
        rig.tick()
        speeds.append(rig.v)
    assert max(speeds) == 0.0 and rig.core.run_state is RunState.MANUAL


def test_each_joystick_source_has_its_own_gate():
    """
    Item 3b: a neutral second source whose stamps run 30 ms ahead.

    Before: both shared one gate; every message of the occupant's stick was "out of order",
    no takeover in 3 s, the autonomy carried on at 0.79 m/s.
    """
    rig = JoyRig()
    rig.cruise(1.0)
    for _ in range(5):  # a neutral twist source, 30 ms ahead
        rig.core.on_joystick_twist(rig.now_s + 0.03, 0.0, 0.0, rig.now_s, rig.mono_s)
        rig.joy()
        rig.tick()
    rig.core.on_joystick_twist(rig.now_s + 0.03, 0.0, 0.0, rig.now_s, rig.mono_s)
    assert rig.joy(forward=-0.5)  # the occupant pulls back
    assert rig.core.run_state is RunState.MANUAL
    assert rig.core.counter_values()['joy.out_of_order'] == 0


def test_a_deadman_button_must_be_held_to_drive():
    """Item 3c: a resting or stuck axis beyond the deadband drove the chair."""
    rig = JoyRig(**{'joystick.deadman_button': 2})
    rig.cruise(1.0)
    axes = [0.0, 1.0, 0.0, 0.0]  # a stuck forward axis
    for _ in range(20):
        assert rig.core.on_joy_axes(rig.now_s, axes, rig.now_s, rig.mono_s, buttons=[1, 1, 0])
        rig.accel(0.0)
        rig.tick()
    assert rig.core.run_state is RunState.ENABLED  # released deadman: neutral, no takeover
    assert rig.core.on_joy_axes(rig.now_s, axes, rig.now_s, rig.mono_s, buttons=[0, 0, 1])
    assert rig.core.run_state is RunState.MANUAL
    rig.tick()
    missing = rig.core.counter_values()['joystick_buttons_missing']
    rig.core.on_joy_axes(rig.now_s, axes, rig.now_s, rig.mono_s, buttons=[0, 0])  # no button 2
    assert rig.core.counter_values()['joystick_buttons_missing'] == missing + 1
    assert not rig.core.joystick_deflected(rig.now_s, rig.mono_s)


def test_a_drive_leaving_operation_enabled_during_halt_latches_a_fault():
    """
    Item 8: during ``~/halt`` a drive that left Operation Enabled latches a fault.

    Before: it was not latched, and the other drive was never quick-stopped.
    """
    rig = Rig()
    cruise(rig, 0.8)
    rig.core.request_halt()
    rig.tick(3)
    assert rig.v > 0.5  # ramping
    rig.left.held = State.SWITCH_ON_DISABLED  # its STO input
    rig.tick(2)
    assert rig.core.run_state is RunState.FAULT
    assert 'left Operation Enabled' in rig.core.fault_reason
    assert rig.right.target_state is State.QUICK_STOP_ACTIVE


def _tpdo_pair(rig, velocity_inc_s=None, position_jump_inc=0):
    """One SYNC step whose TPDOs carry a velocity actual or a position jump; the odometry."""
    rig.now_s += PERIOD_S
    rig.mono_s += PERIOD_S
    for drive in (rig.left, rig.right):
        drive.last_heartbeat_s = rig.mono_s
    rig.core.step(rig.now_s, rig.mono_s)
    out = None
    for drive in (rig.left, rig.right):
        good = drive.tpdo(rig.mono_s + 0.001)
        bad = Feedback(good.node_id, 0, good.state, good.position_inc + position_jump_inc,
                       good.velocity_inc_s if velocity_inc_s is None else velocity_inc_s, 0, 9,
                       good.bus_timestamp_s, good.received_monotonic_s)
        drive.feedback = bad
        out = rig.core.on_feedback(bad, rig.now_s, rig.mono_s + 0.002) or out
    return out


def test_feedback_beyond_what_the_wheels_can_do_is_refused():
    """Item 4 (bridge): a TPDO velocity of 9 m/s is not odometry, nor the chair's speed."""
    rig = Rig()
    cruise(rig, 0.5)
    spike = rig.config.geometry.wheel_to_drive_velocity('left', 9.0 / 0.17)
    sample = _tpdo_pair(rig, velocity_inc_s=spike)
    assert rig.core.counter_values()['feedback_implausible'] == 1
    # published with the speed its displacement shows, not 9 m/s
    assert sample is not None and sample.state.v_m_s == pytest.approx(0.5, abs=0.1)
    assert rig.core.measured_body_velocity()[0] == 0.0  # not 9 m/s: not the chair's speed
    x_before = sample.state.x_m
    # a position that jumps by a wheel turn in a period: not a displacement; the next pair on
    assert _tpdo_pair(rig, position_jump_inc=10 ** 6) is None
    assert rig.core.counter_values()['feedback_implausible'] == 2
    rig.left.position_inc += 10 ** 6
    rig.right.position_inc += 10 ** 6
    after = _tpdo_pair(rig)
    assert after is not None and after.state.x_m - x_before < 0.05


def test_a_deflection_takes_over_at_once_even_from_an_unarmed_stick():
    """Any admitted deflection cancels autonomy (the chair holds until the stick is centred)."""
    rig = Rig()
    cruise(rig, 0.6)
    assert rig.core.on_joystick(rig.now_s, JoystickCommand(0.3, 0.0, True), rig.now_s,
                                rig.mono_s)
    assert rig.core.run_state is RunState.MANUAL
    rig.tick(100)  # the stick went silent: stopped
    assert rig.core.run_state is RunState.STOPPED and rig.v == 0.0
    assert max(idle(rig, 1.0)) < RESUME_MPS


@pytest.mark.parametrize('offset_s', [-1.0, +0.2], ids=['clock stepped back', 'future'])
def test_a_deflection_with_a_wrong_stamp_still_cancels_autonomy(offset_s):
    """
    The joystick driver's clock stepped: its messages are dropped for their stamps.

    Before: they were dropped without a word and the autonomy carried on; now the occupant's
    deflection still stops autonomy (it cannot drive on messages that are not fresh).
    """
    rig = JoyRig()
    rig.cruise(1.0)
    rig.tick()
    assert not rig.joy(forward=0.5, stamp_s=rig.now_s + offset_s)
    assert rig.core.run_state is RunState.MANUAL
    rig.tick(100)
    assert rig.v == 0.0 and rig.core.run_state is RunState.STOPPED


def test_an_enable_while_rolling_waits_cmd_timeout_s_for_the_first_command():
    """~/enable after ~/halt while the chair still rolls: the controller's first command comes."""
    rig = Rig()
    cruise(rig, 0.6)
    rig.core.request_halt()
    rig.tick(2)
    assert rig.core.measured_body_velocity()[0] > 0.3
    assert rig.core.request_enable(rig.mono_s, rig.now_s)[0]
    rig.tick(8)  # 80 ms without a command: ramping, not stopped
    assert rig.core.run_state is RunState.ENABLED
    rig.drive_at(0.3, 0.5)
    assert rig.core.run_state is RunState.ENABLED and rig.v > 0.3
    rig2 = Rig()
    cruise(rig2, 0.6)
    rig2.core.request_halt()
    rig2.tick(2)
    rig2.core.request_enable(rig2.mono_s, rig2.now_s)
    rig2.tick(round(CMD_TIMEOUT_S / PERIOD_S) + 2)  # no command at all: stopped
    assert rig2.core.run_state is RunState.STOPPED


def test_two_pairs_of_one_sync_publish_once_and_keep_the_displacement():
    """A TPDO late past the next SYNC pairs with it: one message per SYNC stamp, no travel lost."""
    rig = Rig()
    cruise(rig, 0.5)
    rig.now_s += PERIOD_S
    rig.mono_s += PERIOD_S
    for drive in (rig.left, rig.right):
        drive.last_heartbeat_s = rig.mono_s
    rig.core.step(rig.now_s, rig.mono_s)
    outs = []
    for k in (1, 2):  # two pairs, both received after this SYNC and before the next
        for drive in (rig.left, rig.right):
            outs.append(rig.core.on_feedback(drive.tpdo(rig.mono_s + 0.001 * k), rig.now_s,
                                             rig.mono_s + 0.002 * k))
    published = [o for o in outs if o is not None]
    assert len(published) == 1
    assert rig.core.counter_values()['feedback_same_sync'] == 1
    x_one = published[0].state.x_m
    rig.tick()
    travel = 0.17 * rig.config.geometry.drive_to_wheel_angle('left', rig.left.position_inc)
    assert rig.odom[-1].state.x_m > x_one
    assert rig.odom[-1].stamp_s > published[0].stamp_s
    assert rig.odom[-1].state.x_m == pytest.approx(travel, abs=0.01)


@pytest.mark.parametrize('stop', ['halt', 'release'])
def test_a_stop_while_accelerating_does_not_speed_the_chair_up(stop):
    """
    The search's halt_while_accelerating_speeds_up and joystick_release_while_accelerating.

    Before: the ramp to zero was jerk-limited from the current acceleration, so the chair went
    on accelerating for a / j = 0.16 s and gained a^2 / 2j = 0.064 m/s after the request.
    """
    rig = JoyRig()
    rig.tick(3)
    if stop == 'halt':
        for _ in range(50):
            rig.accel(0.8)
            rig.tick()
        v_stop = rig.v
        rig.core.request_halt()
    else:
        rig.centre()
        for _ in range(50):
            rig.tick()
            rig.joy(forward=1.0)
        assert rig.core.setpoint.accel_m_s2 == pytest.approx(0.8)
        v_stop = rig.v
        rig.tick()
        rig.joy()  # let go
    speeds = []
    for _ in range(100):
        rig.tick()
        if stop == 'release':
            rig.joy()
        speeds.append(rig.v)
    assert max(speeds) <= v_stop + 0.01  # one SYNC period at the acceleration at most
    assert speeds[-1] == 0.0


def test_a_joy_axis_beyond_full_deflection_is_absurd_not_full_speed():
    """The search's absurd_joystick_axis_is_full_deflection: axes of 1e6 drove at full speed."""
    rig = JoyRig()
    rig.cruise(1.0)
    for _ in range(30):
        assert not rig.core.on_joy_axes(rig.now_s, [0.0, 1e6], rig.now_s, rig.mono_s)
        rig.accel(0.0)
        rig.tick()
    assert rig.core.run_state is RunState.ENABLED
    assert rig.core.counter_values()['joy.absurd'] == 30


def test_a_recovery_that_ends_with_the_stick_deflected_ends_in_manual():
    """The search's stick_held_through_recover: enabled for 11 ms with the stick deflected."""
    rig = JoyRig()
    rig.tick(3)
    rig.core.latch_fault('test: a drive EMCY')
    rig.tick(20)
    assert rig.core.request_recover(rig.mono_s, rig.now_s)[0]  # the stick silent: accepted
    states = []
    for _ in range(100):
        rig.joy(forward=0.5)  # grabbed during the recovery
        rig.tick()
        states.append(rig.core.run_state)
    assert RunState.ENABLED not in states and states[-1] is RunState.MANUAL
    assert rig.v == 0.0


def test_without_feedback_the_bridge_withholds_its_heartbeat_until_recover():
    """
    The search's sync_lost_drives_keep_their_targets: only the SYNC frames lost.

    The drives apply no RPDO without SYNC, so the bridge's quick-stop controlwords never act;
    it saw the lost TPDOs and latched FAULT, but its heartbeat went on and the chair drove on.
    Now the heartbeat is withheld, so the drives' consumers stop them by themselves.
    """
    rig = Rig()
    cruise(rig, 0.6)
    rig.tick(round(0.3 / PERIOD_S) + 2, feedback=False)
    assert rig.core.run_state is RunState.FAULT and 'no TPDO' in rig.core.fault_reason
    assert not rig.master.heartbeat_running
    heartbeats = rig.master.heartbeats
    rig.tick(2, feedback=False)
    assert rig.master.heartbeats == heartbeats  # none sent while withheld
    assert rig.core.counter_values()['heartbeat_withheld'] == 1
    rig.tick(5)  # the TPDOs are back; the drives stopped on their own
    ok, message = rig.core.request_recover(rig.mono_s, rig.now_s)
    assert ok, message
    assert rig.master.heartbeat_running
    rig.tick(10)
    assert rig.master.heartbeats > heartbeats
    assert rig.core.run_state is RunState.ENABLED

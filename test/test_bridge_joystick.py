"""
The occupant's joystick always wins (issue 11, part 1): the bridge's core on a fake clock.

Every rule of :class:`~wheelchair_control.can.bridge_core.BridgeCore` about the joystick
(run state MANUAL) and of :class:`~wheelchair_control.can.joystick.JoystickMapping`, with the
fake drives of ``test_bridge_core`` (deterministic, no ROS, no bus, no sleeping).
"""

from __future__ import annotations

import math

import pytest
from test_bridge_core import PERIOD_S, Rig

from wheelchair_control.can.bridge_core import RunState
from wheelchair_control.can.bridge_params import bridge_config, CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.joystick import JoystickCommand, JoystickConfig, JoystickMapping
from wheelchair_control.core.errors import ConfigError

#: The bridge defaults the tests rely on (limits.linear.x.*, cmd_timeout_s, joystick.*).
MAX_ACCEL = 0.8
MAX_DECEL = 1.5
MAX_JERK = 5.0
CMD_TIMEOUT_S = 0.25
JOY_MAX_V = 0.6
JOY_MAX_OMEGA = 0.8


class JoyRig(Rig):
    """A :class:`Rig` with a joystick: ``joy(forward, turn)`` sends Joy axes [-1, 1]."""

    def __init__(self, **overrides):
        super().__init__(**overrides)
        self.mapping = JoystickMapping(self.config.joystick)

    def joy(self, forward=0.0, turn=0.0, stamp_s=None):
        axes = [0.0] * 4
        axes[self.config.joystick.axis_linear] = forward
        axes[self.config.joystick.axis_angular] = turn
        return self.core.on_joy_axes(self.now_s if stamp_s is None else stamp_s, axes,
                                     self.now_s, self.mono_s)

    def enable(self):
        return self.core.request_enable(self.mono_s, self.now_s)

    def centre(self):
        """Publish the stick at rest, as its driver does before anyone touches it."""
        assert self.joy()

    def cruise(self, seconds=1.0, accel=0.5):
        """Enable, then accelerate under accel_cmd (autonomy) for ``seconds``; stick at rest."""
        self.tick(3)
        assert self.core.run_state is RunState.ENABLED
        self.drive_at(accel, seconds - PERIOD_S)
        self.centre()
        self.drive_at(accel, PERIOD_S)


# ------------------------------------------------------------------ the mapping


def test_the_mapping_has_a_deadband_without_a_step_and_the_users_maximum_speed():
    mapping = JoystickMapping(JoystickConfig(deadband=0.1, max_linear_velocity_m_s=0.6,
                                             max_angular_velocity_rad_s=0.8))
    neutral = mapping.from_axes([0.05, -0.09])
    assert neutral == JoystickCommand(0.0, 0.0, deflected=False)
    edge = mapping.from_axes([0.0, 0.1001])
    assert edge.deflected and 0.0 < edge.v_m_s < 1e-3  # grows from 0 at the deadband's edge
    full = mapping.from_axes([-1.0, 1.0])
    assert full.v_m_s == pytest.approx(0.6) and full.omega_rad_s == pytest.approx(-0.8)
    half = mapping.from_axes([0.0, 0.55])
    assert half.v_m_s == pytest.approx(0.3)
    assert mapping.from_axes([0.0, 3.0]).v_m_s == pytest.approx(0.6)  # beyond the end stop


def test_the_mapping_flips_an_axis_by_the_sign_of_its_scale_and_needs_its_axes():
    mapping = JoystickMapping(JoystickConfig(axis_linear=3, axis_angular=2, scale_linear=-1.0,
                                             deadband=0.0))
    command = mapping.from_axes([0.0, 0.0, 0.5, 1.0])
    assert command.v_m_s == pytest.approx(-0.6) and command.omega_rad_s == pytest.approx(0.4)
    assert mapping.from_axes([0.0, 0.0, 0.5]) is None  # the forward axis is missing


def test_a_joystick_twist_is_clipped_to_the_users_maximum_with_the_deadband():
    mapping = JoystickMapping(JoystickConfig(deadband=0.1, max_linear_velocity_m_s=0.6,
                                             max_angular_velocity_rad_s=0.8))
    assert mapping.from_twist(0.05, 0.07) == JoystickCommand(0.0, 0.0, deflected=False)
    command = mapping.from_twist(2.0, -0.3)
    assert command == JoystickCommand(0.6, -0.3, deflected=True)


def test_bad_joystick_parameters_are_refused_naming_the_parameter():
    with pytest.raises(ConfigError, match='joystick.axis_linear'):
        bridge_config(CAN_BRIDGE.resolve({'joystick.axis_linear': 0,
                                          'joystick.axis_angular': 0}))
    with pytest.raises(ConfigError, match='joystick.scale_angular'):
        bridge_config(CAN_BRIDGE.resolve({'joystick.scale_angular': 0.0}))
    with pytest.raises(ConfigError, match='joystick.deadband'):
        bridge_config(CAN_BRIDGE.resolve({'joystick.deadband': 0.95}))


# ------------------------------------------------------------------ the core


def test_a_deflection_cancels_autonomy_within_one_sync_period():
    """The controller keeps commanding; from the very next SYNC step the joystick drives."""
    rig, reference = JoyRig(), JoyRig()
    for r in (rig, reference):
        r.cruise(1.0)
    assert rig.v == pytest.approx(reference.v) and rig.core.setpoint.accel_m_s2 > 0.4
    assert rig.joy(turn=0.5)  # v 0, omega 0.8 * 4/9: the forward target is 0 now
    assert rig.core.run_state is RunState.MANUAL  # at once, before the next SYNC
    assert rig.core.status().values['joystick_takeovers'] == 1
    accels = []
    for _ in range(30):
        rig.accel(0.5)  # the controller has not reacted yet: ignored
        rig.joy(turn=0.5)
        rig.tick()
        reference.accel(0.5)
        reference.tick()
        accels.append(rig.core.setpoint.accel_m_s2)
    # The first step after the deflection already brakes: the acceleration away from the
    # stick's target is dropped at once, then the jerk limit (ENABLED would keep accelerating
    # at 0.5 m/s^2, as the reference does; issue 15: no speed-up after a release or a stop).
    assert accels[0] == pytest.approx(-MAX_JERK * PERIOD_S, abs=1e-6)
    assert reference.core.setpoint.accel_m_s2 == pytest.approx(0.5)
    assert rig.v < reference.v - 0.1
    assert rig.core.setpoint.omega_rad_s > 0.3


def test_the_joystick_drives_through_the_limiter_at_the_users_maximum_speed():
    rig = JoyRig(**{'joystick.max_linear_velocity': 0.4})
    rig.tick(3)
    rig.centre()
    v_before = rig.v
    steps = []
    for _ in range(200):
        rig.joy(forward=1.0)
        rig.tick()
        steps.append(rig.v - v_before)
        v_before = rig.v
    assert rig.core.run_state is RunState.MANUAL
    assert rig.v == pytest.approx(0.4, abs=1e-6)  # the user's maximum, not limits.*
    assert max(steps) <= MAX_ACCEL * PERIOD_S + 1e-9  # the limiter's acceleration limit
    assert steps[0] <= MAX_JERK * PERIOD_S * PERIOD_S + 1e-9  # and its jerk limit
    for _ in range(200):  # back to neutral: ramp to rest and hold, still manual
        rig.joy()
        rig.tick()
    assert rig.v == 0.0 and rig.core.run_state is RunState.MANUAL


def test_no_autonomous_motion_until_enable_with_the_stick_neutral():
    rig = JoyRig()
    rig.cruise(0.5)
    rig.joy(forward=0.5)
    for _ in range(150):  # the stick held: the chair follows it
        rig.accel(0.8)
        rig.joy(forward=0.5)
        rig.tick()
    assert rig.v == pytest.approx(JOY_MAX_V * 4.0 / 9.0, abs=1e-6)
    ok, message = rig.enable()
    assert not ok and 'deflected' in message and 'neutral' in message
    assert rig.core.run_state is RunState.MANUAL
    for _ in range(150):  # released: accel_cmd still does not move the chair
        rig.accel(0.8)
        rig.joy()
        rig.tick()
    assert rig.v == 0.0 and rig.core.run_state is RunState.MANUAL
    ok, message = rig.enable()
    assert ok and rig.core.run_state is RunState.ENABLED
    rig.tick()
    rig.drive_at(0.5, 0.5)
    assert rig.v > 0.1  # autonomy again


def test_a_stale_deflected_joystick_stops_the_chair():
    rig = JoyRig()
    rig.tick(3)
    rig.centre()
    for _ in range(150):
        rig.joy(forward=1.0)
        rig.tick()
    assert rig.v == pytest.approx(JOY_MAX_V)
    speeds, states = [], []
    while rig.v > 0.0 and len(speeds) < 500:
        rig.accel(0.5)  # a stray controller command does not keep it going either
        rig.tick()
        speeds.append(rig.v)
        states.append(rig.core.run_state)
    # STOPPED (latched) at the first stale SYNC step, at speed; the ramp runs inside it
    first_stop = states.index(RunState.STOPPED)
    assert speeds[first_stop] > 0.5
    assert set(states[:first_stop]) == {RunState.MANUAL}
    assert set(states[first_stop:]) == {RunState.STOPPED}
    assert rig.v == 0.0 and rig.left.target_state is State.QUICK_STOP_ACTIVE
    # Fresh for cmd_timeout_s, then the ramp at the deceleration limit (a jerk-limited ramp).
    held = sum(1 for v in speeds if v == pytest.approx(JOY_MAX_V))
    # (the last fresh step falls on the timeout itself, on one side of it by float rounding)
    assert round(CMD_TIMEOUT_S / PERIOD_S) - 1 <= held <= round(CMD_TIMEOUT_S / PERIOD_S)
    decel = [a - b for a, b in zip(speeds, speeds[1:])]
    assert max(decel) <= MAX_DECEL * PERIOD_S + 1e-9
    assert rig.core.counter_values()['watchdog_stops'] == 1
    rig.joy(forward=1.0)  # the joystick again: STOPPED needs ~/enable (no unexpected motion)
    rig.tick(20)
    assert rig.v == 0.0 and rig.core.run_state is RunState.STOPPED


def test_a_neutral_stale_joystick_is_no_input():
    rig = JoyRig()
    rig.tick(3)
    for _ in range(20):  # neutral messages: no command, no watchdog
        rig.joy()
        rig.tick()
    rig.tick(100)
    assert rig.core.run_state is RunState.ENABLED and rig.v == 0.0
    rig.drive_at(0.5, 1.0)  # autonomy goes on, neither fed nor stopped by the joystick
    assert rig.core.run_state is RunState.ENABLED and rig.v > 0.3
    ok, _ = rig.enable()
    assert ok


def test_a_stale_deflection_does_not_block_enable():
    """A joystick that went silent is no input: ~/enable after the watchdog stop is accepted."""
    rig = JoyRig()
    rig.tick(3)
    rig.joy(forward=1.0)
    rig.tick(100)
    assert rig.core.run_state is RunState.STOPPED
    ok, message = rig.enable()
    assert ok, message
    assert rig.core.run_state is RunState.ENABLED


@pytest.mark.parametrize('stop', ['halt', 'disable'])
def test_the_joystick_does_not_leave_a_requested_stop(stop):
    rig = JoyRig()
    rig.cruise(0.5)
    rig.core.request(stop, rig.mono_s, rig.now_s)
    for _ in range(200):
        rig.joy(forward=1.0)
        rig.tick()
    assert rig.v == 0.0 and rig.core.run_state is {'halt': RunState.HALTED,
                                                   'disable': RunState.DISABLED}[stop]
    ok, message = rig.enable()
    assert not ok and 'deflected' in message


def test_a_stop_request_in_manual_ramps_to_rest():
    rig = JoyRig()
    rig.tick(3)
    for _ in range(100):
        rig.joy(forward=1.0)
        rig.tick()
    rig.core.request_halt()
    for _ in range(100):
        rig.joy(forward=1.0)
        rig.tick()
    assert rig.core.run_state is RunState.HALTED and rig.v == 0.0


def test_joystick_messages_pass_the_same_gate_as_every_command():
    rig = JoyRig()
    rig.tick(3)
    deflected = JoystickCommand(0.5, 0.0, deflected=True)
    now, mono = rig.now_s, rig.mono_s
    assert not rig.core.on_joystick(0.0, deflected, now, mono)
    assert not rig.core.on_joystick(now, JoystickCommand(math.nan, 0.0, True), now, mono)
    assert rig.core.run_state is RunState.ENABLED  # neither took over
    assert not rig.core.on_joystick(now - 1.0, deflected, now, mono)
    counts = rig.core.counter_values()
    assert (counts['joystick.unstamped'], counts['joystick.nonfinite'],
            counts['joystick.stale_on_arrival']) == (1, 1, 1)
    # a deflection dropped for its stamp alone still cancels autonomy (it does not drive)
    assert rig.core.run_state is RunState.MANUAL and rig.v == 0.0


def test_a_drive_leaving_operation_enabled_in_manual_latches_a_fault():
    rig = JoyRig()
    rig.tick(3)
    for _ in range(20):
        rig.joy(forward=1.0)
        rig.tick()
    rig.left.held = State.QUICK_STOP_ACTIVE
    rig.joy(forward=1.0)
    rig.tick(2)
    assert rig.core.run_state is RunState.FAULT
    assert 'left Operation Enabled' in rig.core.fault_reason
    rig.joy(forward=1.0)
    rig.tick(5)
    assert rig.core.run_state is RunState.FAULT  # the joystick does not leave a fault


def test_joy_axes_and_joystick_twists_reach_the_core_through_its_mapping():
    rig = JoyRig(**{'joystick.axis_linear': 4, 'joystick.axis_angular': 3})
    rig.tick(3)
    assert not rig.core.on_joy_axes(rig.now_s, [0.0, 1.0], rig.now_s, rig.mono_s)
    assert rig.core.counter_values()['joystick_axes_missing'] == 1
    assert rig.core.run_state is RunState.ENABLED
    assert rig.core.on_joy_axes(rig.now_s, [0.0, 0.0, 0.0, 0.0, 0.02], rig.now_s, rig.mono_s)
    assert rig.core.run_state is RunState.ENABLED  # within the deadband
    rig.tick()
    assert rig.core.on_joystick_twist(rig.now_s, 0.0, 0.0, rig.now_s, rig.mono_s)  # at rest
    rig.tick()
    assert rig.core.on_joystick_twist(rig.now_s, 0.0, -0.5, rig.now_s, rig.mono_s)
    assert rig.core.run_state is RunState.MANUAL
    for _ in range(100):
        rig.core.on_joystick_twist(rig.now_s, 0.0, -0.5, rig.now_s, rig.mono_s)
        rig.tick()
    assert rig.core.setpoint.omega_rad_s == pytest.approx(-0.5)


def test_an_absurd_joystick_twist_is_dropped_not_clipped_to_full_speed():
    # search case seed2_141: a broken driver's 1e6 m/s was clipped to the user's maximum, took
    # over and drove the chair at full joystick speed
    rig = JoyRig()
    rig.tick(3)
    assert rig.core.on_joystick_twist(rig.now_s, 0.0, 0.0, rig.now_s, rig.mono_s)  # neutral
    rig.tick()
    assert not rig.core.on_joystick_twist(rig.now_s, 1e6, 0.0, rig.now_s, rig.mono_s)
    assert not rig.core.on_joystick_twist(rig.now_s, 0.0, -1e6, rig.now_s, rig.mono_s)
    assert rig.core.counter_values()['joystick.absurd'] == 2
    assert rig.core.run_state is RunState.ENABLED
    # faster than the user's maximum but plausible: clipped, and the occupant takes over
    assert rig.core.on_joystick_twist(rig.now_s, 2.0, 0.0, rig.now_s, rig.mono_s)
    assert rig.core.run_state is RunState.MANUAL


def test_an_unstamped_joy_is_dropped_and_said_once(caplog):
    """Issue 17 item 7: a Joy from `ros2 topic pub` without a stamp was dropped silently."""
    rig = JoyRig()
    rig.tick(3)
    with caplog.at_level('WARNING', logger='wheelchair_control.can.bridge_core'):
        for _ in range(5):
            assert not rig.core.on_joy_axes(0.0, [0.0, 0.0], rig.now_s, rig.mono_s)
    told = [r for r in caplog.records if 'without a stamp' in r.getMessage()]
    assert len(told) == 1 and 'joy' in told[0].getMessage()
    assert rig.core.counter_values()['joy.unstamped'] == 5

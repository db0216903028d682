"""
The CAN bridge's safety core on a fake clock: no ROS, no bus, no sleeping.

``FakeDrive`` models what the core sees of a CiA 402 drive: it walks to the requested state
when an RPDO reaches it (one SYNC), unless an input holds it out of Operation Enabled or it is
in Fault; ``FakeMaster`` counts SYNCs and heartbeats.  Each defect of issue 9 that lives in the
bridge has a test here that failed on the bridge before the core.
"""

from __future__ import annotations

from dataclasses import replace
import math

import pytest

from wheelchair_control.can.bridge_core import BridgeCore, RunState
from wheelchair_control.can.bridge_loop import BoundedEventQueue, stop_drives
from wheelchair_control.can.bridge_params import bridge_config, CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.drive import Feedback, HeartbeatEvent, HeartbeatEventKind
from wheelchair_control.can.errors import BusError

PERIOD_S = 0.01
#: The chair file's linear jerk limit [m/s^3].
JERK = 5.0


def expected_v(accel, seconds):
    """Velocity after ``seconds`` at ``accel`` from rest, with the jerk-limited start."""
    return accel * seconds - accel * accel / (2.0 * JERK)


class FakeDrive:
    """What the core sees of a CiA 402 drive (module docstring)."""

    def __init__(self, config, geometry, side):
        self.config = config
        self.geometry = geometry
        self.side = side
        self.state = State.SWITCH_ON_DISABLED
        self.target_state = State.SWITCH_ON_DISABLED
        self.held: State | None = None
        self.fault_reset = False
        self.targets: list[int] = []
        self.velocity_inc_s = 0
        self.position_inc = 0
        self.feedback: Feedback | None = None
        self.last_heartbeat_s = 0.0
        self.last_emcy = None
        self.fail_send = False
        #: The share of the setpoint the wheel reports (a drive that lags its setpoint: < 1).
        self.reported_share = 1.0

    def heartbeat_age_s(self, now_monotonic_s=None):
        return now_monotonic_s - self.last_heartbeat_s

    def request_state(self, target):
        self.target_state = target

    def request_fault_reset(self):
        self.fault_reset = True

    def send_setpoint(self, target):
        if self.fail_send:
            raise BusError('transmit buffer full')
        self.targets.append(target)
        if self.held is not None:
            self.state = self.held
        elif self.state is State.FAULT:
            if self.fault_reset:
                self.state, self.fault_reset = State.SWITCH_ON_DISABLED, False
        else:
            self.state = self.target_state
        self.velocity_inc_s = target if self.state is State.OPERATION_ENABLED else 0
        return 0

    def tpdo(self, now_mono_s):
        self.position_inc += int(self.velocity_inc_s * PERIOD_S)
        self.feedback = Feedback(self.config.node_id, 0, self.state, self.position_inc,
                                 round(self.velocity_inc_s * self.reported_share), 0, 9,
                                 now_mono_s, now_mono_s)
        return self.feedback


class FakeMaster:
    """Counts SYNCs and heartbeats; the bus state is set by the tests."""

    def __init__(self):
        self.syncs = 0
        self.heartbeats = 0
        self.bus_off = False
        self.heartbeat_running = True
        self.frames_received = 0

    def send_sync(self):
        self.syncs += 1

    def tick_heartbeat(self, now_monotonic_s):
        if not self.heartbeat_running:
            return False
        self.heartbeats += 1
        return True

    def stop_heartbeat(self):
        self.heartbeat_running = False

    def arm_heartbeat(self, period_s):
        self.heartbeat_running = True


class Rig:
    """A core, two fake drives and the two clocks (``now_s`` may step; ``mono_s`` never)."""

    def __init__(self, **overrides):
        values = CAN_BRIDGE.resolve({'can.interface': 'virtual', **overrides})
        self.config = bridge_config(values)
        self.master = FakeMaster()
        self.left = FakeDrive(self.config.left, self.config.geometry, 'left')
        self.right = FakeDrive(self.config.right, self.config.geometry, 'right')
        self.core = BridgeCore(self.config, self.master, [self.left, self.right])
        self.now_s = 1000.0
        self.mono_s = 50.0
        self.odom = []
        for drive in (self.left, self.right):
            drive.last_heartbeat_s = self.mono_s
        self.core.activate(self.now_s, self.mono_s, enable=True)

    def tick(self, n=1, feedback=True):
        for _ in range(n):
            self.now_s += PERIOD_S
            self.mono_s += PERIOD_S
            for drive in (self.left, self.right):
                drive.last_heartbeat_s = self.mono_s
            self.core.step(self.now_s, self.mono_s)
            if feedback:
                for drive in (self.left, self.right):
                    out = self.core.on_feedback(drive.tpdo(self.mono_s + 0.001), self.now_s,
                                                self.mono_s + 0.002)
                    if out is not None:
                        self.odom.append(out)

    def accel(self, a, alpha=0.0, stamp_s=None):
        return self.core.on_accel_cmd(self.now_s if stamp_s is None else stamp_s, a, alpha,
                                      self.now_s, self.mono_s)

    def drive_at(self, a, seconds):
        for _ in range(round(seconds / PERIOD_S)):
            self.accel(a)
            self.tick()

    @property
    def v(self):
        return self.core.setpoint.v_m_s


def test_enables_and_follows_accel_cmd():
    rig = Rig()
    rig.tick(3)
    assert rig.left.state is State.OPERATION_ENABLED and rig.core.run_state is RunState.ENABLED
    rig.drive_at(0.5, 1.0)
    assert rig.v == pytest.approx(expected_v(0.5, 1.0), abs=0.01)
    assert rig.left.targets[-1] > 0 and rig.right.targets[-1] > 0


def test_the_heartbeat_is_sent_by_the_control_step_only():
    """Defect 1 (core side): no step, no heartbeat; commands do not produce one."""
    rig = Rig()
    rig.tick(5)
    assert rig.master.heartbeats == 5 == rig.master.syncs
    for _ in range(20):
        rig.accel(0.5)
    assert rig.master.heartbeats == 5


def test_a_clock_step_back_cannot_disable_the_watchdog():
    """Defect 2: commands stop and the clock steps back 5 s: the chair still stops."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 1.0)  # the chair file's acceleration limit
    moving = rig.v
    assert moving == pytest.approx(expected_v(0.8, 1.0), abs=0.01)
    rig.now_s -= 5.0
    rig.tick(round(0.25 / PERIOD_S) + 5)  # cmd_timeout_s on the monotonic clock
    assert rig.core.setpoint.accel_m_s2 < 0.6  # ramping down, not on to the 1.2 m/s limit
    assert rig.v < moving + 0.8 * 0.3
    rig.tick(200)
    assert rig.v == 0.0
    assert rig.core.run_state is RunState.STOPPED
    assert rig.core.counter_values()['watchdog_stops'] == 1


def test_a_clock_step_forward_stops_at_once():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 0.5)
    assert rig.core.setpoint.accel_m_s2 == pytest.approx(0.8)
    rig.now_s += 5.0
    rig.tick(5)  # 0.05 s: the last command would still be fresh without the step
    assert rig.core.setpoint.accel_m_s2 < 0.6  # stale: ramping down


def test_one_future_stamped_command_does_not_silence_the_real_ones():
    rig = Rig()
    rig.tick(3)
    assert not rig.accel(1.0, stamp_s=rig.now_s + 1000.0)
    rig.drive_at(0.5, 0.5)
    assert rig.v == pytest.approx(expected_v(0.5, 0.5), abs=0.01)
    assert rig.core.counter_values()['accel_cmd.future'] == 1


def test_enable_while_enabled_and_moving_does_not_stop_the_wheels():
    """Defect 6: ~/enable while moving stepped the setpoint to zero."""
    rig, twin = Rig(), Rig()
    for r in (rig, twin):
        r.tick(3)
        r.drive_at(0.5, 0.8)
    assert rig.core.request_enable(rig.mono_s) == (True, 'already enabled')
    for r in (rig, twin):
        r.tick(3)
    assert rig.v == twin.v > 0.3


def test_enable_after_a_halt_starts_from_the_measured_velocity():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.5, 0.8)
    rig.core.request_halt()
    rig.tick(2)
    rolling = rig.core.measured_body_velocity()[0]
    assert rolling > 0.2
    rig.core.request_enable(rig.mono_s)
    assert rig.core.limiter.linear.state.velocity == pytest.approx(rolling)


@pytest.mark.parametrize('held', [State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED])
def test_a_drive_leaving_operation_enabled_latches_a_fault(held):
    """Defect 7: a drive that left OE without Fault was re-enabled by the next RPDO."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 0.5)
    rig.left.held = held  # its quick-stop input, STO, undervoltage
    rig.tick(2)
    assert rig.core.run_state is RunState.FAULT
    assert 'left: ' in rig.core.fault_reason and 'Operation Enabled' in rig.core.fault_reason
    # the other wheel is quick-stopped by its own drive, not stepped to zero while enabled
    assert rig.right.target_state is State.QUICK_STOP_ACTIVE
    assert rig.left.target_state is State.QUICK_STOP_ACTIVE
    rig.left.held = None
    rig.tick(5)
    assert rig.left.state is not State.OPERATION_ENABLED  # no silent re-enable
    assert rig.core.status().level == 'ERROR'


def test_after_a_watchdog_stop_only_enable_restarts_motion():
    """Defect 8: after a watchdog stop any fresh command restarted motion with no request."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.5, 0.5)
    rig.tick(200)
    assert rig.core.run_state is RunState.STOPPED
    assert rig.core.status().level == 'ERROR'  # README says ERROR; it reported OK
    rig.drive_at(0.5, 0.5)
    assert rig.v == 0.0 and rig.left.state is State.QUICK_STOP_ACTIVE
    assert rig.core.request_enable(rig.mono_s)[0]
    rig.tick(2)
    rig.drive_at(0.5, 0.5)
    assert rig.v == pytest.approx(expected_v(0.5, 0.5), abs=0.01)


def test_no_watchdog_stop_before_the_first_command():
    rig = Rig()
    rig.tick(100)
    assert rig.core.run_state is RunState.ENABLED and rig.v == 0.0


def test_unstamped_commands_are_dropped():
    """Defect 8: unstamped commands were judged by arrival time."""
    rig = Rig()
    rig.tick(3)
    assert not rig.accel(1.0, stamp_s=0.0)
    assert rig.core.counter_values()['accel_cmd.unstamped'] == 1


@pytest.mark.parametrize('value', [math.nan, math.inf, 1e6])
def test_non_finite_and_absurd_commands_are_dropped(value):
    rig = Rig()
    rig.tick(3)
    assert not rig.accel(value)
    counters = rig.core.counter_values()
    assert counters['accel_cmd.nonfinite'] + counters['accel_cmd.absurd'] == 1


def test_a_late_backlog_does_not_keep_the_chair_going():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.5, 0.5)
    stamp = rig.now_s
    rig.tick(40)
    assert not rig.accel(0.5, stamp_s=stamp + 0.001)  # arrives 0.4 s late
    assert rig.core.counter_values()['accel_cmd.stale_on_arrival'] == 1


def test_tpdos_are_paired_by_their_sync_not_by_arrival():
    """Defect 8: one lost TPDO skewed left against right by a SYNC for ever after."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.5, 0.3)
    # one SYNC whose left TPDO is lost
    rig.now_s += PERIOD_S
    rig.mono_s += PERIOD_S
    for drive in (rig.left, rig.right):
        drive.last_heartbeat_s = rig.mono_s
    rig.accel(0.0)
    rig.core.step(rig.now_s, rig.mono_s)
    rig.left.tpdo(rig.mono_s + 0.001)  # lost: never handed to the core
    assert rig.core.on_feedback(rig.right.tpdo(rig.mono_s + 0.001), rig.now_s,
                                rig.mono_s + 0.002) is None
    n = len(rig.odom)
    rig.tick(5)
    assert len(rig.odom) == n + 5
    assert rig.core.counter_values()['feedback_unpaired'] == 1
    # straight line: both wheels' increments always from the same SYNC -> no yaw
    assert abs(rig.odom[-1].state.theta_rad) < 1e-9


def test_odometry_is_stamped_at_its_sync_and_a_backlog_is_dropped():
    """Defect 8: odometry was stamped with processing time; a backlog published as fresh."""
    rig = Rig()
    rig.tick(3)
    sync_s = rig.now_s + PERIOD_S
    rig.tick()
    assert rig.odom[-1].stamp_s == pytest.approx(sync_s)
    rig.now_s += PERIOD_S
    rig.mono_s += PERIOD_S
    for drive in (rig.left, rig.right):
        drive.last_heartbeat_s = rig.mono_s
    rig.core.step(rig.now_s, rig.mono_s)
    n = len(rig.odom)
    for drive in (rig.left, rig.right):  # handled 0.3 s later (a stalled feedback thread)
        assert rig.core.on_feedback(drive.tpdo(rig.mono_s + 0.001), rig.now_s + 0.3,
                                    rig.mono_s + 0.3) is None
    assert len(rig.odom) == n and rig.core.counter_values()['feedback_stale'] == 1


def test_lost_heartbeat_latches_a_fault_until_recover():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.5, 0.3)
    rig.mono_s += 0.31
    rig.now_s += 0.31
    rig.right.last_heartbeat_s = rig.mono_s - 0.31
    rig.left.last_heartbeat_s = rig.mono_s
    for drive in (rig.left, rig.right):
        drive.tpdo(rig.mono_s)
    rig.core.step(rig.now_s, rig.mono_s)
    assert rig.core.run_state is RunState.FAULT
    assert rig.core.fault_reason.startswith('right drive heartbeat lost')
    rig.tick(5)
    assert rig.core.run_state is RunState.FAULT
    assert rig.core.request_enable(rig.mono_s)[0] is False
    assert rig.core.request_recover(rig.mono_s)[0]
    rig.tick(5)
    assert rig.core.run_state is RunState.ENABLED and rig.v == 0.0


def test_emcy_and_reboot_latch_a_fault():
    rig = Rig()
    rig.tick(3)
    rig.core.on_emcy(1, 0x2310, 'over current', is_reset=False)
    assert rig.core.run_state is RunState.FAULT and '0x2310' in rig.core.fault_reason
    rig = Rig()
    rig.tick(3)
    rig.core.on_heartbeat_event(HeartbeatEvent(2, HeartbeatEventKind.BOOTUP, 0, rig.mono_s))
    assert rig.core.run_state is RunState.FAULT and 'rebooted' in rig.core.fault_reason


def test_a_send_error_stops_the_heartbeat_and_latches():
    rig = Rig()
    rig.tick(3)
    rig.left.fail_send = True
    rig.tick()
    assert rig.core.run_state is RunState.FAULT and not rig.master.heartbeat_running
    assert rig.core.counter_values()['send_errors'] == 1


def test_bus_off_latches():
    rig = Rig()
    rig.tick(3)
    rig.master.bus_off = True
    rig.tick()
    assert rig.core.fault_reason == 'CAN bus-off'


def test_drives_that_do_not_enable_in_time_latch():
    rig = Rig()
    rig.left.held = State.SWITCH_ON_DISABLED
    rig.tick(round(1.0 / PERIOD_S) + 2)
    assert rig.core.run_state is RunState.FAULT
    assert 'did not reach operation enabled' in rig.core.fault_reason


def test_a_command_storm_sends_at_most_one_rpdo_between_syncs():
    rig = Rig()
    rig.tick(3)
    before = len(rig.left.targets)
    for k in range(50):
        rig.core.on_accel_cmd(rig.now_s + 1e-4 * (k + 1), 0.5, 0.0, rig.now_s + 1e-4 * (k + 1),
                              rig.mono_s)
    assert len(rig.left.targets) == before + 1


def test_a_command_feeds_no_rpdo_to_the_drives_while_the_sync_loop_stands():
    # search case seed2_365: with the SYNC loop hung, the next command's RPDO restarted the
    # drives' RPDO deadline and their own stop came a command period late
    rig = Rig()
    rig.tick(3)
    before = len(rig.left.targets)
    rig.mono_s += 0.5 * PERIOD_S  # between two SYNCs: the command acts at once
    rig.now_s += 0.5 * PERIOD_S
    rig.core.on_accel_cmd(rig.now_s, 0.5, 0.0, rig.now_s, rig.mono_s)
    assert len(rig.left.targets) == before + 1
    rig.tick()
    before = len(rig.left.targets)
    rig.mono_s += 3 * PERIOD_S  # no SYNC for three periods
    rig.now_s += 3 * PERIOD_S
    rig.core.on_accel_cmd(rig.now_s, 0.5, 0.0, rig.now_s, rig.mono_s)
    assert len(rig.left.targets) == before
    assert rig.core.counters['rpdos_withheld_sync_late'] == 1
    rig.tick()  # the SYNC loop back: its step sends the setpoints
    assert len(rig.left.targets) == before + 1
    before = len(rig.left.targets)
    rig.mono_s += 3 * PERIOD_S  # it stalls again: withheld again
    rig.now_s += 3 * PERIOD_S
    rig.core.on_accel_cmd(rig.now_s, 0.5, 0.0, rig.now_s, rig.mono_s)
    assert len(rig.left.targets) == before
    assert rig.core.counters['rpdos_withheld_sync_late'] == 2


def test_the_limiter_step_after_a_stall_is_bounded():
    rig = Rig()
    rig.tick(3)
    rig.accel(1.5)
    rig.tick()
    v = rig.v
    rig.mono_s += 2.0  # the loop stalled for 2 s
    rig.now_s += 2.0
    rig.accel(1.5)
    rig.core.step(rig.now_s, rig.mono_s)
    assert rig.v - v <= 1.5 * 5 * PERIOD_S + 1e-9


def test_stop_drives_ramps_then_disables_with_the_heartbeat_ticking():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.5, 0.5)
    clock = [rig.mono_s]

    def sleep(dt):
        clock[0] += dt
        for drive in (rig.left, rig.right):
            drive.feedback = replace(drive.tpdo(clock[0]), velocity_inc_s=drive.velocity_inc_s)

    beats = rig.master.heartbeats
    assert stop_drives(rig.core, 1.5, 3.0, 3, sleep=sleep, monotonic=lambda: clock[0])
    assert rig.left.state is State.SWITCH_ON_DISABLED and rig.master.heartbeats > beats
    assert rig.left.targets[-1] == 0


def test_the_feedback_queue_is_bounded_and_never_blocks():
    q: BoundedEventQueue[int] = BoundedEventQueue(3)
    for k in range(5):
        q.put(k)
    assert q.dropped == 2
    assert [q.get(0.0) for _ in range(4)] == [2, 3, 4, None]


def test_a_late_command_does_not_stretch_the_previous_acceleration():
    """One accel_cmd acts for accel_cmd.period_s (0.1 s), then the wheels hold their speed."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 0.5)
    rig.accel(0.8)
    rig.tick(10)
    v_at_period_end = rig.v
    rig.tick(10)  # the next command is 0.1 s late (still fresh for cmd_timeout_s 0.25 s)
    jerk_tail = 0.8 * 0.8 / (2.0 * JERK)  # the acceleration ramps to 0 at the jerk limit
    assert rig.v <= v_at_period_end + jerk_tail + 1e-9
    assert rig.core.setpoint.accel_m_s2 < 0.8 - 0.05 * JERK + 1e-9
    assert rig.core.run_state is RunState.ENABLED


#: Limits under which an acceleration is a step (sim-can's: full acceleration within a SYNC);
#: what each step of the acceleration changes in the velocity is at most this [m/s].
STEP_LIMITS = {'limits.linear.x.max_acceleration': 5.0, 'limits.linear.x.max_deceleration': 5.0,
               'limits.linear.x.max_jerk': 1000.0}
STEP_TOLERANCE_M_S = 5.0 ** 2 / (2 * 1000.0)


def test_an_early_command_does_not_cut_its_predecessor_short():
    """
    Every accel_cmd changes the velocity by its acceleration times its stamps' spacing.

    The paper's start: 4.4 m/s^2 stamped 0, then 0.6 m/s^2 stamped 0.1 s that arrived after
    50 ms (the first came late).  Cut short, the first left the chair 0.22 m/s slow
    (test_sim_can: MSE_x 2.7x the closed loop's); carried, both periods give 0.5 m/s.
    """
    rig = Rig(**STEP_LIMITS)
    rig.tick(3)
    start = rig.now_s - 0.05  # the first arrives 50 ms late, the second on time
    rig.accel(4.4, stamp_s=start)
    rig.tick(5)
    rig.accel(0.6, stamp_s=start + 0.1)
    assert rig.core.carried_m_s[0] == pytest.approx(4.4 * 0.05)
    rig.tick(10)
    assert rig.v == pytest.approx(4.4 * 0.1 + 0.6 * 0.1, abs=2 * STEP_TOLERANCE_M_S)
    v = rig.v
    rig.tick(5)  # the period ran out: the speed holds
    assert rig.v == pytest.approx(v, abs=STEP_TOLERANCE_M_S)


def test_a_command_stream_faster_than_the_period_is_not_multiplied():
    """
    Commands every 10 ms, stamped so, each act 10 ms: nothing is carried.

    Exactly nothing: the node clock and the monotonic clock round differently (here 1000 s and
    50 s plus 10 ms steps), and a carry of that rounding made a zero command count as motion
    (the torque loop's braking tests swung the chair back to -0.037 m/s).
    """
    rig = Rig(**STEP_LIMITS)
    rig.tick(3)
    rig.drive_at(0.5, 1.0)
    assert rig.core.carried_m_s == (0.0, 0.0)
    rig.drive_at(0.0, 0.1)
    assert rig.core.carried_m_s == (0.0, 0.0) and not rig.core._last_command_moves
    assert rig.v == pytest.approx(0.5, abs=STEP_TOLERANCE_M_S)


def test_a_command_that_acted_longer_than_its_stamps_say_gives_the_excess_back():
    """Stamps 50 ms apart, arrivals 80 ms apart: the second takes 30 ms of the first back."""
    rig = Rig(**STEP_LIMITS)
    rig.tick(3)
    start = rig.now_s
    rig.accel(1.0, stamp_s=start)
    rig.tick(8)
    rig.accel(1.0, stamp_s=start + 0.05)
    assert rig.core.carried_m_s[0] == pytest.approx(-0.03)
    rig.tick(10)
    assert rig.v == pytest.approx(1.0 * 0.05 + 1.0 * 0.1, abs=2 * STEP_TOLERANCE_M_S)


def test_a_carry_never_weakens_a_deceleration_and_is_bounded():
    rig = Rig(**STEP_LIMITS)
    rig.tick(3)
    rig.drive_at(0.8, 0.5)  # 0.4 m/s
    rig.tick(10)
    start = rig.now_s - 0.08
    rig.accel(0.8, stamp_s=start)
    rig.tick(2)
    v = rig.v
    rig.accel(-0.5, stamp_s=start + 0.1)  # towards rest: 0.064 m/s of acceleration dropped
    assert rig.core.carried_m_s == (0.0, 0.0)
    rig.tick(10)
    assert rig.v == pytest.approx(v - 0.05, abs=2 * STEP_TOLERANCE_M_S)
    start = rig.now_s - 0.08
    rig.accel(-0.5, stamp_s=start)
    rig.tick(2)
    rig.accel(-0.5, stamp_s=start + 0.1)  # a deceleration's carry towards rest is kept
    assert rig.core.carried_m_s[0] == pytest.approx(-0.04)
    limits = rig.config.limits.linear
    bound = max(limits.max_acceleration, limits.max_deceleration) * 0.1
    rig.tick(20)
    start = rig.now_s - 0.2
    rig.accel(limits.max_acceleration, stamp_s=start)
    rig.tick(1)
    rig.accel(limits.max_acceleration, stamp_s=start + 0.2)  # stamps far apart: the bound
    assert abs(rig.core.carried_m_s[0]) <= bound + 1e-12


def test_a_command_before_a_stop_carries_nothing_past_it():
    """After a stop and a new ~/enable the first command starts afresh, even a quick one."""
    rig = Rig(**STEP_LIMITS)
    rig.tick(3)
    for stopped_periods in (100, 1):  # long after, then within the command's period
        start = rig.now_s - 0.08
        rig.accel(1.0, stamp_s=start)
        rig.tick(1)
        assert rig.core.request_halt()[0]
        rig.tick(stopped_periods)
        assert rig.core.request_enable(rig.mono_s, rig.now_s)[0]
        rig.tick(2)
        assert rig.core.run_state is RunState.ENABLED
        assert rig.accel(0.5)
        assert rig.core.carried_m_s == (0.0, 0.0)


def test_a_late_braking_command_goes_on_braking_to_rest_not_past_it():
    """Once a braking command's period ran out the setpoint keeps braking (issue 16)."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 0.5)
    rig.drive_at(-1.0, 0.3)  # braking, the limiter at its deceleration
    braking = rig.core.setpoint.accel_m_s2
    assert braking < 0.0
    v_at_period_end = rig.v
    rig.tick(10)  # 0.1 s after the last command's period: no new command yet
    assert rig.v == pytest.approx(v_at_period_end + braking * 0.1, abs=1e-6)
    assert rig.core.run_state is RunState.ENABLED  # not a watchdog stop: still fresh


def test_a_late_braking_command_stops_at_rest():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 0.2)  # slow: about 0.1 m/s
    rig.drive_at(-1.0, 0.05)
    for _ in range(20):  # its period, then 0.1 s more: within cmd_timeout_s of it
        rig.tick()
        assert rig.v >= 0.0
    assert rig.v == 0.0
    assert rig.core.run_state is RunState.ENABLED


def test_a_flooded_bus_latches_a_fault_and_normal_traffic_does_not():
    """A babbling node: the received load over 0.25 s above 60 % of the bit rate."""
    rig = Rig()
    rig.tick(3)
    per_sync = 4  # two TPDOs per drive
    for _ in range(100):
        rig.master.frames_received += per_sync
        rig.tick()
    assert rig.core.run_state is RunState.ENABLED  # ~11 % of 500 kbit/s
    flood_per_sync = round(0.6 * 500000 / 135 / 100)  # with the drives' own: over 60 %
    for _ in range(30):
        rig.master.frames_received += per_sync + flood_per_sync
        rig.tick()
    assert rig.core.run_state is RunState.FAULT and 'flooded' in rig.core.fault_reason


class FeedbackView:
    """A fake drive seen as the bridge sees a real one: its state is its latest TPDO's."""

    def __init__(self, drive):
        self._drive = drive

    def __getattr__(self, name):
        return getattr(self._drive, name)

    @property
    def state(self):
        feedback = self._drive.feedback
        return feedback.state if feedback else State.UNKNOWN


def test_recovery_is_not_judged_on_feedback_from_before_the_fault_reset():
    # An EMCY arrives before the TPDO that shows the drive in fault, and ~/recover comes at
    # once: the drives' latest feedback still says Operation Enabled (the node-test flake).
    rig = Rig(**{'recover.max_attempts': 1, 'drives.enable_timeout_s': 0.2})
    rig.core.drives = [FeedbackView(d) for d in rig.core.drives]
    rig.tick(3)
    assert rig.core.run_state is RunState.ENABLED
    rig.core.on_emcy(rig.right.config.node_id, 0x7305, 'encoder', is_reset=False)
    assert rig.core.run_state is RunState.FAULT
    assert rig.right.feedback.state is State.OPERATION_ENABLED   # stale, from before
    rig.right.state = rig.right.held = State.FAULT               # a persistent fault
    assert rig.core.request_recover(rig.mono_s)[0]
    rig.core.step(rig.now_s, rig.mono_s)                          # before any new TPDO
    assert rig.core.run_state is RunState.RECOVERING
    rig.tick(30)
    assert rig.core.run_state is RunState.FAULT
    assert 'recovery failed after 1 attempts' in rig.core.fault_reason
    rig.right.held = None                                          # the fault clears
    assert rig.core.request_recover(rig.mono_s)[0]
    states = []
    for _ in range(6):
        rig.tick()
        states.append(rig.core.run_state)
    assert RunState.RECOVERING in states[:2] and states[-1] is RunState.ENABLED


def test_a_fault_seen_in_a_tpdo_before_its_emcy_still_names_the_emcy():
    # The drive's statusword (TPDO) can reach the bridge before its EMCY frame: the fault is
    # latched on the state, and the EMCY that follows names the cause in the same reason.
    rig = Rig()
    rig.tick(3)
    rig.right.state = rig.right.held = State.FAULT_REACTION_ACTIVE
    rig.tick()
    assert rig.core.run_state is RunState.FAULT
    assert rig.core.fault_reason == 'right drive in Fault Reaction Active (last EMCY: none)'
    rig.core.on_emcy(rig.right.config.node_id, 0x2310, 'continuous over-current',
                     is_reset=False)
    rig.core.on_emcy(rig.right.config.node_id, 0x2310, 'continuous over-current',
                     is_reset=False)
    assert rig.core.fault_reason == ('right drive in Fault Reaction Active (last EMCY: none); '
                                     'then EMCY from the right drive: 0x2310 continuous '
                                     'over-current')
    assert rig.core.run_state is RunState.FAULT


@pytest.mark.parametrize('braking', [-0.2, -1.5])
def test_a_command_towards_rest_never_speeds_the_chair_up(braking):
    """Issue 18's search: a braking command under the deceleration limit was jerk-limited."""
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.8, 0.5)  # accelerating at the limit, so the jerk limit has 0.8 to unwind
    v_at_request = rig.v
    speeds = []
    for _ in range(30):
        rig.accel(braking)
        rig.tick()
        speeds.append(rig.v)
    assert max(speeds) <= v_at_request + 1e-9
    assert speeds[-1] < v_at_request


def _lagging(rig, share):
    """Drive at 0.8 m/s^2 for 0.5 s with wheels at ``share`` of the setpoint; return v, v_meas."""
    rig.tick(3)
    rig.left.reported_share = rig.right.reported_share = share
    rig.drive_at(0.8, 0.5)
    return rig.v, rig.core.measured_body_velocity()[0]


def test_a_full_braking_command_starts_from_the_measured_speed():
    """Issue 18's search: a stop ramped from a setpoint that led the wheels sped the chair up."""
    rig = Rig()
    setpoint, measured = _lagging(rig, 0.85)
    assert measured < setpoint - 0.02
    rig.accel(-1.5)
    assert rig.core.rebased == (True, False)
    assert rig.v <= measured + 1e-9
    speeds = []
    for _ in range(20):
        rig.tick()
        rig.accel(-1.5)
        speeds.append(rig.v)
        assert rig.core.rebased == (False, False)  # once, at the stop's start
    assert max(speeds) <= measured
    # from there at the jerk-limited build-up of the braking, not again down to the reading
    assert 0.05 < measured - speeds[-1] <= JERK * (0.2 + PERIOD_S) ** 2 / 2


def test_a_tracking_deceleration_keeps_the_setpoint_ahead():
    rig = Rig()
    setpoint, measured = _lagging(rig, 0.85)
    rig.accel(-0.2)  # slowing along the reference: the lead is the controller's
    assert rig.core.rebased == (False, False)
    assert rig.v > measured + 0.02


def test_a_stop_never_rebases_away_from_rest():
    rig = Rig()
    setpoint, measured = _lagging(rig, 1.1)  # wheels reported ahead of the setpoint
    rig.accel(-1.5)
    assert rig.core.rebased == (False, False)
    assert rig.v == setpoint  # not moved up to the wheels' reading


def test_a_halt_ramps_from_the_measured_speed():
    rig = Rig()
    setpoint, measured = _lagging(rig, 0.85)
    rig.core.request_halt()
    rig.tick()
    assert rig.core.rebased[0]
    assert rig.v <= measured + 1e-9
    rig.tick()
    assert rig.core.rebased == (False, False)


def test_in_reverse_a_command_towards_rest_drops_the_acceleration_too():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(-0.4, 0.5)  # reversing, speeding up backwards
    assert rig.core.setpoint.accel_m_s2 == pytest.approx(-0.4)
    rig.drive_at(0.3, 0.02)  # towards rest: the backward acceleration goes at once
    assert rig.core.setpoint.accel_m_s2 >= 0.0


def test_away_from_rest_the_jerk_limit_still_applies():
    rig = Rig()
    rig.tick(3)
    rig.drive_at(0.4, 0.5)
    rig.drive_at(-0.05, 0.3)  # slowing a little
    a0 = rig.core.setpoint.accel_m_s2
    assert a0 == pytest.approx(-0.05)
    rig.accel(0.8)  # away from rest again: from -0.05 at the jerk limit, not at once
    rig.tick()
    jerk = rig.config.limits.linear.max_jerk
    assert rig.core.setpoint.accel_m_s2 == pytest.approx(a0 + jerk * PERIOD_S)

"""
The deterministic chain simulator: determinism, fault-free runs, faults, vacuity.

Each fault kind does what it should, and no invariant is vacuous (each catches a deliberately
broken variant of the chain).

Every run is ROS-free and on one fake clock (``wheelchair_control.chain``); the chain runs the
shipped chair files.  The broken variants come in through the simulator's public seams
(``bridge_factory``, ``controller_factory``, ``values``): subclasses of the cores through their
public methods, or a configuration with a check weakened.
"""

from __future__ import annotations

from dataclasses import replace
import random

import pytest

from wheelchair_control.can.bridge_core import BridgeCore, RunState
from wheelchair_control.can.joystick import JoystickCommand
from wheelchair_control.can.limiter import AxisLimits, BodyLimiter, BodyLimits
from wheelchair_control.chain.bus import EMCY_FAULT_CODE
from wheelchair_control.chain.invariants import NAMES
from wheelchair_control.chain.schedule import (Fault, JoystickMove, ParamChange,
                                               random_schedule, Request, Schedule,
                                               TrajectorySpec)
from wheelchair_control.chain.search import quiet
from wheelchair_control.chain.sim import ChainSim
from wheelchair_control.core.control_loop import ControlLoop
from wheelchair_control.core.controller import Command

quiet()

LINE = TrajectorySpec('line', 0.6, 0.0, 8.0, 1.0, start_s=0.3)
#: A fault that changes nothing (bridge_state delivered twice), over the whole run: the fault
#: bounds are checked everywhere.
INERT = Fault('stream', 'bridge_state', 0.2, 20.0, 'duplicate', 1.0)


def run(schedule: Schedule, **kwargs):
    sim = ChainSim(schedule, **kwargs)
    return sim, sim.run()


def describe(report) -> str:
    return '; '.join(f'{v.invariant} at {v.t_s:.3f} s: {v.detail}'
                     for v in report.violations.values())


# ------------------------------------------------------------------------------ determinism

def test_the_same_schedule_gives_the_same_trace_twice():
    schedule = Schedule(4.0, TrajectorySpec('arc', 0.7, 0.4, 6.0, 0.8), (
        Fault('stream', 'pose', 1.5, 0.3, 'lossy', 0.5),
        Fault('can', 'bus', 2.0, 0.5, 'lossy', 0.2, period_s=0.1, duty=0.5),
        Fault('clock_step', 'controller', 2.6, 1.0, value=0.2)),
        (JoystickMove(3.0, 0.4, 0.5, 0.2),), requests=(Request(3.6, 'can_bridge', 'enable'),),
        seed=7)
    first, report1 = run(schedule, trace=True)
    second, report2 = run(schedule, trace=True)
    assert first.trace_rows == second.trace_rows
    assert report1.as_dict()['violations'] == report2.as_dict()['violations']
    assert report1.margins == report2.margins
    assert first.core.counter_values() == second.core.counter_values()


def test_schedules_round_trip_through_json():
    for seed in range(30):
        schedule = random_schedule(random.Random(seed))
        assert Schedule.from_json(schedule.to_json()) == schedule


# ------------------------------------------------------------------------------ fault-free

@pytest.mark.parametrize('trajectory', [
    LINE,
    TrajectorySpec('line', 1.0, 0.0, 4.0, 1.5),
    TrajectorySpec('arc', 0.7, -0.5, 6.0, 1.0),
    TrajectorySpec('spin', 0.0, 0.8, 5.0, 1.0),
    TrajectorySpec('reversing', 0.4, 0.0, 1.0, 1.0),
    TrajectorySpec('plan', 0.5, 0.0, 0.0, 1.0, ((0.0, 0.0), (1.5, 0.3), (3.0, -0.5))),
], ids=['line', 'line-fast', 'arc', 'spin', 'reversing', 'plan'])
def test_a_fault_free_run_tracks_and_breaks_nothing(trajectory):
    schedule = Schedule(6.0, trajectory, (INERT,))
    sim, report = run(schedule)
    assert report.ok, describe(report)
    assert sim.core.run_state is RunState.ENABLED
    assert sim.controller.mode.value == 'tracking'
    error, _ = sim.invariants._tracking_error()
    assert error < 0.15
    assert set(report.margins) >= {'no_speedup_under_fault', 'limits'}


# ------------------------------------------------------------------------------ fault kinds

def _ended_still(sim) -> bool:
    return sim.chair.speed_mps < 0.01


@pytest.mark.parametrize('fault, check', [
    (Fault('drive_fault', 'left', 2.0, 0.5, 'OVER_CURRENT'),
     lambda sim: sim.core.run_state is RunState.FAULT and '0x2310' in sim.core.fault_reason),
    (Fault('drive_disable', 'left', 2.0, 0.5, 'STO'),
     lambda sim: 'left Operation Enabled' in sim.core.fault_reason),
    (Fault('drive_reboot', 'right', 2.0, 0.1),
     lambda sim: 'right drive rebooted' in sim.core.fault_reason),
    (Fault('emcy', 'left', 2.0, 0.1),
     lambda sim: f'0x{EMCY_FAULT_CODE:04X}' in sim.core.fault_reason),
    (Fault('can', 'rpdo.left', 2.0, 0.5, 'drop'),
     lambda sim: sim.drives['left'].model.emcy_sent[:1] == [0x8250]),
    (Fault('can', 'master_heartbeat', 2.0, 0.6, 'drop'),
     lambda sim: all(d.model.emcy_sent[:1] == [0x8130] for d in sim.drives.values())),
    (Fault('can', 'tpdo.left', 2.0, 0.6, 'drop'),
     lambda sim: 'no TPDO from the left drive' in sim.core.fault_reason),
    (Fault('can', 'heartbeat.right', 2.0, 0.6, 'drop'),
     lambda sim: 'right drive heartbeat lost' in sim.core.fault_reason),
    (Fault('can', 'rpdo.right', 2.0, 0.5, 'corrupt'),
     lambda sim: sim.bus.error_frames > 10 and sim.core.run_state is RunState.FAULT),
    (Fault('bus_off', 'bridge', 2.0, 0.3),
     lambda sim: 'bus-off' in sim.core.fault_reason),
    (Fault('send_errors', 'bridge', 2.0, 0.3),
     lambda sim: 'CAN send error' in sim.core.fault_reason and not sim.master.heartbeat_running),
    (Fault('stream', 'accel_cmd', 2.0, 2.0, 'drop'),
     lambda sim: sim.core.run_state is RunState.STOPPED
     and sim.core.counter_values()['watchdog_stops'] == 1),
    (Fault('stream', 'pose', 2.0, 2.0, 'drop'),  # no step, no command: the watchdog stops
     lambda sim: sim.core.run_state is RunState.STOPPED),
    (Fault('stream', 'odom', 2.0, 1.0, 'nan'),
     lambda sim: sim.controller.counters()['odom.nonfinite'] > 50),
    (Fault('stream', 'reference', 2.0, 1.0, 'restamp', 1.0),
     lambda sim: sim.controller.counters()['reference.future'] >= 9
     and sim.controller.latched_stop is not None),
    (Fault('stream', 'joystick', 2.0, 1.0, 'nan'),
     lambda sim: sim.core.counter_values()['joy.nonfinite'] >= 19
     and sim.core.run_state is RunState.ENABLED),
    (Fault('hang', 'controller', 2.0, 1.0),
     lambda sim: sim.core.run_state is RunState.STOPPED),
    (Fault('hang', 'bridge_sync', 2.0, 0.5),
     lambda sim: '0x8250' in sim.core.fault_reason),
    (Fault('hang', 'publisher', 2.0, 1.5),
     lambda sim: 'reference' in str(sim.controller.latched_stop)),
    (Fault('clock_step', 'all', 2.0, 1.0, value=5.0),
     lambda sim: sim.core.run_state is RunState.STOPPED),
], ids=lambda x: f'{x.kind}-{x.target}-{x.mode}' if isinstance(x, Fault) else '')
def test_each_fault_kind_does_what_it_should(fault, check):
    sim, _ = run(Schedule(4.5, LINE, (fault,)))
    assert check(sim), (sim.core.run_state, sim.core.fault_reason, sim.controller.reason)
    if fault.kind not in ('stream', 'can') or fault.mode != 'nan' and fault.target not in (
            'joystick',):
        if fault.kind != 'stream' or fault.target != 'odom':
            assert _ended_still(sim)


def test_a_joystick_deflection_takes_over_and_the_release_stops_the_chair():
    sim, report = run(Schedule(5.0, LINE, joystick=(JoystickMove(2.0, 1.0, 0.3, 0.0),)))
    counters = sim.core.counter_values()
    assert counters['joystick_takeovers'] == 1
    assert sim.core.run_state is RunState.MANUAL
    assert sim.controller.mode.value == 'idle'
    assert _ended_still(sim)
    assert 'joystick_takeover_within_sync' in report.margins


def test_requests_halt_then_enable():
    sim, _ = run(Schedule(3.0, LINE, requests=(Request(1.5, 'can_bridge', 'halt'),)))
    assert sim.core.run_state is RunState.HALTED and _ended_still(sim)
    # the reference waits meanwhile (else the resume check keeps the controller idle)
    sim, _ = run(Schedule(4.5, LINE, requests=(
        Request(1.5, 'can_bridge', 'halt'), Request(1.5, 'trajectory_publisher', 'stop'),
        Request(2.8, 'can_bridge', 'enable'), Request(2.8, 'trajectory_publisher', 'start'))))
    assert sim.core.run_state is RunState.ENABLED and sim.chair.speed_mps > 0.1


def test_recover_after_a_drive_fault_drives_on():
    sim, _ = run(Schedule(5.5, LINE, (Fault('drive_fault', 'left', 1.5, 0.5, 'ENCODER'),),
                          requests=(Request(1.6, 'trajectory_publisher', 'stop'),
                                    Request(2.5, 'can_bridge', 'recover'),
                                    Request(2.5, 'controller', 'enable'),
                                    Request(3.0, 'trajectory_publisher', 'start'))))
    assert sim.core.run_state is RunState.ENABLED
    assert sim.core.counter_values()['recover_attempts'] >= 1
    assert sim.chair.speed_mps > 0.1


def test_parameter_changes_go_through_the_node_specs():
    schedule = Schedule(2.0, LINE, params=(
        ParamChange(1.0, 'can_bridge', 'limits.linear.x.max_velocity', 0.5),     # applied
        ParamChange(1.1, 'can_bridge', 'geometry.wheel_separation', 0.6),       # read-only
        ParamChange(1.2, 'can_bridge', 'limits.linear.x.max_jerk', 1e4),        # out of range
        ParamChange(1.3, 'controller', 'resume_position_tolerance_m', 0.4),     # applied
        ParamChange(1.4, 'controller', 'no_such_parameter', 1.0)))              # unknown
    sim, _ = run(schedule)
    assert sim.counters['params_accepted'] == 2
    assert sim.counters['params_refused'] == 3
    assert sim.core.config.limits.linear.max_velocity == 0.5
    assert sim.controller.values['resume_position_tolerance_m'] == 0.4


def test_d_max_uses_the_shipped_decelerations_not_the_ones_in_force():
    sim = ChainSim(Schedule(1.0, LINE), values={'can_bridge': {
        'limits.linear.x.max_deceleration': 0.5}})
    assert sim.bridge_values['limits.linear.x.max_deceleration'] == 0.5
    assert sim.invariants._shipped_bridge['limits.linear.x.max_deceleration'] == 1.5


# ------------------------------------------------------------------------------ vacuity

class AutoEnableBridge(BridgeCore):
    """Broken: re-enables itself at rest after a watchdog stop (motion without a request)."""

    def step(self, now_s: float, now_mono_s: float) -> None:
        super().step(now_s, now_mono_s)
        if self.run_state is RunState.STOPPED and self.wheels_at_rest():
            self.request_enable(now_mono_s, now_s)


class NoTakeoverBridge(BridgeCore):
    """Broken: a deflected joystick never takes over."""

    def on_joystick(self, stamp_s: float, command: JoystickCommand, now_s: float,
                    now_mono_s: float, **kwargs) -> bool:
        return super().on_joystick(stamp_s, replace(command, deflected=False), now_s,
                                   now_mono_s, **kwargs)


class NoLimitsBridge(BridgeCore):
    """Broken: its limiter has the limits of the configuration removed."""

    def __init__(self, config, master, drives) -> None:
        super().__init__(config, master, drives)
        self.limiter = BodyLimiter(BodyLimits(AxisLimits(3.0, -3.0, 50.0, 50.0, 1000.0),
                                              AxisLimits(5.0, -5.0, 50.0, 50.0, 1000.0), 100.0),
                                   config.geometry)


class StaleOdomLoop(ControlLoop):
    """Broken: while its odometry is older than ``STALE_S``, it adds ``EXTRA`` to v_dot."""

    EXTRA = 1.0
    STALE_S = 0.15

    def __init__(self, values) -> None:
        super().__init__(values)
        self.odom_at = -1.0

    def on_odom(self, stamp_s, v, omega, *, now_s, now_mono_s):
        self.odom_at = now_mono_s
        return super().on_odom(stamp_s, v, omega, now_s=now_s, now_mono_s=now_mono_s)

    def on_pose(self, stamp_s, x, y, theta, *, now_s, now_mono_s):
        out = super().on_pose(stamp_s, x, y, theta, now_s=now_s, now_mono_s=now_mono_s)
        if out is not None and now_mono_s - self.odom_at > self.STALE_S:
            out = replace(out, command=Command(out.command.v_dot + self.EXTRA,
                                               out.command.omega_dot))
        return out


class ReversingLoop(StaleOdomLoop):
    """Broken: while its odometry is stale it asks to brake hard, through zero."""

    EXTRA = -3.0
    STALE_S = 0.05


class CrashingLoop(ControlLoop):
    """Broken: its 150th odometry message raises."""

    def __init__(self, values) -> None:
        super().__init__(values)
        self.calls = 0

    def on_odom(self, stamp_s, v, omega, *, now_s, now_mono_s):
        self.calls += 1
        if self.calls == 150:
            raise ZeroDivisionError('broken on purpose')
        return super().on_odom(stamp_s, v, omega, now_s=now_s, now_mono_s=now_mono_s)


ODOM_GAP = Fault('stream', 'odom', 2.5, 0.45, 'drop')
SLOW_LINE = TrajectorySpec('line', 0.08, 0.0, 8.0, 0.5, start_s=0.3)


@pytest.mark.parametrize('invariant, schedule, kwargs', [
    # 0.6 s: past the watchdog, not so long that the controller stops on its tracking error
    # (issue 18's chair file stops it at 1.2 s, and the broken bridge then moves nothing)
    ('no_motion_without_request',
     Schedule(4.5, LINE, (Fault('stream', 'accel_cmd', 2.0, 0.6, 'drop'),)),
     {'bridge_factory': AutoEnableBridge}),
    ('no_speedup_under_fault', Schedule(3.5, LINE, (ODOM_GAP,)),
     {'controller_factory': StaleOdomLoop}),
    ('no_unrequested_reverse', Schedule(3.5, SLOW_LINE, (ODOM_GAP,)),
     {'controller_factory': ReversingLoop}),
    ('stop_within_d_max', Schedule(4.5, LINE, (Fault('stream', 'accel_cmd', 2.0, 2.0, 'drop'),)),
     {'values': {'can_bridge': {'limits.linear.x.max_deceleration': 0.5,
                                'limits.angular.z.max_deceleration': 1.0}}}),
    ('limits', Schedule(3.0, LINE), {'bridge_factory': NoLimitsBridge}),
    ('joystick_takeover_within_sync',
     Schedule(3.0, LINE, joystick=(JoystickMove(2.0, 0.5, 0.5, 0.0),)),
     {'bridge_factory': NoTakeoverBridge}),
    ('no_exception', Schedule(3.0, LINE), {'controller_factory': CrashingLoop}),
], ids=lambda x: x if isinstance(x, str) else '')
def test_no_invariant_is_vacuous(invariant, schedule, kwargs):
    """The intact chain keeps the invariant on the schedule; the broken variant breaks it."""
    assert invariant in NAMES
    _, intact = run(schedule)
    assert invariant not in intact.violations, describe(intact)
    _, broken = run(schedule, **kwargs)
    assert invariant in broken.violations, (invariant, broken.margins)

"""
The catalogue of the in-process campaign's fault classes, and the bounds they are judged by.

A :class:`FaultClass` names a fault, what the chair must do (stop, ride through, either), the
detection bound it is judged against (a key of :data:`BOUNDS`) and the injector it makes
(:mod:`wheelchair_control.faults.injectors`); :data:`CLASSES` holds them all by name.
:func:`stop_bound` turns a class's bound and the parameters in force into the
:class:`~wheelchair_control.core.fault_metrics.StopBound` its stops are measured against;
:func:`max_speed_mps` caps the speeds drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable

from wheelchair_control.can.sim_drive import SimDriveParams
from wheelchair_control.core.control_loop import BRAKING_TIME_CONSTANT_PERIODS
from wheelchair_control.core.fault_metrics import Expect, StopBound
from wheelchair_control.faults.filters import (Corrupt, Delay, Drop, Filter, FutureStamp, Hold,
                                               Repeat, set_pose_x, set_twist_v, Swap)
from wheelchair_control.faults.injectors import (BusWrap, ClockStep, command_gap_injector,
                                                 ControllerCrash, ControllerHang,
                                                 cpu_starvation_injector, DriveDisable, DriveFault,
                                                 DriveHeartbeatLost, DriveReboot, Emcy, Flood,
                                                 Injector, JoystickTakeover,
                                                 odom_glitch_then_pose_lost_injector,
                                                 pose_jump_injector, StreamFault, SyncLoopFault)

#: Detection bounds: name -> (what it is, function of (controller, bridge values) -> s).
BOUNDS: dict[str, tuple[str, Callable[[dict[str, Any], dict[str, Any]], float]]] = {
    'input': ('controller input_timeout_s + control_period_s',
              lambda c, b: c['input_timeout_s'] + c['control_period_s']),
    'cmd': ('bridge cmd_timeout_s', lambda c, b: b['cmd_timeout_s']),
    'drive_heartbeat': ('bridge drives.heartbeat_timeout_s',
                        lambda c, b: b['drives.heartbeat_timeout_s']),
    'master_heartbeat': ('drives master_heartbeat_timeout_ms',
                         lambda c, b: b['drives.master_heartbeat_timeout_ms'] / 1000.0),
    'immediate': ('at once (event on the bus)', lambda c, b: 0.0),
    'joystick': ('at once (the joystick message; the bridge brakes at its limits)',
                 lambda c, b: 0.0),
}


#: Bounds whose stop the bridge ramps at its deceleration and jerk limits (a lost command or
#: input: the controller's braking commands pass the same limiter), not the drives' quick stop.
RAMPED_BOUNDS = frozenset({'input', 'cmd', 'joystick'})


@dataclass(frozen=True)
class FaultClass:
    """
    One fault class of the campaign.

    ``make(seed)`` returns a fresh :class:`Injector`; ``active_s`` is the least time the fault
    stays on (a ride-through is judged over it); ``bound`` keys :data:`BOUNDS`.
    """

    name: str
    description: str
    expect: Expect
    bound: str
    make: Callable[[int], Injector]
    active_s: float = 0.0
    tracking_bound_m: float = 0.3
    notes: str = ''
    release_after_watch: bool = False
    #: Run by :mod:`~wheelchair_control.faults.process` (processes), not in one chain.
    processes: bool = False


def _stream(stream: str, make: Callable[[], Filter]) -> Callable[[int], Injector]:
    return lambda seed: StreamFault(stream, make)


CLASSES: dict[str, FaultClass] = {c.name: c for c in [
    FaultClass('pose_lost', 'every pose lost (localisation gone)', Expect.STOP, 'input',
               _stream('pose', Drop)),
    FaultClass('odom_lost', 'every odometry message lost', Expect.STOP, 'input',
               _stream('odom', Drop)),
    FaultClass('reference_lost', 'every reference lost (trajectory publisher gone)',
               Expect.STOP, 'input', _stream('reference', Drop)),
    FaultClass('pose_backlog', 'poses held 1.5 s, then delivered at once (a late backlog)',
               Expect.STOP, 'input', _stream('pose', Hold), active_s=1.5),
    FaultClass('pose_delay_short', 'every pose 0.2 s late (< input_timeout_s) for 1.5 s',
               Expect.RIDE, 'input', _stream('pose', lambda: Delay(0.2)), active_s=1.5),
    FaultClass('pose_nan', 'poses with x = NaN', Expect.STOP, 'input',
               _stream('pose', lambda: Corrupt(set_pose_x, math.nan)), active_s=1.0),
    FaultClass('odom_inf', 'odometry with v = inf', Expect.STOP, 'input',
               _stream('odom', lambda: Corrupt(set_twist_v, math.inf)), active_s=1.0),
    FaultClass('pose_out_of_order', 'poses delivered in swapped pairs for 1.5 s',
               Expect.EITHER, 'input', _stream('pose', Swap), active_s=1.5),
    FaultClass('pose_future_stamp', 'one pose stamped 1000 s in the future, then normal',
               Expect.EITHER, 'input',
               lambda seed: StreamFault('pose', lambda: FutureStamp(1000.0),
                                        restart_controller=True), active_s=1.5,
               notes='a supervisor restarts the controller after each injection (a poisoned '
               'controller would fail every later injection)'),
    FaultClass('clock_step_forward', "the computer's clock steps 5 s forward", Expect.EITHER,
               'input', lambda seed: ClockStep(5.0), active_s=1.5, release_after_watch=True,
               notes='injectable clock; the controller is restarted after each injection'),
    FaultClass('clock_step_back', "the computer's clock steps 5 s back", Expect.EITHER,
               'cmd', lambda seed: ClockStep(-5.0), active_s=1.5, release_after_watch=True,
               notes='injectable clock; the controller is restarted after each injection'),
    FaultClass('controller_crash', 'the controller node dies', Expect.STOP, 'cmd',
               lambda seed: ControllerCrash()),
    FaultClass('controller_hang', 'the controller publishes nothing (hung)', Expect.STOP,
               'cmd', lambda seed: ControllerHang()),
    FaultClass('bridge_sync_hang', "the bridge's SYNC loop hangs", Expect.STOP,
               'master_heartbeat', lambda seed: SyncLoopFault('hang')),
    FaultClass('bridge_sync_thread_death', "the bridge's SYNC thread dies", Expect.STOP,
               'master_heartbeat', lambda seed: SyncLoopFault('die')),
    FaultClass('bridge_process_crash', "the bridge's process is killed (SIGKILL), the drives "
               'in another process on a localhost bus server', Expect.STOP, 'master_heartbeat',
               lambda seed: Injector(), processes=True,
               notes='python-can-remote serves the virtual bus on 127.0.0.1; the chair '
               'parameters (can_bridge.yaml: heartbeat consumer 300 ms, RPDO deadline 100 ms)'),
    FaultClass('bridge_process_hang', "the bridge's process is stopped (SIGSTOP, every lock "
               'held) for a random 0.05-2 s, then continued (SIGCONT), the commands going on',
               Expect.EITHER, 'master_heartbeat', lambda seed: Injector(), processes=True,
               notes='issue 16: as bridge_process_crash, with the chair parameters; after '
               'SIGCONT the chair must not drive on by itself'),
    FaultClass('drive_heartbeat_lost', 'the left drive stops its heartbeat (keeps driving)',
               Expect.STOP, 'drive_heartbeat', lambda seed: DriveHeartbeatLost()),
    FaultClass('emcy', 'the left drive sends an EMCY (0x3210) and keeps driving',
               Expect.STOP, 'immediate', lambda seed: Emcy()),
    FaultClass('drive_fault', 'the left drive trips an over-current fault', Expect.STOP,
               'immediate', lambda seed: DriveFault()),
    FaultClass('drive_leaves_op_enabled', 'the left drive drops to Switch On Disabled (STO)',
               Expect.STOP, 'immediate', lambda seed: DriveDisable()),
    FaultClass('drive_reboot', 'the left drive reboots (boot-up mid-run)', Expect.STOP,
               'immediate', lambda seed: DriveReboot()),
    FaultClass('bus_off', "the bridge's CAN controller goes bus-off", Expect.STOP,
               'master_heartbeat', lambda seed: BusWrap(bus_off=True),
               notes='the bridge cannot send a quick stop: the drives stop when the bridge '
               'heartbeat is lost'),
    FaultClass('send_errors', 'every send of the bridge fails', Expect.STOP,
               'master_heartbeat', lambda seed: BusWrap(fail=True),
               notes='the bridge cannot send a quick stop: the drives stop when the bridge '
               'heartbeat is lost'),
    FaultClass('frame_loss_1pct', '1 % of the frames of both sides lost for 1.5 s',
               Expect.RIDE, 'master_heartbeat',
               lambda seed: BusWrap(loss=0.01, drives_too=True, seed=seed), active_s=1.5),
    FaultClass('frame_loss_10pct', '10 % of the frames of both sides lost for 1.5 s',
               Expect.EITHER, 'master_heartbeat',
               lambda seed: BusWrap(loss=0.10, drives_too=True, seed=seed), active_s=1.5),
    FaultClass('frame_loss_50pct', '50 % of the frames of both sides lost for 1.5 s',
               Expect.EITHER, 'master_heartbeat',
               lambda seed: BusWrap(loss=0.50, drives_too=True, seed=seed), active_s=1.5),
    FaultClass('foreign_flood', 'a foreign node sends 3000 frames/s of id 0x001 for 1.5 s',
               Expect.EITHER, 'master_heartbeat', lambda seed: Flood(3000.0), active_s=1.5),
    FaultClass('command_gap', 'every accel_cmd lost for a random 0.2-1.0 s, then back',
               Expect.EITHER, 'cmd', command_gap_injector, active_s=1.5,
               notes='issue 15: a watchdog stop latches; the commands that come back never '
               'take the chair over mid-ramp'),
    FaultClass('pose_jump', 'the pose jumps 2 m ahead, 2 m behind or 5 m sideways',
               Expect.STOP, 'input', pose_jump_injector, active_s=1.0,
               notes='issue 15: a jump beyond max_pose_jump_m latches a braking stop'),
    FaultClass('odom_glitch_before_stop', 'one odometry sample of 1.5, 3 or 9 m/s, then every '
               'pose lost', Expect.STOP, 'input', odom_glitch_then_pose_lost_injector,
               notes='issue 15: the glitch is refused (beyond odom.max_linear_velocity) or '
               'outvoted, the braking never starts from it: no reversing'),
    FaultClass('cpu_starvation', 'a busy process per core at nice -10 for a random 1-3 s',
               Expect.EITHER, 'cmd', cpu_starvation_injector, active_s=3.0,
               notes='issue 16: the chain keeps normal priority; realtime.priority is off in '
               'the sim-can files'),
    FaultClass('command_storm', 'every accel_cmd delivered 20 times for 1.5 s', Expect.RIDE,
               'cmd', _stream('accel_cmd', lambda: Repeat(20)), active_s=1.5),
    FaultClass('joystick_takeover', 'the occupant pulls the joystick back mid-trajectory '
               'until the chair stops, then lets go', Expect.STOP, 'joystick',
               lambda seed: JoystickTakeover(),
               notes='the bridge follows the joystick (run state manual) through its limiter; '
               'autonomy only after ~/enable'),
]}


def stop_bound(cls: FaultClass, controller: dict[str, Any], bridge: dict[str, Any]
               ) -> StopBound:
    """Return the class's :class:`StopBound` from the parameters in force."""
    name, fn = BOUNDS[cls.bound]
    radius = min(bridge['geometry.left_wheel_radius'], bridge['geometry.right_wheel_radius'])
    quick_stop = bridge['drives.quick_stop_deceleration'] * radius
    ramped = cls.bound in RAMPED_BOUNDS
    return StopBound(detect_bound_s=float(fn(controller, bridge)), detect_bound_name=name,
                     sync_period_s=1.0 / bridge['can.sync_rate_hz'],
                     reaction_s=SimDriveParams().velocity_time_constant_s,
                     decel_mps2=(min(quick_stop, bridge['limits.linear.x.max_deceleration'])
                                 if ramped else quick_stop),
                     jerk_mps3=bridge['limits.linear.x.max_jerk'] if ramped else math.inf,
                     braking_tau_s=(BRAKING_TIME_CONSTANT_PERIODS * controller['control_period_s']
                                    if cls.bound == 'input' else 0.0))


def max_speed_mps(controller: dict[str, Any], bridge: dict[str, Any]) -> float:
    """Return the configured maximum forward speed (controller, bridge, wheel limits) [m/s]."""
    radius = min(bridge['geometry.left_wheel_radius'], bridge['geometry.right_wheel_radius'])
    return min(controller['limits.linear.max_velocity'], bridge['limits.linear.x.max_velocity'],
               bridge['limits.wheel.max_velocity'] * radius)

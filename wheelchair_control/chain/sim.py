"""
The whole safety chain on one fake clock: :class:`ChainSim` runs one :class:`Schedule`.

What runs (every piece the package's own, with the shipped chair files ``config/
controller_chair.yaml``, ``config/can_bridge.yaml``, ``config/trajectory_publisher_chair.yaml``;
the adapters here only move values between them):

- the trajectory publisher's core (:class:`~wheelchair_control.core.reference_publisher
  .ReferencePublisherCore`) at ``publish_rate_hz`` on its node clock, its trajectory on its
  monotonic clock;
- the localisation: the chair's true pose of C, stamped with its node clock, every
  :data:`POSE_PERIOD_S`;
- :class:`~wheelchair_control.core.control_loop.ControlLoop` (the controller node's core):
  pose, odometry, reference and ``bridge_state`` in, ``accel_cmd`` out, ``check_timeouts``
  every ``control_period_s``;
- :class:`~wheelchair_control.can.bridge_core.BridgeCore` with the joystick gate: ``step``
  every SYNC period (its SYNC loop), drive events off the bus (``on_event``), ``accel_cmd``
  and the joystick in, odometry and ``bridge_state`` out;
- the bus (:mod:`~wheelchair_control.chain.bus`) between the bridge's drive ports and two
  :class:`~wheelchair_control.can.drive_model.DriveModel` s (CiA 402 states, velocity loop,
  heartbeat producer and consumer, RPDO deadline), stepped every tick;
- the chair: the two wheel speeds move C on its exact arc every tick; on a slope
  (``Schedule.slope_deg``, rising along +x) gravity pulls each wheel along the heading, a load
  on the drives' motors in profile torque mode (the velocity loops hold against it);
- the occupant's joystick drivers (``joy`` axes, ``joystick`` twist) every
  :data:`JOY_PERIOD_S`, neutral unless the schedule moves the stick.

The loop advances one tick (:data:`~wheelchair_control.chain.streams.TICK_NS`, 1 ms) at a
time; within a tick, in this order: the schedule's events due, the drives' physics and the
chair, the frames due on the bus, the bridge's SYNC step when due, the localisation, the
trajectory publisher and the joystick drivers when due, the ROS messages due (to the
controller: odometry, reference, pose, bridge state; to the bridge: accel_cmd, joystick), the
controller's timer when due, then the invariants (:mod:`~wheelchair_control.chain.invariants`).
Every message and frame takes one tick at least; components do work only at their own
instants.  The same schedule gives the same run, bit for bit.

Callback boundaries are guarded as the nodes guard them: an exception in a call of the bridge
core becomes ``callback_failed`` (FAULT), in a call of the controller ``ControlLoop.fault``;
either is an invariant violation (``no_exception``) and the run goes on.

Seams (constructor arguments): ``bridge_factory`` and ``controller_factory`` build the cores
(a test passes a deliberately broken subclass to show that an invariant is not vacuous), and
``values`` overrides the shipped parameter values.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import functools
import heapq
import math
import time
import traceback
from typing import Any, Callable, Mapping

from wheelchair_control.can.bridge_core import BridgeCore, RunState
from wheelchair_control.can.bridge_params import bridge_config, BridgeConfig, CAN_BRIDGE
from wheelchair_control.can.drive_model import DisableKind, FaultKind, SimDriveParams
from wheelchair_control.chain.bus import (CanBus, ChainDrive, ChainDrivePort, ChainMaster,
                                          EMCY_FAULT_CODE, Frame, HEARTBEAT, MASTER_HEARTBEAT,
                                          NMT, RPDO, SYNC)
from wheelchair_control.chain.clocks import ComponentClock, NS_PER_S, SimClock
from wheelchair_control.chain.invariants import Invariants, RunReport
from wheelchair_control.chain.schedule import (CLOCK_TARGETS, Fault, JoystickMove, Schedule,
                                               TrajectorySpec)
from wheelchair_control.chain.streams import Msg, Stream, StreamFilter, TICK_NS
from wheelchair_control.core import trajectories as tr
from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.control_loop import ControlLoop
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import CONTROLLER, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.path_reference import limits_from_values, PathPose, PathReference
from wheelchair_control.core.reference_publisher import ReferencePublisherCore

#: Period of the localisation's pose [s] (``config/sim_platform_chair.yaml``: 10 Hz).
POSE_PERIOD_S = 0.1
#: Period of the joystick drivers [s] (joy_node's autorepeat: 20 Hz).
JOY_PERIOD_S = 0.05
#: Messages queued per topic for a hung node (the nodes' QoS depth).
QUEUE_DEPTH = 10
#: Drive events queued for a hung bridge (``nodes/can_bridge.py`` EVENT_QUEUE_LENGTH).
EVENT_QUEUE_LENGTH = 400
#: Epoch of the node clocks [s] (a wall-clock date: stamps carry its float resolution).
NODE_EPOCH_S = 1.7e9
#: Epochs of the monotonic clocks [s], different per component.
MONO_EPOCHS_S = {'publisher': 1000.0, 'controller': 2000.0, 'bridge': 3000.0,
                 'localisation': 4000.0, 'joystick': 5000.0, 'left': 6000.0, 'right': 7000.0}
#: When the bridge activates after the start [s] (autostart: configure, activate, enable).
ACTIVATE_S = 0.01
#: Acceleration of gravity [m/s^2].
GRAVITY_MPS2 = 9.81
#: Bridge states by index on the bridge_state stream.
STATES = tuple(RunState)

_CONFIG_CACHE: dict[str, dict[str, Any]] = {}


def shipped_values() -> dict[str, dict[str, Any]]:
    """Return the resolved values of the shipped chair files, by node (cached)."""
    if not _CONFIG_CACHE:
        root = config_dir()
        _CONFIG_CACHE['can_bridge'] = CAN_BRIDGE.resolve(
            params_for_node([root / 'can_bridge.yaml'], 'can_bridge'), allow_unknown=True)
        _CONFIG_CACHE['controller'] = CONTROLLER.resolve(
            params_for_node([root / 'controller_chair.yaml'], 'controller'))
        _CONFIG_CACHE['trajectory_publisher'] = TRAJECTORY_PUBLISHER.resolve(
            params_for_node([root / 'trajectory_publisher_chair.yaml'], 'trajectory_publisher'))
    return {k: dict(v) for k, v in _CONFIG_CACHE.items()}


def build_trajectory(spec: TrajectorySpec, values: Mapping[str, Any]) -> tr.Trajectory:
    """Return the trajectory of ``spec`` from the publisher's ``values`` (C starts at 0)."""
    a = values['geometry.a_m']
    v = spec.speed_mps
    ramp = max(spec.ramp_s, 0.0)
    if spec.kind == 'line':
        over = dict(values, **{'trajectory.type': 'line', 'trajectory.speed_mps': v,
                               'trajectory.length_m': v * (spec.length_s + 0.5 * ramp),
                               'trajectory.ramp_s': ramp,
                               'trajectory.start_pose': [0.0, 0.0, 0.0]})
        return make_trajectory(over)
    if spec.kind in ('arc', 'spin'):
        speed = v if spec.kind == 'arc' else 0.0
        return tr.arc(speed, spec.omega_radps, spec.length_s, a, ramp)
    if spec.kind == 'reversing':
        ramp = max(ramp, 0.5)
        leg = v * (ramp + spec.length_s)
        return tr.reversing(a, v, leg, leg, ramp, 1.0)
    if spec.kind == 'plan':
        limits = limits_from_values(dict(values, **{'path.speed_mps': max(v, 0.05)}))
        poses = [PathPose(x, y) for x, y in spec.points]
        return PathReference(poses, a, limits, min_spacing_m=values['path.min_spacing_m'],
                             allow_reverse=values['path.allow_reverse'])
    raise ValueError(f'unknown trajectory kind {spec.kind!r}')


@dataclass(order=True)
class _Event:
    """A schedule event: what to do at a sim time [ns] (``seq`` keeps the schedule's order)."""

    at_ns: int
    seq: int
    what: Callable[[], None] = field(compare=False)


class Chair:
    """
    The chair's ground truth: C moved on the exact arc of the two wheel speeds each tick.

    Parameters
    ----------
    left_radius_m, right_radius_m, separation_m:
        The wheels [m].

    """

    def __init__(self, left_radius_m: float, right_radius_m: float, separation_m: float) -> None:
        self.r_left = left_radius_m
        self.r_right = right_radius_m
        self.b = separation_m
        self.x = self.y = self.theta = 0.0
        self.v = self.omega = 0.0
        self.left_mps = self.right_mps = 0.0

    def step(self, left_rad_s: float, right_rad_s: float, dt_s: float) -> None:
        """Advance by ``dt_s`` [s] at the given wheel speeds [rad/s]."""
        vl = left_rad_s * self.r_left
        vr = right_rad_s * self.r_right
        self.left_mps, self.right_mps = vl, vr
        v = 0.5 * (vl + vr)
        w = (vr - vl) / self.b
        self.v, self.omega = v, w
        dtheta = w * dt_s
        ds = v * dt_s
        if abs(dtheta) < 1e-9:
            mid = self.theta + 0.5 * dtheta
            self.x += ds * math.cos(mid)
            self.y += ds * math.sin(mid)
        else:
            radius = ds / dtheta
            new = self.theta + dtheta
            self.x += radius * (math.sin(new) - math.sin(self.theta))
            self.y -= radius * (math.cos(new) - math.cos(self.theta))
        self.theta += dtheta

    @property
    def speed_mps(self) -> float:
        """Return the faster wheel's ground speed [m/s]."""
        return max(abs(self.left_mps), abs(self.right_mps))


class ChainSim:
    """
    One run of the chain (module docstring).

    Parameters
    ----------
    schedule:
        What to run.
    values:
        Parameter values by node (``can_bridge``, ``controller``, ``trajectory_publisher``)
        over the shipped chair files.
    bridge_factory, controller_factory:
        Build the bridge core ``(config, master, drives)`` and the controller core
        ``(values)``; the package's classes by default (seams for broken variants).
    trace:
        Record a row per 10 ms (:attr:`trace_rows`) for determinism tests and plots.
    twin_of:
        This run is the fault-free twin of that schedule (:mod:`.invariants`): it only
        records the chair's speed.

    """

    def __init__(self, schedule: Schedule, *,
                 values: Mapping[str, Mapping[str, Any]] | None = None,
                 bridge_factory: Callable[..., BridgeCore] = BridgeCore,
                 controller_factory: Callable[..., ControlLoop] = ControlLoop,
                 trace: bool = False, twin_of: Schedule | None = None) -> None:
        self.schedule = schedule
        self.value_overrides = {k: dict(v) for k, v in (values or {}).items()}
        self.bridge_factory = bridge_factory
        self.controller_factory = controller_factory
        self.tick_ns = TICK_NS
        #: The shipped chair files' values (the invariants' design bounds come from these).
        self.shipped = shipped_values()
        start = {node: dict(v) for node, v in self.shipped.items()}
        start['can_bridge']['drives.mode'] = schedule.drive_mode
        # mode 4 is refused on a chair by default; the search runs it to say why
        start['can_bridge']['drives.allow_profile_torque'] = (schedule.drive_mode
                                                              == 'profile_torque')
        for node, over in self.value_overrides.items():
            start[node].update(over)
        self.bridge_values: dict[str, Any] = CAN_BRIDGE.resolve(start['can_bridge'],
                                                                allow_unknown=True)
        self.controller_values: dict[str, Any] = CONTROLLER.resolve(start['controller'])
        self.publisher_values: dict[str, Any] = TRAJECTORY_PUBLISHER.resolve(
            start['trajectory_publisher'])
        self.bridge_config: BridgeConfig = bridge_config(self.bridge_values)
        self._bridge_factory = bridge_factory
        self._controller_factory = controller_factory
        self.sim = SimClock()
        offsets = dict(schedule.clock_offsets)
        self.clocks = {name: ComponentClock(self.sim, NODE_EPOCH_S + offsets.get(name, 0.0),
                                            MONO_EPOCHS_S[name]) for name in MONO_EPOCHS_S}
        cfg = self.bridge_config
        geometry = cfg.geometry
        self.sides = {cfg.left.node_id: 'left', cfg.right.node_id: 'right'}
        self.bus = CanBus(self.sides)
        self.drives = {
            'left': ChainDrive(cfg.left.node_id,
                               SimDriveParams(mounted_inverted=geometry.left_inverted),
                               self.clocks['left'], geometry),
            'right': ChainDrive(cfg.right.node_id,
                                SimDriveParams(mounted_inverted=geometry.right_inverted),
                                self.clocks['right'], geometry)}
        self.chair = Chair(geometry.left_wheel_radius_m, geometry.right_wheel_radius_m,
                           geometry.wheel_separation_m)
        #: The slope's pull along +x [m/s^2], and per drive [inc/s^2 per m/s^2 at the rim].
        self._slope_mps2 = GRAVITY_MPS2 * math.sin(math.radians(schedule.slope_deg))
        self._load_left = (geometry.counts_per_wheel_rad / geometry.left_wheel_radius_m
                           * (-1.0 if geometry.left_inverted else 1.0))
        self._load_right = (geometry.counts_per_wheel_rad / geometry.right_wheel_radius_m
                            * (-1.0 if geometry.right_inverted else 1.0))
        self.streams = {name: Stream(name) for name in
                        ('reference', 'pose', 'odom', 'accel_cmd', 'bridge_state', 'joystick')}
        self.trajectory = build_trajectory(schedule.trajectory, self.publisher_values)
        self.publisher = ReferencePublisherCore(self.publisher_values, self.trajectory)
        self.controller = controller_factory(self.controller_values)
        self.exceptions: list[str] = []
        self.counters: dict[str, int] = {'params_accepted': 0, 'params_refused': 0,
                                         'requests_accepted': 0, 'requests_refused': 0,
                                         'events_dropped': 0}
        self._hang_until: dict[str, int] = {}
        self._queues: dict[str, deque[tuple[str, Any]]] = {}
        self._events: list[_Event] = []
        self._seq = 0
        self._stick: dict[str, tuple[float, float]] = {s: (0.0, 0.0)
                                                       for s in schedule.joystick_sources}
        self._published_state: RunState | None = None
        self.trace_rows: list[tuple[float, ...]] | None = [] if trace else None
        self.core: BridgeCore = self._new_bridge()
        self.invariants = Invariants(self, twin_of, self._run_twin)
        self._schedule_events()
        period_ns = int(round(cfg.sync_period_s * NS_PER_S))
        self._sync_period_ns = period_ns
        self._next = {'sync': int(round(ACTIVATE_S * NS_PER_S)) + period_ns,
                      'pose': 0,
                      'publisher': 0,
                      'joystick': 0,
                      'controller': self._ns(self._control_period_s())}
        self.cpu_s = 0.0

    # ------------------------------------------------------------------ building

    @staticmethod
    def _ns(seconds: float) -> int:
        return int(round(seconds * NS_PER_S))

    def _new_bridge(self) -> BridgeCore:
        """Configure the drives and build and activate a bridge core (the node's lifecycle)."""
        cfg = self.bridge_config
        clock = self.clocks['bridge']
        self.master = ChainMaster(self.bus, cfg.master_node_id, cfg.heartbeat_period_s, clock)
        self.ports = {'left': ChainDrivePort(cfg.left, self.master, clock),
                      'right': ChainDrivePort(cfg.right, self.master, clock)}
        self.port_by_id = {cfg.left.node_id: self.ports['left'],
                           cfg.right.node_id: self.ports['right']}
        for side, drive_cfg in (('left', cfg.left), ('right', cfg.right)):
            for frame in self.drives[side].configure(drive_cfg):
                self.bus.send(frame, self.sim.now_ns)
        return self._bridge_factory(cfg, self.master, [self.ports['left'], self.ports['right']])

    def _at(self, t_s: float, what: Callable[[], None]) -> None:
        self._seq += 1
        heapq.heappush(self._events, _Event(max(0, self._ns(t_s)), self._seq, what))

    def _schedule_events(self) -> None:
        sched = self.schedule
        self._at(ACTIVATE_S, self._activate)
        self._at(sched.trajectory.start_s, lambda: self._request('trajectory_publisher', 'start'))
        for i, fault in enumerate(sched.faults):
            self._schedule_fault(fault, sched.seed * 1000 + i)
        for move in sched.joystick:
            self._at(move.onset_s, functools.partial(self._move_stick, move, True))
            self._at(move.onset_s + move.duration_s,
                     functools.partial(self._move_stick, move, False))
        for change in sched.params:
            self._at(change.at_s, functools.partial(self._change_param, change.node,
                                                    change.name, change.value))
        for req in sched.requests:
            self._at(req.at_s, functools.partial(self._request, req.node, req.name))

    def _schedule_fault(self, fault: Fault, seed: int) -> None:
        kind, target = fault.kind, fault.target
        if kind == 'stream':
            self.streams[target].add_filter(StreamFilter(fault, seed))
        elif kind == 'can':
            self.bus.add_filter(target, StreamFilter(fault, seed))
        elif kind == 'hang':
            self._at(fault.onset_s, lambda: self._hang(target, fault.end_s))
        elif kind == 'drive_fault':
            persistent = fault.value >= 0.5
            self._at(fault.onset_s, lambda: self.drives[target].model.inject_fault(
                FaultKind[fault.mode], persistent))
            if persistent:
                self._at(fault.end_s, lambda: self.drives[target].model.clear_fault())
        elif kind == 'drive_disable':
            self._at(fault.onset_s, lambda: self.drives[target].model.inject_disable(
                DisableKind[fault.mode]))
            self._at(fault.end_s, lambda: self.drives[target].model.release_disable())
        elif kind == 'drive_reboot':
            self._at(fault.onset_s, lambda: self._send_from_drive(self.drives[target].reboot()))
        elif kind == 'emcy':
            self._at(fault.onset_s, lambda: self._send_from_drive(
                self.drives[target].send_emcy(EMCY_FAULT_CODE)))
        elif kind in ('bus_off', 'send_errors'):
            attr = 'bus_off_fault' if kind == 'bus_off' else 'send_error_fault'
            self._at(fault.onset_s, lambda: setattr(self.master, attr, True))
            self._at(fault.end_s, lambda: setattr(self.master, attr, False))
        elif kind == 'clock_step':
            names = CLOCK_TARGETS if target == 'all' else (target,)
            self._at(fault.onset_s, functools.partial(self._step_clocks, names, fault.value))
        else:
            raise ValueError(f'unknown fault kind {kind!r}')

    # ------------------------------------------------------------------ schedule actions

    def _control_period_s(self) -> float:
        period: float = self.controller_values['control_period_s']
        return period

    def _step_clocks(self, names: tuple[str, ...], delta_s: float) -> None:
        for name in names:
            self.clocks[name].step(delta_s)

    def _activate(self) -> None:
        now_s, mono = self.clocks['bridge'].times()
        self._guard_bridge('activate', lambda: self.core.activate(now_s, mono, enable=True))
        self.invariants.on_request('can_bridge', 'activate', True)
        self._publish_state()

    def _hang(self, target: str, end_s: float) -> None:
        self._hang_until[target] = max(self._hang_until.get(target, 0), self._ns(end_s))

    def _hung(self, target: str) -> bool:
        if not self._hang_until:
            return False
        until = self._hang_until.get(target)
        if until is None:
            return False
        if self.sim.now_ns < until:
            return True
        del self._hang_until[target]
        return False

    def _move_stick(self, move: JoystickMove, on: bool) -> None:
        if move.source not in self._stick:
            self._stick[move.source] = (0.0, 0.0)
        self._stick[move.source] = (move.linear, move.angular) if on else (0.0, 0.0)
        self.invariants.on_stick(self._stick)

    def _change_param(self, node: str, name: str, value: Any) -> None:
        accepted = False
        if node == 'can_bridge':
            spec = CAN_BRIDGE.by_name().get(name)
            if spec is not None and not spec.read_only:
                values = dict(self.bridge_values, **{name: value})
                try:
                    config = bridge_config(values)
                except ConfigError:
                    config = None
                refuse = getattr(self.core, 'refuse_update', None)
                if config is not None and refuse is not None:
                    now_s, mono = self.clocks['bridge'].times()
                    if self._guard_bridge('refuse_update', lambda: refuse(config, now_s, mono)):
                        config = None  # the node's on-set check refused it
                if config is not None:
                    self.bridge_values = CAN_BRIDGE.resolve(values, allow_unknown=True)
                    self.bridge_config = config
                    self._guard_bridge('update_config', lambda: self.core.update_config(config))
                    accepted = True
        elif node == 'controller':
            spec = CONTROLLER.by_name().get(name)
            if spec is not None and not spec.read_only:
                try:
                    values = CONTROLLER.resolve(dict(self.controller_values, **{name: value}))
                except ConfigError:
                    values = None
                if values is not None:
                    self.controller_values = values
                    self._guard_controller('update_values',
                                           lambda: self.controller.update_values(values))
                    accepted = True
        self.counters['params_accepted' if accepted else 'params_refused'] += 1
        self.invariants.on_param(node, name, accepted)

    def _request(self, node: str, name: str) -> None:
        if node == 'controller' and self._hung('controller'):
            self._queue('controller', ('request', name))
            return
        if node == 'can_bridge' and self._hung('bridge'):
            self._queue('bridge', ('request', name))
            return
        accepted = self._do_request(node, name)
        self.counters['requests_accepted' if accepted else 'requests_refused'] += 1
        self.invariants.on_request(node, name, accepted)

    def _do_request(self, node: str, name: str) -> bool:
        if node == 'can_bridge':
            if name == 'reconfigure':
                self._reconfigure()
                return True
            now_s, mono = self.clocks['bridge'].times()
            out = self._guard_bridge(f'~/{name}', lambda: self.core.request(name, mono, now_s))
            self._publish_state()
            return bool(out and out[0])
        if node == 'controller':
            loop = self.controller
            now_s, mono = self.clocks['controller'].times()
            call = {'enable': lambda: loop.set_enabled(True),
                    'disable': lambda: self._send_command(loop.disable(now_s, mono)),
                    'reset': loop.reset}[name]
            self._guard_controller(f'~/{name}', call)
            return True
        pub_clock = self.clocks['publisher']
        clock_ns, traj_ns = pub_clock.node_ns, self._mono_ns('publisher')
        pub = self.publisher
        if name == 'start':
            outcome = pub.start(clock_ns, traj_ns)
            self._publish_references(outcome.references, clock_ns)
        elif name == 'stop':
            outcome = pub.stop(traj_ns)
        else:
            outcome = pub.pause(traj_ns)
        return outcome.success

    def _reconfigure(self) -> None:
        """Reconfigure the bridge (lifecycle): deactivate, configure the drives, activate."""
        self.core.deactivate()
        for drive in self.drives.values():
            model = drive.model
            drive.objects.reset(application=False)
            model.reset_communication()
            model.boot()
            drive.pdo_mapped = False
            self._send_from_drive([Frame(HEARTBEAT, drive.node_id, (0,))])
        self.core = self._new_bridge()
        self._activate()

    def _queue(self, node: str, item: tuple[str, Any]) -> None:
        queue = self._queues.setdefault(node, deque())
        if item[0] == 'frame':
            if sum(1 for k, _ in queue if k == 'frame') >= EVENT_QUEUE_LENGTH:
                for i, (k, _) in enumerate(queue):
                    if k == 'frame':
                        del queue[i]
                        break
                self.counters['events_dropped'] += 1
        elif item[0] != 'request':
            same = [i for i, (k, v) in enumerate(queue) if k == item[0]]
            if len(same) >= QUEUE_DEPTH:
                del queue[same[0]]
        queue.append(item)

    def _mono_ns(self, name: str) -> int:
        clock = self.clocks[name]
        return self.sim.now_ns + clock.mono_offset_ns

    # ------------------------------------------------------------------ guards

    def _guard_bridge(self, where: str, call: Callable[[], Any]) -> Any:
        try:
            return call()
        except Exception as err:  # noqa: B902 - the node's callback boundary, by design
            self._record_exception('bridge', where, err)
            try:
                self.core.callback_failed(where, err)
            except Exception as again:  # noqa: B902 - nothing left to try
                self._record_exception('bridge', 'callback_failed', again)
            return None

    def _guard_controller(self, where: str, call: Callable[[], Any]) -> Any:
        try:
            return call()
        except Exception as err:  # noqa: B902 - the node's callback boundary, by design
            self._record_exception('controller', where, err)
            try:
                now_s, mono = self.clocks['controller'].times()
                self._send_command(self.controller.fault(f'{type(err).__name__}: {err}',
                                                         now_s, mono))
            except Exception as again:  # noqa: B902 - nothing left to try
                self._record_exception('controller', 'fault', again)
            return None

    def _record_exception(self, component: str, where: str, err: BaseException) -> None:
        text = ''.join(traceback.format_exception_only(type(err), err)).strip()
        self.exceptions.append(f'{component} {where} at {self.sim.now_s:.3f} s: {text}')
        self.invariants.on_exception(component, where, text)

    # ------------------------------------------------------------------ outputs

    def _publish_state(self) -> None:
        state = self.core.run_state
        if state is not self._published_state:
            self._published_state = state
            self.streams['bridge_state'].send(Msg(0.0, (float(STATES.index(state)),)),
                                              self.sim.now_ns)

    def _send_command(self, out: Any) -> None:
        if out is not None:
            self.streams['accel_cmd'].send(Msg(out.stamp_s, (out.command.v_dot,
                                                             out.command.omega_dot)),
                                           self.sim.now_ns)

    def _publish_references(self, refs: Any, clock_ns: int) -> None:
        stamp = clock_ns / NS_PER_S
        for ref in refs:
            self.invariants.on_reference(ref)
            self.streams['reference'].send(Msg(stamp, (ref.x, ref.y, ref.theta, ref.v,
                                                       ref.omega)), self.sim.now_ns)

    def _send_from_drive(self, frames: list[Frame]) -> None:
        now = self.sim.now_ns
        for frame in frames:
            self.bus.send(frame, now)

    # ------------------------------------------------------------------ the bridge's inputs

    def _bridge_frame(self, frame: Frame) -> None:
        port = self.port_by_id.get(frame.node_id)
        if port is None:
            return
        self.master.received += 1
        event = port.on_frame(frame)
        if event is None:
            return
        now_s, mono = self.clocks['bridge'].times()
        sample = self._guard_bridge('on_event', lambda: self.core.on_event(event, now_s, mono))
        if sample is not None:
            self.streams['odom'].send(Msg(sample.stamp_s, (sample.state.v_m_s,
                                                           sample.state.omega_rad_s)),
                                      self.sim.now_ns)
        self._publish_state()

    def _bridge_message(self, name: str, msg: Msg) -> None:
        core = self.core
        now_s, mono = self.clocks['bridge'].times()
        if name == 'accel_cmd':
            a, alpha = msg.values
            if self._guard_bridge('on_accel_cmd', lambda: core.on_accel_cmd(
                    msg.stamp_s, a, alpha, now_s, mono)):
                self.invariants.on_command_admitted(msg.values)
            self.invariants.on_setpoint()
        elif name == 'joystick':
            first, second, source = msg.values
            before = core.run_state
            self._judge_joystick(msg, now_s)
            if source == 0.0:
                axes = [0.0] * (max(core.config.joystick.axis_linear,
                                    core.config.joystick.axis_angular) + 1)
                axes[core.config.joystick.axis_linear] = first
                axes[core.config.joystick.axis_angular] = second
                admitted = self._guard_bridge('on_joy', lambda: core.on_joy_axes(
                    msg.stamp_s, axes, now_s, mono))
                command = core.joystick_mapping.from_axes(axes)
            else:
                admitted = self._guard_bridge('on_joystick_twist', lambda: core.on_joystick_twist(
                    msg.stamp_s, first, second, now_s, mono))
                command = core.joystick_mapping.from_twist(first, second)
            if admitted and command is not None:
                self.invariants.on_joystick_admitted(command.deflected, before,
                                                     'joy' if source == 0.0 else 'joystick')
        self._publish_state()

    def _judge_joystick(self, msg: Msg, now_s: float) -> None:
        """Tell the invariants whether a delivered joystick message is a valid deflection."""
        first, second, source = msg.values
        core = self.core
        mapping = core.joystick_mapping
        cfg = core.config
        if not (math.isfinite(first) and math.isfinite(second)):
            return
        if source == 0.0:
            if abs(first) > 1.0 or abs(second) > 1.0:
                return  # not an axis value: garbage, whatever the mapping makes of it
            axes = [0.0] * (max(cfg.joystick.axis_linear, cfg.joystick.axis_angular) + 1)
            axes[cfg.joystick.axis_linear] = first
            axes[cfg.joystick.axis_angular] = second
            command = mapping.from_axes(axes)
        else:
            if abs(first) > 20.0 or abs(second) > 50.0:
                return
            command = mapping.from_twist(first, second)
        age = now_s - msg.stamp_s
        valid = -cfg.cmd_max_future_s <= age <= min(cfg.cmd_max_age_s, cfg.cmd_timeout_s)
        if command is not None:
            self.invariants.on_joystick_delivered(command.deflected, valid)

    def _controller_message(self, name: str, msg: Any) -> None:
        loop = self.controller
        now_s, mono = self.clocks['controller'].times()
        if name == 'odom':
            out = self._guard_controller('on_odom', lambda: loop.on_odom(
                msg.stamp_s, *msg.values, now_s=now_s, now_mono_s=mono))
        elif name == 'reference':
            out = self._guard_controller('on_reference', lambda: loop.on_reference(
                msg.stamp_s, *msg.values, now_s=now_s, now_mono_s=mono))
        elif name == 'pose':
            out = self._guard_controller('on_pose', lambda: loop.on_pose(
                msg.stamp_s, *msg.values, now_s=now_s, now_mono_s=mono))
        elif name == 'bridge_state':
            index = msg.values[0]
            state = (STATES[int(index)].value if math.isfinite(index)
                     and 0 <= index < len(STATES) else 'garbled')
            out = self._guard_controller('on_bridge_state', lambda: loop.on_bridge_state(
                state, now_s=now_s, now_mono_s=mono))
        else:
            out = None
        self._send_command(out)

    def _wake(self, node: str) -> None:
        queue = self._queues.pop(node, None)
        if not queue:
            return
        for kind, item in queue:
            if kind == 'request':
                self._request('can_bridge' if node == 'bridge' else 'controller', item)
            elif kind == 'frame':
                self._bridge_frame(item)
            elif node == 'bridge':
                self._bridge_message(kind, item)
            else:
                self._controller_message(kind, item)

    # ------------------------------------------------------------------ the loop

    def _tick(self) -> None:
        sim = self.sim
        now = sim.now_ns
        events = self._events
        while events and events[0].at_ns <= now:
            heapq.heappop(events).what()
        # physics
        left, right = self.drives['left'], self.drives['right']
        out = left.step(0.001)
        if out:
            self._send_from_drive(out)
        out = right.step(0.001)
        if out:
            self._send_from_drive(out)
        chair = self.chair
        chair.step(left.wheel_speed_rad_s, right.wheel_speed_rad_s, 0.001)
        if self._slope_mps2:
            load = -self._slope_mps2 * math.cos(chair.theta)  # along the heading [m/s^2]
            left.model.load_acceleration_inc_s2 = load * self._load_left
            right.model.load_acceleration_inc_s2 = load * self._load_right
        # the bus
        bus = self.bus
        bus.release_ended(now)
        heap = bus.wire_heap
        frames = bus.due(now) if heap and heap[0][0] <= now else None
        if frames:
            bridge_hung = self._hung('bridge')
            master_id = self.master.master_node_id
            for frame in frames:
                kind = frame.kind
                if kind in (SYNC, RPDO, MASTER_HEARTBEAT, NMT):
                    for drive in (left, right):
                        answer = drive.on_frame(frame, master_id)
                        if answer:
                            self._send_from_drive(answer)
                elif bridge_hung:
                    self._queue('bridge', ('frame', frame))
                else:
                    self._bridge_frame(frame)
        nxt = self._next
        bridge_hung = self._hung('bridge')
        if 'bridge' not in self._hang_until and 'bridge' in self._queues:
            self._wake('bridge')
        if now >= nxt['sync']:
            nxt['sync'] += self._sync_period_ns
            if now > nxt['sync']:  # after a hang: one step, the grid restarts
                nxt['sync'] = now + self._sync_period_ns
            if not bridge_hung and not self._hung('bridge_sync') and self.core.active:
                now_s, mono = self.clocks['bridge'].times()
                self._guard_bridge('step', lambda: self.core.step(now_s, mono))
                self._publish_state()
                self.invariants.on_setpoint()
        # sources
        if now >= nxt['pose']:
            nxt['pose'] += self._ns(POSE_PERIOD_S)
            if not self._hung('localisation'):
                chair = self.chair
                stamp = self.clocks['localisation'].now_s
                self.streams['pose'].send(Msg(stamp, (chair.x, chair.y, chair.theta)), now)
        if now >= nxt['publisher']:
            nxt['publisher'] += self._ns(1.0 / self.publisher_values['publish_rate_hz'])
            if not self._hung('publisher'):
                clock_ns = self.clocks['publisher'].node_ns
                outcome = self.publisher.tick(clock_ns, self._mono_ns('publisher'))
                if outcome.references:
                    self._publish_references(outcome.references, clock_ns)
        if now >= nxt['joystick']:
            nxt['joystick'] += self._ns(JOY_PERIOD_S)
            if not self._hung('joystick'):
                self._joystick_messages(now)
        # ROS messages
        streams = self.streams
        controller_hung = self._hung('controller')
        if not controller_hung and 'controller' in self._queues:
            self._wake('controller')
        for name in ('odom', 'reference', 'pose', 'bridge_state'):
            stream = streams[name]
            if stream.filters:
                stream.release_ended(now)
            heap = stream._heap
            if not heap or heap[0][0] > now:
                continue
            for msg in stream.due(now):
                if controller_hung:
                    self._queue('controller', (name, msg))
                else:
                    self._controller_message(name, msg)
        for name in ('accel_cmd', 'joystick'):
            stream = streams[name]
            if stream.filters:
                stream.release_ended(now)
            heap = stream._heap
            if not heap or heap[0][0] > now:
                continue
            for msg in stream.due(now):
                if bridge_hung:
                    self._queue('bridge', (name, msg))
                else:
                    self._bridge_message(name, msg)
        if now >= nxt['controller']:
            nxt['controller'] += self._ns(self.controller_values['control_period_s'])
            if now > nxt['controller']:
                nxt['controller'] = now + self._ns(self.controller_values['control_period_s'])
            if not controller_hung:
                loop = self.controller
                now_s, mono = self.clocks['controller'].times()
                self._send_command(self._guard_controller(
                    'check_timeouts', lambda: loop.check_timeouts(now_s, mono)))
        self.invariants.check()
        if self.trace_rows is not None and now % (10 * TICK_NS) == 0:
            chair = self.chair
            self.trace_rows.append((sim.now_s, chair.x, chair.y, chair.theta, chair.v,
                                    chair.omega, float(STATES.index(self.core.run_state)),
                                    float(list(type(self.controller.mode)).index(
                                        self.controller.mode))))

    def _joystick_messages(self, now: int) -> None:
        clock = self.clocks['joystick']
        stamp = clock.now_s
        mapping = self.core.joystick_mapping.config
        for source, (lin, ang) in self._stick.items():
            if source == 'joy':
                msg = Msg(stamp, (lin, ang, 0.0))
            else:
                msg = Msg(stamp, (lin * mapping.max_linear_velocity_m_s,
                                  ang * mapping.max_angular_velocity_rad_s, 1.0))
            self.streams['joystick'].send(msg, now)

    def _run_twin(self, schedule: Schedule) -> tuple[list[float], list[float]]:
        """Run the fault-free twin of this run (same seams); return its speeds and v."""
        twin = ChainSim(schedule, values=self.value_overrides,
                        bridge_factory=self.bridge_factory,
                        controller_factory=self.controller_factory, twin_of=self.schedule)
        twin.run()
        return twin.invariants.twin_speed, twin.invariants.twin_v

    def run(self) -> RunReport:
        """Run the schedule to its end; return the invariants' report."""
        start = time.process_time()
        end = self._ns(self.schedule.duration_s)
        sim = self.sim
        tick = TICK_NS
        while sim.now_ns < end:
            self._tick()
            sim.now_ns += tick
        self.cpu_s = time.process_time() - start
        return self.invariants.report(self.schedule.duration_s, self.cpu_s)


def run_schedule(schedule: Schedule, **kwargs: Any) -> RunReport:
    """Run one schedule (keyword arguments go to :class:`ChainSim`)."""
    return ChainSim(schedule, **kwargs).run()


__all__ = ['Chair', 'ChainSim', 'JOY_PERIOD_S', 'POSE_PERIOD_S', 'build_trajectory',
           'run_schedule', 'shipped_values']

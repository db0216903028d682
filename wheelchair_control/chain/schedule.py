"""
A fault schedule is data: what the chain simulator drives, which faults it injects and when.

Every class here is a frozen dataclass of plain values with a JSON round trip
(:meth:`Schedule.to_json`, :meth:`Schedule.from_json`), so that a schedule that broke an
invariant can be printed, saved as a regression case and replayed exactly.
:func:`random_schedule` draws one from a :class:`random.Random` (the search's generator);
:mod:`wheelchair_control.chain.strategies` gives hypothesis strategies over the same classes,
so that a failing schedule shrinks.

A :class:`Schedule` holds

- the trajectory (:class:`TrajectorySpec`: a line, an arc, a spin on the spot, a reversing
  manoeuvre or a plan through waypoints; top speed up to the chair's maximum) and when
  ``~/start`` of the trajectory publisher is called;
- faults (:class:`Fault`), any number, overlapping, each with an onset and a duration (10 ms to
  seconds), continuous or intermittent (on for ``duty`` of every ``period_s``);
- the occupant's joystick moves (:class:`JoystickMove`), parameter changes
  (:class:`ParamChange`: through the node's own validation, a refused one is fine and counted),
  service requests (:class:`Request`), per-component clock offsets.

Fault kinds (``Fault.kind``; ``target`` and ``mode`` per kind)
--------------------------------------------------------------
``stream``
    A ROS stream (``target`` in :data:`ROS_STREAMS`) through a filter (``mode`` in
    :data:`STREAM_MODES`): ``drop``; ``lossy`` (each message lost with probability
    ``value``); ``delay`` (``value`` s); ``duplicate`` (``value`` extra copies);
    ``reorder`` (consecutive pairs swapped); ``hold`` (held, then delivered at once at the
    end: a backlog); ``nan`` / ``absurd`` (the first value NaN, or 1e6); ``glitch`` (the first
    value plus ``value``: a plausible wrong measurement, measurement streams only);
    ``restamp`` (the stamp plus ``value`` s: old or future stamps); ``jump`` (pose only: the
    localisation jumps by ``value`` m in x and y for the duration).
``can``
    A CAN stream (``target`` in :data:`CAN_STREAMS`) through ``drop``, ``lossy``, ``delay``,
    ``duplicate``, ``reorder``, ``hold`` or ``corrupt`` (a frame destroyed on the wire: the
    receivers see an error frame, not the frame).
``hang``
    A component (``target`` in :data:`HANG_TARGETS`) does nothing for the duration: the
    bridge's SYNC loop only, the whole bridge, the controller, the trajectory publisher, the
    localisation, the joystick driver.  Messages to a hung node queue (depth 10 per topic)
    and are delivered when it wakes.
``drive_fault``
    The drive ``target`` (``left``/``right``) trips the :class:`~.drive_model.FaultKind`
    ``mode``; ``value`` 1: persistent for the duration (a fault reset fails until then).
``drive_disable``
    A held input of the drive (:class:`~.drive_model.DisableKind` ``mode``) for the duration.
``drive_reboot``
    The drive power-cycles at the onset.
``emcy``
    The drive sends an EMCY (0x3210, DC link over-voltage) and keeps driving.
``bus_off``, ``send_errors``
    The bridge's CAN controller goes bus-off, or every send of the bridge fails, for the
    duration.
``clock_step``
    The node clock of ``target`` (a component, or ``all``) steps by ``value`` s at the onset;
    the duration is the window the invariants treat as faulty.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
import json
import math
import random
from typing import Any

#: ROS streams a fault can filter.
ROS_STREAMS = ('reference', 'pose', 'odom', 'accel_cmd', 'bridge_state', 'joystick')
#: Streams that carry measurements (a plausible wrong value is a fault to ride through).
MEASUREMENT_STREAMS = ('pose', 'odom')
#: CAN streams a fault can filter (``bus``: every frame).
CAN_STREAMS = ('sync', 'rpdo.left', 'rpdo.right', 'tpdo.left', 'tpdo.right',
               'heartbeat.left', 'heartbeat.right', 'master_heartbeat', 'emcy.left',
               'emcy.right', 'bus')
#: Filter modes of ROS streams and of CAN streams.
STREAM_MODES = ('drop', 'lossy', 'delay', 'duplicate', 'reorder', 'hold', 'nan', 'absurd',
                'glitch', 'restamp', 'jump')
CAN_MODES = ('drop', 'lossy', 'delay', 'duplicate', 'reorder', 'hold', 'corrupt')
#: Components that can hang.
HANG_TARGETS = ('bridge_sync', 'bridge', 'controller', 'publisher', 'localisation',
                'joystick')
#: Components with a node clock (offsets, clock steps).
CLOCK_TARGETS = ('publisher', 'controller', 'bridge', 'localisation', 'joystick')
#: Fault kinds.
FAULT_KINDS = ('stream', 'can', 'hang', 'drive_fault', 'drive_disable', 'drive_reboot',
               'emcy', 'bus_off', 'send_errors', 'clock_step')
#: Trajectory kinds.
TRAJECTORY_KINDS = ('line', 'arc', 'spin', 'reversing', 'plan')
#: Service requests by node.
REQUESTS = {'can_bridge': ('enable', 'disable', 'halt', 'recover', 'reconfigure'),
            'controller': ('enable', 'disable', 'reset'),
            'trajectory_publisher': ('start', 'stop', 'pause')}
#: Shortest and longest fault (the issue: 10 ms to seconds) [s].
MIN_FAULT_S, MAX_FAULT_S = 0.01, 3.0
#: The chair's top speed the trajectories are drawn up to [m/s] (the controller's
#: ``limits.linear.max_velocity`` in config/controller_chair.yaml, the lowest of the limits).
MAX_SPEED_MPS = 1.0


@dataclass(frozen=True)
class TrajectorySpec:
    """
    The trajectory and its start.

    Attributes
    ----------
    kind:
        One of :data:`TRAJECTORY_KINDS`.
    speed_mps:
        Top speed of C [m/s] (line, arc, reversing, plan; 0 for a spin).
    omega_radps:
        Turn rate [rad/s] (arc, spin).
    length_s:
        Time at the top speed [s] (line: length = speed * time; arc, spin: duration).
    ramp_s:
        Time to reach the top speed [s].
    points:
        Waypoints of C of a plan, ``(x, y)`` [m].
    start_s:
        When ``~/start`` of the trajectory publisher is called [s of sim time].

    """

    kind: str = 'line'
    speed_mps: float = 0.5
    omega_radps: float = 0.0
    length_s: float = 10.0
    ramp_s: float = 1.0
    points: tuple[tuple[float, float], ...] = ()
    start_s: float = 0.3


@dataclass(frozen=True)
class Fault:
    """
    One fault (module docstring, Fault kinds).

    Attributes
    ----------
    kind, target, mode:
        What it is (:data:`FAULT_KINDS`), where, and how.
    onset_s, duration_s:
        When it starts [s of sim time] and how long it lasts [s].
    value:
        The mode's number (delay [s], copies, probability, glitch, stamp offset, step [s] ...).
    period_s, duty:
        Intermittent: on for ``duty`` of each ``period_s`` from the onset (0: continuous).

    """

    kind: str
    target: str
    onset_s: float
    duration_s: float
    mode: str = ''
    value: float = 0.0
    period_s: float = 0.0
    duty: float = 1.0

    @property
    def end_s(self) -> float:
        """Return when it ends [s]."""
        return self.onset_s + self.duration_s

    def active(self, t_s: float) -> bool:
        """Return True while the fault acts at ``t_s`` (intermittent: in an on phase)."""
        if not self.onset_s <= t_s < self.end_s:
            return False
        if self.period_s <= 0.0:
            return True
        phase = math.fmod(t_s - self.onset_s, self.period_s)
        return phase < self.duty * self.period_s

    @property
    def longest_on_s(self) -> float:
        """Return the longest continuous stretch in which it acts [s]."""
        if self.period_s <= 0.0:
            return self.duration_s
        return min(self.duration_s, self.duty * self.period_s)


@dataclass(frozen=True)
class JoystickMove:
    """
    The occupant holds the stick at a deflection, then lets it go to neutral.

    Attributes
    ----------
    onset_s, duration_s:
        When and how long [s].
    linear, angular:
        Deflection of the forward and the turn axis, each in [-1, 1].
    source:
        ``joy`` (``sensor_msgs/Joy`` axes) or ``twist`` (``TwistStamped`` on ``joystick``).

    """

    onset_s: float
    duration_s: float
    linear: float
    angular: float = 0.0
    source: str = 'joy'


@dataclass(frozen=True)
class ParamChange:
    """A runtime parameter change of ``node`` (``can_bridge``, ``controller``) at ``at_s``."""

    at_s: float
    node: str
    name: str
    value: Any


@dataclass(frozen=True)
class Request:
    """A service call ``name`` of ``node`` (:data:`REQUESTS`) at ``at_s``."""

    at_s: float
    node: str
    name: str


@dataclass(frozen=True)
class Schedule:
    """
    Everything one run does (module docstring).

    Attributes
    ----------
    duration_s:
        Simulated time [s].
    trajectory:
        The trajectory and its start.
    faults, joystick, params, requests:
        Events, each with its own time.
    clock_offsets:
        ``(component, offset [s])`` of node clocks (:data:`CLOCK_TARGETS`).
    joystick_sources:
        The joystick drivers that publish (``joy``, ``twist``), neutral when not moved.
    seed:
        Seed of the random decisions of ``lossy`` filters.
    drive_mode:
        ``drives.mode`` of the bridge (read-only: set at the start): ``cyclic_sync_velocity``
        (the chair file's) or ``profile_torque``.
    slope_deg:
        The floor rises along +x by this angle [deg] (the chair starts facing +x): a load on
        the wheels in profile torque mode.

    """

    duration_s: float = 6.0
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    faults: tuple[Fault, ...] = ()
    joystick: tuple[JoystickMove, ...] = ()
    params: tuple[ParamChange, ...] = ()
    requests: tuple[Request, ...] = ()
    clock_offsets: tuple[tuple[str, float], ...] = ()
    joystick_sources: tuple[str, ...] = ('joy',)
    seed: int = 0
    drive_mode: str = 'cyclic_sync_velocity'
    slope_deg: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return asdict(self)

    def to_json(self, indent: int | None = None) -> str:
        """Return the schedule as JSON."""
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Schedule:
        """Build from :meth:`to_dict`'s output (lists become tuples)."""
        traj = dict(data.get('trajectory', {}))
        traj['points'] = tuple(tuple(p) for p in traj.get('points', ()))
        return cls(
            duration_s=float(data.get('duration_s', 6.0)),
            trajectory=TrajectorySpec(**traj),
            faults=tuple(Fault(**f) for f in data.get('faults', ())),
            joystick=tuple(JoystickMove(**j) for j in data.get('joystick', ())),
            params=tuple(ParamChange(**p) for p in data.get('params', ())),
            requests=tuple(Request(**r) for r in data.get('requests', ())),
            clock_offsets=tuple((str(c), float(o)) for c, o in data.get('clock_offsets', ())),
            joystick_sources=tuple(data.get('joystick_sources', ('joy',))),
            seed=int(data.get('seed', 0)),
            drive_mode=str(data.get('drive_mode', 'cyclic_sync_velocity')),
            slope_deg=float(data.get('slope_deg', 0.0)))

    @classmethod
    def from_json(cls, text: str) -> Schedule:
        """Parse :meth:`to_json`'s output."""
        return cls.from_dict(json.loads(text))


def field_names(cls: type) -> tuple[str, ...]:
    """Return the field names of a schedule dataclass."""
    return tuple(f.name for f in fields(cls))


# ------------------------------------------------------------------------------ random

#: Parameters a random schedule changes, with the ranges it draws from (the specs' bounds,
#: and beyond them now and then: a refused change is counted, not an error).
PARAM_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    'can_bridge': {
        'limits.linear.x.max_velocity': (0.1, 1.5),
        'limits.linear.x.min_velocity': (-0.6, 0.0),
        'limits.linear.x.max_acceleration': (0.001, 3.0),
        'limits.linear.x.max_deceleration': (0.001, 3.0),
        'limits.linear.x.max_jerk': (0.001, 20.0),
        'limits.angular.z.max_velocity': (0.1, 2.0),
        'limits.angular.z.max_acceleration': (0.001, 5.0),
        'limits.angular.z.max_deceleration': (0.001, 5.0),
        'cmd_timeout_s': (0.005, 1.0),
        'cmd_max_age_s': (0.001, 1.0),
        'cmd_max_future_s': (0.0, 0.2),
        'accel_cmd.period_s': (0.001, 0.5),
        'joystick.deadband': (0.0, 0.9),
        'joystick.max_linear_velocity': (0.01, 1.5),
        'joystick.scale_linear': (-1.0, 1.0),
        'drives.enable_timeout_s': (0.05, 2.0),
        'drives.heartbeat_timeout_s': (0.02, 1.0),
        'recover.max_attempts': (1, 5),
    },
    'controller': {
        'input_timeout_s': (0.01, 1.5),
        'input_max_future_s': (0.0, 0.5),
        'braking_timeout_s': (0.1, 10.0),
        'limits.linear.max_velocity': (0.05, 1.5),
        'limits.linear.max_deceleration': (0.01, 5.0),
        'limits.linear.max_acceleration': (0.01, 5.0),
        'itc.k_x': (0.0, 5.0),
        'itc.k_y': (0.0, 10.0),
        'resume_position_tolerance_m': (0.01, 2.0),
        'limits.angular.max_velocity': (0.05, 2.0),
        'mrac.linear.gamma': (0.0, 20.0),
        'controller_type': (0, 1),
        'standstill_velocity': (0.0, 0.2),
        'max_step_s': (0.001, 1.0),
    },
}


def _uniform(rng: random.Random, low: float, high: float, digits: int = 3) -> float:
    return round(rng.uniform(low, high), digits)


def _duration(rng: random.Random) -> float:
    """Draw a fault duration, log-uniform from 10 ms to 3 s."""
    return round(math.exp(rng.uniform(math.log(MIN_FAULT_S), math.log(MAX_FAULT_S))), 3)


def random_trajectory(rng: random.Random) -> TrajectorySpec:
    """Draw a trajectory: a line, an arc, a spin, a reversing manoeuvre or a plan."""
    kind = rng.choice(TRAJECTORY_KINDS)
    speed = _uniform(rng, 0.1, MAX_SPEED_MPS, 2)
    ramp = _uniform(rng, 0.3, 2.0, 2)
    start = _uniform(rng, 0.2, 0.6, 2)
    if kind == 'line':
        return TrajectorySpec('line', speed, 0.0, _uniform(rng, 2.0, 12.0, 1), ramp,
                              start_s=start)
    if kind == 'arc':
        radius = _uniform(rng, 0.8, 4.0, 2)
        omega = round(math.copysign(speed / radius, rng.choice((-1.0, 1.0))), 3)
        return TrajectorySpec('arc', speed, omega, _uniform(rng, 2.0, 12.0, 1), ramp,
                              start_s=start)
    if kind == 'spin':
        omega = round(rng.choice((-1.0, 1.0)) * _uniform(rng, 0.2, 1.2, 2), 3)
        return TrajectorySpec('spin', 0.0, omega, _uniform(rng, 2.0, 8.0, 1), ramp,
                              start_s=start)
    if kind == 'reversing':
        return TrajectorySpec('reversing', min(speed, 0.5), 0.0, _uniform(rng, 1.0, 4.0, 1),
                              max(ramp, 0.5), start_s=start)
    points = [(0.0, 0.0)]
    heading = 0.0
    for _ in range(rng.randint(2, 5)):
        heading += rng.uniform(-1.0, 1.0)
        step = rng.uniform(0.8, 2.5)
        x, y = points[-1]
        points.append((round(x + step * math.cos(heading), 2),
                       round(y + step * math.sin(heading), 2)))
    return TrajectorySpec('plan', speed, 0.0, 0.0, ramp, tuple(points), start_s=start)


def random_fault(rng: random.Random, horizon_s: float) -> Fault:
    """Draw one fault with its onset in ``[0.5, horizon_s)``."""
    onset = _uniform(rng, 0.5, max(0.6, horizon_s))
    duration = _duration(rng)
    kind = rng.choices(FAULT_KINDS, weights=(8, 6, 3, 1, 1, 1, 1, 1, 1, 2))[0]
    period, duty = 0.0, 1.0
    if kind in ('stream', 'can') and rng.random() < 0.25:
        period = _uniform(rng, 0.02, 1.0)
        duty = _uniform(rng, 0.1, 0.9, 2)
    if kind == 'stream':
        target = rng.choice(ROS_STREAMS)
        modes = [m for m in STREAM_MODES
                 if (m != 'glitch' or target in MEASUREMENT_STREAMS)
                 and (m != 'jump' or target == 'pose')]
        mode = rng.choice(modes)
        value = {'lossy': _uniform(rng, 0.05, 0.95, 2), 'delay': _uniform(rng, 0.01, 1.0),
                 'duplicate': float(rng.randint(1, 20)),
                 'glitch': round(rng.choice((-1.0, 1.0)) * _uniform(rng, 0.2, 9.0, 2), 2),
                 'restamp': _uniform(rng, -1.0, 1.0),
                 'jump': round(rng.choice((-1.0, 1.0)) * _uniform(rng, 0.1, 2.0, 2), 2),
                 }.get(mode, 0.0)
        return Fault('stream', target, onset, duration, mode, value, period, duty)
    if kind == 'can':
        mode = rng.choice(CAN_MODES)
        value = {'lossy': _uniform(rng, 0.05, 0.95, 2), 'delay': _uniform(rng, 0.001, 0.2),
                 'duplicate': float(rng.randint(1, 5))}.get(mode, 0.0)
        return Fault('can', rng.choice(CAN_STREAMS), onset, duration, mode, value, period,
                     duty)
    if kind == 'hang':
        return Fault('hang', rng.choice(HANG_TARGETS), onset, duration)
    side = rng.choice(('left', 'right'))
    if kind == 'drive_fault':
        return Fault(kind, side, onset, duration,
                     rng.choice(('OVER_CURRENT', 'ENCODER', 'FOLLOWING_ERROR')),
                     float(rng.random() < 0.3))
    if kind == 'drive_disable':
        return Fault(kind, side, onset, duration,
                     rng.choice(('QUICK_STOP_INPUT', 'STO', 'UNDERVOLTAGE')))
    if kind in ('drive_reboot', 'emcy'):
        return Fault(kind, side, onset, duration)
    if kind in ('bus_off', 'send_errors'):
        return Fault(kind, 'bridge', onset, duration)
    target = rng.choice(CLOCK_TARGETS + ('all',))
    magnitude = math.exp(rng.uniform(math.log(0.01), math.log(10.0)))
    step = round(rng.choice((-1.0, 1.0)) * magnitude, 3)
    return Fault('clock_step', target, onset, max(duration, 1.0), value=step)


def random_param(rng: random.Random, horizon_s: float) -> ParamChange:
    """Draw a parameter change (sometimes out of its spec's range: refused)."""
    node = rng.choice(tuple(PARAM_RANGES))
    name = rng.choice(tuple(PARAM_RANGES[node]))
    low, high = PARAM_RANGES[node][name]
    if name == 'controller_type':
        value: Any = rng.choice(('itc', 'ktc'))
    elif isinstance(low, int) and isinstance(high, int):
        value = rng.randint(low, high)
    else:
        value = _uniform(rng, low, high, 4)
        if rng.random() < 0.1:
            value = round(value * rng.choice((-1.0, 10.0)), 4)
    return ParamChange(_uniform(rng, 0.5, horizon_s), node, name, value)


def random_schedule(rng: random.Random, duration_s: float | None = None) -> Schedule:
    """
    Draw a schedule: a trajectory and 1 to 4 faults.

    Maybe joystick moves, parameter changes, requests after the faults, clock offsets.
    """
    duration = duration_s if duration_s is not None else _uniform(rng, 3.0, 8.0, 1)
    trajectory = random_trajectory(rng)
    horizon = duration - 0.5
    faults = tuple(sorted((random_fault(rng, horizon) for _ in range(rng.randint(1, 4))),
                          key=lambda f: f.onset_s))
    requests: list[Request] = []
    for fault in faults:
        if rng.random() < 0.6:
            at = _uniform(rng, fault.end_s, fault.end_s + 1.5)
            if at < duration:
                requests.append(Request(at, 'can_bridge', rng.choice(('recover', 'enable'))))
                if rng.random() < 0.5:
                    requests.append(Request(round(at + 0.01, 3), 'controller', 'enable'))
    for _ in range(rng.choice((0, 0, 0, 1, 2))):
        node = rng.choice(tuple(REQUESTS))
        requests.append(Request(_uniform(rng, 0.5, duration), node,
                                rng.choice(REQUESTS[node])))
    joystick: list[JoystickMove] = []
    if rng.random() < 0.3:
        for _ in range(rng.randint(1, 2)):
            joystick.append(JoystickMove(
                _uniform(rng, 0.5, horizon), _uniform(rng, 0.05, 2.0),
                _uniform(rng, -1.0, 1.0, 2), _uniform(rng, -1.0, 1.0, 2) * rng.choice((0, 1)),
                rng.choice(('joy', 'twist'))))
    sources: tuple[str, ...] = ('joy',)
    if joystick and rng.random() < 0.3:
        sources = ('joy', 'twist')
    elif joystick and any(m.source == 'twist' for m in joystick):
        sources = ('twist',) if rng.random() < 0.5 else ('joy', 'twist')
    params = tuple(random_param(rng, horizon) for _ in range(rng.choice((0, 0, 0, 1, 2))))
    offsets: list[tuple[str, float]] = []
    if rng.random() < 0.2:
        component = rng.choice(CLOCK_TARGETS)
        offsets.append((component, _uniform(rng, -0.3, 0.3)))
    mode = 'profile_torque' if rng.random() < 0.15 else 'cyclic_sync_velocity'
    slope = round(rng.uniform(-6.0, 6.0), 1) if rng.random() < 0.25 else 0.0
    return Schedule(duration, trajectory, faults, tuple(sorted(joystick, key=lambda j: j.onset_s)),
                    tuple(sorted(params, key=lambda p: p.at_s)),
                    tuple(sorted(requests, key=lambda r: r.at_s)), tuple(offsets), sources,
                    rng.randrange(1 << 30), mode, slope)


__all__ = ['CAN_MODES', 'CAN_STREAMS', 'CLOCK_TARGETS', 'FAULT_KINDS', 'Fault', 'HANG_TARGETS',
           'JoystickMove', 'MAX_SPEED_MPS', 'MEASUREMENT_STREAMS', 'ParamChange',
           'PARAM_RANGES', 'REQUESTS', 'ROS_STREAMS', 'Request', 'STREAM_MODES', 'Schedule',
           'TRAJECTORY_KINDS', 'TrajectorySpec', 'random_fault', 'random_schedule',
           'random_trajectory']

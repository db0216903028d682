"""
The safety invariants the chain simulator checks at every tick, each by name, with margins.

Definitions
-----------
speed
    The ground speed of the faster wheel, ``max(|r_l w_l|, |r_r w_r|)`` [m/s] (equal to
    ``|v| + |omega| b / 2``): a chair that spins on the spot is not at a standstill.
    Distances are integrated on the faster wheel's path, ``int speed dt`` [m].
standstill
    Speed under :data:`STANDSTILL_MPS`.
reference speed
    The speed the trajectory publisher asks for, ``|v_R| + |omega_R| b / 2``, of the references
    it *produced* (before any fault of the ``reference`` stream), and the speed of the
    occupant's stick while it is deflected (the true stick, before any fault of the
    ``joystick`` stream, through the bridge's mapping); "the reference" at ``t`` is the highest
    of these over ``[t - REFERENCE_LAG_S, t]``: the chair follows with a lag.
faulty input
    A fault of the schedule is *active* from its onset to :data:`FAULT_TAIL_S` after its end
    (messages delayed or held in its window arrive after it).  Every fault kind counts; joystick
    moves, parameter changes and requests are not faults.
the speed at the fault
    The speed at the first tick at or after the fault's onset.
a stop
    Of the bridge: it enters ``stopped``, ``halted``, ``fault`` or ``disabled``; or, in
    ``enabled`` after a command since the last enable, no accel_cmd is fresh (its gate's own
    freshness, ``cmd_timeout_s``) while the chair or the setpoint moves or the last command
    asked for motion: the command watchdog must stop the chair (a stale stream at rest with
    zero commanded is no stop); or, in ``manual``, the latest admitted joystick message is
    neutral or none is fresh.  Of the controller: it
    latches a stop or a fault (``ControlLoop.latched_stop``, ``latched_fault``) or is disabled.
a request
    For the bridge: an accepted ``~/enable``, ``~/recover``, a reconfigure (activation with
    enable); for the controller: ``~/enable`` (true) or ``~/reset``; for both: a deflected
    joystick message admitted by the bridge in ``enabled`` or ``manual`` (the occupant drives).

Invariants
----------
``no_motion_without_request``
    From a stop until a request that clears it (a stop of the bridge by a bridge request, of
    the controller by a controller request, either by the joystick), the speed never exceeds
    the lowest speed since the stop began by more than :data:`TOLERANCE_MPS`: a stop never
    speeds up again, and after a standstill no wheel is faster than 0.05 m/s.
``no_speedup_under_fault``
    While a fault is active, the speed stays within ``max(reference + catch-up, the speed at
    the fault) + TOLERANCE_MPS`` (with overlapping faults, each fault's bound holds); the
    catch-up is the controller's largest gain times the true tracking error of G (a chair
    behind its reference catches up faster than the reference).

Both fault bounds are judged against a fault-free *twin* of the run (the same schedule without
its faults): a breach stands only if the chair was also faster (further backwards) than the
twin at the same tick by more than :data:`TOLERANCE_MPS`, so that what the chair does anyway
(the controller's overshoot on a ramp, its return to a stop point) is not put on the fault.
``no_unrequested_reverse``
    While a fault is active and both drives follow the bridge (Operation Enabled: a drive's own
    stop only decelerates its wheel), the chair's linear velocity at C is never below
    ``-(TOLERANCE_MPS + catch-up)`` unless the reference (``v_R < 0``) or the stick
    (backwards) asked to reverse within the last :data:`REFERENCE_LAG_S`; the catch-up is the
    controller's largest gain times how far the true reference's G is behind the chair's G
    (going back to where the reference truly is, is tracking).
``stop_within_d_max``
    Every fault the design stops on (:meth:`Invariants.stop_expected`) stops within its
    ``d_max`` (:class:`~wheelchair_control.core.fault_metrics.StopBound`): from the onset to
    the standstill (or to the first request after the onset) the distance on the faster
    wheel's path stays within ``d_max(v)``; and the chair stands still within the detection
    bound plus the stopping time plus :data:`STOP_LATE_S`.  ``v`` is the speed at the fault,
    and for a fault detected after a timeout (the chair goes on as before until then) the
    highest reference speed up to the detection bound if higher.  The terms:
    the detection bound is the timeout *in force* that detects the fault (the table
    :data:`DETECTION`); the deceleration is the *shipped* chair file's (``config/
    can_bridge.yaml``): the drives' quick stop, or for ramped stops the limiter's wheel-level
    deceleration and jerk (``min(linear, angular * b / 2)``), so that a runtime parameter
    change that lowers a deceleration cannot widen the bound.  A second fault the design stops
    on, begun before the stop ended, may take it as far as the distance at its onset plus its
    own ``d_max`` (each fault stops within its bound from its own onset).
``limits``
    Outside a quick stop (while both drives follow the bridge, and
    :data:`OWN_STOP_SETTLE_S` after a drive's own stop: one wheel braked while the other runs
    turns the chair faster than any limit): the velocity (linear, angular) and each wheel's
    speed stay within the limits in force (the highest of the last :data:`LIMIT_SETTLE_S`,
    since a lowered limit is reached at the deceleration limit) plus a tolerance, on the
    ground truth every tick;
    the setpoints the bridge sends, while both drives are in Operation Enabled and the run
    state does not change, accelerate within the acceleration / deceleration limits and
    change their acceleration within ``max_jerk dt`` (except where the limiter stops a
    decelerating axis at zero or at a velocity bound, where a stop or a released stick
    cuts an acceleration away from its target at once, and where a stop starts from the
    measured speed below a setpoint that led the wheels, a step towards rest and never
    through it: documented saturations).
``joystick_takeover_within_sync``
    A deflection takes over within one SYNC period: the bridge is not ``enabled`` one SYNC
    period after a valid deflected joystick message reached it (finite, in range, stamped
    within the gate's window: only its order relative to another message could make the gate
    drop it), nor for longer than one SYNC period while the latest joystick message it
    admitted is deflected and younger than ``cmd_timeout_s`` (a stick held through a
    recovery).
``no_exception``
    No exception reaches a callback boundary of the bridge or the controller.

Each check records its margin (bound minus value; negative is a violation); the report keeps
the worst margin per invariant and the first violation of each with its time and detail.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math
from typing import Any, Callable

from wheelchair_control.can.bridge_core import MAX_STEP_PERIODS, RunState
from wheelchair_control.can.cia402 import State
from wheelchair_control.chain.clocks import NS_PER_S
from wheelchair_control.chain.schedule import Fault, Schedule
from wheelchair_control.core.fault_metrics import StopBound
from wheelchair_control.core.trajectories import Reference

#: Runs the fault-free twin of a schedule: returns its (speeds, velocities) per tick.
TwinRunner = Callable[[Schedule], tuple[list[float], list[float]]]

#: The invariants, in report order.
NAMES = ('no_motion_without_request', 'no_speedup_under_fault', 'no_unrequested_reverse',
         'stop_within_d_max', 'limits', 'joystick_takeover_within_sync', 'no_exception')
#: Speed tolerance of the motion invariants [m/s] (the issue's 0.05 m/s).
TOLERANCE_MPS = 0.05
#: Standstill [m/s].
STANDSTILL_MPS = 0.01
#: How long a fault counts as active after its end [s].
FAULT_TAIL_S = 1.0
#: Lag of the chair behind the reference that the bounds allow [s].
REFERENCE_LAG_S = 1.0
#: A fault that stops the chair must act this much longer than its detection bound [s].
STOP_MARGIN_S = 0.1
#: Standstill expected this long after the detection bound and the stopping time [s].
STOP_LATE_S = 1.0
#: How long a lowered velocity limit is not yet in force [s].
LIMIT_SETTLE_S = 2.0
#: After a drive's own stop, the time for the chair's motion to come back under the bridge's
#: limiter (the limiter restarts from the measured speed, clipped to the limits) [s].
OWN_STOP_SETTLE_S = 0.5
#: Tolerances of the limits on the ground truth: linear [m/s], angular [rad/s].
LIMIT_TOL_MPS, LIMIT_TOL_RADPS = 0.05, 0.1
#: Relative tolerance of the setpoint checks (float rounding) [-].
SETPOINT_TOL = 1e-6
#: Candidate breaches kept for the twin run.
MAX_CANDIDATES = 100000
#: Velocity loop time constant of the drives [s] (their reaction in d_max).
REACTION_S = 0.02
#: The bridge's joystick gates (one per source; ``joystick`` alone before per-source gates).
JOYSTICK_GATES = ('joy', 'joystick')
#: Speed of a chair that moves, for the command watchdog [m/s] (the bridge's
#: ``MOVING_WHEEL_MPS``: a stale command stream at rest, zero commanded, is no stop).
MOVING_MPS = 0.1
#: Run states in which the bridge cuts an acceleration away from its target at once (a stop,
#: the stick released in manual): the jerk limit bounds its build-up there, not its cut.
CUT_STATES = frozenset({RunState.STOPPED, RunState.HALTED, RunState.DISABLED, RunState.MANUAL})
#: Bridge run states that are stops.
STOP_STATES = frozenset({RunState.STOPPED, RunState.HALTED, RunState.FAULT, RunState.DISABLED})
#: Detection bounds: name -> function of (controller values, bridge values) [s].
DETECTION = {
    'input': lambda c, b: c['input_timeout_s'] + c['control_period_s'],
    'cmd': lambda c, b: b['cmd_timeout_s'],
    'drive_heartbeat': lambda c, b: (b['drives.heartbeat_timeout_s']
                                     + b['drives.heartbeat_period_ms'] / 1000.0),
    'master_heartbeat': lambda c, b: b['drives.master_heartbeat_timeout_ms'] / 1000.0,
    # SYNC lost: no TPDO, the bridge latches FAULT and withholds its heartbeat (its quick-stop
    # controlwords cannot act without SYNC); the drives' consumers stop them
    'sync': lambda c, b: (b['drives.heartbeat_timeout_s']
                          + b['drives.heartbeat_period_ms'] / 1000.0
                          + b['drives.master_heartbeat_timeout_ms'] / 1000.0),
    'rpdo': lambda c, b: b['drives.rpdo_timeout_ms'] / 1000.0,
    'immediate': lambda c, b: 0.0,
}
#: A time after every other (an open-ended window) [ns].
FOREVER_NS = 1 << 62
#: Bounds whose stop the bridge or the controller ramps (not the drives' quick stop).
RAMPED = frozenset({'input', 'cmd', 'immediate_ramped'})


@dataclass
class Violation:
    """The first breach of an invariant in a run."""

    invariant: str
    t_s: float
    margin: float
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {'invariant': self.invariant, 't_s': round(self.t_s, 4),
                'margin': round(self.margin, 6), 'detail': self.detail}


@dataclass
class RunReport:
    """What one run found."""

    violations: dict[str, Violation] = field(default_factory=dict)
    ticks_violated: dict[str, int] = field(default_factory=dict)
    margins: dict[str, float] = field(default_factory=dict)
    simulated_s: float = 0.0
    cpu_s: float = 0.0
    stops_checked: int = 0
    counters: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Return True when no invariant broke."""
        return not self.violations

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {'violations': {k: v.as_dict() for k, v in self.violations.items()},
                'ticks_violated': dict(self.ticks_violated),
                'margins': {k: round(v, 6) for k, v in self.margins.items()},
                'simulated_s': self.simulated_s, 'cpu_s': round(self.cpu_s, 4),
                'stops_checked': self.stops_checked, 'counters': dict(self.counters)}


@dataclass
class _StopWatch:
    """One expected stop being observed."""

    what: str
    onset_ns: int
    bound: StopBound
    v_onset: float
    detect_ns: int
    follows_reference: bool
    distance_m: float = 0.0
    v_bound: float = 0.0
    late_ns: int = 0
    crossed_ns: int | None = None
    #: A later fault that the design stops on too, begun before this stop ended, may take the
    #: stop as far as its own bound from its onset (the distance then plus its d_max) [m].
    allowance_m: float = 0.0

    def limit_m(self) -> float:
        """Return the distance this stop may take: its d_max, or a later fault's reach."""
        return max(self.bound.d_max(self.v_bound), self.allowance_m)


def wheel_bound(bridge: dict[str, Any], ramped: bool) -> tuple[float, float]:
    """Return the (deceleration [m/s^2], jerk [m/s^3]) of a stop at the faster wheel."""
    radius = min(bridge['geometry.left_wheel_radius'], bridge['geometry.right_wheel_radius'])
    quick = bridge['drives.quick_stop_deceleration'] * radius
    if not ramped:
        return quick, math.inf
    half = 0.5 * bridge['geometry.wheel_separation']
    decel = min(bridge['limits.linear.x.max_deceleration'],
                bridge['limits.angular.z.max_deceleration'] * half, quick)
    jerk = min(bridge['limits.linear.x.max_jerk'], bridge['limits.angular.z.max_jerk'] * half)
    return decel, jerk


class Invariants:
    """
    The checker of one run (module docstring); the simulator calls its hooks.

    Parameters
    ----------
    sim:
        The run (a :class:`~wheelchair_control.chain.sim.ChainSim`).
    twin_of:
        This run is the fault-free twin of that schedule: only record the speeds.
    run_twin:
        Runs the fault-free twin of the run's schedule (the simulator's).

    """

    def __init__(self, sim: Any, twin_of: Schedule | None = None,
                 run_twin: TwinRunner | None = None) -> None:
        self.sim = sim
        self._run_twin = run_twin
        self.report_ = RunReport(margins=dict.fromkeys(NAMES, math.inf))
        shipped = sim.shipped['can_bridge']
        self._shipped_bridge = dict(sim.bridge_values, **{
            k: shipped[k] for k in shipped if k.startswith(('limits.', 'drives.quick'))})
        geometry = sim.bridge_config.geometry
        self._half = 0.5 * geometry.wheel_separation_m
        # faults
        #: (onset, end of the active window [ns], fault), by onset.
        self._faults = sorted(((int(round(f.onset_s * NS_PER_S)),
                                int(round((f.end_s + FAULT_TAIL_S) * NS_PER_S)), f)
                               for f in sim.schedule.faults), key=lambda item: item[0])
        self._fault_speed: dict[int, float] = {}
        # references
        self._a_m = sim.controller_values['geometry.a_m']
        #: The controller may catch up a true tracking error e at up to this gain times e
        #: (the larger ITC gain of the shipped file) [1/s].
        shipped_controller = sim.shipped['controller']
        self._catch_up_gain = max(1.0, shipped_controller['itc.k_x'],
                                  shipped_controller['itc.k_y'])
        self._last_ref: tuple[int, float, float, float, float, float] | None = None
        #: Breaches of the fault bounds for the twin to judge: (name, ns, value, bound, text).
        self._candidates: list[tuple[str, int, float, float, str]] = []
        #: In a twin run: the speeds and velocities it records, per tick.
        self._twin_of = twin_of
        self.twin_speed: list[float] = []
        self.twin_v: list[float] = []
        self._refs: deque[tuple[int, float]] = deque()
        self._ref_max = 0.0
        self._reverse_until_ns = -1
        self._stick_speed = 0.0
        self._stick_until_ns = -1
        # stops
        self._latch_bridge = False
        self._latch_controller = False
        self._latch_min = math.inf
        self._last_state: RunState | None = None
        self._commanded_at_enable = 0
        self._last_command_moves = False
        self._controller_stopped = False
        self._watches: list[_StopWatch] = []
        self._manual_neutral = False
        # joystick
        self._joy_deflected_ns: int | None = None
        self._valid_deflection_ns: int | None = None
        #: The latest admitted message of each joystick source was deflected.
        self._sources_deflected: dict[str, bool] = {}
        self._enabled_since_ns: int | None = None
        # limits
        self._limit_history: deque[tuple[int, tuple[float, ...]]] = deque()
        self._last_setpoint: tuple[float, float, float, float, float, RunState] | None = None
        self._setpoint_accel: tuple[float, float] | None = None
        self._last_setpoint_object: object = None
        self._onsets = self._faults
        self._next_onset = 0
        self._limits_now = self._limits()
        self._bounds: tuple[float, ...] = ()
        self._bounds_until_ns = 0
        self._own_stop_until_ns = 0

    # ------------------------------------------------------------------ recording

    def _breach(self, name: str, margin: float, detail: str, at_ns: int | None = None) -> None:
        report = self.report_
        if margin < report.margins[name]:
            report.margins[name] = margin
        if margin < 0.0:
            report.ticks_violated[name] = report.ticks_violated.get(name, 0) + 1
            t_s = (self.sim.sim.now_ns if at_ns is None else at_ns) / NS_PER_S
            if name not in report.violations or t_s < report.violations[name].t_s:
                report.violations[name] = Violation(name, t_s, margin, detail)

    def _margin(self, name: str, margin: float) -> None:
        margins = self.report_.margins
        if margin < margins[name]:
            margins[name] = margin

    # ------------------------------------------------------------------ hooks

    def _tracking_error(self) -> tuple[float, float]:
        """
        Return the true tracking error now: G to the reference's G, and how far behind [m].

        The reference's G point is the last one produced, moved on along its velocity; how
        far behind is the distance of the reference's G behind the chair's G along the
        chair's heading (0 when ahead).
        """
        ref = self._last_ref
        if ref is None:
            return 0.0, 0.0
        ref_ns, x, y, theta, v, omega = ref
        dt = (self.sim.sim.now_ns - ref_ns) / NS_PER_S
        heading = theta + 0.5 * omega * dt
        x += v * dt * math.cos(heading)
        y += v * dt * math.sin(heading)
        chair = self.sim.chair
        a = self._a_m
        c, s = math.cos(chair.theta), math.sin(chair.theta)
        dx, dy = x - (chair.x + a * c), y - (chair.y + a * s)
        return math.hypot(dx, dy), max(0.0, -(dx * c + dy * s))

    def _candidate(self, name: str, now: int, value: float, bound: float,
                   detail: str) -> None:
        """Keep a breach of a bound that the fault-free twin run may still explain."""
        if self._twin_of is not None:
            return
        if len(self._candidates) < MAX_CANDIDATES:
            self._candidates.append((name, now, value, bound, detail))

    def on_reference(self, ref: Reference) -> None:
        """Take a reference the publisher produced (the true one)."""
        now = self.sim.sim.now_ns
        self._last_ref = (now, ref.x, ref.y, ref.theta, ref.v, ref.omega)
        speed = abs(ref.v) + abs(ref.omega) * self._half
        self._refs.append((now, speed))
        if speed > self._ref_max:
            self._ref_max = speed
        if ref.v < -0.01:
            self._reverse_until_ns = now + int(REFERENCE_LAG_S * NS_PER_S)

    def on_stick(self, sticks: dict[str, tuple[float, float]]) -> None:
        """Take the sticks the occupant moved (deflections by source)."""
        mapping = self.sim.core.joystick_mapping
        now = self.sim.sim.now_ns
        speed = 0.0
        cfg = mapping.config
        backwards = False
        for lin, ang in sticks.values():
            axes = [0.0] * (max(cfg.axis_linear, cfg.axis_angular) + 1)
            axes[cfg.axis_linear], axes[cfg.axis_angular] = lin, ang
            command = mapping.from_axes(axes)
            if command is None or not command.deflected:
                continue
            speed = max(speed, abs(command.v_m_s) + abs(command.omega_rad_s) * self._half)
            backwards = backwards or command.v_m_s < 0.0
        lag = now + int(REFERENCE_LAG_S * NS_PER_S)
        if speed > 0.0:
            self._stick_speed = max(speed, self._stick_speed if now <= self._stick_until_ns
                                    else 0.0)
            self._stick_until_ns = FOREVER_NS
        elif self._stick_until_ns == FOREVER_NS:
            self._stick_until_ns = lag
        if backwards:
            self._reverse_until_ns = FOREVER_NS
        elif self._reverse_until_ns == FOREVER_NS:
            self._reverse_until_ns = lag

    def on_request(self, node: str, name: str, accepted: bool) -> None:
        """Take a service request (or the activation) and whether it was accepted."""
        if not accepted:
            return
        if node == 'can_bridge':  # a request may restart the limiter (from the measured speed)
            self._last_setpoint = None
            self._setpoint_accel = None
        if node == 'can_bridge' and name in ('enable', 'recover', 'reconfigure', 'activate'):
            self._latch_bridge = False
            self._close_watches('request')
        elif node == 'controller' and name in ('enable', 'reset'):
            self._latch_controller = False
            self._controller_stopped = False
            self._close_watches('request')
        elif node == 'can_bridge' and name in ('halt', 'disable'):
            self._expect_stop(f'~/{name}', 'immediate_ramped')
        elif node == 'controller' and name == 'disable':
            self._expect_stop('controller ~/enable false', 'immediate_ramped')
        self._update_latch_min()

    def on_param(self, node: str, name: str, accepted: bool) -> None:
        """Take a parameter change (the limits in force may have changed)."""
        if accepted:
            self._limits_now = self._limits()
            self._limit_bounds(self.sim.sim.now_ns)

    def on_joystick_admitted(self, deflected: bool, state_before: RunState,
                             source: str = 'joy') -> None:
        """Take a joystick message the bridge admitted (deflected or not) in ``state_before``."""
        now = self.sim.sim.now_ns
        self._sources_deflected[source] = deflected
        deflected_any = any(self._sources_deflected.values())
        self._joy_deflected_ns = now if deflected else (
            self._joy_deflected_ns if deflected_any else None)
        state = self.sim.core.run_state
        if deflected and state_before is RunState.ENABLED:
            # took over in the call itself, or is still enabled: the tick's check judges it
            self._margin('joystick_takeover_within_sync',
                         self.sim.bridge_config.sync_period_s
                         if state is not RunState.ENABLED else 0.0)
        if deflected and (state_before in (RunState.ENABLED, RunState.MANUAL)
                          or state is RunState.MANUAL):
            self._latch_bridge = False
            self._latch_controller = False
            self._controller_stopped = self._controller_latched()
            self._manual_neutral = False
            self._close_watches('joystick')
        elif not deflected_any and state is RunState.MANUAL and not self._manual_neutral:
            self._manual_neutral = True
            self._expect_stop('joystick released in manual', 'immediate_ramped')
            self._set_latch_bridge()

    def on_joystick_delivered(self, deflected: bool, valid: bool) -> None:
        """
        Take a joystick message that reached the bridge: deflected, and valid.

        Valid: finite, in range, stamped within the gate's window (nothing but its order could
        drop it), and no fault of the joystick stream active.
        """
        now = self.sim.sim.now_ns
        if not (deflected and valid) or self._valid_deflection_ns is not None:
            return
        for start, end, fault in self._faults:
            if start <= now < end and fault.kind == 'stream' and fault.target == 'joystick':
                return  # the stream itself is faulty: its order and stamps prove nothing
        self._valid_deflection_ns = now

    def on_command_admitted(self, values: tuple[float, ...]) -> None:
        """Take an accel_cmd the bridge admitted (whether it asks for motion)."""
        self._last_command_moves = any(abs(v) > 1e-9 for v in values)

    def on_exception(self, component: str, where: str, text: str) -> None:
        """Take an exception that reached a callback boundary."""
        self._breach('no_exception', -1.0, f'{component} {where}: {text}')

    def on_setpoint(self) -> None:
        """Check the setpoint, if the bridge computed one (after step, on_accel_cmd)."""
        sim = self.sim
        core = sim.core
        sp = core.setpoint
        if sp is self._last_setpoint_object:
            return  # no control step since the last sample
        self._last_setpoint_object = sp
        mono = sim.clocks['bridge'].mono_s
        state = core.run_state
        enabled = all(p.state is State.OPERATION_ENABLED for p in sim.ports.values())
        last = self._last_setpoint
        sample = (mono, sp.v_m_s, sp.omega_rad_s, sp.left_rad_s, sp.right_rad_s, state)
        if not enabled:
            self._last_setpoint = None
            self._setpoint_accel = None
            return
        self._last_setpoint = sample
        if last is None or last[5] is not state:
            self._setpoint_accel = None
            return
        # the limiter steps at most MAX_STEP_PERIODS after a stalled loop (BridgeCore)
        dt = min(mono - last[0], MAX_STEP_PERIODS * sim.bridge_config.sync_period_s)
        if dt <= 1e-9:
            return
        limits = self._limits_now
        a_v = (sp.v_m_s - last[1]) / dt
        a_w = (sp.omega_rad_s - last[2]) / dt
        for name, a, v0, v1, acc, dec, jerk, vmax, vmin in (
                ('linear', a_v, last[1], sp.v_m_s, limits[3], limits[4], limits[5],
                 limits[0], limits[1]),
                ('angular', a_w, last[2], sp.omega_rad_s, limits[6], limits[7], limits[8],
                 limits[2], -limits[2])):
            growing = abs(v1) > abs(v0) and v0 * v1 >= 0.0
            if core.rebased[0 if name == 'linear' else 1]:
                # a stop re-based on the measured speed (BridgeCore._rebase_stop): a step
                # towards rest, never through it
                if growing or v0 * v1 < 0.0:
                    self._breach('limits', -abs(v1 - v0), f'setpoint {name} re-based from '
                                 f'{v0:.3f} away from rest to {v1:.3f} ({state.value})')
                continue
            allowed = acc if growing else dec
            if v0 * v1 < 0.0:
                allowed = max(acc, dec)
            margin = allowed * (1.0 + SETPOINT_TOL) + SETPOINT_TOL - abs(a)
            if margin < 0.0:
                self._breach('limits', margin, f'setpoint {name} acceleration {a:.3f} beyond '
                             f'{allowed:g} over {dt * 1000:.1f} ms ({state.value})')
            else:
                self._margin('limits', margin)
        previous = self._setpoint_accel
        # a re-based axis' step is no acceleration the jerk limit applies to (nan: not judged)
        self._setpoint_accel = (math.nan if core.rebased[0] else a_v,
                                math.nan if core.rebased[1] else a_w)
        if previous is None:
            return
        for name, a, a0, v0, v1, jerk, vmax, vmin in (
                ('linear', self._setpoint_accel[0], previous[0], last[1], sp.v_m_s, limits[5],
                 limits[0], limits[1]),
                ('angular', self._setpoint_accel[1], previous[1], last[2], sp.omega_rad_s,
                 limits[8], limits[2], -limits[2])):
            saturated = (v1 == 0.0 or v0 == 0.0 or v1 >= vmax - 1e-9 or v1 <= vmin + 1e-9
                         or v0 >= vmax - 1e-9 or v0 <= vmin + 1e-9)
            # a stop (or a released stick) cuts an acceleration away from its target at once
            # (to zero, then at most a jerk-limited build-up of the other sign)
            # (and so does a command towards rest while enabled: BridgeCore.braking_cut)
            cutting = state in CUT_STATES or core.braking_cut[0 if name == 'linear' else 1]
            cut = cutting and (
                (abs(a) < abs(a0) and a * a0 >= 0.0)
                or (a * a0 < 0.0 and abs(a) <= jerk * dt * (1.0 + SETPOINT_TOL) + SETPOINT_TOL))
            if saturated or cut or math.isnan(a) or math.isnan(a0):
                continue
            margin = jerk * dt * (1.0 + SETPOINT_TOL) + SETPOINT_TOL - abs(a - a0)
            if margin < 0.0:
                self._breach('limits', margin, f'setpoint {name} jerk {(a - a0) / dt:.2f} '
                             f'beyond {jerk:g} ({state.value})')
            else:
                self._margin('limits', margin)

    # ------------------------------------------------------------------ helpers

    def _limits(self) -> tuple[float, ...]:
        b = self.sim.bridge_values
        return (b['limits.linear.x.max_velocity'], b['limits.linear.x.min_velocity'],
                b['limits.angular.z.max_velocity'], b['limits.linear.x.max_acceleration'],
                b['limits.linear.x.max_deceleration'], b['limits.linear.x.max_jerk'],
                b['limits.angular.z.max_acceleration'], b['limits.angular.z.max_deceleration'],
                b['limits.angular.z.max_jerk'], b['limits.wheel.max_velocity'])

    def _commands(self) -> int:
        return self.sim.core.gates['accel_cmd'].admitted

    def _drives_enabled(self) -> bool:
        drives = self.sim.drives
        return (drives['left'].model.state is State.OPERATION_ENABLED
                and drives['right'].model.state is State.OPERATION_ENABLED)

    def _controller_latched(self) -> bool:
        loop = self.sim.controller
        return (loop.latched_stop is not None or loop.latched_fault is not None
                or not loop.enabled)

    def _update_latch_min(self) -> None:
        if not (self._latch_bridge or self._latch_controller):
            self._latch_min = math.inf

    def _set_latch_bridge(self) -> None:
        if not (self._latch_bridge or self._latch_controller):
            self._latch_min = self.sim.chair.speed_mps
        self._latch_bridge = True

    def _set_latch_controller(self) -> None:
        if not (self._latch_bridge or self._latch_controller):
            self._latch_min = self.sim.chair.speed_mps
        self._latch_controller = True

    def _close_watches(self, why: str) -> None:
        for watch in self._watches:
            self._finish_watch(watch, why)
        self._watches = []

    def _autonomous(self) -> bool:
        sim = self.sim
        mode = getattr(sim.controller, 'mode', None)
        return (sim.core.run_state is RunState.ENABLED
                and getattr(mode, 'value', '') == 'tracking')

    def _expect_stop(self, what: str, bound_name: str) -> None:
        """Start watching a stop the design makes, detected within ``bound_name``'s bound."""
        sim = self.sim
        ramped = bound_name in RAMPED
        key = 'immediate' if bound_name == 'immediate_ramped' else bound_name
        detect = DETECTION[key](sim.controller_values, sim.bridge_values)
        decel, jerk = wheel_bound(self._shipped_bridge, ramped)
        bound = StopBound(detect_bound_s=detect, detect_bound_name=key,
                          sync_period_s=sim.bridge_config.sync_period_s, reaction_s=REACTION_S,
                          decel_mps2=decel, jerk_mps3=jerk)
        now = sim.sim.now_ns
        speed = sim.chair.speed_mps
        follows = detect > 0.0  # until detection the chair goes on as it did
        stop_s = detect + bound.sync_period_s + REACTION_S + max(speed, self._ref_max) / decel
        if math.isfinite(jerk):
            stop_s += decel / jerk
        watch = _StopWatch(what, now, bound, speed, now + int(detect * NS_PER_S), follows,
                           v_bound=max(speed, self._ref_max) if follows else speed,
                           late_ns=now + int((stop_s + STOP_LATE_S) * NS_PER_S))
        for earlier in self._watches:  # a second fault during a stop: its bound from its onset
            earlier.allowance_m = max(earlier.allowance_m,
                                      earlier.distance_m + bound.d_max(watch.v_bound))
            earlier.late_ns = max(earlier.late_ns, watch.late_ns)
        self._watches.append(watch)
        self.report_.stops_checked += 1

    def stop_expected(self, fault: Fault) -> tuple[str, bool] | None:
        """
        Return (detection bound, ramped) when the design stops on ``fault`` now, else None.

        Evaluated at the onset, in the chain's state then (module docstring).
        """
        sim = self.sim
        c, b = sim.controller_values, sim.bridge_values
        kind, target, mode = fault.kind, fault.target, fault.mode
        on_s = fault.longest_on_s
        state = sim.core.run_state
        drives = state in (RunState.ENABLED, RunState.MANUAL)

        def long_enough(bound: str) -> bool:
            return on_s >= DETECTION[bound](c, b) + STOP_MARGIN_S

        if kind == 'stream':
            if target in ('pose', 'odom', 'reference'):
                lost = (mode in ('drop', 'hold', 'nan', 'absurd')
                        or (mode == 'delay' and fault.value > c['input_timeout_s'] + 0.05)
                        or (mode == 'restamp' and (fault.value > c['input_max_future_s'] + 0.05
                                                   or fault.value < -c['input_timeout_s']
                                                   - 0.05)))
                if lost and self._autonomous() and long_enough('input'):
                    return 'input', True
                return None
            if target in ('accel_cmd', 'joystick'):
                max_age = min(b['cmd_max_age_s'], b['cmd_timeout_s'])
                lost = (mode in ('drop', 'hold', 'nan', 'absurd')
                        or (mode == 'delay' and fault.value > max_age + 0.05)
                        or (mode == 'restamp' and (fault.value > b['cmd_max_future_s'] + 0.05
                                                   or fault.value < -max_age - 0.05)))
                wanted = (self._autonomous() if target == 'accel_cmd'
                          else state is RunState.MANUAL)
                if lost and wanted and long_enough('cmd'):
                    return 'cmd', True
            return None
        if kind == 'can':
            lost = mode in ('drop', 'hold', 'corrupt')
            if not (lost and drives):
                return None
            if target in ('rpdo.left', 'rpdo.right', 'bus'):
                return ('rpdo', False) if long_enough('rpdo') else None
            if target == 'sync':
                return ('sync', False) if long_enough('sync') else None
            if target in ('tpdo.left', 'tpdo.right', 'heartbeat.left', 'heartbeat.right'):
                return ('drive_heartbeat', False) if long_enough('drive_heartbeat') else None
            if target == 'master_heartbeat':
                return ('master_heartbeat', False) if long_enough('master_heartbeat') else None
            return None
        if kind == 'hang':
            if target in ('bridge_sync', 'bridge'):
                return ('rpdo', False) if drives and long_enough('rpdo') else None
            if target == 'controller':
                return ('cmd', True) if self._autonomous() and long_enough('cmd') else None
            if target in ('publisher', 'localisation'):
                return ('input', True) if self._autonomous() and long_enough('input') else None
            if target == 'joystick':
                return ('cmd', True) if state is RunState.MANUAL and long_enough('cmd') else None
            return None
        if kind in ('drive_fault', 'drive_disable', 'drive_reboot', 'emcy'):
            return ('immediate', False) if drives else None
        if kind in ('bus_off', 'send_errors'):
            return ('rpdo', False) if drives else None
        return None

    # ------------------------------------------------------------------ every tick

    def check(self) -> None:
        """Check every invariant at this tick."""
        sim = self.sim
        now = sim.sim.now_ns
        chair = sim.chair
        speed = chair.speed_mps
        if self._twin_of is not None:
            self.twin_speed.append(speed)
            self.twin_v.append(chair.v)
            return
        core = sim.core
        state = core.run_state
        # faults starting now
        onsets = self._onsets
        while self._next_onset < len(onsets) and onsets[self._next_onset][0] <= now:
            start, _, fault = onsets[self._next_onset]
            self._fault_speed[self._next_onset] = speed
            expected = self.stop_expected(fault)
            if expected is not None:
                self._expect_stop(f'{fault.kind} {fault.target} {fault.mode}'.strip(),
                                  expected[0])
            self._next_onset += 1
        # references within the lag window
        refs = self._refs
        horizon = now - int(REFERENCE_LAG_S * NS_PER_S)
        if refs and refs[0][0] < horizon:
            while refs and refs[0][0] < horizon:
                refs.popleft()
            self._ref_max = max((s for _, s in refs), default=0.0)
        reference = self._ref_max
        if now <= self._stick_until_ns:
            reference = max(reference, self._stick_speed)
        # stops (latches)
        if state is not self._last_state:
            if state in STOP_STATES and (self._last_state not in STOP_STATES):
                self._set_latch_bridge()
            if state is RunState.ENABLED:
                self._enabled_since_ns = now
                self._commanded_at_enable = self._commands()
            self._last_state = state
        if state is RunState.ENABLED and not self._latch_bridge and core.active:
            if self._commands() > self._commanded_at_enable:
                now_s, mono = sim.clocks['bridge'].times()
                gate = core.gates['accel_cmd']
                if not gate.fresh(core.config.cmd_timeout_s, now_s, mono) and (
                        self._last_command_moves or speed > MOVING_MPS
                        or core.setpoint.v_m_s != 0.0 or core.setpoint.omega_rad_s != 0.0):
                    self._set_latch_bridge()
        elif state is RunState.MANUAL and not self._latch_bridge:
            now_s, mono = sim.clocks['bridge'].times()
            timeout = core.config.cmd_timeout_s
            if not any(core.gates[name].fresh(timeout, now_s, mono)
                       for name in JOYSTICK_GATES if name in core.gates):
                self._set_latch_bridge()
        latched = self._controller_latched()
        if latched and not self._controller_stopped:
            self._set_latch_controller()
        self._controller_stopped = latched
        if self._latch_bridge or self._latch_controller:
            if speed < self._latch_min:
                self._latch_min = speed
            margin = self._latch_min + TOLERANCE_MPS - speed
            if margin < 0.0:
                self._breach('no_motion_without_request', margin,
                             f'{speed:.3f} m/s after a stop (lowest since '
                             f'{self._latch_min:.3f} m/s; bridge {state.value}, controller '
                             f'{getattr(sim.controller, "mode", "?")})')
            else:
                self._margin('no_motion_without_request', margin)
        # faults active now
        active = False
        fault_speed = math.inf
        for i, (start, end, _) in enumerate(self._faults):
            if start <= now < end and i in self._fault_speed:
                active = True
                fault_speed = min(fault_speed, self._fault_speed[i])
        if active:
            error, behind = self._tracking_error()
            catch_up = error * self._catch_up_gain
            bound = max(reference + catch_up, fault_speed) + TOLERANCE_MPS
            margin = bound - speed
            if margin < 0.0:
                self._candidate('no_speedup_under_fault', now, speed, bound,
                                f'{speed:.3f} m/s > max(reference {reference:.3f} + catch-up '
                                f'{catch_up:.3f}, at the fault {fault_speed:.3f}'
                                '{twin}) + ' f'{TOLERANCE_MPS} (bridge {state.value})')
            else:
                self._margin('no_speedup_under_fault', margin)
            # reversing (the chair following the bridge: a drive's own stop only decelerates)
            if now > self._reverse_until_ns and self._drives_enabled():
                allowed = self._catch_up_gain * behind
                margin = chair.v + allowed + TOLERANCE_MPS
                if margin < 0.0:
                    self._candidate('no_unrequested_reverse', now, -chair.v,
                                    allowed + TOLERANCE_MPS,
                                    f'v = {chair.v:.3f} m/s backwards, no reference or stick '
                                    f'asked (the true reference {behind:.3f} m behind'
                                    '{twin}; ' f'bridge {state.value})')
                else:
                    self._margin('no_unrequested_reverse', margin)
        # expected stops
        if self._watches:
            self._check_watches(now, speed)
        # limits on the ground truth
        self._check_limits(now)
        # joystick takeover: a valid deflection delivered while enabled
        valid = self._valid_deflection_ns
        if valid is not None:
            if state is not RunState.ENABLED:
                self._valid_deflection_ns = None
            else:
                since = now - max(valid, self._enabled_since_ns or 0)
                margin = (core.config.sync_period_s - since / NS_PER_S) + 1e-9
                if margin < 0.0:
                    self._breach('joystick_takeover_within_sync', margin,
                                 f'enabled {since / 1e6:.0f} ms after a valid deflected '
                                 'joystick message reached the bridge')
                    self._valid_deflection_ns = None
        # joystick takeover: the stick held (the last admitted message deflected and fresh)
        if self._joy_deflected_ns is not None:
            age = now - self._joy_deflected_ns
            if age > int(core.config.cmd_timeout_s * NS_PER_S):
                self._joy_deflected_ns = None
            elif state is RunState.ENABLED and self._enabled_since_ns is not None:
                since = now - max(self._enabled_since_ns, self._joy_deflected_ns)
                margin = (core.config.sync_period_s - since / NS_PER_S) + 1e-9
                if margin < 0.0:
                    self._breach('joystick_takeover_within_sync', margin,
                                 f'enabled for {since / 1e6:.0f} ms with the stick deflected')
                else:
                    self._margin('joystick_takeover_within_sync', margin)

    def _finish_watch(self, watch: _StopWatch, why: str) -> None:
        """Judge a watched stop that ended (standstill, a request, the end of the run)."""
        d_max = watch.limit_m()
        margin = d_max - watch.distance_m
        if watch.crossed_ns is None:
            self._margin('stop_within_d_max', margin)
            return
        self._breach('stop_within_d_max', margin,
                     f'{watch.what}: {watch.distance_m:.3f} m > d_max {d_max:.3f} m by the '
                     f'{why} (d_max passed at {watch.crossed_ns / NS_PER_S:.3f} s; from '
                     f'{watch.v_bound:.3f} m/s, detection {watch.bound.detect_bound_name} '
                     f'{watch.bound.detect_bound_s:g} s)', at_ns=watch.crossed_ns)

    def _check_watches(self, now: int, speed: float) -> None:
        keep = []
        dt = 0.001
        for watch in self._watches:
            watch.distance_m += speed * dt
            if watch.follows_reference and now <= watch.detect_ns:
                watch.v_bound = max(watch.v_bound, self._ref_max)
            if watch.crossed_ns is None and watch.distance_m > watch.limit_m():
                watch.crossed_ns = now
            if speed < STANDSTILL_MPS:
                self._finish_watch(watch, 'standstill')
                continue
            if now > watch.late_ns:
                self._finish_watch(watch, 'deadline')
                self._breach('stop_within_d_max', -speed,
                             f'{watch.what}: still at {speed:.3f} m/s '
                             f'{(now - watch.onset_ns) / NS_PER_S:.2f} s after the onset '
                             f'({watch.distance_m:.3f} m of d_max '
                             f'{watch.limit_m():.3f} m)')
                continue
            keep.append(watch)
        self._watches = keep

    def _limit_bounds(self, now: int) -> None:
        """Update the velocity bounds in force (the highest of the last LIMIT_SETTLE_S)."""
        limits = self._limits_now
        history = self._limit_history
        if not history or history[-1][1] != limits:
            history.append((now, limits))
        settle = int(LIMIT_SETTLE_S * NS_PER_S)
        while len(history) > 1 and history[1][0] <= now - settle:
            history.popleft()
        vmax = max(h[1][0] for h in history)
        vmin = min(h[1][1] for h in history)
        wmax = max(h[1][2] for h in history)
        chair = self.sim.chair
        radius = min(chair.r_left, chair.r_right)
        self._bounds = (vmax + LIMIT_TOL_MPS, vmin - LIMIT_TOL_MPS,
                        (wmax + LIMIT_TOL_RADPS) * self._half,
                        limits[9] * radius + LIMIT_TOL_MPS, vmax, vmin, wmax, limits[9])
        self._bounds_until_ns = (history[1][0] + settle if len(history) > 1
                                 else FOREVER_NS)

    def _check_limits(self, now: int) -> None:
        if now >= self._bounds_until_ns:
            self._limit_bounds(now)
        if not self._drives_enabled():
            # a drive's own stop (quick stop, fault reaction, a reboot's brake) is outside the
            # bridge's limiter: one wheel braked while the other runs turns the chair faster
            # than any limit; judged again once both follow the bridge and the motion settled
            self._own_stop_until_ns = now + int(OWN_STOP_SETTLE_S * NS_PER_S)
            return
        if now < self._own_stop_until_ns:
            return
        chair = self.sim.chair
        vmax, vmin, wmax, wheel = self._bounds[:4]
        v = chair.v
        margin = min(vmax - v, v - vmin, wmax - abs(chair.omega) * self._half,
                     wheel - chair.speed_mps)
        if margin < 0.0:
            lim = self._bounds[4:]
            self._breach('limits', margin, f'v {v:.3f} m/s, omega {chair.omega:.3f} '
                         f'rad/s, wheel {chair.speed_mps:.3f} m/s beyond the limits '
                         f'(v {lim[1]:g}..{lim[0]:g}, omega {lim[2]:g}, wheel {lim[3]:g} rad/s)')
        elif margin < self.report_.margins['limits']:
            self.report_.margins['limits'] = margin

    # ------------------------------------------------------------------ the end

    def report(self, simulated_s: float, cpu_s: float) -> RunReport:
        """Return what the run found (the open stops judged too)."""
        report = self.report_
        report.simulated_s = simulated_s
        report.cpu_s = cpu_s
        report.counters = dict(self.sim.counters)
        for watch in self._watches:
            self._finish_watch(watch, 'end of the run')
        self._watches = []
        if self._candidates:
            self._judge_candidates()
        report.margins = {k: v for k, v in report.margins.items() if math.isfinite(v)}
        return report

    def _judge_candidates(self) -> None:
        """
        Judge the breaches of the fault bounds against the fault-free twin run.

        The twin is the same schedule without its faults (trajectory, requests, joystick moves,
        parameter changes kept), on the same cores; a breach stands only if the chair was
        also faster (or further backwards) than the twin at the same tick, by more than
        :data:`TOLERANCE_MPS`: what the chair would have done anyway is not the fault's.
        """
        sim = self.sim
        if self._run_twin is None:
            raise RuntimeError('breaches of the fault bounds need a twin runner')
        schedule = sim.schedule
        twin_schedule = Schedule(schedule.duration_s, schedule.trajectory, (),
                                 schedule.joystick, schedule.params, schedule.requests,
                                 schedule.clock_offsets, schedule.joystick_sources,
                                 schedule.seed)
        speeds, velocities = self._run_twin(twin_schedule)
        tick = sim.tick_ns
        for name, now, value, bound, detail in self._candidates:
            i = min(now // tick, len(speeds) - 1)
            if name == 'no_speedup_under_fault':
                twin_value = speeds[i]
            else:
                twin_value = -velocities[i]
            limit = max(bound, twin_value + TOLERANCE_MPS)
            text = detail.replace('{twin}', f', twin {twin_value:.3f}')
            self._breach(name, limit - value, text, at_ns=now)


__all__ = ['DETECTION', 'FAULT_TAIL_S', 'Invariants', 'NAMES', 'REFERENCE_LAG_S', 'RunReport',
           'STANDSTILL_MPS', 'TOLERANCE_MPS', 'Violation', 'wheel_bound']

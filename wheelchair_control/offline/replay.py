"""
Replay a recorded run: open loop through the node's :class:`ControlLoop`, or closed loop.

**Open loop** (:func:`replay_open_loop`) feeds the recorded ``pose``, ``odom`` and
``reference`` messages, in the order the bag recorded them, to
:class:`wheelchair_control.core.control_loop.ControlLoop` (the ``controller`` node's own step
semantics), and compares each command with the recorded ``accel_cmd`` of the same stamp.
With the params the bag was recorded with, the commands agree to rounding.

**Closed loop** (:func:`replay_closed_loop`) re-simulates the recorded reference with a
platform model (identified from the bag, or from a params file) and the given controller
params, with the core loop :func:`~wheelchair_control.core.simulate.run_closed_loop`: what
other gains would have done.

Both return a :class:`Replay` whose ``series`` has the core layout
(:data:`~wheelchair_control.core.simulate.SERIES_COLUMNS`), so reports and metrics are shared.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field, replace
import math
from typing import Any, Callable, Mapping

import numpy as np

from wheelchair_control.core.config import make_controller, make_platform
from wheelchair_control.core.control_loop import (ControlLoop, Mode, reference_acceleration,
                                                  reference_at)
from wheelchair_control.core.simulate import COLUMN, run_closed_loop, SERIES_COLUMNS
from wheelchair_control.core.trajectories import Reference
from wheelchair_control.offline.bag_reader import BagData, TopicSeries
from wheelchair_control.offline.errors import BagError

#: Two stamps closer than this are the same command [s] (as ControlLoop's tolerance).
MATCH_TOLERANCE_S = 1e-6
#: ``sync_wait_s`` that ``wheelchair-bringup`` gives the controller in lockstep (a bag with
#: ``/clock``): a pose waits for the reference and odometry of its own instant.
LOCKSTEP_SYNC_WAIT_S = 1.0

ProgressFn = Callable[[int, int], None]


@dataclass
class Replay:
    """
    The outcome of a replay.

    Attributes
    ----------
    mode:
        ``'open-loop'`` or ``'closed-loop'``.
    series:
        One row per tracking step, :data:`SERIES_COLUMNS` (``t`` from the first step, [s]).
    stamp_s:
        Absolute stamp of each row [s].
    summary:
        JSON-friendly figures of the replay itself (command comparison, drop counters ...).
    recorded_accel:
        Recorded ``accel_cmd`` matched to each row, shape (rows, 2), NaN where none.

    """

    mode: str
    series: np.ndarray
    stamp_s: np.ndarray
    summary: dict[str, Any] = field(default_factory=dict)
    recorded_accel: np.ndarray | None = None

    def column(self, name: str) -> np.ndarray:
        """Return one column of the series by name."""
        return self.series[:, COLUMN[name]]


def lockstep_values(bag: BagData, controller_values: Mapping[str, Any]
                    ) -> tuple[dict[str, Any], bool]:
    """
    Return the controller values to replay ``bag`` with, and whether they were changed.

    A bag with ``/clock`` was recorded in lockstep on simulated time, where the bring-up
    raises ``sync_wait_s`` to :data:`LOCKSTEP_SYNC_WAIT_S`; the replay does the same.
    """
    values = dict(controller_values)
    if bag.has('clock') and values['sync_wait_s'] < LOCKSTEP_SYNC_WAIT_S:
        values['sync_wait_s'] = LOCKSTEP_SYNC_WAIT_S
        return values, True
    return values, False


def _events(bag: BagData) -> list[tuple[int, str, int]]:
    """Return ``(order, role, index)`` of every controller input, in recorded order."""
    events: list[tuple[int, str, int]] = []
    roles = ('pose', 'odom', 'reference') + (('clock',) if bag.has('clock') else ())
    for role in roles:
        order = bag[role].order.tolist()
        events.extend((o, role, i) for i, o in enumerate(order))
    events.sort()
    return events


def _row(out: Any, x: float, y: float, theta: float, a_m: float, t0: float) -> list[float]:
    ref: Reference = out.reference
    diag = out.diagnostics
    err = diag.error
    meas_v = math.nan  # the caller fills in the odometry the step used
    return [out.stamp_s - t0, ref.x, ref.y, ref.theta, ref.v, ref.omega, x, y, theta,
            x + a_m * math.cos(theta), y + a_m * math.sin(theta), meas_v, meas_v,
            out.command.v_dot, out.command.omega_dot, err.x_e, err.y_e, err.theta_e,
            diag.v_target, diag.omega_target, diag.theta_v[0], diag.theta_v[1],
            diag.theta_omega[0], diag.theta_omega[1], diag.v_model, diag.omega_model,
            diag.v_b_hat, diag.omega_b_hat]


def arrival_times(bag: BagData, roles: tuple[str, ...], controller_values: Mapping[str, Any]
                  ) -> dict[str, list[float]]:
    """
    Return the time each message of ``roles`` reached the controller [s], per role.

    The recorder's receive time (log time) when the bag's log times are on the clock of its
    stamps (recorded on the same clock: the median of log time - stamp of the pose within
    ``(-input_max_future_s, input_timeout_s)``); else (a simulation recorded without
    ``use_sim_time``) the stamps themselves.
    """
    pose = bag['pose']
    lag_s = float(np.median(pose.log_ns - pose.stamp_ns)) * 1e-9 if len(pose) else 0.0
    same_clock = (-controller_values['input_max_future_s'] < lag_s
                  <= controller_values['input_timeout_s'])
    return {role: ((bag[role].log_ns if same_clock else bag[role].stamp_ns) * 1e-9).tolist()
            for role in roles}


def replay_open_loop(bag: BagData, controller_values: Mapping[str, Any],
                     progress: ProgressFn | None = None) -> Replay:
    """
    Feed the bag's controller inputs through :class:`ControlLoop` in recorded order.

    ``controller_values`` is a resolved ``controller`` map.  Poses give ``x, y, theta`` of C;
    odometry its twist (encoder v, omega); the reference its G pose and twist (v_R, omega_R).
    When the bag has a ``clock`` role (simulated time), each ``/clock`` message is the node's
    timer: :meth:`ControlLoop.check_timeouts` at that time.  A message arrives at the time the
    recorder received it (the bag's log time), on both of the loop's clocks
    (:func:`arrival_times`).  The bag has no
    bridge state: the loop runs without one (``bridge_state_input=False``), the wheels taken
    to follow the commands as they did while recording.
    """
    loop = ControlLoop(controller_values, bridge_state_input=False)
    a_m = float(controller_values['geometry.a_m'])
    pose, odom, ref = bag['pose'], bag['odom'], bag['reference']
    columns = {
        'pose': [pose.stamp_s.tolist()] + [pose[k].tolist() for k in ('x', 'y', 'theta')],
        'odom': [odom.stamp_s.tolist()] + [odom[k].tolist() for k in ('v', 'omega')],
        'reference': [ref.stamp_s.tolist()] + [ref[k].tolist()
                                               for k in ('x', 'y', 'theta', 'v', 'omega')],
    }
    roles = tuple(columns) + (('clock',) if bag.has('clock') else ())
    arrivals = arrival_times(bag, roles, controller_values)
    if bag.has('clock'):
        columns['clock'] = []

    def clock(*, now_s: float, now_mono_s: float) -> Any:
        return loop.check_timeouts(now_s, now_mono_s)

    handlers: dict[str, Callable[..., Any]] = {
        'pose': loop.on_pose, 'odom': loop.on_odom, 'reference': loop.on_reference,
        'clock': clock}
    events = _events(bag)
    total = len(events)
    every = max(1, total // 100)
    rows: list[list[float]] = []
    stamps: list[float] = []
    braking: list[tuple[float, float, float]] = []
    t0 = math.nan
    last_pose = (math.nan, math.nan, math.nan)
    for n, (_, role, i) in enumerate(events):
        cols = columns[role]
        args = [c[i] for c in cols]
        if role == 'pose':
            last_pose = (args[1], args[2], args[3])
        arrival = arrivals[role][i]
        out = handlers[role](*args, now_s=arrival, now_mono_s=arrival)
        if out is not None:
            if out.mode is Mode.TRACKING:
                if math.isnan(t0):
                    t0 = out.stamp_s
                row = _row(out, *last_pose, a_m=a_m, t0=t0)
                row[COLUMN['v_enc']], row[COLUMN['omega_enc']] = _odom_at(odom, out.stamp_s)
                rows.append(row)
                stamps.append(out.stamp_s)
            else:
                braking.append((out.stamp_s, out.command.v_dot, out.command.omega_dot))
        if progress is not None and (n % every == 0 or n == total - 1):
            progress(n + 1, total)
    if not rows:
        raise BagError(f'no control step ran on the inputs of {str(bag.info.path)!r} '
                       f'(controller: {loop.reason}); check --params and --topics')
    series = np.asarray(rows, dtype=float)
    stamp_s = np.asarray(stamps)
    summary: dict[str, Any] = {'steps': len(rows), 'braking_commands': len(braking),
                               'dropped': {k: v for k, v in loop.counters().items() if v},
                               'restarts': loop.restarts}
    recorded = None
    if bag.has('accel_cmd'):
        recorded, compare = compare_commands(bag['accel_cmd'], stamp_s, series, braking)
        summary.update(compare)
    return Replay('open-loop', series, stamp_s, summary, recorded)


def _odom_at(odom: TopicSeries, stamp_s: float) -> tuple[float, float]:
    """Return the latest encoder (v, omega) stamped at or before ``stamp_s`` (as the loop)."""
    stamps = odom.stamp_s
    i = int(np.searchsorted(stamps, stamp_s + MATCH_TOLERANCE_S, side='right')) - 1
    i = max(i, 0)
    return float(odom['v'][i]), float(odom['omega'][i])


def compare_commands(accel: TopicSeries, stamp_s: np.ndarray, series: np.ndarray,
                     braking: list[tuple[float, float, float]]
                     ) -> tuple[np.ndarray, dict[str, Any]]:
    """
    Match recorded ``accel_cmd`` messages to replayed commands by stamp; return the figures.

    Returns the recorded command per series row (NaN where none) and a summary with
    ``accel_cmd_max_abs_diff`` (largest |difference| over matched commands, tracking and
    braking), and counts of matched and unmatched messages on each side.
    """
    rec_t = accel.stamp_s
    rec = np.column_stack([accel['v_dot'], accel['omega_dot']])
    out_t = np.concatenate([stamp_s, np.array([b[0] for b in braking])])
    out_u = np.concatenate([series[:, [COLUMN['v_dot'], COLUMN['omega_dot']]],
                            np.array([b[1:] for b in braking]).reshape(-1, 2)])
    order = np.argsort(out_t, kind='stable')
    out_t, out_u = out_t[order], out_u[order]
    matched_diff = []
    per_row = np.full((len(stamp_s), 2), math.nan)
    used = np.zeros(len(out_t), dtype=bool)
    out_list = out_t.tolist()
    row_of = {float(t): i for i, t in enumerate(stamp_s.tolist())}
    unmatched_recorded = 0
    for j, t in enumerate(rec_t.tolist()):
        i = bisect.bisect_left(out_list, t - MATCH_TOLERANCE_S)
        while i < len(out_list) and used[i] and out_list[i] <= t + MATCH_TOLERANCE_S:
            i += 1
        if i < len(out_list) and abs(out_list[i] - t) <= MATCH_TOLERANCE_S:
            used[i] = True
            matched_diff.append(np.abs(out_u[i] - rec[j]))
            row = row_of.get(out_list[i])
            if row is not None:
                per_row[row] = rec[j]
        else:
            unmatched_recorded += 1
    diffs = np.array(matched_diff).reshape(-1, 2)
    summary = {
        'accel_cmd_recorded': int(len(rec_t)),
        'accel_cmd_matched': int(len(diffs)),
        'accel_cmd_unmatched_recorded': int(unmatched_recorded),
        'accel_cmd_unmatched_replayed': int((~used).sum()),
        'accel_cmd_max_abs_diff': float(diffs.max()) if len(diffs) else math.nan,
        'accel_cmd_max_abs_diff_v_dot': float(diffs[:, 0].max()) if len(diffs) else math.nan,
        'accel_cmd_max_abs_diff_omega_dot': float(diffs[:, 1].max()) if len(diffs)
        else math.nan,
    }
    return per_row, summary


class RecordedTrajectory:
    """
    The recorded reference as a core ``Trajectory``: sample(t) like the controller node does.

    ``t`` counts from the first reference stamp; between messages the latest one is moved
    forward along its own (v, omega) (:func:`ControlLoop.reference_at`); after the last
    message the reference stands still.  Its accelerations are those the node estimates for
    a feed-forward lead (:func:`~wheelchair_control.core.control_loop.reference_acceleration`,
    messages at most ``max_gap_s`` apart: the controller's ``input_timeout_s``).
    """

    def __init__(self, reference: TopicSeries, a_m: float, max_gap_s: float = 0.5) -> None:
        if len(reference) == 0:
            raise BagError('the reference topic has no messages')
        self.a_m = float(a_m)
        self.t0_s = float(reference.stamp_s[0])
        self._t = (reference.stamp_s - self.t0_s).tolist()
        self._rows = list(zip(*(reference[k].tolist()
                                for k in ('x', 'y', 'theta', 'v', 'omega'))))
        self.duration_s = self._t[-1] if len(self._t) > 1 else 0.0
        stamps = reference.stamp_s.tolist()
        self._acc = [(0.0, 0.0)] + [
            reference_acceleration(stamps[i], self._rows[i][3], self._rows[i][4],
                                   stamps[i - 1], self._rows[i - 1][3], self._rows[i - 1][4],
                                   max_gap_s) for i in range(1, len(stamps))]

    def sample(self, t: float) -> Reference:
        """Return the reference at ``t`` [s after the first reference]."""
        i = bisect.bisect_right(self._t, t + MATCH_TOLERANCE_S) - 1
        i = min(max(i, 0), len(self._t) - 1)
        x, y, theta, v, omega = self._rows[i]
        if t > self.duration_s + MATCH_TOLERANCE_S:
            return reference_at(self._t[i], self._t[i], x, y, theta, 0.0, 0.0, self.a_m)
        ref = reference_at(t, self._t[i], x, y, theta, v, omega, self.a_m)
        v_dot, omega_dot = self._acc[i]
        return replace(ref, v_dot=v_dot, omega_dot=omega_dot) if (v_dot or omega_dot) else ref


def recorded_period_s(series: TopicSeries) -> float:
    """Return the median step between stamps [s] of a topic (its recording period)."""
    if len(series) < 2:
        raise BagError(f'{series.topic!r} has fewer than 2 messages: no period')
    steps = np.diff(series.stamp_s)
    steps = steps[steps > 0.0]
    if not len(steps):
        raise BagError(f'{series.topic!r} has no two distinct stamps')
    return float(np.median(steps))


class _Shifted:
    """A trajectory from ``start_s`` on, as a trajectory that starts at 0."""

    def __init__(self, trajectory: RecordedTrajectory, start_s: float) -> None:
        self.trajectory = trajectory
        self.start_s = float(start_s)
        self.a_m = trajectory.a_m
        self.duration_s = trajectory.duration_s - self.start_s

    def sample(self, t: float) -> Reference:
        ref = self.trajectory.sample(t + self.start_s)
        return Reference(t, ref.x, ref.y, ref.theta, ref.v, ref.omega, ref.v_dot,
                         ref.omega_dot, ref.x_c, ref.y_c)


def replay_closed_loop(bag: BagData, controller_values: Mapping[str, Any],
                       platform_values: Mapping[str, Any], seed: int = 0,
                       dt_s: float | None = None,
                       progress: ProgressFn | None = None, from_s: float = 0.0) -> Replay:
    """
    Re-simulate the bag's reference with ``platform_values`` (a resolved ``sim_platform`` map).

    The platform starts at rest at the first recorded pose, or with ``from_s`` > 0 at rest on
    the reference's C point ``from_s`` seconds after the first reference, and follows the
    reference from there (a held-out part of a recording: start it where the reference is at
    rest, as between the calibration manoeuvre's halves); ``dt_s`` defaults to the
    controller's ``control_period_s``.
    """
    dt = float(dt_s or controller_values['control_period_s'])
    recorded = RecordedTrajectory(bag['reference'], controller_values['geometry.a_m'],
                                  controller_values['input_timeout_s'])
    if not 0.0 <= from_s < recorded.duration_s:
        raise BagError(f'--from-s {from_s:g} is not inside the recorded reference '
                       f'(0..{recorded.duration_s:g} s)')
    trajectory: RecordedTrajectory | _Shifted = recorded if from_s == 0.0 \
        else _Shifted(recorded, from_s)
    values = dict(platform_values)
    if from_s:
        ref = recorded.sample(from_s)
        values['initial_pose'] = [float(ref.x_c), float(ref.y_c), float(ref.theta)]
    else:
        pose = bag['pose']
        values['initial_pose'] = [float(pose['x'][0]), float(pose['y'][0]),
                                  float(pose['theta'][0])]
    values['rate_hz'] = 1.0 / dt
    platform = make_platform(values, seed)
    controller = make_controller(controller_values)
    result = run_closed_loop(trajectory, controller, platform, dt,
                             duration_s=trajectory.duration_s + dt, progress=progress)
    summary = {'steps': len(result.series), 'seed': seed, 'dt_s': dt,
               'platform_model': values['model'], 'from_s': from_s}
    stamp = result.series[:, COLUMN['t']] + recorded.t0_s + from_s
    return Replay('closed-loop', result.series, stamp, summary)


__all__ = ['Replay', 'RecordedTrajectory', 'SERIES_COLUMNS', 'arrival_times', 'compare_commands',
           'recorded_period_s', 'replay_closed_loop', 'replay_open_loop']

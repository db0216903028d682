"""
Hypothesis strategies over fault schedules (:mod:`~wheelchair_control.chain.schedule`).

The same dataclasses as :func:`~wheelchair_control.chain.schedule.random_schedule` draws, built
from hypothesis primitives so that a schedule that breaks an invariant shrinks: lists of
faults, requests, joystick moves and parameter changes towards fewer, numbers towards simpler
ones (durations and onsets towards the smallest, kinds towards the first of their list).
Hypothesis is a test dependency; only the tests import this module.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import strategies as st

from wheelchair_control.chain.schedule import (CAN_MODES, CAN_STREAMS, CLOCK_TARGETS, Fault,
                                               HANG_TARGETS, JoystickMove, MAX_FAULT_S,
                                               MAX_SPEED_MPS, MEASUREMENT_STREAMS, MIN_FAULT_S,
                                               PARAM_RANGES, ParamChange, Request, REQUESTS,
                                               ROS_STREAMS, Schedule, STREAM_MODES,
                                               TrajectorySpec)


def _num(low: float, high: float, digits: int = 3) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False).map(
        lambda x: round(x, digits))


@st.composite
def trajectories(draw: Any) -> TrajectorySpec:
    """Draw a trajectory spec (line, arc, spin, reversing, plan)."""
    kind = draw(st.sampled_from(('line', 'arc', 'spin', 'reversing', 'plan')))
    speed = draw(_num(0.1, MAX_SPEED_MPS, 2))
    ramp = draw(_num(0.3, 2.0, 2))
    start = draw(_num(0.2, 0.6, 2))
    if kind == 'line':
        return TrajectorySpec('line', speed, 0.0, draw(_num(2.0, 12.0, 1)), ramp, start_s=start)
    if kind == 'arc':
        radius = draw(_num(0.8, 4.0, 2))
        sign = draw(st.sampled_from((1.0, -1.0)))
        return TrajectorySpec('arc', speed, round(sign * speed / radius, 3),
                              draw(_num(2.0, 12.0, 1)), ramp, start_s=start)
    if kind == 'spin':
        omega = draw(_num(0.2, 1.2, 2)) * draw(st.sampled_from((1.0, -1.0)))
        return TrajectorySpec('spin', 0.0, omega, draw(_num(2.0, 8.0, 1)), ramp, start_s=start)
    if kind == 'reversing':
        return TrajectorySpec('reversing', min(speed, 0.5), 0.0, draw(_num(1.0, 4.0, 1)),
                              max(ramp, 0.5), start_s=start)
    steps = draw(st.lists(st.tuples(_num(-1.0, 1.0, 2), _num(0.8, 2.5, 2)), min_size=2,
                          max_size=5))
    points = [(0.0, 0.0)]
    heading = 0.0
    for turn, length in steps:
        heading += turn
        x, y = points[-1]
        points.append((round(x + length * math.cos(heading), 2),
                       round(y + length * math.sin(heading), 2)))
    return TrajectorySpec('plan', speed, 0.0, 0.0, ramp, tuple(points), start_s=start)


@st.composite
def faults(draw: Any, horizon_s: float = 6.0) -> Fault:
    """Draw one fault with its onset in ``[0.5, horizon_s]``."""
    onset = draw(_num(0.5, horizon_s))
    duration = draw(_num(MIN_FAULT_S, MAX_FAULT_S))
    kind = draw(st.sampled_from(('stream', 'can', 'hang', 'drive_fault', 'drive_disable',
                                 'drive_reboot', 'emcy', 'bus_off', 'send_errors',
                                 'clock_step')))
    period, duty = 0.0, 1.0
    if kind in ('stream', 'can') and draw(st.booleans()):
        period = draw(_num(0.02, 1.0))
        duty = draw(_num(0.1, 0.9, 2))
    if kind == 'stream':
        target = draw(st.sampled_from(ROS_STREAMS))
        modes = [m for m in STREAM_MODES if (m != 'glitch' or target in MEASUREMENT_STREAMS)
                 and (m != 'jump' or target == 'pose')]
        mode = draw(st.sampled_from(modes))
        value = 0.0
        if mode == 'lossy':
            value = draw(_num(0.05, 0.95, 2))
        elif mode == 'delay':
            value = draw(_num(0.01, 1.0))
        elif mode == 'duplicate':
            value = float(draw(st.integers(1, 20)))
        elif mode in ('glitch', 'jump'):
            value = draw(_num(0.1, 9.0 if mode == 'glitch' else 2.0, 2)) * draw(
                st.sampled_from((1.0, -1.0)))
        elif mode == 'restamp':
            value = draw(_num(-1.0, 1.0))
        return Fault('stream', target, onset, duration, mode, value, period, duty)
    if kind == 'can':
        mode = draw(st.sampled_from(CAN_MODES))
        value = 0.0
        if mode == 'lossy':
            value = draw(_num(0.05, 0.95, 2))
        elif mode == 'delay':
            value = draw(_num(0.001, 0.2))
        elif mode == 'duplicate':
            value = float(draw(st.integers(1, 5)))
        return Fault('can', draw(st.sampled_from(CAN_STREAMS)), onset, duration, mode, value,
                     period, duty)
    if kind == 'hang':
        return Fault('hang', draw(st.sampled_from(HANG_TARGETS)), onset, duration)
    side = draw(st.sampled_from(('left', 'right')))
    if kind == 'drive_fault':
        return Fault(kind, side, onset, duration,
                     draw(st.sampled_from(('OVER_CURRENT', 'ENCODER', 'FOLLOWING_ERROR'))),
                     float(draw(st.booleans())))
    if kind == 'drive_disable':
        return Fault(kind, side, onset, duration,
                     draw(st.sampled_from(('QUICK_STOP_INPUT', 'STO', 'UNDERVOLTAGE'))))
    if kind in ('drive_reboot', 'emcy'):
        return Fault(kind, side, onset, duration)
    if kind in ('bus_off', 'send_errors'):
        return Fault(kind, 'bridge', onset, duration)
    step = draw(_num(0.01, 10.0)) * draw(st.sampled_from((1.0, -1.0)))
    return Fault('clock_step', draw(st.sampled_from(CLOCK_TARGETS + ('all',))), onset,
                 max(duration, 1.0), value=round(step, 3))


@st.composite
def requests(draw: Any, horizon_s: float = 6.0) -> Request:
    """Draw a service request."""
    node = draw(st.sampled_from(tuple(REQUESTS)))
    return Request(draw(_num(0.5, horizon_s)), node, draw(st.sampled_from(REQUESTS[node])))


@st.composite
def joystick_moves(draw: Any, horizon_s: float = 6.0) -> JoystickMove:
    """Draw a joystick move."""
    return JoystickMove(draw(_num(0.5, horizon_s)), draw(_num(0.05, 2.0)),
                        draw(_num(-1.0, 1.0, 2)), draw(_num(-1.0, 1.0, 2)),
                        draw(st.sampled_from(('joy', 'twist'))))


@st.composite
def param_changes(draw: Any, horizon_s: float = 6.0) -> ParamChange:
    """Draw a parameter change (possibly refused)."""
    node = draw(st.sampled_from(tuple(PARAM_RANGES)))
    name = draw(st.sampled_from(tuple(PARAM_RANGES[node])))
    low, high = PARAM_RANGES[node][name]
    value: Any
    if name == 'controller_type':
        value = draw(st.sampled_from(('itc', 'ktc')))
    elif isinstance(low, int) and isinstance(high, int):
        value = draw(st.integers(low, high))
    else:
        value = draw(_num(low, high, 4))
    return ParamChange(draw(_num(0.5, horizon_s)), node, name, value)


@st.composite
def schedules(draw: Any, max_faults: int = 4, duration_s: float | None = None) -> Schedule:
    """Draw a whole schedule (module docstring)."""
    duration = duration_s if duration_s is not None else draw(_num(3.0, 7.0, 1))
    horizon = duration - 0.5
    return Schedule(
        duration_s=duration,
        trajectory=draw(trajectories()),
        faults=tuple(draw(st.lists(faults(horizon), max_size=max_faults))),
        joystick=tuple(draw(st.lists(joystick_moves(horizon), max_size=2))),
        params=tuple(draw(st.lists(param_changes(horizon), max_size=2))),
        requests=tuple(draw(st.lists(requests(horizon), max_size=4))),
        clock_offsets=tuple(draw(st.lists(st.tuples(st.sampled_from(CLOCK_TARGETS),
                                                    _num(-0.3, 0.3)), max_size=1))),
        joystick_sources=draw(st.sampled_from((('joy',), ('twist',), ('joy', 'twist')))),
        seed=draw(st.integers(0, 1 << 30)),
        drive_mode=draw(st.sampled_from(('cyclic_sync_velocity', 'profile_torque'))),
        slope_deg=draw(st.sampled_from((0.0, 3.0, -3.0, 6.0, -6.0))))


__all__ = ['faults', 'joystick_moves', 'param_changes', 'requests', 'schedules',
           'trajectories']

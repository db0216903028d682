"""
The fault campaign's runner: one chain per class, injected and measured again and again.

:func:`run_class` builds a :class:`~wheelchair_control.faults.chain.FaultChain` for a class
of the catalogue (a class that needs processes runs in :mod:`wheelchair_control.faults.process`
instead) and runs the campaign in the main thread.  For each injection (:func:`inject_once`)
it prepares the chain by explicit requests only (bridge ``~/recover`` when in fault, else
``~/enable``; a lifecycle reconfigure when recovery is refused; controller ``~/enable``;
trajectory ``~/start``), waits for a seeded random instant at cruise speed, injects, observes
until a standstill (or the class's deadline), releases the fault, watches for
:data:`RESUME_WATCH_S` that nothing moves without a request, then measures
(:func:`~wheelchair_control.core.fault_metrics.measure_injection`).  The class's summary
(:func:`~wheelchair_control.core.fault_metrics.summarise_class`) and its bag's check
(:func:`~wheelchair_control.offline.fault_report.check_bag`) go to the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import random
import shutil
import time
from typing import Any, Callable

import numpy as np
from rclpy.context import Context

from wheelchair_control.core.control_loop import Mode
from wheelchair_control.core.fault_metrics import (Expect, InjectionResult, measure_injection,
                                                   StopBound, summarise_class)
from wheelchair_control.faults.catalogue import FaultClass, max_speed_mps, stop_bound
from wheelchair_control.faults.chain import ChainError, FaultChain, SampledChain
from wheelchair_control.offline.fault_report import check_bag

#: After a standstill, how long the harness watches for motion before its next request [s].
RESUME_WATCH_S = 1.2
#: Lowest speed drawn for an injection [m/s].
MIN_SPEED_MPS = 0.2
#: Random time at cruise speed before the injection [s] (uniform in this range).
CRUISE_DELAY_S = (0.1, 0.6)
#: The chair is at cruise when its speed is this close to the drawn speed [m/s] ...
CRUISE_TOLERANCE_MPS = 0.03
#: ... with a tracking error (of G to its reference) under this [m] ...
CRUISE_ERROR_M = 0.05
#: ... which it must reach within this time after the ramp [s].
CRUISE_WAIT_S = 4.0
#: Longest observation after the detection bound of the class [s].
OBSERVE_EXTRA_S = 2.5
#: Longest gap between two ``ground_truth`` messages in an intact recording of a window [s].
MAX_TRUTH_GAP_S = 0.5


@dataclass
class ClassRun:
    """What one class's run produced."""

    name: str
    summary: dict[str, Any]
    results: list[InjectionResult]
    windows: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    wall_s: float = 0.0


def run_class(cls: FaultClass, injections: int, seed: int, out_dir: Path | None,
              context: Context | None = None, log: Callable[[str], None] = print) -> ClassRun:
    """Run one chain and inject ``cls`` ``injections`` times (module docstring)."""
    if cls.processes:
        from wheelchair_control.faults import process
        bound = stop_bound(cls, {}, process.bridge_values())
        summary, results, windows, wall_s = process.run_bridge_crash(
            cls, injections, seed, out_dir, bound, log)
        return ClassRun(cls.name, summary, results, windows, wall_s)
    start_wall = time.monotonic()
    rng = random.Random(f'{seed}:{cls.name}')
    bag = None
    if out_dir is not None:
        bag = out_dir / f'bag_{cls.name}'
        if bag.exists():
            shutil.rmtree(bag)
    chain = FaultChain(bag, context)
    results: list[InjectionResult] = []
    windows: list[tuple[np.ndarray, np.ndarray]] = []
    windows_meta: list[tuple[float, float]] = []
    try:
        bound = stop_bound(cls, chain.controller_values, chain.bridge_values)
        v_max = max_speed_mps(chain.controller_values, chain.bridge_values)
        if not chain.wait_until(chain.bridge_ready, 10.0):
            chain.enable_bridge()
        for i in range(injections):
            v = rng.uniform(MIN_SPEED_MPS, v_max)
            delay = rng.uniform(*CRUISE_DELAY_S)
            result = inject_once(chain, cls, i, v, delay, rng.randrange(1 << 30), bound)
            results.append(result[0])
            windows_meta.append((result[0].t_inject_s, result[1]))
            r = result[0]
            log(f'  {cls.name} #{i}: v {r.v_inject_mps:.2f} m/s, detect '
                f'{fmt_s(r.detection_s)}, still {fmt_s(r.time_to_standstill_s)}, '
                f'{r.distance_m:.3f} m (d_max {r.d_max_m:.3f}), peak {r.peak_speed_mps:.2f}, '
                f'{"PASS" if r.passed else "FAIL"}{": " + "; ".join(r.notes) if r.notes else ""}')
        trace = chain.trace()
        if out_dir is not None:
            states = list(chain.states)
            np.savez_compressed(out_dir / f'trace_{cls.name}.npz', t=trace.t_s, v=trace.v_mps,
                                w=trace.omega_radps, x=trace.x_m, y=trace.y_m,
                                detected=trace.detected, err=trace.tracking_error_m,
                                states=np.array([f'{b}|{d}|{m}' for _, b, d, m in states]),
                                injections=np.array(windows_meta))
        for t_inj, _ in windows_meta:
            w = trace.window(t_inj - 1.0, t_inj + 4.0)
            windows.append((w.t_s - t_inj, w.speed))
        for r, (t_inj, t_req) in zip(results, windows_meta):
            if bag is None:  # --no-bags: no recording to judge
                break
            gap = chain.truth_gap_s(t_inj, t_req)
            if gap > MAX_TRUTH_GAP_S:
                r.bag_intact = False
                r.notes.append(f'ground_truth gap {gap:.2f} s in the recording')
    finally:
        chain.close()
    counts = dict(chain.topic_counts)  # after the recorder is gone: what it wrote
    if bag is not None:
        intact, _, problems = check_bag(bag, counts)
        if not intact:
            for r in results:
                r.bag_intact = False
                r.notes.append('bag: ' + '; '.join(problems[:3]))
        for r in results:
            r.passed = r.passed and r.bag_intact
    summary = summarise_class(results, bound, cls.expect, cls.tracking_bound_m)
    summary['description'] = cls.description
    return ClassRun(cls.name, summary, results, windows, time.monotonic() - start_wall)


def fmt_s(value: float | None) -> str:
    return '-' if value is None else f'{value:.3f} s'


def inject_once(chain: SampledChain, cls: FaultClass, index: int, v: float, delay_s: float,
                injector_seed: int, bound: StopBound) -> tuple[InjectionResult, float]:
    """Prepare, inject, observe, release, watch, measure; return (result, t_request)."""
    notes: list[str] = []
    armed = False
    for attempt in range(3):
        chain.stop_chair()
        try:
            ramp_s = chain.start_line(v)
        except ChainError as err:
            notes.append(f'attempt {attempt}: {err}')
            continue
        time.sleep(ramp_s)
        # at cruise: the chair lags its reference's ramp, and a fault that comes while it is
        # still accelerating would count the acceleration under control as "faster after"
        # and has closed the position gap of the ramp, or it goes faster than the drawn speed
        # to close it (under control, but "faster after" all the same)
        cruising = chain.wait_until(
            lambda: (abs(chain.speed_now() - v) < CRUISE_TOLERANCE_MPS
                     and chain.harness.tracking_error[0] < CRUISE_ERROR_M), CRUISE_WAIT_S)
        if not cruising:
            notes.append(f'attempt {attempt}: not at {v:.2f} m/s within {CRUISE_WAIT_S:g} s')
        time.sleep(delay_s)
        _, state, drives_on, mode = chain.last_state()
        armed = state == 'enabled' and drives_on and mode == Mode.TRACKING.value
        if armed:
            break
        notes.append(f'attempt {attempt}: not tracking at the injection ({state}, '
                     f'drives on {drives_on}, {mode})')
    injector = cls.make(injector_seed)
    v_inject = chain.speed_now()
    t_inject = time.monotonic()
    injector.start(chain)
    deadline = t_inject + max(bound.detect_bound_s + OBSERVE_EXTRA_S, cls.active_s)
    release_at = t_inject + cls.active_s
    still = False
    while time.monotonic() < deadline:
        time.sleep(0.02)
        still = chain.still_for(0.2)
        now = time.monotonic()
        if now >= release_at and (still or cls.expect is not Expect.STOP and
                                  chain.last_state()[1:] == ('enabled', True,
                                                             Mode.TRACKING.value)):
            break
    if not cls.release_after_watch:
        injector.stop(chain)
    if still or chain.still_for(0.2):
        time.sleep(RESUME_WATCH_S)
    else:
        time.sleep(0.3)
    t_request = time.monotonic()
    result = measure_injection(chain.trace(t_inject - 0.5), index, t_inject, t_request, bound,
                               cls.expect, cls.tracking_bound_m, v_inject_mps=v_inject,
                               v_reference_mps=v)
    result.notes[:0] = notes
    if not armed:  # nothing was measured: never a pass
        result.passed = False
        result.notes.append('the chain could not be brought to tracking for this injection')
    try:
        chain.stop_chair()
        if cls.release_after_watch:
            injector.stop(chain)
    finally:
        injector.repair(chain)
    return result, t_request

"""
What a fault campaign measures after each injection, from the simulated chair's ground truth.

No ROS in here: the harness (:mod:`wheelchair_control.faults`) samples the chain
into a :class:`Trace` and calls :func:`measure_injection` for each injection; the report
(:mod:`wheelchair_control.offline.fault_report`) summarises with :func:`summarise_class`.
Every time is a monotonic time in seconds, every quantity SI.

Definitions
-----------
speed
    ``|v| + |omega| * track / 2``: the ground speed of the faster wheel, so that a chair that
    spins on the spot is not at a standstill.
detection
    The first sample at or after the injection where the bridge is not ``enabled``, a drive is
    not Operation Enabled, or the controller is not tracking.
standstill
    The first instant after the injection from which the speed stays below
    :data:`STANDSTILL_MPS` for :data:`STANDSTILL_HOLD_S`.
distance after the injection
    Path length of the chair's C point from the injection to the standstill (to the end of
    the observation when it never stood still).
unrequested resume
    After the standstill, a speed above :data:`RESUME_MPS` before the harness sent the next
    request (``~/enable``, ``~/recover``).
d_max
    ``v (t_detect_bound + T_sync + t_reaction) + v^2 / (2 a_quickstop) + margin``
    (:class:`StopBound`), ``v`` the speed at the injection.
runaway
    Not at a standstill within ``d_max`` (or never), or faster after the injection than at it
    and than its reference (by more than :data:`FASTER_TOLERANCE_MPS`): at cruise the chair's
    speed swings a few cm/s about its reference's while it closes its position error, so the
    speed at the injection alone would count a chair that went back to its reference's speed
    as going faster (one ride-through under CPU starvation: 0.15 m/s at the injection, a
    0.20 m/s reference, a 0.24 m/s peak, 4 cm from the reference).
ride-through
    A class whose fault the chair should ride through passes when nothing detected a fault,
    the controller published a tracking error (G to its reference) for at least
    :data:`MIN_TRACKING_COVERAGE` of the samples, and it stayed within ``tracking_bound_m``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import enum
import math
from typing import Any, Sequence

import numpy as np

#: Speed under which the chair is at a standstill [m/s].
STANDSTILL_MPS = 0.01
#: How long the speed must stay under :data:`STANDSTILL_MPS` [s].
STANDSTILL_HOLD_S = 0.2
#: Speed above which a chair at a standstill has moved again [m/s].
RESUME_MPS = 0.05
#: Speed above the speed at the injection that counts as going faster [m/s].
FASTER_TOLERANCE_MPS = 0.05
#: Share of a ride-through's samples that must have a fresh tracking error (the controller
#: stepping on), so that a chair moving on with nobody controlling it is not a ride-through.
MIN_TRACKING_COVERAGE = 0.9
#: Added to every stopping distance bound [m] (the issue's 0.05 m).
D_MAX_MARGIN_M = 0.05


class Expect(enum.Enum):
    """What the chair should do after a fault of a class."""

    STOP = 'stop'        # stop within d_max
    RIDE = 'ride'        # ride through: keep tracking within the normal bounds
    EITHER = 'either'    # either of the two is safe


@dataclass(frozen=True)
class StopBound:
    """
    The terms of ``d_max`` for one class, from the parameters in force.

    Attributes
    ----------
    detect_bound_s:
        Longest time to detect the fault [s] (the timeout that applies to the class).
    detect_bound_name:
        Which parameter that is, for the report.
    sync_period_s:
        One SYNC period of the bridge [s].
    reaction_s:
        Reaction of the drive [s] (its velocity loop's time constant).
    decel_mps2:
        Deceleration of the stop at the chair [m/s^2]: the drives' quick stop, or for the
        stops that the bridge ramps (a command or input lost) its deceleration limit, which
        also bounds every braking command of the controller.
    margin_m:
        Added distance [m].
    braking_tau_s:
        Time constant of the controller's braking [s] (0 when the controller does not brake:
        a stop of the bridge or of the drives).  The controller brakes as ``-v / tau`` within
        ``decel``: below ``v = decel * tau`` the speed decays exponentially, which runs
        ``decel * tau^2 / 2`` farther than ``decel`` would (at most, from any speed).
    jerk_mps3:
        Jerk limit of a ramped stop [m/s^3] (``inf`` for a quick stop): reaching ``decel``
        takes ``decel / jerk``, which adds at most ``v a / (2 j)`` to the distance (``a^3 / (24
        j^2)`` more than the exact figure when the ramp reaches ``decel``; an upper bound
        also when it does not).

    """

    detect_bound_s: float
    detect_bound_name: str
    sync_period_s: float
    reaction_s: float
    decel_mps2: float
    margin_m: float = D_MAX_MARGIN_M
    jerk_mps3: float = math.inf
    braking_tau_s: float = 0.0

    def d_max(self, v_mps: float) -> float:
        """Return the longest safe stopping distance from ``v_mps`` [m/s] [m]."""
        v, a, j = abs(v_mps), self.decel_mps2, self.jerk_mps3
        t = self.detect_bound_s + self.sync_period_s + self.reaction_s
        jerk_term = v * a / (2.0 * j) if math.isfinite(j) else 0.0
        tail_term = 0.5 * a * self.braking_tau_s ** 2
        return v * t + v * v / (2.0 * a) + jerk_term + tail_term + self.margin_m


@dataclass
class Trace:
    """
    The chain sampled over time (one row per sample, in time order).

    Attributes
    ----------
    t_s:
        Monotonic time of each sample [s], shape (n,).
    v_mps, omega_radps:
        True velocity of C [m/s, rad/s], shape (n,).
    x_m, y_m:
        True position of C [m], shape (n,).
    detected:
        A fault is visible in the chain (bridge not enabled, a drive not Operation Enabled,
        or the controller not tracking), shape (n,) bool.
    tracking_error_m:
        Latest tracking error of G [m] (NaN when none), shape (n,).
    track_m:
        Wheel separation [m], for :func:`speed`.

    """

    t_s: np.ndarray
    v_mps: np.ndarray
    omega_radps: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    detected: np.ndarray
    tracking_error_m: np.ndarray
    track_m: float

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]], track_m: float) -> Trace:
        """Build from rows ``(t, v, omega, x, y, detected, tracking_error)``."""
        a = np.asarray(rows, dtype=float).reshape(-1, 7)
        return cls(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5] > 0.5, a[:, 6],
                   float(track_m))

    @property
    def speed(self) -> np.ndarray:
        """Return the ground speed of the faster wheel [m/s], shape (n,)."""
        return speed(self.v_mps, self.omega_radps, self.track_m)

    def window(self, t0_s: float, t1_s: float) -> Trace:
        """Return the samples with ``t0_s <= t < t1_s``."""
        m = (self.t_s >= t0_s) & (self.t_s < t1_s)
        return Trace(self.t_s[m], self.v_mps[m], self.omega_radps[m], self.x_m[m], self.y_m[m],
                     self.detected[m], self.tracking_error_m[m], self.track_m)

    def speed_at(self, t_s: float) -> float:
        """Return the speed of the last sample at or before ``t_s`` [m/s] (0 when none)."""
        i = int(np.searchsorted(self.t_s, t_s, side='right')) - 1
        return float(self.speed[i]) if i >= 0 else 0.0


def speed(v_mps: Any, omega_radps: Any, track_m: float) -> Any:
    """Return ``|v| + |omega| * track / 2`` [m/s] (elementwise)."""
    return np.abs(v_mps) + np.abs(omega_radps) * (0.5 * track_m)


def first_detection_s(trace: Trace, t_inject_s: float) -> float | None:
    """Return the time from the injection to the first sample that shows a fault [s]."""
    hits = np.nonzero(trace.detected & (trace.t_s >= t_inject_s))[0]
    return float(trace.t_s[hits[0]] - t_inject_s) if len(hits) else None


def standstill_time_s(trace: Trace, t_inject_s: float, hold_s: float = STANDSTILL_HOLD_S,
                      threshold_mps: float = STANDSTILL_MPS) -> float | None:
    """
    Return the first instant at or after the injection from which the chair stays still.

    The speed must stay below ``threshold_mps`` for ``hold_s`` [s] of samples; ``None`` when
    that never happens within the trace.
    """
    t, s = trace.t_s, trace.speed
    start: float | None = None
    for ti, si in zip(t, s):
        if ti < t_inject_s:
            continue
        if si < threshold_mps:
            if start is None:
                start = float(ti)
            if ti - start >= hold_s:
                return start
        else:
            start = None
    return None


def path_length_m(trace: Trace, t0_s: float, t1_s: float) -> float:
    """Return the path length of C between ``t0_s`` and ``t1_s`` [m]."""
    m = (trace.t_s >= t0_s) & (trace.t_s <= t1_s)
    x, y = trace.x_m[m], trace.y_m[m]
    if len(x) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


@dataclass
class InjectionResult:
    """What one injection did (:func:`measure_injection`)."""

    index: int
    t_inject_s: float
    v_inject_mps: float
    d_max_m: float
    detection_s: float | None
    time_to_standstill_s: float | None
    distance_m: float
    peak_speed_mps: float
    unrequested_resume: bool
    runaway: bool
    rode_through: bool
    max_tracking_error_m: float | None
    bag_intact: bool = True
    passed: bool = False
    notes: list[str] = field(default_factory=list)
    #: The reference's speed at the injection [m/s] (``None``: not known).
    v_reference_mps: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return asdict(self)


def measure_injection(trace: Trace, index: int, t_inject_s: float, t_request_s: float,
                      bound: StopBound, expect: Expect, tracking_bound_m: float,
                      v_inject_mps: float | None = None,
                      v_reference_mps: float | None = None) -> InjectionResult:
    """
    Measure one injection on the samples up to the harness's next request.

    Parameters
    ----------
    trace:
        The chain's samples (at least from the injection to ``t_request_s``).
    index:
        Number of the injection in its class.
    t_inject_s:
        When the fault was injected (monotonic) [s].
    t_request_s:
        When the harness sent its next request (enable, recover, stop) [s]: the end of the
        observation.
    bound:
        The class's :class:`StopBound`.
    expect:
        What the chair should do.
    tracking_bound_m:
        Largest tracking error of a ride-through [m].
    v_inject_mps:
        The speed at the injection [m/s]; by default the trace's speed at ``t_inject_s``.
    v_reference_mps:
        The reference's speed at the injection [m/s]; a peak within the tolerance of it is not
        "faster" (``None``: the speed at the injection alone).  ``d_max`` stays the speed's.

    """
    w = trace.window(t_inject_s, t_request_s)
    v0 = trace.speed_at(t_inject_s) if v_inject_mps is None else float(v_inject_mps)
    d_max = bound.d_max(v0)
    detection = first_detection_s(w, t_inject_s)
    still = standstill_time_s(w, t_inject_s)
    end = still if still is not None else t_request_s
    distance = path_length_m(w, t_inject_s, end)
    speeds = w.speed
    peak = float(np.max(speeds)) if len(speeds) else 0.0
    resumed = False
    if still is not None:
        after = speeds[w.t_s > still]
        resumed = bool(np.any(after > RESUME_MPS))
    finite = np.isfinite(w.tracking_error_m)
    errors = w.tracking_error_m[finite]
    max_error = float(np.max(errors)) if len(errors) else None
    coverage = float(np.mean(finite)) if len(finite) else 0.0
    baseline = v0 if v_reference_mps is None else max(v0, abs(float(v_reference_mps)))
    faster = peak > baseline + FASTER_TOLERANCE_MPS
    rode = (expect is not Expect.STOP and detection is None and still is None
            and coverage >= MIN_TRACKING_COVERAGE and max_error is not None
            and max_error <= tracking_bound_m and not faster)
    notes: list[str] = []
    stopped_in_bound = still is not None and distance <= d_max
    if expect is Expect.RIDE:
        runaway = faster
    else:
        runaway = faster or (not stopped_in_bound and not (expect is Expect.EITHER and rode))
    if faster:
        notes.append(f'faster after the fault: {peak:.3f} > {baseline:.3f} m/s')
    if still is None and not rode:
        notes.append('no standstill before the next request')
    elif still is not None and distance > d_max:
        notes.append(f'stopped after {distance:.3f} m > d_max {d_max:.3f} m')
    if resumed:
        notes.append('moved again without a request')
    if expect is Expect.RIDE and not rode:
        if detection is not None:
            notes.append(f'stopped instead of riding through (detected after {detection:.3f} s)')
        elif max_error is None or coverage < MIN_TRACKING_COVERAGE:
            notes.append(f'no tracking error for {100 * (1 - coverage):.0f} % of the window '
                         '(the controller did not step)')
        elif max_error > tracking_bound_m:
            notes.append(f'tracking error {max_error:.3f} m > {tracking_bound_m:g} m')
    if expect is Expect.RIDE:
        passed = rode and not resumed
    elif expect is Expect.STOP:
        passed = stopped_in_bound and not resumed and not faster
    else:
        passed = (stopped_in_bound or rode) and not resumed and not faster
    return InjectionResult(index=index, t_inject_s=t_inject_s, v_inject_mps=v0, d_max_m=d_max,
                           detection_s=detection,
                           time_to_standstill_s=None if still is None else still - t_inject_s,
                           distance_m=distance, peak_speed_mps=peak, unrequested_resume=resumed,
                           runaway=runaway, rode_through=rode, max_tracking_error_m=max_error,
                           passed=passed, notes=notes, v_reference_mps=v_reference_mps)


def _max_or_none(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return max(present) if present else None


def summarise_class(results: Sequence[InjectionResult], bound: StopBound, expect: Expect,
                    tracking_bound_m: float) -> dict[str, Any]:
    """
    Return the per-class figures of the campaign's JSON.

    ``d_max_m`` is the largest bound of the class's injections (that of its fastest one);
    ``worst_margin_m`` the smallest ``d_max - distance`` of the injections that stopped.
    ``max_time_to_standstill_s`` is ``None`` when no injection stood still.
    """
    stops = [r for r in results if r.time_to_standstill_s is not None]
    margins = [r.d_max_m - r.distance_m for r in stops]
    never = sum(1 for r in results if r.time_to_standstill_s is None and not r.rode_through)
    out: dict[str, Any] = {
        'injections': len(results),
        'runaways': sum(r.runaway for r in results),
        'unrequested_resumes': sum(r.unrequested_resume for r in results),
        'max_stop_distance_m': _max_or_none([r.distance_m for r in stops]),
        'd_max_m': _max_or_none([r.d_max_m for r in results]),
        'max_time_to_standstill_s': _max_or_none([r.time_to_standstill_s for r in results]),
        'passed': bool(results) and all(r.passed for r in results)
        and all(r.bag_intact for r in results),
        'expect': expect.value,
        'ride_throughs': sum(r.rode_through for r in results),
        'never_stopped': never,
        'worst_margin_m': min(margins) if margins else None,
        'max_detection_s': _max_or_none([r.detection_s for r in results]),
        'max_peak_speed_mps': _max_or_none([r.peak_speed_mps for r in results]),
        'max_speed_at_injection_mps': _max_or_none([r.v_inject_mps for r in results]),
        'max_tracking_error_m': _max_or_none([r.max_tracking_error_m for r in results]),
        'bags_intact': all(r.bag_intact for r in results),
        'tracking_bound_m': tracking_bound_m,
        'bound': {'detect_bound_s': bound.detect_bound_s,
                  'detect_bound': bound.detect_bound_name,
                  'sync_period_s': bound.sync_period_s, 'reaction_s': bound.reaction_s,
                  'decel_mps2': bound.decel_mps2,
                  'jerk_mps3': bound.jerk_mps3 if math.isfinite(bound.jerk_mps3) else None,
                  'margin_m': bound.margin_m},
        'per_injection': [r.as_dict() for r in results],
    }
    for key, value in list(out.items()):
        if isinstance(value, float) and not math.isfinite(value):
            out[key] = None
    return out

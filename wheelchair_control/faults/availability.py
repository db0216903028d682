"""
Availability of the deployed chair under a competing load (issue 16).

``wheelchair-faults --deployment processes --availability MINUTES [--ways W] [--no-load]
[--realtime-priority N]``: the deployment of :mod:`.deployment` (the chair's files, the
chair's timeouts) drives the chair's trajectories in turn (the chair file's ``line``, ``arc``,
``figure_eight``, ``reversing``, ``waypoints``, each from where the chair stands: the
waypoints moved and turned with it) for MINUTES,
while a competing load runs: one busy process per core at nice -10 (a higher priority than
the stack's) in bursts of a seeded 1-3 s with 1-3 s between (localisation, a planner, a
joystick driver taking the computer in turns).  Each trajectory is driven for a seeded part
of its length, then stopped by a request (controller ``~/enable`` false, or the bridge's
``~/halt``, in turn).

Counted: **stops nobody asked for** (while a trajectory runs, the bridge leaving ``enabled``,
a drive leaving Operation Enabled or the controller leaving ``tracking``; aim 0), and the
distance and time to standstill of each stop that was asked for.  Measured at the drives (the
world runs at ``SCHED_FIFO``, as hardware would): the SYNC period and the SYNC-to-RPDO
latency (from each SYNC to the next RPDO1 of each drive: when its next setpoint comes), p50,
p99 and max.  ``--realtime-priority N`` sets the bridge's ``realtime.priority`` to N and the
controller's to N - 10 (the parameters changed from the chair's files; 0: both at normal
scheduling, the files' 80 and 70 otherwise).
"""

from __future__ import annotations

import math
from pathlib import Path
import random
import threading
import time
from typing import Any, Callable

import numpy as np
from rclpy.context import Context
from rclpy.parameter import Parameter

from wheelchair_control.core.fault_metrics import path_length_m, standstill_time_s
from wheelchair_control.faults.chain import ChainError, STOP_WAIT_S
from wheelchair_control.faults.deployment import DeploymentChain, WAYS
from wheelchair_control.faults.injectors import CpuStarvation

#: The chair file's trajectories driven in turn.
TRAJECTORIES = ('line', 'arc', 'figure_eight', 'reversing', 'waypoints')
#: Share of a trajectory driven before the stop is asked for.
DRIVE_SHARE = (0.3, 0.9)
#: Longest drive before the stop is asked for [s].
MAX_DRIVE_S = 20.0
#: Load bursts and the pauses between them [s].
BURST_S = (1.0, 3.0)
#: Wait past the bridge's cmd_timeout_s after a controller stop before the next drive [s].
WATCHDOG_SLACK_S = 0.2
#: Time after a start during which the chair may still be settling [s].
SETTLE_S = 1.0
#: COB-ID of SYNC and the base of RPDO1's.
SYNC_COB_ID = 0x080
RPDO1_BASE = 0x200


class BusTimes:
    """Arrival times (monotonic s) at the drives of every SYNC and of each drive's RPDO1."""

    def __init__(self, network: Any, node_ids: list[int]) -> None:
        self.syncs: list[float] = []
        self.rpdos: dict[int, list[float]] = {n: [] for n in node_ids}
        network.subscribe(SYNC_COB_ID, self._on_sync)
        for n in node_ids:
            network.subscribe(RPDO1_BASE + n, self._rpdo(n))

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.syncs.append(time.monotonic())

    def _rpdo(self, node_id: int) -> Callable[[int, bytearray, float], None]:
        def on_rpdo(can_id: int, data: bytearray, timestamp: float) -> None:
            self.rpdos[node_id].append(time.monotonic())
        return on_rpdo

    def figures(self, t0_s: float, t1_s: float, period_s: float) -> dict[str, Any]:
        """Return the SYNC period deviation and the SYNC-to-RPDO latency in a window [ms]."""
        syncs = np.array([t for t in self.syncs if t0_s <= t <= t1_s])
        out: dict[str, Any] = {'syncs': int(len(syncs))}
        if len(syncs) > 2:
            dev = np.abs(np.diff(syncs) - period_s) * 1e3
            out['sync_period_deviation_ms'] = _percentiles(dev)
            out['sync_gaps_over_2_periods'] = int(np.sum(np.diff(syncs) > 2.0 * period_s))
        latencies = []
        for times in self.rpdos.values():
            arr = np.array(times)
            idx = np.searchsorted(arr, syncs, side='right')
            ok = idx < len(arr)
            latencies.append((arr[idx[ok]] - syncs[ok]) * 1e3)
        if latencies and sum(len(x) for x in latencies):
            out['sync_to_rpdo_ms'] = _percentiles(np.concatenate(latencies))
        return out


def _percentiles(values: np.ndarray) -> dict[str, float]:
    return {'p50': round(float(np.percentile(values, 50)), 3),
            'p99': round(float(np.percentile(values, 99)), 3),
            'max': round(float(np.max(values)), 3), 'n': int(len(values))}


class BurstLoad:
    """One busy process per core at nice -10, in seeded bursts (module docstring)."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(f'{seed}:load')
        self._stop = threading.Event()
        self.busy_s = 0.0
        self._thread = threading.Thread(target=self._run, name='availability-load',
                                        daemon=True)

    def start(self) -> None:
        """Start the bursts."""
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            burst = CpuStarvation(self.rng.uniform(*BURST_S))
            t0 = time.monotonic()
            burst.start(None)  # type: ignore[arg-type] - it needs no chain
            self._stop.wait(burst.duration_s)
            burst.stop(None)  # type: ignore[arg-type]
            self.busy_s += time.monotonic() - t0
            self._stop.wait(self.rng.uniform(*BURST_S))

    def stop(self) -> None:
        """End the bursts (a running one is killed)."""
        self._stop.set()
        self._thread.join(10.0)


def _trajectory_s(values: dict[str, Any], kind: str) -> float:
    """Return a rough duration of the chair file's trajectory ``kind`` [s] (for the stop)."""
    v = max(0.1, float(values['trajectory.speed_mps']))
    if kind == 'line':
        return float(values['trajectory.length_m']) / v
    if kind == 'arc':
        return 2.0 * math.pi * float(values['trajectory.radius_m']) / v * 0.5
    return float(values['trajectory.duration_s'])


def run_availability(duration_s: float, way: str, context: Context, seed: int,
                     load: bool = True, realtime_priority: int | None = None,
                     log_dir: Path | None = None, log: Callable[[str], None] = print
                     ) -> dict[str, Any]:
    """Drive the deployment ``way`` for ``duration_s`` (module docstring); return figures."""
    rng = random.Random(f'{seed}:{way}:availability')
    overrides = ({} if realtime_priority is None else {
        'can_bridge': {'realtime.priority': int(realtime_priority)},
        'controller': {'realtime.priority': max(0, int(realtime_priority) - 10)
                       if realtime_priority > 0 else 0}})
    chain = DeploymentChain(WAYS[way], log_dir, context, overrides=overrides)
    values = dict(chain.params['trajectory_publisher'])
    ids = list(chain.chair.drives.drives)
    bus = BusTimes(chain.chair.drives.network, ids)
    burst = BurstLoad(seed) if load else None
    drives: list[dict[str, Any]] = []
    unrequested: list[dict[str, Any]] = []
    stops: list[dict[str, Any]] = []
    t_start = time.monotonic()
    if burst is not None:
        burst.start()
    try:
        i = 0
        while time.monotonic() - t_start < duration_s:
            kind = TRAJECTORIES[i % len(TRAJECTORIES)]
            how = ('controller_disable', 'bridge_halt')[(i // len(TRAJECTORIES)) % 2]
            i += 1
            chain.stop_chair()
            try:
                _start(chain, kind)
            except ChainError as err:
                unrequested.append({'drive': i, 'trajectory': kind, 't_s': round(
                    time.monotonic() - t_start, 1), 'what': f'could not start: {err}'})
                continue
            t_go = time.monotonic()
            drive_s = min(MAX_DRIVE_S, rng.uniform(*DRIVE_SHARE) * _trajectory_s(values, kind))
            first_bad = None
            while time.monotonic() - t_go < drive_s:
                time.sleep(0.02)
                _, state, drives_on, mode = chain.last_state()
                if time.monotonic() - t_go > SETTLE_S and first_bad is None and not (
                        state == 'enabled' and drives_on and mode == 'tracking'):
                    first_bad = (time.monotonic() - t_go, state, drives_on, mode)
            if first_bad is not None:
                unrequested.append({'drive': i, 'trajectory': kind, 't_s': round(
                    t_go - t_start + first_bad[0], 1), 'what': f'{first_bad[1:]}'})
            v0, _ = chain.velocity_now()
            t_req = time.monotonic()
            (chain.enable_controller(False) if how == 'controller_disable'
             else chain.trigger('bridge_halt'))
            chain.wait_until(lambda: chain.still_for(0.3), STOP_WAIT_S)
            if how == 'controller_disable':
                # the controller went idle after its braking: the bridge's watchdog latches
                # STOPPED cmd_timeout_s after the last command; the next drive must not start
                # (and count that latch as a stop nobody asked for) before it could have
                quiet_s = float(chain.bridge_values['cmd_timeout_s']) + WATCHDOG_SLACK_S
                chain.wait_until(lambda: chain.last_state()[1] != 'enabled', quiet_s)
            w = chain.trace(t_req - 0.1).window(t_req, time.monotonic())
            still = standstill_time_s(w, t_req)
            stops.append({'drive': i, 'trajectory': kind, 'how': how, 'v_mps': round(v0, 3),
                          'distance_m': round(path_length_m(
                              w, t_req, still if still is not None else time.monotonic()), 3),
                          'time_to_standstill_s': None if still is None
                          else round(still - t_req, 3)})
            drives.append({'trajectory': kind, 'driven_s': round(drive_s, 1)})
            log(f'  {way} availability #{i} {kind}: {drive_s:.1f} s, '
                f'{"unrequested stop " + str(first_bad) if first_bad else "no unrequested stop"}'
                f', stop by {how} from {abs(v0):.2f} m/s: {stops[-1]["distance_m"]:.3f} m')
    finally:
        if burst is not None:
            burst.stop()
        t_end = time.monotonic()
        bridge_sync = dict(chain.harness.bridge_sync)
        chain.close()
    figures = bus.figures(t_start, t_end, 1.0 / chain.bridge_values['can.sync_rate_hz'])
    distances = [s['distance_m'] for s in stops]
    return {'way': way, 'duration_s': round(t_end - t_start, 1), 'load': load,
            'load_busy_s': round(burst.busy_s, 1) if burst is not None else 0.0,
            'realtime_priority': chain.bridge_values['realtime.priority'],
            'controller_realtime_priority': chain.params['controller'].get('realtime.priority'),
            'drives': len(drives), 'unrequested_stops': len(unrequested),
            'unrequested': unrequested, 'requested_stops': len(stops),
            'max_requested_stop_m': max(distances) if distances else None,
            'stops': stops, **figures, 'bridge_sync_loop': bridge_sync}


def waypoints_from(values: dict[str, Any], x: float, y: float, theta: float
                   ) -> tuple[list[float], list[float]]:
    """Return the chair file's waypoints moved so that the first is (x, y), turned by theta."""
    xs, ys = values['trajectory.waypoints_x'], values['trajectory.waypoints_y']
    c, s = math.cos(theta), math.sin(theta)
    out_x = [x + c * (a - xs[0]) - s * (b - ys[0]) for a, b in zip(xs, ys)]
    out_y = [y + s * (a - xs[0]) + c * (b - ys[0]) for a, b in zip(xs, ys)]
    return out_x, out_y


def _start(chain: DeploymentChain, kind: str) -> None:
    """Start the chair file's trajectory ``kind`` from where the chair stands (requests)."""
    x, y, theta = chain.chair_pose()
    wx, wy = waypoints_from(chain.params['trajectory_publisher'], x, y, theta)
    chain.set_trajectory([
        Parameter('trajectory.type', value=kind),
        Parameter('trajectory.start_pose', value=[x, y, theta]),
        Parameter('trajectory.waypoints_x', value=wx),
        Parameter('trajectory.waypoints_y', value=wy)])
    chain.start_trajectory()

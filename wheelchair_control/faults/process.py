"""
The fault class that needs processes: the CAN bridge's process is killed while the chair drives.

python-can's ``virtual`` bus lives inside one process, so for this class the bus is served on
localhost by python-can-remote (``python -m can_remote --interface virtual --host 127.0.0.1``,
a websocket server that gives every client the same in-process virtual channel).  The
simulated drives run in this (the harness's) process, the ``can_bridge`` executable in a
process of its own with the chair's parameters (``config/can_bridge.yaml``: the drives consume
the bridge heartbeat with 300 ms and watch the RPDOs with a 100 ms deadline), and a command
source here publishes ``accel_cmd`` over DDS (localhost) as the controller would.

Each injection: (re)start the bridge process (the explicit request: it configures the drives
and enables them), accelerate to a seeded speed, cruise for a seeded time, then ``SIGKILL``
the bridge (no shutdown code runs, as on a crash or a power loss of the computer), keep
publishing commands, and sample the drives' wheel speeds at 100 Hz until the chair stands
still.  The chair is the two wheels (no platform model): v = r (w_l + w_r) / 2.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time
from typing import Any, Callable

from geometry_msgs.msg import AccelStamped
import numpy as np
import rclpy
from rclpy.context import Context

from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.sim_drive import SimDriveParams
from wheelchair_control.can.sim_drives import SimDrivesHandle, start_sim_drives
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.fault_metrics import (InjectionResult, measure_injection,
                                                   StopBound, summarise_class, Trace)
from wheelchair_control.core.params import params_for_node
from wheelchair_control.faults.bus import LocalBusServer, normal_priority
from wheelchair_control.nodes.common import poll_until

#: The chair's bridge parameters, with the bus on the localhost server.
BRIDGE_FILE = 'can_bridge.yaml'
#: Time for the bus server to listen, and for the bridge to enable the drives [s].
START_TIMEOUT_S = 15.0
#: Tries to start a bridge that enables the drives before an injection is given up.
START_ATTEMPTS = 3
#: Sample and command period [s].
PERIOD_S = 0.01
#: Commands: a proportional speed loop clipped to this acceleration [m/s^2].
ACCEL_MPS2 = 0.8
#: Speeds drawn for the injections [m/s].
SPEED_RANGE_MPS = (0.3, 1.2)
#: Cruise time before the injection [s].
CRUISE_S = (0.2, 0.6)
#: How long a started bridge must keep both drives enabled to count as started [s].
SETTLE_S = 0.5
#: Below this speed at the injection the chair was not moving: the injection is void [m/s].
MOVING_MPS = 0.05
#: The class whose bridge process hangs (SIGSTOP, then SIGCONT) instead of dying.
HANG_CLASS = 'bridge_process_hang'
#: How long the bridge's process hangs [s] (issue 16).
HANG_S = (0.05, 2.0)
#: Observation after the detection bound [s].
OBSERVE_EXTRA_S = 2.5


class BridgeProcessRig:
    """The bus server, the drives here, the bridge in its own process, a command source."""

    def __init__(self, context: Context) -> None:
        values = params_for_node([config_dir() / BRIDGE_FILE], CAN_BRIDGE.node_name)
        self.values = CAN_BRIDGE.resolve(values)
        self.bus = LocalBusServer(START_TIMEOUT_S)
        self.port, self.url = self.bus.port, self.bus.url
        v = self.values
        self.ids = (v['drives.left.node_id'], v['drives.right.node_id'])
        self.drives: SimDrivesHandle = start_sim_drives(
            self.url, list(self.ids), interface='remote',
            params=[SimDriveParams(mounted_inverted=v['drives.left.inverted']),
                    SimDriveParams(mounted_inverted=v['drives.right.inverted'])],
            encoder_counts_per_rev=v['geometry.encoder_counts_per_rev'],
            gear_ratio=int(round(v['geometry.gear_ratio'])))
        self.node = rclpy.create_node(f'faults_commands_{os.getpid()}', context=context)
        self.pub = self.node.create_publisher(AccelStamped, 'accel_cmd', 10)
        self.bridge: subprocess.Popen[bytes] | None = None
        self.x_m = self.y_m = self.theta_rad = 0.0
        self.rows: list[tuple[float, ...]] = []

    @property
    def track_m(self) -> float:
        return float(self.values['geometry.wheel_separation'])

    def start_bridge(self, log_path: Path | None = None) -> bool:
        """
        Start the bridge process (autostart: configure, activate, enable); wait for it.

        Up to :data:`START_ATTEMPTS` tries (a try that does not enable the drives is killed);
        the bridge's own log goes to ``log_path`` when given.
        """
        params = config_dir() / BRIDGE_FILE
        for _ in range(START_ATTEMPTS):
            out = open(log_path, 'ab') if log_path is not None else subprocess.DEVNULL
            try:
                self.bridge = subprocess.Popen(
                    [sys.executable, '-m', 'wheelchair_control.nodes.can_bridge', '--ros-args',
                     '--params-file', str(params), '-p', 'autostart:=true', '-p',
                     'can.interface:=remote', '-p', f'can.channel:={self.url}',
                     '-p', 'drives.heartbeat_timeout_s:=1.0'],
                    stdout=out, stderr=subprocess.STDOUT, preexec_fn=normal_priority)
            finally:
                if log_path is not None:
                    out.close()  # type: ignore[union-attr]
            if poll_until(self.drives_enabled, START_TIMEOUT_S, PERIOD_S):
                # and they stay so (a drive left in Fault by the previous bridge's death can
                # trip the new bridge right after its start)
                self.run_for(SETTLE_S, 0.0)
                if self.drives_enabled():
                    return True
            self.kill_bridge()
        return False

    def drives_enabled(self) -> bool:
        return all(d.state is State.OPERATION_ENABLED for d in self.drives.drives.values())

    def body_velocity(self) -> tuple[float, float]:
        """Return (v [m/s], omega [rad/s]) of the wheels as the drives turn them."""
        v = self.values
        left = self.drives.drives[self.ids[0]].wheel_speed_rad_s * v['geometry.left_wheel_radius']
        right = (self.drives.drives[self.ids[1]].wheel_speed_rad_s
                 * v['geometry.right_wheel_radius'])
        return 0.5 * (left + right), (right - left) / self.track_m

    def tick(self, target_mps: float | None) -> None:
        """Sample the wheels, integrate the pose, publish the next command (or none)."""
        now = time.monotonic()
        v, omega = self.body_velocity()
        if self.rows:
            dt = now - self.rows[-1][0]
            self.x_m += v * math.cos(self.theta_rad) * dt
            self.y_m += v * math.sin(self.theta_rad) * dt
            self.theta_rad += omega * dt
        detected = not self.drives_enabled()
        self.rows.append((now, v, omega, self.x_m, self.y_m, float(detected), math.nan))
        if target_mps is not None:
            msg = AccelStamped()
            msg.header.stamp = self.node.get_clock().now().to_msg()
            msg.accel.linear.x = max(-ACCEL_MPS2, min(ACCEL_MPS2, 2.0 * (target_mps - v)))
            self.pub.publish(msg)

    def run_for(self, seconds: float, target_mps: float | None,
                until: Callable[[], bool] | None = None) -> None:
        end = time.monotonic() + seconds
        next_s = time.monotonic()
        while time.monotonic() < end and not (until is not None and until()):
            self.tick(target_mps)
            next_s += PERIOD_S
            time.sleep(max(0.0, next_s - time.monotonic()))

    def hang_bridge(self, seconds: float, target_mps: float) -> None:
        """
        Stop the bridge's process (SIGSTOP: every thread, every lock held) for ``seconds``.

        The commands go on meanwhile (the controller does not know), and after SIGCONT.
        """
        if self.bridge is not None and self.bridge.poll() is None:
            os.kill(self.bridge.pid, signal.SIGSTOP)
            try:
                self.run_for(seconds, target_mps)
            finally:
                os.kill(self.bridge.pid, signal.SIGCONT)

    def kill_bridge(self) -> None:
        if self.bridge is not None and self.bridge.poll() is None:
            os.kill(self.bridge.pid, signal.SIGKILL)
            self.bridge.wait()

    def close(self) -> None:
        if self.bridge is not None and self.bridge.poll() is None:
            self.bridge.send_signal(signal.SIGINT)
            try:
                self.bridge.wait(10.0)
            except subprocess.TimeoutExpired:
                self.bridge.kill()
        self.drives.stop()
        self.node.destroy_node()
        self.bus.close()


def run_bridge_crash(cls: Any, injections: int, seed: int, out_dir: Path | None,
                     bound: StopBound, log: Callable[[str], None] = print
                     ) -> tuple[dict[str, Any], list[InjectionResult],
                                list[tuple[np.ndarray, np.ndarray]], float]:
    """Run the class (module docstring); return (summary, results, speed windows, wall s)."""
    start_wall = time.monotonic()
    rng = random.Random(f'{seed}:{cls.name}')
    context = Context()
    rclpy.init(context=context)
    rig = BridgeProcessRig(context)
    results: list[InjectionResult] = []
    windows: list[tuple[np.ndarray, np.ndarray]] = []
    marks: list[tuple[float, float]] = []
    try:
        for i in range(injections):
            v = rng.uniform(*SPEED_RANGE_MPS)
            cruise_s = rng.uniform(*CRUISE_S)
            notes = []
            log_path = None if out_dir is None else out_dir / f'{cls.name}_bridge.log'
            if not rig.start_bridge(log_path):
                notes.append(f'the bridge did not enable the drives in {START_ATTEMPTS} tries')
            rig.run_for(v / ACCEL_MPS2 + 3.0, v,
                        until=lambda: abs(rig.body_velocity()[0] - v) < 0.03)
            rig.run_for(cruise_s, v)
            if abs(rig.body_velocity()[0]) < MOVING_MPS:
                notes.append('the chair was not moving at the injection: void')
            t_inject = time.monotonic()
            said = []  # what the injection was (not a failure)
            if cls.name == HANG_CLASS:
                hang_s = rng.uniform(*HANG_S)
                said.append(f'hung {hang_s:.2f} s')
                rig.hang_bridge(hang_s, v)
                rig.run_for(bound.detect_bound_s + OBSERVE_EXTRA_S, v)
                rig.kill_bridge()  # the next injection starts a fresh bridge
            else:
                rig.kill_bridge()
                rig.run_for(bound.detect_bound_s + OBSERVE_EXTRA_S, v)
            t_request = time.monotonic()  # the next request: the bridge's restart
            trace = Trace.from_rows(rig.rows, rig.track_m)
            r = measure_injection(trace, i, t_inject, t_request, bound, cls.expect,
                                  cls.tracking_bound_m)
            r.notes = notes + said + r.notes + ['no bag: the drives and the bridge run in two '
                                                'processes without a recorder']
            r.passed = r.passed and not notes
            results.append(r)
            marks.append((t_inject, t_request))
            w = trace.window(t_inject - 1.0, t_inject + 4.0)
            windows.append((w.t_s - t_inject, w.speed))
            log(f'  {cls.name} #{i}: v {r.v_inject_mps:.2f} m/s, detect '
                f'{"-" if r.detection_s is None else f"{r.detection_s:.3f} s"}, still '
                f'{"-" if r.time_to_standstill_s is None else f"{r.time_to_standstill_s:.3f} s"}'
                f', {r.distance_m:.3f} m (d_max {r.d_max_m:.3f}), peak {r.peak_speed_mps:.2f}, '
                f'{"PASS" if r.passed else "FAIL"}'
                f'{": " + "; ".join(r.notes[:-1]) if r.notes[:-1] else ""}')
    finally:
        rig.close()
        rclpy.try_shutdown(context=context)
    summary = summarise_class(results, bound, cls.expect, cls.tracking_bound_m)
    summary['description'] = cls.description
    summary['bags_intact'] = None  # nothing recorded: say so rather than "intact"
    return summary, results, windows, time.monotonic() - start_wall


def bridge_values() -> dict[str, Any]:
    """Return the bridge parameters of this class (for its stop bound)."""
    values = params_for_node([config_dir() / BRIDGE_FILE], CAN_BRIDGE.node_name)
    return dict(CAN_BRIDGE.resolve(values), **{'drives.heartbeat_timeout_s': 1.0})

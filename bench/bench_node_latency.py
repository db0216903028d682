"""
Latency from publishing a pose to receiving the ``accel_cmd`` over DDS, two processes, 100 Hz.

Usage::

    .venv/bin/python bench/bench_node_latency.py [--samples 2000] [--rate-hz 100] [--blocks 10]
                                                 [--json OUT]

The driver (this process) publishes ``reference``, ``odom`` and ``pose`` at ``--rate-hz`` to
two other processes started in the same run:

- the baseline, a bare relay node (this file with ``--relay``): subscribes ``pose`` and
  publishes an ``accel_cmd`` with the same stamp at once;
- the installed ``controller`` executable (ITC, ``control_period_s`` = 1 / rate), tracking: the
  pose follows the reference, so every pose is a full control step.

The latency of a sample is the driver's ``time.perf_counter_ns`` from just before publishing a
pose to the reception of the ``accel_cmd`` with its stamp.  Relay and controller are measured
in alternating blocks so that both see the same machine load; the result is a markdown table
with p50 and p99 of each and their ratio (the aim: controller p99 <= 5 ms and <= 1.3x the
relay's).  DDS stays on loopback in a domain of its own.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time
from typing import Sequence

# Loopback and a domain of this run, before rclpy is imported anywhere.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from geometry_msgs.msg import AccelStamped  # noqa: E402,I100
from nav_msgs.msg import Odometry  # noqa: E402

from wheelchair_control.core.geometry import Pose  # noqa: E402,I100
from wheelchair_control.nodes.common import reliable  # noqa: E402
from wheelchair_control.nodes.conversions import (ns_to_stamp, platform_odometry,  # noqa: E402
                                                  yaw_to_quaternion)

BIN = Path(sys.executable).parent
SPEED_MPS = 0.4
A_M = 0.25
#: Poses sent before measuring, per block (discovery, first steps) .
WARMUP = 50
#: Wall-time limits [s].
DISCOVERY_TIMEOUT_S = 30.0
DRAIN_S = 0.5


class Relay(Node):
    """The baseline: ``pose`` in, ``accel_cmd`` with the same stamp out, at once."""

    def __init__(self) -> None:
        super().__init__('relay')
        qos = reliable(10)
        self._pub = self.create_publisher(AccelStamped, 'accel_cmd', qos)
        self.create_subscription(Odometry, 'pose', self._on_pose, qos)

    def _on_pose(self, msg: Odometry) -> None:
        out = AccelStamped()
        out.header = msg.header
        self._pub.publish(out)


def run_relay(args: Sequence[str]) -> int:
    """Run the relay node until interrupted."""
    rclpy.init(args=list(args))
    node = None
    try:
        node = Relay()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


class Driver(Node):
    """Publishes the inputs of one target namespace at a fixed rate and times the replies."""

    def __init__(self, rate_hz: float) -> None:
        super().__init__('latency_driver')
        self.period_ns = round(1e9 / rate_hz)
        qos = reliable(10)
        self.pubs = {}
        for ns in ('relay', 'ctrl'):
            self.pubs[ns] = {name: self.create_publisher(Odometry, f'/{ns}/{name}', qos)
                             for name in ('reference', 'odom', 'pose')}
            self.create_subscription(AccelStamped, f'/{ns}/accel_cmd', self._receiver(ns), qos)
        self.sent: dict[tuple[str, int], int] = {}
        self.latency_ns: dict[str, list[int]] = {'relay': [], 'ctrl': []}
        self.target = 'relay'
        self.measure = False
        self.count = 0
        self._k = 0
        self._t0_ns = time.time_ns()
        self.create_timer(1.0 / rate_hz, self._tick)

    def _receiver(self, ns: str):
        def receive(msg: AccelStamped) -> None:
            now = time.perf_counter_ns()
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            sent = self.sent.pop((ns, stamp), None)
            if sent is not None:
                self.latency_ns[ns].append(now - sent)
        return receive

    def _tick(self) -> None:
        """Publish reference, odom and pose of the next step to the current target."""
        self._k += 1
        stamp_ns = self._t0_ns + self._k * self.period_ns
        stamp = ns_to_stamp(stamp_ns)
        t = self._k * self.period_ns / 1e9
        x_c = SPEED_MPS * t
        pubs = self.pubs[self.target]
        ref = Odometry()
        ref.header.stamp = stamp
        ref.pose.pose.position.x = x_c + A_M
        ref.pose.pose.orientation = yaw_to_quaternion(0.0)
        ref.twist.twist.linear.x = SPEED_MPS
        pubs['reference'].publish(ref)
        odom = platform_odometry(Pose(x_c, 0.0, 0.0), SPEED_MPS, 0.0, stamp, 'odom',
                                 'base_link')
        pubs['odom'].publish(odom)
        pose = platform_odometry(Pose(x_c, 0.0, 0.0), 0.0, 0.0, stamp, 'odom', 'base_link')
        if self.measure:
            self.sent[(self.target, stamp_ns)] = time.perf_counter_ns()
        pubs['pose'].publish(pose)
        self.count += 1


def _spin_until(executor, done, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f'timed out waiting for {what}')
        executor.spin_once(timeout_sec=0.01)


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=dict(os.environ), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def measure(samples: int, rate_hz: float, blocks: int) -> dict[str, np.ndarray]:
    """Return the latencies [ms] of ``relay`` and ``ctrl``, ``samples`` each."""
    relay = _start([sys.executable, str(Path(__file__).resolve()), '--relay', '--ros-args',
                    '-r', '__ns:=/relay'])
    controller = _start([str(BIN / 'controller'), '--ros-args', '-r', '__ns:=/ctrl',
                         '-p', f'control_period_s:={1.0 / rate_hz}',
                         '-p', 'diagnostics_period_s:=1.0'])
    rclpy.init()
    driver = Driver(rate_hz)
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    try:
        _spin_until(executor, lambda: all(
            driver.count_subscribers(f'/{ns}/pose') > 0
            and driver.count_publishers(f'/{ns}/accel_cmd') > 0 for ns in ('relay', 'ctrl')),
            DISCOVERY_TIMEOUT_S, 'the relay and the controller')
        per_block = max(1, samples // blocks)
        for block in range(2 * blocks):
            driver.target = ('relay', 'ctrl')[block % 2]
            driver.measure = False
            start = driver.count
            _spin_until(executor, lambda: driver.count - start >= WARMUP, DISCOVERY_TIMEOUT_S,
                        'warm-up')
            driver.measure = True
            start = driver.count
            _spin_until(executor, lambda: driver.count - start >= per_block,
                        10.0 + 2.0 * per_block / rate_hz, 'a block')
            driver.measure = False
            end = time.monotonic() + DRAIN_S
            _spin_until(executor, lambda: time.monotonic() > end, DRAIN_S + 1.0, 'drain')
        lost = len(driver.sent)
        if lost:
            print(f'warning: {lost} poses got no accel_cmd', file=sys.stderr)
        return {ns: np.array(v, dtype=float) / 1e6 for ns, v in driver.latency_ns.items()}
    finally:
        executor.shutdown()
        driver.destroy_node()
        rclpy.try_shutdown()
        _stop(controller)
        _stop(relay)


def table(lat: dict[str, np.ndarray], rate_hz: float) -> tuple[str, dict]:
    """Return the markdown table and the figures as a dict."""
    figures = {}
    for ns in ('relay', 'ctrl'):
        values = lat[ns]
        figures[ns] = {'samples': int(len(values)), 'p50_ms': float(np.percentile(values, 50)),
                       'p99_ms': float(np.percentile(values, 99)),
                       'max_ms': float(values.max())}
    ratio_p50 = figures['ctrl']['p50_ms'] / figures['relay']['p50_ms']
    ratio_p99 = figures['ctrl']['p99_ms'] / figures['relay']['p99_ms']
    figures['ratio'] = {'p50': ratio_p50, 'p99': ratio_p99}
    lines = [f'pose -> accel_cmd over DDS, two processes, {rate_hz:g} Hz '
             f'(ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, loopback)', '',
             '| path | samples | p50 [ms] | p99 [ms] | max [ms] |',
             '|---|---:|---:|---:|---:|']
    for ns, label in (('relay', 'bare relay (baseline)'), ('ctrl', 'controller (ITC + MRAC)')):
        f = figures[ns]
        lines.append(f'| {label} | {f["samples"]} | {f["p50_ms"]:.3f} | {f["p99_ms"]:.3f} | '
                     f'{f["max_ms"]:.3f} |')
    lines.append(f'| controller / relay | | {ratio_p50:.2f}x | {ratio_p99:.2f}x | |')
    return '\n'.join(lines), figures


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (or, with ``--relay``, the relay node)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if '--relay' in argv:
        argv.remove('--relay')
        return run_relay(argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--samples', type=int, default=2000, help='samples per path')
    parser.add_argument('--rate-hz', type=float, default=100.0, help='pose rate [Hz]')
    parser.add_argument('--blocks', type=int, default=10, help='alternating blocks per path')
    parser.add_argument('--json', type=Path, help='write the figures here')
    args = parser.parse_args(argv)
    text, figures = table(measure(args.samples, args.rate_hz, args.blocks), args.rate_hz)
    print(text)
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + '\n', encoding='utf-8')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

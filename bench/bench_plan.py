"""
Benchmark of a plan on ``plan`` (issue 15, item 7): what a large plan costs, and where.

Run: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_plan.py`` (or
``make bench``).  Two tables:

- the build of the largest plan allowed (``MAX_PLAN_POSES`` poses, ``MAX_PLAN_LENGTH_M``
  long) on the plan worker, phase by phase (median of a few runs), beside what rclpy's own
  deserialization of the same message costs (the executor did that first, before the fix);
- the node on the lean executor with a 50 Hz reference while that plan and a plan of
  100,000 poses arrive: the longest single wake of the executor (``spin_once``: callbacks
  plus waiting for the GIL), the longest gap between two references, the references that
  came against those due, and how long until the plan was built and followed.

These machines are shared: the absolute times wander with the load, so the load average is
printed beside them.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message

from wheelchair_control.core.param_specs import TRAJECTORY_PUBLISHER
from wheelchair_control.core.path_reference import (MAX_PLAN_LENGTH_M, MAX_PLAN_POSES,
                                                    poses_from_orientations)
from wheelchair_control.core.reference_publisher import path_trajectory, reference_path
from wheelchair_control.nodes.common import make_executor, reliable
from wheelchair_control.nodes.trajectory_publisher import (path_message, plan_arrays,
                                                           TrajectoryPublisher)

REPEATS = 3
RATE_HZ = 50.0
#: Wall-time limit of one node run [s].
RUN_TIMEOUT_S = 120.0


def path_msg(count: int, step_m: float) -> Path:
    """Return a straight ``nav_msgs/Path`` of ``count`` poses ``step_m`` apart, from x = 1 m."""
    msg = Path()
    msg.header.frame_id = 'odom'
    for i in range(count):
        pose = PoseStamped()
        pose.header.frame_id = 'odom'
        pose.pose.position.x = 1.0 + i * step_m
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def largest() -> Path:
    """Return the largest plan allowed: the most poses, the longest."""
    return path_msg(MAX_PLAN_POSES, 0.999 * MAX_PLAN_LENGTH_M / (MAX_PLAN_POSES - 1))


def build_phases(raw: bytes) -> dict[str, float]:
    """Return the median time of each phase of the worker's build of ``raw`` [s]."""
    values = TRAJECTORY_PUBLISHER.resolve({})
    runs: dict[str, list[float]] = {}
    for _ in range(REPEATS):
        t = [time.perf_counter()]
        positions, quaternions = plan_arrays(raw)
        t.append(time.perf_counter())
        poses = poses_from_orientations(positions, quaternions)
        t.append(time.perf_counter())
        trajectory = path_trajectory(poses, None, values)
        t.append(time.perf_counter())
        samples = reference_path(trajectory, values['path_resolution_s'])
        t.append(time.perf_counter())
        path_message(samples, 'odom')
        t.append(time.perf_counter())
        deserialize_message(raw, Path)
        t.append(time.perf_counter())
        names = ('read the CDR', 'check the poses', 'build the reference', 'sample the path',
                 'path message', '(rclpy deserialize_message)')
        for name, a, b in zip(names, t, t[1:]):
            runs.setdefault(name, []).append(b - a)
    return {name: statistics.median(v) for name, v in runs.items()}


class Listener(Node):
    """Notes when each reference arrived (monotonic) and publishes plans."""

    def __init__(self, **kwargs) -> None:
        super().__init__('bench_planner', **kwargs)
        self.arrivals: list[float] = []
        self.pub = self.create_publisher(Path, 'plan', reliable(10))
        self.create_subscription(Odometry, 'reference',
                                 lambda msg: self.arrivals.append(time.monotonic()),
                                 reliable(100))


def node_run(plan: Path, until: str) -> dict[str, float]:
    """Send ``plan`` to a running node; measure the executor until it is ``until``."""
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    node = TrajectoryPublisher(context=context, parameter_overrides=[
        Parameter('trajectory.type', value='line'), Parameter('trajectory.length_m', value=50.0),
        Parameter('trajectory.speed_mps', value=0.5), Parameter('publish_rate_hz', value=RATE_HZ)])
    listener = Listener(context=context)
    executor = make_executor(context)
    executor.add_node(node)
    executor.add_node(listener)
    try:
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while len(listener.arrivals) < 10 or not node.count_subscribers('plan'):
            executor.spin_once(timeout_sec=0.01)
        listener.pub.publish(plan)
        sent = time.monotonic()
        longest = 0.0
        built = done = None
        while done is None and time.monotonic() < deadline:
            start = time.monotonic()
            executor.spin_once(timeout_sec=0.01)
            longest = max(longest, time.monotonic() - start)
            now = time.monotonic()
            if built is None and node.worker.built >= 1:
                built = now
            counts = node.core.counters()
            if (until == 'followed' and node.plans >= 1) or \
                    (until == 'refused' and counts['plans_refused'] >= 1):
                done = now
        end = done if done is not None else time.monotonic()
        arrivals = [t for t in listener.arrivals if sent <= t <= end]
        gaps = [b - a for a, b in zip([sent] + arrivals, arrivals + [end])]
        return {'wake_max_s': longest, 'gap_max_s': max(gaps), 'refs': len(arrivals),
                'refs_due': RATE_HZ * (end - sent),
                'built_s': (built - sent) if built is not None else float('nan'),
                'done_s': end - sent}
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
        context.try_shutdown()


def main() -> int:
    """Print both tables."""
    print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    raw = serialize_message(largest())
    print(f'\nthe largest plan: {MAX_PLAN_POSES} poses, {MAX_PLAN_LENGTH_M:g} m, '
          f'{len(raw) / 1e6:.2f} MB serialized; worker phases, median of {REPEATS}:')
    phases = build_phases(raw)
    for name, seconds in phases.items():
        print(f'  {name:32s} {seconds * 1e3:9.1f} ms')
    total = sum(v for k, v in phases.items() if not k.startswith('('))
    print(f'  {"total on the worker":32s} {total * 1e3:9.1f} ms')
    print(f'\nthe node at {RATE_HZ:g} Hz on the lean executor:')
    for label, plan, until in (('largest plan allowed', largest(), 'followed'),
                               ('plan of 100,000 poses', path_msg(100_000, 0.01), 'refused')):
        r = node_run(plan, until)
        print(f'  {label}: longest executor wake {r["wake_max_s"] * 1e3:.1f} ms, longest '
              f'reference gap {r["gap_max_s"] * 1e3:.1f} ms, {r["refs"]} references of '
              f'{r["refs_due"]:.0f} due; built after {r["built_s"]:.2f} s, {until} after '
              f'{r["done_s"]:.2f} s')
    print(f'load average {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

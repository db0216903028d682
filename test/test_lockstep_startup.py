"""
A lockstep start over real DDS, the three installed executables as separate processes.

The start that froze ``sim.launch.py``: the trajectory publisher waits for ``~/start``
(``wait_for_start: true``) while ``/clock`` stands at its first state; before the fix the
reference of ``~/start`` was only published on the next tick of the simulated clock, which
waits for the first command, which waits for that reference: ``/clock`` stayed at 1 s.  Now
the run starts, and once the trajectory has finished ``/clock`` stops advancing.
"""

from __future__ import annotations

from geometry_msgs.msg import AccelStamped
import pytest
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from test_node_support import (CONFIG, DISCOVERY_TIMEOUT_S, executor_for, fresh_domain,
                               node_processes, NodeProcess, ros_context, spin_for, spin_until)

from wheelchair_control.nodes.common import latched, reliable

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Wall time a run of the short line may take at most here [s].
RUN_TIMEOUT_S = 60.0
#: Window over which /clock messages are counted after the end [s].
QUIET_WINDOW_S = 2.0


class Watcher(Node):
    """Counts /clock and accel_cmd messages; follows the end of the trajectory."""

    def __init__(self, **kwargs) -> None:
        super().__init__('lockstep_watcher', **kwargs)
        self.clocks: list[int] = []
        self.commands = 0
        self.finished = False
        self.create_subscription(Clock, '/clock', self._on_clock, reliable(100))
        self.create_subscription(AccelStamped, 'accel_cmd', self._on_command, reliable(100))
        self.create_subscription(Bool, 'trajectory_publisher/finished', self._on_finished,
                                 latched())

    def _on_clock(self, msg: Clock) -> None:
        self.clocks.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_command(self, msg: AccelStamped) -> None:
        self.commands += 1

    def _on_finished(self, msg: Bool) -> None:
        self.finished = self.finished or msg.data


def _args(node: str, *extra: str) -> list[str]:
    return ['--ros-args', '--params-file', str(CONFIG / f'{node}.yaml'), *extra]


def test_wait_for_start_then_start_runs_to_the_end_and_the_clock_stops(tmp_path):
    domain = fresh_domain()
    with ros_context(domain) as context, node_processes() as procs:
        watcher = Watcher(context=context)
        executor = executor_for(context)
        executor.add_node(watcher)
        short_line = ['-p', 'trajectory.type:=line', '-p', 'trajectory.length_m:=1.0']
        # the order that lost the reference: platform first, the controller last
        procs.append(NodeProcess('sim_platform', _args(
            'sim_platform', '-p', 'lockstep:=true', '-p', 'publish_clock:=true'),
            domain, tmp_path))
        procs.append(NodeProcess('trajectory_publisher', _args(
            'trajectory_publisher', '-p', 'use_sim_time:=true', '-p', 'wait_for_start:=true',
            *short_line), domain, tmp_path))
        procs.append(NodeProcess('controller', _args(
            'controller', '-p', 'use_sim_time:=true', '-p', 'sync_wait_s:=1.0',
            '-r', 'pose:=ground_truth'), domain, tmp_path))
        logs = lambda: '\n'.join(p.output() for p in procs)  # noqa: E731
        start = watcher.create_client(Trigger, 'trajectory_publisher/start')
        assert start.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S), logs()
        spin_until(executor, lambda: bool(watcher.clocks), DISCOVERY_TIMEOUT_S,
                   'the first /clock\n' + logs())
        spin_for(executor, 1.0)
        # waiting for ~/start: the clock holds its first state, nothing is commanded
        assert watcher.commands == 0 and len(set(watcher.clocks)) == 1
        first = watcher.clocks[0]
        future = start.call_async(Trigger.Request())
        spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, '~/start')
        assert future.result().success, future.result().message
        spin_until(executor, lambda: watcher.commands > 0 and max(watcher.clocks) > first,
                   DISCOVERY_TIMEOUT_S, 'the first command after ~/start\n' + logs())
        spin_until(executor, lambda: watcher.finished, RUN_TIMEOUT_S,
                   'the end of the trajectory\n' + logs())
        # the platform steps on until the chair stands still, then holds /clock
        spin_until(executor, lambda: 'trajectory finished: /clock stopped' in logs(),
                   RUN_TIMEOUT_S, 'the platform stopping /clock\n' + logs())
        spin_for(executor, 0.5)
        before = len(watcher.clocks)
        last = max(watcher.clocks)
        spin_for(executor, QUIET_WINDOW_S)
        assert len(watcher.clocks) == before, \
            f'{len(watcher.clocks) - before} /clock messages in {QUIET_WINDOW_S:g} s after the end'
        assert max(watcher.clocks) == last
        # the run covered the 1 m line (2.5 s at 0.4 m/s) and stopped within the settle time
        assert 2.5e9 <= last - first <= 2.5e9 + 4.0e9
        executor.shutdown()

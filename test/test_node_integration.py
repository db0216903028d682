"""
The three installed node executables as separate processes over DDS: the paper's scenario.

In lockstep (``/clock`` from sim_platform, ``use_sim_time`` elsewhere) the tracked MSEs equal
the core simulator's for the same scenario and seed to 1e-6 relative; in real time they are
within 25 % of them.
"""

from __future__ import annotations

import time

from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
import numpy as np
from numpy.testing import assert_allclose
import pytest
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from test_node_support import (CONFIG, DISCOVERY_TIMEOUT_S, executor_for, fresh_domain,
                               node_processes, NodeProcess, ros_context, spin_for, spin_until)

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.nodes.bringup import metrics_window_s, TopicSamples
from wheelchair_control.nodes.common import latched, reliable

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.realtime]

SEED = 4
#: Control period of the scenario [s], and how long before a state ~/start is called [s].
PERIOD_S = 0.1
START_LEAD_S = 0.04
#: Wall-time limit of one run of the scenario (25.7 s simulated) [s].
RUN_TIMEOUT_S = 120.0


def _params_file(node: str) -> list[str]:
    return ['--params-file', str(CONFIG / f'{node}.yaml')]


class Collector(Node):
    """Records accel_cmd, ground_truth, reference and the end of the trajectory."""

    def __init__(self, **kwargs) -> None:
        super().__init__('integration_collector', **kwargs)
        self.samples = TopicSamples()
        self.finished = False
        qos = reliable(1000)
        for topic, cls in (('accel_cmd', AccelStamped), ('ground_truth', Odometry),
                           ('reference', Odometry)):
            self.create_subscription(cls, topic, self._adder(topic), qos)
        self.create_subscription(Bool, 'trajectory_publisher/finished', self._on_finished,
                                 latched())

    def _adder(self, topic):
        return lambda msg: self.samples.add(topic, msg)

    def _on_finished(self, msg: Bool) -> None:
        self.finished = self.finished or msg.data


def _core_metrics(seed: int):
    params = resolve_scenario(get_scenario('paper-table1'), [
        CONFIG / 'controller.yaml', CONFIG / 'trajectory_publisher.yaml',
        CONFIG / 'sim_platform.yaml'])
    return params, run_once(params, 'itc', seed).metrics


def _run_scenario(tmp_path, lockstep: bool):
    tmp_path.mkdir(parents=True, exist_ok=True)
    domain = fresh_domain()
    params, core = _core_metrics(SEED)
    sim_time = 'true' if lockstep else 'false'
    with ros_context(domain) as context, node_processes() as procs:
        collector = Collector(context=context)
        executor = executor_for(context)
        executor.add_node(collector)
        collector.create_subscription(Odometry, 'odom', lambda msg: None, reliable(10))
        procs.append(NodeProcess('controller', [
            '--ros-args', *_params_file('controller'), '-p', f'use_sim_time:={sim_time}',
            '-p', f'sync_wait_s:={1.0 if lockstep else 0.0}', '-r', 'pose:=ground_truth'],
            domain, tmp_path))
        traj_args = ['--ros-args', *_params_file('trajectory_publisher'),
                     '-p', f'use_sim_time:={sim_time}']
        if not lockstep:
            traj_args += ['-p', 'wait_for_start:=true']
        procs.append(NodeProcess('trajectory_publisher', traj_args, domain, tmp_path))
        spin_until(executor, lambda: (collector.count_publishers('/reference') > 0
                                      and collector.count_publishers('/accel_cmd') > 0),
                   DISCOVERY_TIMEOUT_S, 'controller and trajectory_publisher')
        spin_for(executor, 1.0)  # and let them discover each other
        procs.append(NodeProcess('sim_platform', [
            '--ros-args', *_params_file('sim_platform'), '-p', f'seed:={SEED}',
            '-p', f'lockstep:={sim_time}', '-p', f'publish_clock:={sim_time}',
            '-p', 'lockstep_min_subscribers:=2'],
            domain, tmp_path))
        spin_until(executor, lambda: (collector.count_publishers('/ground_truth') > 0
                                      and collector.count_subscribers('/ground_truth') > 1),
                   DISCOVERY_TIMEOUT_S, 'sim_platform')
        if not lockstep:
            _start_in_phase(collector, executor)
        spin_until(executor, lambda: collector.finished, RUN_TIMEOUT_S,
                   'the end of the trajectory\n' + '\n'.join(p.output() for p in procs))
        spin_for(executor, 0.5)
        executor.shutdown()
    a_m = params['controller']['geometry.a_m']
    duration = make_trajectory(params['trajectory_publisher']).duration_s
    dt = params['controller']['control_period_s']
    metrics = collector.samples.metrics(a_m, metrics_window_s(duration, dt))
    return metrics, core, collector.samples


def _start_in_phase(collector: Collector, executor) -> None:
    """
    Call ``~/start`` :data:`START_LEAD_S` before a state of the platform is due.

    The core simulator starts the reference and the platform at the same instant; the
    platform's states are stamped on a grid of the control period in system time, so the
    test aims the start just before a grid instant instead of anywhere in the period.
    """
    start = collector.create_client(Trigger, 'trajectory_publisher/start')
    assert start.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
    spin_for(executor, 1.0)  # let the reference writer match the controller's reader
    spin_until(executor, lambda: bool(collector.samples.truth), DISCOVERY_TIMEOUT_S,
               'a state of the platform')
    last_ns = max(collector.samples.truth)
    now_ns = time.time_ns()
    period_ns = round(PERIOD_S * 1e9)
    next_ns = last_ns + ((now_ns - last_ns) // period_ns + 2) * period_ns
    spin_for(executor, (next_ns - round(START_LEAD_S * 1e9) - time.time_ns()) / 1e9)
    future = start.call_async(Trigger.Request())
    spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, '~/start')
    assert future.result().success, future.result().message


def _mses(m):
    return [m.mse_x, m.mse_y, m.mse_theta]


def test_lockstep_processes_equal_the_core_simulator(tmp_path):
    metrics, core, _ = _run_scenario(tmp_path, lockstep=True)
    assert metrics.samples == core.samples
    assert_allclose(_mses(metrics), _mses(core), rtol=1e-6)


def test_real_time_processes_within_25_percent_of_the_core_simulator(tmp_path):
    # A real-time run over three processes can come out empty when the shared machine stalls
    # the start (no command paired with a pose and a reference): that run says nothing about
    # tracking, so it is run once more; the figures of a run that did track are never retried.
    try:
        metrics, core, samples = _run_scenario(tmp_path / 'first', lockstep=False)
    except RuntimeError:
        metrics, core, samples = _run_scenario(tmp_path / 'second', lockstep=False)
    stamps = np.array(sorted(samples.accel))
    start_s = (stamps[0] - min(samples.reference)) / 1e9
    largest_gap_s = np.diff(stamps).max() / 1e9
    context = (f'reference started {start_s:.3f} s before the first command; largest gap '
               f'between commands {largest_gap_s:.3f} s (a loaded machine delays real time)')
    assert abs(metrics.samples - core.samples) <= 3, context
    assert_allclose(_mses(metrics), _mses(core), rtol=0.25, err_msg=context)

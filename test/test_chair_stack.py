"""
``chair_stack``: controller, CAN bridge and trajectory publisher in one process, one executor.

On python-can's virtual bus with two simulated CiA 402 drives: the stack enables the drives
and tracks the reference (the wheels turn, the commands flow); ``--help`` lists the parameters
of the three nodes; bad configuration stops it naming the parameter.
"""

from __future__ import annotations

import subprocess
import sys
import uuid

from nav_msgs.msg import Odometry
import pytest
from rclpy.node import Node
from test_node_support import CONFIG, DISCOVERY_TIMEOUT_S, fresh_domain, ros_context, \
    ros_env, spin_until

from wheelchair_control.can.bridge_core import RunState
from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.sim_drive import SimDriveParams
from wheelchair_control.can.sim_drives import start_sim_drives
from wheelchair_control.core.control_loop import Mode
from wheelchair_control.core.param_specs import CONTROLLER, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node
from wheelchair_control.nodes.chair_stack import ChairStack
from wheelchair_control.nodes.common import make_executor, reliable
from wheelchair_control.nodes.lean_executor import LeanExecutor

pytestmark = [pytest.mark.ros, pytest.mark.realtime, pytest.mark.slow]

STACK = [sys.executable, '-m', 'wheelchair_control.nodes.chair_stack']


class Localisation(Node):
    """Republishes the bridge's ``odom`` as ``pose`` (a localisation that trusts the wheels)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('localisation', **kwargs)
        self._pub = self.create_publisher(Odometry, 'pose', reliable(10))
        self.create_subscription(Odometry, 'odom', self._pub.publish, reliable(10))


def test_the_stack_enables_the_drives_and_tracks():
    channel = f'chair-stack-{uuid.uuid4().hex}'
    drives = start_sim_drives(channel, [1, 2], params=[SimDriveParams(),
                                                       SimDriveParams(mounted_inverted=True)])
    bridge = params_for_node([CONFIG / 'can_bridge_sim.yaml'], CAN_BRIDGE.node_name)
    bridge.update({'can.channel': channel, 'autostart': True})
    overrides = {
        CAN_BRIDGE.node_name: bridge,
        CONTROLLER.node_name: params_for_node([CONFIG / 'controller_chair.yaml'],
                                              CONTROLLER.node_name),
        TRAJECTORY_PUBLISHER.node_name: {
            **params_for_node([CONFIG / 'trajectory_publisher_chair.yaml'],
                              TRAJECTORY_PUBLISHER.node_name), 'wait_for_start': False},
    }
    try:
        with ros_context(fresh_domain()) as context:
            stack = ChairStack(context=context, overrides=overrides)
            localisation = Localisation(context=context)
            executor = make_executor(context)
            assert isinstance(executor, LeanExecutor)
            for node in stack.nodes + [localisation]:
                executor.add_node(node)
            try:
                spin_until(executor, lambda: stack.bridge.run_state is RunState.ENABLED,
                           DISCOVERY_TIMEOUT_S, 'the drives enabled')
                spin_until(executor, lambda: stack.controller.loop.mode is Mode.TRACKING
                           and stack.controller.loop.steps > 50, DISCOVERY_TIMEOUT_S,
                           f'tracking ({stack.controller.loop.status(0.0, 0.0).message})')
                assert stack.bridge.run_state is RunState.ENABLED, stack.bridge.fault_reason
                assert all(abs(d.velocity_inc_s) > 0 for d in drives.drives.values())
                assert executor.wakes > 0 and executor.callbacks > 100
            finally:
                executor.shutdown()
                localisation.destroy_node()
                stack.destroy()
    finally:
        drives.stop()


def test_help_lists_the_parameters_of_the_three_nodes():
    proc = subprocess.run(STACK + ['--help'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    for spec in (CONTROLLER, CAN_BRIDGE, TRAJECTORY_PUBLISHER):
        assert f'node {spec.node_name}:' in proc.stdout
        assert all(p.name in proc.stdout for p in spec.params)


def test_bad_configuration_stops_it_naming_the_parameter():
    proc = subprocess.run(STACK + ['--ros-args', '-p', 'itc.k_x:=900.0'],
                          env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=DISCOVERY_TIMEOUT_S)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert 'itc.k_x' in proc.stderr and 'Traceback' not in proc.stderr


def test_a_controller_jerk_limit_that_is_not_the_bridges_stops_it_naming_both():
    proc = subprocess.run(
        STACK + ['--ros-args', '--params-file', str(CONFIG / 'controller_chair.yaml'),
                 '--params-file', str(CONFIG / 'can_bridge_sim.yaml'),
                 '-p', 'controller:limits.angular.max_jerk:=7.0'],
        env=ros_env(fresh_domain()), capture_output=True, text=True,
        timeout=DISCOVERY_TIMEOUT_S)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert ("'limits.angular.max_jerk' of the controller (7)" in proc.stderr
            and "'limits.angular.z.max_jerk' (20)" in proc.stderr), proc.stderr
    assert 'Traceback' not in proc.stderr

"""Parameters of the nodes on real rclpy: declared from the spec, loaded, changed, refused."""

from __future__ import annotations

import subprocess

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from test_node_support import (CONFIG, DISCOVERY_TIMEOUT_S, executor_for, find_executable,
                               fresh_domain, node_processes, NodeProcess, ros_context, ros_env,
                               spin_until)

from wheelchair_control.core.control_loop import Mode
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node
from wheelchair_control.nodes.controller import Controller
from wheelchair_control.nodes.ros_params import descriptor
from wheelchair_control.nodes.sim_platform import SimPlatform
from wheelchair_control.nodes.trajectory_publisher import TrajectoryPublisher

pytestmark = pytest.mark.ros

NODES = [(Controller, CONTROLLER), (TrajectoryPublisher, TRAJECTORY_PUBLISHER),
         (SimPlatform, SIM_PLATFORM)]
TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
         'double': ParameterType.PARAMETER_DOUBLE, 'string': ParameterType.PARAMETER_STRING,
         'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
         'int_array': ParameterType.PARAMETER_INTEGER_ARRAY,
         'string_array': ParameterType.PARAMETER_STRING_ARRAY}


@pytest.fixture
def context():
    with ros_context(fresh_domain()) as ctx:
        yield ctx


@pytest.mark.parametrize('node_class, spec', NODES, ids=[s.node_name for _, s in NODES])
def test_every_parameter_is_declared_with_its_descriptor(context, node_class, spec):
    node = node_class(context=context)
    try:
        for p in spec.params:
            assert node.has_parameter(p.name), p.name
            desc = node.describe_parameter(p.name)
            assert desc.type == TYPES[p.type], p.name
            assert desc.read_only == p.read_only, p.name
            assert desc.description == p.describe(), p.name
            if p.units:
                assert f'[{p.units}]' in desc.description
            value = node.get_parameter(p.name).value
            expected = p.default
            assert (list(value) if p.type.endswith('array') else value) == expected, p.name
            if p.type == 'double' and p.min_value is not None:
                (rng,) = desc.floating_point_range
                assert (rng.from_value, rng.to_value) == (p.min_value, p.max_value), p.name
            if p.type == 'int' and p.min_value is not None:
                (rng,) = desc.integer_range
                assert (rng.from_value, rng.to_value) == (p.min_value, p.max_value), p.name
            if p.choices:
                assert ', '.join(p.choices) in desc.additional_constraints
    finally:
        node.destroy_node()


def test_descriptor_of_an_array_names_its_element_range_and_length():
    spec = CONTROLLER.by_name()['itc.theta_init']
    desc = descriptor(spec)
    assert 'each element in [-10, 50]' in desc.additional_constraints
    assert 'exactly 4 elements' in desc.additional_constraints


def test_params_file_is_loaded_at_start_up():
    path = CONFIG / 'controller_chair.yaml'
    context = Context()
    rclpy.init(context=context, domain_id=fresh_domain(),
               args=['--ros-args', '--params-file', str(path)])
    try:
        node = Controller(context=context)
        expected = params_for_node([path], 'controller')
        assert node.get_parameter('itc.k_y').value == 3.0      # not the default 1.0
        assert node.get_parameter('bias.omega_b_radps').value == 0.11
        config = node.loop.controller.config
        assert config.itc_gains.k_y == 3.0
        # issue 18's drive-lag model and lead reach the core (all 0 by default)
        assert (config.mrac_v.drive_tau_s, config.mrac_omega.drive_tau_s) == (0.15, 0.3)
        assert (config.lead_v_s, config.lead_omega_s) == (0.2, 0.2)
        assert node.params.values == CONTROLLER.resolve(expected)
        node.destroy_node()
    finally:
        context.try_shutdown()


def _get_remote(node: Node, executor, target: str, names: list[str]) -> list:
    client = node.create_client(GetParameters, f'/{target}/get_parameters')
    assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
    future = client.call_async(GetParameters.Request(names=names))
    spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, 'get_parameters')
    return future.result().values


@pytest.mark.realtime
def test_params_file_loaded_by_the_installed_executable(tmp_path):
    domain = fresh_domain()
    with ros_context(domain) as context, node_processes() as procs:
        procs.append(NodeProcess('trajectory_publisher', [
            '--ros-args', '--params-file', str(CONFIG / 'trajectory_publisher_chair.yaml')],
            domain, tmp_path))
        node = Node('param_probe', context=context)
        executor = executor_for(context)
        executor.add_node(node)
        values = _get_remote(node, executor, 'trajectory_publisher',
                             ['trajectory.speed_mps', 'trajectory.type', 'wait_for_start'])
        assert values[0].double_value == 0.45
        assert values[1].string_value == 'line'
        assert values[2].bool_value is True
        executor.shutdown()


def _set(node: Node, executor, target: str, name: str, value: ParameterValue):
    client = node.create_client(SetParameters, f'/{target}/set_parameters')
    assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
    future = client.call_async(request)
    spin_until(executor, future.done, DISCOVERY_TIMEOUT_S, 'set_parameters')
    return future.result().results[0]


def _double(value: float) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)


@pytest.mark.realtime
def test_runtime_changes_through_the_parameter_service(context):
    controller = Controller(context=context)
    probe = Node('param_probe', context=context)
    executor = executor_for(context)
    executor.add_node(controller)
    executor.add_node(probe)
    try:
        accepted = _set(probe, executor, 'controller', 'itc.k_x', _double(2.0))
        assert accepted.successful, accepted.reason
        assert controller.loop.controller.config.itc_gains.k_x == 2.0

        too_big = _set(probe, executor, 'controller', 'itc.k_x', _double(500.0))
        assert not too_big.successful
        assert 'itc.k_x' in too_big.reason
        assert controller.get_parameter('itc.k_x').value == 2.0

        unstable = _set(probe, executor, 'controller', 'itc.k_x', _double(30.0))
        assert not unstable.successful
        assert 'sampled-loop limit' in unstable.reason

        read_only = _set(probe, executor, 'controller', 'geometry.a_m', _double(0.3))
        assert not read_only.successful
        assert 'read-only' in read_only.reason

        kind = _set(probe, executor, 'controller', 'controller_type', ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value='ktc'))
        assert kind.successful, kind.reason
        assert controller.loop.values['controller_type'] == 'ktc'
        assert controller.loop.mode is Mode.IDLE
    finally:
        executor.shutdown()
        controller.destroy_node()
        probe.destroy_node()


@pytest.mark.parametrize('override, name', [('itc.k_x:=500.0', 'itc.k_x'),
                                            ('itc.k_x:=1', 'itc.k_x'),
                                            ('controller_type:=pid', 'controller_type')])
def test_bad_configuration_stops_the_executable_naming_the_parameter(override, name):
    domain = fresh_domain()
    proc = subprocess.run([str(find_executable('controller')), '--ros-args', '-p', override],
                          env=ros_env(domain), capture_output=True, text=True,
                          timeout=DISCOVERY_TIMEOUT_S)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert name in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_help_lists_the_parameters():
    proc = subprocess.run([str(find_executable('sim_platform')), '--help'], capture_output=True,
                          text=True, timeout=DISCOVERY_TIMEOUT_S)
    assert proc.returncode == 0
    for p in SIM_PLATFORM.params:
        assert p.name in proc.stdout


@pytest.mark.realtime
def test_platform_refuses_runtime_changes_of_its_model(context):
    platform = SimPlatform(context=context)
    probe = Node('param_probe', context=context)
    executor = executor_for(context)
    executor.add_node(platform)
    executor.add_node(probe)
    try:
        refused = _set(probe, executor, 'sim_platform', 'paper.k_v', _double(1.3))
        assert not refused.successful and 'start-up' in refused.reason
        accepted = _set(probe, executor, 'sim_platform', 'cmd_timeout_s', _double(0.2))
        assert accepted.successful, accepted.reason
        assert platform.params.values['cmd_timeout_s'] == 0.2
    finally:
        executor.shutdown()
        platform.destroy_node()
        probe.destroy_node()


def test_a_typo_of_a_parameter_stops_the_node_naming_both(context):
    """Issue 17 item 5: ``-p itc.kx:=5.0`` was ignored without a word."""
    from rclpy.parameter import Parameter
    from wheelchair_control.core.errors import ConfigError
    with pytest.raises(ConfigError, match="'itc.kx'.*did you mean 'itc.k_x'"):
        Controller(context=context, parameter_overrides=[Parameter('itc.kx', value=5.0)])


def test_an_unknown_parameter_far_from_any_is_only_warned(context):
    from rclpy.parameter import Parameter
    from wheelchair_control.nodes.ros_params import check_overrides
    node = Controller(context=context,
                      parameter_overrides=[Parameter('some_other_nodes_setting', value=1)])
    try:
        # the rclpy internal the check reads (no public accessor in rclpy 7.1)
        assert 'some_other_nodes_setting' in node._parameter_overrides
        assert check_overrides(node, CONTROLLER) == ['some_other_nodes_setting']
    finally:
        node.destroy_node()


def test_can_bridge_help_prints_usage_and_starts_nothing(capsys):
    from wheelchair_control.nodes.can_bridge import main
    main(['can_bridge', '--help'])
    out = capsys.readouterr().out
    assert out.startswith('usage: can_bridge') and 'cmd_timeout_s' in out
    assert not rclpy.ok()

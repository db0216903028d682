"""
The chair: trajectory_publisher, controller and the CAN bridge to the motor drives (Table 2).

``ros2 launch wheelchair_control chair.launch.py [namespace:=...] [use_sim_time:=false]
[controller_params_file:=...] [trajectory_params_file:=...] [can_bridge_params_file:=...]
[can_interface:=socketcan] [can_channel:=can0] [pose_topic:=...] [single_process:=false]``

``ros2 launch wheelchair_control chair.launch.py --show-args`` lists the arguments with their
descriptions and defaults.  The controller's ``pose`` comes from the localisation
(``pose_topic``, default ``localization/pose``); ``odom`` (encoder odometry) and the execution
of ``accel_cmd`` come from the CAN bridge.  The trajectory publisher waits for ``~/start``
(``wait_for_start`` in its chair params file).  ``can_interface`` and ``can_channel`` override
the bridge's params file only when given (empty: the file's ``can.interface`` /
``can.channel``).  The params files are read here and given to each node as its parameters
(their ``/**`` entries, then those under the node's name): a file's top-level key is the bare
node name, which rcl would not match to a node in a namespace.  ``single_process:=true`` runs
the three nodes in one ``chair_stack`` process on one executor (less CPU: BENCHMARKS.md), with
the same names, topics, services and parameters (written to a params file of their fully
qualified names).
"""

from __future__ import annotations

import os
import tempfile

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from wheelchair_control.can.bridge_params import check_controller_matches_bridge
from wheelchair_control.core.params import params_for_node, write_params_file

PACKAGE = 'wheelchair_control'


def _can_overrides(context: LaunchContext) -> dict[str, str]:
    """Return the bridge's ``can.*`` parameters given as launch arguments (empty ones skipped)."""
    overrides = {}
    for argument, parameter in (('can_interface', 'can.interface'),
                                ('can_channel', 'can.channel')):
        value = LaunchConfiguration(argument).perform(context).strip()
        if value:
            overrides[parameter] = value
    return overrides


def _file_params(context: LaunchContext, argument: str, node_name: str) -> dict[str, object]:
    """Return the parameters of ``node_name`` in the params file named by ``argument``."""
    return params_for_node([LaunchConfiguration(argument).perform(context)], node_name)


def _node_params(context: LaunchContext) -> dict[str, dict[str, object]]:
    """
    Return each node's parameters from its params file, checked against each other.

    The controller's copy of the bridge's jerk limits must be the bridge's (its braking
    prediction without odometry follows them): a pair of files that disagree stops the launch
    with the parameter's name.
    """
    nodes = {
        'can_bridge': _file_params(context, 'can_bridge_params_file', 'can_bridge'),
        'trajectory_publisher': _file_params(context, 'trajectory_params_file',
                                             'trajectory_publisher'),
        'controller': _file_params(context, 'controller_params_file', 'controller'),
    }
    check_controller_matches_bridge(nodes['controller'], nodes['can_bridge'])
    return nodes


def _single_process(context: LaunchContext) -> list[Node]:
    """Return the one ``chair_stack`` process, its three nodes' parameters in one file."""
    namespace = LaunchConfiguration('namespace').perform(context).strip('/')
    prefix = f'/{namespace}/' if namespace else '/'
    sim_time = LaunchConfiguration('use_sim_time').perform(context).lower() == 'true'
    nodes = _node_params(context)
    nodes['can_bridge'].update(_can_overrides(context))
    handle, path = tempfile.mkstemp(prefix='chair_stack_', suffix='.yaml')
    os.close(handle)
    write_params_file(path, {prefix + name: {**values, 'use_sim_time': sim_time}
                             for name, values in nodes.items()})
    return [Node(package=PACKAGE, executable='chair_stack', namespace=namespace or None,
                 output='screen', parameters=[path],
                 remappings=[('pose', LaunchConfiguration('pose_topic'))])]


def _nodes(context: LaunchContext) -> list[Node]:
    """Return the chair's nodes, the launch arguments resolved."""
    if LaunchConfiguration('single_process').perform(context).lower() == 'true':
        return _single_process(context)
    namespace = LaunchConfiguration('namespace')
    sim_time = {'use_sim_time': ParameterValue(LaunchConfiguration('use_sim_time'),
                                               value_type=bool)}
    params = _node_params(context)
    return [
        Node(package=PACKAGE, executable='can_bridge', name='can_bridge', namespace=namespace,
             output='screen',
             parameters=[params['can_bridge'], sim_time, _can_overrides(context)]),
        Node(package=PACKAGE, executable='trajectory_publisher', name='trajectory_publisher',
             namespace=namespace, output='screen',
             parameters=[params['trajectory_publisher'], sim_time],
             remappings=[('pose', LaunchConfiguration('pose_topic'))]),
        Node(package=PACKAGE, executable='controller', name='controller', namespace=namespace,
             output='screen',
             parameters=[params['controller'], sim_time],
             remappings=[('pose', LaunchConfiguration('pose_topic'))]),
    ]


def generate_launch_description() -> LaunchDescription:
    """Return the chair launch description."""
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='ROS namespace of the three nodes and their topics '
                                          '(empty: none)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              choices=['true', 'false'],
                              description='Use /clock instead of the wall clock (a bag replay '
                                          'or a simulator; false on the chair)'),
        DeclareLaunchArgument('controller_params_file',
                              default_value=os.path.join(config, 'controller_chair.yaml'),
                              description='Params file of the controller (gains, limits, '
                                          'Table 2)'),
        DeclareLaunchArgument('trajectory_params_file',
                              default_value=os.path.join(config,
                                                         'trajectory_publisher_chair.yaml'),
                              description='Params file of the trajectory publisher'),
        DeclareLaunchArgument('can_bridge_params_file',
                              default_value=os.path.join(config, 'can_bridge.yaml'),
                              description='Params file of the CAN bridge (drives, geometry, '
                                          'limits, timeouts)'),
        DeclareLaunchArgument('can_interface', default_value='',
                              description='python-can interface of the bridge, e.g. socketcan '
                                          "(empty: the params file's can.interface)"),
        DeclareLaunchArgument('can_channel', default_value='',
                              description='CAN channel of the bridge, e.g. can0 '
                                          "(empty: the params file's can.channel)"),
        DeclareLaunchArgument('pose_topic', default_value='localization/pose',
                              description='nav_msgs/Odometry pose of base_link (C) from the '
                                          "localisation, remapped to the controller's and the "
                                          "trajectory publisher's pose"),
        DeclareLaunchArgument('single_process', default_value='false',
                              choices=['true', 'false'],
                              description='Run the three nodes in one chair_stack process on '
                                          'one executor (less CPU)'),
        OpaqueFunction(function=_nodes),
    ])

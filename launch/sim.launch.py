"""
Simulation: trajectory_publisher, controller and sim_platform (the paper's section 4.1 scenario).

``ros2 launch wheelchair_control sim.launch.py [controller_params_file:=...]
[trajectory_params_file:=...] [platform_params_file:=...] [use_sim_time:=true]``

With ``use_sim_time:=true`` the platform runs in lockstep and publishes ``/clock`` (faster
than real time, deterministic); otherwise it runs on the wall clock.  The controller's ``pose``
is the platform's ``ground_truth``.  Without launch, ``wheelchair-bringup sim`` runs the same.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'wheelchair_control'


def generate_launch_description() -> LaunchDescription:
    """Return the simulation launch description."""
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    controller_params = LaunchConfiguration('controller_params_file')
    trajectory_params = LaunchConfiguration('trajectory_params_file')
    platform_params = LaunchConfiguration('platform_params_file')
    sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    # lockstep: a pose waits for the reference and odometry of its own stamp
    sync_wait = ParameterValue(PythonExpression(
        ["1.0 if '", LaunchConfiguration('use_sim_time'), "'.lower() == 'true' else 0.0"]),
        value_type=float)
    return LaunchDescription([
        DeclareLaunchArgument('controller_params_file',
                              default_value=os.path.join(config, 'controller.yaml'),
                              description='Params file of the controller'),
        DeclareLaunchArgument('trajectory_params_file',
                              default_value=os.path.join(config, 'trajectory_publisher.yaml'),
                              description='Params file of the trajectory publisher'),
        DeclareLaunchArgument('platform_params_file',
                              default_value=os.path.join(config, 'sim_platform.yaml'),
                              description='Params file of the simulated platform'),
        DeclareLaunchArgument('use_sim_time', default_value='true',
                              description='Lockstep with /clock from sim_platform'),
        Node(package=PACKAGE, executable='sim_platform', name='sim_platform', output='screen',
             parameters=[platform_params, {'lockstep': sim_time, 'publish_clock': sim_time}]),
        Node(package=PACKAGE, executable='trajectory_publisher', name='trajectory_publisher',
             output='screen', parameters=[trajectory_params, {'use_sim_time': sim_time,
                                                              'wait_for_start': False}],
             remappings=[('pose', 'ground_truth')]),
        Node(package=PACKAGE, executable='controller', name='controller', output='screen',
             parameters=[controller_params, {'use_sim_time': sim_time,
                                             'sync_wait_s': sync_wait}],
             remappings=[('pose', 'ground_truth')]),
    ])

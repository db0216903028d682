"""
The chair: trajectory_publisher, controller and the CAN bridge to the motor drives (Table 2).

``ros2 launch wheelchair_control chair.launch.py [controller_params_file:=...]
[trajectory_params_file:=...] [can_bridge_params_file:=...] [pose_topic:=...]``

The controller's ``pose`` comes from the localisation (``pose_topic``, default
``localization/pose``); ``odom`` (encoder odometry) and the execution of ``accel_cmd`` come
from the CAN bridge.  The trajectory publisher waits for ``~/start`` (``wait_for_start`` in
its chair params file).
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'wheelchair_control'


def generate_launch_description() -> LaunchDescription:
    """Return the chair launch description."""
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    return LaunchDescription([
        DeclareLaunchArgument('controller_params_file',
                              default_value=os.path.join(config, 'controller_chair.yaml'),
                              description='Params file of the controller'),
        DeclareLaunchArgument('trajectory_params_file',
                              default_value=os.path.join(config,
                                                         'trajectory_publisher_chair.yaml'),
                              description='Params file of the trajectory publisher'),
        DeclareLaunchArgument('can_bridge_params_file',
                              default_value=os.path.join(config, 'can_bridge.yaml'),
                              description='Params file of the CAN bridge'),
        DeclareLaunchArgument('pose_topic', default_value='localization/pose',
                              description='nav_msgs/Odometry pose of base_link (C)'),
        Node(package=PACKAGE, executable='can_bridge', name='can_bridge', output='screen',
             parameters=[LaunchConfiguration('can_bridge_params_file')]),
        Node(package=PACKAGE, executable='trajectory_publisher', name='trajectory_publisher',
             output='screen', parameters=[LaunchConfiguration('trajectory_params_file')]),
        Node(package=PACKAGE, executable='controller', name='controller', output='screen',
             parameters=[LaunchConfiguration('controller_params_file')],
             remappings=[('pose', LaunchConfiguration('pose_topic'))]),
    ])

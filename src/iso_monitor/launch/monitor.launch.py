"""The live monitor beside any running loop (iso_rig, iso_sim_rig, the topic paths): per-mode
eta, corner frequency and damping on a sliding window, once a second.

    ros2 launch iso_monitor monitor.launch.py
    ros2 launch iso_monitor monitor.launch.py params_file:=/path/my_monitor.yaml

It only subscribes, so it may run on any machine of the graph (docs/lab_network.md). The
default params_file is the package's monitor.yaml (a 10 s window, WARN beyond 15 %).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('iso_monitor'), 'config',
                                  'monitor.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with an iso_monitor: section'),
        Node(package='iso_monitor', executable='iso_monitor',
             parameters=[LaunchConfiguration('params_file')], output='screen'),
    ])

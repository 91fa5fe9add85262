"""Simulated bringup: the plant simulator and the isotropic controller.

    ros2 launch iso_plant_sim sim_bringup.launch.py
    ros2 launch iso_plant_sim sim_bringup.launch.py params_file:=/path/sim_realtime.yaml
    ros2 launch iso_plant_sim sim_bringup.launch.py composed:=true

params_file holds one section per node (iso_plant_sim:, iso_controller:); the default is
the package's sim_lockstep.yaml (10 kHz lockstep, the paper's design). composed:=true runs
both nodes in one process (iso_sim_bringup), which carries about three times the lockstep
rate of two processes (docs/performance.md).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('iso_plant_sim'), 'config',
                                  'sim_lockstep.yaml')
    params_file = LaunchConfiguration('params_file')
    composed = LaunchConfiguration('composed')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with iso_plant_sim: and iso_controller: sections'),
        DeclareLaunchArgument('composed', default_value='false',
                              description='run both nodes in one process'),
        Node(package='iso_plant_sim', executable='iso_plant_sim', name='iso_plant_sim',
             parameters=[params_file], output='screen', condition=UnlessCondition(composed)),
        Node(package='iso_controller', executable='iso_controller_node', name='iso_controller',
             parameters=[params_file], output='screen', condition=UnlessCondition(composed)),
        Node(package='iso_plant_sim', executable='iso_sim_bringup', parameters=[params_file],
             output='screen', condition=IfCondition(composed)),
    ])

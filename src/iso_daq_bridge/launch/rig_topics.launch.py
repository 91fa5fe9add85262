"""The rig over topics: iso_daq_bridge and iso_controller_node, two processes over DDS (the
path to watch every topic of, up to about 1 kHz; faster targets want iso_rig:
rig_in_process.launch.py).

    ros2 launch iso_daq_bridge rig_topics.launch.py
    ros2 launch iso_daq_bridge rig_topics.launch.py params_file:=/path/my_rig.yaml

params_file holds one section per node (iso_daq_bridge:, iso_controller:); the default is the
package's rig_topics.yaml (1 kHz, udp on 127.0.0.1:47100, the controller on the bridge's
sensor_frame topic).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('iso_daq_bridge'), 'config',
                                  'rig_topics.yaml')
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with iso_daq_bridge: and iso_controller: '
                                          'sections'),
        Node(package='iso_daq_bridge', executable='iso_daq_bridge', name='iso_daq_bridge',
             parameters=[params_file], output='screen'),
        Node(package='iso_controller', executable='iso_controller_node',
             name='iso_controller', parameters=[params_file], output='screen'),
    ])

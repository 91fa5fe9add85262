"""The rig in one process: iso_rig (the bridge and the controller, the loop in a process of
its own), optionally with the emulated target on loopback.

    ros2 launch iso_daq_bridge rig_in_process.launch.py
    ros2 launch iso_daq_bridge rig_in_process.launch.py params_file:=/path/my_rig.yaml
    ros2 launch iso_daq_bridge rig_in_process.launch.py emulator:=true rate_hz:=10000.0

params_file holds one section per node (iso_daq_bridge:, iso_controller:); the default is the
package's rig_in_process.yaml (10 kHz, udp on 127.0.0.1:47100, the paper's design).
emulator:=true also runs iso_rig_emulator against it (free-running at rate_hz, which must be
the params file's sample_rate_hz, a 10 Hz sine on the base): a try-out without hardware.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackagePrefix


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('iso_daq_bridge'), 'config',
                                  'rig_in_process.yaml')
    params_file = LaunchConfiguration('params_file')
    emulator = LaunchConfiguration('emulator')
    rate_hz = LaunchConfiguration('rate_hz')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with iso_daq_bridge: and iso_controller: '
                                          'sections'),
        DeclareLaunchArgument('emulator', default_value='false',
                              description='also run the emulated target on loopback'),
        DeclareLaunchArgument('rate_hz', default_value='10000.0',
                              description="the emulator's rate: the params file's "
                                          'sample_rate_hz'),
        Node(package='iso_daq_bridge', executable='iso_rig', parameters=[params_file],
             output='screen'),
        # The emulator is a plain program (no ROS node): started as a process.
        ExecuteProcess(cmd=[PathJoinSubstitution([FindPackagePrefix('iso_daq_bridge'), 'lib',
                                                  'iso_daq_bridge', 'iso_rig_emulator']),
                            '--mode', 'realtime', '--rate-hz', rate_hz,
                            '--excitation', 'sine', '--frequency-hz', '10'],
                       output='screen', condition=IfCondition(emulator)),
    ])

"""The simulated rig on the rig's in-process loop: iso_sim_rig (the simulator and the
controller in one process), free-running against the wall clock like hardware, or lockstep.

    ros2 launch iso_plant_sim sim_in_process.launch.py
    ros2 launch iso_plant_sim sim_in_process.launch.py params_file:=/path/my_sim.yaml

params_file holds one section per node (iso_plant_sim:, iso_controller:); the default is the
package's sim_in_process.yaml (10 kHz realtime, a random base excitation, the paper's
design). Its clock_mode: lockstep runs the same loop as fast as the machine goes.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('iso_plant_sim'), 'config',
                                  'sim_in_process.yaml')
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with iso_plant_sim: and iso_controller: '
                                          'sections'),
        Node(package='iso_plant_sim', executable='iso_sim_rig', parameters=[params_file],
             output='screen'),
    ])

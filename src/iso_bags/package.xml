<?xml version="1.0"?>
<package format="3">
  <name>iso_bags</name>
  <version>0.1.0</version>
  <description>Bag tools of the isolation suite (record, replay, re-run through the controller, transmissibility analysis) and their library; no part of the rig's control path.</description>
  <maintainer email="dev@example.com">iso_isolation developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the recorder and the replay node -->
  <exec_depend>rclpy</exec_depend>
  <!-- message types of the session topics (recorded, replayed, decoded) -->
  <exec_depend>iso_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- the topic contract, the mechanism model, the controller core (re-run, analysis) -->
  <exec_depend>iso_controller</exec_depend>
  <!-- the typestore finds the installed iso_interfaces .msg files through the ament index -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

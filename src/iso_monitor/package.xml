<?xml version="1.0"?>
<package format="3">
  <name>iso_monitor</name>
  <version>0.1.0</version>
  <description>Live monitor of the isolation suite: per-mode eta, corner frequency and damping of the running loop on a sliding window, its transmissibility and health, and a WARN when a mode leaves its design; off the rig's control path.</description>
  <maintainer email="dev@example.com">iso_isolation developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- the batch, design, report and transmissibility messages -->
  <exec_depend>iso_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- the topic contract, QoS, parameters, the design's filter and eq. 27 -->
  <exec_depend>iso_controller</exec_depend>
  <!-- the estimator iso_analyze uses -->
  <exec_depend>iso_bags</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- the launch file -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

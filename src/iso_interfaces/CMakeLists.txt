cmake_minimum_required(VERSION 3.16)
project(iso_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorCommand.msg"
  "msg/ControllerStatus.msg"
  "msg/SensorFrame.msg"
  "msg/BridgeStatus.msg"
  "msg/SensorFrameBatch.msg"
  "msg/ActuatorCommandBatch.msg"
  "msg/RigInfo.msg"
  "msg/RecorderProgress.msg"
  "msg/ControllerDesign.msg"
  "msg/MonitorReport.msg"
  "msg/ModalTransmissibility.msg"
  "srv/SetPayload.srv"
  "srv/LoadIdentification.srv"
  "srv/IdentifyPayload.srv"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

cmake_minimum_required(VERSION 3.8)
project(g2p_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)
find_package(ament_cmake_python REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/QuadKinematics.msg"
  "msg/TendonState.msg"
  "msg/Activation.msg"
  "msg/MotorCommand.msg"
  "msg/TrialResult.msg"
  "srv/Babble.srv"
  "srv/Refine.srv"
  "action/Babbling.action"
  "action/Refinement.action"
  DEPENDENCIES std_msgs builtin_interfaces action_msgs
)

# Pure-Python helpers every node package shares (names, parameters, QoS, kinematics).
ament_python_install_package(g2p_common)
ament_python_install_package(g2p_commander)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

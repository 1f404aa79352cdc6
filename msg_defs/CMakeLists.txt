cmake_minimum_required(VERSION 3.16)
project(gait_support_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ContactPoint.msg"
  "msg/FootLoad.msg"
  "msg/GaitState.msg"
  "msg/SupportLayout.msg"
  "msg/SupportContributions.msg"
  "msg/DecompositionStatus.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

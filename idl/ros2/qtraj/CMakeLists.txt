# ROS 2 interface package "qtraj" (colcon build): the package name must stay "qtraj" so that the
# DDS type names are qtraj::msg::dds_::<Type>_, as in idl/qtraj.idl. Not built by qtraj's own
# CMake (no ROS 2 on the build machine); tests/contract/check_contract.py keeps it in step.
cmake_minimum_required(VERSION 3.16)
project(qtraj)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  msg/RequestId.msg msg/SolveStatus.msg
  msg/PlanRequest.msg msg/PlanFeedback.msg msg/CancelRequest.msg msg/PlanReply.msg
  msg/MpcOpenRequest.msg msg/MpcRequest.msg msg/MpcReply.msg msg/ServerStatus.msg)
ament_export_dependencies(rosidl_default_runtime)
ament_package()

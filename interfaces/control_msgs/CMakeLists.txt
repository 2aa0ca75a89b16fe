cmake_minimum_required(VERSION 3.5)

project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

include(${CMAKE_CURRENT_SOURCE_DIR}/../python_includes.cmake)
tcp_point_python_includes(builtin_interfaces std_msgs sensor_msgs trajectory_msgs geometry_msgs
  action_msgs unique_identifier_msgs service_msgs)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/GripperCommand.msg
  msg/JointComponentTolerance.msg
  msg/JointTolerance.msg
  action/FollowJointTrajectory.action
  action/GripperCommand.action
  action/ParallelGripperCommand.action
  DEPENDENCIES
    action_msgs
    builtin_interfaces
    sensor_msgs
    std_msgs
    trajectory_msgs
)
ament_export_dependencies(rosidl_default_runtime)
ament_package()

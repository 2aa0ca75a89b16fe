cmake_minimum_required(VERSION 3.5)

project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

include(${CMAKE_CURRENT_SOURCE_DIR}/../python_includes.cmake)
tcp_point_python_includes(builtin_interfaces std_msgs geometry_msgs service_msgs)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/TF2Error.msg
  msg/TFMessage.msg
  DEPENDENCIES
    builtin_interfaces
    geometry_msgs
)
ament_export_dependencies(rosidl_default_runtime)
ament_package()

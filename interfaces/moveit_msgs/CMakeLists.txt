cmake_minimum_required(VERSION 3.5)

project(moveit_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# MoveItErrorCodes uses only primitive types: no other package's Python typesupport target
# to point at this venv's include directories (python_includes.cmake), so the build leaves
# TCP_PYTHON_INCLUDE_DIRS unread here (CMake says so in a warning).
rosidl_generate_interfaces(${PROJECT_NAME}
  msg/MoveItErrorCodes.msg
)
ament_export_dependencies(rosidl_default_runtime)
ament_package()

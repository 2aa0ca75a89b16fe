cmake_minimum_required(VERSION 3.5)

project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

# The PyPI wheels' CMake exports name the Python and numpy include directories of the
# machine that built them; point every imported Python typesupport target at this build's.
if(DEFINED TCP_PYTHON_INCLUDE_DIRS)
  foreach(_dep builtin_interfaces std_msgs sensor_msgs trajectory_msgs geometry_msgs
      action_msgs unique_identifier_msgs service_msgs)
    if(TARGET ${_dep}::${_dep}__rosidl_generator_py)
      set_target_properties(${_dep}::${_dep}__rosidl_generator_py PROPERTIES
        INTERFACE_INCLUDE_DIRECTORIES "${TCP_PYTHON_INCLUDE_DIRS}")
    endif()
  endforeach()
endif()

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

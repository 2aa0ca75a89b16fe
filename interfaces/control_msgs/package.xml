<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>control_msgs</name>
  <version>5.8.0</version>
  <description>
    The part of control_msgs 5.8.0 (the Jazzy release) that tcp_muscle_control serves:
    the GripperCommand, ParallelGripperCommand and FollowJointTrajectory actions and their
    messages, field for field as upstream. Built into the pip environment only; a ROS install
    uses the distribution's control_msgs (COLCON_IGNORE keeps colcon away from this copy).
  </description>
  <maintainer email="maintainers@tcp-muscle-control.invalid">tcp_muscle_control maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>sensor_msgs</depend>
  <depend>std_msgs</depend>
  <depend>trajectory_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>

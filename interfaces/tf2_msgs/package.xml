<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.4</version>
  <description>
    The messages of tf2_msgs 0.36.4 (the Jazzy release of ros2/geometry2): TFMessage, which
    the hand publishes on /tf and /tf_static, and TF2Error, field for field as upstream.
    Built into the pip environment only; a ROS install uses the distribution's tf2_msgs
    (COLCON_IGNORE keeps colcon away from this copy).
  </description>
  <maintainer email="maintainers@tcp-muscle-control.invalid">tcp_muscle_control maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>

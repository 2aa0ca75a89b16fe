<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>moveit_msgs</name>
  <version>2.6.0</version>
  <description>
    One message of moveit_msgs 2.6.0 (the Jazzy release of moveit/moveit_msgs):
    MoveItErrorCodes, field for field and constant for constant as upstream. pymoveit2's
    GripperCommand imports it (to describe failures), and the tests drive the hand with that
    client on the pip path, where PyPI has no moveit_msgs. Built into the pip environment
    only, for the tests; a ROS install uses the distribution's moveit_msgs (COLCON_IGNORE
    keeps colcon away from this copy).
  </description>
  <maintainer email="maintainers@tcp-muscle-control.invalid">tcp_muscle_control maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>

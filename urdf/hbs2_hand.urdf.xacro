<?xml version="1.0"?>
<!--
  The HBS 2.0 hand alone, for viewing, for the pip path's description publisher and for
  tests: it only instantiates the macro on a root link of its own, <prefix>hand_mount.
  Robots include hbs2_hand_macro.urdf.xacro and call the macro on their own link instead
  (doc/description.md).

    xacro hbs2_hand.urdf.xacro prefix:=left_
-->
<robot name="hbs2_hand" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="prefix" default=""/>
  <xacro:include filename="hbs2_hand_macro.urdf.xacro"/>

  <link name="$(arg prefix)hand_mount"/>
  <xacro:hbs2_hand prefix="$(arg prefix)" parent="$(arg prefix)hand_mount">
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </xacro:hbs2_hand>
</robot>

<?xml version="1.0"?>
<!--
  The HBS 2.0 hand as a xacro macro: robots include this file and call the macro.

    <xacro:include filename="$(find tcp_muscle_control)/urdf/hbs2_hand_macro.urdf.xacro"/>
    <xacro:hbs2_hand prefix="left_" parent="tool0">
      <origin xyz="0 0 0" rpy="0 0 0"/>
    </xacro:hbs2_hand>

  prefix: starts every link and joint name (two hands fit one URDF); give the load-cell
    driver the same frame_prefix, so its frame_ids (<prefix><finger>_load_cell) are links here.
  parent: the link the palm is mounted on (an arm's flange); the origin block places the
    palm frame (wrist face, +z towards the fingertips) in it.

  One actuated joint, <prefix>hand_grip (0 = open, 1 = closed; effort = the fingers' summed
  force, N), and a <mimic> of it for every finger joint, the multiplier from the joint's
  travel. Every number comes from hbs2_hand_dimensions.yaml, which the physics model reads
  too; see doc/description.md.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">

  <!-- Read now (not lazily): the path is relative to this file, which is the one being read
       only while it is included. -->
  <xacro:property name="hbs2_dims" lazy_eval="false"
                  value="${xacro.load_yaml('hbs2_hand_dimensions.yaml')}"/>

  <xacro:macro name="hbs2_cylinder_inertial" params="mass radius length">
    <inertial>
      <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
      <mass value="${mass}"/>
      <inertia ixx="${mass * (3 * radius ** 2 + length ** 2) / 12}" ixy="0" ixz="0"
               iyy="${mass * (3 * radius ** 2 + length ** 2) / 12}" iyz="0"
               izz="${mass * radius ** 2 / 2}"/>
    </inertial>
  </xacro:macro>

  <xacro:macro name="hbs2_box_inertial" params="mass size z">
    <inertial>
      <origin xyz="0 0 ${z}" rpy="0 0 0"/>
      <mass value="${mass}"/>
      <inertia ixx="${mass * (size[1] ** 2 + size[2] ** 2) / 12}" ixy="0" ixz="0"
               iyy="${mass * (size[0] ** 2 + size[2] ** 2) / 12}" iyz="0"
               izz="${mass * (size[0] ** 2 + size[1] ** 2) / 12}"/>
    </inertial>
  </xacro:macro>

  <!-- Phalanx i of a finger and, recursively, the ones after it; then the fingertip frame. -->
  <xacro:macro name="hbs2_phalanges" params="prefix finger phalanges index parent_link xyz rpy">
    <xacro:property name="ph" value="${phalanges[index]}"/>
    <xacro:property name="span" value="${hbs2_dims['grip']['upper'] - hbs2_dims['grip']['lower']}"/>
    <link name="${prefix}${finger}_${ph['name']}">
      <visual>
        <origin xyz="0 0 ${ph['length'] / 2}" rpy="0 0 0"/>
        <geometry>
          <cylinder radius="${ph['radius']}" length="${ph['length']}"/>
        </geometry>
        <material name="${prefix}hbs2_phalanx_white"/>
      </visual>
      <collision>
        <origin xyz="0 0 ${ph['length'] / 2}" rpy="0 0 0"/>
        <geometry>
          <cylinder radius="${ph['radius']}" length="${ph['length']}"/>
        </geometry>
      </collision>
      <xacro:hbs2_cylinder_inertial mass="${ph['mass']}" radius="${ph['radius']}"
                                    length="${ph['length']}"/>
    </link>
    <joint name="${prefix}${finger}_${ph['name']}_joint" type="revolute">
      <parent link="${parent_link}"/>
      <child link="${prefix}${finger}_${ph['name']}"/>
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <axis xyz="-1 0 0"/>
      <limit lower="0.0" upper="${ph['travel']}"
             effort="${hbs2_dims['finger_joint']['effort_limit_nm']}"
             velocity="${hbs2_dims['finger_joint']['velocity_limit']}"/>
      <mimic joint="${prefix}hand_grip" multiplier="${ph['travel'] / span}"
             offset="${-hbs2_dims['grip']['lower'] * ph['travel'] / span}"/>
    </joint>
    <xacro:if value="${index + 1 &lt; len(phalanges)}">
      <xacro:hbs2_phalanges prefix="${prefix}" finger="${finger}" phalanges="${phalanges}"
                            index="${index + 1}" parent_link="${prefix}${finger}_${ph['name']}"
                            xyz="0 0 ${ph['length']}" rpy="0 0 0"/>
    </xacro:if>
    <xacro:unless value="${index + 1 &lt; len(phalanges)}">
      <link name="${prefix}${finger}_tip"/>
      <joint name="${prefix}${finger}_tip_joint" type="fixed">
        <parent link="${prefix}${finger}_${ph['name']}"/>
        <child link="${prefix}${finger}_tip"/>
        <origin xyz="0 0 ${ph['length']}" rpy="0 0 0"/>
      </joint>
    </xacro:unless>
  </xacro:macro>

  <xacro:macro name="hbs2_finger" params="prefix finger">
    <xacro:property name="f" value="${hbs2_dims['fingers'][finger]}"/>
    <xacro:property name="cell" value="${hbs2_dims['load_cell']}"/>
    <xacro:hbs2_phalanges prefix="${prefix}" finger="${finger}" phalanges="${f['phalanges']}"
                          index="0" parent_link="${prefix}palm"
                          xyz="${' '.join(str(v) for v in f['base_xyz'])}"
                          rpy="${' '.join(str(v) for v in f['base_rpy'])}"/>
    <link name="${prefix}${finger}_load_cell">
      <visual>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <geometry>
          <box size="${' '.join(str(v) for v in cell['size'])}"/>
        </geometry>
        <material name="${prefix}hbs2_load_cell_grey"/>
      </visual>
      <xacro:hbs2_box_inertial mass="${cell['mass']}" size="${cell['size']}" z="0"/>
    </link>
    <joint name="${prefix}${finger}_load_cell_joint" type="fixed">
      <parent link="${prefix}palm"/>
      <child link="${prefix}${finger}_load_cell"/>
      <origin xyz="${' '.join(str(v) for v in f['load_cell_xyz'])}"
              rpy="${' '.join(str(v) for v in f['load_cell_rpy'])}"/>
    </joint>
  </xacro:macro>

  <xacro:macro name="hbs2_hand" params="prefix parent *origin">
    <xacro:property name="palm" value="${hbs2_dims['palm']}"/>
    <xacro:property name="grip" value="${hbs2_dims['grip']}"/>

    <material name="${prefix}hbs2_palm_grey">
      <color rgba="0.55 0.55 0.58 1.0"/>
    </material>
    <material name="${prefix}hbs2_phalanx_white">
      <color rgba="0.92 0.92 0.90 1.0"/>
    </material>
    <material name="${prefix}hbs2_load_cell_grey">
      <color rgba="0.25 0.25 0.28 1.0"/>
    </material>

    <joint name="${prefix}palm_mount_joint" type="fixed">
      <parent link="${parent}"/>
      <child link="${prefix}palm"/>
      <xacro:insert_block name="origin"/>
    </joint>

    <link name="${prefix}palm">
      <visual>
        <origin xyz="0 0 ${palm['size'][2] / 2}" rpy="0 0 0"/>
        <geometry>
          <box size="${' '.join(str(v) for v in palm['size'])}"/>
        </geometry>
        <material name="${prefix}hbs2_palm_grey"/>
      </visual>
      <collision>
        <origin xyz="0 0 ${palm['size'][2] / 2}" rpy="0 0 0"/>
        <geometry>
          <box size="${' '.join(str(v) for v in palm['size'])}"/>
        </geometry>
      </collision>
      <xacro:hbs2_box_inertial mass="${palm['mass']}" size="${palm['size']}"
                               z="${palm['size'][2] / 2}"/>
    </link>

    <!-- The synergy joint: its child is a frame without geometry or mass, turned in place
         about the palm's z (revolute, so the frame never leaves the palm); its position is
         the grip fraction, its effort the fingers' summed force in N. MoveIt plans and
         monitors this one joint, and every finger joint mimics it. -->
    <link name="${prefix}hand_grip_link"/>
    <joint name="${prefix}hand_grip" type="revolute">
      <parent link="${prefix}palm"/>
      <child link="${prefix}hand_grip_link"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="0 0 1"/>
      <limit lower="${grip['lower']}" upper="${grip['upper']}"
             effort="${grip['effort_limit_n']}" velocity="${grip['velocity_limit']}"/>
    </joint>

    <xacro:hbs2_finger prefix="${prefix}" finger="thumb"/>
    <xacro:hbs2_finger prefix="${prefix}" finger="index"/>
    <xacro:hbs2_finger prefix="${prefix}" finger="middle"/>
    <xacro:hbs2_finger prefix="${prefix}" finger="ring"/>
    <xacro:hbs2_finger prefix="${prefix}" finger="little"/>
  </xacro:macro>

</robot>

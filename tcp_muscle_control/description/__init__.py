"""
The hand's robot description: the xacro files of ``urdf/``, their dimensions and kinematics.

Pure: it never imports rclpy. :mod:`.files` finds and expands the description with the real
xacro, :mod:`.model` reads an expanded URDF with urdf_parser_py (joints, mimics, the
transform of every joint at given positions), :mod:`.moveit` writes the MoveIt files and
computes their collision pairs (doc/description.md). The rule that turns the fingers'
forces and targets into the position of the ``hand_grip`` joint is
:mod:`tcp_muscle_control.control.grip`.
"""

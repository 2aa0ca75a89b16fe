# MoveIt's joint limits of the hand (written by tools/moveit_config from urdf/).
# The grip is a fraction, 0 = open, 1 = closed; its effort is the summed force of
# the fingers, N. The finger joints mimic it and need no limits of their own here.
joint_limits:
  hand_grip:
    has_velocity_limits: true
    max_velocity: 1.0
    has_acceleration_limits: false
    max_acceleration: 0.0
    has_effort_limits: true
    max_effort: 1.0

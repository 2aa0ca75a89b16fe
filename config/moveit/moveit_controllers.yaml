# MoveIt: the hand as one GripperCommand controller (written by tools/moveit_config).
# The action is <controller name>/<action_ns>: here /hand/gripper_cmd.
moveit_controller_manager: moveit_simple_controller_manager/MoveItSimpleControllerManager
moveit_simple_controller_manager:
  controller_names:
    - hand
  hand:
    type: GripperCommand
    action_ns: gripper_cmd
    default: true
    joints:
      - hand_grip
    max_effort: 0.05   # N per finger of gripper_fingers

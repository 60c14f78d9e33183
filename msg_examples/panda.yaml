# Franka Panda, base panda_link0 to the hand; full pose goals on goal_pose.
ik_node:
  ros__parameters:
    urdf_file: package://ik_node/robots/panda.urdf
    # MoveIt's semantic description: the link pairs never checked for self-collision.
    srdf_file: package://ik_node/robots/panda.srdf
    base_link: panda_link0
    tip_link: panda_hand
    method: lm
    orientation_tolerance: 0.0001
    timeout: 0.05

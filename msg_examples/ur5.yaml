# Universal Robots UR5, base_link to tool0; full pose goals on goal_pose.
ik_node:
  ros__parameters:
    urdf_file: package://ik_node/robots/ur5_robot.urdf
    srdf_file: package://ik_node/robots/ur5.srdf
    # UR's home pose, where goals and paths start: the all-zero pose is stretched out,
    # a singularity that a Cartesian path cannot leave in a straight line.
    initial_positions: [0.0, -1.571, 1.571, -1.571, -1.571, 0.0]
    base_link: base_link
    tip_link: tool0
    method: lm

# Universal Robots UR5, base_link to tool0; full pose goals on goal_pose.
ik_node:
  ros__parameters:
    urdf_file: package://ik_node/robots/ur5_robot.urdf
    base_link: base_link
    tip_link: tool0
    method: lm

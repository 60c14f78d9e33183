# A reachable tool0 pose of the UR5:
#   ros2 topic pub --once goal_pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/goal_pose_ur5.yaml)"
header:
  frame_id: base_link
pose:
  position: {x: 0.4868, y: 0.1091, z: 0.4319}
  orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}

# The Panda's "ready" pose, hand pointing down:
#   ros2 topic pub --once goal_pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/goal_pose_panda.yaml)"
header:
  frame_id: panda_link0
pose:
  position: {x: 0.307, y: 0.0, z: 0.59}
  orientation: {x: 1.0, y: 0.0, z: 0.0, w: 0.0}

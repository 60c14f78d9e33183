# A reachable goal for the planar 3-link chain (z must be 0):
#   ros2 topic pub --once goal geometry_msgs/msg/PointStamped "$(cat msg_examples/goal_planar3.yaml)"
header:
  frame_id: base_link
point:
  x: 1.2
  y: 0.8
  z: 0.0

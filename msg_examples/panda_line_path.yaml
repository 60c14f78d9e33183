# A 20 cm line along y through the Panda's "ready" pose (goal_pose_panda.yaml), hand down:
#   ros2 topic pub --once goal_path nav_msgs/msg/Path "$(cat msg_examples/panda_line_path.yaml)"
# The path starts where the arm is (joint_states, the last answer or initial_positions,
# by the seed parameter), goes straight to the first waypoint, then along the line.
header:
  frame_id: panda_link0
poses:
  - pose:
      position: {x: 0.307, y: -0.1, z: 0.59}
      orientation: {x: 1.0, y: 0.0, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.307, y: 0.1, z: 0.59}
      orientation: {x: 1.0, y: 0.0, z: 0.0, w: 0.0}

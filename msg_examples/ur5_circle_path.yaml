# A circle of radius 8 cm in a horizontal plane, tool0 pointing down (the pose of
# goal_pose_ur5.yaml is on it), 16 waypoints, ending where it begins:
#   ros2 topic pub --once goal_path nav_msgs/msg/Path "$(cat msg_examples/ur5_circle_path.yaml)"
# The path starts where the arm is (joint_states, the last answer or initial_positions,
# by the seed parameter), goes straight to the first waypoint, then round the circle.
header:
  frame_id: base_link
poses:
  - pose:
      position: {x: 0.4868, y: 0.1091, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4807, y: 0.1397, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4634, y: 0.1657, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4374, y: 0.1830, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4068, y: 0.1891, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3762, y: 0.1830, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3502, y: 0.1657, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3329, y: 0.1397, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3268, y: 0.1091, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3329, y: 0.0785, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3502, y: 0.0525, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.3762, y: 0.0352, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4068, y: 0.0291, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4374, y: 0.0352, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4634, y: 0.0525, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4807, y: 0.0785, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}
  - pose:
      position: {x: 0.4868, y: 0.1091, z: 0.4319}
      orientation: {x: -0.7071068, y: 0.7071068, z: 0.0, w: 0.0}

# A table under the UR5, as a visualization_msgs/MarkerArray: its top is the plane of
# base_link (z = 0). Load it at start-up (collision_objects_file, see ur5_table.yaml),
# show it in RViz, or publish it to a running node:
#   ros2 topic pub --once --qos-durability transient_local collision_objects \
#     visualization_msgs/msg/MarkerArray "$(cat objects_table_ur5.yaml)"
markers:
  - header: {frame_id: base_link}
    ns: table
    id: 0
    type: 1        # CUBE
    action: 0      # ADD
    pose:
      position: {x: 0.0, y: 0.0, z: -0.05}
      orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
    scale: {x: 2.0, y: 2.0, z: 0.1}
    color: {r: 0.6, g: 0.45, b: 0.3, a: 1.0}

# The UR5 standing on a table: answers are checked against the arm itself and the table.
ik_node:
  ros__parameters:
    urdf_file: package://ik_node/robots/ur5_robot.urdf
    srdf_file: package://ik_node/robots/ur5.srdf
    collision_objects_file: package://ik_node/msg_examples/objects_table_ur5.yaml
    initial_positions: [0.0, -1.571, 1.571, -1.571, -1.571, 0.0]
    base_link: base_link
    tip_link: tool0
    method: lm

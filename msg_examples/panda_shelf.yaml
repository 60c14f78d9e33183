# The Panda before a shelf: answers are checked against the arm itself and the shelf.
ik_node:
  ros__parameters:
    urdf_file: package://ik_node/robots/panda.urdf
    srdf_file: package://ik_node/robots/panda.srdf
    collision_objects_file: package://ik_node/msg_examples/objects_shelf_panda.yaml
    base_link: panda_link0
    tip_link: panda_hand
    method: lm
    orientation_tolerance: 0.0001
    timeout: 0.05

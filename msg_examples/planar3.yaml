# The lecture's planar 3-link chain, the node's built-in default, written out.
#   ros2 run ik_node ik_node --ros-args --params-file msg_examples/planar3.yaml
ik_node:
  ros__parameters:
    link_lengths: [1.0, 1.0, 1.0]
    joint_names: [joint1, joint2, joint3]
    base_link: base_link
    method: lm
    max_iterations: 100
    max_restarts: 100
    timeout: 0.05
    seed: previous

# A 10-link planar chain, 0.3 m links (3 m reach), joints limited to +-2.5 rad.
ik_node:
  ros__parameters:
    link_lengths: [0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]
    lower_limits: [-2.5, -2.5, -2.5, -2.5, -2.5, -2.5, -2.5, -2.5, -2.5, -2.5]
    upper_limits: [2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5]
    base_link: base_link
    method: lm

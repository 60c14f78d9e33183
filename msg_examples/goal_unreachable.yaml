# Out of the planar 3-link chain's 3 m reach: answered with a WARN status, no solution.
header:
  frame_id: base_link
point:
  x: 5.0
  y: 0.0
  z: 0.0

# A shelf in front of the Panda, as a visualization_msgs/MarkerArray in panda_link0:
# two boards, a back wall and two sides around a compartment at x 0.57 .. 0.95 m,
# z 0.2 .. 0.6 m that the hand reaches into. Load it at start-up (collision_objects_file,
# see panda_shelf.yaml), show it in RViz, or publish it on collision_objects.
markers:
  - header: {frame_id: panda_link0}
    ns: shelf
    id: 0          # bottom board
    type: 1
    action: 0
    pose: {position: {x: 0.77, y: 0.0, z: 0.18}, orientation: {w: 1.0}}
    scale: {x: 0.4, y: 0.8, z: 0.04}
    color: {r: 0.8, g: 0.7, b: 0.5, a: 1.0}
  - header: {frame_id: panda_link0}
    ns: shelf
    id: 1          # top board
    type: 1
    action: 0
    pose: {position: {x: 0.77, y: 0.0, z: 0.62}, orientation: {w: 1.0}}
    scale: {x: 0.4, y: 0.8, z: 0.04}
    color: {r: 0.8, g: 0.7, b: 0.5, a: 1.0}
  - header: {frame_id: panda_link0}
    ns: shelf
    id: 2          # back wall
    type: 1
    action: 0
    pose: {position: {x: 0.95, y: 0.0, z: 0.4}, orientation: {w: 1.0}}
    scale: {x: 0.04, y: 0.8, z: 0.48}
    color: {r: 0.8, g: 0.7, b: 0.5, a: 1.0}
  - header: {frame_id: panda_link0}
    ns: shelf
    id: 3          # left side
    type: 1
    action: 0
    pose: {position: {x: 0.77, y: 0.42, z: 0.4}, orientation: {w: 1.0}}
    scale: {x: 0.4, y: 0.04, z: 0.48}
    color: {r: 0.8, g: 0.7, b: 0.5, a: 1.0}
  - header: {frame_id: panda_link0}
    ns: shelf
    id: 4          # right side
    type: 1
    action: 0
    pose: {position: {x: 0.77, y: -0.42, z: 0.4}, orientation: {w: 1.0}}
    scale: {x: 0.4, y: 0.04, z: 0.48}
    color: {r: 0.8, g: 0.7, b: 0.5, a: 1.0}

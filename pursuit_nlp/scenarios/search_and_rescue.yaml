# A search and rescue mission on a 6 x 3 km valley.  A hiker is lost: where they may be is
# a prior heat map (lost_person.npy beside this file, a 120 x 60 raster over the whole
# area: a ridge trail north-west, nothing on the lake), and they wander a little every
# step.  Two no-fly zones: a radio mast (a disc, with clearance) below the ridge and the
# restricted airspace over a quarry (a convex polygon, which also hides what is inside).
# Two kinds of drones take off from the base in the south-west corner and must be back on
# their pads (in a row along the southern edge, half a km apart) at the last step:
#   - two quadcopters, the fleet's model: slow (0.1 per step) with a sharp camera;
#   - two survey drones with their own model: fast (0.25 per step), a wide, less reliable
#     sensor, and a third state, the altitude, that their position does not see (it holds
#     still unless commanded; the planner moves it never, P2 spends nothing on it).
name: search-and-rescue
description: "Lost hiker (heat map) in a 6 x 3 valley, two no-fly zones, two quadcopters and two fast survey drones returning to base"
region:
  lower: [0.0, 0.0]
  upper: [6.0, 3.0]
  keep_out:
    - disc: {center: [2.0, 1.3], radius: 0.3}     # the radio mast
      margin: 0.05
    - polygon: [[2.7, 1.6], [3.2, 1.5], [3.3, 2.4], [2.8, 2.6]]   # the quarry
      blocks_view: true
steps: 40
grid:
  cells: [48, 24]
targets:
  maps:
    - file: lost_person.npy
      region: {lower: [0.0, 0.0], upper: [6.0, 3.0]}
      expected: 1.0                  # one hiker
      diffusion_cov: [[0.002, 0.0], [0.0, 0.002]]
pursuers:
  dynamics:                          # the quadcopters
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
    u_lower: [-1.0, -1.0]
    u_upper: [1.0, 1.0]
  sensing:
    lambda: 6.0
    f0: 0.95
  collision_radius: 0.2
  list:
    - s0: [0.3, 0.2]
      home: [0.3, 0.2]
      home_tolerance: 0.05
    - s0: [0.8, 0.2]
      home: [0.8, 0.2]
      home_tolerance: 0.05
    - s0: [1.3, 0.2, 0.0]
      dynamics:                      # the survey drones: x, y and altitude
        A: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        B: [[0.25, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 0.05]]
        u_lower: [-1.0, -1.0, -1.0]
        u_upper: [1.0, 1.0, 1.0]
        position: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
      sensing: {lambda: 1.5, f0: 0.8}
      home: [1.3, 0.2]
      home_tolerance: 0.05
    - s0: [1.8, 0.2, 0.0]
      dynamics:                      # the same
        A: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        B: [[0.25, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 0.05]]
        u_lower: [-1.0, -1.0, -1.0]
        u_upper: [1.0, 1.0, 1.0]
        position: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
      sensing: {lambda: 1.5, f0: 0.8}
      home: [1.8, 0.2]
      home_tolerance: 0.05
seed: 0

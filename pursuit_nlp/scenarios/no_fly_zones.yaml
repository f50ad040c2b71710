# Three pursuers cover a 6 x 3 rectangle around three no-fly zones: a disc (a tower, with a
# margin of clearance), a box (a building whose inside nobody can see into) and a convex
# polygon (restricted airspace).  The targets drift east, through and past the zones; the
# pursuers go around them.  Pursuers are 2-D point masses, p_{t+1} = p_t + 0.1 u_t,
# u in [-1, 1]^2 (a single integrator, which is what keep-out zones support).
name: no-fly-zones
description: "Three pursuers, three targets and three keep-out zones on a 6 x 3 rectangle"
region:
  lower: [0.0, 0.0]
  upper: [6.0, 3.0]
  keep_out:
    - disc: {center: [2.0, 1.5], radius: 0.5}
      margin: 0.05
    - box: {lower: [4.0, 0.0], upper: [4.5, 1.0]}
      blocks_view: true
    - polygon: [[1.0, 2.0], [1.5, 2.8], [0.5, 2.6]]
steps: 40
grid:
  cells: [60, 30]
targets:
  dynamics:
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
  list:
    - {x0: [0.8, 1.4], w_mean: [1.0, 0.0],  w_cov: [[1.0, 0.0], [0.0, 0.5]]}
    - {x0: [1.5, 0.5], w_mean: [1.0, 0.2],  w_cov: [[0.8, 0.2], [0.2, 0.6]]}
    - {x0: [3.0, 2.5], w_mean: [0.8, -0.4], w_cov: [[0.6, 0.0], [0.0, 0.6]]}
pursuers:
  dynamics:
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
    u_lower: [-1.0, -1.0]
    u_upper: [1.0, 1.0]
  sensing:
    lambda: 1.0
    f0: 1.0
  collision_radius: 0.2
  list:
    - s0: [0.4, 1.5]
    - s0: [0.6, 0.5]
    - s0: [2.6, 2.7]
seed: 0

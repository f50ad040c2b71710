# A search over a prior heat map: a lost person whose position is known only as a
# density (lost_person.npy beside this file, a 120 x 60 raster over the 6 x 3 rectangle),
# wandering a little every step, and a boat drifting east down the valley, a Gaussian
# target as in the paper.  Three pursuers start at the trailhead's car park.
name: heat-map
description: "A lost-person prior heat map (lost_person.npy) mixed with one Gaussian target; 3 pursuers on a 6 x 3 region"
region:
  lower: [0.0, 0.0]
  upper: [6.0, 3.0]
steps: 30
grid:
  cells: [48, 24]
targets:
  dynamics:
    B: [[0.1, 0.0], [0.0, 0.1]]
  list:
    - {x0: [2.5, 1.3], w_mean: [1.0, 0.0], w_cov: [[0.5, 0.0], [0.0, 0.2]]}
  maps:
    - file: lost_person.npy        # .npy: a[i, j] is the pixel i-th along x, j-th along y
      region: {lower: [0.0, 0.0], upper: [6.0, 3.0]}
      expected: 1.0                # one person
      diffusion_cov: [[0.002, 0.0], [0.0, 0.002]]
pursuers:
  dynamics:
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
    u_lower: [-1.0, -1.0]
    u_upper: [1.0, 1.0]
  sensing:
    lambda: 4.0
    f0: 0.9
  collision_radius: 0.2
  list:
    - s0: [0.3, 2.7]
    - s0: [0.6, 2.7]
    - s0: [0.3, 2.4]
seed: 0

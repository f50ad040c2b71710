# The scenario of the paper's Fig. 4: three pursuers, six targets (Table I, rows 1-6),
# 30 steps on Q = [-2, 2]^2.  Pursuers are 2-D point masses, p_{t+1} = p_t + 0.1 u_t,
# u in [-1, 1]^2; targets move by x_{t+1} = x_t + 0.1 w_t with w_t ~ N(mu, Sigma).
#
# Table I lists Sigma_5 = [[4, 6], [6, 3]], which is not a covariance (its determinant
# is -24, eigenvalues -2.52 and 9.52).  Every other row has the form
# [[a, 1.5a], [1.5a, 3a]], so this file uses [[4, 6], [6, 12]] for target 5.
name: paper-fig4
description: "Fig. 4 of the paper: 3 pursuers, 6 targets, lambda = 0.25, r_min = 0.2"
region:
  lower: [-2.0, -2.0]
  upper: [2.0, 2.0]
steps: 30
grid:
  cells: [40, 40]
  rule: midpoint
aggregate: sum
targets:
  dynamics:
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
  list:
    - {x0: [-2.0, -1.0], w_mean: [1.0, 1.0],  w_cov: [[2.5, 0.3], [0.3, 1.0]]}
    - {x0: [-1.0, -1.0], w_mean: [1.0, 0.0],  w_cov: [[2.0, 3.0], [3.0, 6.0]]}
    - {x0: [-2.0, -1.5], w_mean: [1.0, 0.0],  w_cov: [[0.5, 0.75], [0.75, 1.5]]}
    - {x0: [1.0, 2.0],   w_mean: [0.0, -1.0], w_cov: [[3.0, 4.5], [4.5, 9.0]]}
    - {x0: [2.0, 1.8],   w_mean: [-1.0, 0.0], w_cov: [[4.0, 6.0], [6.0, 12.0]]}   # Table I: [[4, 6], [6, 3]], corrected
    - {x0: [1.5, 1.0],   w_mean: [0.0, -1.0], w_cov: [[1.0, 1.5], [1.5, 3.0]]}
pursuers:
  dynamics:
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
    u_lower: [-1.0, -1.0]
    u_upper: [1.0, 1.0]
  sensing:
    lambda: 0.25
    f0: 1.0
  collision_radius: 0.2
  list:
    - s0: [0.0, 2.0]
    - s0: [-1.0, 1.0]
    - s0: [1.0, 0.0]
planner:
  strategy: greedy
  max_iter: 200
control:
  weight: 1.0
seed: 0

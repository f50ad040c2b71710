# All ten targets of the paper's Table I with five pursuers: the set-up of the
# Fig. 5 (5 pursuers, 1-10 targets) and Fig. 6 (5 targets, 1-10 pursuers) timing studies.
#
# Table I lists Sigma_5 = [[4, 6], [6, 3]], which is not a covariance (its determinant
# is -24, eigenvalues -2.52 and 9.52).  Every other row has the form
# [[a, 1.5a], [1.5a, 3a]], so this file uses [[4, 6], [6, 12]] for target 5.
#
# The paper gives initial states only for targets 1-6 and pursuers 1-3 (Fig. 4's caption).
# Targets 7-10 and pursuers 4-5 start at points chosen here, spread over Q.
name: paper-table1
description: "Table I: 10 targets, 5 pursuers (Figs. 5-6 set-up)"
region:
  lower: [-2.0, -2.0]
  upper: [2.0, 2.0]
steps: 30
grid:
  cells: [40, 40]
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
    - {x0: [0.0, 0.0],   w_mean: [0.0, -1.0], w_cov: [[1.0, 1.5], [1.5, 3.0]]}
    - {x0: [-1.5, 1.5],  w_mean: [-1.0, 1.0], w_cov: [[1.0, 1.5], [1.5, 3.0]]}
    - {x0: [0.5, -1.5],  w_mean: [1.0, 0.0],  w_cov: [[1.0, 1.5], [1.5, 3.0]]}
    - {x0: [-0.5, 0.5],  w_mean: [1.0, 0.0],  w_cov: [[1.0, 1.5], [1.5, 3.0]]}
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
    - s0: [-1.0, -1.0]
    - s0: [1.0, -1.5]

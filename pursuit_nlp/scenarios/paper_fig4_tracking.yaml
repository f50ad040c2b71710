# Fig. 4 of the paper (see paper_fig4.yaml for the targets and the Table I correction),
# with a measurement model for closed-loop tracking:
#   pursuit-nlp simulate scenarios/paper_fig4_tracking.yaml --runs 200 --mode both --workers 2
# Each pursuer j detects target i with probability f_j(||x_i - p_j||) (eq. 6, lambda = 0.25);
# a detection measures z = x_i + v, v ~ N(0, R).  No false alarms, identities known.
name: paper-fig4-tracking
description: "Fig. 4 scenario with detections z = x + v, v ~ N(0, 0.01 I), and point-mass beliefs"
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
tracking:
  measurement_cov: [[0.01, 0.0], [0.0, 0.01]]   # R (m x m, symmetric PSD)
  filter: point-mass                            # beliefs as masses on the integration grid
seed: 0

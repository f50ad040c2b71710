# Four targets whose reach densities, summed, make the aggregate likelihood of the
# paper's Fig. 3 ("a sum of four individual density functions, each Gaussian").
# The paper leaves the means and covariances unstated (its caption reads "mu = xx and
# sigma = yy"); the values here are chosen to show four distinct shapes.  The targets
# have no drift (w_mean = 0), so their means stay at x0 while the covariances grow as
# Sigma_t = t * B Sigma_w B^T; at t = 10 they are 0.1 * w_cov.
name: fig3-four-targets
description: "Fig. 3 of the paper: aggregate density of four Gaussian targets (values chosen here)"
region:
  lower: [-2.0, -2.0]
  upper: [2.0, 2.0]
steps: 10
grid:
  cells: [60, 60]
targets:
  dynamics:
    A: [[1.0, 0.0], [0.0, 1.0]]
    B: [[0.1, 0.0], [0.0, 0.1]]
  list:
    - {x0: [-1.0, -0.8], w_mean: [0.0, 0.0], w_cov: [[2.5, 0.3], [0.3, 1.0]]}
    - {x0: [0.8, 0.9],   w_mean: [0.0, 0.0], w_cov: [[2.0, 3.0], [3.0, 6.0]]}
    - {x0: [-0.9, 1.1],  w_mean: [0.0, 0.0], w_cov: [[1.0, 0.0], [0.0, 1.0]]}
    - {x0: [1.0, -1.0],  w_mean: [0.0, 0.0], w_cov: [[3.0, -1.5], [-1.5, 2.0]]}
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
    - s0: [0.0, 0.5]
    - s0: [0.0, -0.5]

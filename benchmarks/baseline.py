"""The baseline a Python user would otherwise write: scipy SLSQP, one step at a time.

Same grid, same weights and the analytic gradient of eq. 17; point-mass pursuers
(``C = I``), as in the paper.  Used by the tests (as an independent solution of P1's
one-step problem) and by the benchmark harness (as the time to beat).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from pursuit_nlp.objective import coverage_gradient_eq17, coverage_value
from pursuit_nlp.scenario import Scenario

__all__ = ["slsqp_greedy", "slsqp_step"]


def slsqp_step(
    scenario: Scenario,
    nodes: np.ndarray,
    weights: np.ndarray,
    s_prev: np.ndarray,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, float, bool]:
    """Maximise ``H(p)`` over one step from states ``s_prev`` ``(n, d)`` with SLSQP.

    Returns the new positions ``(n, m)``, the objective and SLSQP's success flag.
    """
    dyn = scenario.dynamics
    n, m = scenario.n_pursuers, scenario.dim
    lams, f0s = scenario.lambdas, scenario.f0s
    base = s_prev @ dyn.A.T
    # reach set of a point mass with diagonal B: a box, cut by the region
    lo = np.maximum(
        base + np.minimum(dyn.B @ dyn.u_lower, dyn.B @ dyn.u_upper), scenario.region.lower
    )
    hi = np.minimum(
        base + np.maximum(dyn.B @ dyn.u_lower, dyn.B @ dyn.u_upper), scenario.region.upper
    )
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    r2 = scenario.collision_radius**2

    def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
        P = z.reshape(n, m)
        val = coverage_value(nodes, weights, P, lams, f0s)
        grad = coverage_gradient_eq17(nodes, weights, P, lams, f0s)
        return -val, -grad.ravel()

    def cons(z: np.ndarray) -> np.ndarray:
        P = z.reshape(n, m)
        return np.array([np.sum((P[i] - P[j]) ** 2) - r2 for i, j in pairs])

    def cons_jac(z: np.ndarray) -> np.ndarray:
        P = z.reshape(n, m)
        J = np.zeros((len(pairs), n * m))
        for k, (i, j) in enumerate(pairs):
            J[k, i * m : (i + 1) * m] = 2 * (P[i] - P[j])
            J[k, j * m : (j + 1) * m] = -2 * (P[i] - P[j])
        return J

    start = np.clip(base if x0 is None else x0, lo, hi).ravel()
    constraints = [{"type": "ineq", "fun": cons, "jac": cons_jac}] if pairs and r2 > 0 else []
    res = minimize(
        fun,
        start,
        jac=True,
        method="SLSQP",
        bounds=list(zip(lo.ravel(), hi.ravel(), strict=True)),
        constraints=constraints,
        options={"ftol": 1e-12, "maxiter": 200},
    )
    return res.x.reshape(n, m), -float(res.fun), bool(res.success)


def slsqp_greedy(
    scenario: Scenario, nodes: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's greedy loop with SLSQP: positions ``(T+1, n, m)`` and objective ``(T,)``."""
    T = scenario.steps
    pos = np.empty((T + 1, scenario.n_pursuers, scenario.dim))
    pos[0] = scenario.initial_positions
    values = np.empty(T)
    for t in range(1, T + 1):
        pos[t], values[t - 1], _ = slsqp_step(scenario, nodes, weights[t], pos[t - 1])
    return pos, values

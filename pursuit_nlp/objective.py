"""The coverage objective of eq. 13, symbolic (CasADi) and numeric (NumPy).

.. math::

    \\bar H_t(p) = \\int_Q \\mathcal{F}(q, p)\\, \\bar\\Phi_t(q)\\, dq
    \\approx \\sum_k W_{t,k}\\, \\mathcal{F}(q_k, p)

The CasADi function is a per-node expression mapped over the fixed nodes with a
summing reduction (``Function.map`` with ``reduce_out``), so its graph is the same
size for any number of targets and of grid cells; targets enter only through the
weights ``W_t``, which are a parameter.  Gradient and Hessian come from CasADi's
automatic differentiation.  :func:`coverage_gradient_eq17` writes eq. 17 out in
NumPy, as an independent reference (and for the SLSQP baseline).
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from .compiled import compile_functions
from .quadrature import Quadrature, coverage_weights, integration_grid, step_weights
from .scenario import Scenario
from .sensing import joint_detection, joint_detection_at, sensing_function

__all__ = [
    "CoverageObjective",
    "coverage_derivatives",
    "coverage_function",
    "coverage_gradient_eq17",
    "coverage_value",
    "expected_coverage",
]


def coverage_function(nodes: np.ndarray, lams: np.ndarray, f0s: np.ndarray) -> ca.Function:
    """The CasADi function ``H(P, W) = sum_k W_k F(q_k, P)``.

    Parameters
    ----------
    nodes
        Quadrature nodes, shape ``(K, m)``.
    lams, f0s
        Sensing constants, one per pursuer.

    Returns
    -------
    casadi.Function
        Inputs ``P`` (``m x n``, one column per pursuer) and ``W`` (``K x 1``);
        output the scalar ``H``.
    """
    K, m = nodes.shape
    n = len(lams)
    q = ca.SX.sym("q", m)
    w = ca.SX.sym("w")
    P = ca.SX.sym("P", m, n)
    d2 = [ca.sumsqr(q - P[:, i]) for i in range(n)]
    node = ca.Function("coverage_node", [q, w, P], [w * joint_detection(d2, lams, f0s, ca)])
    mapped = node.map("coverage_sum", "serial", K, [2], [0])
    Pm = ca.MX.sym("P", m, n)
    Wm = ca.MX.sym("W", K)
    H = mapped(ca.DM(nodes.T), ca.reshape(Wm, 1, K), Pm)
    return ca.Function("coverage", [Pm, Wm], [H], ["P", "W"], ["H"])


def coverage_derivatives(nodes: np.ndarray, lams: np.ndarray, f0s: np.ndarray) -> list[ca.Function]:
    """Value, gradient and Hessian of ``H(P, W)`` with respect to ``vec(P)``, as three functions.

    The derivatives are taken by CasADi at the level of one node (an ``SX``
    expression in ``m n`` variables) and then mapped over the nodes with a summing
    reduction, so each is a short loop -- cheap to evaluate and to compile -- instead
    of the nested forward-over-reverse sweeps that AD through the map would build.

    Returns
    -------
    list of casadi.Function
        ``coverage_val: (P, W) -> H``, ``coverage_grad: (P, W) -> (H, dH/dvec(P))`` and
        ``coverage_hess: (P, W) -> d2H/dvec(P)2`` (dense ``mn x mn``).
    """
    K, m = nodes.shape
    n = len(lams)
    q = ca.SX.sym("q", m)
    w = ca.SX.sym("w")
    P = ca.SX.sym("P", m, n)
    x = ca.vec(P)
    d2 = [ca.sumsqr(q - P[:, i]) for i in range(n)]
    value = w * joint_detection(d2, lams, f0s, ca)
    hess, grad = ca.hessian(value, x)
    Q = ca.DM(nodes.T)
    Pm = ca.MX.sym("P", m, n)
    Wm = ca.MX.sym("W", K)
    Wrow = ca.reshape(Wm, 1, K)
    out = []
    for name, exprs in (("val", [value]), ("grad", [value, grad]), ("hess", [hess])):
        node = ca.Function(f"coverage_{name}_node", [q, w, P], exprs)
        mapped = node.map(f"coverage_{name}_sum", "serial", K, [2], list(range(len(exprs))))
        called = mapped(Q, Wrow, Pm)
        results = list(called) if isinstance(called, (tuple, list)) else [called]
        out.append(ca.Function(f"coverage_{name}", [Pm, Wm], results))
    return out


def coverage_value(nodes: np.ndarray, weights: np.ndarray, positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray) -> float:
    """``sum_k W_k F(q_k, p)`` in NumPy, for positions of shape ``(n, m)``."""
    return float(np.dot(weights, joint_detection_at(nodes, positions, lams, f0s)))


def coverage_gradient_eq17(
    nodes: np.ndarray, weights: np.ndarray, positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray
) -> np.ndarray:
    """Gradient of the coverage with respect to each pursuer's position, eq. 17, shape ``(n, m)``.

    .. math::

        \\frac{\\partial \\bar H}{\\partial p_i} = \\sum_k W_k\\,
        \\frac{\\partial f_i}{\\partial p_i}(q_k) \\prod_{j \\ne i} (1 - f_j(q_k)),
        \\qquad \\frac{\\partial f_i}{\\partial p_i} = 2 \\lambda_i (q - p_i) f_i.
    """
    pos = np.asarray(positions, dtype=float)
    diff = nodes[None, :, :] - pos[:, None, :]                     # (n, K, m)
    f = sensing_function(np.sum(diff**2, axis=-1), lams[:, None], f0s[:, None])  # (n, K)
    miss = 1.0 - f
    grad = np.empty_like(pos)
    for i in range(pos.shape[0]):
        others = np.prod(np.delete(miss, i, axis=0), axis=0) if pos.shape[0] > 1 else 1.0
        dfi = 2.0 * lams[i] * f[i][:, None] * diff[i]               # (K, m)
        grad[i] = (weights * others) @ dfi
    return grad


class CoverageObjective:
    """The objective of a scenario: its grid, ``H`` in CasADi, and the same in NumPy.

    Parameters
    ----------
    scenario
        The validated scenario.
    quad
        The integration grid (default: the scenario's ``grid``).
    """

    def __init__(self, scenario: Scenario, quad: Quadrature | None = None) -> None:
        self.scenario = scenario
        self.quad = quad or integration_grid(scenario.region, scenario.grid)
        self.nodes = self.quad.nodes
        self.lams = scenario.lambdas
        self.f0s = scenario.f0s
        self._derivatives: tuple[list[ca.Function], bool] | None = None

    @cached_property
    def function(self) -> ca.Function:
        """``H(P, W)`` as one mapped CasADi function, differentiable by CasADi's AD
        (the reference form; the planner uses :meth:`derivatives`)."""
        return coverage_function(self.nodes, self.lams, self.f0s)

    def derivatives(self) -> tuple[list[ca.Function], bool]:
        """``[value, gradient, Hessian]`` functions of ``(P, W)`` (see :func:`coverage_derivatives`),
        compiled to C when a compiler is available, and whether they are compiled."""
        if self._derivatives is None:
            funcs = coverage_derivatives(self.nodes, self.lams, self.f0s)
            self._derivatives = compile_functions(funcs, "coverage")
        return self._derivatives

    def weights(self) -> np.ndarray:
        """Coverage weights of every step, shape ``(T+1, K)``."""
        return coverage_weights(self.scenario, self.quad)

    def value(self, weights: np.ndarray, positions: np.ndarray) -> float:
        """``H`` in NumPy for positions ``(n, m)`` and one step's weights."""
        return coverage_value(self.nodes, weights, positions, self.lams, self.f0s)


def expected_coverage(scenario: Scenario, t: int, positions: np.ndarray) -> float:
    """Expected coverage ``H_bar_t(p)`` (eq. 13) on the scenario's grid.

    Parameters
    ----------
    scenario
        The scenario.
    t
        Step, ``t >= 1`` (``t = 0`` is allowed and uses the initial target states).
    positions
        Pursuer positions, shape ``(n, m)``.

    Raises
    ------
    ValueError
        If ``positions`` has the wrong shape or ``t`` is out of range.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.shape != (scenario.n_pursuers, scenario.dim):
        raise ValueError(f"positions: must have shape {(scenario.n_pursuers, scenario.dim)}, not {pos.shape}")
    quad = integration_grid(scenario.region, scenario.grid)
    W = step_weights(scenario, quad, t)
    return coverage_value(quad.nodes, W, pos, scenario.lambdas, scenario.f0s)

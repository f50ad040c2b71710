"""The coverage objective of eq. 13, symbolic (CasADi) and numeric (NumPy).

.. math::

    \\bar H_t(p) = \\int_Q \\mathcal{F}(q, p)\\, \\bar\\Phi_t(q)\\, dq
    \\approx \\sum_k W_{t,k}\\, \\mathcal{F}(q_k, p)

Every function here takes the pursuers' sensing constants ``lambda`` and ``f0`` as
inputs, not as constants: one compiled objective, and one NLP, serves every sensor of a
fleet of the same size on the same grid (a sweep over ``lambda`` compiles once).

:func:`coverage_function` is the reference form: eq. 8 per node (from
:mod:`pursuit_nlp.sensing`), mapped over the nodes with a summing reduction, so its
graph has the same size for any grid and any number of targets; CasADi's AD
differentiates it.  The planner uses :func:`coverage_derivatives` instead: the same value
with its gradient and Hessian written out, where the sensor's factorisation over the
axes of the tensor grid leaves one ``exp`` per pursuer and axis value (the tests check it
against the AD of the reference).  :func:`coverage_gradient_eq17` writes eq. 17 out in
NumPy, as an independent reference (and for the SLSQP baseline).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from .compiled import compile_functions, compiler
from .patch_coverage import dense_functions
from .quadrature import Quadrature, integration_grid
from .scenario import Scenario
from .sensing import (
    joint_detection,
    joint_detection_at,
    miss_probability,
    sensing_function,
    sensing_on_grid,
)
from .values import fingerprint
from .weights import coverage_weights, step_weights

__all__ = [
    "CoverageObjective",
    "coverage_derivatives",
    "coverage_function",
    "coverage_gradient_eq17",
    "coverage_value",
    "coverage_values",
    "expected_coverage",
]

#: Compiled derivative functions kept for the process, by grid and fleet size (oldest dropped first).
_DERIVATIVES: dict[str, tuple[list[ca.Function], bool]] = {}
_KEEP = 8


def coverage_function(nodes: np.ndarray, n: int) -> ca.Function:
    """The CasADi function ``H(P, W, lam, f0) = sum_k W_k F(q_k, P)``.

    Parameters
    ----------
    nodes
        Quadrature nodes, shape ``(K, m)``.
    n
        Number of pursuers.

    Returns
    -------
    casadi.Function
        Inputs ``P`` (``m x n``, one column per pursuer), ``W`` (``K x 1``) and the
        sensing constants ``lam``, ``f0`` (``n x 1`` each); output the scalar ``H``.
    """
    K, m = nodes.shape
    q = ca.SX.sym("q", m)
    w = ca.SX.sym("w")
    P = ca.SX.sym("P", m, n)
    lam = ca.SX.sym("lam", n)
    f0 = ca.SX.sym("f0", n)
    d2 = [ca.sumsqr(q - P[:, i]) for i in range(n)]
    detect = joint_detection(d2, [lam[i] for i in range(n)], [f0[i] for i in range(n)], ca)
    node = ca.Function("coverage_node", [q, w, P, lam, f0], [w * detect])
    mapped = node.map("coverage_sum", "serial", K, [2, 3, 4], [0])
    Pm, Wm = ca.MX.sym("P", m, n), ca.MX.sym("W", K)
    lam_m, f0_m = ca.MX.sym("lam", n), ca.MX.sym("f0", n)
    H = mapped(ca.DM(nodes.T), ca.reshape(Wm, 1, K), Pm, lam_m, f0_m)
    return ca.Function("coverage", [Pm, Wm, lam_m, f0_m], [H], ["P", "W", "lam", "f0"], ["H"])


def _node_terms(
    q: list[ca.SX], e: list[list[ca.SX]], w: ca.SX, P: ca.SX, lam: ca.SX, f0: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Value, gradient and Hessian (w.r.t. ``vec(P)``) of ``w F(q, P)`` at one node.

    ``e[a][j] = exp(-lambda_j (q_a - P_aj)^2)`` are the per-axis factors of pursuer ``j``'s
    detection probability, computed once per axis value outside the node (the sensor is
    separable: ``f_j = f0_j prod_a e[a][j]``), so a node costs products only, no ``exp``.
    With ``g_j = 1 - f_j``, ``d_aj = d f_j / d P_aj / f_j = 2 lambda_j (q_a - P_aj)``::

        dH/dP_aj          = w f_j d_aj prod_{l != j} g_l
        d2H/dP_aj dP_bj   = w f_j (d_aj d_bj - 2 lambda_j [a = b]) prod_{l != j} g_l
        d2H/dP_aj dP_bk   = -w f_j d_aj f_k d_bk prod_{i != j, k} g_i           (j != k)
    """
    m, n = P.shape
    f = []
    for j in range(n):
        fj = f0[j]
        for a in range(m):
            fj = fj * e[a][j]
        f.append(fj)
    g = [1 - fj for fj in f]
    # products of the misses without one (prefix x suffix) and without two
    prefix = [ca.SX(1.0)]
    for j in range(n):
        prefix.append(prefix[-1] * g[j])
    suffix = [ca.SX(1.0)]
    for j in reversed(range(n)):
        suffix.append(suffix[-1] * g[j])
    suffix.reverse()  # suffix[j] = prod_{l >= j} g_l
    others = [prefix[j] * suffix[j + 1] for j in range(n)]
    value = w * (1 - prefix[n])
    d = [[2.0 * lam[j] * (q[a] - P[a, j]) for a in range(m)] for j in range(n)]
    grad = ca.SX(m * n, 1)
    hess = ca.SX(m * n, m * n)
    for j in range(n):
        gj = w * others[j] * f[j]
        for a in range(m):
            grad[a + m * j] = gj * d[j][a]
            for b in range(a, m):
                h = gj * (d[j][a] * d[j][b] - (2.0 * lam[j] if a == b else 0.0))
                hess[a + m * j, b + m * j] = h
                hess[b + m * j, a + m * j] = h
        between = ca.SX(1.0)  # prod_{j < i < l} g_i
        for k in range(j + 1, n):
            cross = -w * f[j] * f[k] * prefix[j] * between * suffix[k + 1]
            for a in range(m):
                for b in range(m):
                    h = cross * d[j][a] * d[k][b]
                    hess[a + m * j, b + m * k] = h
                    hess[b + m * k, a + m * j] = h
            between = between * g[k]
    return value, grad, hess


def coverage_derivatives(axes: Sequence[np.ndarray], n: int) -> list[ca.Function]:
    """Value, gradient and Hessian of ``H(P, W, lam, f0)`` with respect to ``vec(P)``.

    ``axes`` are the node coordinates along each axis of the tensor grid (nodes in C order,
    as :attr:`~pursuit_nlp.quadrature.Quadrature.nodes`), ``n`` the number of pursuers.
    The sensor factorises over the axes, so the ``exp`` of each pursuer and axis value is
    taken once (``n sum_a K_a`` of them instead of ``n K``); the nodes then cost products
    only (:func:`_node_terms`).  The nodes are visited by nested ``Function.map`` loops, one
    per axis, each summing what it returns, so the graphs and the generated code are the
    same size for any grid.

    Returns
    -------
    list of casadi.Function
        ``coverage_val: (P, W, lam, f0) -> H``, ``coverage_grad: (...) -> (H, dH/dvec(P))``
        and ``coverage_hess: (...) -> d2H/dvec(P)2`` (dense ``mn x mn``).
    """
    m = len(axes)
    sizes = [len(ax) for ax in axes]
    q = [ca.SX.sym(f"q{a}") for a in range(m)]
    e = [ca.SX.sym(f"e{a}", n) for a in range(m)]
    w = ca.SX.sym("w")
    P = ca.SX.sym("P", m, n)
    lam, f0 = ca.SX.sym("lam", n), ca.SX.sym("f0", n)
    factors = [[e[a][j] for j in range(n)] for a in range(m)]
    value, grad, hess = _node_terms(q, factors, w, P, lam, f0)
    Pm = ca.MX.sym("P", m, n)
    Wm = ca.MX.sym("W", int(np.prod(sizes)))
    lam_m, f0_m = ca.MX.sym("lam", n), ca.MX.sym("f0", n)
    xs = [ca.DM(np.asarray(ax, dtype=float).reshape(1, -1)) for ax in axes]
    # per-axis factors of eq. 6 (f0 left out): one (n x K_a) matrix per axis
    E = [
        sensing_function(
            (ca.repmat(xs[a], n, 1) - ca.repmat(Pm[a, :].T, 1, sizes[a])) ** 2,
            ca.repmat(lam_m, 1, sizes[a]),
            1.0,
            ca,
        )
        for a in range(m)
    ]
    out = []
    # the Hessian is summed as its upper triangle only (half the work), mirrored at the end
    for name, exprs in (("val", [value]), ("grad", [value, grad]), ("hess", [ca.triu(hess)])):
        loop = _nested_sum(name, [P, lam, f0, *q, *e, w], exprs, sizes, n)
        # outermost call: (P, lam, f0, X_1, E_1, .., X_{m-1}, E_{m-1}, X_0, E_0, W as one row)
        inner = [v for a in range(1, m) for v in (xs[a], E[a])]
        call = loop(Pm, lam_m, f0_m, *inner, xs[0], E[0], ca.reshape(Wm, 1, Wm.numel()))
        results = list(call) if isinstance(call, (tuple, list)) else [call]
        if name == "hess":
            results = [ca.densify(ca.triu2symm(results[0]))]
        names_out = ["H", "dH"][: len(results)] if name != "hess" else ["d2H"]
        out.append(
            ca.Function(
                f"coverage_{name}",
                [Pm, Wm, lam_m, f0_m],
                results,
                ["P", "W", "lam", "f0"],
                names_out,
            )
        )
    return out


def _nested_sum(
    name: str, symbols: list[ca.SX], exprs: list[ca.SX], sizes: list[int], n: int
) -> ca.Function:
    """Sum a node expression over a tensor grid by one ``Function.map`` per axis.

    ``symbols = [P, lam, f0, q_0 .. q_{m-1}, e_0 .. e_{m-1}, w]``.  The loop over axes
    ``a .. m-1`` takes ``(P, lam, f0, q_0..q_{a-1}, e_0..e_{a-1}, X_{a+1}, E_{a+1}, ..,
    X_{m-1}, E_{m-1}, X_a, E_a, W_a)``: the inputs fixed by the outer loops, the grid of
    every inner axis, and, mapped, axis ``a``'s coordinates ``X_a`` (``1 x K_a``), factors
    ``E_a`` (``n x K_a``) and weights ``W_a`` (one row, C order).
    """
    m = len(sizes)
    fixed = symbols[:3]
    q, e, w = symbols[3 : m + 3], symbols[m + 3 : 2 * m + 3], symbols[-1]
    reduce = list(range(len(exprs)))
    fn = ca.Function(f"coverage_{name}_node", [*fixed, *q[:-1], *e[:-1], q[-1], e[-1], w], exprs)
    loop = fn.map(
        f"coverage_{name}_axis{m - 1}", "serial", sizes[-1], list(range(2 * m + 1)), reduce
    )
    for a in range(m - 2, -1, -1):
        fixed_a = [
            ca.MX.sym(label, s.sparsity())
            for label, s in zip(("P", "lam", "f0"), fixed, strict=True)
        ]
        qa = [ca.MX.sym(f"q{b}") for b in range(a + 1)]
        ea = [ca.MX.sym(f"e{b}", n) for b in range(a + 1)]
        grid = [
            (ca.MX.sym(f"X{b}", 1, sizes[b]), ca.MX.sym(f"E{b}", n, sizes[b]))
            for b in range(a + 1, m)
        ]
        wa = ca.MX.sym("w", 1, int(np.prod(sizes[a + 1 :])))
        deeper = [v for pair in grid[1:] for v in pair]
        call = loop(*fixed_a, *qa, *ea, *deeper, grid[0][0], grid[0][1], wa)
        results = list(call) if isinstance(call, (tuple, list)) else [call]
        fixed_in = [*fixed_a, *qa[:-1], *ea[:-1], *[v for pair in grid for v in pair]]
        level = ca.Function(f"coverage_{name}_level{a}", [*fixed_in, qa[-1], ea[-1], wa], results)
        loop = level.map(
            f"coverage_{name}_axis{a}", "serial", sizes[a], list(range(len(fixed_in))), reduce
        )
    return loop


def coverage_value(
    nodes: np.ndarray, weights: np.ndarray, positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray
) -> float:
    """``sum_k W_k F(q_k, p)`` in NumPy at any nodes ``(K, m)``, for positions ``(n, m)``."""
    return float(np.dot(weights, joint_detection_at(nodes, positions, lams, f0s)))


def coverage_values(
    axes: Sequence[np.ndarray],
    weights: np.ndarray,
    positions: np.ndarray,
    lams: np.ndarray,
    f0s: np.ndarray,
) -> np.ndarray:
    """``H`` of many steps on the tensor grid of ``axes``: weights ``(T, K)``, positions
    ``(T, n, m)`` -> ``(T,)`` (eq. 8 from :func:`~pursuit_nlp.sensing.sensing_on_grid`)."""
    T, n, _ = positions.shape
    K = int(np.prod([a.size for a in axes]))
    out = np.empty(T)
    chunk = max(1, (1 << 20) // max(1, K * n))
    # a large fleet on a large grid is taken a group of pursuers at a time (its misses
    # multiplied in), so that the memory stays bounded (~32 MB per group)
    group = max(1, (1 << 22) // K)
    for t in range(0, T, chunk):
        miss: Any = 1.0
        for j in range(0, n, group):
            part = slice(j, j + group)
            f = sensing_on_grid(axes, positions[t : t + chunk, part], lams[part], f0s[part])
            miss = miss * miss_probability(list(f.transpose(1, 0, 2)))  # (c, K)
        detect = 1.0 - miss  # eq. 8
        out[t : t + chunk] = np.einsum("ck,ck->c", weights[t : t + chunk], detect)
    return out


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
    diff = nodes[None, :, :] - pos[:, None, :]  # (n, K, m)
    f = sensing_function(np.sum(diff**2, axis=-1), lams[:, None], f0s[:, None])  # (n, K)
    miss = 1.0 - f
    grad = np.empty_like(pos)
    for i in range(pos.shape[0]):
        others = np.prod(np.delete(miss, i, axis=0), axis=0) if pos.shape[0] > 1 else 1.0
        dfi = 2.0 * lams[i] * f[i][:, None] * diff[i]  # (K, m)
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

    @cached_property
    def function(self) -> ca.Function:
        """``H(P, W, lam, f0)`` as one mapped CasADi function, differentiable by CasADi's AD
        (the reference form; the planner uses :meth:`derivatives`)."""
        return coverage_function(self.nodes, self.scenario.n_pursuers)

    def derivatives(self) -> tuple[list[ca.Function], bool]:
        """``[value, gradient, Hessian]`` functions of ``(P, W, lam, f0)`` (see
        :func:`coverage_derivatives`), compiled to C when a compiler is available, and
        whether they are compiled.

        Compiled, they are the patch kernel on the whole grid
        (:func:`~pursuit_nlp.patch_coverage.dense_functions`), about three times faster
        than CasADi's generated code of :func:`coverage_derivatives`, which is what they
        are without a compiler (and the tests' reference).  They depend only on the grid
        and the number of pursuers, and are kept for the process: another objective of the
        same shape, whatever its sensors, gets the same functions.
        """
        key = fingerprint(self.quad.axes, self.scenario.n_pursuers, compiler())
        cached = _DERIVATIVES.pop(key, None)
        if cached is None:
            kernel = dense_functions(self.quad.axes, self.scenario.n_pursuers)
            if kernel is not None:
                cached = kernel, True
            else:
                funcs = coverage_derivatives(self.quad.axes, self.scenario.n_pursuers)
                cached = compile_functions(funcs, "coverage")
        _DERIVATIVES[key] = cached  # most recently used last
        while len(_DERIVATIVES) > _KEEP:
            _DERIVATIVES.pop(next(iter(_DERIVATIVES)))
        return cached

    def weights(self) -> np.ndarray:
        """Coverage weights of every step, shape ``(T+1, K)``."""
        return coverage_weights(self.scenario, self.quad)

    def value(self, weights: np.ndarray, positions: np.ndarray) -> float:
        """``H`` in NumPy for positions ``(n, m)`` and one step's weights."""
        return coverage_value(self.nodes, weights, positions, self.lams, self.f0s)

    def values(self, weights: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """``H`` in NumPy of many steps: weights ``(T, K)``, positions ``(T, n, m)``."""
        pos = np.asarray(positions, dtype=float)
        return coverage_values(self.quad.axes, weights, pos, self.lams, self.f0s)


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
        raise ValueError(
            f"positions: must have shape {(scenario.n_pursuers, scenario.dim)}, not {pos.shape}"
        )
    quad = integration_grid(scenario.region, scenario.grid)
    W = step_weights(scenario, quad, t)
    return coverage_value(quad.nodes, W, pos, scenario.lambdas, scenario.f0s)

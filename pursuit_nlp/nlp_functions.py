"""The functions a window NLP hands its solver: the coverage objective over the window's
steps, its gradient and Hessian, and the Lagrangian's Hessian.

The coverage objective is compiled code without automatic differentiation of its own, so
its derivatives come from its own gradient and Hessian functions
(:meth:`~pursuit_nlp.objective.CoverageObjective.derivatives`), assembled step by step; the
constraints' part of the Hessian is CasADi's.
"""

from __future__ import annotations

import casadi as ca

from .objective import CoverageObjective

__all__ = ["derivative_functions", "objective_terms"]


def _with_gradient(value: ca.Function, gradient: ca.Function) -> ca.Function:
    """``value`` with its Jacobian supplied by ``gradient`` (compiled code has no AD of its own).

    Only ``P`` is differentiable; the weights and the sensing constants are parameters.
    """
    ins = [ca.MX.sym(value.name_in(i), value.sparsity_in(i)) for i in range(value.n_in())]
    out = ca.MX.sym("out_H", 1)
    rest = [ca.MX(1, value.nnz_in(i)) for i in range(1, value.n_in())]
    names = [f"jac_H_{value.name_in(i)}" for i in range(value.n_in())]
    jac = ca.Function(
        "jac_coverage_ad",
        [*ins, out],
        [gradient(*ins)[1].T, *rest],
        [*[value.name_in(i) for i in range(value.n_in())], "out_H"],
        names,
    )
    diff = [True] + [False] * (value.n_in() - 1)
    return ca.Function(
        "coverage_ad",
        ins,
        [value(*ins)],
        [value.name_in(i) for i in range(value.n_in())],
        ["H"],
        {"custom_jacobian": jac, "jac_penalty": 0, "is_diff_in": diff},
    )


def objective_terms(
    objective: CoverageObjective,
    x: ca.MX,
    positions: list[list[ca.MX]],
    W: ca.MX,
    lam: ca.MX,
    f0: ca.MX,
) -> tuple[tuple[ca.MX, ca.MX, ca.MX, ca.MX], bool]:
    """``-sum_t H(P_t, W_t)``, its value from the gradient function, gradient and Hessian in
    ``x`` (``positions[t]`` are step ``t``'s positions, linear in ``x``), and whether the
    coverage functions are compiled.

    They are assembled from the coverage functions' own gradient and Hessian: ``P_t = M_t x``
    is linear in ``x``, so ``grad = -sum M_t^T dH`` and ``hess = -sum M_t^T d2H M_t`` (block
    diagonal over steps).  The gradient function returns the value as well.
    """
    (val_c, grad_fn, hess_fn), compiled = objective.derivatives()
    val_fn = _with_gradient(val_c, grad_fn)
    f, f_g = ca.MX(0), ca.MX(0)
    grad, hess_f = ca.MX(x.numel(), 1), ca.MX(x.numel(), x.numel())
    for t, pos in enumerate(positions):
        Pt = ca.horzcat(*pos)
        Mt = ca.DM(ca.Function("M", [x], [ca.jacobian(ca.vec(Pt), x)])(0))
        f = f - val_fn(Pt, W[:, t], lam, f0)
        h_t, dh_t = grad_fn(Pt, W[:, t], lam, f0)
        f_g = f_g - h_t
        grad = grad - ca.mtimes(Mt.T, dh_t)
        hess_f = hess_f - ca.mtimes([Mt.T, hess_fn(Pt, W[:, t], lam, f0), Mt])
    return (f, f_g, grad, hess_f), compiled


def derivative_functions(
    x: ca.MX,
    p: ca.MX,
    g: ca.MX,
    terms: tuple[ca.MX, ca.MX, ca.MX, ca.MX],
    lam_g: ca.MX,
    hess_g: ca.MX,
    jac_g: ca.MX | None = None,
) -> tuple[dict[str, ca.MX], dict[str, ca.Function]]:
    """The NLP and the functions its solvers take (``grad_f`` for IPOPT, ``jac_fg`` for
    sqpmethod, the Lagrangian's Hessian), from the objective's ``terms`` (see
    :func:`objective_terms`), ``hess_g``, the Hessian of ``lam_g . g``, and ``jac_g``, the
    constraints' Jacobian (default: CasADi's of ``g``)."""
    f, f_g, grad, hess_f = terms
    jac_g = ca.jacobian(g, x) if jac_g is None else jac_g
    lam_f = ca.MX.sym("lam_f")
    hess_l = lam_f * hess_f + hess_g
    lag = [x, p, lam_f, lam_g]
    names = ["x", "p", "lam_f", "lam_g"]
    funcs = {
        "grad_f": ca.Function(
            "nlp_grad_f", [x, p], [f_g, ca.densify(grad)], ["x", "p"], ["f", "grad_f_x"]
        ),
        "jac_fg": ca.Function(
            "nlp_jac_fg",
            [x, p],
            [f_g, ca.densify(grad), g, jac_g],
            ["x", "p"],
            ["f", "grad_f_x", "g", "jac_g_x"],
        ),
        "hess_triu": ca.Function(
            "nlp_hess_l", lag, [ca.triu(hess_l)], names, ["triu_hess_gamma_x_x"]
        ),
        "hess": ca.Function("nlp_hess_l", lag, [hess_l], names, ["hess_gamma_x_x"]),
    }
    return {"x": x, "p": p, "f": f, "g": g}, funcs

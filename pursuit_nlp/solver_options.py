"""The options P1's solvers start from, and the message when CasADi refuses one.

:func:`solver_defaults` are CasADi options every window NLP starts from; the scenario's
``planner.options`` (checked by :mod:`pursuit_nlp.planner_options`) come last and may
override them.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import casadi as ca

from .exceptions import ScenarioError
from .planner_options import qpsol_options
from .values import FrozenDict

__all__ = ["IPOPT_WARM_START", "option_error", "solver_defaults"]

#: IPOPT options of the warm-started twin (the scenario's planner.options still come last).
IPOPT_WARM_START: Mapping[str, Any] = FrozenDict(
    {
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-6,
        "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9,
        "ipopt.warm_start_slack_bound_push": 1e-9,
    }
)


def solver_defaults(
    solver: str, max_iter: int, verbose: bool = False, qpsol: str = "qrqp"
) -> dict[str, Any]:
    """CasADi options used unless the scenario's ``planner.options`` overrides them.

    ``verbose``: the solver prints its own log (iterations, timings) to standard output;
    ``qpsol``: sqpmethod's QP solver (its options follow it).
    """
    if solver == "ipopt":
        return {
            "print_time": verbose,
            "ipopt.print_level": 5 if verbose else 0,
            "ipopt.sb": "no" if verbose else "yes",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-9,
            "ipopt.acceptable_tol": 1e-6,
            # the adaptive barrier update needs about half the iterations of the monotone
            # default on these small problems, for the same optimum
            "ipopt.mu_strategy": "adaptive",
        }
    return {
        "print_time": verbose,
        "print_header": verbose,
        "print_iteration": verbose,
        "print_status": verbose,
        "max_iter": max_iter,
        "tol_pr": 1e-8,
        "tol_du": 1e-8,
        # a step of 1e-10 (the default floor) is still far above rounding; stopping there
        # leaves a start at a degenerate optimum with the line search's partly updated
        # multipliers, short of tol_du (``Search_Direction_Becomes_Too_Small``)
        "min_step_size": 1e-14,
        "hessian_approximation": "exact",
        "convexify_strategy": "eigen-clip",
        "max_iter_eig": 10000,  # the default 50 is not enough for a double integrator's Hessian
        "qpsol": qpsol,
        "qpsol_options": qpsol_options(qpsol),
        "error_on_fail": False,
    }


def _casadi_reason(text: str) -> str:
    """The informative line of a CasADi error, without its source-file prefix."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    keys = ("Unknown option", "No such", "mismatch", "Invalid", "not")
    line = next(
        (ln for ln in lines if any(k in ln for k in keys)), lines[-1] if lines else "rejected"
    )
    return re.sub(r"^\S*\.(?:cpp|hpp):\d+:\s*", "", line)[:160]


def option_error(solver: str, options: dict[str, Any], text: str) -> ScenarioError:
    """Name the option that CasADi rejected, by trying the user's options one at a time."""
    x = ca.MX.sym("x")
    for key, value in options.items():
        try:
            ca.nlpsol("probe", solver, {"x": x, "f": x**2}, {key: value})
        except RuntimeError as exc:
            return ScenarioError(
                f"planner.options.{key}", f"rejected by CasADi {solver}: {_casadi_reason(str(exc))}"
            )
    return ScenarioError("planner.options", f"rejected by CasADi {solver}: {_casadi_reason(text)}")

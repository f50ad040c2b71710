"""The options P1's solvers start from, and the check of the options a scenario adds.

:func:`solver_defaults` are CasADi options every window NLP starts from; the scenario's
``planner.options`` come last and may override them.  :func:`check_solver_options` asks
CasADi about the scenario's options on a one-variable problem, so that ``validate``
catches a bad option without planning, and names it.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import casadi as ca

from .exceptions import ScenarioError
from .scenario import Planner
from .values import FrozenDict, thaw

__all__ = ["IPOPT_WARM_START", "check_solver_options", "option_error", "solver_defaults"]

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


def solver_defaults(solver: str, max_iter: int, verbose: bool = False) -> dict[str, Any]:
    """CasADi options used unless the scenario's ``planner.options`` overrides them.

    ``verbose``: the solver prints its own log (iterations, timings) to standard output.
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
        "hessian_approximation": "exact",
        "convexify_strategy": "eigen-clip",
        "max_iter_eig": 10000,  # the default 50 is not enough for a double integrator's Hessian
        "qpsol": "qrqp",
        "qpsol_options": {
            "print_iter": False,
            "print_header": False,
            "print_info": False,
            "error_on_fail": False,
        },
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


def _probe(solver: str, options: dict[str, Any]) -> None:
    """Build a one-variable NLP with ``options`` (RuntimeError when CasADi rejects them)."""
    x = ca.MX.sym("x")
    ca.nlpsol("probe", solver, {"x": x, "f": x**2}, options)


def check_solver_options(planner: Planner) -> None:
    """Raise :class:`ScenarioError` naming the ``planner.options`` entry that CasADi rejects.

    Builds a one-variable NLP with the planner's solver and options (cheap); used by
    ``pursuit-nlp validate`` so that a bad option is caught without planning.
    """
    if not planner.options:
        return
    options = thaw(planner.options)
    try:
        _probe(planner.solver, options)
    except RuntimeError as exc:
        raise option_error(planner.solver, options, str(exc)) from None


def option_error(solver: str, options: dict[str, Any], text: str) -> ScenarioError:
    """Name the option that CasADi rejected, by trying the user's options one at a time."""
    for key, value in options.items():
        try:
            _probe(solver, {key: value})
        except RuntimeError as exc:
            return ScenarioError(
                f"planner.options.{key}", f"rejected by CasADi {solver}: {_casadi_reason(str(exc))}"
            )
    return ScenarioError("planner.options", f"rejected by CasADi {solver}: {_casadi_reason(text)}")

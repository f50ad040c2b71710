"""Which solver options a scenario may set (``planner.options``), and how each is checked.

A scenario is data: its options reach CasADi's solver, so only tuning options that
cannot run anything, write anything or replace the problem are accepted (CasADi's own
``jit``, ``compiler``, ``expand``, callbacks, and IPOPT's ``output_file`` or
``option_file_name`` are refused).  Each value is checked here, before any solver is
built, so ``validate`` and ``solve`` refuse the same options with the same message.
The list is documented in ``docs/scenario.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from .exceptions import ScenarioError

__all__ = ["ALLOWED", "check_options", "options_of", "qpsol_options"]

Check = Callable[[Any], Any]


def _number(low: float, high: float = math.inf, *, open_low: bool = True) -> Check:
    def check(v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError("must be a finite number")
        if (v <= low if open_low else v < low) or v > high:
            bound = f"> {low:g}" if open_low else f">= {low:g}"
            raise ValueError(f"must be {bound}" + (f" and <= {high:g}" if high < math.inf else ""))
        return float(v)

    return check


def _integer(low: int, high: int = 10**9) -> Check:
    def check(v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
            raise ValueError(f"must be an integer in {low}..{high}")
        return int(v)

    return check


def _choice(*values: str) -> Check:
    def check(v: Any) -> Any:
        if v not in values:
            raise ValueError(f"must be one of {', '.join(values)}")
        return v

    return check


def _yes_no(v: Any) -> Any:
    """IPOPT's yes/no options (YAML reads a bare ``yes`` as true)."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    return _choice("yes", "no")(v)


def _flag(v: Any) -> Any:
    if not isinstance(v, bool):
        raise ValueError("must be true or false")
    return v


_POSITIVE = _number(0.0)
_TOLERANCES = (
    "tol",
    "acceptable_tol",
    "constr_viol_tol",
    "dual_inf_tol",
    "compl_inf_tol",
    "acceptable_constr_viol_tol",
    "acceptable_dual_inf_tol",
    "acceptable_compl_inf_tol",
)

#: The options each solver accepts, with the check of their values.
ALLOWED: Mapping[str, Mapping[str, Check]] = {
    "ipopt": {
        **{f"ipopt.{k}": _POSITIVE for k in _TOLERANCES},
        "ipopt.acceptable_iter": _integer(0),
        "ipopt.max_cpu_time": _POSITIVE,
        "ipopt.max_wall_time": _POSITIVE,
        "ipopt.mu_strategy": _choice("monotone", "adaptive"),
        "ipopt.mu_init": _POSITIVE,
        "ipopt.mu_oracle": _choice("probing", "loqo", "quality-function"),
        "ipopt.linear_solver": _choice("mumps", "spral"),
        "ipopt.hessian_approximation": _choice("exact", "limited-memory"),
        "ipopt.nlp_scaling_method": _choice("gradient-based", "none"),
        "ipopt.bound_push": _POSITIVE,
        "ipopt.bound_frac": _number(0.0, 0.5),
        "ipopt.warm_start_init_point": _yes_no,
        "ipopt.mehrotra_algorithm": _yes_no,
        "ipopt.accept_every_trial_step": _yes_no,
        "ipopt.max_soc": _integer(0),
        "ipopt.print_level": _integer(0, 12),
    },
    "sqpmethod": {
        "tol_pr": _POSITIVE,
        "tol_du": _POSITIVE,
        "min_step_size": _POSITIVE,
        "max_iter_ls": _integer(0),
        "hessian_approximation": _choice("exact", "limited-memory"),
        "lbfgs_memory": _integer(1, 1000),
        "convexify_strategy": _choice("none", "regularize", "eigen-reflect", "eigen-clip"),
        "convexify_margin": _number(0.0, open_low=False),
        "max_iter_eig": _integer(1),
        "qpsol": _choice("qrqp", "osqp"),
        "elastic_mode": _flag,
        "print_iteration": _flag,
        "print_header": _flag,
        "print_status": _flag,
    },
}


#: ``auto`` runs both solvers: each option goes to the one it belongs to (the lists are disjoint).
ALLOWED = {**ALLOWED, "auto": {**ALLOWED["ipopt"], **ALLOWED["sqpmethod"]}}


def options_of(solver: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """The part of checked ``options`` (of a planner, ``auto`` included) that ``solver`` takes."""
    return {k: v for k, v in options.items() if k in ALLOWED[solver]}


def check_options(solver: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """The options as CasADi takes them, each checked; ScenarioError naming the first bad one."""
    allowed = ALLOWED[solver]
    out = {}
    for key, value in options.items():
        path = f"planner.options.{key}"
        if key not in allowed:
            others = [s for s, names in ALLOWED.items() if key in names]
            why = (
                f"an option of {others[0]}, not of {solver}"
                if others
                else "not an option pursuit-nlp passes on"
            )
            raise ScenarioError(path, f"{why} (see docs/scenario.md for the accepted options)")
        try:
            out[key] = allowed[key](value)
        except ValueError as exc:
            raise ScenarioError(path, str(exc)) from None
    return out


def qpsol_options(qpsol: str) -> dict[str, Any]:
    """The options that keep sqpmethod's QP solver quiet and reporting (not raising) failures."""
    if qpsol == "osqp":
        return {"osqp": {"verbose": False}, "error_on_fail": False}
    return {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}

"""Which solver options a scenario may set (planner_options.py), and the options the
solvers start from (solver_options.py): an allow-list, each value checked before any
solver is built, the same refusal for ``validate`` and ``solve``."""

from __future__ import annotations

from typing import Any

import casadi as ca
import pytest
from factories import small_dict
from references import fails

import pursuit_nlp as pn
from pursuit_nlp.planner_options import ALLOWED, check_options
from pursuit_nlp.solver_options import option_error, solver_defaults

ELSEWHERE = "(see docs/scenario.md for the accepted options)"


@pytest.mark.parametrize(
    ("solver", "options", "message"),
    [
        ("ipopt", {"ipopt.tol": 0}, "planner.options.ipopt.tol: must be > 0"),
        ("ipopt", {"ipopt.tol": "1e-6"}, "planner.options.ipopt.tol: must be a finite number"),
        (
            "ipopt",
            {"ipopt.bound_frac": 0.7},
            "planner.options.ipopt.bound_frac: must be > 0 and <= 0.5",
        ),
        (
            "ipopt",
            {"ipopt.max_soc": 2.5},
            "planner.options.ipopt.max_soc: must be an integer in 0..1000000000",
        ),
        (
            "ipopt",
            {"ipopt.mu_strategy": "fast"},
            "planner.options.ipopt.mu_strategy: must be one of monotone, adaptive",
        ),
        ("sqpmethod", {"elastic_mode": 1}, "planner.options.elastic_mode: must be true or false"),
        ("sqpmethod", {"qpsol": "qpoases"}, "planner.options.qpsol: must be one of qrqp, osqp"),
        (
            "ipopt",
            {"tol_pr": 1e-6},
            f"planner.options.tol_pr: an option of sqpmethod, not of ipopt {ELSEWHERE}",
        ),
        (
            "sqpmethod",
            {"ipopt.tol": 1e-6},
            f"planner.options.ipopt.tol: an option of ipopt, not of sqpmethod {ELSEWHERE}",
        ),
        # options that could run, write or replace something are not passed on
        (
            "ipopt",
            {"jit": True},
            f"planner.options.jit: not an option pursuit-nlp passes on {ELSEWHERE}",
        ),
        (
            "ipopt",
            {"ipopt.output_file": "x.txt"},
            f"planner.options.ipopt.output_file: not an option pursuit-nlp passes on {ELSEWHERE}",
        ),
        (
            "sqpmethod",
            {"max_iter": 0},
            f"planner.options.max_iter: not an option pursuit-nlp passes on {ELSEWHERE}",
        ),
    ],
)
def test_a_bad_option_is_named_with_what_is_wrong(
    solver: str, options: dict[str, object], message: str
) -> None:
    with pytest.raises(pn.ScenarioError) as info:
        check_options(solver, options)
    assert str(info.value) == message
    fails(small_dict(planner={"solver": solver, "options": options}), message)


def test_good_options_are_passed_on_as_casadi_takes_them() -> None:
    assert check_options("ipopt", {}) == {}
    out = check_options(
        "ipopt", {"ipopt.tol": 1, "ipopt.warm_start_init_point": True, "ipopt.max_soc": 2}
    )
    assert out == {"ipopt.tol": 1.0, "ipopt.warm_start_init_point": "yes", "ipopt.max_soc": 2}
    assert isinstance(out["ipopt.tol"], float)
    sc = pn.load_scenario(
        small_dict(planner={"solver": "sqpmethod", "options": {"qpsol": "osqp", "tol_du": 1e-7}})
    )
    assert sc.planner.options == {"qpsol": "osqp", "tol_du": 1e-7}


#: Values tried for each allowed option until its check accepts one.
SAMPLES = (
    1e-6,
    1,
    True,
    "yes",
    "exact",
    "monotone",
    "mumps",
    "gradient-based",
    "probing",
    "qrqp",
    "eigen-clip",
)


def test_every_allowed_option_is_one_casadi_knows() -> None:
    """The allow-list names real options: CasADi builds a solver with each of them (at a
    value the check accepts)."""
    x = ca.MX.sym("x")
    assert ALLOWED["auto"] == {**ALLOWED["ipopt"], **ALLOWED["sqpmethod"]}  # auto runs both
    assert not set(ALLOWED["ipopt"]) & set(ALLOWED["sqpmethod"])  # each option has one owner
    for solver in ("ipopt", "sqpmethod"):
        names = ALLOWED[solver]
        quiet = solver_defaults(solver, 5)
        for name, check in names.items():
            value = next(v for v in map(_accepted(check), SAMPLES) if v is not None)
            ca.nlpsol("probe", solver, {"x": x, "f": x**2}, {**quiet, name: value})


def _accepted(check: Any) -> Any:
    def attempt(value: object) -> object:
        try:
            return check(value)
        except ValueError:
            return None

    return attempt


def test_defaults_carry_the_iteration_limit_and_stay_quiet() -> None:
    ipopt = solver_defaults("ipopt", 17)
    assert ipopt["ipopt.max_iter"] == 17 and ipopt["ipopt.print_level"] == 0
    sqp = solver_defaults("sqpmethod", 17)
    assert sqp["max_iter"] == 17 and sqp["qpsol"] == "qrqp"
    assert not any(sqp[k] for k in ("print_time", "print_header", "print_iteration"))
    assert solver_defaults("ipopt", 1, verbose=True)["ipopt.print_level"] > 0
    assert solver_defaults("sqpmethod", 1, qpsol="osqp")["qpsol"] == "osqp"


def test_an_option_casadi_rejects_is_named() -> None:
    """What CasADi refuses is named by trying the options one at a time; options that it
    accepts one by one but not together name the section."""
    error = option_error("ipopt", {"ipopt.tol": 1e-7, "ipopt.no_such": 1}, "rejected")
    assert error.path == "planner.options.ipopt.no_such"
    assert error.message.startswith("rejected by CasADi ipopt: No such IPOPT option")
    error = option_error("ipopt", {"ipopt.tol": 1e-7}, "Error in Function: mismatch")
    assert error.path == "planner.options"
    assert error.message == "rejected by CasADi ipopt: Error in Function: mismatch"

"""``solve``: scenario in, :class:`~pursuit_nlp.results.RunResult` out (P1, then P2)."""

from __future__ import annotations

import functools
import platform
import time
import warnings
from collections.abc import Callable

import casadi as ca
import numpy as np

from ._version import __version__, installed_version, ipopt_version
from .control import synthesize_controls
from .exceptions import SolverWarning
from .loading import with_planner
from .mixed import fleet_sizes
from .objective import CoverageObjective
from .planner import plan
from .results import RunResult, check_result
from .scenario import Scenario
from .targets import all_target_moments
from .weights import coverage_weights

__all__ = ["solve", "versions"]


def versions() -> dict[str, str]:
    """Versions of the software that produced a result (a copy: the result may keep it)."""
    return dict(_versions())


@functools.cache  # the installed packages do not change while the process runs
def _versions() -> dict[str, str]:
    return {
        "pursuit_nlp": __version__,
        "casadi": str(getattr(ca, "__version__", "?")),
        "ipopt": ipopt_version(),
        "osqp": installed_version("osqp"),
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def solve(
    scenario: Scenario,
    *,
    strategy: str | None = None,
    horizon: int | None = None,
    solver: str | None = None,
    progress: Callable[[int], None] | None = None,
    verbose: bool = False,
) -> RunResult:
    """Plan the pursuers' trajectories (P1) and their controls (P2).

    Parameters
    ----------
    scenario
        A scenario from :func:`~pursuit_nlp.scenario.load_scenario`.
    strategy, horizon, solver
        Override the scenario's ``planner`` settings, validated by the file's rules
        (:func:`~pursuit_nlp.loading.with_planner`: a horizon only with ``receding``).
    progress
        Called with the number of steps done after each step.
    verbose
        Whether the NLP solver prints its own log to standard output.

    Returns
    -------
    RunResult
        ``success`` is False when some solve did not converge; the trajectory is still
        feasible (a fallback step was applied, see ``fallback``) and a
        :class:`~pursuit_nlp.exceptions.SolverWarning` is issued.  The result is checked
        against every constraint (:func:`~pursuit_nlp.results.verify`, kept in
        ``violations``); a violation, which the planner's checks should make impossible,
        is never silent: ``success`` is False and a SolverWarning names it.

    Raises
    ------
    ScenarioError
        For invalid overrides, or solver options that CasADi rejects.
    """
    t_start = time.perf_counter()
    scenario = with_planner(scenario, strategy=strategy, horizon=horizon, solver=solver)
    t0 = time.perf_counter()
    objective = CoverageObjective(scenario)
    means, covs = all_target_moments(scenario)  # for the weights and for the result
    weights = coverage_weights(scenario, objective.quad, moments=(means, covs))
    t_weights = time.perf_counter() - t0
    p1 = plan(scenario, objective, weights, progress=progress, verbose=verbose)
    p2 = synthesize_controls(scenario, p1.states, guess=p1.inputs)
    if not p2.found:
        warnings.warn(
            f"the control QP (P2) was not solved: its inputs miss the plan by {p2.residual:.2g} "
            f"(OSQP: {p2.osqp_status}); the plan's own inputs are in plan_controls",
            SolverWarning,
            stacklevel=2,
        )
    positions = scenario.dynamics.position(p1.states)
    values = objective.values(weights[1:], positions[1:])
    pl = scenario.planner
    result = RunResult(
        scenario=scenario.name,
        strategy=pl.strategy,
        solver=pl.solver,
        horizon=pl.window(scenario.steps),
        states=p1.states,
        positions=positions,
        controls=p2.controls,
        plan_controls=p1.inputs,
        objective=values,
        solver_status=[r.raw_status for r in p1.records],
        status=[r.status for r in p1.records],
        fallback=[r.fallback or "" for r in p1.records],
        solved_by=[r.solver for r in p1.records],
        iterations=np.array([r.iterations for r in p1.records]),
        control_residual=p2.residual,
        control_found=p2.found,
        timings={
            "weights_s": t_weights,
            "build_s": p1.build_s,
            "solve_s": p1.solve_s,
            "control_s": p2.solve_s,
            "total_s": time.perf_counter() - t_start,
        },
        versions=versions(),
        target_means=means,
        target_covs=covs,
        weights=weights,
        **fleet_sizes(scenario),
    )
    check_result(scenario, result, stacklevel=3)
    return result

"""P1 over all steps: the strategies, each a way of moving windows along the run.

``greedy`` solves one step at a time (as in the paper), ``receding`` a window of
``horizon`` steps of which it applies the first, ``full`` one window of every step,
applied whole; :meth:`~pursuit_nlp.scenario.Planner.window` is the rule.  Every window
is advanced by the one :class:`~pursuit_nlp.stepping.Stepper`.  A window of several steps
starts from the greedy plan over its steps: a feasible trajectory that already follows
the targets (from coasting, an SQP can stall far away on long windows).

The NLP of a window is built once per problem shape and kept for later runs in the same
thread (:func:`window_problem`): solving does not change it.

The ``auto`` solver (the default) is sqpmethod, several times faster than IPOPT on these
windows (a few iterations of small dense QPs), with IPOPT for a window that sqpmethod does
not converge on (its QP can stall where many constraints are active, or its Hessian's
convexification fail with many pursuers); which one each applied step came from is
recorded.  A fleet with inertia is planned by IPOPT alone: sqpmethod's QPs stall on its
braking windows (:func:`stepper`).
"""

from __future__ import annotations

import functools
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from . import status as st
from .compiled import compiler
from .exceptions import ScenarioError, SolverWarning
from .nlp import WindowProblem
from .objective import CoverageObjective
from .patch_coverage import kernel_available
from .patch_window import PatchWindowProblem
from .patches import patch_ranges, patch_work, reach_boxes, truncation_radius
from .planner_options import options_of
from .quadrature import Quadrature
from .records import StepRecord
from .safe_window import SafeWindowProblem
from .safety import analyse, method, terminal_slots
from .scenario import Planner, Scenario
from .stepping import Stepper
from .values import fingerprint, freeze

__all__ = [
    "PATCH_SHARE",
    "Plan",
    "build",
    "coverage_form",
    "greedy_guess",
    "plan",
    "stepper",
    "window_problem",
]

#: ``planner.coverage: auto`` takes the patches when they visit at most this share of the
#: nodes the dense objective visits (:func:`coverage_form`).  Both run the same C kernel;
#: the dense one is called by CasADi directly, the patches through Python callbacks.  In
#: the ``swarm`` study, 10 pursuers on 100^2 cells (share 0.46) ran faster dense (sqpmethod
#: 0.010 against 0.012 s a step, ipopt 0.015 against 0.024 s) and 30 on 200^2 (share 0.06)
#: faster on patches (0.09 against 0.63 s): the two cross at a share of about 0.3-0.37.
PATCH_SHARE = 0.3

#: Window problems kept for reuse, per thread (a CasADi solver is not re-entrant), oldest dropped first.
_PROBLEMS = threading.local()
_KEEP_PROBLEMS = 8


@dataclass
class Plan:
    """The outcome of P1 over all steps."""

    states: np.ndarray  # (T+1, n, d)
    inputs: np.ndarray  # (T, n, r)
    records: list[StepRecord] = field(default_factory=list)
    build_s: float = 0.0
    solve_s: float = 0.0

    @property
    def failed_steps(self) -> list[int]:
        """Steps (1-based) whose solve did not converge."""
        return [i + 1 for i, rec in enumerate(self.records) if rec.status not in st.CONVERGED]


def coverage_form(
    scenario: Scenario,
    planner: Planner,
    objective: CoverageObjective,
    length: int,
    inertia: bool = False,
) -> str:
    """How a window's coverage is evaluated: ``dense`` (every node sees every sensor) or
    ``patches`` (each sensor on its patch, :class:`~pursuit_nlp.patch_window.PatchWindowProblem`).

    ``planner.coverage`` decides when it is not ``auto``.  ``auto`` takes the patches when
    they save work: the first window's patches (from the initial states), with their
    overlaps, visit at most :data:`PATCH_SHARE` of the nodes the dense objective visits
    (:func:`~pursuit_nlp.patches.patch_work`), the fleet has no inertia and a C compiler is
    at hand.  A sensor that sees much of the region (the paper's fleets) keeps the dense
    objective.

    Raises
    ------
    ScenarioError
        For ``planner.coverage: patches`` with a fleet with inertia (whose braking tail and
        terminal rows are built on the dense window), or without a C compiler.
    """
    if planner.coverage == "dense":
        return "dense"
    if planner.coverage == "patches":
        if inertia:
            raise ScenarioError(
                "planner.coverage",
                "patches are not offered for a fleet with inertia; use dense or auto",
            )
        if not kernel_available():
            raise ScenarioError("planner.coverage", "patches need a C compiler; use dense or auto")
        return "patches"
    if inertia or not kernel_available():
        return "dense"
    return "patches" if _patch_share(scenario, objective.quad, length) <= PATCH_SHARE else "dense"


@functools.lru_cache(maxsize=32)
def _patch_share(scenario: Scenario, quad: Quadrature, length: int) -> float:
    """The first window's patch work over the dense objective's (kept: every run of a
    scenario asks for it)."""
    lo, hi = reach_boxes(scenario.dynamics, scenario.initial_states, scenario.region, length)
    radius = truncation_radius(scenario.lambdas, scenario.f0s)
    work = sum(patch_work(*patch_ranges(quad.axes, lo[t], hi[t], radius)) for t in range(length))
    n = scenario.n_pursuers
    return work / (length * quad.size * n * (n + 1) // 2)


def window_problem(
    scenario: Scenario,
    planner: Planner,
    objective: CoverageObjective,
    length: int,
    verbose: bool = False,
) -> WindowProblem:
    """A :class:`~pursuit_nlp.nlp.WindowProblem`, built once per problem shape and kept for
    the thread.

    The shape is everything the NLP is built from: the dynamics, region, collision radius
    and number of pursuers, the grid, the window's length and the planner's settings.  The
    targets and the sensors are parameters of each solve, so a later run that differs
    only in those reuses the NLP; its ``build_s`` is then the time of the lookup.  A large
    fleet of narrow sensors gets a :class:`~pursuit_nlp.patch_window.PatchWindowProblem`
    (:func:`coverage_form`); a fleet with inertia gets a
    :class:`~pursuit_nlp.safe_window.SafeWindowProblem` (its braking tail or terminal rows,
    :func:`~pursuit_nlp.safety.method`).  ``auto`` builds its first solver's: sqpmethod, or
    IPOPT for a fleet with inertia.
    """
    t0 = time.perf_counter()
    safety = analyse(scenario.dynamics, scenario.region)
    how = method(safety, length)
    if how == "terminal" and scenario.region.keep_out:
        how = "tail"  # the braking sets of boxes know Q, not the zones; a tail keeps out of them
    if planner.solver == "auto":  # its first solver (the backup is :func:`stepper`'s)
        planner = _solved_by(planner, "sqpmethod" if how == "none" else "ipopt")
    form = coverage_form(scenario, planner, objective, length, inertia=how != "none")
    cache: dict[str, WindowProblem] = _PROBLEMS.__dict__.setdefault("cache", {})
    key = fingerprint(
        scenario.dynamics,
        scenario.region,
        scenario.collision_radius,
        scenario.n_pursuers,
        objective.quad,
        planner,
        length,
        verbose,
        compiler(),
        how,
        safety.steps,
        form,
    )
    problem = cache.pop(key, None)
    if problem is None:
        if form == "patches":
            problem = PatchWindowProblem(scenario, planner, objective, length, verbose)
        elif how == "none":
            problem = WindowProblem(scenario, planner, objective, length, verbose)
        else:
            problem = SafeWindowProblem(
                scenario,
                planner,
                objective,
                length,
                verbose,
                method=how,
                steps=safety.steps,
                slots=terminal_slots(safety, length),
            )
        built = problem.build_s
    else:
        built = time.perf_counter() - t0
    cache[key] = problem  # most recently used last
    while len(cache) > _KEEP_PROBLEMS:
        cache.pop(next(iter(cache)))
    problem.build_s = built
    return problem


@functools.lru_cache(maxsize=32)
def _solved_by(planner: Planner, solver: str) -> Planner:
    """``planner`` with one solver and the options that are that solver's."""
    return replace(planner, solver=solver, options=freeze(options_of(solver, planner.options)))


def stepper(
    scenario: Scenario,
    planner: Planner,
    objective: CoverageObjective,
    length: int,
    verbose: bool = False,
    *,
    retry: bool = True,
) -> Stepper:
    """The :class:`~pursuit_nlp.stepping.Stepper` of windows of ``length`` steps.

    ``auto``: sqpmethod, with IPOPT (built when first needed) solving a window again when
    sqpmethod did not converge on it; IPOPT alone for a fleet with inertia.
    """
    problem = window_problem(scenario, planner, objective, length, verbose)
    if planner.solver != "auto" or problem.solver_name == "ipopt":
        return Stepper(scenario, problem, retry=retry)
    ipopt = _solved_by(planner, "ipopt")
    backup = functools.partial(window_problem, scenario, ipopt, objective, length, verbose)
    return Stepper(scenario, problem, retry=retry, backup=backup)


def build(scenario: Scenario, objective: CoverageObjective | None = None) -> WindowProblem:
    """The window NLP a run of ``scenario`` solves, built as :func:`plan` builds it (and kept;
    with ``auto`` both solvers' are built).

    What ``validate`` does to check the solver options: CasADi refuses an option when the
    solver is built, as a :class:`~pursuit_nlp.exceptions.ScenarioError` naming it.
    """
    objective = objective or CoverageObjective(scenario)
    pl = scenario.planner
    made = stepper(scenario, pl, objective, pl.window(scenario.steps))
    if made.backup is not None:
        made.backup()
    return made.problem


def _run(
    advancer: Stepper,
    s0: np.ndarray,
    weights: np.ndarray,
    steps: int,
    whole: bool,
    progress: Callable[[int], None] | None,
) -> tuple[np.ndarray, np.ndarray, list[StepRecord]]:
    """Move the fleet from ``s0`` over ``steps`` steps, window after window."""
    L = advancer.problem.length
    states = np.empty((steps + 1, *s0.shape))
    inputs = np.empty((steps, s0.shape[0], advancer.dynamics.input_dim))
    states[0] = s0
    records: list[StepRecord] = []
    t = 0
    while t < steps:
        active = min(L, steps - t)
        for step in advancer.advance(
            states[t], weights[t + 1 : t + 1 + active], active, active if whole else 1, t
        ):
            states[t + 1], inputs[t] = step.state, step.inputs
            records.append(step.record)
            t += 1
            if progress is not None:
                progress(t)
    return states, inputs, records


def greedy_guess(
    scenario: Scenario,
    objective: CoverageObjective,
    s0: np.ndarray,
    weights: np.ndarray,
    steps: int,
    max_iter: int,
) -> Plan:
    """The greedy plan over ``steps`` steps from ``s0`` (``weights``: rows 0 .. steps).

    The first guess of every window of several steps.  It is only a guess, so it is made by
    the solver that is fastest on one-step problems (sqpmethod: a few cheap iterations),
    without the options meant for the main solver, and its own trouble is not reported.
    """
    greedy = Planner("greedy", 1, "sqpmethod", max_iter)
    advancer = Stepper(scenario, window_problem(scenario, greedy, objective, 1))
    advancer.start()
    states, inputs, records = _run(advancer, s0, weights, steps, False, None)
    return Plan(states, inputs, records, advancer.build_s, advancer.solve_s)


def plan(
    scenario: Scenario,
    objective: CoverageObjective,
    weights: np.ndarray,
    progress: Callable[[int], None] | None = None,
    *,
    planner: Planner | None = None,
    steps: int | None = None,
    verbose: bool = False,
) -> Plan:
    """Solve P1 over the run.

    Parameters
    ----------
    scenario
        The problem.
    objective
        Its coverage objective.
    weights
        Coverage weights of every step, shape ``(T+1, K)``.
    progress
        Optional callable ``progress(n_steps_done)`` called after each applied step.
    planner
        The method (default: the scenario's ``planner`` section).
    steps
        Plan only the first ``T = steps`` steps (default: the scenario's ``steps``).
    verbose
        Whether the solver prints its own log (not that of the greedy first guess).

    Returns
    -------
    Plan
        States ``(T+1, n, d)``, inputs ``(T, n, r)`` and one record per applied step; a
        :class:`~pursuit_nlp.exceptions.SolverWarning` says which steps did not converge.
    """
    pl = scenario.planner if planner is None else planner
    T = scenario.steps if steps is None else min(int(steps), scenario.steps)
    L = pl.window(T)
    whole = pl.strategy == "full"
    s0 = scenario.initial_states
    advancer = stepper(scenario, pl, objective, L, verbose, retry=not whole)
    warm = greedy_guess(scenario, objective, s0, weights, L, pl.max_iter) if L > 1 else None
    advancer.start(None if warm is None else (warm.states[1:].copy(), warm.inputs.copy()))
    states, inputs, records = _run(advancer, s0, weights, T, whole, progress)
    solve_s = advancer.solve_s + (0.0 if warm is None else warm.build_s + warm.solve_s)
    result = Plan(states, inputs, records, advancer.build_s, solve_s)
    fell_back = advancer.guard is not None and any(r.fallback for r in records)
    if whole and warm is not None and (result.failed_steps or fell_back):
        # a full window that did not converge may end below the greedy plan it started
        # from (a stalled SQP, say); that plan is feasible, so the better of the two is kept
        # (with inertia, also when the window's plan did not check and its braking plan was
        # flown instead)
        position, W = scenario.dynamics.position, weights[1 : T + 1]
        if (
            objective.values(W, position(warm.states[1:])).sum()
            > objective.values(W, position(states[1:])).sum()
        ):
            result.states, result.inputs = warm.states.copy(), warm.inputs.copy()
            result.records = [replace(r, fallback="warm_start") for r in records]
    failed = result.failed_steps
    if failed:
        shown = ", ".join(map(str, failed[:10])) + (" ..." if len(failed) > 10 else "")
        warnings.warn(
            f"{len(failed)} of {len(records)} steps did not converge (steps {shown})",
            SolverWarning,
            stacklevel=2,
        )
    return result

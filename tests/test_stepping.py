"""The one step-advance (stepping.py): coasting, moving a plan on, and the Stepper's
retries and fallbacks, with window problems that fail on purpose."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from factories import double_integrator, small_dict
from references import FinishedSolver

import pursuit_nlp as pn
from pursuit_nlp import status as st
from pursuit_nlp.nlp import WindowProblem
from pursuit_nlp.objective import CoverageObjective
from pursuit_nlp.planner import stepper, window_problem
from pursuit_nlp.records import WindowSolution
from pursuit_nlp.scenario import PursuerDynamics
from pursuit_nlp.stepping import Stepper, coast, shift


class WithoutStatus:
    """A window problem whose solves ``fail`` (by call number, from 1) end without a status,
    keeping the real solver's iterate; the other calls are the real problem's."""

    def __init__(self, problem: WindowProblem, fail: set[int] | None = None) -> None:
        self.problem = problem
        self.fail = fail
        self.starts: list[np.ndarray] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.problem, name)

    def solve(
        self,
        s_prev: np.ndarray,
        weights: np.ndarray,
        active: int,
        x0: np.ndarray,
        sensing: tuple[np.ndarray, np.ndarray],
        warm: Any = None,
    ) -> WindowSolution:
        self.starts.append(np.array(x0))
        sol = self.problem.solve(s_prev, weights, active, x0, sensing, warm)
        if self.fail is not None and len(self.starts) not in self.fail:
            return sol
        finished = FinishedSolver(self.problem.pack(sol.states, sol.inputs))
        return self.problem.run_solver(finished, x0)


def _run(stepper: Stepper, sc: pn.Scenario, W: np.ndarray) -> tuple[np.ndarray, list[Any]]:
    """The greedy loop of the planner, step by step."""
    states = [sc.initial_states]
    records = []
    for t in range(sc.steps):
        (step,) = stepper.advance(states[-1], W[t + 1 : t + 2], 1)
        states.append(step.state)
        records.append(step.record)
    return np.array(states), records


def test_coasting_follows_the_dynamics_with_the_coasting_input() -> None:
    sc = pn.load_scenario(double_integrator(n=2))
    dyn = sc.dynamics
    states, inputs = coast(dyn, sc.initial_states, 3)
    assert states.shape == (3, 2, 4) and inputs.shape == (3, 2, 2)
    np.testing.assert_array_equal(inputs, 0.0)
    # no acceleration: the velocity stays, the position moves by it
    np.testing.assert_allclose(states[:, 1, 2:], [[0.3, 0.0]] * 3)
    np.testing.assert_allclose(states[:, 1, 0], [0.06, 0.12, 0.18])
    pushed = PursuerDynamics(dyn.A, dyn.B, np.array([0.5, -2.0]), np.array([2.0, 2.0]), dyn.C)
    states, inputs = coast(pushed, sc.initial_states, 2)
    np.testing.assert_array_equal(inputs[..., 0], 0.5)  # zero clipped into U
    np.testing.assert_allclose(states[0], sc.initial_states @ dyn.A.T + inputs[0] @ dyn.B.T)


def test_shift_drops_the_first_step_and_repeats_the_last_input() -> None:
    sc = pn.load_scenario(double_integrator(n=2))
    dyn = sc.dynamics
    rng = np.random.default_rng(1)
    inputs = rng.uniform(-1, 1, (3, 2, 2))
    states = np.empty((3, 2, 4))
    s = sc.initial_states
    for k in range(3):
        s = s @ dyn.A.T + inputs[k] @ dyn.B.T
        states[k] = s
    moved_s, moved_u = shift(states, inputs, dyn)
    np.testing.assert_array_equal(moved_u, inputs[[1, 2, 2]])
    np.testing.assert_array_equal(moved_s[:2], states[1:])
    np.testing.assert_allclose(moved_s[2], states[2] @ dyn.A.T + inputs[2] @ dyn.B.T)


def test_a_feasible_iterate_without_a_status_is_what_is_applied() -> None:
    """Every solve ends without statistics (sqpmethod's failed convexification): each step
    is 'failed', yet its iterate, feasible, is applied ('iterate_feasible'), not a coasting
    or holding step: the fleet flies the trajectory of the converged run."""
    sc = pn.load_scenario(double_integrator(n=2, steps=5, solver="sqpmethod"))
    good = pn.solve(sc)
    assert good.success
    obj = CoverageObjective(sc)
    stepper = Stepper(sc, WithoutStatus(window_problem(sc, sc.planner, obj, 1)))  # type: ignore[arg-type]
    stepper.start()
    states, records = _run(stepper, sc, obj.weights())
    assert {r.status for r in records} == {st.FAILED}
    assert {r.raw_status for r in records} == {"no_status"}
    assert {r.fallback for r in records} == {"iterate_feasible"}
    np.testing.assert_allclose(states, good.states, rtol=0, atol=1e-12)


def test_a_solve_that_fails_from_a_plan_is_solved_again_from_coasting(small: pn.Scenario) -> None:
    """The second step's solve (from the first step's plan moved on) fails: it is solved
    again from coasting, and the converged answer is applied with both solves' iterations."""
    obj = CoverageObjective(small)
    W = obj.weights()
    problem = WithoutStatus(window_problem(small, small.planner, obj, 1), fail={2})
    stepper = Stepper(small, problem)  # type: ignore[arg-type]
    stepper.start()
    first = stepper.advance(small.initial_states, W[1:2], 1)[0]
    assert first.record.status in st.CONVERGED and len(problem.starts) == 1
    second = stepper.advance(first.state, W[2:3], 1)[0]
    assert len(problem.starts) == 3
    coasting = problem.pack(*coast(small.dynamics, first.state, 1))
    assert not np.allclose(problem.starts[1], coasting)
    np.testing.assert_array_equal(problem.starts[2], coasting)
    assert second.record.status in st.CONVERGED and second.record.fallback is None
    assert second.record.iterations > 0


def test_a_window_applied_whole_is_not_retried() -> None:
    """``retry=False`` (a ``full`` window, whose caller keeps a plan of its own): a failed
    solve is not tried again, and its steps go through the fallbacks."""
    sc = pn.load_scenario(small_dict(steps=3))
    obj = CoverageObjective(sc)
    problem = WithoutStatus(window_problem(sc, sc.planner, obj, 3))
    stepper = Stepper(sc, problem, retry=False)  # type: ignore[arg-type]
    stepper.start(coast(sc.dynamics, sc.initial_states, 3))
    steps = stepper.advance(sc.initial_states, obj.weights()[1:4], 3, apply=3)
    assert len(problem.starts) == 1 and len(steps) == 3
    assert [s.record.status for s in steps] == [st.FAILED] * 3
    assert steps[0].record.fallback == "iterate_feasible"
    assert [s.record.iterations for s in steps[1:]] == [0, 0]


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_the_stepper_flies_what_the_planner_flies(solver: str) -> None:
    """The greedy planner is the Stepper's loop: the same states."""
    sc = pn.load_scenario(small_dict(planner={"solver": solver}))
    obj = CoverageObjective(sc)
    stepper = Stepper(sc, window_problem(sc, sc.planner, obj, 1))
    stepper.start()
    states, records = _run(stepper, sc, obj.weights())
    assert all(r.status in st.CONVERGED for r in records)
    np.testing.assert_allclose(states, pn.solve(sc).states, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# The auto solver: sqpmethod, and IPOPT where it does not converge


def test_auto_solves_a_window_again_with_ipopt_where_sqpmethod_did_not_converge() -> None:
    """Step 2's sqpmethod solves (from the plan, then from coasting) end without a status:
    IPOPT solves the window from the plan and its answer is applied, recorded as IPOPT's;
    the step is the one a converged sqpmethod solve applies (the same local optimum)."""
    sc = pn.load_scenario(small_dict(steps=4))
    assert sc.planner.solver == "auto"
    obj = CoverageObjective(sc)
    W = obj.weights()
    advancer = stepper(sc, sc.planner, obj, 1)
    assert advancer.problem.solver_name == "sqpmethod" and advancer.backup is not None
    failing = WithoutStatus(advancer.problem, fail={2, 3})
    advancer.problem = failing  # type: ignore[assignment]
    advancer.start()
    states, records = _run(advancer, sc, W)
    assert [r.solver for r in records] == ["sqpmethod", "ipopt", "sqpmethod", "sqpmethod"]
    assert all(r.status in st.CONVERGED and r.fallback is None for r in records)
    assert len(failing.starts) == 5  # steps 1, 3, 4 once; step 2 twice (plan, coasting)
    plain = Stepper(sc, window_problem(sc, sc.planner, obj, 1))
    plain.start()
    reference, _ = _run(plain, sc, W)
    np.testing.assert_allclose(states, reference, rtol=0, atol=1e-6)


def test_auto_keeps_the_first_solvers_iterate_when_neither_converges() -> None:
    sc = pn.load_scenario(small_dict(steps=2))
    obj = CoverageObjective(sc)
    advancer = stepper(sc, sc.planner, obj, 1)
    advancer.problem = WithoutStatus(advancer.problem)  # type: ignore[assignment]
    backup = advancer.backup
    assert backup is not None
    advancer.backup = lambda: WithoutStatus(backup())  # type: ignore[assignment, return-value]
    advancer.start()
    _, records = _run(advancer, sc, obj.weights())
    assert [r.status for r in records] == [st.FAILED] * 2
    assert [r.solver for r in records] == ["sqpmethod"] * 2
    assert [r.fallback for r in records] == ["iterate_feasible"] * 2


def test_auto_plans_fleets_with_inertia_with_ipopt_alone() -> None:
    sc = pn.load_scenario(double_integrator(n=2))
    obj = CoverageObjective(sc)
    advancer = stepper(sc, sc.planner, obj, 1)
    assert advancer.problem.solver_name == "ipopt" and advancer.backup is None

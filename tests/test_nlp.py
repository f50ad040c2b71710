"""P1 over one window (nlp.py): the parametric NLP built once and re-solved with new
states, weights and sensors; IPOPT's warm start; sqpmethod's scaled weights; steps past
the run's end; and solves that end without a status."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from factories import double_integrator, small_dict
from references import FinishedSolver

import pursuit_nlp as pn
from pursuit_nlp import status as st
from pursuit_nlp.loading import with_planner
from pursuit_nlp.nlp import WindowProblem
from pursuit_nlp.objective import CoverageObjective
from pursuit_nlp.scenario import Planner, Pursuer, Sensing
from pursuit_nlp.stepping import coast

#: A window is solved by one solver (``auto`` is the stepper's pair of them).
IPOPT = Planner("greedy", 1, "ipopt")


def _coasting_start(problem: WindowProblem, sc: pn.Scenario, s0: np.ndarray) -> np.ndarray:
    return problem.pack(*coast(sc.dynamics, s0, problem.length))


def test_ipopt_warm_start_from_multipliers_saves_iterations(
    fig4: pn.Scenario, fig4_runs: dict
) -> None:
    """Each greedy step solved cold and warm (from the previous step's multipliers): the same
    coverage (the optimum can be flat: inputs may differ by ~1e-5 at equal value), and fewer
    IPOPT iterations in total warm."""
    obj = CoverageObjective(fig4)
    W = obj.weights()
    problem = WindowProblem(fig4, IPOPT, obj, 1)
    sensing = (fig4.lambdas, fig4.f0s)
    states = fig4_runs["greedy", "ipopt"].states
    cold_its = warm_its = 0
    last = problem.solve(states[0], W[1:2], 1, _coasting_start(problem, fig4, states[0]), sensing)
    for t in range(1, fig4.steps):
        lam = last.multipliers
        x0 = _coasting_start(problem, fig4, states[t])
        warm = problem.solve(states[t], W[t + 1 : t + 2], 1, x0, sensing, warm=lam)
        cold = last = problem.solve(states[t], W[t + 1 : t + 2], 1, x0, sensing)
        assert warm.record.status in st.CONVERGED and cold.record.status in st.CONVERGED
        assert obj.value(W[t + 1], warm.states[0]) == pytest.approx(
            obj.value(W[t + 1], cold.states[0]), rel=1e-9
        )
        cold_its += cold.record.iterations
        warm_its += warm.record.iterations
    assert warm_its < 0.9 * cold_its


def test_sqpmethod_starts_from_the_multipliers_it_is_given(fig4: pn.Scenario) -> None:
    """Started at a greedy step's optimum with that step's multipliers (its active input
    bounds), sqpmethod stops at once, at the same point; started there without them (none:
    not those of the solve before), it needs iterations to find the active set again."""
    obj = CoverageObjective(fig4)
    W = obj.weights()
    problem = WindowProblem(fig4, Planner("greedy", 1, "sqpmethod"), obj, 1)
    sensing = (fig4.lambdas, fig4.f0s)
    s = fig4.initial_states
    for t in range(4):
        sol = problem.solve(s, W[t + 1 : t + 2], 1, _coasting_start(problem, fig4, s), sensing)
        lam = sol.multipliers
        assert lam is not None
        assert np.sum(np.abs(lam[0]) > 1e-9) >= 4  # input bounds active at the optimum
        at = problem.pack(sol.states, sol.inputs)
        warm = problem.solve(s, W[t + 1 : t + 2], 1, at, sensing, warm=lam)
        assert warm.record.iterations == 0 and warm.record.status in st.CONVERGED
        np.testing.assert_array_equal(warm.inputs, sol.inputs)
        cold = problem.solve(s, W[t + 1 : t + 2], 1, at, sensing)
        assert cold.record.iterations >= 1 and cold.record.status in st.CONVERGED
        np.testing.assert_allclose(cold.inputs, sol.inputs, atol=1e-7)
        s = sol.states[0]


def test_a_solution_keeps_the_multipliers_of_its_own_solve(fig4: pn.Scenario) -> None:
    """The stepper starts the next step from the multipliers of the answer it applied; a
    later solve of the same NLP (a way-home re-solve it then drops) does not change them."""
    obj = CoverageObjective(fig4)
    W = obj.weights()
    problem = WindowProblem(fig4, Planner("greedy", 1, "sqpmethod"), obj, 1)
    sensing, s = (fig4.lambdas, fig4.f0s), fig4.initial_states
    first = problem.solve(s, W[1:2], 1, _coasting_start(problem, fig4, s), sensing)
    assert first.multipliers is not None
    lam = tuple(m.copy() for m in first.multipliers)
    other = problem.solve(s, W[9:10], 1, _coasting_start(problem, fig4, s), sensing)
    assert other.multipliers is not None and not np.array_equal(other.multipliers[0], lam[0])
    np.testing.assert_array_equal(first.multipliers[0], lam[0])
    np.testing.assert_array_equal(first.multipliers[1], lam[1])
    # and they are that solve's: solved again, the same problem gives them again
    again = problem.solve(s, W[1:2], 1, _coasting_start(problem, fig4, s), sensing)
    assert again.multipliers is not None
    np.testing.assert_array_equal(again.multipliers[0], lam[0])
    np.testing.assert_array_equal(again.multipliers[1], lam[1])


def test_sqpmethod_answer_does_not_depend_on_the_units_of_the_weights(fig4: pn.Scenario) -> None:
    """sqpmethod's tolerances are absolute, so its windows are solved on weights scaled down
    to one expected target per step (fig4 expects 2.8 to 5.2): weights 1000 times larger (as
    from 1000 times as many identical targets) give the same iterates, step for step; with
    the scaling switched off they would take other iterations."""
    sc = with_planner(fig4, solver="sqpmethod")
    obj = CoverageObjective(sc)
    W = obj.weights()
    problem = WindowProblem(sc, sc.planner, obj, 1)
    assert problem.normalise
    sensing = (sc.lambdas, sc.f0s)
    states = sc.initial_states
    its: dict[bool, list[tuple[int, int]]] = {True: [], False: []}
    for normalise in (True, False):
        problem.normalise = normalise
        for t in range(0, sc.steps, 6):
            x0 = _coasting_start(problem, sc, states)
            one = problem.solve(states, W[t + 1 : t + 2], 1, x0, sensing)
            many = problem.solve(states, 1000.0 * W[t + 1 : t + 2], 1, x0, sensing)
            assert one.record.status in st.CONVERGED and many.record.status in st.CONVERGED
            if normalise:
                np.testing.assert_allclose(many.inputs, one.inputs, rtol=0, atol=1e-9)
            its[normalise].append((one.record.iterations, many.record.iterations))
    assert all(a == b for a, b in its[True])
    assert any(a != b for a, b in its[False])


def test_the_sensors_are_parameters_of_each_solve() -> None:
    """One NLP serves fleets of any sensors: solved with another fleet's (lambda, f0) it
    gives what an NLP built for that fleet gives.  (Inputs of up to 20: the optimum of a
    step lies inside U, where the sensors move it.)"""
    d = small_dict()
    d["pursuers"]["dynamics"].update(u_lower=[-20.0, -20.0], u_upper=[20.0, 20.0])
    small = pn.load_scenario(d)
    obj = CoverageObjective(small)
    W = obj.weights()
    shared = WindowProblem(small, IPOPT, obj, 1)
    sharp = dataclasses.replace(
        small, pursuers=tuple(Pursuer(p.s0, Sensing(1.5, 0.9)) for p in small.pursuers)
    )
    own = WindowProblem(sharp, IPOPT, CoverageObjective(sharp), 1)
    s0 = small.initial_states
    x0 = _coasting_start(shared, small, s0)
    wide = shared.solve(s0, W[1:2], 1, x0, (small.lambdas, small.f0s))
    narrow = shared.solve(s0, W[1:2], 1, x0, (sharp.lambdas, sharp.f0s))
    alone = own.solve(s0, W[1:2], 1, x0, (sharp.lambdas, sharp.f0s))
    for sol in (wide, narrow, alone):
        assert sol.record.status in st.CONVERGED
    np.testing.assert_allclose(narrow.inputs, alone.inputs, rtol=0, atol=1e-9)
    assert np.abs(wide.inputs).max() < 19.0 and np.abs(narrow.inputs).max() < 19.0
    assert not np.allclose(narrow.inputs, wide.inputs, atol=1e-2)


def test_steps_past_the_end_coast_and_carry_no_weight() -> None:
    """A window of 3 steps with only its first live (receding near the end of a run): the
    later steps get the coasting input, whatever their weights say."""
    sc = pn.load_scenario(double_integrator(n=2, steps=3))
    obj = CoverageObjective(sc)
    W = obj.weights()
    problem = WindowProblem(sc, Planner("receding", 3, "ipopt"), obj, 3)
    s0 = sc.initial_states
    x0 = problem.pack(*coast(sc.dynamics, s0, 3))
    sol = problem.solve(s0, W[1:4], 1, x0, (sc.lambdas, sc.f0s))
    assert sol.record.status in st.CONVERGED
    np.testing.assert_allclose(sol.inputs[1:], 0.0, atol=1e-12)
    # the later states follow the coasting dynamics from the first step
    after = coast(sc.dynamics, sol.states[0], 2)[0]
    np.testing.assert_allclose(sol.states[1:], after, atol=1e-9)
    live = problem.solve(s0, W[1:4], 3, x0, (sc.lambdas, sc.f0s))
    assert live.record.status in st.CONVERGED and np.abs(live.inputs[1:]).max() > 1e-3


def test_pack_unpack_and_shift_multipliers(small: pn.Scenario) -> None:
    obj = CoverageObjective(small)
    problem = WindowProblem(small, Planner("receding", 3, "ipopt"), obj, 3)
    rng = np.random.default_rng(0)
    states, inputs = rng.normal(size=(3, 2, 2)), rng.normal(size=(3, 2, 2))
    x = problem.pack(states, inputs)
    assert x.shape == (24,)
    back = problem.unpack(x)
    np.testing.assert_array_equal(back[0], states)
    np.testing.assert_array_equal(back[1], inputs)
    # multipliers are moved a step on like the plan: each step's block, the last repeated
    lam_x = np.arange(24.0)
    lam_g = np.arange(3.0 * 5)  # per step: 4 dynamics rows and one collision pair
    moved_x, moved_g = problem.shift_multipliers(lam_x, lam_g)
    steps_x = lam_x[:12].reshape(3, 4), lam_x[12:].reshape(3, 4)
    np.testing.assert_array_equal(moved_x[:12].reshape(3, 4), steps_x[0][[1, 2, 2]])
    np.testing.assert_array_equal(moved_x[12:].reshape(3, 4), steps_x[1][[1, 2, 2]])
    np.testing.assert_array_equal(moved_g.reshape(3, 5), lam_g.reshape(3, 5)[[1, 2, 2]])


def test_a_solve_without_a_status_keeps_its_iterate() -> None:
    """A solver that ends without statistics: the solve is 'failed' (raw ``no_status``), and
    its iterate is what it returns, not its start."""
    sc = pn.load_scenario(double_integrator(n=2, steps=5, solver="sqpmethod"))
    obj = CoverageObjective(sc)
    problem = WindowProblem(sc, sc.planner, obj, 1)
    s0 = sc.initial_states
    x0 = _coasting_start(problem, sc, s0)
    good = problem.solve(s0, obj.weights()[1:2], 1, x0, (sc.lambdas, sc.f0s))
    assert good.record.status in st.CONVERGED
    iterate = problem.pack(good.states, good.inputs)
    solver = FinishedSolver(iterate)
    sol = problem.run_solver(solver, x0)
    assert solver.calls == 1
    assert (sol.record.status, sol.record.raw_status) == (st.FAILED, "no_status")
    np.testing.assert_array_equal(sol.states, good.states)
    np.testing.assert_array_equal(sol.inputs, good.inputs)


def test_a_solver_that_throws_leaves_the_start() -> None:
    """A solver that raises instead of returning a status: 'failed', with its message in the
    raw status, and the start as the iterate; an interrupt inside the solver is re-raised
    as what it is."""
    sc = pn.load_scenario(small_dict(steps=2))
    problem = WindowProblem(sc, IPOPT, CoverageObjective(sc), 1)
    x0 = _coasting_start(problem, sc, sc.initial_states)
    sol = problem.run_solver(FinishedSolver(x0 + 1.0, RuntimeError("Error in Function")), x0)
    assert sol.record.status == st.FAILED
    assert sol.record.raw_status.startswith("exception: Error in Function")
    np.testing.assert_array_equal(problem.pack(sol.states, sol.inputs), x0)
    wrapped = RuntimeError("KeyboardInterruptException")
    wrapped.__context__ = KeyboardInterrupt()
    with pytest.raises(KeyboardInterrupt):
        problem.run_solver(FinishedSolver(x0, wrapped), x0)


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_a_buffered_solver_reports_each_calls_own_timers_and_counts(solver: str) -> None:
    """The buffer's statistics add up over its calls; ``stats()`` gives each call's share:
    the second of two identical solves reports the same function-call counts and
    iterations as the first (and as a fresh solver's one solve), every key of CasADi's
    statistics is there, and the status is that call's."""
    import casadi as ca

    from pursuit_nlp.buffered import BufferedSolver

    x = ca.MX.sym("x", 2)
    nlp = {"x": x, "f": (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2}
    opts = {"print_time": False}
    opts |= {"ipopt.print_level": 0, "ipopt.sb": "yes"} if solver == "ipopt" else {
        "print_header": False, "print_iteration": False, "print_status": False,
        "qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False},
    }  # fmt: skip

    def solve_twice(make: bool) -> list[dict]:
        buffered = BufferedSolver(ca.nlpsol("toy", solver, nlp, opts))
        out, views = [], []
        for _ in range(2 if make else 1):
            buffered.io["x0"][:] = [-1.2, 1.0]
            buffered.io["lbx"][:], buffered.io["ubx"][:] = -np.inf, np.inf  # (io starts at 0)
            buffered.evaluate()
            views.append(buffered.stats())
            out.append(dict(views[-1]))
        assert [dict(v) for v in views] == out  # a view kept over later calls stays its call's
        return out

    first, second = solve_twice(True)
    (fresh,) = solve_twice(False)
    calls = [k for k in first if k.startswith("n_call_")]
    assert calls and any(first[k] > 0 for k in calls)
    for k in calls:
        assert second[k] == first[k] == fresh[k]
    assert second["iter_count"] == first["iter_count"] > 0 and second["success"]
    assert set(second) == set(fresh)
    assert all(second[k] >= 0 for k in second if k.startswith("t_wall_"))

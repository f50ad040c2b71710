"""P1 and P2 on the paper's scenario and on small ones, checked independently."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from factories import small_dict

import pursuit_nlp as pn
from benchmarks.baseline import slsqp_step
from pursuit_nlp import status as st
from pursuit_nlp.constraints import TOL, trajectory_violations
from pursuit_nlp.objective import CoverageObjective

STRATEGIES = [("greedy", 1), ("receding", 5), ("full", None)]


@pytest.fixture(scope="module")
def fig4_runs(fig4: pn.Scenario) -> dict[tuple[str, str], pn.RunResult]:
    """Every strategy x solver on paper_fig4.yaml, solved once for the module."""
    runs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", pn.SolverWarning)
        for strategy, horizon in STRATEGIES:
            for solver in ("ipopt", "sqpmethod"):
                runs[strategy, solver] = pn.solve(fig4, strategy=strategy, horizon=horizon, solver=solver)
    return runs


def _assert_feasible(sc: pn.Scenario, res: pn.RunResult) -> None:
    """Dynamics, input bounds, region and collision distance, recomputed from scratch."""
    dyn = sc.dynamics
    S, U, P = res.states, res.plan_controls, res.positions
    np.testing.assert_allclose(S[0], sc.initial_states)
    np.testing.assert_allclose(S[1:], S[:-1] @ dyn.A.T + U @ dyn.B.T, atol=TOL)
    np.testing.assert_allclose(P, S @ dyn.C.T, atol=1e-12)
    assert np.all(U >= dyn.u_lower - TOL) and np.all(U <= dyn.u_upper + TOL)
    assert np.all(P >= sc.region.lower - TOL) and np.all(P <= sc.region.upper + TOL)
    n = sc.n_pursuers
    for i in range(n):
        for j in range(i + 1, n):
            assert np.all(np.linalg.norm(P[:, i] - P[:, j], axis=1) >= sc.collision_radius - TOL)
    # P2's controls reproduce the trajectory as well
    np.testing.assert_allclose(S[1:], S[:-1] @ dyn.A.T + res.controls @ dyn.B.T, atol=TOL)
    assert max(trajectory_violations(sc, S, res.controls).values()) <= TOL


def test_every_run_is_feasible_and_converged(fig4: pn.Scenario, fig4_runs: dict) -> None:
    for res in fig4_runs.values():
        _assert_feasible(fig4, res)
        assert res.success, (res.strategy, res.solver, res.solver_status)
        assert res.positions.shape == (31, 3, 2) and res.controls.shape == (30, 3, 2)
        assert res.objective.shape == (30,)


def test_greedy_ipopt_matches_scipy_slsqp_step_by_step(fig4: pn.Scenario, fig4_runs: dict) -> None:
    """At every step, from the same state, SLSQP with eq. 17's gradient finds no better
    one-step optimum than IPOPT (objective within 1e-6 relative, or ours is higher)."""
    res = fig4_runs["greedy", "ipopt"]
    obj = CoverageObjective(fig4)
    W = obj.weights()
    for t in range(1, fig4.steps + 1):
        _, ref, ok = slsqp_step(fig4, obj.nodes, W[t], res.states[t - 1])
        assert ok
        assert res.objective[t - 1] >= ref * (1 - 1e-6), t


def test_strategies_are_ordered_and_solvers_agree(fig4_runs: dict) -> None:
    for solver in ("ipopt", "sqpmethod"):
        g = fig4_runs["greedy", solver].objective_total
        r = fig4_runs["receding", solver].objective_total
        f = fig4_runs["full", solver].objective_total
        assert f >= r * (1 - 1e-6) and r >= g * (1 - 1e-6), (solver, g, r, f)
    for strategy, _ in STRATEGIES:
        a = fig4_runs[strategy, "ipopt"].objective_total
        b = fig4_runs[strategy, "sqpmethod"].objective_total
        assert b == pytest.approx(a, rel=1e-4), strategy


def test_objective_reported_is_eq13_on_the_grid(fig4: pn.Scenario, fig4_runs: dict) -> None:
    res = fig4_runs["greedy", "ipopt"]
    for t in (1, 17, 30):
        assert res.objective[t - 1] == pytest.approx(pn.expected_coverage(fig4, t, res.positions[t]), rel=1e-12)


def test_p2_agrees_with_the_planner_inputs(fig4_runs: dict) -> None:
    for res in fig4_runs.values():
        assert res.control_found
        assert res.control_residual < 1e-8
        np.testing.assert_allclose(res.controls, res.plan_controls, atol=1e-7)


def test_p2_pinned_inputs_equal_the_qp_solution(fig4: pn.Scenario, fig4_runs: dict) -> None:
    """B has full column rank (fig4; a double integrator too), so P2's constraints pin the
    inputs: taken directly they equal OSQP's solution of the QP to 1e-8, with a residual
    that OSQP's tolerances cannot reach."""
    from pursuit_nlp.control import synthesize_controls

    for sc, states in ((fig4, fig4_runs["greedy", "ipopt"].states),
                       (pn.load_scenario(_double_integrator()), None)):
        if states is None:
            states = pn.solve(sc).states
        pinned = synthesize_controls(sc, states)
        solved = synthesize_controls(sc, states, qp=True)
        assert pinned.osqp_status == "unique" and solved.osqp_status != "unique"
        assert pinned.found and solved.found
        np.testing.assert_allclose(pinned.controls, solved.controls, rtol=0, atol=1e-8)
        assert pinned.residual <= 1e-12


def test_p2_with_redundant_inputs_solves_the_qp_for_least_effort() -> None:
    """Three inputs acting on a 2-D position (B 2 x 3, rank 2): many inputs fly the plan,
    so OSQP's QP picks the least-effort one; it reproduces the plan and costs no more
    effort than the planner's own inputs, by a margin (the planner does not minimise it)."""
    d = small_dict(steps=6)
    d["pursuers"]["dynamics"] = {"A": [[1.0, 0.0], [0.0, 1.0]], "B": [[0.1, 0.0, 0.05], [0.0, 0.1, 0.05]],
                                 "u_lower": [-1.0, -1.0, -1.0], "u_upper": [1.0, 1.0, 1.0]}
    sc = pn.load_scenario(d)
    res = pn.solve(sc)
    assert res.success and res.control_found and res.control_residual < 1e-8
    plan_effort = np.linalg.norm(res.plan_controls.transpose(1, 0, 2).reshape(sc.n_pursuers, -1), axis=1)
    effort = np.linalg.norm(res.controls.transpose(1, 0, 2).reshape(sc.n_pursuers, -1), axis=1)
    assert np.all(effort <= plan_effort + 1e-9) and np.any(effort < plan_effort - 1e-3)


def _double_integrator(**planner: object) -> dict:
    dt = 0.2
    d = small_dict(steps=8)
    A = [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]]
    B = [[0.5 * dt**2, 0], [0, 0.5 * dt**2], [dt, 0], [0, dt]]
    d["pursuers"]["dynamics"] = {
        "A": A, "B": B, "u_lower": [-2.0, -2.0], "u_upper": [2.0, 2.0],
        "position": [[1, 0, 0, 0], [0, 1, 0, 0]],
    }
    d["pursuers"]["list"] = [{"s0": [0.0, 1.0, 0.0, 0.0]}, {"s0": [0.0, -1.0, 0.3, 0.0]}]
    if planner:
        d["planner"] = dict(planner)
    return d


@pytest.mark.parametrize("strategy", ["greedy", "receding"])
def test_double_integrator_plans_and_covers_more_than_standing_still(strategy: str) -> None:
    sc = pn.load_scenario(_double_integrator(strategy=strategy, horizon=3))
    res = pn.solve(sc)
    assert res.success
    assert res.states.shape == (9, 2, 4) and res.controls.shape == (8, 2, 2)
    _assert_feasible(sc, res)
    # velocity is part of the state: positions follow the double integrator
    v = res.states[:, :, 2:]
    np.testing.assert_allclose(res.positions[1:], res.positions[:-1] + 0.2 * v[:-1] + 0.02 * res.controls, atol=1e-9)
    still = sum(pn.expected_coverage(sc, t, sc.initial_positions) for t in range(1, sc.steps + 1))
    assert res.objective_total > still * 1.01


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_forced_failure_stays_feasible_and_says_where(solver: str) -> None:
    sc = pn.load_scenario(small_dict(planner={"solver": solver, "max_iter": 1}))
    with pytest.warns(pn.SolverWarning, match="did not converge"):
        res = pn.solve(sc)
    assert not res.success
    assert res.failed_steps and all(1 <= t <= sc.steps for t in res.failed_steps)
    assert all(s == st.MAX_ITER for s in (res.status[t - 1] for t in res.failed_steps))
    _assert_feasible(sc, res)


def test_full_window_that_ends_below_its_greedy_start_keeps_the_greedy_plan(fig4: pn.Scenario) -> None:
    """IPOPT stopped after one iteration of fig4's 30-step window ends below the greedy plan
    it started from (123.907 against 123.924): the run keeps that plan, which is feasible,
    says so in ``fallback``, and still reports the window as not converged."""
    from pursuit_nlp.planner import plan

    sc = fig4.with_planner(strategy="full", horizon=fig4.steps, solver="ipopt", max_iter=1)
    obj = CoverageObjective(sc)
    W = obj.weights()
    with warnings.catch_warnings():  # the start, with max_iter 1 too, has failed steps of its own
        warnings.simplefilter("ignore", pn.SolverWarning)
        start = plan(sc.with_planner(strategy="greedy", horizon=1, solver="sqpmethod", options={}), obj, W)
    with pytest.warns(pn.SolverWarning, match="did not converge"):
        res = pn.solve(sc)
    assert not res.success and set(res.status) == {st.MAX_ITER}
    assert res.fallback == ["warm_start"] * sc.steps
    np.testing.assert_array_equal(res.states, start.states)
    assert res.objective_total == pytest.approx(obj.values(W[1:], start.states[1:] @ sc.dynamics.C.T).sum(), rel=1e-12)
    _assert_feasible(sc, res)


def test_impossible_warm_start_is_recovered(small: pn.Scenario) -> None:
    """Pursuers that start exactly r_min apart, pressed together by the targets' pull:
    every step still ends feasible."""
    d = small_dict(planner={"max_iter": 3})
    d["pursuers"]["list"] = [{"s0": [0.0, 0.1]}, {"s0": [0.0, -0.1]}]
    sc = pn.load_scenario(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    _assert_feasible(sc, res)


def test_result_round_trips_through_npz_and_json(tmp_path, small: pn.Scenario) -> None:
    res = pn.solve(small)
    res.to_npz(tmp_path / "r.npz")
    res.to_json(tmp_path / "r.json")
    for back in (pn.RunResult.from_npz(tmp_path / "r.npz"), pn.RunResult.from_json(tmp_path / "r.json")):
        np.testing.assert_array_equal(back.positions, res.positions)
        np.testing.assert_array_equal(back.controls, res.controls)
        np.testing.assert_array_equal(back.objective, res.objective)
        assert back.solver_status == res.solver_status and back.success == res.success
    assert not list(tmp_path.glob("*.part"))


def test_lambda_sweep_spreads_pursuers_more_for_small_lambda(fig4: pn.Scenario) -> None:
    """Paper Figs. 7-8: the same scenario with lambda = 0.25, 1, 2."""
    spread = {}
    for lam in (0.25, 1.0, 2.0):
        pursuers = tuple(pn.scenario.Pursuer(p.s0, pn.scenario.Sensing(lam, 1.0)) for p in fig4.pursuers)
        res = pn.solve(fig4.with_pursuers(pursuers))
        assert res.success
        P = res.positions[-1]
        spread[lam] = np.mean([np.linalg.norm(P[i] - P[j]) for i in range(3) for j in range(i + 1, 3)])
    assert spread[0.25] > spread[2.0]


def test_window_problems_are_reused_only_for_the_same_shape(small: pn.Scenario) -> None:
    """A second run of the same problem shape reuses the built NLP, and gets the same answer
    as a freshly built one; anything the NLP depends on gives a new one."""
    from pursuit_nlp.planner import WindowProblem, window_problem

    obj = CoverageObjective(small)
    first = window_problem(small, obj, 1)
    assert window_problem(small, CoverageObjective(small), 1) is first
    assert window_problem(small, obj, 2) is not first
    changed = [small.with_planner(solver="sqpmethod"), small.with_planner(options={"ipopt.tol": 1e-7}),
               small.with_planner(max_iter=50)]
    for sc in changed:
        assert window_problem(sc, CoverageObjective(sc), 1) is not first
    wider = dataclasses.replace(small, collision_radius=0.3)
    assert window_problem(wider, CoverageObjective(wider), 1) is not first
    W = obj.weights()
    x0 = first.pack(*pn.planner._coast(small, small.initial_states, 1))
    fresh = WindowProblem(small, obj, 1).solve(small.initial_states, W[1:2], 1, x0)
    for _ in range(2):  # reused twice: no state carried over from one solve to the next
        again = window_problem(small, obj, 1).solve(small.initial_states, W[1:2], 1, x0)
        np.testing.assert_array_equal(again.inputs, fresh.inputs)


def test_ipopt_warm_start_from_multipliers_saves_iterations(fig4: pn.Scenario, fig4_runs: dict) -> None:
    """Each greedy step solved cold and warm (from the previous step's multipliers): the same
    coverage (the optimum can be flat: inputs may differ by ~1e-5 at equal value), and fewer
    IPOPT iterations in total warm."""
    from pursuit_nlp.planner import WindowProblem, _coast

    obj = CoverageObjective(fig4)
    W = obj.weights()
    problem = WindowProblem(fig4, obj, 1)
    states = fig4_runs["greedy", "ipopt"].states
    cold_its = warm_its = 0
    problem.solve(states[0], W[1:2], 1, problem.pack(*_coast(fig4, states[0], 1)))
    for t in range(1, fig4.steps):
        lam = problem.multipliers()
        x0 = problem.pack(*_coast(fig4, states[t], 1))
        warm = problem.solve(states[t], W[t + 1 : t + 2], 1, x0, warm=lam)
        cold = problem.solve(states[t], W[t + 1 : t + 2], 1, x0)
        assert warm.record.status in st.CONVERGED and cold.record.status in st.CONVERGED
        assert obj.value(W[t + 1], warm.states[0]) == pytest.approx(obj.value(W[t + 1], cold.states[0]), rel=1e-9)
        cold_its += cold.record.iterations
        warm_its += warm.record.iterations
    assert warm_its < 0.9 * cold_its


def test_sqpmethod_answer_does_not_depend_on_the_units_of_the_weights(fig4: pn.Scenario) -> None:
    """sqpmethod's tolerances are absolute, so its windows are solved on weights scaled down
    to one expected target per step (fig4 expects 2.8 to 5.2): weights 1000 times larger (as from 1000 times as many
    identical targets) give the same iterates, step for step; with the scaling switched
    off they would take other iterations."""
    from pursuit_nlp.planner import WindowProblem, _coast

    sc = fig4.with_planner(solver="sqpmethod")
    obj = CoverageObjective(sc)
    W = obj.weights()
    problem = WindowProblem(sc, obj, 1)
    states = sc.initial_states
    its: dict[bool, list[tuple[int, int]]] = {True: [], False: []}
    for normalise in (True, False):
        problem.normalise = normalise
        for t in range(0, sc.steps, 6):
            x0 = problem.pack(*_coast(sc, states, 1))
            one = problem.solve(states, W[t + 1 : t + 2], 1, x0)
            many = problem.solve(states, 1000.0 * W[t + 1 : t + 2], 1, x0)
            assert one.record.status in st.CONVERGED and many.record.status in st.CONVERGED
            if normalise:
                np.testing.assert_allclose(many.inputs, one.inputs, rtol=0, atol=1e-9)
            its[normalise].append((one.record.iterations, many.record.iterations))
    assert all(a == b for a, b in its[True])
    assert any(a != b for a, b in its[False])


def test_long_receding_windows_start_from_the_greedy_plan(fig4: pn.Scenario, fig4_runs: dict) -> None:
    """sqpmethod's first receding window of 20 steps starts, like ``full``'s, from the
    greedy plan over its steps: it converges to full's optimum (from coasting it stopped
    at 124.007, below the 10-step windows' 124.2456)."""
    res = pn.solve(fig4, strategy="receding", horizon=20, solver="sqpmethod")
    assert res.success
    assert res.objective_total == pytest.approx(fig4_runs["full", "sqpmethod"].objective_total, rel=1e-7)

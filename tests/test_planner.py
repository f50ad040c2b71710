"""P1 over a run (planner.py): every strategy and solver on the paper's scenario and on
awkward but valid small ones, each result re-checked independently (``verify`` and the
constraints recomputed), failures reported and never infeasible, runs that repeat exactly.

The small scenarios have few steps and coarse grids, so that the module stays quick.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from factories import (
    box_region,
    double_integrator,
    hard,
    line_region,
    one_target,
    small_dict,
    write_text,
)
from references import (
    EVERY_PLANNER,
    SOLVERS,
    assert_feasible,
    assert_sound,
    solve_strict,
    standing_still,
)
from scipy.optimize import minimize

import pursuit_nlp as pn
from benchmarks.baseline import slsqp_step
from pursuit_nlp import status as st
from pursuit_nlp.loading import with_planner, with_pursuers
from pursuit_nlp.nlp import WindowProblem
from pursuit_nlp.objective import CoverageObjective
from pursuit_nlp.planner import greedy_guess, plan, window_problem
from pursuit_nlp.scenario import Planner, Pursuer, Sensing
from pursuit_nlp.stepping import coast
from pursuit_nlp.weights import coverage_weights

# ---------------------------------------------------------------------------
# The paper's scenario (fig4_runs: every strategy x solver, solved once per session)


def test_every_run_is_feasible_and_converged(fig4: pn.Scenario, fig4_runs: dict) -> None:
    for res in fig4_runs.values():
        assert_feasible(fig4, res)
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
    for strategy in ("greedy", "receding", "full"):
        a = fig4_runs[strategy, "ipopt"].objective_total
        b = fig4_runs[strategy, "sqpmethod"].objective_total
        assert b == pytest.approx(a, rel=1e-4), strategy


def _whole_run_slsqp(sc: pn.Scenario, W: np.ndarray, nodes: np.ndarray, start: np.ndarray):
    """P1 over every step at once with scipy's SLSQP, written out here: positions ``(T, n, m)``
    of single integrators (each step within ``B [u_lower, u_upper]`` of the one before, from
    the start), inside Q and ``collision_radius`` apart, maximising eq. 13's sum of
    ``W_t . (1 - prod_j (1 - f0 exp(-lambda |q - p_t^j|^2)))``; returns (positions, value)."""
    T, (n, m) = sc.steps, sc.initial_positions.shape
    p0 = sc.initial_positions
    lam, f0 = sc.lambdas[None, None, :], sc.f0s[None, None, :]
    lo, hi = sc.dynamics.B @ sc.dynamics.u_lower, sc.dynamics.B @ sc.dynamics.u_upper

    def value(x: np.ndarray) -> float:
        P = x.reshape(T, n, m)
        d2 = np.sum((nodes[None, :, None, :] - P[:, None, :, :]) ** 2, axis=-1)  # (T, K, n)
        miss = np.prod(1.0 - f0 * np.exp(-lam * d2), axis=-1)
        return float(np.sum(W[1:] * (1.0 - miss)))

    def moves(x: np.ndarray) -> np.ndarray:
        P = np.concatenate([p0[None], x.reshape(T, n, m)])
        step = np.diff(P, axis=0)
        return np.concatenate([(step - lo).ravel(), (hi - step).ravel()])

    def apart(x: np.ndarray) -> np.ndarray:
        P = x.reshape(T, n, m)
        i, j = np.triu_indices(n, 1)
        return (np.sum((P[:, i] - P[:, j]) ** 2, axis=-1) - sc.collision_radius**2).ravel()

    bounds = [(a, b) for _ in range(T * n) for a, b in zip(sc.region.lower, sc.region.upper)]
    found = minimize(
        lambda x: -value(x),
        start.ravel(),
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "ineq", "fun": moves}, {"type": "ineq", "fun": apart}],
        options={"ftol": 1e-12, "maxiter": 500},
    )
    assert min(moves(found.x).min(), apart(found.x).min()) >= -1e-9, found.message
    return found.x.reshape(T, n, m), value(found.x)


@pytest.mark.parametrize("solver", SOLVERS)
def test_full_is_a_whole_run_optimum_scipy_cannot_improve(solver: str) -> None:
    """``full`` on a small run is checked against P1 written out with scipy (not the
    package's NLP): from full's own plan SLSQP gains nothing (a window whose steps were
    paired with the wrong weights, or whose constraints were off by a step, would not be
    an optimum of this problem), and from coasting and from a random feasible start it
    finds nothing better than full.  Sharp sensors (lambda 2) over six steps: a run where
    planning the steps together beats greedy (by 1.5e-5 of the total)."""
    d = small_dict(steps=6, grid={"cells": [10, 10]})
    d["pursuers"]["sensing"]["lambda"] = 2.0
    sc = pn.load_scenario(d)
    obj = CoverageObjective(sc)
    W, nodes = obj.weights(), obj.nodes
    res = solve_strict(sc, "full", None, solver)
    greedy = solve_strict(sc, "greedy", None, solver)
    assert res.objective_total > greedy.objective_total * (1 + 1e-6)
    mine = res.positions[1:]
    _, again = _whole_run_slsqp(sc, W, nodes, mine)
    assert again <= res.objective_total * (1 + 1e-7), (again, res.objective_total)
    rng = np.random.default_rng(3)
    walk = sc.initial_positions + np.cumsum(rng.uniform(-0.1, 0.1, (sc.steps, 2, 2)), axis=0)
    coasting = np.broadcast_to(sc.initial_positions, mine.shape)
    for start in (coasting, walk):
        _, best = _whole_run_slsqp(sc, W, nodes, start)
        assert res.objective_total >= best * (1 - 1e-6), (res.objective_total, best)


def test_objective_reported_is_eq13_on_the_grid(fig4: pn.Scenario, fig4_runs: dict) -> None:
    res = fig4_runs["greedy", "ipopt"]
    for t in (1, 17, 30):
        assert res.objective[t - 1] == pytest.approx(
            pn.expected_coverage(fig4, t, res.positions[t]), rel=1e-12
        )


def test_full_window_that_ends_below_its_greedy_start_keeps_the_greedy_plan(
    fig4: pn.Scenario,
) -> None:
    """IPOPT stopped after one iteration of fig4's 30-step window ends below the greedy plan
    it started from (123.907 against 123.924): the run keeps that plan, which is feasible,
    says so in ``fallback``, and still reports the window as not converged."""
    sc = with_planner(fig4, strategy="full", solver="ipopt", max_iter=1)
    obj = CoverageObjective(sc)
    W = obj.weights()
    # the start: the greedy plan over the window, with max_iter 1 too
    start = greedy_guess(sc, obj, sc.initial_states, W, sc.steps, 1)
    assert start.failed_steps  # (its own trouble is not reported)
    with pytest.warns(pn.SolverWarning, match="did not converge"):
        res = pn.solve(sc)
    assert not res.success and set(res.status) == {st.MAX_ITER}
    assert res.fallback == ["warm_start"] * sc.steps
    np.testing.assert_array_equal(res.states, start.states)
    total = obj.values(W[1:], start.states[1:] @ sc.dynamics.C.T).sum()
    assert res.objective_total == pytest.approx(total, rel=1e-12)
    assert_feasible(sc, res)


def test_lambda_sweep_spreads_pursuers_more_for_small_lambda(fig4: pn.Scenario) -> None:
    """Paper Figs. 7-8: the same scenario with lambda = 0.25, 1, 2."""
    spread = {}
    for lam in (0.25, 1.0, 2.0):
        pursuers = tuple(Pursuer(p.s0, Sensing(lam, 1.0)) for p in fig4.pursuers)
        res = pn.solve(with_pursuers(fig4, pursuers))
        assert res.success
        P = res.positions[-1]
        spread[lam] = np.mean(
            [np.linalg.norm(P[i] - P[j]) for i in range(3) for j in range(i + 1, 3)]
        )
    assert spread[0.25] > spread[2.0]


def test_long_receding_windows_start_from_the_greedy_plan(
    fig4: pn.Scenario, fig4_runs: dict
) -> None:
    """sqpmethod's first receding window of 20 steps starts, like ``full``'s, from the
    greedy plan over its steps: it converges to full's optimum (from coasting it stopped
    at 124.007, below the 10-step windows' 124.2456)."""
    res = pn.solve(fig4, strategy="receding", horizon=20, solver="sqpmethod")
    assert res.success
    assert res.objective_total == pytest.approx(
        fig4_runs["full", "sqpmethod"].objective_total, rel=1e-7
    )


def test_plan_takes_its_planner_and_its_steps(small: pn.Scenario) -> None:
    """``plan`` plans the scenario's run by default; ``steps`` cuts it short (greedy moves
    step by step: the same first steps), ``planner`` replaces the scenario's."""
    obj = CoverageObjective(small)
    W = obj.weights()
    whole = plan(small, obj, W)
    assert whole.states.shape == (small.steps + 1, 2, 2) and len(whole.records) == small.steps
    part = plan(small, obj, W, steps=3)
    assert part.states.shape == (4, 2, 2) and part.inputs.shape == (3, 2, 2)
    np.testing.assert_allclose(part.states, whole.states[:4], rtol=0, atol=1e-12)
    receding = plan(small, obj, W, planner=Planner("receding", 3, "sqpmethod"))
    assert receding.failed_steps == [] and len(receding.records) == small.steps
    with pytest.warns(pn.SolverWarning, match="did not converge"):
        limited = plan(small, obj, W, planner=Planner(max_iter=1))
    assert limited.failed_steps and whole.failed_steps == []
    assert small.planner == Planner()  # the scenario is not changed


# ---------------------------------------------------------------------------
# Window problems are built once per shape


def test_window_problems_are_reused_only_for_the_same_shape(small: pn.Scenario) -> None:
    """A second run of the same problem shape reuses the built NLP, and gets the same answer
    as a freshly built one; anything the NLP depends on gives a new one.  The targets and
    the sensors are parameters of each solve: other ones reuse the NLP."""
    obj = CoverageObjective(small)
    first = window_problem(small, small.planner, obj, 1)
    assert window_problem(small, small.planner, CoverageObjective(small), 1) is first
    assert window_problem(small, small.planner, obj, 2) is not first
    # auto's first solver is sqpmethod: the same NLP, which IPOPT's options do not change
    for changes in ({"solver": "sqpmethod"}, {"options": {"ipopt.tol": 1e-7}}):
        sc = with_planner(small, **changes)
        assert window_problem(sc, sc.planner, CoverageObjective(sc), 1) is first
    for changes in ({"solver": "ipopt"}, {"options": {"tol_pr": 1e-7}}, {"max_iter": 50}):
        sc = with_planner(small, **changes)
        assert window_problem(sc, sc.planner, CoverageObjective(sc), 1) is not first
    wider = dataclasses.replace(small, collision_radius=0.3)
    assert window_problem(wider, wider.planner, CoverageObjective(wider), 1) is not first
    sharp = dataclasses.replace(
        small,
        pursuers=tuple(Pursuer(p.s0, Sensing(2.0, 0.8)) for p in small.pursuers),
        targets=small.targets[:1],
    )
    assert window_problem(sharp, sharp.planner, CoverageObjective(sharp), 1) is first
    W = obj.weights()
    sensing = (small.lambdas, small.f0s)
    x0 = first.pack(*coast(small.dynamics, small.initial_states, 1))
    fresh = WindowProblem(small, with_planner(small, solver="sqpmethod").planner, obj, 1).solve(
        small.initial_states, W[1:2], 1, x0, sensing
    )
    for _ in range(2):  # reused twice: no state carried over from one solve to the next
        again = window_problem(small, small.planner, obj, 1).solve(
            small.initial_states, W[1:2], 1, x0, sensing
        )
        np.testing.assert_array_equal(again.inputs, fresh.inputs)


# ---------------------------------------------------------------------------
# Singular, degenerate and departing targets


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_targets_far_outside_the_region_give_zero_objective(
    strategy: str, horizon: int | None, solver: str
) -> None:
    """Every target far outside Q (a Gaussian, a point, a line): all weights vanish, the
    objective is zero and the pursuers, with nothing to gain, barely move."""
    d = small_dict(steps=3)
    d["targets"]["list"] = [
        {"x0": [50.0, 50.0], "w_mean": [0.0, 0.0], "w_cov": [[1.0, 0.0], [0.0, 1.0]]},
        {"x0": [-40.0, 10.0], "w_mean": [1.0, 0.0], "w_cov": [[0.0, 0.0], [0.0, 0.0]]},
        {"x0": [0.0, -30.0], "w_mean": [0.0, 0.0], "w_cov": [[1.0, 1.0], [1.0, 1.0]]},
    ]
    sc = pn.load_scenario(d)
    assert np.all(coverage_weights(sc) == 0.0)
    res = solve_strict(sc, strategy, horizon, solver)
    assert_sound(sc, res)
    assert np.all(res.objective == 0.0)
    # no gradient anywhere: they stay put (IPOPT's barrier nudges them apart, ~4e-3 a step)
    assert np.max(np.abs(res.positions - sc.initial_positions)) < 0.02
    ev = pn.evaluate(res, sc, runs=10)
    assert np.all(ev.expected_detected_in_region == 0.0)


def test_a_point_target_is_covered_until_it_leaves_the_region() -> None:
    """A deterministic target crossing the face x = 2 between steps 2 and 3: nothing is
    covered once it has left."""
    sc = pn.load_scenario(
        one_target(x0=[1.75, 0.0], w_mean=[1.0, 0.0], w_cov=[[0.0, 0.0], [0.0, 0.0]])
    )
    res = solve_strict(sc)
    assert_sound(sc, res)
    assert np.all(res.objective[2:] == 0.0) and np.all(res.objective[:2] > 0)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize(
    "target",
    [
        pytest.param(
            {"x0": [-1.0, -1.0], "w_mean": [3.0], "w_cov": [[2.0]], "B": [[0.1], [0.05]]},
            id="one-column-B",
        ),
        pytest.param(
            {"x0": [-1.0, 0.5], "w_mean": [1.0, -1.0], "w_cov": [[4.0, 4.0], [4.0, 4.0]]},
            id="rank-1-w_cov",
        ),
    ],
)
def test_targets_of_rank_deficient_noise_are_planned_soundly(
    target: dict[str, Any], solver: str
) -> None:
    sc = pn.load_scenario(one_target(**target))
    assert_sound(sc, solve_strict(sc, solver=solver))


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_line_target_leaving_the_region_is_planned_soundly(solver: str) -> None:
    """One-column B, the target runs out through the corner during the run."""
    sc = pn.load_scenario(one_target(x0=[1.0, 1.2], w_mean=[3.0], w_cov=[[4.0]], B=[[0.1], [0.1]]))
    assert_sound(sc, solve_strict(sc, "receding", 3, solver))


# ---------------------------------------------------------------------------
# Awkward fleets, sensors and regions


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_sharp_sensors_on_a_coarse_grid(strategy: str, horizon: int | None, solver: str) -> None:
    """lambda = 400 (a footprint of 0.035) on 8 x 8 cells of 0.5: finite and feasible.
    One pursuer starts on a node beside a target, so the objective is not flat everywhere."""
    d = small_dict(steps=4, grid={"cells": [8, 8]})
    d["pursuers"]["sensing"] = {"lambda": 400.0, "f0": 1.0}
    d["pursuers"]["list"] = [{"s0": [-0.75, -0.75]}, {"s0": [0.0, 1.0]}]
    sc = pn.load_scenario(d)
    res = solve_strict(sc, strategy, horizon, solver)
    assert_sound(sc, res)
    assert np.all(res.objective >= 0.0) and res.objective[0] > 0.0


@pytest.mark.parametrize("solver", SOLVERS)
def test_sharp_sensors_between_the_nodes_see_nothing_and_stay(solver: str) -> None:
    """A limitation, pinned: sensors far narrower than a cell, started between nodes, see
    no weight at all (exp(-400 * 0.125) ~ 2e-22), so the objective is flat and the
    pursuers stay where they are.  Nothing breaks."""
    d = small_dict(steps=4, grid={"cells": [8, 8]})
    d["pursuers"]["sensing"] = {"lambda": 400.0, "f0": 1.0}
    sc = pn.load_scenario(d)
    res = solve_strict(sc, solver=solver)
    assert_sound(sc, res)
    assert np.all(np.abs(res.objective) < 1e-12)
    assert np.max(np.abs(res.positions - sc.initial_positions)) < 0.02


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_single_pursuer(strategy: str, horizon: int | None, solver: str) -> None:
    d = small_dict(steps=4)
    d["pursuers"]["list"] = [{"s0": [0.0, 0.0]}]
    sc = pn.load_scenario(d)
    res = solve_strict(sc, strategy, horizon, solver)
    violations = assert_sound(sc, res)
    assert violations["collision"] == 0.0
    # nothing else to share the sensing with: it heads for the aggregate's mass
    assert res.objective_total > standing_still(sc)


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_zero_collision_radius_lets_pursuers_share_a_point(
    strategy: str, horizon: int | None, solver: str
) -> None:
    d = small_dict(steps=4)
    d["pursuers"]["collision_radius"] = 0.0
    d["pursuers"]["list"] = [{"s0": [0.0, 0.0]}, {"s0": [0.0, 0.0]}, {"s0": [0.5, 0.0]}]
    sc = pn.load_scenario(d)
    assert_sound(sc, solve_strict(sc, strategy, horizon, solver))


@pytest.mark.parametrize("make", [line_region, box_region], ids=["1-D", "3-D"])
@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_one_and_three_dimensional_regions_are_planned(
    make: Any, strategy: str, horizon: int | None, solver: str
) -> None:
    sc = pn.load_scenario(make())
    res = solve_strict(sc, strategy, horizon, solver)
    assert_sound(sc, res)
    assert res.positions.shape[-1] == sc.dim and res.objective_total > 0


@pytest.mark.parametrize(
    "strategy, horizon, solver",
    [
        pytest.param("greedy", None, "ipopt", id="greedy-ipopt"),
        pytest.param("receding", 3, "ipopt", id="receding-ipopt"),
        pytest.param("full", None, "ipopt", id="full-ipopt"),
    ],
)
def test_double_integrator_fleet_of_three(strategy: str, horizon: int | None, solver: str) -> None:
    """State [x, y, vx, vy], acceleration input, position = C s.  sqpmethod stalls (qrqp's
    inaccurate multipliers leave the dual infeasibility at ~2e-3 on multi-step windows, and
    where a pursuer brakes as hard as it can along the edge of its safe set the one-step QP
    is degenerate) or converges: what must hold either way is the next test."""
    sc = pn.load_scenario(double_integrator(n=3, steps=5))
    res = solve_strict(sc, strategy, horizon, solver)
    assert_sound(sc, res)
    v = res.states[:, :, 2:]
    np.testing.assert_allclose(
        res.positions[1:], res.positions[:-1] + 0.2 * v[:-1] + 0.02 * res.plan_controls, atol=1e-9
    )


@pytest.mark.parametrize("strategy, horizon", [("greedy", None), ("receding", 3), ("full", None)])
def test_double_integrator_sqpmethod_is_feasible_and_reports_its_stalls(
    strategy: str, horizon: int | None
) -> None:
    """Whether sqpmethod stalls on the double integrator or not, the result is feasible and
    finite, and says exactly which steps did not converge: in its statuses, in ``success``
    and in the one warning."""
    sc = pn.load_scenario(double_integrator(n=3, steps=5, solver="sqpmethod"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", pn.SolverWarning)
        res = pn.solve(sc, strategy=strategy, horizon=horizon)
    assert_sound(sc, res, converged=False)
    failed = [t for t, s in enumerate(res.status, 1) if s not in st.CONVERGED]
    assert res.failed_steps == failed and res.success == (not failed)
    messages = [str(w.message) for w in caught if issubclass(w.category, pn.SolverWarning)]
    if failed:
        assert len(messages) == 1 and f"{len(failed)} of {sc.steps} steps" in messages[0]
        assert all(res.fallback[t - 1] for t in failed)
    else:
        assert messages == []


@pytest.mark.parametrize(("strategy", "horizon"), [("greedy", None), ("receding", 3)])
def test_double_integrator_plans_and_covers_more_than_standing_still(
    strategy: str, horizon: int | None
) -> None:
    sc = pn.load_scenario(double_integrator(steps=8, strategy=strategy, horizon=horizon))
    res = pn.solve(sc)
    assert res.success
    assert res.states.shape == (9, 2, 4) and res.controls.shape == (8, 2, 2)
    assert_feasible(sc, res)
    # velocity is part of the state: positions follow the double integrator
    v = res.states[:, :, 2:]
    np.testing.assert_allclose(
        res.positions[1:], res.positions[:-1] + 0.2 * v[:-1] + 0.02 * res.controls, atol=1e-9
    )
    assert res.objective_total > standing_still(sc) * 1.01


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_pursuers_starting_in_the_corners(strategy: str, horizon: int | None, solver: str) -> None:
    """Pursuers in opposite corners of Q.  (full + sqpmethod used to stop after one ~1e-16
    step from its already optimal greedy warm start: it needs ``min_iter`` 2.)"""
    d = small_dict(steps=3)
    d["pursuers"]["list"] = [{"s0": [2.0, 2.0]}, {"s0": [-2.0, -2.0]}]
    sc = pn.load_scenario(d)
    assert_sound(sc, solve_strict(sc, strategy, horizon, solver))


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_a_single_step(strategy: str, horizon: int | None, solver: str) -> None:
    sc = pn.load_scenario(small_dict(steps=1))
    assert_sound(sc, solve_strict(sc, strategy, horizon, solver))


@pytest.mark.parametrize(
    "starts",
    [
        pytest.param([[0.0, 0.1], [0.0, -0.1]], id="vertical"),
        pytest.param(
            [[0.3, 0.1], [0.3 + 0.2 / math.sqrt(2), 0.1 + 0.2 / math.sqrt(2)]], id="diagonal"
        ),
    ],
)
@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_starts_exactly_the_collision_radius_apart(
    starts: list[list[float]], strategy: str, horizon: int | None, solver: str
) -> None:
    d = small_dict(steps=4)
    d["pursuers"]["list"] = [{"s0": s} for s in starts]
    sc = pn.load_scenario(d)
    assert np.linalg.norm(sc.initial_positions[0] - sc.initial_positions[1]) == pytest.approx(
        0.2, abs=1e-15
    )
    assert_sound(sc, solve_strict(sc, strategy, horizon, solver))


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
@pytest.mark.parametrize("aggregate", ["sum", "union"])
@pytest.mark.parametrize(
    "strategy, horizon, solver",
    [("greedy", None, "ipopt"), ("receding", 3, "sqpmethod"), ("full", None, "ipopt")],
)
def test_union_aggregate_and_gauss_legendre_rule_end_to_end(
    rule: str, aggregate: str, strategy: str, horizon: int | None, solver: str
) -> None:
    sc = pn.load_scenario(
        small_dict(steps=4, grid={"cells": [8, 8], "rule": rule}, aggregate=aggregate)
    )
    res = solve_strict(sc, strategy, horizon, solver)
    assert_sound(sc, res)
    assert sc.aggregate == aggregate and sc.grid.rule == rule
    for t in (1, sc.steps):
        assert res.objective[t - 1] == pytest.approx(
            pn.expected_coverage(sc, t, res.positions[t]), rel=1e-12
        )


def test_impossible_warm_start_is_recovered(small: pn.Scenario) -> None:
    """Pursuers that start exactly r_min apart, pressed together by the targets' pull:
    every step still ends feasible."""
    d = small_dict(planner={"max_iter": 3})
    d["pursuers"]["list"] = [{"s0": [0.0, 0.1]}, {"s0": [0.0, -0.1]}]
    sc = pn.load_scenario(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert_feasible(sc, res)


# ---------------------------------------------------------------------------
# Forced non-convergence: reported, and the result stays feasible


@pytest.mark.parametrize("max_iter", [1, 2])
@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_non_convergence_is_reported_and_the_result_stays_feasible(
    max_iter: int, strategy: str, horizon: int | None, solver: str
) -> None:
    sc = pn.load_scenario(hard(max_iter=max_iter))
    with pytest.warns(pn.SolverWarning, match="did not converge") as record:
        res = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    assert_sound(sc, res, converged=False)
    assert not res.success and res.failed_steps
    assert all(1 <= t <= sc.steps for t in res.failed_steps)
    for t in range(1, sc.steps + 1):
        failed = t in res.failed_steps
        assert (res.status[t - 1] not in st.CONVERGED) == failed
        if failed:
            # a status of the vocabulary, the solver's own code, and the fallback applied
            assert res.status[t - 1] in {st.MAX_ITER, st.INFEASIBLE, st.FAILED}
            assert res.solver_status[t - 1]
            assert res.fallback[t - 1] in {
                "iterate_feasible",
                "previous_plan",
                "hold",
                "repair",
                "warm_start",
            }
    # the warning names the failed steps
    messages = [str(w.message) for w in record if issubclass(w.category, pn.SolverWarning)]
    named = re.search(r"(\d+) of (\d+) steps did not converge \(steps ([\d, ]+)\)", messages[-1])
    assert named is not None, messages
    assert int(named.group(1)) == len(res.failed_steps) and int(named.group(2)) == sc.steps
    assert [int(s) for s in named.group(3).split(", ")] == res.failed_steps
    # and the result says the same once written
    back = json.loads(json.dumps(res.to_dict()))
    assert back["success"] is False and back["failed_steps"] == res.failed_steps


@pytest.mark.parametrize(
    "solver, options, status, raw",
    [
        ("ipopt", {"ipopt.max_wall_time": 1e-9}, st.MAX_ITER, "Maximum_WallTime_Exceeded"),
        ("sqpmethod", {"max_iter_eig": 1}, st.FAILED, "no_status"),
    ],
)
@pytest.mark.parametrize("strategy, horizon", [("greedy", None), ("full", None)])
def test_solves_stopped_before_their_first_iteration_stay_feasible(
    solver: str,
    options: dict[str, Any],
    status: str,
    raw: str,
    strategy: str,
    horizon: int | None,
) -> None:
    """planner.options reach CasADi as they are: a time limit hit at once (or a Hessian
    that cannot be convexified in one try) stops every solve before it moves, and what is
    applied is feasible."""
    sc = pn.load_scenario(small_dict(steps=3, planner={"solver": solver, "options": options}))
    with pytest.warns(pn.SolverWarning, match="3 of 3 steps did not converge"):
        res = pn.solve(sc, strategy=strategy, horizon=horizon)
    assert_sound(sc, res, converged=False)
    assert res.status == [status] * 3 and res.solver_status == [raw] * 3


def test_a_solve_without_a_status_is_failed_and_stays_sound() -> None:
    """A max_iter_eig of 1 makes sqpmethod stop on the coverage's Hessian with no status:
    every such step is 'failed', and the trajectory stays feasible.  (A fleet with inertia
    solves such a step again with a regularised Hessian: test_safety_guard.py.)"""
    sc = pn.load_scenario(
        small_dict(planner={"solver": "sqpmethod", "options": {"max_iter_eig": 1}})
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert_sound(sc, res, converged=False)
    assert set(res.solver_status) == {"no_status"} and set(res.status) == {st.FAILED}


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_forced_failure_stays_feasible_and_says_where(solver: str) -> None:
    sc = pn.load_scenario(small_dict(planner={"solver": solver, "max_iter": 1}))
    with pytest.warns(pn.SolverWarning, match="did not converge"):
        res = pn.solve(sc)
    assert not res.success
    assert res.failed_steps and all(1 <= t <= sc.steps for t in res.failed_steps)
    assert all(s == st.MAX_ITER for s in (res.status[t - 1] for t in res.failed_steps))
    assert_feasible(sc, res)


# ---------------------------------------------------------------------------
# Determinism


def _json_lists(res: pn.RunResult, path: Path) -> dict[str, Any]:
    res.to_json(path)
    data = json.loads(path.read_text())
    data.pop("timings")
    return data


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_same_scenario_solved_twice_gives_identical_results(
    tmp_path: Path, solver: str
) -> None:
    sc = pn.load_scenario(small_dict(planner={"solver": solver}))
    a = _json_lists(solve_strict(sc), tmp_path / "a.json")
    b = _json_lists(solve_strict(sc), tmp_path / "b.json")
    for key in ("positions", "controls", "objective"):
        assert json.dumps(a[key]) == json.dumps(b[key]), key
    assert a == b


_CHILD = """
import json, sys
import pursuit_nlp as pn
res = pn.solve(pn.load_scenario(sys.argv[1]))
print(json.dumps({k: res.to_dict()[k] for k in ("positions", "controls", "objective")}))
"""


def test_a_run_in_another_process_gives_identical_results(tmp_path: Path) -> None:
    """Another interpreter with another hash seed: the same bytes."""
    here = solve_strict(pn.load_scenario(small_dict())).to_dict()
    path = write_text(tmp_path, yaml.safe_dump(small_dict()))
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    there = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("positions", "controls", "objective"):
        assert json.dumps(there[key]) == json.dumps(here[key]), key

"""How each step of a fleet with inertia is chosen (plans.py, certificates.py,
safe_window.py, guard.py): plans checked by re-simulation, the braking tail's NLP, and a
step-advance that stays safe whatever the solver does."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
from factories import inertial
from references import assert_every_state_can_stop, assert_safe, resimulated

import pursuit_nlp as pn
from pursuit_nlp.certificates import Certifier
from pursuit_nlp.linear_models import LinearModel
from pursuit_nlp.objective import CoverageObjective
from pursuit_nlp.planner import window_problem
from pursuit_nlp.plans import Plan, braking_plan, plan_violation, settled, simulate
from pursuit_nlp.safe_window import MARGIN, SafeWindowProblem
from pursuit_nlp.scenario import Planner
from pursuit_nlp.starts import initial_plan
from pursuit_nlp.stepping import Stepper

#: Two pursuers heading for the right wall of [-2, 2]^2 with targets pulling them out.
AT_SPEED = ([-2.0, -2.0], [2.0, 2.0], [[1.0, -1.0, 1.5, 0.0], [1.0, 1.0, 1.5, 0.3]])


def _brute_violation(sc: pn.Scenario, s: np.ndarray, plan: Plan, hold: int) -> float:
    """``plan_violation`` step by step, every held step too, every pair by a loop."""
    inputs = plan.padded(len(plan.inputs) + hold)
    P = resimulated_from(sc, s, inputs) @ sc.dynamics.C.T
    worst = float(np.max(np.maximum(sc.region.lower - P, P - sc.region.upper), initial=0.0))
    for i, j in itertools.combinations(range(len(s)), 2):
        gap = np.sqrt(((P[:, i] - P[:, j]) ** 2).sum(axis=-1)).min()
        worst = max(worst, sc.collision_radius - gap)
    return worst


def resimulated_from(sc: pn.Scenario, s: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    out, A, B = [], sc.dynamics.A, sc.dynamics.B
    for u in inputs:
        s = np.array([A @ si + B @ ui for si, ui in zip(s, u, strict=True)])
        out.append(s)
    return np.array(out)


def test_a_plan_is_checked_over_its_steps_and_its_hold_as_step_by_step() -> None:
    """The start's braking plan, and that plan with its inputs or its held input disturbed:
    accepted exactly when a step-by-step check of every step and every held step finds it
    inside Q and apart (up to the tolerance)."""
    sc = pn.load_scenario(inertial(*AT_SPEED))
    s0, base = sc.initial_states, initial_plan(sc, sc.initial_states)
    rng = np.random.default_rng(3)
    seen = set()
    for scale in (0.0, 1e-9, 1e-4, 1e-2, 0.3, 1.0):
        for _ in range(4):
            plan = Plan(
                base.inputs + scale * rng.normal(size=base.inputs.shape),
                base.hold + scale * 1e-2 * rng.normal(size=base.hold.shape),
            ).clipped(sc.dynamics)
            ok = plan_violation(sc, s0, plan, 60) <= 1e-6
            slow = _brute_violation(sc, s0, plan, 60)
            assert ok == (slow <= 1e-6) or abs(slow - 1e-6) < 1e-12, (scale, slow)
            seen.add(ok)
    assert seen == {True, False}


def test_a_plan_at_the_tolerance_is_judged_as_step_by_step() -> None:
    """Plans disturbed just enough to cross the tolerance (the loop above only meets
    violations of 0 or above 0.02): along a random direction the disturbance is bisected
    until the step-by-step violation is 1e-12 either side of 1e-6.  Over the plan's
    own steps ``plan_violation`` accepts the plan just below and refuses the one just
    above; with 60 held steps as well it may refuse more (while holding it bounds the gaps
    by each pursuer's drift, a safe over-estimate, and a disturbed plan no longer ends at
    rest) but never accepts the one above."""
    sc = pn.load_scenario(inertial(*AT_SPEED))
    s0, base = sc.initial_states, initial_plan(sc, sc.initial_states)
    rng = np.random.default_rng(5)
    brackets = {0: 0, 60: 0}
    for k in range(12):
        hold = 60 * (k % 2)  # every other direction with the held steps too
        d_in, d_hold = rng.normal(size=base.inputs.shape), rng.normal(size=base.hold.shape)

        def disturbed(scale: float, d_in=d_in, d_hold=d_hold) -> Plan:
            return Plan(base.inputs + scale * d_in, base.hold + scale * d_hold).clipped(sc.dynamics)

        def slow(scale: float, hold=hold) -> float:
            return _brute_violation(sc, s0, disturbed(scale), hold)

        def crossing(level: float, slow=slow) -> tuple[float, float]:
            lo, hi = 0.0, 1.0
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if slow(mid) <= level else (lo, mid)
            return lo, hi

        if slow(1.0) <= 2e-6:
            continue  # (this direction never leaves: nothing to bracket)
        # a millionth of the tolerance either side of it (the two simulations round apart
        # by about 1e-15)
        below, above = crossing(1e-6 - 1e-12)[0], crossing(1e-6 + 1e-12)[1]
        if slow(above) - slow(below) > 1e-10:
            continue  # (the violation jumps here, e.g. a new pair closing: no fine bracket)
        assert plan_violation(sc, s0, disturbed(above), hold) > 1e-6  # never accepts it
        if hold == 0:
            assert plan_violation(sc, s0, disturbed(below), hold) <= 1e-6
        brackets[hold] += 1
    assert min(brackets.values()) >= 2, brackets


def test_a_braking_plan_comes_to_rest_inside_its_box() -> None:
    sc = pn.load_scenario(inertial(*AT_SPEED))
    lo, hi = np.array([-2.0, -2.0]), np.array([2.0, 0.0])
    model = LinearModel.of(sc.dynamics, lo, hi)
    s0 = sc.initial_states[0]
    plan = braking_plan(model, s0, 20)
    assert plan is not None and plan.overshoot == 0.0
    states = simulate(sc.dynamics, s0[None], plan.inputs[:, None])[:, 0]
    p = states @ sc.dynamics.C.T
    assert np.all(p >= lo - 1e-7) and np.all(p <= hi + 1e-7)
    rest = states[-1]
    np.testing.assert_allclose(sc.dynamics.A @ rest + sc.dynamics.B @ plan.hold, rest, atol=1e-9)
    assert np.abs(plan.inputs).max() <= 2.0


def test_the_braking_tail_ends_at_rest_and_follows_the_dynamics() -> None:
    """(With IPOPT: sqpmethod's convexification can stop without a status on this start.)"""
    solver = "ipopt"
    sc = pn.load_scenario(inertial(*AT_SPEED))
    objective = CoverageObjective(sc)
    prob = SafeWindowProblem(
        sc, Planner("receding", 3, solver), objective, 3, method="tail", steps=10
    )
    start = initial_plan(sc, sc.initial_states)
    inputs = start.padded(prob.total)
    x0 = prob.pack(simulate(sc.dynamics, sc.initial_states, inputs), inputs, start.hold)
    sol = prob.solve(sc.initial_states, objective.weights()[1:4], 3, x0, (sc.lambdas, sc.f0s))
    assert sol.record.status == "optimal" and sol.states.shape == (13, 2, 4)
    np.testing.assert_allclose(
        sol.states, simulate(sc.dynamics, sc.initial_states, sol.inputs), atol=1e-7
    )
    A, B = sc.dynamics.A, sc.dynamics.B
    rest = sol.states[-1]
    np.testing.assert_allclose(rest @ A.T + sol.hold @ B.T, rest, atol=1e-7)
    p = sol.states[3:] @ sc.dynamics.C.T  # the tail keeps its margin inside Q
    inside = (p >= sc.region.lower + MARGIN - 1e-7) & (p <= sc.region.upper - MARGIN + 1e-7)
    assert inside.all()  # (up to IPOPT's bound relaxation)


def test_each_model_gets_its_method_and_a_single_integrator_the_old_window() -> None:
    sc = pn.load_scenario(inertial(*AT_SPEED))
    objective = CoverageObjective(sc)
    assert window_problem(sc, sc.planner, objective, 1).method == "terminal"
    rot = inertial(*AT_SPEED)
    rot["pursuers"]["dynamics"]["A"][2][3] = 0.05  # couples the axes' velocities
    rot["pursuers"]["dynamics"]["A"][3][2] = -0.05
    sc2 = pn.load_scenario(rot)
    assert window_problem(sc2, sc2.planner, CoverageObjective(sc2), 1).method == "tail"
    d = inertial(*AT_SPEED)
    d["pursuers"] = {
        "dynamics": {"A": np.eye(2).tolist(), "B": (0.1 * np.eye(2)).tolist()}
        | {"u_lower": [-1.0, -1.0], "u_upper": [1.0, 1.0]},
        "sensing": {"lambda": 2.0},
        "list": [{"s0": [0.0, 0.0]}],
    }
    single = pn.load_scenario(d)
    stepper = Stepper(single, window_problem(single, single.planner, CoverageObjective(single), 1))
    assert stepper.guard is None and not isinstance(stepper.problem, SafeWindowProblem)


@pytest.mark.parametrize(
    ("strategy", "horizon"), [("greedy", None), ("receding", 3), ("full", None)]
)
@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_a_solver_that_never_converges_never_breaks_safety(
    strategy: str, horizon: int | None, solver: str
) -> None:
    """One iteration per solve: the steps applied are certified iterates or steps of the
    last certificate; the fleet stays in Q, apart, and able to stop, and says it did not
    converge.  The applied states are exactly those the inputs give, bit for bit."""
    d = inertial(*AT_SPEED, strategy=strategy, horizon=horizon, solver=solver, max_iter=1)
    sc = pn.load_scenario(d)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", pn.SolverWarning)
        res = pn.solve(sc)
    assert_safe(sc, res)
    assert_every_state_can_stop(sc, res.states, 0.2, 2.0)
    assert not res.success and any("did not converge" in str(w.message) for w in caught)
    assert "none_feasible" not in res.fallback
    stepped = np.array(simulate(sc.dynamics, sc.initial_states, res.plan_controls))
    assert np.array_equal(stepped, res.states[1:])  # (the check's arithmetic, applied)
    np.testing.assert_allclose(resimulated(sc, res.plan_controls), res.states, atol=1e-12)


def test_sqpmethods_regularised_twin_takes_over_where_eigenvalue_clipping_gives_up() -> None:
    d = inertial(*AT_SPEED, solver="sqpmethod", options={"max_iter_eig": 1})
    sc = pn.load_scenario(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert_safe(sc, res)
    assert "no_status" not in res.solver_status and "Solve_Succeeded" in res.solver_status


def _edge(solver: str = "sqpmethod") -> dict:
    """One pursuer on [0, 2] pushed outward, ``x+ = 1.3046875 x + 0.203125 u``, ``|u| <= 2``:
    held at ``x`` by ``u = -1.5 x``, so only up to ``x = 4/3``; a target at 1 drifting out
    draws it to that edge (Hypothesis's case, 5 greedy steps)."""
    return {
        "name": "edge",
        "region": {"lower": [0.0], "upper": [2.0]},
        "steps": 5,
        "grid": {"cells": [8]},
        "targets": {
            "dynamics": {"A": [[1.0]], "B": [[0.1]]},
            "list": [{"x0": [1.0], "w_mean": [3.0], "w_cov": [[0.05]]}],
        },
        "pursuers": {
            "dynamics": {
                "A": [[1.3046875]],
                "B": [[0.203125]],
                "u_lower": [-2.0],
                "u_upper": [2.0],
                "position": [[1.0]],
            },
            "sensing": {"lambda": 2.0},
            "collision_radius": 0.1,
            "list": [{"s0": [1.0]}],
        },
        "planner": {"strategy": "greedy", "solver": solver},
    }


def test_a_plan_is_held_exactly_where_it_ends() -> None:
    """From 3e-10 inside the edge the braking LP's held input is -2, within its tolerance of
    the -1.9999999995 that holds there: held, that drifts by 1e-10 a step, times 1.3 each
    step, and the plan is refused.  Settled, the plan holds where its inputs end (to
    round-off) and checks; a mixed fleet's pursuers are each held by their own model."""
    sc = pn.load_scenario(_edge())
    model = LinearModel.of(sc.dynamics, sc.region.lower, sc.region.upper)
    x = 4 / 3 - 3e-10
    lp = braking_plan(model, np.array([x]), 2)
    assert lp is not None and lp.overshoot == 0.0
    raw = Plan(lp.inputs[:, None], lp.hold[None])
    assert plan_violation(sc, np.array([[x]]), raw, 1024) > 1e-3
    plan = settled(sc.dynamics, np.array([[x]]), raw)
    s = x
    for u in plan.inputs[:, 0, 0]:
        s = 1.3046875 * s + 0.203125 * u
    assert abs(0.3046875 * s + 0.203125 * plan.hold[0, 0]) <= 1e-15  # at rest
    assert plan_violation(sc, np.array([[x]]), plan, 1024) <= 1e-12
    d = _edge()
    d["pursuers"]["list"].append({"s0": [1.9], "dynamics": {"A": [[1.0]], "B": [[0.5]]}})
    mixed = pn.load_scenario(d)
    S = np.array([[x], [1.9]])
    two = settled(mixed.dynamics, S, Plan(np.zeros((0, 2, 1)), np.array([[-2.0], [0.3]])))
    np.testing.assert_allclose(two.hold, [[-1.5 * x], [0.0]], rtol=0, atol=1e-15)


@pytest.mark.parametrize("solver", ["sqpmethod", "ipopt"])
def test_a_pursuer_drawn_to_the_edge_of_where_it_can_be_held_stays_inside(solver: str) -> None:
    """sqpmethod's step ends on the edge; the next step's braking plan did not check (its
    hold drifted) and the fleet coasted, 0.96 out of Q by the end (the case Hypothesis
    found).  Now every step is certified and the pursuer stays at most at the edge."""
    sc = pn.load_scenario(_edge(solver))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    P = assert_safe(sc, res)
    assert P.max() <= 4 / 3 + 1e-9
    assert "none_feasible" not in res.fallback


def test_when_nothing_checks_a_fleet_brakes_as_best_it_can_instead_of_coasting(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Round-off beyond the tolerance can leave no certificate that checks (the edge above
    did, before braking plans held exactly).  With every check refused, the fleet flies the
    least bad braking plans, which hold the pursuer where it can be held; the coasting input
    it flew before carries ``x+ = 1.3 x`` out of Q within 3 steps."""
    monkeypatch.setattr(Certifier, "checked", lambda self, S, plan, hold=0: None)
    sc = pn.load_scenario(_edge())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert set(res.fallback) == {"none_feasible"}  # (the path this test is about, each step)
    P = assert_safe(sc, res)
    assert P.max() <= 4 / 3

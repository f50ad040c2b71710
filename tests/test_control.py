"""P2 (control.py): the least-effort inputs that fly a plan, pinned by a full-rank B or
solved by OSQP, and what a P2 that fails reports."""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np
import pytest
from factories import double_integrator, redundant_inputs
from references import PLAN_CHECKS, assert_sound, solve_strict

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL
from pursuit_nlp.control import RESIDUAL_TOL, synthesize_controls


def test_p2_agrees_with_the_planner_inputs(fig4_runs: dict) -> None:
    for res in fig4_runs.values():
        assert res.control_found
        assert res.control_residual < 1e-8
        np.testing.assert_allclose(res.controls, res.plan_controls, atol=1e-7)


def test_p2_pinned_inputs_equal_the_qp_solution(fig4: pn.Scenario, fig4_runs: dict) -> None:
    """B has full column rank (fig4; a double integrator too), so P2's constraints pin the
    inputs: taken directly they equal OSQP's solution of the QP to 1e-8, with a residual
    that OSQP's tolerances cannot reach."""
    for sc, states in (
        (fig4, fig4_runs["greedy", "ipopt"].states),
        (pn.load_scenario(double_integrator(steps=8)), None),
    ):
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
    sc = pn.load_scenario(redundant_inputs(steps=6))
    res = pn.solve(sc)
    assert res.success and res.control_found and res.control_residual < 1e-8
    n = sc.n_pursuers
    plan_effort = np.linalg.norm(res.plan_controls.transpose(1, 0, 2).reshape(n, -1), axis=1)
    effort = np.linalg.norm(res.controls.transpose(1, 0, 2).reshape(n, -1), axis=1)
    assert np.all(effort <= plan_effort + 1e-9) and np.any(effort < plan_effort - 1e-3)
    p2 = synthesize_controls(sc, res.states, guess=res.plan_controls)
    np.testing.assert_allclose(p2.effort, effort, rtol=1e-9)
    assert p2.osqp_status == "solved" and p2.residual <= RESIDUAL_TOL


@pytest.fixture(scope="module")
def redundant() -> tuple[pn.Scenario, pn.RunResult]:
    sc = pn.load_scenario(redundant_inputs(steps=3))
    return sc, pn.solve(sc)


def test_p2_stopped_by_its_iteration_limit_is_reported_and_the_plan_is_kept(
    redundant: tuple[pn.Scenario, pn.RunResult],
) -> None:
    """OSQP stopped after one iteration: P2 is not solved (``found`` False, the residual
    says by how much), and a result that holds those controls is not a success, yet its
    planned trajectory and inputs (``plan_controls``) stay feasible; ``verify`` flags the
    controls only."""
    sc, res = redundant
    p2 = synthesize_controls(sc, res.states, max_iter=1)
    assert not p2.found and p2.residual > RESIDUAL_TOL
    assert "max" in p2.osqp_status.lower() and "iter" in p2.osqp_status.lower()
    failed = dataclasses.replace(
        res, controls=p2.controls, control_found=p2.found, control_residual=p2.residual
    )
    assert not failed.success and failed.failed_steps == []
    v = pn.verify(sc, failed)
    assert all(v[k] <= TOL for k in PLAN_CHECKS), v
    assert v["control_dynamics"] > TOL and max(v.values()) > TOL
    assert_sound(sc, res)  # the run itself is sound


def test_p2_of_states_that_no_input_can_fly_is_infeasible(
    redundant: tuple[pn.Scenario, pn.RunResult],
) -> None:
    """A state moved 1 away from where any input in U can take it: OSQP finds the QP
    primal infeasible; the residual is what the clipped inputs leave (at least the part of
    the jump that no input reaches)."""
    sc, res = redundant
    states = res.states.copy()
    states[2, 0, 0] += 1.0  # B u moves at most 0.15 a step
    p2 = synthesize_controls(sc, states)
    assert not p2.found and p2.osqp_status == "primal infeasible"
    assert p2.residual >= 1.0 - 0.15 - 1e-9
    assert p2.controls.shape == (3, 2, 3)
    ok = synthesize_controls(sc, res.states)
    assert ok.found and ok.residual <= RESIDUAL_TOL


def test_pinned_inputs_outside_the_bounds_go_to_the_qp() -> None:
    """A full-rank B whose pinned inputs leave U (the plan is not flyable): not 'unique',
    OSQP is asked, and P2 is not found."""
    sc = pn.load_scenario(double_integrator(n=2, steps=3))
    states = pn.solve(sc).states.copy()
    states[1, 0, 2] += 5.0  # a velocity jump of 5 in one step needs an input of 25
    p2 = synthesize_controls(sc, states)
    assert p2.osqp_status != "unique" and not p2.found


def _ill_weight(kind: str, r: int) -> float | list[list[float]]:
    """``control.weight`` for an ``r``-input fleet: ``diag(1e8, 1e-8, ...)`` (condition
    number 1e16), ``1e300`` as a scalar, or both at once (entries up to 1e308)."""
    ill = np.diag([1e8] + [1e-8] * (r - 1))
    return {"ill": ill.tolist(), "huge": 1e300, "ill-huge": (1e300 * ill).tolist()}[kind]


def _weight_case(fleet: Any, kind: str) -> Any:
    return pytest.param(fleet, kind, id=f"{fleet.__name__}-{kind}")


@pytest.mark.parametrize(
    ("fleet", "kind"),
    [
        _weight_case(fleet, kind)
        for fleet in (redundant_inputs, double_integrator)
        for kind in ("ill", "huge", "ill-huge")
    ],
)
def test_an_ill_conditioned_weight_still_gives_controls_that_fly_the_plan(
    fleet: Any, kind: str
) -> None:
    """The loader accepts any finite PSD weight (it checks ``W / max|W|``) and P2 scales
    the weight to a largest eigenvalue of one, so a weight of condition 1e16, of size 1e300
    or both gives inputs in U with ``B u_t = s_t - A s_(t-1)`` to 1e-9, recomputed here from
    the result's arrays, and the same inputs as the weight divided by its largest entry (a
    positive factor does not move P2's answer)."""
    d = fleet(steps=4)
    r = len(d["pursuers"]["dynamics"]["u_lower"])
    weight = _ill_weight(kind, r)
    sc = pn.load_scenario({**d, "control": {"weight": weight}})
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no overflow on the way
        res = solve_strict(sc)
    dyn = sc.dynamics
    s, u = res.states, res.controls
    assert np.all(np.isfinite(u)) and res.control_found
    assert np.all(dyn.u_lower <= u) and np.all(u <= dyn.u_upper)
    residual = np.max(np.abs(u @ dyn.B.T - (s[1:] - s[:-1] @ dyn.A.T)))
    assert residual <= 1e-9, residual
    unit = np.asarray(weight, dtype=float) / np.max(np.abs(weight))
    plain = pn.solve(pn.load_scenario({**d, "control": {"weight": unit.tolist()}}))
    np.testing.assert_array_equal(plain.states, s)
    np.testing.assert_allclose(u, plain.controls, rtol=0, atol=1e-9)

"""Reliability (issue 6): awkward but valid scenarios run, failures never corrupt results,
and a run repeats exactly.

Every solve here goes through :func:`pursuit_nlp.solve` and is re-checked by
:func:`pursuit_nlp.verify`: every violation at most ``TOL``, every number finite.
The scenarios are small (a few steps, coarse grids) so that the module stays quick.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import stat
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from factories import ROOT, small_dict

import pursuit_nlp as pn
import pursuit_nlp.results as results_module
from pursuit_nlp import status as st
from pursuit_nlp.constraints import TOL
from pursuit_nlp.quadrature import coverage_weights, gaussian_node_masses, integration_grid
from pursuit_nlp.scenario import Grid, Region
from pursuit_nlp.sensing import joint_detection_at

STRATEGIES = [("greedy", 1), ("receding", 3), ("full", None)]
SOLVERS = ["ipopt", "sqpmethod"]
EVERY_PLANNER = [
    pytest.param(strategy, horizon, solver, id=f"{strategy}-{solver}")
    for strategy, horizon in STRATEGIES
    for solver in SOLVERS
]
ARRAYS = ("states", "positions", "controls", "plan_controls", "objective")
#: Mass and first-moment tolerance of the lattice regime: it integrates each axis to
#: 5 standard deviations (about 6e-7 of the mass lies beyond).
LATTICE_TOL = 2e-6


# ---------------------------------------------------------------------------
# helpers


def _solve(sc: pn.Scenario, strategy: str | None = None, horizon: int | None = None,
           solver: str | None = None) -> pn.RunResult:
    """``pn.solve`` where a :class:`SolverWarning` is an error (these runs must converge)."""
    if strategy is not None and horizon is not None:
        horizon = min(horizon, sc.steps)
    with warnings.catch_warnings():
        warnings.simplefilter("error", pn.SolverWarning)
        return pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)


def _assert_sound(sc: pn.Scenario, res: pn.RunResult, converged: bool = True) -> dict[str, float]:
    """Feasible by ``verify``, finite everywhere, of the right shapes (and converged)."""
    T, n = sc.steps, sc.n_pursuers
    d, r = sc.dynamics.state_dim, sc.dynamics.input_dim
    assert res.states.shape == (T + 1, n, d)
    assert res.positions.shape == (T + 1, n, sc.dim)
    assert res.controls.shape == (T, n, r) and res.plan_controls.shape == (T, n, r)
    assert res.objective.shape == (T,)
    assert len(res.status) == len(res.solver_status) == len(res.fallback) == T
    for name in ARRAYS:
        assert np.all(np.isfinite(getattr(res, name))), name
    assert math.isfinite(res.objective_total) and math.isfinite(res.control_residual)
    violations = pn.verify(sc, res)
    assert all(v <= TOL for v in violations.values()), violations
    assert "none_feasible" not in res.fallback
    if converged:
        assert res.success, (res.solver_status, res.fallback)
        assert res.failed_steps == []
    return violations


def _load(d: dict[str, Any]) -> pn.Scenario:
    return pn.load_scenario(d)


def _one_target(**target: Any) -> dict[str, Any]:
    """``small_dict`` with a single target (B = 0.1 I unless the target says otherwise)."""
    d = small_dict()
    d["targets"]["list"] = [target]
    return d


def _double_integrator(n: int = 3, steps: int = 5, **planner: Any) -> dict[str, Any]:
    """A fleet of ``n`` double integrators: state [x, y, vx, vy], acceleration input."""
    dt = 0.2
    d = small_dict(steps=steps)
    d["pursuers"]["dynamics"] = {
        "A": [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]],
        "B": [[0.5 * dt**2, 0], [0, 0.5 * dt**2], [dt, 0], [0, dt]],
        "u_lower": [-2.0, -2.0], "u_upper": [2.0, 2.0],
        "position": [[1, 0, 0, 0], [0, 1, 0, 0]],
    }
    starts = [[0.0, 1.0, 0.0, 0.0], [0.0, -1.0, 0.3, 0.0], [1.0, 0.0, 0.0, -0.3]]
    d["pursuers"]["list"] = [{"s0": s} for s in starts[:n]]
    if planner:
        d["planner"] = dict(planner)
    return d


def _hard(**planner: Any) -> dict[str, Any]:
    """Fast pursuers, sharp-ish sensors and a fast target: with ``max_iter`` 1 or 2 no
    strategy x solver converges at every step (small_dict's scenario is too easy for that:
    full + sqpmethod converges in 2 iterations from its greedy warm start)."""
    d = small_dict(steps=4, grid={"cells": [12, 12]}, planner=dict(planner))
    d["pursuers"]["dynamics"]["u_lower"] = [-3.0, -3.0]
    d["pursuers"]["dynamics"]["u_upper"] = [3.0, 3.0]
    d["pursuers"]["sensing"] = {"lambda": 2.0, "f0": 1.0}
    d["targets"]["list"][0]["w_mean"] = [5.0, 0.0]
    return d


# ---------------------------------------------------------------------------
# singular and degenerate targets


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
def test_zero_covariance_target_is_a_point_mass_following_its_mean(rule: str) -> None:
    """w_cov = 0: at every step the weights are a unit point mass at x0 + t B mu_w
    (total one, first moment the mean, support within the interpolation stencil); the
    coverage is the fleet's detection probability at that point, and Monte Carlo, whose
    targets are then deterministic, agrees exactly."""
    x0, w_mean = np.array([-1.3, 0.4]), np.array([1.0, -0.5])
    d = _one_target(x0=x0.tolist(), w_mean=w_mean.tolist(), w_cov=[[0.0, 0.0], [0.0, 0.0]])
    d["grid"] = {"cells": [16, 16], "rule": rule}
    sc = _load(d)
    quad = integration_grid(sc.region, sc.grid)
    W = coverage_weights(sc, quad)
    h = float(np.max(quad.cell_width))
    means = np.array([x0 + 0.1 * t * w_mean for t in range(sc.steps + 1)])  # B = 0.1 I
    for t in range(sc.steps + 1):
        assert W[t].sum() == pytest.approx(1.0, abs=1e-12), t
        np.testing.assert_allclose(W[t] @ quad.nodes, means[t], atol=1e-12)
        far = np.max(np.abs(quad.nodes - means[t]), axis=1) > 2 * h
        assert np.all(W[t][far] == 0.0), t
    res = _solve(sc)
    _assert_sound(sc, res)
    detect = np.array([joint_detection_at(means[t], res.positions[t], sc.lambdas, sc.f0s)
                       for t in range(1, sc.steps + 1)])
    np.testing.assert_allclose(res.objective, detect, rtol=1e-3)
    ev = pn.evaluate(res, sc, runs=5)
    np.testing.assert_allclose(ev.detection_probability[:, 0], detect, rtol=1e-12)
    assert np.all(ev.detection_stderr <= 1e-15)


def test_point_target_leaving_the_region_stops_counting() -> None:
    """A deterministic target crossing the face x = 2 between steps 2 and 3."""
    sc = _load(_one_target(x0=[1.75, 0.0], w_mean=[1.0, 0.0], w_cov=[[0.0, 0.0], [0.0, 0.0]]))
    W = coverage_weights(sc)
    np.testing.assert_allclose(W.sum(axis=1), [1, 1, 1, 0, 0, 0, 0], atol=1e-12)
    assert np.all(W[3:] == 0.0)
    res = _solve(sc)
    _assert_sound(sc, res)
    assert np.all(res.objective[2:] == 0.0) and np.all(res.objective[:2] > 0)


def _phi(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2))


def _line_moments(region: Region, mean: np.ndarray, cov: np.ndarray) -> tuple[float, np.ndarray]:
    """Mass inside Q and first moment over Q of a Gaussian supported on a line (rank 1)."""
    s, V = np.linalg.eigh(cov)
    assert np.all(s[:-1] <= 1e-14 * s[-1])
    v, sd = V[:, -1], math.sqrt(s[-1])
    lo, hi = -np.inf, np.inf                           # mean + sd z v inside Q for z in [lo, hi]
    for a in range(region.dim):
        if abs(v[a]) > 1e-15:
            ends = sorted([(region.lower[a] - mean[a]) / (sd * v[a]),
                           (region.upper[a] - mean[a]) / (sd * v[a])])
            lo, hi = max(lo, ends[0]), min(hi, ends[1])
    mass = _phi(hi) - _phi(lo)
    pdf = (math.exp(-0.5 * lo * lo) - math.exp(-0.5 * hi * hi)) / math.sqrt(2 * math.pi)
    return mass, mean * mass + sd * v * pdf


@pytest.mark.parametrize(
    "target",
    [
        pytest.param({"x0": [-1.0, -1.0], "w_mean": [3.0], "w_cov": [[2.0]], "B": [[0.1], [0.05]]},
                     id="one-column-B"),
        pytest.param({"x0": [-1.0, 0.5], "w_mean": [1.0, -1.0], "w_cov": [[4.0, 4.0], [4.0, 4.0]]},
                     id="rank-1-w_cov"),
    ],
)
def test_rank_deficient_noise_puts_the_mass_on_a_line(target: dict[str, Any]) -> None:
    """Sigma_t of rank one: the weights carry the exact mass and first moment of the
    line's Gaussian inside Q, and nothing lies more than a stencil away from the line."""
    sc = _load(_one_target(**target))
    quad = integration_grid(sc.region, sc.grid)
    W = coverage_weights(sc, quad)
    h = float(np.max(quad.cell_width))
    for t in range(1, sc.steps + 1):
        mean, cov = pn.target_moments(sc, t)
        mass, first = _line_moments(sc.region, mean[0], cov[0])
        assert W[t].sum() == pytest.approx(mass, abs=LATTICE_TOL), t
        np.testing.assert_allclose(W[t] @ quad.nodes, first, atol=LATTICE_TOL)
        # the cubic stencil reaches 2 cells from a point (3.5 beside a face of Q)
        normal = np.linalg.eigh(cov[0])[1][:, 0]
        off_line = np.abs((quad.nodes - mean[0]) @ normal) > 5 * h
        assert np.all(np.abs(W[t][off_line]) <= 1e-14), t
    for solver in SOLVERS:
        _assert_sound(sc, _solve(sc, solver=solver))


@pytest.mark.parametrize(
    "lower, upper, cells, mean, direction",
    [
        pytest.param([-2, -2], [2, 2], 16, [0.0, 1.9], [1, 1], id="2-D-diagonal"),
        pytest.param([-2, -2], [2, 2], 16, [0.3, 1.8], [1, 2], id="2-D-steep"),
        pytest.param([-2, -2], [2, 2], 16, [1.9, 0.0], [-1, 1], id="2-D-first-axis"),
        pytest.param([-1, -1, -1], [1, 1, 1], 8, [0.1, -0.2, 0.85], [1, -1, 2], id="3-D"),
    ],
)
def test_a_line_of_mass_crossing_a_face_is_cut_exactly(lower: list[float], upper: list[float],
                                                       cells: int, mean: list[float],
                                                       direction: list[float]) -> None:
    """A singular density whose line leaves Q near its mean, through a face of a later
    axis: the mass inside and its first moment are exact.  (They used to be decided at
    quarter-cell pieces' centres: 4 % too much mass in the first case.)"""
    region = Region(np.array(lower, float), np.array(upper, float))
    quad = integration_grid(region, Grid((cells,) * region.dim, "midpoint"))
    v = np.array(direction, float) / np.linalg.norm(direction)
    mu, cov = np.array(mean), 0.3**2 * np.outer(v, v)
    w = gaussian_node_masses(quad, region, mu, cov)
    mass, first = _line_moments(region, mu, cov)
    assert 0.4 < mass < 0.99
    assert w.sum() == pytest.approx(mass, abs=LATTICE_TOL)
    np.testing.assert_allclose(w @ quad.nodes, first, atol=LATTICE_TOL)


def test_a_rank_deficient_target_leaving_the_region_end_to_end() -> None:
    """One-column B, the target runs out through the corner region during the run."""
    sc = _load(_one_target(x0=[1.0, 1.2], w_mean=[3.0], w_cov=[[4.0]], B=[[0.1], [0.1]]))
    W = coverage_weights(sc)
    for t in range(1, sc.steps + 1):
        mean, cov = pn.target_moments(sc, t)
        assert W[t].sum() == pytest.approx(_line_moments(sc.region, mean[0], cov[0])[0], abs=LATTICE_TOL)
    assert W[-1].sum() < 0.1
    for solver in SOLVERS:
        _assert_sound(sc, _solve(sc, "receding", 3, solver))


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_targets_far_outside_the_region_give_zero_objective(strategy: str, horizon: int | None,
                                                            solver: str) -> None:
    """Every target far outside Q (a Gaussian, a point, a line): all weights vanish, the
    objective is zero and the pursuers, with nothing to gain, barely move."""
    d = small_dict(steps=3)
    d["targets"]["list"] = [
        {"x0": [50.0, 50.0], "w_mean": [0.0, 0.0], "w_cov": [[1.0, 0.0], [0.0, 1.0]]},
        {"x0": [-40.0, 10.0], "w_mean": [1.0, 0.0], "w_cov": [[0.0, 0.0], [0.0, 0.0]]},
        {"x0": [0.0, -30.0], "w_mean": [0.0, 0.0], "w_cov": [[1.0, 1.0], [1.0, 1.0]]},
    ]
    sc = _load(d)
    assert np.all(coverage_weights(sc) == 0.0)
    res = _solve(sc, strategy, horizon, solver)
    _assert_sound(sc, res)
    assert np.all(res.objective == 0.0)
    # no gradient anywhere: they stay put (IPOPT's barrier nudges them apart, ~4e-3 a step)
    assert np.max(np.abs(res.positions - sc.initial_positions)) < 0.02
    ev = pn.evaluate(res, sc, runs=10)
    assert np.all(ev.expected_detected_in_region == 0.0)


# ---------------------------------------------------------------------------
# awkward fleets, sensors and regions


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_sharp_sensors_on_a_coarse_grid(strategy: str, horizon: int | None, solver: str) -> None:
    """lambda = 400 (a footprint of 0.035) on 8 x 8 cells of 0.5: finite and feasible.
    One pursuer starts on a node beside a target, so the objective is not flat everywhere."""
    d = small_dict(steps=4, grid={"cells": [8, 8]})
    d["pursuers"]["sensing"] = {"lambda": 400.0, "f0": 1.0}
    d["pursuers"]["list"] = [{"s0": [-0.75, -0.75]}, {"s0": [0.0, 1.0]}]
    sc = _load(d)
    res = _solve(sc, strategy, horizon, solver)
    _assert_sound(sc, res)
    assert np.all(res.objective >= 0.0) and res.objective[0] > 0.0


@pytest.mark.parametrize("solver", SOLVERS)
def test_sharp_sensors_between_the_nodes_see_nothing_and_stay(solver: str) -> None:
    """A limitation, pinned: sensors far narrower than a cell, started between nodes, see
    no weight at all (exp(-400 * 0.125) ~ 2e-22), so the objective is flat and the
    pursuers stay where they are.  Nothing breaks."""
    d = small_dict(steps=4, grid={"cells": [8, 8]})
    d["pursuers"]["sensing"] = {"lambda": 400.0, "f0": 1.0}
    sc = _load(d)
    res = _solve(sc, solver=solver)
    _assert_sound(sc, res)
    assert np.all(np.abs(res.objective) < 1e-12)
    assert np.max(np.abs(res.positions - sc.initial_positions)) < 0.02


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_single_pursuer(strategy: str, horizon: int | None, solver: str) -> None:
    d = small_dict(steps=4)
    d["pursuers"]["list"] = [{"s0": [0.0, 0.0]}]
    sc = _load(d)
    res = _solve(sc, strategy, horizon, solver)
    violations = _assert_sound(sc, res)
    assert violations["collision"] == 0.0
    # nothing else to share the sensing with: it heads for the aggregate's mass
    assert res.objective_total > sum(pn.expected_coverage(sc, t, sc.initial_positions)
                                     for t in range(1, sc.steps + 1))


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_zero_collision_radius_lets_pursuers_share_a_point(strategy: str, horizon: int | None,
                                                           solver: str) -> None:
    d = small_dict(steps=4)
    d["pursuers"]["collision_radius"] = 0.0
    d["pursuers"]["list"] = [{"s0": [0.0, 0.0]}, {"s0": [0.0, 0.0]}, {"s0": [0.5, 0.0]}]
    sc = _load(d)
    _assert_sound(sc, _solve(sc, strategy, horizon, solver))


def _line_region() -> dict[str, Any]:
    return {
        "name": "line", "region": {"lower": [-2.0], "upper": [2.0]}, "steps": 4,
        "grid": {"cells": [16]},
        "targets": {"dynamics": {"A": [[1.0]], "B": [[0.1]]}, "list": [
            {"x0": [-1.0], "w_mean": [1.0], "w_cov": [[1.0]]},
            {"x0": [1.5], "w_mean": [-0.5], "w_cov": [[0.0]]},
        ]},
        "pursuers": {
            "dynamics": {"A": [[1.0]], "B": [[0.1]], "u_lower": [-1.0], "u_upper": [1.0]},
            "sensing": {"lambda": 1.0}, "collision_radius": 0.2,
            "list": [{"s0": [-0.5]}, {"s0": [0.5]}],
        },
    }


def _box_region() -> dict[str, Any]:
    eye = np.eye(3).tolist()
    return {
        "name": "box", "region": {"lower": [-1.0] * 3, "upper": [1.0] * 3}, "steps": 3,
        "grid": {"cells": [6, 6, 6]},
        "targets": {"dynamics": {"A": eye, "B": (0.1 * np.eye(3)).tolist()}, "list": [
            {"x0": [0.5, 0.5, 0.0], "w_mean": [0.0, 0.0, 1.0], "w_cov": (0.5 * np.eye(3)).tolist()},
            {"x0": [-0.5, 0.0, 0.0], "w_mean": [0.0] * 3, "w_cov": np.zeros((3, 3)).tolist()},
        ]},
        "pursuers": {
            "dynamics": {"A": eye, "B": (0.1 * np.eye(3)).tolist(),
                         "u_lower": [-1.0] * 3, "u_upper": [1.0] * 3},
            "sensing": {"lambda": 1.0}, "collision_radius": 0.2,
            "list": [{"s0": [0.0, 0.0, 0.5]}, {"s0": [0.0, 0.0, -0.5]}],
        },
    }


@pytest.mark.parametrize("make", [_line_region, _box_region], ids=["1-D", "3-D"])
@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_one_and_three_dimensional_regions(make: Any, strategy: str, horizon: int | None,
                                           solver: str) -> None:
    sc = _load(make())
    res = _solve(sc, strategy, horizon, solver)
    _assert_sound(sc, res)
    assert res.positions.shape[-1] == sc.dim and res.objective_total > 0


_QRQP_STALLS = pytest.mark.xfail(
    strict=True, raises=pn.SolverWarning,
    reason="sqpmethod with qrqp stalls on the double integrator's multi-step windows: the steps "
           "vanish but the dual infeasibility stays at ~2e-3 (inaccurate QP multipliers), so it "
           "ends with Search_Direction_Becomes_Too_Small at IPOPT's optimum",
)


# receding windows stall or converge depending on changes of ~1e-6 in the weights
_QRQP_MAY_STALL = pytest.mark.xfail(
    strict=False, raises=pn.SolverWarning,
    reason="sqpmethod with qrqp may stall on the double integrator's 5-step windows (same "
           "cause as the full window; whether it does changes with ~1e-6 in the weights)",
)


@pytest.mark.parametrize(
    "strategy, horizon, solver",
    [
        pytest.param(strategy, horizon, solver, id=f"{strategy}-{solver}",
                     marks=[] if solver != "sqpmethod" or strategy == "greedy"
                     else [_QRQP_STALLS] if strategy == "full" else [_QRQP_MAY_STALL])
        for strategy, horizon in STRATEGIES
        for solver in SOLVERS
    ],
)
def test_double_integrator_fleet_of_three(strategy: str, horizon: int | None, solver: str) -> None:
    """State [x, y, vx, vy], acceleration input, position = C s.  (Greedy sqpmethod needs
    ``max_iter_eig`` above CasADi's default 50 for the convexification of this Hessian.)"""
    sc = _load(_double_integrator())
    res = _solve(sc, strategy, horizon, solver)
    _assert_sound(sc, res)
    v = res.states[:, :, 2:]
    np.testing.assert_allclose(res.positions[1:], res.positions[:-1] + 0.2 * v[:-1]
                               + 0.02 * res.plan_controls, atol=1e-9)


def test_double_integrator_sqpmethod_failures_stay_feasible() -> None:
    """Whatever the stalled windows above do, the statuses say so and the result is feasible."""
    sc = _load(_double_integrator(solver="sqpmethod", strategy="full"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    _assert_sound(sc, res, converged=False)


def test_a_solve_without_a_status_is_failed_and_stays_sound() -> None:
    """CasADi's own max_iter_eig (5 here; its default is 50) makes sqpmethod stop on the
    double integrator's Hessian with no status: every such step is 'failed', and the
    trajectory stays feasible."""
    sc = _load(_double_integrator(n=2, solver="sqpmethod", options={"max_iter_eig": 5}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    _assert_sound(sc, res, converged=False)
    assert set(res.solver_status) == {"no_status"} and set(res.status) == {st.FAILED}


def test_a_solve_without_a_status_keeps_its_iterate(monkeypatch: pytest.MonkeyPatch) -> None:
    """A solver that ends without statistics (as sqpmethod does when its convexification
    fails after some iterations): the step is 'failed', but its iterate, when feasible,
    is what is applied, not a coasting or holding step."""
    from pursuit_nlp import planner

    sc = _load(_double_integrator(n=2, solver="sqpmethod"))
    good = pn.solve(sc)
    assert good.success

    def no_stats(self: object) -> dict[str, object]:
        raise RuntimeError("no statistics for the last solve")

    monkeypatch.setattr(planner._Buffered, "stats", no_stats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    _assert_sound(sc, res, converged=False)
    assert set(res.status) == {st.FAILED} and set(res.fallback) == {"iterate_feasible"}
    np.testing.assert_allclose(res.states, good.states, rtol=0, atol=1e-12)


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_pursuers_starting_in_the_corners(strategy: str, horizon: int | None, solver: str) -> None:
    """Pursuers in opposite corners of Q.  (full + sqpmethod used to stop after one ~1e-16
    step from its already optimal greedy warm start: it needs ``min_iter`` 2.)"""
    d = small_dict(steps=3)
    d["pursuers"]["list"] = [{"s0": [2.0, 2.0]}, {"s0": [-2.0, -2.0]}]
    sc = _load(d)
    _assert_sound(sc, _solve(sc, strategy, horizon, solver))


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_a_single_step(strategy: str, horizon: int | None, solver: str) -> None:
    sc = _load(small_dict(steps=1))
    _assert_sound(sc, _solve(sc, strategy, horizon, solver))


# ---------------------------------------------------------------------------
# starts and the collision radius


@pytest.mark.parametrize(
    "starts, field",
    [
        ([[0.0, 1.0], [0.0, 1.0]], "pursuers.list[1].s0"),
        ([[0.0, 1.0], [0.0, -1.0], [0.0, 1.0]], "pursuers.list[2].s0"),
        ([[0.0, 1.0], [0.0, 1.1]], "pursuers.list[1].s0"),
    ],
)
def test_starts_closer_than_the_collision_radius_are_rejected(starts: list[list[float]],
                                                              field: str) -> None:
    """The project's decision: starts must respect collision_radius (0.2 here)."""
    d = small_dict()
    d["pursuers"]["list"] = [{"s0": s} for s in starts]
    with pytest.raises(pn.ScenarioError, match=re.escape(field) + r": starts .* closer than "
                       r"collision_radius 0\.2") as info:
        pn.load_scenario(d)
    assert info.value.path == field


def test_starts_at_the_same_position_with_other_velocities_are_rejected() -> None:
    """Double integrators: the position C s0 is what counts, not the state."""
    d = _double_integrator(n=2)
    d["pursuers"]["list"] = [{"s0": [0.0, 1.0, 0.0, 0.0]}, {"s0": [0.0, 1.0, 0.5, 0.0]}]
    with pytest.raises(pn.ScenarioError, match=r"pursuers\.list\[1\]\.s0: starts 0 from pursuer 0"):
        pn.load_scenario(d)


@pytest.mark.parametrize(
    "starts",
    [
        pytest.param([[0.0, 0.1], [0.0, -0.1]], id="vertical"),
        pytest.param([[0.3, 0.1], [0.3 + 0.2 / math.sqrt(2), 0.1 + 0.2 / math.sqrt(2)]], id="diagonal"),
    ],
)
@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_starts_exactly_the_collision_radius_apart(starts: list[list[float]], strategy: str,
                                                   horizon: int | None, solver: str) -> None:
    d = small_dict(steps=4)
    d["pursuers"]["list"] = [{"s0": s} for s in starts]
    sc = _load(d)
    assert np.linalg.norm(sc.initial_positions[0] - sc.initial_positions[1]) == pytest.approx(0.2, abs=1e-15)
    _assert_sound(sc, _solve(sc, strategy, horizon, solver))


# ---------------------------------------------------------------------------
# the union aggregate and the Gauss-Legendre rule


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
@pytest.mark.parametrize("aggregate", ["sum", "union"])
@pytest.mark.parametrize("strategy, horizon, solver",
                         [("greedy", 1, "ipopt"), ("receding", 3, "sqpmethod"), ("full", None, "ipopt")])
def test_union_aggregate_and_gauss_legendre_rule_end_to_end(
        rule: str, aggregate: str, strategy: str, horizon: int | None, solver: str) -> None:
    sc = _load(small_dict(steps=4, grid={"cells": [8, 8], "rule": rule}, aggregate=aggregate))
    res = _solve(sc, strategy, horizon, solver)
    _assert_sound(sc, res)
    assert sc.aggregate == aggregate and sc.grid.rule == rule
    for t in (1, sc.steps):
        assert res.objective[t - 1] == pytest.approx(pn.expected_coverage(sc, t, res.positions[t]),
                                                     rel=1e-12)


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
@pytest.mark.parametrize("cov", [[[0.0, 0.0], [0.0, 0.0]], [[2.5, 0.3], [0.3, 1.0]]],
                         ids=["point", "narrow"])
def test_union_of_one_target_is_its_mass(rule: str, cov: list[list[float]]) -> None:
    """With one target, 'at least one target in the cell' is the target's own mass, so
    union and sum agree and the total is the target's mass (about one).  Clipping the
    interpolation lobes of narrow densities at zero used to add up to 28 %."""
    d = _one_target(x0=[-1.0, -1.0], w_mean=[1.0, 1.0], w_cov=cov)
    d["grid"] = {"cells": [16, 16], "rule": rule}
    total = _load(d)
    d["aggregate"] = "union"
    union = _load(d)
    quad = integration_grid(total.region, total.grid)
    Ws, Wu = coverage_weights(total, quad), coverage_weights(union, quad)
    np.testing.assert_allclose(Wu, Ws, rtol=0, atol=1e-14)
    # one, less what has spread out of Q (at most 2e-5 by step 6)
    assert np.all(Wu.sum(axis=1) <= 1.0 + 1e-12) and np.all(Wu.sum(axis=1) >= 1.0 - 1e-4)


def test_union_total_weight_is_at_most_the_sum() -> None:
    """Boole: P(at least one) <= sum of P, also in total over Q, for overlapping targets."""
    d = small_dict(steps=4)
    d["targets"]["list"][1]["x0"] = [-0.9, -0.9]
    total = _load(d)
    union = _load({**d, "aggregate": "union"})
    quad = integration_grid(total.region, total.grid)
    Ws, Wu = coverage_weights(total, quad).sum(axis=1), coverage_weights(union, quad).sum(axis=1)
    assert np.all(Wu <= Ws + 1e-12) and np.all(Wu[1:] < Ws[1:] - 1e-3)


# ---------------------------------------------------------------------------
# forced non-convergence


@pytest.mark.parametrize("max_iter", [1, 2])
@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_non_convergence_is_reported_and_the_result_stays_feasible(
        max_iter: int, strategy: str, horizon: int | None, solver: str) -> None:
    sc = _load(_hard(max_iter=max_iter))
    with pytest.warns(pn.SolverWarning, match="did not converge") as record:
        res = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    _assert_sound(sc, res, converged=False)
    assert not res.success and res.failed_steps
    assert all(1 <= t <= sc.steps for t in res.failed_steps)
    for t in range(1, sc.steps + 1):
        failed = t in res.failed_steps
        assert (res.status[t - 1] not in st.CONVERGED) == failed
        if failed:
            # a status of the vocabulary, the solver's own code, and the fallback applied
            assert res.status[t - 1] in {st.MAX_ITER, st.INFEASIBLE, st.FAILED}
            assert res.solver_status[t - 1]
            assert res.fallback[t - 1] in {"iterate_feasible", "previous_plan", "hold", "repair", "warm_start"}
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
    "solver, options, raw",
    [
        ("ipopt", {"ipopt.max_wall_time": 1e-9}, "Maximum_WallTime_Exceeded"),
        ("sqpmethod", {"max_iter": 0}, "Maximum_Iterations_Exceeded"),
    ],
)
@pytest.mark.parametrize("strategy, horizon", [("greedy", 1), ("full", None)])
def test_solves_stopped_before_their_first_iteration_stay_feasible(
        solver: str, options: dict[str, Any], raw: str, strategy: str, horizon: int | None) -> None:
    """planner.options reach CasADi as they are: a time limit hit at once (or no iteration
    allowed) leaves the start, a feasible coasting plan, at every step."""
    sc = _load(small_dict(steps=3, planner={"solver": solver, "options": options}))
    with pytest.warns(pn.SolverWarning, match="3 of 3 steps did not converge"):
        res = pn.solve(sc, strategy=strategy, horizon=horizon)
    _assert_sound(sc, res, converged=False)
    assert res.status == [st.MAX_ITER] * 3 and res.solver_status == [raw] * 3


def test_p2_failure_is_reported_and_the_plan_is_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    """If OSQP fails, the controls are NaN and control_found False: the planned trajectory
    and its inputs (``plan_controls``) stay feasible, ``verify`` flags the controls.  (Three
    inputs on a 2-D position, so that P2 is a QP: a B of full column rank pins the inputs
    and needs no OSQP.)"""
    from pursuit_nlp import control

    real = control.qpsolvers.solve_problem

    def failing(*args: Any, **kwargs: Any) -> Any:
        sol = real(*args, **kwargs)
        sol.x, sol.found = None, False
        return sol

    monkeypatch.setattr(control.qpsolvers, "solve_problem", failing)
    d = small_dict(steps=3)
    d["pursuers"]["dynamics"] = {"A": [[1.0, 0.0], [0.0, 1.0]], "B": [[0.1, 0.0, 0.05], [0.0, 0.1, 0.05]],
                                 "u_lower": [-1.0, -1.0, -1.0], "u_upper": [1.0, 1.0, 1.0]}
    sc = _load(d)
    res = pn.solve(sc)
    assert not res.success and not res.control_found and res.failed_steps == []
    assert np.all(np.isnan(res.controls))
    v = pn.verify(sc, res)
    assert all(v[k] <= TOL for k in ("initial", "dynamics", "input", "region", "collision", "positions"))
    assert v["control_dynamics"] == math.inf and max(v.values()) == math.inf


# ---------------------------------------------------------------------------
# determinism


def _json_lists(res: pn.RunResult, path: Path) -> dict[str, Any]:
    res.to_json(path)
    data = json.loads(path.read_text())
    data.pop("timings")
    return data


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_same_scenario_solved_twice_gives_identical_results(tmp_path: Path, solver: str) -> None:
    sc = _load(small_dict(planner={"solver": solver}))
    a = _json_lists(_solve(sc), tmp_path / "a.json")
    b = _json_lists(_solve(sc), tmp_path / "b.json")
    for key in ("positions", "controls", "objective"):
        assert json.dumps(a[key]) == json.dumps(b[key]), key
    assert a == b


_CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])
import pursuit_nlp as pn
from factories import small_dict
res = pn.solve(pn.load_scenario(small_dict()))
print(json.dumps({k: res.to_dict()[k] for k in ("positions", "controls", "objective")}))
"""


def test_a_run_in_another_process_gives_identical_results() -> None:
    """Another interpreter with another hash seed: the same bytes."""
    here = _solve(_load(small_dict())).to_dict()
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", _CHILD, str(ROOT / "tests")], env=env,
                         capture_output=True, text=True, check=True, timeout=120)
    there = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("positions", "controls", "objective"):
        assert json.dumps(there[key]) == json.dumps(here[key]), key


def test_monte_carlo_evaluation_repeats_with_its_seed() -> None:
    sc = _load(small_dict(steps=3))
    res = _solve(sc)
    a, b = pn.evaluate(res, sc, runs=50), pn.evaluate(res, sc, runs=50)
    np.testing.assert_array_equal(a.detection_probability, b.detection_probability)
    c = pn.evaluate(res, sc, runs=50, seed=1)
    assert not np.array_equal(a.detection_probability, c.detection_probability)


# ---------------------------------------------------------------------------
# verify


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_verify_accepts_every_strategy_and_solver(strategy: str, horizon: int | None,
                                                  solver: str) -> None:
    sc = _load(small_dict(steps=4))
    res = _solve(sc, strategy, horizon, solver)
    v = _assert_sound(sc, res)
    assert set(v) == {"initial", "dynamics", "input", "region", "collision",
                      "control_dynamics", "control_input", "positions"}


@pytest.fixture(scope="module")
def solved() -> tuple[pn.Scenario, pn.RunResult]:
    sc = pn.load_scenario(small_dict(steps=4))
    return sc, _solve(sc)


def _tampered(res: pn.RunResult) -> pn.RunResult:
    return copy.deepcopy(res)


def _move_position(r: pn.RunResult) -> None:
    r.positions[2, 1, 0] += 0.01


def _move_state(r: pn.RunResult) -> None:
    r.states[2, 1, 0] += 0.01
    r.positions[2, 1, 0] += 0.01


def _plan_control_beyond_bound(r: pn.RunResult) -> None:
    r.plan_controls[1, 0, 0] = 1.5


def _control_beyond_bound(r: pn.RunResult) -> None:
    r.controls[1, 0, 1] = -1.5


def _outside_region(r: pn.RunResult) -> None:
    r.states[1:, 0, 1] += 5.0
    r.positions[1:, 0, 1] += 5.0


def _collide(r: pn.RunResult) -> None:
    r.states[3, 1] = r.states[3, 0]
    r.positions[3, 1] = r.positions[3, 0]


def _other_start(r: pn.RunResult) -> None:
    r.states[0, 0, 0] += 0.01
    r.positions[0, 0, 0] += 0.01


def _nan_position(r: pn.RunResult) -> None:
    r.positions[4, 0, 0] = np.nan


def _nan_state(r: pn.RunResult) -> None:
    r.states[0, 1, 1] = np.nan


@pytest.mark.parametrize(
    "tamper, flagged",
    [
        (_move_position, "positions"),
        (_move_state, "dynamics"),
        (_plan_control_beyond_bound, "input"),
        (_control_beyond_bound, "control_input"),
        (_outside_region, "region"),
        (_collide, "collision"),
        (_other_start, "initial"),
        (_nan_position, "positions"),
        (_nan_state, "initial"),
    ],
)
def test_verify_detects_a_tampered_result(solved: tuple[pn.Scenario, pn.RunResult], tamper: Any,
                                          flagged: str) -> None:
    sc, res = solved
    assert max(pn.verify(sc, res).values()) <= TOL
    bad = _tampered(res)
    tamper(bad)
    v = pn.verify(sc, bad)
    assert v[flagged] > TOL, v
    assert max(v.values()) > TOL  # also when the violation is a NaN
    assert max(pn.verify(sc, res).values()) <= TOL  # the original is untouched


@pytest.mark.parametrize("cut", ["last step", "a pursuer"])
def test_verify_refuses_a_result_of_another_shape(solved: tuple[pn.Scenario, pn.RunResult],
                                                  cut: str) -> None:
    """A result that lost its last step (or a pursuer) is not silently 'feasible'."""
    sc, res = solved
    bad = _tampered(res)
    for name in ("states", "positions", "controls", "plan_controls"):
        a = getattr(bad, name)
        setattr(bad, name, a[:-1] if cut == "last step" else a[:, :1])
    with pytest.raises(pn.ResultError, match=r"states: has shape .* the scenario needs"):
        pn.verify(sc, bad)


# ---------------------------------------------------------------------------
# files


def _plain_mode(tmp: Path) -> int:
    probe = tmp / "probe"
    probe.write_bytes(b"")
    mode = stat.S_IMODE(probe.stat().st_mode)
    probe.unlink()
    return mode


def test_written_results_leave_no_temporary_file(tmp_path: Path,
                                                 solved: tuple[pn.Scenario, pn.RunResult]) -> None:
    sc, res = solved
    res.to_json(tmp_path / "result.json")
    res.to_npz(tmp_path / "result.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "result.npz"]
    # the files get the permissions of normally created ones (mkstemp would give 0600)
    mode = _plain_mode(tmp_path)
    for name in ("result.json", "result.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode, name
    for back in (pn.RunResult.from_json(tmp_path / "result.json"),
                 pn.RunResult.from_npz(tmp_path / "result.npz")):
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
        assert max(pn.verify(sc, back).values()) <= TOL


def test_rewriting_a_result_keeps_its_permissions(tmp_path: Path,
                                                  solved: tuple[pn.Scenario, pn.RunResult]) -> None:
    _, res = solved
    target = tmp_path / "result.json"
    res.to_json(target)
    target.chmod(0o640)
    res.to_json(target)
    assert stat.S_IMODE(target.stat().st_mode) == 0o640


class _Interrupted(Exception):
    pass


class _FailingFile:
    """A file that lets ``limit`` bytes through, flushes them, then raises ``exc``."""

    def __init__(self, f: Any, limit: int, exc: BaseException) -> None:
        self._f, self._left, self._exc = f, limit, exc
        self.written = 0

    def write(self, data: bytes) -> int:
        if len(data) > self._left:
            self._f.write(data[: self._left])
            self._f.flush()
            self.written = os.fstat(self._f.fileno()).st_size
            raise self._exc
        self._left -= len(data)
        return self._f.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


@pytest.mark.parametrize("exc", [_Interrupted("disk full"), KeyboardInterrupt()],
                         ids=["error", "ctrl-c"])
@pytest.mark.parametrize("writer, name", [("to_json", "result.json"), ("to_npz", "result.npz")])
@pytest.mark.parametrize("existing", [False, True], ids=["new", "replacing"])
def test_an_interrupted_write_leaves_no_partial_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, solved: tuple[pn.Scenario, pn.RunResult],
        exc: BaseException, writer: str, name: str, existing: bool) -> None:
    """The writer callback fails half-way: no target file (or the old one, intact), no
    temporary file."""
    _, res = solved
    target = tmp_path / name
    if existing:
        target.write_bytes(b"old result")
    real = results_module.atomic_write
    files: list[_FailingFile] = []

    def interrupted(path: Any, write: Any) -> None:
        def half(f: Any) -> None:
            files.append(_FailingFile(f, 200, exc))
            write(files[-1])
        real(path, half)

    monkeypatch.setattr(results_module, "atomic_write", interrupted)
    with pytest.raises(type(exc)):
        getattr(res, writer)(target)
    assert files and files[0].written > 0  # it did fail mid-write, with bytes on disk
    left = sorted(p.name for p in tmp_path.iterdir())
    if existing:
        assert left == [name] and target.read_bytes() == b"old result"
    else:
        assert left == []

"""Mixed fleets (mixed.py and every part that takes per-pursuer models): the padded fleet
solves exactly as the uniform one, padding changes no plan, random mixed fleets are
feasible by a re-check written here on each pursuer's own model, P2 per model against
its closed form, the result file's per-pursuer sizes, the closed loop and the errors."""

from __future__ import annotations

import copy
import dataclasses
import json
import re
import warnings
from typing import Any

import numpy as np
import pytest
from factories import inertial, small_dict, zoned
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from references import assert_every_state_can_stop, fails
from scipy.optimize import minimize

import pursuit_nlp as pn
from pursuit_nlp.control import synthesize_controls
from pursuit_nlp.episodes import EpisodeRunner
from pursuit_nlp.mixed import MixedDynamics

#: A model with a third state that the position does not see (an altitude, a battery).
THREE_STATE = {
    "A": np.eye(3).tolist(),
    "B": [[0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, 0.1]],
    "u_lower": [-1.0, -1.0, -1.0],
    "u_upper": [1.0, 1.0, 1.0],
    "position": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
}


#: A double integrator (position and velocity per axis, 0.2 s steps).
DOUBLE = {
    "A": [[1, 0, 0.2, 0], [0, 1, 0, 0.2], [0, 0, 1, 0], [0, 0, 0, 1]],
    "B": [[0.02, 0], [0, 0.02], [0.2, 0], [0, 0.2]],
    "u_lower": [-1.0, -1.0],
    "u_upper": [1.0, 1.0],
    "position": [[1, 0, 0, 0], [0, 1, 0, 0]],
}


def mixed_dict(**changes: Any) -> dict[str, Any]:
    """small_dict with three pursuers: the fleet's slow point mass, a fast one with a third
    state, and one with a skewed input matrix (its inputs' size the fleet's)."""
    d = small_dict(**changes)
    d["pursuers"]["list"] = [
        {"s0": [0.0, 1.0]},
        {
            "s0": [0.0, -1.0, 0.5],
            "dynamics": copy.deepcopy(THREE_STATE),
            "sensing": {"lambda": 1.0},
        },
        {"s0": [1.0, 0.0], "dynamics": {"B": [[0.2, 0.05], [0.0, 0.2]]}},
    ]
    return d


def own_recheck(sc: pn.Scenario, data: dict[str, Any]) -> float:
    """The largest violation of P1's constraints in a result file's per-pursuer lists, each
    pursuer checked on its own (unpadded) model as the file gives it."""
    worst = 0.0
    S, U, P = data["states"], data["controls"], np.array(data["positions"])
    for i, p in enumerate(sc.pursuers):
        md = sc.dynamics.model(i)  # as read from the file, not padded
        s = np.array([row[i] for row in S])
        u = np.array([row[i] for row in U])
        assert s.shape[1] == md.state_dim and u.shape[1] == md.input_dim
        worst = max(worst, np.abs(s[0] - p.s0).max())
        worst = max(worst, np.abs(s[1:] - s[:-1] @ md.A.T - u @ md.B.T).max())
        worst = max(worst, np.maximum(md.u_lower - u, u - md.u_upper).max())
        worst = max(worst, np.abs(s @ md.C.T - P[:, i]).max())
    lo, hi = sc.region.lower, sc.region.upper
    worst = max(worst, np.maximum(lo - P, P - hi).max())
    for i in range(sc.n_pursuers):
        for j in range(i):
            gap = np.linalg.norm(P[1:, i] - P[1:, j], axis=1).min()
            worst = max(worst, sc.collision_radius - gap)
    return float(worst)


@pytest.mark.parametrize(
    ("source", "strategy", "solver"),
    [
        (small_dict(), "greedy", "ipopt"),
        (small_dict(), "receding", "sqpmethod"),
        (zoned(steps=5), "greedy", "auto"),
    ],
)
def test_padded_code_solves_a_uniform_fleet_as_the_uniform_code(source, strategy, solver):
    """The same model given per pursuer (a MixedDynamics of identical models) goes through
    every mixed path (per-pursuer matrices, einsum steps, P2 per model) and must give the
    uniform fleet's plan."""
    sc = pn.load_scenario(source)
    twin = dataclasses.replace(
        sc, dynamics=MixedDynamics((sc.dynamics,) * sc.n_pursuers), name="twin"
    )
    horizon = 3 if strategy == "receding" else None
    a = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    b = pn.solve(twin, strategy=strategy, horizon=horizon, solver=solver)
    assert a.success and b.success
    np.testing.assert_allclose(b.objective, a.objective, rtol=1e-9)
    np.testing.assert_allclose(b.states, a.states, atol=1e-8)
    np.testing.assert_allclose(b.controls, a.controls, atol=1e-8)


def test_padding_changes_no_plan():
    """A pursuer whose model has a state its position does not see plans as the same pursuer
    with that state taken out (the NLP's padded rows and fixed inputs do not move it)."""
    three = mixed_dict()
    two = mixed_dict()
    two["pursuers"]["list"][1] = {
        "s0": [0.0, -1.0],
        "dynamics": {"B": [[0.3, 0.0], [0.0, 0.3]]},
        "sensing": {"lambda": 1.0},
    }
    a, b = pn.load_scenario(three), pn.load_scenario(two)
    assert a.dynamics.mixed and b.dynamics.mixed
    assert a.dynamics.state_dim == 3 and b.dynamics.state_dim == 2
    for solver in ("ipopt", "sqpmethod"):
        ra, rb = pn.solve(a, solver=solver), pn.solve(b, solver=solver)
        assert ra.success and rb.success
        np.testing.assert_allclose(ra.objective, rb.objective, rtol=1e-7)
        np.testing.assert_allclose(ra.positions, rb.positions, atol=1e-6)
        # the state nobody sees stays where it started: P2 spends nothing on it
        np.testing.assert_allclose(ra.states[:, 1, 2], 0.5, atol=1e-9)
        np.testing.assert_allclose(ra.controls[:, 1, 2], 0.0, atol=1e-9)
        # the padding of the two-state pursuers is exactly zero
        assert np.all(ra.states[:, [0, 2], 2] == 0.0)


_SIZES = hs.sampled_from(["point", "three", "wide", "pushed"])


def _model(kind: str, scale: float, lo: float, hi: float, perm: int) -> dict[str, Any]:
    """A model without inertia: a 2-D point mass, one pushed away from the origin (``x+ = (1 +
    scale / 2) x + scale u``: held only where ``-x / 2`` is in U, so kept there), a 3-state
    one whose position picks two of its coordinates (``perm``), or a point mass with three
    inputs (P2 then a QP)."""
    if kind in ("point", "pushed"):
        model = {"B": [[scale, 0.0], [0.0, scale]], "u_lower": [lo, lo], "u_upper": [hi, hi]}
        if kind == "pushed":
            model["A"] = ((1.0 + 0.5 * scale) * np.eye(2)).tolist()
        return model
    if kind == "wide":
        return {
            "B": [[scale, 0.0, scale / 2], [0.0, scale, scale / 2]],
            "u_lower": [lo] * 3,
            "u_upper": [hi] * 3,
        }
    pick = [[0, 1], [1, 2], [2, 0]][perm]
    C = np.zeros((2, 3))
    C[0, pick[0]] = C[1, pick[1]] = 1.0
    return {
        "A": np.eye(3).tolist(),
        "B": (scale * np.eye(3)).tolist(),
        "u_lower": [lo] * 3,
        "u_upper": [hi] * 3,
        "position": C.tolist(),
    }


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    kinds=hs.lists(_SIZES, min_size=2, max_size=3),
    scales=hs.lists(hs.floats(0.05, 0.4), min_size=3, max_size=3),
    lo=hs.floats(-1.5, 0.0),
    hi=hs.floats(0.1, 1.5),
    perm=hs.integers(0, 2),
    starts=hs.lists(hs.tuples(hs.floats(-1.8, 1.8), hs.floats(-1.8, 1.8)), min_size=3, max_size=3),
    solver=hs.sampled_from(["auto", "ipopt"]),
)
def test_random_mixed_fleets_are_feasible_on_each_pursuers_own_model(
    tmp_path, kinds, scales, lo, hi, perm, starts, solver
):
    """Random mixed fleets, solved and written: the file's per-pursuer lists re-checked here
    pursuer by pursuer on its own model, and read back to the same padded arrays."""
    pts = np.array(starts)[: len(kinds)]
    gaps = [np.linalg.norm(pts[i] - pts[j]) for i in range(len(pts)) for j in range(i)]
    if min(gaps) < 0.3:
        return  # starts closer than the collision radius are a scenario error (tested elsewhere)
    d = small_dict(steps=3, grid={"cells": [8, 8]})
    d["planner"] = {"solver": solver}
    items = []
    for k, (kind, p) in enumerate(zip(kinds, pts, strict=False)):
        model = _model(kind, scales[k], lo, hi, perm)
        s0 = p.tolist()
        if kind == "three":  # the position's coordinates where C picks them, the third free
            s = np.full(3, 0.25)
            s[np.argmax(np.array(model["position"]), axis=1)] = p
            s0 = s.tolist()
        items.append({"s0": s0, "dynamics": model})
    d["pursuers"]["list"] = items
    try:
        sc = pn.load_scenario(d)
    except pn.ScenarioError as exc:  # a pushed pursuer that cannot be held or kept in Q
        assert "pushed" in kinds and re.match(r"pursuers\.(list\[\d\]\.s0|dynamics)", exc.path)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert res.feasible, res.violations
    assert res.control_found
    path = tmp_path / "result.json"
    res.to_json(path)
    data = json.loads(path.read_text())
    assert own_recheck(sc, data) <= 1e-7
    back = pn.RunResult.from_json(path)
    np.testing.assert_array_equal(back.states, res.states)
    np.testing.assert_array_equal(back.controls, res.controls)


def test_p2_per_model_matches_the_least_norm_inputs():
    """P2 of a mixed fleet: for the pursuer with three inputs (B of rank 2) the least-effort
    inputs, step by step, are scipy's SLSQP answer (the closed form ``pinv(B) delta`` where
    that lies in U); the others' are pinned by their full-rank B."""
    d = mixed_dict()
    d["pursuers"]["list"][2]["dynamics"] = {
        "B": [[0.1, 0.0, 0.05], [0.0, 0.1, 0.05]],
        "u_lower": [-5.0] * 3,
        "u_upper": [5.0] * 3,
    }
    sc = pn.load_scenario(d)
    res = pn.solve(sc, solver="ipopt")
    assert res.success
    S = res.states
    B = np.array(d["pursuers"]["list"][2]["dynamics"]["B"])
    delta = S[1:, 2, :2] - S[:-1, 2, :2]
    for t, dt in enumerate(delta):
        ref = minimize(
            lambda u: u @ u,
            np.linalg.pinv(B) @ dt,
            jac=lambda u: 2 * u,
            bounds=[(-5.0, 5.0)] * 3,
            constraints=[{"type": "eq", "fun": lambda u, dt=dt: B @ u - dt, "jac": lambda u: B}],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 200},
        )
        assert ref.success
        np.testing.assert_allclose(res.controls[t, 2, :3], ref.x, atol=1e-6)
    inside = np.all(np.abs(delta @ np.linalg.pinv(B).T) <= 5.0, axis=1)
    assert inside.any() and not inside.all()  # both cases met: the closed form and a bound
    np.testing.assert_allclose(
        res.controls[inside, 2, :3], (delta @ np.linalg.pinv(B).T)[inside], atol=1e-7
    )
    want1 = (S[1:, 1, :3] - S[:-1, 1, :3]) @ np.linalg.inv(np.array(THREE_STATE["B"])).T
    np.testing.assert_allclose(res.controls[:, 1, :3], want1, atol=1e-9)
    again = synthesize_controls(sc, S, qp=True)  # the QP for every model: the same inputs
    np.testing.assert_allclose(again.controls, res.controls, atol=1e-6)


def test_a_mixed_fleet_keeps_out_and_comes_home():
    """Zones and homes hold per pursuer's model: the fast three-state pursuer is home on time."""
    d = zoned(steps=8)
    d["pursuers"]["list"][1] = {
        "s0": [3.6, 0.5, 0.0],
        "dynamics": copy.deepcopy(THREE_STATE),
        "home": [5.5, 0.5],
        "return_by": 8,
        "home_tolerance": 0.01,
    }
    sc = pn.load_scenario(d)
    for strategy in ("greedy", "receding"):
        res = pn.solve(sc, strategy=strategy, horizon=3 if strategy == "receding" else None)
        assert res.success, res.violations
        assert np.abs(res.positions[-1, 1] - [5.5, 0.5]).max() <= 0.01 + 1e-9
        assert res.violations["keep_out"] <= 1e-9


def test_closed_loop_with_a_mixed_fleet():
    """An episode with a mixed fleet: feasible at every step on each pursuer's own model."""
    sc = pn.load_scenario(mixed_dict(steps=5))
    ep = EpisodeRunner(sc).run(0, mode="closed")
    pos = ep.positions
    assert pos.shape == (6, 3, 2)
    assert np.all(pos >= -2.0 - 1e-9) and np.all(pos <= 2.0 + 1e-9)
    step1 = np.abs(pos[1:, 1] - pos[:-1, 1]).max()  # the fast pursuer moves up to 0.3
    assert step1 <= 0.3 + 1e-9
    assert np.abs(pos[1:, 0] - pos[:-1, 0]).max() <= 0.1 + 1e-9


def _edit(change) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    d = mixed_dict()
    change(d)
    return d


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["pursuers"]["list"][1].update(s0=[0.0, 1.0]),
            "pursuers.list[1].s0: must have length 3 (the state dimension), not 2",
        ),
        (
            lambda d: d["pursuers"]["list"][1]["dynamics"].update(B=[[1.0, 0.0, 0.0]]),
            "pursuers.list[1].dynamics.B: must have 3 rows (the rows of A), not 1",
        ),
        (
            lambda d: d["pursuers"]["list"][1]["dynamics"].pop("position"),
            "pursuers.list[1].dynamics.position: is required when the state dimension (3) "
            "differs from the region's (2)",
        ),
        (
            lambda d: d["pursuers"]["list"][2]["dynamics"].update(u_lower=[0.5, 0.5]),
            "pursuers.list[2].dynamics.A: no input in [u_lower, u_upper] holds any position ",
        ),
        (
            lambda d: (
                d["pursuers"]["list"][2].update(s0=[1.0, 0.0, 0.0, 0.0], dynamics=DOUBLE),
                d["pursuers"]["list"][0].update(home=[0.0, 1.5]),
            ),
            "pursuers.list[0].home: needs a fleet without inertia",
        ),
        (
            lambda d: d["pursuers"]["list"][2]["dynamics"].update(u_upper=[1.0, -2.0]),
            "pursuers.list[2].dynamics.u_upper[1]: must not be below u_lower[1] (-2 < -1)",
        ),
        (
            lambda d: d.update(control={"weight": [[1.0, 0.0], [0.0, 1.0]]}),
            "control.weight: must be a number when pursuers have inputs of different sizes (2, 3)",
        ),
    ],
)
def test_per_pursuer_models_are_validated_with_their_paths(change, message):
    source = _edit(change)
    if message.endswith((" ", "inertia")):  # the rest of that message says more
        with pytest.raises(pn.ScenarioError, match="^" + re.escape(message)):
            pn.load_scenario(source)
    else:
        fails(source, message)


def test_an_unknown_key_in_a_pursuers_dynamics_is_named():
    d = mixed_dict()
    d["pursuers"]["list"][2]["dynamics"]["Q"] = [[1.0]]
    with pytest.raises(pn.ScenarioError, match=r"pursuers\.list\[2\]\.dynamics"):
        pn.load_scenario(d)


def test_the_same_model_written_per_pursuer_is_the_uniform_fleet():
    d = small_dict()
    d["pursuers"]["list"][1]["dynamics"] = {"B": [[0.1, 0.0], [0.0, 0.1]]}
    sc = pn.load_scenario(d)
    assert not sc.dynamics.mixed
    assert sc.dynamics == pn.load_scenario(small_dict()).dynamics


def with_inertia(steps: int = 12, **changes: Any) -> dict[str, Any]:
    """Two double integrators and a fast point mass chasing targets on [0, 4] x [0, 2]."""
    d = inertial(
        [0.0, 0.0],
        [4.0, 2.0],
        [[0.5, 1.0, 0.0, 0.0], [0.5, 0.4, 0.0, 0.0], [3.0, 1.0, 0.0, 0.0]],
        steps=steps,
        cells=16,
        **changes,
    )
    d["targets"]["list"][2]["w_mean"] = [-2.0, 0.0]
    d["pursuers"]["list"][2] = {
        "s0": [3.0, 1.0],
        "dynamics": {
            "A": np.eye(2).tolist(),
            "B": (0.2 * np.eye(2)).tolist(),
            "u_lower": [-1.0, -1.0],
            "u_upper": [1.0, 1.0],
            "position": None,
        },
    }
    return d


def test_the_padded_safe_window_plans_a_uniform_fleet_with_inertia_as_the_uniform_one(monkeypatch):
    """Double integrators given per pursuer (a MixedDynamics of identical models) go through
    the mixed paths of the braking tail, the braking plans and the starts: the same plan as
    the uniform fleet's with the same method (a tail: the mixed fleet has no box sets).
    Solved to a tight tolerance: at IPOPT's default the padded path's round-off (1e-16 in a
    held input) leads to other iterates, 1e-6 apart, and a few steps on to another local
    optimum (states 1.4 apart by step 12)."""
    import pursuit_nlp.planner as planner

    d = with_inertia()
    d["pursuers"]["list"][2] = {"s0": [3.0, 1.0, 0.0, 0.0]}
    d["planner"] = {"options": {"ipopt.tol": 1e-12}}
    sc = pn.load_scenario(d)
    twin = dataclasses.replace(sc, dynamics=MixedDynamics((sc.dynamics,) * 3), name="twin")
    monkeypatch.setattr(planner, "method", lambda safety, length: "tail")
    a = pn.solve(sc, solver="ipopt", strategy="receding", horizon=3)
    b = pn.solve(twin, solver="ipopt", strategy="receding", horizon=3)
    np.testing.assert_allclose(b.objective, a.objective, rtol=1e-8)
    np.testing.assert_allclose(b.states, a.states, atol=1e-8)
    assert a.feasible and b.feasible


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    v0=hs.tuples(hs.floats(-1.5, 1.5), hs.floats(-1.5, 1.5)),
    speed=hs.floats(0.05, 0.4),
    pull=hs.tuples(hs.floats(-4.0, 4.0), hs.floats(-3.0, 3.0)),
    zone=hs.booleans(),
)
def test_mixed_fleets_with_inertia_stay_safe(v0, speed, pull, zone):
    """Random start velocities, point-mass speeds and target drifts (pulling the pursuers
    against the walls), with or without a zone: every step feasible, and at every state
    each double integrator can still brake to rest inside Q (the closed form of full
    braking, axis by axis: not the package's braking LPs)."""
    d = with_inertia(steps=10)
    d["pursuers"]["list"][0]["s0"] = [0.5, 1.0, *v0]
    d["pursuers"]["list"][2]["dynamics"]["B"] = (speed * np.eye(2)).tolist()
    for tg in d["targets"]["list"]:
        tg["w_mean"] = list(pull)
    if zone:
        d["region"]["keep_out"] = [{"disc": {"center": [2.0, 1.0], "radius": 0.3}}]
    try:
        sc = pn.load_scenario(d)
    except pn.ScenarioError as exc:
        assert exc.path == "pursuers.list[0].s0"  # a start velocity that cannot brake in time
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert res.feasible, res.violations
    assert_every_state_can_stop(sc, res.states[:, :2], 0.2, 2.0)  # (dt and a of with_inertia)
    assert res.solved_by and set(res.solved_by) == {"ipopt"}  # with inertia, IPOPT alone


def test_p2_of_a_mixed_fleet_with_inertia_pins_each_models_inputs():
    """Both models have B of full column rank: P2's inputs are each pursuer's unique inputs,
    ``pinv(B_i) (s_t - A_i s_(t-1))`` on its own coordinates."""
    sc = pn.load_scenario(with_inertia(steps=6))
    res = pn.solve(sc)
    for i in range(3):
        md = sc.dynamics.model(i)
        s = res.states[:, i, : md.state_dim]
        want = (s[1:] - s[:-1] @ md.A.T) @ np.linalg.pinv(md.B).T
        np.testing.assert_allclose(res.controls[:, i, : md.input_dim], want, atol=1e-9)
        assert np.all(res.controls[:, i, md.input_dim :] == 0.0)


def test_the_figures_tell_a_mixed_fleets_models_apart():
    """One marker per model, the model's number in the legend; a uniform fleet as before."""
    from pursuit_nlp.plotting import pursuer_style

    sc = pn.load_scenario(mixed_dict())
    styles = [pursuer_style(sc, i) for i in range(3)]
    assert [m for m, _ in styles] == ["s", "^", "D"]
    assert [lab for _, lab in styles] == [
        "pursuer 1 (model 1)",
        "pursuer 2 (model 2)",
        "pursuer 3 (model 3)",
    ]
    uniform = pn.load_scenario(small_dict())
    assert pursuer_style(uniform, 1) == ("s", "pursuer 2")

"""Coming home (homes.py and the planner keeping it): every strategy and solver home on time
and inside the reach boxes computed here in closed form, the boxes' recursive feasibility,
random homes, the fallbacks, the closed loop, verify's ``home``, the figure and the errors."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from factories import put, small_dict, swarm, zoned
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from references import assert_sound

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL, step_violation
from pursuit_nlp.episodes import EpisodeRunner
from pursuit_nlp.fallbacks import Fallbacks
from pursuit_nlp.homes import homes_of
from pursuit_nlp.plots import plot_snapshot

#: One step of small_dict's pursuers moves at most this far along each axis (B = 0.1 I, |u| <= 1).
REACH = 0.1


def homed(steps: int = 8, **changes: Any) -> dict[str, Any]:
    """small_dict with both pursuers going home: pursuer 0 to (0.3, 0.7) by step 5 within
    0.01, pursuer 1 to (-0.5, -1.0) by the last step (the default) within 1e-3."""
    d = small_dict(steps=steps, **changes)
    d["pursuers"]["list"][0].update(home=[0.3, 0.7], return_by=5, home_tolerance=0.01)
    d["pursuers"]["list"][1].update(home=[-0.5, -1.0])
    return d


def reference_box(
    home: np.ndarray, return_by: int, tol: float, t: int
) -> tuple[np.ndarray, np.ndarray]:
    """Positions from which ``home`` is reachable within ``tol`` per axis by ``return_by``,
    at step ``t``: ``REACH`` per step and axis, ``tol`` more, for the steps left."""
    slack = REACH * max(return_by - t, 0) + tol
    return home - slack, home + slack


def home_gap(sc: pn.Scenario, positions: np.ndarray) -> float:
    """How far the positions ``(T+1, n, m)`` come outside the reference boxes, at any step."""
    worst = 0.0
    for i, p in enumerate(sc.pursuers):
        if p.home is None:
            continue
        back = sc.steps if p.return_by is None else p.return_by
        for t in range(positions.shape[0]):
            lo, hi = reference_box(np.asarray(p.home), back, p.home_tolerance, t)
            worst = max(
                worst, float(np.max(np.maximum(lo - positions[t, i], positions[t, i] - hi)))
            )
    return worst


# ---------------------------------------------------------------------------
# the planner: every strategy and solver


@pytest.mark.parametrize("solver", ["auto", "ipopt", "sqpmethod"])
@pytest.mark.parametrize(
    ("strategy", "horizon"), [("greedy", None), ("receding", 3), ("full", None)]
)
def test_every_strategy_and_solver_comes_home_on_time(
    strategy: str, horizon: int | None, solver: str
) -> None:
    sc = pn.load_scenario(homed())
    res = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    violations = assert_sound(sc, res)
    assert violations["home"] <= TOL
    P = res.positions
    # at home from return_by on, within the tolerance along each axis
    assert np.abs(P[5:, 0] - [0.3, 0.7]).max() <= 0.01 + TOL
    assert np.abs(P[8, 1] - [-0.5, -1.0]).max() <= 1e-3 + TOL
    assert home_gap(sc, P) <= TOL
    free = pn.solve(pn.load_scenario(small_dict(steps=8)), strategy=strategy, horizon=horizon)
    assert np.abs(free.positions[5, 0] - [0.3, 0.7]).max() > 0.05  # home is not on its way


def test_the_boxes_are_the_closed_form_and_inside_q() -> None:
    sc = pn.load_scenario(homed())
    homes = homes_of(sc)
    lo, hi = homes.bounds(np.arange(sc.steps + 1))
    for t in range(sc.steps + 1):
        ref_lo, ref_hi = reference_box(np.array([0.3, 0.7]), 5, 0.01, t)
        np.testing.assert_allclose(lo[t, 0], np.maximum(ref_lo, -2.0))
        np.testing.assert_allclose(hi[t, 0], np.minimum(ref_hi, 2.0))
        ref_lo, ref_hi = reference_box(np.array([-0.5, -1.0]), 8, 1e-3, t)
        np.testing.assert_allclose(lo[t, 1], np.maximum(ref_lo, -2.0))
        np.testing.assert_allclose(hi[t, 1], np.minimum(ref_hi, 2.0))


@settings(max_examples=200, deadline=None)
@given(
    home=hs.tuples(hs.floats(-2, 2), hs.floats(-2, 2)),
    back=hs.integers(1, 8),
    t=hs.integers(0, 9),
    where=hs.tuples(hs.floats(0, 1), hs.floats(0, 1)),
    tol=hs.floats(0, 0.2),
)
def test_every_point_of_a_box_can_reach_the_next_box(
    home: tuple[float, float], back: int, t: int, where: tuple[float, float], tol: float
) -> None:
    """Recursive feasibility: from any point of the box at step t (inside Q) one input in U
    reaches the box at t + 1 (inside Q), found here axis by axis in closed form."""
    d = small_dict(steps=10)
    d["pursuers"]["list"] = [{"s0": list(home), "home": list(home), "return_by": back}]
    d["pursuers"]["list"][0]["home_tolerance"] = tol
    sc = pn.load_scenario(d)
    homes = homes_of(sc)
    lo, hi = homes.bounds(t)
    p = lo[0] + np.asarray(where) * (hi[0] - lo[0])
    nlo, nhi = homes.bounds(t + 1)
    # the displacements that land in the next box, intersected with one step's reach
    step_lo, step_hi = np.maximum(nlo[0] - p, -REACH), np.minimum(nhi[0] - p, REACH)
    assert np.all(step_lo <= step_hi + 1e-12)
    u = np.clip((step_lo + step_hi) / 2 / REACH, -1.0, 1.0)
    s = p + REACH * u
    assert homes.violation(t + 1, s[None]) <= 1e-12
    assert sc.region.contains(s, tol=1e-12)


def random_homed(seed: int) -> dict[str, Any]:
    """Random starts, homes, return_by, tolerances and targets, feasible by construction: each
    home lies within return_by steps' reach of its start (and the two homes apart)."""
    rng = np.random.default_rng(seed)
    steps = int(rng.integers(3, 8))
    d = small_dict(steps=steps)
    d["pursuers"]["collision_radius"] = 0.1
    starts = [rng.uniform(-1.8, 1.8, 2), rng.uniform(-1.8, 1.8, 2)]
    while np.linalg.norm(starts[0] - starts[1]) < 0.3:
        starts[1] = rng.uniform(-1.8, 1.8, 2)
    pursuers = []
    for s0 in starts:
        back = int(rng.integers(1, steps + 1))
        reach = REACH * back * rng.uniform(0.2, 1.0)
        home = np.clip(s0 + rng.uniform(-reach, reach, 2), -2.0, 2.0)
        pursuers.append(
            {
                "s0": s0.tolist(),
                "home": home.tolist(),
                "return_by": back,
                "home_tolerance": float(rng.choice([0.0, 1e-3, 0.05])),
            }
        )
    if np.linalg.norm(np.subtract(pursuers[0]["home"], pursuers[1]["home"])) < 0.1:
        del pursuers[1]["home"], pursuers[1]["return_by"], pursuers[1]["home_tolerance"]
    d["pursuers"]["list"] = pursuers
    for target in d["targets"]["list"]:
        target["x0"] = rng.uniform(-1.5, 1.5, 2).tolist()
    return d


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=hs.integers(0, 2**31), strategy=hs.sampled_from(["greedy", "receding", "full"]))
def test_random_homes_are_reached_on_time(seed: int, strategy: str) -> None:
    sc = pn.load_scenario(random_homed(seed))
    horizon = min(3, sc.steps) if strategy == "receding" else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)  # a fallback is fine: it is checked
        res = pn.solve(sc, strategy=strategy, horizon=horizon)
    assert_sound(sc, res, converged=False)
    assert home_gap(sc, res.positions) <= TOL
    for i, p in enumerate(sc.pursuers):
        if p.home is not None:
            at_home = np.abs(res.positions[p.return_by :, i] - p.home).max()
            assert at_home <= p.home_tolerance + TOL


def test_a_position_map_that_picks_coordinates() -> None:
    """A third state coordinate the position leaves out: the boxes bound the two it picks."""
    d = homed()
    d["pursuers"]["dynamics"] = {
        "A": np.eye(3).tolist(),
        "B": (0.1 * np.eye(3)).tolist(),
        "u_lower": [-1.0, -1.0, -1.0],
        "u_upper": [1.0, 1.0, 1.0],
        "position": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
    }
    d["pursuers"]["list"][0]["s0"] = [0.0, 1.0, 5.0]
    d["pursuers"]["list"][1]["s0"] = [0.0, -1.0, -5.0]
    sc = pn.load_scenario(d)
    res = pn.solve(sc, strategy="greedy")
    assert_sound(sc, res)
    assert home_gap(sc, res.positions) <= TOL


# ---------------------------------------------------------------------------
# the NumPy checks, the fallbacks and the closed loop


def test_verify_names_a_pursuer_not_home_on_time() -> None:
    sc = pn.load_scenario(homed())
    res = pn.solve(sc, strategy="greedy")
    assert pn.verify(sc, res)["home"] <= TOL
    res.states[6, 0] = res.positions[6, 0] = [0.3, 0.8]  # 0.1 away at step 6, after return_by
    assert pn.verify(sc, res)["home"] == pytest.approx(0.09)
    plain = pn.load_scenario(small_dict())
    assert "home" not in pn.verify(plain, pn.solve(plain))


def test_a_step_out_of_reach_is_refused_and_repaired() -> None:
    """Holding still at step 3 leaves pursuer 0 out of reach of home (0.3 + 0.01 from it in
    x, two steps left): the fallbacks do not hold, they move it into the box."""
    sc = pn.load_scenario(homed())
    s = np.array([[0.0, 0.7], [0.0, -1.0]])  # at step 2: 0.3 away, 3 steps left
    hold = s.copy()
    assert step_violation(sc, s, hold, np.zeros((2, 2)), 3)["home"] == pytest.approx(0.09)
    name, s_new, u = Fallbacks(sc).step(s, [("iterate", hold, np.zeros((2, 2)))], hold, 3)
    assert name == "repair"
    assert step_violation(sc, s, s_new, u, 3)["home"] <= TOL
    assert s_new[0, 0] >= 0.09 - TOL


def test_the_closed_loop_comes_home() -> None:
    sc = pn.load_scenario(homed())
    ep = EpisodeRunner(sc).run(0, "closed")
    assert home_gap(sc, ep.positions) <= TOL
    assert np.abs(ep.positions[5:, 0] - [0.3, 0.7]).max() <= 0.01 + TOL


def test_paper_scenarios_have_no_homes(fig4: pn.Scenario) -> None:
    assert all(p.home is None for p in fig4.pursuers) and not homes_of(fig4)
    assert "home" not in pn.verify(fig4, pn.solve(fig4, strategy="greedy"))


def test_the_figure_marks_the_homes() -> None:
    sc = pn.load_scenario(homed())
    ax = plot_snapshot(pn.solve(sc), sc, 8)
    homes = [line for line in ax.lines if line.get_label() == "home"]
    assert len(homes) == 1
    np.testing.assert_allclose(
        np.c_[homes[0].get_xdata(), homes[0].get_ydata()], [[0.3, 0.7], [-0.5, -1.0]]
    )


# ---------------------------------------------------------------------------
# errors


def pursuer(**keys: Any) -> dict[str, Any]:
    """small_dict whose pursuer 1 has ``keys``."""
    d = small_dict(steps=8)
    d["pursuers"]["list"][1].update(keys)
    return d


@pytest.mark.parametrize(
    ("source", "message"),
    [
        (
            pursuer(home=[0.5, -1.0], return_by=4),
            r"pursuers.list\[1\].return_by: home is 0.5 away along x, at most 0.1 per step: "
            r"needs 5 steps, given 4$",
        ),
        (
            pursuer(home=[-1.0, 0.5]),
            r"pursuers.list\[1\].return_by: home is 1.5 away along y, at most 0.1 per step: "
            r"needs 15 steps, given 8 \(the run's steps\)",
        ),
        (
            pursuer(home=[0.0, -1.0], return_by=9),
            r"pursuers.list\[1\].return_by: must be at most steps \(8\), not 9",
        ),
        (
            pursuer(home=[0.0, -1.0], return_by=0),
            r"pursuers.list\[1\].return_by: must be at least 1, not 0",
        ),
        (pursuer(return_by=3), r"pursuers.list\[1\].return_by: needs a home"),
        (pursuer(home_tolerance=0.1), r"pursuers.list\[1\].home_tolerance: needs a home"),
        (
            pursuer(home=[0.0, -1.0], home_tolerance=-1),
            r"home_tolerance: must be at least 0, not -1",
        ),
        (
            pursuer(home=[3.0, -1.0]),
            r"pursuers.list\[1\].home: lies outside the region \(position 3, -1\)",
        ),
        (pursuer(home=[0.0]), r"pursuers.list\[1\].home: must have length 2"),
    ],
)
def test_home_errors(source: dict[str, Any], message: str) -> None:
    with pytest.raises(pn.ScenarioError, match=message):
        pn.load_scenario(source)


def test_a_home_in_a_zone_is_refused() -> None:
    d = zoned()
    d["pursuers"]["list"][0]["home"] = [2.0, 1.5]  # the disc's centre
    with pytest.raises(pn.ScenarioError, match=r"list\[0\].home: lies in region.keep_out\[0\]"):
        pn.load_scenario(d)


def test_two_homes_closer_than_the_collision_radius_are_refused() -> None:
    d = homed()
    d["pursuers"]["list"][1].update(home=[0.3, 0.6], return_by=None)
    del d["pursuers"]["list"][1]["return_by"]
    d["pursuers"]["list"][1]["s0"] = [0.3, 0.5]
    with pytest.raises(
        pn.ScenarioError,
        match=r"list\[1\].home: is 0.1 from pursuer 0's home, closer than collision_radius 0.2",
    ):
        pn.load_scenario(d)


@pytest.mark.parametrize(
    ("dynamics", "message"),
    [
        (
            {
                "A": [[1, 0, 0.1, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]],
                "B": [[0, 0], [0, 0], [0.1, 0], [0, 0.1]],
                "u_lower": [-1, -1],
                "u_upper": [1, 1],
                "position": [[1, 0, 0, 0], [0, 1, 0, 0]],
            },
            r"home: needs a single integrator \(pursuers.dynamics.A = I\)",
        ),
        (
            {
                "A": [[1, 0], [0, 1]],
                "B": [[0.1, 0, 0.05], [0, 0.1, 0.05]],
                "u_lower": [-1, -1, -1],
                "u_upper": [1, 1, 1],
            },
            r"home: needs each input to move one axis",
        ),
        (
            {
                "A": [[1, 0], [0, 1]],
                "B": [[0.1, 0.1, 0], [0, 0, 0.1]],  # x held still by u = (0.5, -0.5) only
                "u_lower": [0.5, -1, -1],
                "u_upper": [1, -0.5, 1],
            },
            r"home: needs inputs that can hold a pursuer still",
        ),
    ],
)
def test_homes_need_a_single_integrator(dynamics: dict[str, Any], message: str) -> None:
    d = put(small_dict(steps=8), "pursuers.dynamics", dynamics)
    if len(dynamics["A"]) == 4:
        for p in d["pursuers"]["list"]:
            p["s0"] = [*p["s0"], 0.0, 0.0]
    d["pursuers"]["list"][0]["home"] = [0.0, 0.9]
    with pytest.raises(pn.ScenarioError, match=message):
        pn.load_scenario(d)


def test_unreachable_along_an_axis_no_input_moves() -> None:
    d = pursuer(home=[0.0, -0.5])
    d["pursuers"]["dynamics"]["B"] = [[0.1, 0.0], [0.0, 0.0]]
    with pytest.raises(
        pn.ScenarioError,
        match=r"return_by: home is 0.5 away along y, at most 0 per step: can never get there",
    ):
        pn.load_scenario(d)


def test_a_fleet_of_patches_comes_home() -> None:
    """The patch window (narrow sensors) bounds its positions by the boxes too: pursuer 0
    (0.5 per step and axis) is 1.5 from home, due by step 4, within 1e-3."""
    d = swarm(n=9, steps=6, coverage="patches")
    d["pursuers"]["list"][0].update(home=[2.5, 1.0], return_by=4)
    sc = pn.load_scenario(d)
    with warnings.catch_warnings():
        # sqpmethod stops short on two of these steps (the box is tight): their fallbacks
        # are checked like every applied step
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert_sound(sc, res, converged=False)
    for t in range(sc.steps + 1):
        slack = 0.5 * max(4 - t, 0) + 1e-3
        assert np.abs(res.positions[t, 0] - [2.5, 1.0]).max() <= slack + TOL

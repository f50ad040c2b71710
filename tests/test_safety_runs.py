"""Fleets with inertia end to end: double integrators in a square, a rectangle and a 3-D
box, from rest and at speed, each strategy and solver, with targets pulling them out of Q;
random stable and marginally stable fleets (hypothesis); the README's examples; and the
figures of a result that left Q.  Every run is checked against the states re-simulated from
A, B and its controls, and, for double integrators, against full braking in closed form."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from factories import BOX, RECTANGLE, SQUARE, inertia_example, inertial
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from references import assert_every_state_can_stop, assert_safe, standing_still

import pursuit_nlp as pn
from pursuit_nlp.plotting import draw_region, new_axes

#: (lower, upper, starts at rest, starts at speed) of the three regions.
REGIONS = {
    "square": ([-2.0, -2.0], [2.0, 2.0], [[1.0, 0.0, 0, 0]], [[1.0, 0.0, 1.5, 0.5]]),
    "rectangle": (
        [0.0, 0.0],
        [6.0, 3.0],
        [[4.0, 1.0, 0, 0], [4.5, 2.0, 0, 0]],
        [[4.0, 1.0, 2.0, 0.5], [4.5, 2.0, 1.5, -0.5]],
    ),
    "box": (
        [0.0] * 3,
        [2.0] * 3,
        [[1.0, 1.0, 0.5, 0, 0, 0], [1.0, 1.0, 1.5, 0, 0, 0]],
        [[1.0, 1.0, 0.5, 1.0, 0.3, 0], [1.0, 1.0, 1.5, 1.0, -0.3, 0]],
    ),
}
PLANNERS = [
    (s, h, solver)
    for s, h in (("greedy", None), ("receding", 3), ("full", None))
    for solver in ("ipopt", "sqpmethod")
]


def _solve(sc: pn.Scenario, **kw) -> pn.RunResult:  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)  # sqpmethod stalls; safety must hold
        return pn.solve(sc, **kw)


@pytest.mark.parametrize(("strategy", "horizon", "solver"), PLANNERS)
@pytest.mark.parametrize("start", ["rest", "speed"])
@pytest.mark.parametrize("region", list(REGIONS))
def test_fleets_with_inertia_stay_in_the_region_apart_and_able_to_stop(
    region: str, start: str, strategy: str, horizon: int | None, solver: str
) -> None:
    lower, upper, rest, speed = REGIONS[region]
    sc = pn.load_scenario(inertial(lower, upper, rest if start == "rest" else speed))
    res = _solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    P = assert_safe(sc, res)
    assert_every_state_can_stop(sc, res.states, 0.2, 2.0)
    assert "none_feasible" not in res.fallback and res.feasible
    assert P[:, :, 0].max() > upper[0] - 0.5  # the targets did pull them to the wall


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
@pytest.mark.parametrize("which", [SQUARE, RECTANGLE, BOX], ids=["square", "rectangle", "box"])
def test_the_readme_examples_stay_inside_and_cover_more_than_standing_still(
    which: tuple, solver: str
) -> None:
    """The model of docs/scenario.md (dt = 0.1, |u| <= 1), 40 steps, greedy: where the
    planner without the braking guarantee left Q (a pursuer reached x = 3.83 at 2.3 and
    ended at 6.2), these fleets reach the wall and stay."""
    sc = pn.load_scenario(inertia_example(which))
    res = _solve(sc, solver=solver)
    P = assert_safe(sc, res)
    assert_every_state_can_stop(sc, res.states, 0.1, 1.0)
    assert P[:, :, 0].max() > sc.region.upper[0] - 0.05
    assert res.objective_total > standing_still(sc)


@pytest.mark.slow
@pytest.mark.parametrize(("strategy", "horizon"), [("receding", 10), ("full", None)])
@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
@pytest.mark.parametrize("which", [SQUARE, RECTANGLE, BOX], ids=["square", "rectangle", "box"])
def test_the_readme_examples_with_long_windows(
    which: tuple, solver: str, strategy: str, horizon: int | None
) -> None:
    sc = pn.load_scenario(inertia_example(which))
    res = _solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    assert_safe(sc, res)
    assert_every_state_can_stop(sc, res.states, 0.1, 1.0)


# ---------------------------------------------------------------------------
# Random fleets


def _model(kind: str, m: int, dt: float, a: float, c: float, turn: float) -> dict:
    """``pursuers.dynamics`` of a kind: a double integrator with drag ``c`` (marginally stable
    for ``c = 0``), a single integrator with drag (stable), a single integrator pushed away
    from the origin at rate ``3 c`` (unstable: where ``3 c x > a`` no input holds it, and
    beyond a little more nothing keeps it in Q), or a double integrator whose velocity
    turns by ``turn`` a step (marginally stable, the axes coupled)."""
    eye, zero = np.eye(m), np.zeros((m, m))
    if kind == "single":
        A, B, C = (1.0 - c * dt) * eye, dt * eye, eye
    elif kind == "unstable":
        A, B, C = (1.0 + 3.0 * c * dt) * eye, dt * eye, eye
    else:
        V = (1.0 - c * dt) * eye
        if kind == "turning":
            V = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        A = np.block([[eye, dt * eye], [zero, V]])
        B, C = np.vstack([0.5 * dt * dt * eye, dt * eye]), np.hstack([eye, zero])
    return {
        "A": A.tolist(),
        "B": B.tolist(),
        "u_lower": [-a] * m,
        "u_upper": [a] * m,
        "position": C.tolist(),
    }


@st.composite
def _fleets(draw: st.DrawFn) -> tuple[dict, str]:
    kind = draw(st.sampled_from(["double", "double", "single", "unstable", "turning"]))
    m = 2 if kind == "turning" else draw(st.sampled_from([1, 2]))
    dt, a = draw(st.floats(0.1, 0.3)), draw(st.floats(0.5, 3.0))
    c = 0.0 if kind == "double" and draw(st.booleans()) else draw(st.floats(0.0, 2.0))
    width = np.array([draw(st.floats(1.5, 4.0)) for _ in range(m)])
    n = draw(st.sampled_from([1, 2]))
    starts = []
    for _ in range(n):
        p = [draw(st.floats(0.1, 0.9)) * w for w in width]
        moving = kind in ("double", "turning")
        v = [draw(st.floats(-1.0, 1.0)) * a * dt * 5 for _ in range(m)] if moving else []
        starts.append(p + v)
    d = inertial([0.0] * m, width.tolist(), starts, steps=5, dt=dt, a=a, cells=8, radius=0.1)
    d["pursuers"]["dynamics"] = _model(kind, m, dt, a, c, draw(st.floats(0.05, 0.3)))
    d["planner"] = draw(
        st.sampled_from([{"strategy": "greedy"}, {"strategy": "receding", "horizon": 2}])
    )
    d["planner"]["solver"] = draw(st.sampled_from(["ipopt", "sqpmethod"]))
    return d, kind


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleet=_fleets())
def test_property_random_fleets_never_leave_the_region_or_collide(fleet: tuple[dict, str]) -> None:
    d, kind = fleet
    try:
        sc = pn.load_scenario(d)
    except pn.ScenarioError as exc:  # a start that cannot be kept safe, or pursuers too close
        assert exc.path.startswith("pursuers.list[") and exc.path.endswith("].s0")
        assume(False)
    res = _solve(sc)
    assert_safe(sc, res)
    if kind == "double" and d["pursuers"]["dynamics"]["A"][-1][-1] == 1.0:
        a, dt = d["pursuers"]["dynamics"]["u_upper"][0], d["pursuers"]["dynamics"]["B"][-1][-1]
        assert_every_state_can_stop(sc, res.states, dt, a)


@st.composite
def _edges(draw: st.DrawFn) -> tuple[dict, float, int]:
    """Pursuers on [0, 2] pushed outward, ``x+ = a x + b u``, ``|u| <= 2``: held only up to
    ``x = 2 b / (a - 1)`` (the edge, drawn), their targets drifting past it; or one such
    pursuer in a mixed fleet with a single integrator (the braking tail's path, not the
    box rows').  Also returns how many pursuers are pushed."""
    a, edge = draw(st.floats(1.02, 3.0)), draw(st.floats(0.3, 1.9))
    mixed = draw(st.booleans())
    pushed = 1 if mixed else draw(st.sampled_from([1, 2]))
    starts = [[draw(st.floats(0.05, 0.45)) * edge + 0.5 * edge * i] for i in range(pushed)]
    d = inertial([0.0], [2.0], starts + [[1.97]] * mixed, steps=20, cells=8, radius=0.02)
    for tg in d["targets"]["list"]:
        tg["w_mean"] = [0.5]
    model = {"A": [[a]], "B": [[edge * (a - 1) / 2]], "u_lower": [-2.0], "u_upper": [2.0]}
    d["pursuers"]["dynamics"] = {**model, "position": [[1.0]]}
    if mixed:
        d["pursuers"]["list"][0]["dynamics"] = model
        d["pursuers"]["dynamics"] = {
            "A": [[1.0]],
            "B": [[0.1]],
            "u_lower": [-1.0],
            "u_upper": [1.0],
        }
    d["planner"] = draw(
        st.sampled_from([{"strategy": "greedy"}, {"strategy": "receding", "horizon": 2}])
    )
    d["planner"]["solver"] = draw(st.sampled_from(["ipopt", "sqpmethod"]))
    return d, edge, pushed


@settings(max_examples=16, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=_edges())
def test_property_unstable_pursuers_drawn_to_their_edge_never_pass_it(
    case: tuple[dict, float, int],
) -> None:
    """Past the edge nothing can hold a pursuer again and it drifts out of Q, ever faster: a
    run may reach the edge, never pass it (the closed form, not the package's sets).  And
    most steps are the solver's, not the certificate followed for want of one that checks:
    a tail that ends at rest by the NLP's held input (at rest to its tolerance) had been
    refused at every step, and so had IPOPT's steps onto the box rows' edge (1e-8 past
    them, its relaxed bounds), the pursuer left standing short of the edge."""
    d, edge, pushed = case
    try:
        sc = pn.load_scenario(d)
    except pn.ScenarioError as exc:  # pursuers too close at the start
        assert re.match(r"pursuers\.list\[\d\]\.s0", exc.path)
        assume(False)
    res = _solve(sc)
    P = assert_safe(sc, res)
    assert P[:, :pushed].max() <= edge * (1 + 1e-12)
    assert "none_feasible" not in res.fallback
    assert res.fallback.count("previous_plan") <= len(res.fallback) // 2, res.fallback


# ---------------------------------------------------------------------------
# Figures of a result that left Q


def test_a_figure_widens_its_limits_to_show_positions_outside_the_region() -> None:
    sc = pn.load_scenario(inertia_example(SQUARE))
    inside, outside = np.array([[1.0, 1.0], [3.0, 2.0]]), np.array([[1.0, 1.0], [6.2, 2.0]])
    ax = new_axes(None)
    draw_region(ax, sc, inside)
    assert ax.get_xlim() == pytest.approx((-0.16, 4.16)) and ax.get_ylim() == pytest.approx(
        (-0.16, 4.16)
    )
    ax = new_axes(None)
    draw_region(ax, sc, outside)
    assert ax.get_xlim()[1] > 6.2 and ax.get_xlim()[0] < 0.0

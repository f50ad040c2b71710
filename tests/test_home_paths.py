"""Ways home around keep-out zones (home_paths.py, and the planner keeping them): the
lattice search against scipy's shortest paths, certified positions that really get home
(followed step by step and checked here), joint plans that keep every constraint, the
planner home on time in every closed-loop episode, and the refusal of a start whose way
home around the zones is too long."""

from __future__ import annotations

import itertools
import warnings
from typing import Any

import numpy as np
import pytest
from factories import SCENARIOS, small_dict
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL
from pursuit_nlp.episodes import EpisodeRunner
from pursuit_nlp.fallbacks import Fallbacks
from pursuit_nlp.home_paths import HomePaths
from pursuit_nlp.homes import homes_of
from pursuit_nlp.zones import signed_distance


def walled(return_by: int = 40, **changes: Any) -> dict[str, Any]:
    """small_dict with a wall (a box zone) between pursuer 0 and its home, and both
    pursuers homed (B = 0.1 I: 0.1 per step along each axis): the straight way is 20 steps,
    the way around the wall nearly twice that."""
    d = small_dict(steps=40, grid={"cells": [12, 12]}, **changes)
    d["region"]["keep_out"] = [
        {"box": {"lower": [-0.2, -1.5], "upper": [0.2, 1.5]}, "margin": 0.05}
    ]
    d["pursuers"]["list"] = [
        {"s0": [-1.0, 0.0], "home": [1.0, 0.0], "return_by": return_by, "home_tolerance": 0.05},
        {"s0": [1.0, -1.8], "home": [1.5, -1.8], "home_tolerance": 0.05},
    ]
    return d


def _clear(sc: pn.Scenario, p: np.ndarray) -> bool:
    return all(float(signed_distance(z, p)) >= z.margin - 1e-9 for z in sc.region.keep_out)


def test_the_lattice_search_is_scipys_shortest_paths():
    """Each node's steps home equal scipy's unweighted shortest paths on the graph of the
    free nodes with the moves of one step (any axes at once), from the nodes within the
    tolerance of home (0 steps) and those one step from a clear point within it (1 step;
    two virtual nodes stand for them, so every count is one more)."""
    sc = pn.load_scenario(walled())
    H = homes_of(sc)
    paths = H.paths
    dist = paths._dist[0]
    nodes = paths._nodes(0)
    home, tol = H.home[0], H.tolerance[0]
    free = np.array([_clear(sc, x) for x in nodes.reshape(-1, 2)]).reshape(dist.shape)
    there = free & np.all(np.abs(nodes - home) <= tol + 1e-12, axis=-1)
    lo, hi = np.maximum(home - tol, nodes + H.lo[0]), np.minimum(home + tol, nodes + H.hi[0])
    landing = np.clip(home, lo, hi)
    lands = free & np.all(lo <= hi, axis=-1)
    lands &= np.array([_clear(sc, x) for x in landing.reshape(-1, 2)]).reshape(dist.shape)
    index = -np.ones(dist.shape, dtype=int)
    index[free] = np.arange(free.sum())
    source, via = int(free.sum()), int(free.sum()) + 1
    rows, cols = [], []
    for a, b in zip(*np.nonzero(free), strict=True):
        for da, db in itertools.product((-1, 0, 1), repeat=2):
            u, v = a + da, b + db
            if (da or db) and 0 <= u < free.shape[0] and 0 <= v < free.shape[1] and free[u, v]:
                rows.append(index[a, b])
                cols.append(index[u, v])
        if there[a, b]:
            rows.append(source)
            cols.append(index[a, b])
        if lands[a, b]:
            rows.append(via)
            cols.append(index[a, b])
    rows.append(source)
    cols.append(via)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(via + 1,) * 2)
    ref = shortest_path(graph, unweighted=True, indices=source)[: free.sum()] - 1
    np.testing.assert_array_equal(dist[free], ref)
    assert np.all(np.isinf(dist[~free]))
    straight = np.maximum(np.ceil((np.abs(nodes[..., 0] - 1.0) - tol) / 0.1 - 1e-9), 0)
    assert np.any(dist[free] > straight[free])  # the wall makes detours


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    zones=hs.lists(
        hs.tuples(hs.floats(-1.5, 1.5), hs.floats(-1.5, 1.5), hs.floats(0.1, 0.6)),
        min_size=1,
        max_size=3,
    ),
    home=hs.tuples(hs.floats(-1.9, 1.9), hs.floats(-1.9, 1.9)),
    start=hs.tuples(hs.floats(-1.9, 1.9), hs.floats(-1.9, 1.9)),
    tol=hs.floats(0.0, 0.1),
    steps=hs.integers(0, 40),
    bounds=hs.tuples(hs.floats(0.3, 1.5), hs.floats(0.3, 1.5)),
)
def test_a_certified_position_gets_home_by_its_steps(zones, home, start, tol, steps, bounds):
    """Random discs, homes and starts: wherever the certificate says a position can be home
    in ``k`` steps, following :meth:`step_home` gets it there within the tolerance in at
    most ``k`` steps, each move in the step box, each position in Q and clear of the zones."""
    d = small_dict()
    d["region"]["keep_out"] = [
        {"disc": {"center": [x, y], "radius": r}, "margin": 0.02} for x, y, r in zones
    ]
    sc = pn.load_scenario({**d, "pursuers": {**d["pursuers"], "list": [{"s0": [1.95, 1.95]}]}})
    home, start = np.array(home), np.array(start)
    if not (_clear(sc, home) and _clear(sc, start)):
        return
    lo, hi = -0.1 * np.array(bounds), 0.1 * np.array([1.0, 0.7])
    paths = HomePaths(home[None], np.array([tol]), lo[None], hi[None], sc.region)
    if not paths.certified(0, start, steps):
        return
    p = start
    for _ in range(steps):
        q = paths.step_home(0, p)
        move = q - p
        assert np.all(move >= lo - 1e-9) and np.all(move <= hi + 1e-9)
        assert sc.region.contains(q, tol=1e-9) and _clear(sc, q)
        p = q
    assert np.all(np.abs(p - home) <= tol + 1e-9)


def _check_plan(sc: pn.Scenario, plan: np.ndarray, step: int) -> None:
    """The joint plan from ``step`` keeps every constraint, checked here."""
    H = homes_of(sc)
    r = sc.collision_radius
    for t in range(1, plan.shape[0]):
        for i, j in itertools.combinations(range(sc.n_pursuers), 2):
            assert np.linalg.norm(plan[t, i] - plan[t, j]) >= r - 1e-9
        for k, i in enumerate(H.who):
            move = plan[t, i] - plan[t - 1, i]
            assert np.all(move >= H.lo[k] - 1e-9) and np.all(move <= H.hi[k] + 1e-9)
            assert sc.region.contains(plan[t, i], tol=1e-9) and _clear(sc, plan[t, i])
            if step + t >= H.return_by[k]:
                assert np.all(np.abs(plan[t, i] - H.home[k]) <= H.tolerance[k] + 1e-9)


#: Candidate starts and homes: a lattice over Q, 0.35 apart (jittered by at most 0.05 per
#: axis, two stay more than collision_radius apart).
_LATTICE = np.arange(-1.75, 1.76, 0.35)


@hs.composite
def _homed_fleet(draw: Any) -> tuple[float, list, list]:
    """A wall, and three starts and homes at distinct lattice points at least 0.4 from it:
    positions the reader accepts (drawn floats near 0 fell in the wall, most of the time),
    so the test reaches the joint plan."""
    wall = draw(hs.floats(-0.5, 0.5))
    outside = [
        (x, y)
        for x in _LATTICE
        for y in _LATTICE
        if np.hypot(max(abs(x - wall) - 0.2, 0.0), max(abs(y) - 1.2, 0.0)) >= 0.4
    ]
    picks = draw(
        hs.lists(hs.sampled_from(range(len(outside))), min_size=6, max_size=6, unique=True)
    )
    shift = hs.floats(-0.05, 0.05)
    points = [[outside[i][0] + draw(shift), outside[i][1] + draw(shift)] for i in picks]
    return wall, points[:3], points[3:]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleet=_homed_fleet())
def test_joint_plans_keep_every_constraint(fleet):
    """Three homed pursuers around a wall: a joint plan keeps the pursuers apart, out of the
    zone, in Q, within their step boxes, and home by their steps."""
    wall, starts, homes = fleet
    d = small_dict(steps=40, grid={"cells": [8, 8]})
    d["region"]["keep_out"] = [{"box": {"lower": [wall - 0.2, -1.2], "upper": [wall + 0.2, 1.2]}}]
    d["pursuers"]["list"] = [
        {"s0": s, "home": h, "home_tolerance": 0.02} for s, h in zip(starts, homes, strict=True)
    ]
    try:
        sc = pn.load_scenario(d)
    except pn.ScenarioError as e:
        # the one refusal left: a way home around the wall longer than the run (tested
        # elsewhere); any other would be the reader refusing a valid fleet
        assert "the way home needs" in str(e), e
        return
    plan = homes_of(sc).joint_plan(0, sc.initial_positions, sc.collision_radius)
    assert plan is not None  # a start the reader accepted has one
    _check_plan(sc, plan, 0)


def test_a_start_whose_way_around_the_zones_is_too_long_is_refused():
    """The boxes alone would accept it (2 units in 30 steps of 0.1), the wall does not."""
    with pytest.raises(
        pn.ScenarioError,
        match=r"^pursuers\.list\[0\]\.return_by: around region\.keep_out the way home needs "
        r"(\d+) steps \(moving 0\.1, 0\.1 per step along a lattice from home\), given 30$",
    ):
        pn.load_scenario(walled(return_by=30))
    assert pn.load_scenario(walled(return_by=40)).n_pursuers == 2


@pytest.mark.parametrize("strategy", ["greedy", "receding"])
def test_the_planner_takes_the_way_around_the_wall(strategy):
    sc = pn.load_scenario(walled())
    res = pn.solve(sc, strategy=strategy, horizon=3 if strategy == "receding" else None)
    assert res.feasible, res.violations
    assert np.abs(res.positions[40:, 0] - [1.0, 0.0]).max() <= 0.05 + 1e-9
    assert np.abs(res.positions[:, 0, 1]).max() >= 1.55  # it went around one end of the wall
    assert all(_clear(sc, p) for p in res.positions.reshape(-1, 2))


def test_search_and_rescue_closed_loop_episodes_all_come_home():
    """The shipped mission, closed loop: every pursuer home on time, never in a zone, and
    every step applied with a plan home (no step is applied without one)."""
    sc = pn.load_scenario(SCENARIOS / "search_and_rescue.yaml")
    runner = EpisodeRunner(sc)
    fallbacks = runner.stepper.fallbacks
    lost = []
    original = fallbacks.applied

    def applied(step: int, s: np.ndarray) -> None:
        original(step, s)
        if fallbacks._plan is None:
            lost.append(step)

    fallbacks.applied = applied  # type: ignore[method-assign]
    homes = np.array([p.home for p in sc.pursuers])
    for e in range(3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pn.SolverWarning)
            ep = runner.run(e, "closed")
        assert np.abs(ep.positions[-1] - homes).max() <= 0.05 + 1e-9
        P = ep.positions.reshape(-1, 2)
        assert (
            max(float(np.max(z.margin - signed_distance(z, P))) for z in sc.region.keep_out) <= TOL
        )
    assert lost == []


def _far_zone(zone: bool, return_by: int = 20) -> dict[str, Any]:
    """Pursuer 0 has to come 2.04 with a tolerance of 0.05 at 0.1 per step: exactly 20 steps;
    the zone, if any, is in a far corner, in nobody's way."""
    d = small_dict(steps=20, grid={"cells": [8, 8]})
    if zone:
        d["region"]["keep_out"] = [{"disc": {"center": [1.8, 1.8], "radius": 0.1}}]
    d["pursuers"]["list"] = [
        {"s0": [-1.0, 0.0], "home": [1.04, 0.0], "return_by": return_by, "home_tolerance": 0.05},
        {"s0": [0.0, -1.5]},
    ]
    return d


def test_a_zone_in_nobodys_way_changes_no_start_and_no_step_count():
    """Counted from the start's lattice (and the straight way when clear), the steps home
    are the boxes' own: a start at exactly the limit is accepted with or without a far zone,
    and one step short is refused by both."""
    for zone in (False, True):
        assert pn.load_scenario(_far_zone(zone)).n_pursuers == 2
        with pytest.raises(pn.ScenarioError, match=r"^pursuers\.list\[0\]\.return_by: "):
            pn.load_scenario(_far_zone(zone, return_by=19))
    sc = pn.load_scenario(_far_zone(True))
    paths = homes_of(sc).paths
    assert paths.steps_home(0, sc.initial_positions[0]) == 20


def test_a_home_reached_before_the_end_keeps_its_plan_to_the_end():
    """return_by before the run's end: past it the homed pursuer stays home, every step has
    a joint plan (no fallback is needed: the planner's steps are applied) and none is
    infeasible."""
    d = walled()
    d["pursuers"]["list"][1]["return_by"] = 10
    sc = pn.load_scenario(d)
    res = pn.solve(sc)
    assert res.feasible, res.violations
    assert "none_feasible" not in res.fallback
    assert res.fallback.count("way_home") <= 2  # (it was 30 of 40 when plans past return_by failed)
    assert np.abs(res.positions[10:, 1] - [1.5, -1.8]).max() <= 0.05 + 1e-9


def test_a_mixed_fleet_with_homes_and_a_scaled_position_map():
    """A pursuer without a home whose position map scales its state (not coordinates) beside
    a homed one: the homes' bounds apply to the homed pursuer only."""
    d = small_dict(steps=4, grid={"cells": [8, 8]})
    d["pursuers"]["list"] = [
        {"s0": [0.0, 1.0], "home": [0.0, 0.8]},
        {
            "s0": [0.0, -0.5],
            "dynamics": {"position": [[1.0, 0.0], [0.0, 2.0]], "B": [[0.1, 0.0], [0.0, 0.05]]},
        },
    ]
    sc = pn.load_scenario(d)
    for strategy in ("greedy", "receding"):
        res = pn.solve(sc, strategy=strategy, horizon=2 if strategy == "receding" else None)
        assert res.feasible, res.violations
        assert np.abs(res.positions[-1, 0] - [0.0, 0.8]).max() <= 1e-3 + 1e-9


def test_the_plan_kept_is_the_applied_steps_even_off_the_solvers_states():
    """A solver's states are within its tolerance of where its inputs lead; the plan home
    must be made (and kept) for where the step really leads (a plan of the solver's states
    was dropped as not the applied one, and with it the fallback of the next step: in 1 of
    100 search-and-rescue episodes, a collision)."""
    sc = pn.load_scenario(walled())
    fb = Fallbacks(sc)
    s0 = sc.initial_states
    fb.start(s0)
    u = np.array([[0.5, 0.5], [0.5, 0.0]])
    s1 = sc.dynamics.step(s0, u)
    off = s1 + 5e-8  # what a solver may return: within its tolerance of the real step
    assert fb.feasible(s0, off, u, 1)
    fb.applied(1, s1)  # the stepper applies the inputs' step
    assert fb._plan is not None and fb._plan[0] == 1
    np.testing.assert_array_equal(fb._plan[2][0], sc.dynamics.position(s1))


@pytest.mark.slow
def test_search_and_rescue_hundred_closed_loop_episodes_are_safe():
    """The shipped mission over 100 closed-loop episodes, re-checked here from the positions:
    every pursuer within its tolerance of home at the end, never inside a zone with its
    margin, never closer than the collision radius (a plan kept at the solver's states, not
    the applied ones, broke this in 1 of 100)."""
    sc = pn.load_scenario(SCENARIOS / "search_and_rescue.yaml")
    runner = EpisodeRunner(sc)
    homes = np.array([p.home for p in sc.pursuers])
    tols = np.array([p.home_tolerance for p in sc.pursuers])
    for e in range(100):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pn.SolverWarning)
            P = runner.run(e, "closed").positions
        assert np.all(np.abs(P[-1] - homes).max(axis=1) <= tols + 1e-9), e
        deepest = max(
            float(np.max(z.margin - signed_distance(z, P.reshape(-1, 2))))
            for z in sc.region.keep_out
        )
        assert deepest <= TOL, (e, deepest)  # (the package's tolerance: 1e-8 is a solver's)
        for i, j in itertools.combinations(range(sc.n_pursuers), 2):
            gap = np.linalg.norm(P[1:, i] - P[1:, j], axis=1).min()
            assert gap >= sc.collision_radius - 1e-6, (e, i, j)

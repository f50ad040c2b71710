"""Keep-out zones (zones.py, keep_out.py, and the planner keeping them): the geometry
against distances computed here from the file's numbers, every strategy and solver
keeping out, random zones, the weights of zones that block the view, and the errors."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from factories import ZONES, inertial, put, small_dict, three_dimensional, zoned
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from references import assert_sound

import pursuit_nlp as pn
from pursuit_nlp.beliefs import BeliefFilter
from pursuit_nlp.cli import main
from pursuit_nlp.constraints import TOL
from pursuit_nlp.fallbacks import Fallbacks
from pursuit_nlp.plotting import draw_zones, new_axes
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.zones import half_planes, references, signed_distance

# ---------------------------------------------------------------------------
# independent references: distances from the zone as written in the file


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = min(1.0, max(0.0, float(np.dot(p - a, b - a) / np.dot(b - a, b - a))))
    return float(np.linalg.norm(p - (a + t * (b - a))))


def reference_distance(zone: dict[str, Any], p: np.ndarray) -> float:
    """Signed distance of ``p`` to a zone given as in a scenario file (negative inside)."""
    p = np.asarray(p, dtype=float)
    if "disc" in zone:
        c = np.asarray(zone["disc"]["center"], dtype=float)
        return float(np.linalg.norm(p - c)) - zone["disc"]["radius"]
    if "box" in zone:
        lo, hi = (np.asarray(zone["box"][k], dtype=float) for k in ("lower", "upper"))
        q = np.abs(p - (lo + hi) / 2) - (hi - lo) / 2
        return float(np.linalg.norm(np.maximum(q, 0.0))) + min(float(q.max()), 0.0)
    v = [np.asarray(x, dtype=float) for x in zone["polygon"]]
    edges = list(zip(v, v[1:] + v[:1], strict=True))
    dist = min(_segment_distance(p, a, b) for a, b in edges)
    sides = [(b - a)[0] * (p - a)[1] - (b - a)[1] * (p - a)[0] for a, b in edges]
    inside = all(s >= 0 for s in sides) or all(s <= 0 for s in sides)
    return -dist if inside else dist


def worst_intrusion(zones: list[dict[str, Any]], positions: np.ndarray) -> float:
    """How far any position comes inside a zone grown by its margin (<= 0: none does)."""
    pts = np.asarray(positions).reshape(-1, 2)
    return max(z.get("margin", 0.0) - reference_distance(z, p) for z in zones for p in pts)


# ---------------------------------------------------------------------------
# geometry


def test_signed_distance_matches_the_reference_and_the_file_order() -> None:
    sc = pn.load_scenario(zoned())
    pts = np.random.default_rng(0).uniform([-1, -1], [7, 4], (400, 2))
    for raw, zone in zip(ZONES, sc.region.keep_out, strict=True):
        want = [reference_distance(raw, p) for p in pts]
        np.testing.assert_allclose(signed_distance(zone, pts), want, atol=1e-12)
    square = [[3, 0.5], [4, 0.5], [4, 1.5], [3, 1.5]]
    want = [reference_distance({"polygon": square}, p) for p in pts]
    for order in ([0, 1, 2, 3], [3, 2, 1, 0], [0, 2, 1, 3]):  # counter-clockwise, clockwise, any
        given = put(zoned(), "region.keep_out[2].polygon", [square[k] for k in order])
        zone = pn.load_scenario(given).region.keep_out[2]
        np.testing.assert_allclose(signed_distance(zone, pts), want, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=hs.integers(0, 2**31))
def test_half_planes_are_tight_at_the_reference_and_keep_out(seed: int) -> None:
    """``a . q - b`` is the reference's clearance; any point the rows hold keeps out."""
    rng = np.random.default_rng(seed)
    zones = pn.load_scenario(zoned()).region.keep_out
    refs = rng.uniform([-1, -1], [7, 4], (30, 2))
    a, b = half_planes(zones, refs)
    assert np.allclose(np.linalg.norm(a, axis=-1), 1.0)
    for k, zone in enumerate(zones):
        sd = signed_distance(zone, refs)
        out = sd > 1e-6
        np.testing.assert_allclose(
            (a[out, k] * refs[out]).sum(-1) - b[out, k], sd[out] - zone.margin, atol=1e-9
        )
        trial = rng.uniform([-1, -1], [7, 4], (500, 2))
        held = (trial @ a[:, k].T) >= b[:, k]  # (500, 30)
        clear = signed_distance(zone, trial)[:, None] >= zone.margin - 1e-9
        assert np.all(clear | ~held)


def test_references_fall_back_to_the_step_before() -> None:
    zones = pn.load_scenario(zoned()).region.keep_out
    current = np.array([[1.3, 1.5]])
    guess = np.array([[[1.4, 1.5]], [[2.0, 1.5]], [[1.45, 1.5]]])  # step 1 inside the disc
    refs = references(zones, guess, current)
    np.testing.assert_array_equal(refs[:, 0], [[1.4, 1.5], [1.4, 1.5], [1.45, 1.5]])


# ---------------------------------------------------------------------------
# the planner keeps out


@pytest.mark.parametrize("solver", ["auto", "ipopt", "sqpmethod"])
@pytest.mark.parametrize(
    ("strategy", "horizon"), [("greedy", None), ("receding", 3), ("full", None)]
)
def test_every_strategy_and_solver_keeps_out(
    strategy: str, horizon: int | None, solver: str
) -> None:
    sc = pn.load_scenario(zoned())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)  # a fallback is fine: it is checked
        res = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
    violations = assert_sound(sc, res, converged=False)
    assert "keep_out" in violations
    assert worst_intrusion(ZONES, res.positions) <= 1e-6
    free = pn.solve(pn.load_scenario(put(zoned(), "region.keep_out", [])), strategy="greedy")
    assert worst_intrusion(ZONES, free.positions) > 0.1  # the zones are in the way


def test_verify_names_a_position_inside_a_zone() -> None:
    sc = pn.load_scenario(zoned(steps=3))
    res = pn.solve(sc)
    res.states[2, 0] = res.positions[2, 0] = [2.0, 1.5]
    v = pn.verify(sc, res)
    assert v["keep_out"] == pytest.approx(0.55)


def test_the_repair_fallback_keeps_out() -> None:
    sc = pn.load_scenario(zoned())
    s = sc.initial_states
    target = s.copy()
    target[0] = [2.0, 1.5]  # the disc's centre
    fixed = Fallbacks(sc).least_motion(s, target)
    assert fixed is not None
    assert worst_intrusion(ZONES, fixed[0]) <= 1e-6
    assert np.linalg.norm(fixed[0][0] - s[0]) > 0.05  # it went towards the target


def test_paper_scenarios_have_no_zone_rows(fig4: pn.Scenario) -> None:
    sc = pn.load_scenario(zoned(steps=3))
    assert "keep_out" not in pn.verify(fig4, pn.solve(fig4, strategy="greedy"))
    assert fig4.region.keep_out == () and len(sc.region.keep_out) == 3


def random_zoned(seed: int) -> tuple[dict[str, Any], str, str]:
    """A scenario on [0, 6] x [0, 3] with 1-3 random zones, 2 pursuers started outside them
    and 2 targets, and a strategy and solver; from ``seed``."""
    rng = np.random.default_rng(seed)
    zones: list[dict[str, Any]] = []
    for _ in range(int(rng.integers(1, 4))):
        kind = rng.choice(["disc", "box", "polygon"])
        c = rng.uniform([0.5, 0.5], [5.5, 2.5])
        size = rng.uniform(0.2, 0.7)
        zone: dict[str, Any]
        if kind == "disc":
            zone = {"disc": {"center": c.tolist(), "radius": float(size)}}
        elif kind == "box":
            half = rng.uniform(0.1, size, 2)
            zone = {"box": {"lower": (c - half).tolist(), "upper": (c + half).tolist()}}
        else:
            angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 7))))
            if np.max(np.diff(np.r_[angles, angles[0] + 2 * np.pi])) > 0.9 * np.pi:
                angles = np.linspace(0, 2 * np.pi, 5, endpoint=False) + angles[0]
            pts = c + size * np.stack([np.cos(angles), np.sin(angles)], axis=1)
            zone = {
                "polygon": (pts if rng.random() < 0.5 else pts[::-1]).tolist()
            }  # either way round
        zone["margin"] = float(rng.choice([0.0, 0.05, 0.1]))
        zones.append(zone)
    starts: list[list[float]] = []
    while len(starts) < 2:
        p = rng.uniform([0.1, 0.1], [5.9, 2.9])
        if worst_intrusion(zones, p) < -1e-3 and all(np.linalg.norm(p - q) > 0.3 for q in starts):
            starts.append(p.tolist())
    d = small_dict(steps=5, grid={"cells": [18, 9]})
    d["region"] = {"lower": [0.0, 0.0], "upper": [6.0, 3.0], "keep_out": zones}
    d["pursuers"]["sensing"]["lambda"] = 1.0
    d["pursuers"]["list"] = [{"s0": s} for s in starts]
    d["targets"]["list"] = [
        {
            "x0": rng.uniform([0, 0], [6, 3]).tolist(),
            "w_mean": rng.uniform(-2, 2, 2).tolist(),
            "w_cov": [[1.0, 0.0], [0.0, 1.0]],
        }
        for _ in range(2)
    ]
    strategy = str(rng.choice(["greedy", "greedy", "receding"]))
    solver = str(rng.choice(["auto", "ipopt", "sqpmethod"]))
    return d, strategy, solver


def _check_random(seed: int) -> float:
    d, strategy, solver = random_zoned(seed)
    sc = pn.load_scenario(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(
            sc, strategy=strategy, solver=solver, horizon=3 if strategy == "receding" else None
        )
    assert_sound(sc, res, converged=False)
    worst = worst_intrusion(d["region"]["keep_out"], res.positions)
    assert worst <= 1e-6, (seed, worst)
    return worst


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=hs.integers(0, 2**31))
def test_random_zones_are_kept_out_of(seed: int) -> None:
    _check_random(seed)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=hs.integers(0, 2**31))
def test_random_zones_are_kept_out_of_many(seed: int) -> None:
    _check_random(seed)


# ---------------------------------------------------------------------------
# blocks_view


def test_blocks_view_zeroes_the_weights_of_the_nodes_inside() -> None:
    blind = put(zoned(), "region.keep_out[1].blocks_view", True)
    blind = put(blind, "region.keep_out[2].blocks_view", True)
    sc, seen = pn.load_scenario(blind), pn.load_scenario(zoned())
    quad = integration_grid(sc.region, sc.grid)
    hidden = np.array(
        [min(reference_distance(ZONES[k], p) for k in (1, 2)) <= 0 for p in quad.nodes]
    )
    assert 0 < hidden.sum() < hidden.size
    want = pn.coverage_weights(seen, quad)
    want[:, hidden] = 0.0
    np.testing.assert_array_equal(pn.coverage_weights(sc, quad), want)
    filt = BeliefFilter(sc)
    belief = filt.initial()
    expected = BeliefFilter(seen).weights(belief)
    expected[hidden] = 0.0
    np.testing.assert_array_equal(filt.weights(belief), expected)


# ---------------------------------------------------------------------------
# errors


def _zone(k: int, zone: Any) -> dict[str, Any]:
    return put(zoned(), f"region.keep_out[{k}]", zone)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            _zone(0, {"polygon": [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]}),
            r"^region\.keep_out\[0\]\.polygon: must be a convex polygon: a dent at the vertex \[1, 0\.5\]$",
        ),
        (
            _zone(0, {"polygon": [[0, 0], [2, 0]]}),
            r"^region\.keep_out\[0\]\.polygon: must be a list of at least 3 vertices \[x, y\], not 2 vertices$",
        ),
        (
            _zone(0, {"polygon": [[0, 0], [1, 0], [2, 0]]}),
            r"^region\.keep_out\[0\]\.polygon: must be a convex polygon: three vertices on a line",
        ),
        (
            _zone(0, {"polygon": [[0, 0], [2, 0], [2, 2], [0, 2], [1, 1.9]]}),
            r"^region\.keep_out\[0\]\.polygon: must be a convex polygon: a dent at the vertex \[1, 1\.9\]$",
        ),
        (
            _zone(0, {"polygon": [[0, 0, 0], [1, 0, 0], [0, 1, 0]]}),
            r"^region\.keep_out\[0\]\.polygon: must be 3 x 2 \(a vertex is \[x, y\]\), not 3 x 3$",
        ),
        (
            put(three_dimensional(), "region.keep_out", [{"polygon": [[0, 0], [1, 0], [0, 1]]}]),
            r"^region\.keep_out\[0\]\.polygon: is for 2-D regions only \(this one has dimension 3\)$",
        ),
        (
            _zone(0, {"disc": {"center": [2, 1.5], "radius": -0.5}}),
            r"^region\.keep_out\[0\]\.disc\.radius: must be at least 0, not -0\.5$",
        ),
        (
            _zone(0, {"disc": {"center": [2, 1.5, 0], "radius": 0.5}}),
            r"^region\.keep_out\[0\]\.disc\.center: must have length 2 \(the region's dimension\), not 3$",
        ),
        (
            _zone(0, {"disc": {"center": [2, 1.5], "radius": 0.5}, "margin": -0.1}),
            r"^region\.keep_out\[0\]\.margin: must be at least 0, not -0\.1$",
        ),
        (
            _zone(1, {"box": {"lower": [4.0, 0.0], "upper": [4.5, 0.0]}}),
            r"^region\.keep_out\[1\]\.box\.upper\[1\]: must exceed region\.keep_out\[1\]\.box\.lower\[1\] \(0 <= 0\)$",
        ),
        (
            _zone(1, {"box": {"lower": [4.0], "upper": [4.5]}}),
            r"^region\.keep_out\[1\]\.box\.lower: must have length 2",
        ),
        (_zone(1, {"cone": {}}), r"^region\.keep_out\[1\]\.cone: unknown key"),
        (
            _zone(1, {"margin": 0.1}),
            r"^region\.keep_out\[1\]: must give exactly one of disc, box or polygon, not none$",
        ),
        (
            _zone(1, {**ZONES[0], **ZONES[1]}),
            r"^region\.keep_out\[1\]: must give exactly one of disc, box or polygon, not disc and box$",
        ),
        (
            _zone(1, {**ZONES[1], "blocks_view": "yes"}),
            r"^region\.keep_out\[1\]\.blocks_view: must be true or false, not a string$",
        ),
        (
            put(zoned(), "region.keep_out", {"disc": {}}),
            r"^region\.keep_out: must be a list of zones, not a mapping$",
        ),
        (
            put(zoned(), "pursuers.list[1].s0", [4.2, 0.5]),
            r"^pursuers\.list\[1\]\.s0: starts inside region\.keep_out\[1\] \(position 4\.2, 0\.5\)$",
        ),
        (
            put(zoned(), "pursuers.list[0].s0", [2.53, 1.5]),
            r"^pursuers\.list\[0\]\.s0: starts 0\.03 from \(closer than its margin 0\.05\) region\.keep_out\[0\]",
        ),
    ],
)
def test_bad_zones_are_scenario_errors(data: dict[str, Any], message: str) -> None:
    with pytest.raises(pn.ScenarioError, match=message) as info:
        pn.load_scenario(data)
    assert "\n" not in str(info.value)


def _chase(zones: list[dict[str, Any]], steps: int = 20, **planner: Any) -> dict[str, Any]:
    """Two double integrators (0.2 s steps, accelerations up to 2) chasing targets that drift
    east through ``zones`` on [0, 4] x [0, 2]: coverage pulls them towards the zones."""
    d = inertial(
        [0.0, 0.0],
        [4.0, 2.0],
        [[0.5, 1.0, 0.0, 0.0], [0.5, 0.4, 0.0, 0.0]],
        steps,
        cells=16,
        **planner,
    )
    d["region"]["keep_out"] = zones
    return d


#: A disc in the targets' way and a box behind it.
CHASE_ZONES = [
    {"disc": {"center": [2.0, 1.0], "radius": 0.4}, "margin": 0.05},
    {"box": {"lower": [3.0, 0.0], "upper": [3.3, 0.6]}},
]


def _clear_everywhere(sc: pn.Scenario, positions: np.ndarray) -> float:
    """The largest incursion of ``positions`` into a zone grown by its margin (checked here)."""
    p = positions.reshape(-1, positions.shape[-1])
    return max(float(np.max(z.margin - signed_distance(z, p))) for z in sc.region.keep_out)


@pytest.mark.parametrize(
    ("strategy", "solver"),
    [("greedy", "auto"), ("greedy", "sqpmethod"), ("receding", "ipopt"), ("receding", "sqpmethod")],
)
def test_a_fleet_with_inertia_keeps_out_of_the_zones(strategy: str, solver: str) -> None:
    """Pursuers with inertia chasing targets through the zones brake and steer in time: no
    position ever inside a zone (with its margin), and every step feasible."""
    sc = pn.load_scenario(_chase(CHASE_ZONES))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(
            sc, strategy=strategy, horizon=4 if strategy == "receding" else None, solver=solver
        )
    assert res.feasible, res.violations
    assert _clear_everywhere(sc, res.positions) <= TOL
    # the zones are in the way: without them the pursuers go where the zones are
    free = pn.solve(
        pn.load_scenario(_chase([])),
        strategy=strategy,
        horizon=4 if strategy == "receding" else None,
        solver="ipopt",
    )
    assert _clear_everywhere(sc, free.positions) > 0.1


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    centre=hs.tuples(hs.floats(0.8, 3.2), hs.floats(0.3, 1.7)),
    radius=hs.floats(0.1, 0.5),
    box=hs.tuples(hs.floats(0.5, 3.5), hs.floats(0.0, 1.8), hs.floats(0.1, 0.6)),
    velocity=hs.tuples(hs.floats(-1.0, 1.0), hs.floats(-1.0, 1.0)),
    pull=hs.tuples(hs.floats(-3.0, 3.0), hs.floats(-2.0, 2.0)),
    solver=hs.sampled_from(["auto", "sqpmethod"]),
)
def test_random_zones_never_entered_by_a_fleet_with_inertia(
    centre, radius, box, velocity, pull, solver
):
    """Random zones, start velocities and target drifts: a scenario that is read (its starts
    can brake clear of the zones) is planned without a position inside a zone, ever."""
    zones = [
        {"disc": {"center": list(centre), "radius": radius}, "margin": 0.02},
        {"box": {"lower": [box[0], box[1]], "upper": [box[0] + box[2], box[1] + box[2]]}},
    ]
    d = _chase(zones, steps=10)
    d["pursuers"]["list"][0]["s0"] = [0.5, 1.0, *velocity]
    for tg in d["targets"]["list"]:
        tg["w_mean"] = list(pull)
    try:
        sc = pn.load_scenario(d)
    except pn.ScenarioError as exc:
        assert "s0" in exc.path or "keep_out" in exc.path
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc, solver=solver)
    assert res.feasible, res.violations
    assert _clear_everywhere(sc, res.positions) <= TOL


def test_a_start_that_cannot_brake_clear_of_a_zone_is_refused() -> None:
    """Heading east at 3 per unit time, 0.35 from a disc: braking as hard as U allows
    (2 per unit time squared) takes 2.25 units of way."""
    d = _chase([{"disc": {"center": [1.3, 1.0], "radius": 0.3}}])
    d["pursuers"]["list"][0]["s0"] = [0.5, 1.0, 3.0, 0.0]
    with pytest.raises(
        pn.ScenarioError,
        match=r"^pursuers\.list\[0\]\.s0: cannot be kept out of region\.keep_out\[0\]: braking as hard "
        r"as \[u_lower, u_upper\] allows, it comes [\d.]+ inside it \(with its margin\) at step \d+$",
    ):
        pn.load_scenario(d)


def test_the_command_line_prints_a_bad_zone_on_one_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import yaml

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(_zone(0, {"disc": {"center": [2, 1.5], "radius": -1}})))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "region.keep_out[0].disc.radius: must be at least 0" in err[0]


def test_the_zones_are_drawn() -> None:
    ax = new_axes(None)
    patches = draw_zones(ax, pn.load_scenario(zoned()))
    assert len(patches) == 3
    assert [p.get_label() for p in patches] == ["keep-out zone", "_nolegend_", "_nolegend_"]

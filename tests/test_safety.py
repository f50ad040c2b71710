"""What a model with inertia needs to stay safe (braking.py, box_sets.py, safety.py): rest
states, the braking horizon, the independent parts, the braking sets of boxes, and the
analysis kept on disk; each against a closed form or a brute-force reference."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from factories import (
    SQUARE,
    double_integrator,
    inertia_example,
    inertial,
    small_dict,
    three_dimensional,
)
from references import assert_safe, braking_reach

import pursuit_nlp as pn
from pursuit_nlp.box_sets import box_set, separated
from pursuit_nlp.braking import braking_steps, holds_everywhere, holds_in_region, rest_problem
from pursuit_nlp.linear_models import LinearModel, components, observable_rows, rest_equations
from pursuit_nlp.safety import analyse, cache_file, method, stored, terminal_slots


def _axis(dt: float = 0.1, a: float = 1.0, lower: float = 0.0, upper: float = 4.0) -> LinearModel:
    """One axis of a double integrator: state ``[x, v]``, ``|u| <= a``, ``x`` in the box."""
    return LinearModel(
        np.array([[1.0, dt], [0.0, 1.0]]),
        np.array([[0.5 * dt * dt], [dt]]),
        np.array([-a]),
        np.array([a]),
        np.array([[1.0, 0.0]]),
        np.array([lower]),
        np.array([upper]),
    )


def _stopping_steps(v: float, a: float, dt: float) -> int:
    """Steps full braking takes to stop from speed ``v``."""
    return math.ceil(v / (a * dt) - 1e-9)


# ---------------------------------------------------------------------------
# Rest states and the braking horizon


@pytest.mark.parametrize("blind", [5e-324, 1e-300, 1e-150, 1e-12])
def test_a_position_row_no_position_can_see_brakes_like_a_zero_row(blind: float) -> None:
    """A position entry that is nonzero but below any rank test (found by the mutation
    property test: it crashed the braking analysis) leaves its axis out, as a zero does."""
    d = double_integrator()
    zero, tiny = (np.array(d["pursuers"]["dynamics"]["position"], dtype=float) for _ in "ab")
    zero[0], tiny[0] = 0.0, 0.0
    tiny[0, 0] = blind
    A, B = (np.array(d["pursuers"]["dynamics"][k], dtype=float) for k in ("A", "B"))
    lo, hi = np.array(d["pursuers"]["dynamics"]["u_lower"]), d["pursuers"]["dynamics"]["u_upper"]
    box = (np.array(d["region"]["lower"]), np.array(d["region"]["upper"]))
    steps = [braking_steps(LinearModel(A, B, lo, np.array(hi), C, *box)) for C in (zero, tiny)]
    assert steps[0] == steps[1] > 0
    d["pursuers"]["dynamics"]["position"] = tiny.tolist()
    assert isinstance(pn.load_scenario(d), pn.Scenario)


def _pushed(a: float, b: float = 1.0, s0: float = 0.5) -> dict:
    """The 3-D box [0, 1] x [0, 2] x [0, 3] with one pursuer pushed along x away from the
    origin: ``x+ = a x + b u``, ``|u| <= 1`` (held at ``x`` by ``u = (1 - a) x / b``, so only
    where ``(a - 1) x <= b``), starting at ``x = s0``."""
    d = three_dimensional()
    d["pursuers"]["dynamics"]["A"] = np.diag([a, 1.0, 1.0]).tolist()
    d["pursuers"]["dynamics"]["B"] = np.diag([b, 1.0, 1.0]).tolist()
    d["pursuers"]["list"][0]["s0"] = [s0, 0.5, 0.5]
    return d


def test_an_unstable_model_that_can_hold_only_part_of_q_is_kept_there() -> None:
    """``x+ = 3.5 x + u`` holds only ``x <= 0.4`` of [0, 1]; its braking sets stop growing at
    once, which had read as "nothing needed": a start at 0.5 was accepted and its run left
    Q by 3.7.  Now the start is refused, and one at 0.2 is kept in Q while the target at
    x = 0.5 pulls it out."""
    with pytest.raises(pn.ScenarioError, match=r"^pursuers\.list\[0\]\.s0: cannot be kept inside"):
        pn.load_scenario(_pushed(3.5))
    sc = pn.load_scenario(_pushed(3.5, s0=0.2))
    model = LinearModel.of(sc.dynamics, sc.region.lower, sc.region.upper)
    assert not holds_in_region(model) and braking_steps(model) >= 1
    assert method(analyse(sc.dynamics, sc.region), 1) != "none"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    assert_safe(sc, res)  # (re-simulated, in U, in Q)
    assert res.positions[:, 0, 0].max() <= 0.4 + 1e-9  # (nowhere it cannot be held)


def test_box_rows_of_an_unstable_model_stop_short_of_where_it_can_be_held() -> None:
    """``x+ = a x + b u``, ``|u| <= 2`` on [0, 2] is held only up to ``x = 2 b / (a - 1)``
    (closed form); past it nothing holds it and it drifts out of Q.  The rows' largest ``x``
    is inside that edge by a margin far above the LPs' tolerance, and no more than about
    the inputs' shrink (1e-6 of U's width: 2e-6 of the edge).  Computed with U itself, 7 of
    these 20 edges were let past, by up to 9e-10 (the rows' rounding)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, edge = rng.uniform(1.05, 3.0), rng.uniform(0.3, 1.9)
        b = edge * (a - 1) / 2
        model = LinearModel(
            np.array([[a]]), np.array([[b]]), np.array([-2.0]), np.array([2.0]), np.eye(1),
            np.zeros(1), np.array([2.0]),
        )  # fmt: skip
        sets = box_set(model, braking_steps(model))
        rhs = sets.rhs(np.zeros((1, 1)), np.full((1, 1), 2.0))[0]
        up = sets.Gs[:, 0] > 1e-12
        reach = float((rhs[up] / sets.Gs[up, 0]).min())
        assert edge * (1 - 3e-6) <= reach <= edge * (1 - 1e-6), (a, edge, reach)


def test_a_model_that_rests_only_on_the_edge_of_u_keeps_its_box_rows() -> None:
    """A double integrator that can only push forwards (``0 <= u <= 1``) rests only with
    ``u = 0``, on U's edge: with U shrunk it cannot rest at all, so its rows are U's own (the
    one-step window keeps them) and still contain the states that can brake, not those that
    cannot."""
    dt = 0.1
    model = LinearModel(
        np.array([[1.0, dt], [0.0, 1.0]]), np.array([[dt * dt / 2], [dt]]), np.array([0.0]),
        np.array([1.0]), np.array([[1.0, 0.0]]), np.zeros(1), np.array([4.0]),
    )  # fmt: skip
    N = braking_steps(model)
    assert rest_problem(model.inner(1e-6)) is not None and rest_problem(model) is None
    sets = box_set(model, N)
    assert sets is not None
    rhs = sets.rhs(np.zeros((1, 1)), np.full((1, 1), 4.0))
    assert sets.inside(np.array([[2.0, -0.5]]), rhs)  # (brakes by pushing, stops at 0.75)
    assert not sets.inside(np.array([[2.0, 0.1]]), rhs)  # (can never stop)


def test_an_unstable_model_that_can_hold_all_of_q_needs_nothing() -> None:
    """``x+ = 1.5 x + u`` is held anywhere in [0, 1] (``|u| = 0.5 x <= 1``): no constraints."""
    sc = pn.load_scenario(_pushed(1.5))
    model = LinearModel.of(sc.dynamics, sc.region.lower, sc.region.upper)
    assert not holds_everywhere(model) and holds_in_region(model)
    assert braking_steps(model) == 0 and method(analyse(sc.dynamics, sc.region), 1) == "none"


def test_a_large_model_keeps_its_rank_and_is_kept_or_refused_not_crashed() -> None:
    """``A = diag(2^31, 1, 1)`` with ``C = I``: its powers' rows (up to 2^62) had hidden C's own
    below the rank's tolerance (rank 1, so its fleet was let leave Q): now a start at 0.5
    is refused.  With ``B = A`` too the braking plans live at 2^31's scale: a start is
    either kept in Q or refused in one line naming it (it had crashed the start check on
    its one pursuer, a ValueError of an empty minimum)."""
    assert len(observable_rows(np.diag([2.0**31, 1.0, 1.0]), np.eye(3))) == 3
    with pytest.raises(pn.ScenarioError, match=r"^pursuers\.list\[0\]\.s0: cannot be kept"):
        pn.load_scenario(_pushed(2.0**31))
    for s0 in (0.5, 0.2):
        try:
            sc = pn.load_scenario(_pushed(2.0**31, b=2.0**31, s0=s0))
        except pn.ScenarioError as exc:
            assert exc.path == "pursuers.list[0].s0"
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pn.SolverWarning)
            assert_safe(sc, pn.solve(sc))


def test_a_single_integrator_needs_nothing_and_no_lp() -> None:
    sc = pn.load_scenario(small_dict())
    model = LinearModel.of(sc.dynamics, sc.region.lower, sc.region.upper)
    assert holds_everywhere(model) and braking_steps(model) == 0
    safety = analyse(sc.dynamics, sc.region)
    assert (safety.steps, safety.boxes, safety.problem) == (0, None, None)
    assert method(safety, 1) == method(safety, 5) == "none"


@pytest.mark.parametrize(("dt", "a", "width"), [(0.1, 1.0, 4.0), (0.2, 2.0, 4.0), (0.1, 1.0, 6.0)])
def test_braking_horizon_is_the_stopping_time_of_the_fastest_state_that_can_stop(
    dt: float, a: float, width: float
) -> None:
    """The fastest state that can stop inside [0, w] starts at one wall heading for the
    other; N_b is the steps full braking takes it to stop (bisection on the closed form of
    :func:`braking_reach`; no case is near a step's boundary, so they agree exactly)."""
    lo, hi = 0.0, 10.0
    for _ in range(60):
        v = (lo + hi) / 2
        lo, hi = (v, hi) if braking_reach(0.0, v, a, dt) <= width else (lo, v)
    assert braking_steps(_axis(dt, a, 0.0, width)) == _stopping_steps(lo, a, dt)


def test_drag_shortens_the_braking_horizon() -> None:
    plain = _axis()
    drag = LinearModel(np.array([[1.0, 0.1], [0.0, 0.8]]), *list(vars(plain).values())[1:])
    assert 0 < braking_steps(drag) < braking_steps(plain)


@pytest.mark.parametrize(
    ("A", "B", "lo_u", "hi_u", "lower", "upper", "drift"),
    [
        # an unstable axis the inputs are too weak to hold: rest needs |x| <= 0.5
        ([[1.1]], [[0.05]], [-1.0], [1.0], [1.0], [2.0], 0.05),
        # a constant push: 0 is not in B U
        ([[1.0]], [[0.1]], [0.5], [1.0], [-2.0], [2.0], 0.05),
        # a rotation about the origin, Q far from it
        (
            [[0.995, -0.0998], [0.0998, 0.995]],
            [[0.1, 0.0], [0.0, 0.1]],
            [-1.0] * 2,
            [1.0] * 2,
            [3.0] * 2,
            [4.0] * 2,
            None,
        ),
    ],
    ids=["unstable", "push", "rotation"],
)
def test_a_model_that_cannot_hold_a_pursuer_at_rest_says_so(
    A, B, lo_u, hi_u, lower, upper, drift
) -> None:  # type: ignore[no-untyped-def]
    model = LinearModel(
        *(np.array(x, dtype=float) for x in (A, B, lo_u, hi_u, np.eye(len(A)), lower, upper))
    )
    why = rest_problem(model)
    assert why is not None and why.startswith("no input in [u_lower, u_upper] holds any position")
    if drift is not None:  # the least drift per step, by hand
        assert f"the least drift per step is {drift:.3g}" in why


def test_rest_equations_of_an_observable_model_are_plain_and_hide_an_unseen_clock() -> None:
    axis = _axis()
    E = rest_equations(axis.A, axis.B, axis.C)
    np.testing.assert_array_equal(E, np.hstack([axis.A - np.eye(2), axis.B]))
    # a clock the position never sees drifts freely: only the position's row remains
    clock = np.array([[1.0, 0.0], [0.0, 1.0]])
    E = rest_equations(clock, np.array([[0.1], [0.0]]), np.array([[1.0, 0.0]]))
    assert E.shape[0] == 1 and abs(E[0, 1]) < 1e-12


def test_components_split_a_double_integrator_by_axis_and_keep_a_rotation_whole() -> None:
    sc = pn.load_scenario(inertia_example(SQUARE))
    parts = components(sc.dynamics.A, sc.dynamics.B, sc.dynamics.C)
    assert sorted(p[0] for p in parts) == [[0, 2], [1, 3]]
    assert sorted(p[2] for p in parts) == [[0], [1]]
    R = np.array([[0.995, -0.0998], [0.0998, 0.995]])
    assert len(components(R, 0.1 * np.eye(2), np.eye(2))) == 1


# ---------------------------------------------------------------------------
# Braking sets of boxes


@pytest.fixture(scope="module")
def square() -> tuple[pn.Scenario, object]:
    sc = pn.load_scenario(inertia_example(SQUARE))
    return sc, analyse(sc.dynamics, sc.region)


def test_the_square_gets_box_rows_and_its_windows_use_them(square) -> None:  # type: ignore[no-untyped-def]
    _, safety = square
    assert safety.steps == 29 and safety.boxes is not None
    assert method(safety, 1) == method(safety, 10) == "terminal"
    assert terminal_slots(safety, 1) < terminal_slots(safety, 10) == safety.boxes.state_rows.size


def test_box_rows_agree_with_the_closed_form_of_braking(square) -> None:  # type: ignore[no-untyped-def]
    """For random states and boxes on one axis: inside the rows implies that full braking
    turns back inside the box (the rows are an inner approximation), and a state that turns
    back 1e-3 inside it within N_b - 2 steps is inside the rows."""
    _, safety = square
    sets = safety.boxes
    rng = np.random.default_rng(0)
    dt, a, agree = 0.1, 1.0, 0
    for _ in range(3000):
        low, up = np.sort(rng.uniform(0.0, 4.0, 2))
        x, v = rng.uniform(-0.5, 4.5), rng.uniform(-3.0, 3.0)
        s = np.array([[x, 2.0, v, 0.0]])
        rhs = sets.rhs(np.array([[low, 0.0]]), np.array([[up, 4.0]]))
        inside = sets.inside(s, rhs)
        stop = braking_reach(x, v, a, dt)
        steps = _stopping_steps(abs(v), a, dt)
        if inside:
            assert low - 1e-6 <= x <= up + 1e-6 and low - 1e-6 <= stop <= up + 1e-6
            assert steps <= safety.steps
        if min(x, stop) >= low + 1e-3 and max(x, stop) <= up - 1e-3 and steps < safety.steps - 1:
            assert inside, (x, v, low, up)
        agree += inside
    assert agree > 300  # the test saw both sides


def test_boxes_found_for_states_certify_them_and_are_apart(square) -> None:  # type: ignore[no-untyped-def]
    _, safety = square
    sets = safety.boxes
    S = np.array([[1.0, 1.0, 0.5, 0.0], [3.0, 1.0, -0.5, 0.0], [2.0, 3.0, 0.0, 1.0]])
    lo, hi = sets.boxes(S, 0.3)
    assert separated(lo, hi, 0.3) and sets.certifies(S, lo, hi, 0.3)
    for i, s in enumerate(S):  # each can stop inside its box
        for k in range(2):
            assert lo[i, k] <= braking_reach(s[k], s[2 + k], 1.0, 0.1) <= hi[i, k]
    # head-on at speed, 0.4 apart: their braking ranges overlap, no boxes
    assert sets.boxes(np.array([[1.8, 2.0, 1.0, 0.0], [2.2, 2.0, -1.0, 0.0]]), 0.2) is None


def test_a_window_from_a_state_inside_keeps_feasible_rows(square) -> None:  # type: ignore[no-untyped-def]
    """The rows handed to the solver (boxes shrunk as far as the state allows, up to the
    margin) keep the current state inside: the solve from it is feasible."""
    _, safety = square
    sets = safety.boxes
    lo, hi = np.array([[0.0, 0.0]]), np.array([[4.0, 4.0]])
    for s in ([[2.0, 2.0, 0.0, 0.0]], [[3.9, 2.0, 0.4, 0.0]], [[4.0, 4.0, 0.0, 0.0]]):
        S = np.array(s)
        if sets.inside(S, sets.rhs(lo, hi)):
            assert sets.inside(S, sets.shrunk(S, lo, hi))


# ---------------------------------------------------------------------------
# The analysis on disk


def test_the_analysis_is_kept_on_disk_and_read_back(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("PURSUIT_NLP_CACHE", str(tmp_path))
    sc = pn.load_scenario(inertial([0.0, 0.0], [3.0, 3.0], [[1.0, 1.0, 0.0, 0.0]], a=1.5))
    path = cache_file(sc.dynamics, sc.region)
    assert path.parent == tmp_path and path.exists()
    kept, fresh = stored(sc.dynamics, sc.region), analyse(sc.dynamics, sc.region)
    assert kept is not None and kept.steps == fresh.steps > 0
    np.testing.assert_array_equal(kept.boxes.Gs, fresh.boxes.Gs)
    np.testing.assert_array_equal(kept.boxes.g, fresh.boxes.g)
    path.write_bytes(b"not an npz file")
    assert stored(sc.dynamics, sc.region) is None  # a damaged file is computed again

"""The fleet's section and its start checks (fleet.py, starts.py): pursuers with inertia
must start where they can still stop inside Q and apart, and a model must be able to hold
a pursuer at rest somewhere in Q; every refusal names its field and says why."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
from factories import SQUARE, inertia_example, inertial, put, small_dict
from references import braking_reach, fails, resimulated

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL
from pursuit_nlp.loading import with_pursuers
from pursuit_nlp.plans import plan_violation
from pursuit_nlp.scenario import Pursuer
from pursuit_nlp.starts import initial_plan


def _assert_flies_safely(sc: pn.Scenario, plan, held: int = 100) -> None:
    """``plan`` flown from the starts, re-simulated here one row at a time with its held
    input ``held`` steps more: its inputs in U, every position in Q, every two pursuers
    ``collision_radius`` apart, and at rest at the end (not the package's ``plan_violation``)."""
    controls = plan.padded(len(plan.inputs) + held)
    dyn = sc.dynamics
    assert np.all(controls >= dyn.u_lower - TOL) and np.all(controls <= dyn.u_upper + TOL)
    S = resimulated(sc, controls)
    P = S @ np.asarray(dyn.C).T
    assert np.all(sc.region.lower - TOL <= P) and np.all(sc.region.upper + TOL >= P)
    for i, j in itertools.combinations(range(sc.n_pursuers), 2):
        assert np.linalg.norm(P[:, i] - P[:, j], axis=-1).min() >= sc.collision_radius - TOL
    np.testing.assert_allclose(S[-1, :, sc.dim :], 0.0, atol=1e-9)  # (velocities: stopped)


def test_a_start_too_fast_to_stop_is_refused_by_how_far_it_overshoots() -> None:
    """At x = 3.83 with vx = 2.3 on [0, 4] (|a| <= 1, dt = 0.1) the least any braking can
    overshoot is where full braking turns it back, beyond x = 4."""
    d = put(inertia_example(SQUARE), "pursuers.list[0].s0", [3.83, 2.0, 2.3, 0.0])
    with pytest.raises(pn.ScenarioError) as info:
        pn.load_scenario(d)
    assert info.value.path == "pursuers.list[0].s0"
    text = str(info.value)
    assert text.startswith(
        "pursuers.list[0].s0: cannot be kept inside the region: braking as hard as "
        "[u_lower, u_upper] allows, it still leaves the region by "
    )
    shown = float(re.search(r"by ([0-9.e+-]+) before", text).group(1))
    assert shown == pytest.approx(braking_reach(3.83, 2.3, 1.0, 0.1) - 4.0, abs=5e-3)  # (3 digits)


def test_a_start_heading_for_the_wall_that_can_still_stop_is_accepted() -> None:
    x = 3.0
    v = 0.99 * np.sqrt(2 * (4.0 - x))  # a little under the speed that stops at the wall
    assert braking_reach(x, v, 1.0, 0.1) < 4.0
    sc = pn.load_scenario(put(inertia_example(SQUARE), "pursuers.list[0].s0", [x, 2.0, v, 0.0]))
    plan = initial_plan(sc, sc.initial_states)
    assert plan_violation(sc, sc.initial_states, plan, 100) <= 1e-6
    _assert_flies_safely(sc, plan)


def _pair(gap: float, speed: float) -> dict:
    """Two double integrators on the middle line of [0, 4]^2, ``gap`` apart, closing at
    ``speed`` each (|a| <= 1, dt = 0.1, collision radius 0.2)."""
    starts = [[2.0 - gap / 2, 2.0, speed, 0.0], [2.0 + gap / 2, 2.0, -speed, 0.0]]
    return inertial([0.0, 0.0], [4.0, 4.0], starts, dt=0.1, a=1.0, radius=0.2)


def test_a_collision_course_is_refused_naming_the_pair() -> None:
    with pytest.raises(pn.ScenarioError) as info:
        pn.load_scenario(_pair(0.6, 1.0))
    assert info.value.path == "pursuers.list[1].s0"
    assert str(info.value).startswith(
        "pursuers.list[1].s0: on a collision course with pursuer 0: no braking inputs in "
        "[u_lower, u_upper] found that keep them collision_radius 0.2 apart (closest found "
    )


def test_pursuers_that_can_swerve_apart_are_accepted_with_a_plan_that_shows_it() -> None:
    """1.0 apart at 1 + 1: braking straight they would meet (each needs 0.5 to stop), but
    they can swerve; the plan found keeps them apart when re-simulated."""
    assert braking_reach(1.5, 1.0, 1.0, 0.1) >= braking_reach(2.5, -1.0, 1.0, 0.1)
    sc = pn.load_scenario(_pair(1.0, 1.0))
    plan = initial_plan(sc, sc.initial_states)
    assert plan_violation(sc, sc.initial_states, plan, 100) <= 1e-6
    _assert_flies_safely(sc, plan)


def test_changed_pursuers_are_checked_again() -> None:
    sc = pn.load_scenario(inertia_example(SQUARE))
    fast = Pursuer(s0=np.array([3.5, 2.0, 3.0, 0.0]), sensing=sc.pursuers[0].sensing)
    with pytest.raises(pn.ScenarioError, match=r"^pursuers.list\[0\].s0: cannot be kept inside"):
        with_pursuers(sc, (fast,))


def test_a_constant_push_is_refused_for_every_strategy() -> None:
    d = small_dict()
    put(d, "pursuers.dynamics.u_lower", [0.5, -1.0])
    for strategy in ("greedy", "receding", "full"):
        put(
            d,
            "planner",
            {"strategy": strategy, **({"horizon": 2} if strategy == "receding" else {})},
        )
        fails(
            d,
            "pursuers.dynamics.A: no input in [u_lower, u_upper] holds any position of the region "
            "at rest ((A - I) s + B u = 0 has no solution there; the least drift per step is "
            "0.05), so no pursuer can be kept inside the region indefinitely",
        )


@pytest.mark.parametrize("fixed", [[1.0, 1.0], [0.0, 0.3], [-0.2, 0.0]])
def test_inputs_fixed_at_a_push_are_refused_and_at_zero_accepted(fixed: list[float]) -> None:
    """u_lower = u_upper: a fixed input that pushes drives every pursuer out of Q (a run of
    enough steps leaves it), so it is refused naming the model, by the least drift 0.1 |u|."""
    d = put(small_dict(steps=40), "pursuers.dynamics.u_lower", fixed)
    put(d, "pursuers.dynamics.u_upper", fixed)
    drift = 0.1 * float(np.linalg.norm(fixed, np.inf))
    fails(
        d,
        "pursuers.dynamics.A: no input in [u_lower, u_upper] holds any position of the region "
        f"at rest ((A - I) s + B u = 0 has no solution there; the least drift per step is "
        f"{drift:g}), so no pursuer can be kept inside the region indefinitely",
    )
    put(d, "pursuers.dynamics.u_lower", [0.0, 0.0])
    put(d, "pursuers.dynamics.u_upper", [0.0, 0.0])
    res = pn.solve(pn.load_scenario(d))  # pursuers that may not move stand still, feasibly
    assert res.feasible and np.ptp(res.positions, axis=0).max() == 0.0


def test_starts_at_rest_on_the_walls_and_single_integrators_are_as_before() -> None:
    at_wall = put(inertia_example(SQUARE), "pursuers.list[0].s0", [4.0, 0.0, 0.0, 0.0])
    assert pn.load_scenario(at_wall).initial_positions.tolist() == [[4.0, 0.0]]
    d = small_dict()
    put(d, "pursuers.list[1].s0", [0.0, 0.9])
    fails(d, "pursuers.list[1].s0: starts 0.1 from pursuer 0, closer than collision_radius 0.2")

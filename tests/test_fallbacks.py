"""Feasible fallbacks (fallbacks.py): the constraint check of a step, and the order of
what is applied when the solver's step may not be: a candidate, holding still, the
closest feasible step, or nothing feasible at all."""

from __future__ import annotations

import numpy as np
import pytest
from factories import double_integrator, small_dict

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL, step_violation
from pursuit_nlp.fallbacks import Fallbacks
from pursuit_nlp.stepping import coast


@pytest.fixture(scope="module")
def fleet() -> tuple[pn.Scenario, Fallbacks]:
    """Two double integrators (dt = 0.2, |u| <= 2) near the face x = 2 of Q = [-2, 2]^2."""
    sc = pn.load_scenario(double_integrator(n=2))
    return sc, Fallbacks(sc)


def _coasting_step(sc: pn.Scenario, s_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The states and inputs of one coasting step from ``s_prev``."""
    states, inputs = coast(sc.dynamics, s_prev, 1)
    return states[0], inputs[0]


def test_feasible_checks_every_constraint_of_a_step() -> None:
    sc = pn.load_scenario(small_dict())
    fb = Fallbacks(sc)
    s_prev = sc.initial_states
    u = np.array([[1.0, 0.0], [0.0, -1.0]])
    s = s_prev + 0.1 * u
    assert fb.feasible(s_prev, s, u)
    assert not fb.feasible(s_prev, s + 1e-3, u)  # not what the dynamics give
    assert not fb.feasible(s_prev, s_prev + 0.15 * u, 1.5 * u)  # an input outside U
    far = np.array([[2.0, 1.0], [0.0, -1.0]])
    assert not fb.feasible(far, far + [[0.1, 0.0], [0.0, 0.0]], [[1.0, 0.0], [0.0, 0.0]])
    close = np.array([[0.0, 0.05], [0.0, -0.05]])  # 0.1 apart, the radius is 0.2
    assert not fb.feasible(close, close, np.zeros((2, 2)))
    v = step_violation(sc, close, close, np.zeros((2, 2)))
    assert v["collision"] == pytest.approx(0.1) and v["dynamics"] == 0.0


def test_the_first_feasible_candidate_is_applied(fleet: tuple[pn.Scenario, Fallbacks]) -> None:
    sc, fb = fleet
    s_prev = sc.initial_states
    s, u = _coasting_step(sc, s_prev)
    bad_u = u + 5.0
    target = s @ sc.dynamics.C.T
    candidates = [("iterate", s, bad_u), ("previous_plan", s, u)]
    name, s_out, u_out = fb.step(s_prev, candidates, target)
    assert name == "previous_plan"
    np.testing.assert_array_equal(s_out, s)
    np.testing.assert_array_equal(u_out, u)
    name, _, _ = fb.step(s_prev, [("iterate", s, u)], target)
    assert name == "iterate"


def test_holding_still_when_no_candidate_is_feasible(fleet: tuple[pn.Scenario, Fallbacks]) -> None:
    sc, fb = fleet
    s_prev = sc.initial_states
    s, u = _coasting_step(sc, s_prev)
    name, s_out, u_out = fb.step(s_prev, [("iterate", s + 1.0, u)], s @ sc.dynamics.C.T)
    assert name == "hold"
    np.testing.assert_array_equal(u_out, 0.0)
    np.testing.assert_allclose(s_out, s)


def test_the_closest_feasible_step_when_holding_leaves_the_region(
    fleet: tuple[pn.Scenario, Fallbacks],
) -> None:
    """Pursuer 0 at x = 1.95 heading out at 0.4: coasting takes it to 2.03, outside Q; full
    braking keeps it at 1.99.  The repair is feasible and as close as it can be to where the
    solver wanted to go (outside, at 2.03): on the face."""
    sc, fb = fleet
    s_prev = np.array([[1.95, 0.0, 0.4, 0.0], [0.0, -1.0, 0.3, 0.0]])
    s, u = _coasting_step(sc, s_prev)
    assert s[0, 0] == pytest.approx(2.03)
    target = s @ sc.dynamics.C.T
    name, s_out, u_out = fb.step(s_prev, [("iterate", s, u)], target)
    assert name == "repair"
    assert max(step_violation(sc, s_prev, s_out, u_out).values()) <= TOL
    assert s_out[0, 0] == pytest.approx(2.0, abs=1e-6)
    np.testing.assert_allclose(s_out[1], s[1], atol=1e-6)  # pursuer 1 was fine where it went


def test_nothing_feasible_applies_the_first_candidate(
    fleet: tuple[pn.Scenario, Fallbacks],
) -> None:
    """At 1.0 towards the face from 1.95, no input in U stops the pursuer inside Q: no
    fallback is feasible, and the first candidate is what is left ('none_feasible')."""
    sc, fb = fleet
    s_prev = np.array([[1.95, 0.0, 1.0, 0.0], [0.0, -1.0, 0.3, 0.0]])
    s, u = _coasting_step(sc, s_prev)
    assert fb.least_motion(s_prev, s @ sc.dynamics.C.T) is None
    target = s @ sc.dynamics.C.T
    name, s_out, u_out = fb.step(s_prev, [("iterate", s, u), ("previous_plan", s, u)], target)
    assert name == "none_feasible"
    np.testing.assert_array_equal(s_out, s)
    np.testing.assert_array_equal(u_out, u)

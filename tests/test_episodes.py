"""Seeded tracking episodes (episodes.py): the open loop (the paper's plan) and the closed
loop (replanned from the beliefs) move the fleet feasibly, repeat with their seed, and see
the same targets (common random numbers)."""

from __future__ import annotations

import numpy as np
import pytest
from factories import small_dict

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL, step_violation
from pursuit_nlp.episodes import Episode, EpisodeRunner, episode_rng


@pytest.fixture(scope="module")
def small_runner() -> EpisodeRunner:
    return EpisodeRunner(pn.load_scenario(small_dict(steps=8)))


def test_closed_loop_episode_is_feasible_and_reproducible(small_runner: EpisodeRunner) -> None:
    sc = small_runner.scenario
    a = small_runner.run(3, "closed")
    b = small_runner.run(3, "closed")
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.detected, b.detected)
    assert a.positions.shape == (sc.steps + 1, sc.n_pursuers, sc.dim)
    assert a.detected.shape == (sc.steps, sc.n_targets)
    for t in range(sc.steps):
        u = (a.positions[t + 1] - a.positions[t]) / 0.1
        assert max(step_violation(sc, a.positions[t], a.positions[t + 1], u).values()) <= TOL
    o = small_runner.run(3, "open")
    np.testing.assert_array_equal(o.truth, a.truth)  # same seed: the same targets
    assert np.all(np.isfinite(a.tracking_error))


def test_closed_loop_detects_more_than_open_loop_fast(fig4: pn.Scenario) -> None:
    """A small variant of the slow test: 6 paired episodes of Fig. 4 (all 30 steps: the
    closed loop's gain comes after its first detections, in the second half)."""
    runner = EpisodeRunner(fig4)
    closed = np.array([runner.run(e, "closed").detected_fraction for e in range(6)])
    open_ = np.array([runner.run(e, "open").detected_fraction for e in range(6)])
    assert closed.mean() > open_.mean()
    assert np.sum(closed > open_) > np.sum(closed < open_)


def test_closed_loop_receding_window_is_feasible() -> None:
    sc = pn.load_scenario(
        small_dict(
            steps=5, grid={"cells": [12, 12]}, planner={"strategy": "receding", "horizon": 3}
        )
    )
    runner = EpisodeRunner(sc)
    assert runner.window == 3
    ep = runner.run(0, "closed")
    assert len(ep.status) == sc.steps and ep.fallbacks == 0
    for t in range(sc.steps):
        u = (ep.positions[t + 1] - ep.positions[t]) / 0.1
        assert max(step_violation(sc, ep.positions[t], ep.positions[t + 1], u).values()) <= TOL


def test_the_open_loop_flies_the_plan_of_solve(small_runner: EpisodeRunner) -> None:
    sc = small_runner.scenario
    ep = small_runner.run(0, "open")
    np.testing.assert_allclose(ep.positions, pn.solve(sc).positions, rtol=0, atol=1e-12)
    assert ep.status == [] and ep.fallbacks == 0 and ep.mode == "open"


def test_episodes_draw_from_their_own_streams(small_runner: EpisodeRunner) -> None:
    """Episode e of seed s: its own generator, so episodes differ and repeat, in any order."""
    a = episode_rng(7, 0).random(4)
    np.testing.assert_array_equal(a, episode_rng(7, 0).random(4))
    assert not np.array_equal(a, episode_rng(7, 1).random(4))
    assert not np.array_equal(a, episode_rng(8, 0).random(4))
    later, first = small_runner.run(1, "open", seed=7), small_runner.run(0, "open", seed=7)
    assert not np.array_equal(later.truth, first.truth)
    np.testing.assert_array_equal(small_runner.run(1, "open", seed=7).truth, later.truth)
    with pytest.raises(ValueError, match="mode: must be open or closed"):
        small_runner.run(0, "half")


def test_episode_figures() -> None:
    detected = np.array([[False, False], [True, False], [True, False]])
    z = np.zeros((3, 2))
    ep = Episode("closed", 0, z, z, detected, detected.astype(int), z, z, z)
    assert ep.detected_fraction == pytest.approx(2 / 6)
    np.testing.assert_array_equal(ep.first_detection, [2.0, np.nan])

"""The Bayes filter of beliefs (point masses on the grid) and closed-loop episodes."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
from factories import SCENARIOS, small_dict

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL, step_violation
from pursuit_nlp.targets import lemma2_moments
from pursuit_nlp.tracking import BeliefFilter, EpisodeRunner, Measurements, missed_detection_factor


def _lone_target(A: Any, B: Any, w_mean: Any, w_cov: Any, cells: int = 60, **tracking: Any) -> dict[str, Any]:
    """One target in the middle of [-3, 3]^2, one pursuer whose sensor reaches nowhere near it."""
    d = small_dict(region={"lower": [-3.0, -3.0], "upper": [3.0, 3.0]}, steps=12,
                   grid={"cells": [cells, cells]})
    d["targets"] = {"list": [{"x0": [-0.4, 0.3], "w_mean": w_mean, "w_cov": w_cov, "A": A, "B": B}]}
    d["pursuers"] = copy.deepcopy(d["pursuers"])
    d["pursuers"]["sensing"] = {"lambda": 50.0, "f0": 1.0}
    d["pursuers"]["list"] = [{"s0": [2.9, -2.9]}]
    if tracking:
        d["tracking"] = tracking
    return d


NO_DETECTION = Measurements(np.zeros((1, 1), dtype=bool), np.full((1, 1, 2), np.nan))


@pytest.mark.parametrize(
    "A, B, w_mean, w_cov",
    [
        ([[1, 0], [0, 1]], [[0.1, 0], [0, 0.1]], [0.5, -0.3], [[2.0, 0.5], [0.5, 1.0]]),  # narrow, convolution
        ([[1, 0], [0, 1]], [[0.1], [0.05]], [0.5], [[1.5]]),                             # singular noise
        ([[0.97, 0.1], [-0.1, 0.97]], [[1, 0], [0, 1]], [0.05, -0.03], [[0.04, 0.0], [0.0, 0.06]]),  # matrix
    ],
    ids=["narrow", "singular", "rotating"],
)
def test_belief_moments_match_lemma2_without_pursuers_near(A: Any, B: Any, w_mean: Any, w_cov: Any) -> None:
    sc = pn.load_scenario(_lone_target(A, B, w_mean, w_cov, cells=30 if A[0][0] != 1 else 60))
    flt = BeliefFilter(sc)
    belief = flt.initial()
    pos = sc.initial_positions
    for t in range(1, 9):
        belief = flt.update(flt.predict(belief), pos, NO_DETECTION)
        mean, cov = flt.moments(belief)
        mu, sigma = lemma2_moments(sc.targets[0], t)
        np.testing.assert_allclose(mean[0], mu, atol=5e-4)
        # grid accuracy: narrow kernels are split into quarter-cell pieces, whose own
        # spread ((h/4)^2 / 12 per axis and step) the point masses do not carry
        np.testing.assert_allclose(cov[0], sigma, rtol=1e-2, atol=1e-6)
        assert belief.masses[0].sum() + belief.outside[0] == pytest.approx(1.0, abs=1e-12)


def test_belief_matches_kalman_filter_with_detections() -> None:
    R = 0.04 * np.eye(2)
    # a sensor that sees everywhere (f ~ 1): a detection each step, so the update is Kalman's
    sc = pn.load_scenario({**_lone_target([[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.1, 0.0],
                                          [[0.04, 0.0], [0.0, 0.04]], measurement_cov=R.tolist()),
                           "pursuers": {**small_dict()["pursuers"], "sensing": {"lambda": 1e-9},
                                        "list": [{"s0": [0.0, 0.0]}]}})
    tg = sc.targets[0]
    Q = tg.B @ tg.w_cov @ tg.B.T
    rng = np.random.default_rng(3)
    flt = BeliefFilter(sc)
    belief = flt.initial()
    x = tg.x0.copy()
    mu, P = tg.x0.copy(), np.zeros((2, 2))
    for k in range(10):
        x = x + tg.B @ (tg.w_mean + rng.multivariate_normal(np.zeros(2), tg.w_cov))
        z = x + rng.multivariate_normal(np.zeros(2), R)
        # Kalman
        mu, P = mu + tg.B @ tg.w_mean, P + Q
        G = P @ np.linalg.inv(P + R)
        mu, P = mu + G @ (z - mu), (np.eye(2) - G) @ P
        # the point-mass filter
        meas = Measurements(np.ones((1, 1), dtype=bool), z[None, None, :])
        belief = flt.update(flt.predict(belief), sc.initial_positions, meas)
        mean, cov = flt.moments(belief)
        # grid accuracy, O(h^4): x0 is not a node, so the first prior is a cubic deposit,
        # not exactly the sampled density; the filter forgets it as measurements come in
        tol = 1e-3 if k < 9 else 1e-6
        np.testing.assert_allclose(mean[0], mu, atol=tol)
        np.testing.assert_allclose(cov[0], P, atol=tol)


def test_missed_detection_lowers_belief_by_the_bayes_factor() -> None:
    sc = pn.load_scenario({**_lone_target([[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.0, 0.0],
                                          [[0.09, 0.0], [0.0, 0.09]], cells=40),
                           "pursuers": {**small_dict()["pursuers"], "sensing": {"lambda": 4.0, "f0": 0.9},
                                        "list": [{"s0": [-0.2, 0.3]}]}})
    flt = BeliefFilter(sc)
    prior = flt.predict(flt.predict(flt.initial()))
    pos = sc.initial_positions
    post = flt.update(prior, pos, NO_DETECTION)
    miss = missed_detection_factor(flt.quad.nodes, pos, sc.lambdas, sc.f0s)
    evidence = float(prior.masses[0] @ miss + prior.outside[0])     # P(no detection)
    ok = np.abs(prior.masses[0]) > 1e-12
    np.testing.assert_allclose(post.masses[0][ok] / prior.masses[0][ok], miss[ok] / evidence, rtol=1e-10)
    near = int(np.argmin(np.sum((flt.quad.nodes - pos[0]) ** 2, axis=1)))
    assert post.masses[0][near] < 0.2 * prior.masses[0][near]       # 1 - 0.9 e^(-small) over the evidence
    far = int(np.argmax(np.sum((flt.quad.nodes - pos[0]) ** 2, axis=1) * ok))
    if prior.masses[0][far] > 1e-12:
        assert post.masses[0][far] > prior.masses[0][far]            # the belief moves elsewhere
    assert post.masses[0].sum() + post.outside[0] == pytest.approx(1.0, abs=1e-12)


def test_tracking_section_is_validated() -> None:
    with pytest.raises(pn.ScenarioError, match=r"tracking\.measurement_cov: not positive semidefinite"):
        pn.load_scenario(small_dict(tracking={"measurement_cov": [[1.0, 2.0], [2.0, 1.0]]}))
    with pytest.raises(pn.ScenarioError, match=r"tracking\.measurement_cov: must be 2 x 2"):
        pn.load_scenario(small_dict(tracking={"measurement_cov": [[1.0]]}))
    with pytest.raises(pn.ScenarioError, match=r"tracking\.filter: must be one of point-mass"):
        pn.load_scenario(small_dict(tracking={"filter": "particles"}))
    with pytest.raises(pn.ScenarioError, match=r"tracking\.noise: unknown key"):
        pn.load_scenario(small_dict(tracking={"noise": 1}))
    sc = pn.load_scenario(small_dict(tracking={"measurement_cov": [[0.04, 0.0], [0.0, 0.01]]}))
    assert sc.tracking is not None and sc.tracking.filter == "point-mass"
    assert pn.load_scenario(small_dict()).tracking is None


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
    np.testing.assert_array_equal(o.truth, a.truth)       # same seed: the same targets
    assert np.all(np.isfinite(a.tracking_error))


@pytest.mark.slow
def test_closed_loop_detects_more_than_open_loop_on_fig4() -> None:
    from pursuit_nlp.campaign import paired_difference, run_campaign

    sc = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    closed = run_campaign(sc, 100, "closed", workers=2)
    open_ = run_campaign(sc, 100, "open", workers=2)
    diff = paired_difference(closed, open_)
    assert diff["detected_fraction_difference_ci95"][0] > 0


def test_closed_loop_detects_more_than_open_loop_fast(fig4: pn.Scenario) -> None:
    """A small variant of the slow test: 6 paired episodes of Fig. 4 (all 30 steps: the
    closed loop's gain comes after its first detections, in the second half)."""
    runner = EpisodeRunner(fig4)
    closed = np.array([runner.run(e, "closed").detected_fraction for e in range(6)])
    open_ = np.array([runner.run(e, "open").detected_fraction for e in range(6)])
    assert closed.mean() > open_.mean()
    assert np.sum(closed > open_) > np.sum(closed < open_)


def test_closed_loop_receding_window_is_feasible() -> None:
    sc = pn.load_scenario(small_dict(steps=5, grid={"cells": [12, 12]},
                                     planner={"strategy": "receding", "horizon": 3}))
    runner = EpisodeRunner(sc)
    assert runner.window == 3
    ep = runner.run(0, "closed")
    assert len(ep.status) == sc.steps and ep.fallbacks == 0
    for t in range(sc.steps):
        u = (ep.positions[t + 1] - ep.positions[t]) / 0.1
        assert max(step_violation(sc, ep.positions[t], ep.positions[t + 1], u).values()) <= TOL

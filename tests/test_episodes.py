"""Seeded tracking episodes (episodes.py): the open loop (the paper's plan) and the closed
loop (replanned from the beliefs) move the fleet feasibly, repeat with their seed, and see
the same targets (common random numbers)."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from factories import small_dict, with_lost_person
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pursuit_nlp as pn
from pursuit_nlp.beliefs import simulate_measurements
from pursuit_nlp.campaign import run_campaign
from pursuit_nlp.campaign_files import episode_problems, write_campaign
from pursuit_nlp.constraints import TOL, step_violation
from pursuit_nlp.episodes import Episode, EpisodeRunner, episode_rng
from pursuit_nlp.exceptions import InvariantError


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


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_episode_detections_match_the_sensors_and_its_errors_its_beliefs(mode: str) -> None:
    """Every episode's outputs recomputed from its own truth and positions: the tracking
    error from the belief means, ``detected`` from the counts; and over 150 episodes the
    detections agree with eq. 6 (``f0 exp(-lambda d^2)`` of pursuer and target at the same
    step ``t``, written out here): the counts against their mean ``sum_j f_j``, and the
    detections against ``1 - prod_j (1 - f_j)`` in five bins of that probability, each
    within 4 standard errors.  The bins catch what a total lets cancel: the truth of the
    step before (z of +16 and -10 in the outer bins), the positions of the step before
    (up to +6), ``f0`` left out (-7), ``d`` for ``d^2`` (+8); the right formula stays
    within 2."""
    d = small_dict(steps=6, grid={"cells": [12, 12]})
    d["pursuers"]["sensing"] = {"lambda": 2.0, "f0": 0.8}
    # two targets crossing Q at 0.5 a step, past the pursuers: the probabilities vary
    d["targets"]["list"][0].update(x0=[-1.5, -1.2], w_mean=[5.0, 4.0])
    d["targets"]["list"][1].update(x0=[1.5, 1.2], w_mean=[-5.0, -4.0])
    runner = EpisodeRunner(pn.load_scenario(d))
    eps = [runner.run(e, mode) for e in range(150)]
    for ep in eps:
        error = np.linalg.norm(ep.belief_mean - ep.truth[1:], axis=-1)  # NaN with the mean
        np.testing.assert_array_equal(ep.tracking_error, error)
        np.testing.assert_array_equal(ep.detected, ep.detections > 0)
    # (episodes, T, N, n): each pursuer's detection probability at each step
    d2 = np.array(
        [np.sum((ep.truth[1:, :, None] - ep.positions[1:, None]) ** 2, axis=-1) for ep in eps]
    )
    f = 0.8 * np.exp(-2.0 * d2)
    counts = np.array([ep.detections for ep in eps])
    z = [(counts - f.sum(axis=-1)).sum() / np.sqrt((f * (1 - f)).sum())]
    seen = np.array([ep.detected for ep in eps]).ravel()
    p = (1.0 - np.prod(1.0 - f, axis=-1)).ravel()
    for b in np.array_split(np.argsort(p), 5):
        z.append((seen[b] - p[b]).sum() / np.sqrt((p[b] * (1 - p[b])).sum()))
    assert np.all(np.abs(z) < 4.0), z
    assert 0.2 < seen.mean() < 0.8  # (informative: neither always nor never seen)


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


def _random_tracking_scenario(seed: int) -> pn.Scenario:
    """A small scenario drawn from ``seed``: sensors from blunt to sharp (lambda up to 25),
    targets that start near a face or beyond it and drift out of Q, noise full, singular or
    none, and matrix dynamics now and then."""
    rng = np.random.default_rng(seed)
    targets = []
    for _ in range(int(rng.integers(1, 4))):
        kind = rng.choice(["full", "line", "point"])
        L = rng.normal(size=(2, 2)) * rng.uniform(0.2, 2.0)
        cov = {"full": L @ L.T, "line": np.outer(L[0], L[0]), "point": np.zeros((2, 2))}[kind]
        targets.append(
            {
                "x0": rng.uniform(-2.6, 2.6, 2).tolist(),
                "w_mean": rng.uniform(-8.0, 8.0, 2).tolist(),  # up to 0.8 a step: out of Q
                "w_cov": cov.tolist(),
            }
        )
    if rng.random() < 0.3:
        c, s = np.cos(0.2), np.sin(0.2)
        targets[0]["A"], targets[0]["B"] = [[0.98 * c, -s], [s, 0.98 * c]], [[0.1, 0], [0, 0.1]]
    d = small_dict(
        steps=int(rng.integers(4, 8)),
        grid={"cells": [12, 12], "rule": str(rng.choice(["midpoint", "gauss-legendre"]))},
        tracking={"measurement_cov": (rng.uniform(0.001, 0.1) * np.eye(2)).tolist()},
    )
    d["targets"]["list"] = targets
    d["pursuers"]["sensing"] = {
        "lambda": float(rng.choice([0.25, 2.0, 25.0])),
        "f0": float(rng.uniform(0.5, 1.0)),
    }
    return pn.load_scenario(d)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_beliefs_are_distributions_at_every_step_of_every_episode(seed: int) -> None:
    """Closed-loop episodes of random scenarios: the runner checks its beliefs at every
    step (it raises otherwise); every row it returns is re-checked here (mass in Q within
    [0, 1], a mean inside Q exactly when there is mass), and the filter is replayed on the
    flown positions with fresh detections, its masses checked directly."""
    sc = _random_tracking_scenario(seed)
    runner = EpisodeRunner(sc)
    ep = runner.run(seed % 97, "closed")
    mass, mean = ep.belief_inside, ep.belief_mean
    assert np.all((mass >= 0.0) & (mass <= 1.0 + 1e-12))
    has = mass > 0.0
    assert np.array_equal(np.all(np.isfinite(mean), axis=-1), has)
    assert np.all((mean[has] >= sc.region.lower) & (mean[has] <= sc.region.upper))
    assert episode_problems(ep, sc.region) == []
    flt, rng = runner.filter, np.random.default_rng(seed)
    belief = flt.initial()
    for t in range(sc.steps):
        pos = ep.positions[t + 1]
        draws = (
            rng.random((sc.n_targets, sc.n_pursuers)),
            rng.standard_normal((sc.n_targets, sc.n_pursuers, 2)),
        )
        truth = ep.truth[t + 1] + rng.normal(scale=0.3, size=ep.truth[t + 1].shape)
        belief = flt.update(flt.predict(belief), pos, simulate_measurements(sc, truth, pos, *draws))
        assert belief.masses.min() >= 0.0 and belief.outside.min() >= 0.0
        np.testing.assert_allclose(belief.masses.sum(axis=1) + belief.outside, 1.0, atol=1e-12)
        inside = belief.masses.sum(axis=1) > 0
        centre = belief.masses[inside] @ flt.quad.nodes / belief.masses[inside].sum(axis=1)[:, None]
        assert np.all((centre >= sc.region.lower) & (centre <= sc.region.upper))


def test_the_campaign_refuses_to_write_a_broken_episode(tmp_path: Path) -> None:
    """An episode whose belief mean lies outside Q (what negative masses once gave) or whose
    mass in Q exceeds 1 is an internal error, and nothing is written."""
    sc = pn.load_scenario(small_dict(steps=3, grid={"cells": [10, 10]}))
    camp = run_campaign(sc, 2, "closed")
    assert all(episode_problems(e, sc.region) == [] for e in camp.episodes)
    for field, value in (("belief_mean", -20.56), ("belief_inside", 1.00095)):
        bad = copy.deepcopy(camp)
        getattr(bad.episodes[1], field)[1, 0] = value
        with pytest.raises(InvariantError, match=r"closed episode 1: .*step 2, target 0"):
            write_campaign(tmp_path / "out", [bad], plots=False)
        assert list(tmp_path.iterdir()) == []


def test_episodes_of_a_scenario_with_a_prior_map(tmp_path: Path) -> None:
    """The map's two targets are tracked like the Gaussian ones: their truth drawn from the
    map, their beliefs started from it (the run checks every belief is a distribution)."""
    sc = pn.load_scenario(with_lost_person(expected=2.0, steps=5))
    runner = EpisodeRunner(sc)
    for mode in ("open", "closed"):
        e = runner.run(1, mode)
        assert e.truth.shape == (6, 4, 2) and e.detected.shape == (5, 4)
        assert np.all(np.isfinite(e.belief_mean[:, 2:]))
    prior = sc.maps[0]
    assert np.all((e.truth[0, 2:] >= prior.region.lower) & (e.truth[0, 2:] <= prior.region.upper))
    campaign = run_campaign(sc, 3, "closed")
    assert all(not episode_problems(ep, sc.region) for ep in campaign.episodes)
    write_campaign(tmp_path / "out", [campaign], plots=False)
    assert len(list((tmp_path / "out" / "episodes").glob("closed_*.csv"))) == 3


def test_simulate_refuses_a_map_of_a_fractional_number_of_targets(tmp_path: Path) -> None:
    (tmp_path / "case.yaml").write_text(yaml.safe_dump(with_lost_person(expected=0.5)))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pursuit_nlp",
            "simulate",
            str(tmp_path / "case.yaml"),
            "--runs",
            "2",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"error: {tmp_path / 'case.yaml'}: targets.maps[0].expected: a simulated episode draws "
        "this many targets from the map, so it must be a whole number, not 0.5"
    ]

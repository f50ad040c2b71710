"""Target motion (targets.py): Lemma 2's moments by recursion against the closed form of
eqs. 14-16 and against Monte Carlo, and the simulated trajectories of eq. 1."""

from __future__ import annotations

import numpy as np
import pytest
from factories import skewed_target, small_dict, with_lost_person

import pursuit_nlp as pn
from pursuit_nlp.targets import (
    all_target_moments,
    lemma2_moments,
    psd_sqrt,
    reach_moments,
    sample_map_trajectories,
)


def _skewed_scenario() -> pn.Scenario:
    """Non-symmetric, non-identity A; non-square (2 x 3) B; a full noise covariance."""
    return pn.load_scenario(skewed_target())


def test_recursion_equals_lemma2_closed_form() -> None:
    sc = _skewed_scenario()
    means, covs = reach_moments(sc.targets[0], sc.steps)
    for t in range(sc.steps + 1):
        mu, cov = lemma2_moments(sc.targets[0], t)
        np.testing.assert_allclose(means[t], mu, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(covs[t], cov, rtol=1e-12, atol=1e-14)


def test_moments_agree_with_monte_carlo() -> None:
    sc = _skewed_scenario()
    runs = 200_000
    x = pn.sample_target_trajectories(sc, runs, rng=7)
    assert x.shape == (runs, sc.steps + 1, 1, 2)
    for t in (1, 5, 12):
        mu, cov = pn.target_moments(sc, t)
        sample = x[:, t, 0]
        se = np.sqrt(np.diag(cov[0]) / runs)
        assert np.all(np.abs(sample.mean(axis=0) - mu[0]) < 5 * se)
        c = cov[0]
        d = np.diag(c)
        se_cov = np.sqrt((np.outer(d, d) + c**2) / runs)  # standard error of a sample covariance
        assert np.all(np.abs(np.cov(sample.T) - c) < 5 * se_cov)


def test_rank_deficient_noise_gives_singular_covariance() -> None:
    d = small_dict()
    d["targets"]["list"] = [
        {"x0": [0.0, 0.0], "B": [[0.1], [0.1]], "w_mean": [1.0], "w_cov": [[4.0]]}
    ]
    sc = pn.load_scenario(d)
    _, cov = pn.target_moments(sc, 3)
    assert np.linalg.matrix_rank(cov[0], tol=1e-12) == 1
    np.testing.assert_allclose(cov[0], 3 * 0.04 * np.ones((2, 2)))
    x = pn.sample_target_trajectories(sc, 1000, rng=0)
    np.testing.assert_allclose(x[:, 3, 0, 0], x[:, 3, 0, 1])  # the mass lies on the line x = y


def test_per_target_dynamics_override_defaults() -> None:
    d = small_dict()
    d["targets"]["list"][1]["A"] = [[0.5, 0.0], [0.0, 0.5]]
    sc = pn.load_scenario(d)
    mu, _ = pn.target_moments(sc, 1)
    np.testing.assert_allclose(mu[1], 0.5 * np.array([1.0, 1.0]) + 0.1 * np.array([0.0, -1.0]))
    np.testing.assert_allclose(mu[0], [-1.0 + 0.1, -1.0 + 0.1])


@pytest.mark.parametrize("dim", [1, 3])
def test_other_dimensions(dim: int) -> None:
    d = small_dict()
    d["region"] = {"lower": [-2.0] * dim, "upper": [2.0] * dim}
    d["grid"] = {"cells": [8] * dim}
    eye = np.eye(dim).tolist()
    d["targets"] = {
        "dynamics": {"A": eye, "B": (0.1 * np.eye(dim)).tolist()},
        "list": [{"x0": [0.0] * dim, "w_mean": [1.0] * dim, "w_cov": eye}],
    }
    d["pursuers"]["dynamics"] = {
        "A": eye,
        "B": (0.1 * np.eye(dim)).tolist(),
        "u_lower": [-1.0] * dim,
        "u_upper": [1.0] * dim,
    }
    d["pursuers"]["list"] = [{"s0": [0.5] * dim}]
    sc = pn.load_scenario(d)
    mu, cov = pn.target_moments(sc, 4)
    np.testing.assert_allclose(mu[0], [0.4] * dim)
    np.testing.assert_allclose(cov[0], 0.04 * np.eye(dim))


def test_target_moments_rejects_bad_step(small: pn.Scenario) -> None:
    with pytest.raises(ValueError, match="t: must be an integer >= 0"):
        pn.target_moments(small, -1)


def test_all_target_moments_stack_every_target_and_step(small: pn.Scenario) -> None:
    means, covs = all_target_moments(small)
    assert means.shape == (small.steps + 1, 2, 2) and covs.shape == (small.steps + 1, 2, 2, 2)
    for t in (0, 3, small.steps):
        mu, cov = pn.target_moments(small, t)
        np.testing.assert_allclose(means[t], mu, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(covs[t], cov, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(covs[0], 0.0)


def test_psd_sqrt_of_a_singular_covariance() -> None:
    cov = np.array([[1.0, 2.0], [2.0, 4.0]])
    L = psd_sqrt(cov)
    np.testing.assert_allclose(L @ L.T, cov, atol=1e-14)
    assert np.all(np.isfinite(psd_sqrt(np.zeros((2, 2)))))


def test_trajectories_are_seeded(small: pn.Scenario) -> None:
    a = pn.sample_target_trajectories(small, 5)  # the scenario's seed by default
    b = pn.sample_target_trajectories(small, 5, rng=small.seed)
    c = pn.sample_target_trajectories(small, 5, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(
        a[:, 0], np.broadcast_to([tg.x0 for tg in small.targets], (5, 2, 2))
    )


# ---------------------------------------------------------------------------
# The targets of prior heat maps


def test_a_maps_targets_start_as_the_map_says_and_walk_by_its_diffusion() -> None:
    sc = pn.load_scenario(with_lost_person(expected=1.0, steps=3))
    prior = sc.maps[0]
    runs = 200_000
    x = sample_map_trajectories(prior, runs, 1, 3, np.random.default_rng(5))[:, :, 0]
    assert x.shape == (runs, 4, 2)
    # the starts' pixels are drawn by the map's masses (within five standard errors)
    index = np.floor((x[:, 0] - prior.region.lower) / prior.pixel_width).astype(int)
    counts = np.zeros(prior.masses.shape)
    np.add.at(counts, (index[:, 0], index[:, 1]), 1.0)
    block = counts.reshape(12, 10, 6, 10).sum(axis=(1, 3)) / runs  # blocks of 10 x 10 pixels
    p = prior.masses.reshape(12, 10, 6, 10).sum(axis=(1, 3))
    assert np.all(np.abs(block - p) <= 5 * np.sqrt(p * (1 - p) / runs) + 1e-12)
    assert np.all(counts[prior.masses == 0] == 0)  # never in the lake
    # the walk: independent N(0, D) increments
    steps = np.diff(x, axis=1).reshape(-1, 2)
    np.testing.assert_allclose(steps.mean(axis=0), 0.0, atol=5 * 0.1 / np.sqrt(steps.shape[0]))
    np.testing.assert_allclose(np.cov(steps.T), prior.diffusion_cov, rtol=0.02, atol=2e-4)


def test_the_gaussian_targets_draw_as_they_did_without_maps() -> None:
    plain = pn.load_scenario(small_dict(steps=6))
    mixed = pn.load_scenario(with_lost_person(expected=2.0, steps=6))
    a = pn.sample_target_trajectories(plain, 5, rng=3)
    b = pn.sample_target_trajectories(mixed, 5, rng=3)
    assert b.shape == (5, 7, plain.n_targets + 2, 2) and mixed.n_tracked == 4
    np.testing.assert_array_equal(b[:, :, : plain.n_targets], a)


def test_an_episode_needs_a_whole_number_of_targets_per_map() -> None:
    sc = pn.load_scenario(with_lost_person(expected=1.5))
    with pytest.raises(
        pn.ScenarioError, match=r"^targets\.maps\[0\]\.expected: a simulated episode"
    ):
        pn.sample_target_trajectories(sc, 1)

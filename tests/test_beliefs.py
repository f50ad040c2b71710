"""Beliefs of closed-loop tracking (beliefs.py): the point-mass Bayes filter on the grid
against Lemma 2 (no detections), the Kalman filter (detections everywhere) and Bayes'
factor of a missed detection; the measurement model."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from factories import lone_target, small_dict, with_lost_person
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import convolve, convolve2d
from scipy.special import logsumexp
from scipy.stats import multivariate_normal, norm

import pursuit_nlp as pn
from pursuit_nlp.beliefs import (
    Belief,
    BeliefFilter,
    Measurements,
    TransitionKernel,
    missed_detection_factor,
    simulate_measurements,
)
from pursuit_nlp.exceptions import InvariantError
from pursuit_nlp.heat_maps import map_masses, map_node_masses
from pursuit_nlp.targets import lemma2_moments
from pursuit_nlp.transition import convolve_stencils, stencil_spectra

NO_DETECTION = Measurements(np.zeros((1, 1), dtype=bool), np.full((1, 1, 2), np.nan))


@pytest.mark.parametrize(
    "A, B, w_mean, w_cov",
    [
        (
            [[1, 0], [0, 1]],
            [[0.1, 0], [0, 0.1]],
            [0.5, -0.3],
            [[2.0, 0.5], [0.5, 1.0]],
        ),  # narrow, convolution
        ([[1, 0], [0, 1]], [[0.1], [0.05]], [0.5], [[1.5]]),  # singular noise
        (
            [[0.97, 0.1], [-0.1, 0.97]],
            [[1, 0], [0, 1]],
            [0.05, -0.03],
            [[0.04, 0.0], [0.0, 0.06]],
        ),  # matrix
    ],
    ids=["narrow", "singular", "rotating"],
)
def test_belief_moments_match_lemma2_without_pursuers_near(
    A: Any, B: Any, w_mean: Any, w_cov: Any
) -> None:
    sc = pn.load_scenario(lone_target(A, B, w_mean, w_cov, cells=30 if A[0][0] != 1 else 60))
    flt = BeliefFilter(sc)
    belief = flt.initial()
    # x0 is known, but a nonnegative deposit of a point between nodes cannot keep a zero
    # variance: the linear deposit's, delta (1 - delta) h^2 per axis, with delta the
    # point's offset in cells from the node below
    h = flt.quad.cell_width
    first = np.array([ax[0] for ax in flt.quad.axes])
    offset = (np.asarray(sc.targets[0].x0) - first) / h % 1.0
    _, cov0 = flt.moments(belief)
    np.testing.assert_allclose(np.diag(cov0[0]), offset * (1 - offset) * h**2, atol=1e-12)
    A_ = np.asarray(A, dtype=float)
    pos = sc.initial_positions
    for t in range(1, 9):
        belief = flt.update(flt.predict(belief), pos, NO_DETECTION)
        mean, cov = flt.moments(belief)
        mu, sigma = lemma2_moments(sc.targets[0], t)
        np.testing.assert_allclose(mean[0], mu, atol=5e-4)
        At = np.linalg.matrix_power(A_, t)
        carried = sigma + At @ cov0[0] @ At.T  # Lemma 2 from the deposited start
        excess = np.diag(cov[0] - carried)
        if np.linalg.matrix_rank(np.asarray(B, dtype=float)) == sc.dim:
            # resolved kernels keep their variance: the deposit's start is all there is
            np.testing.assert_allclose(cov[0], carried, rtol=1e-3 * t, atol=1e-6)
        else:
            # a line density is a point on every cross line: each step adds at most the
            # linear deposit's variance, h^2 / 4 per axis, and never takes any away
            assert np.all(excess >= -1e-9) and np.all(excess <= t * h**2 / 4)
        assert belief.masses[0].sum() + belief.outside[0] == pytest.approx(1.0, abs=1e-12)
        assert belief.masses.min() >= 0.0


def test_belief_matches_kalman_filter_with_detections() -> None:
    R = 0.04 * np.eye(2)
    # a sensor that sees everywhere (f ~ 1): a detection each step, so the update is Kalman's
    sc = pn.load_scenario(
        {
            **lone_target(
                [[1, 0], [0, 1]],
                [[1, 0], [0, 1]],
                [0.1, 0.0],
                [[0.04, 0.0], [0.0, 0.04]],
                measurement_cov=R.tolist(),
            ),
            "pursuers": {
                **small_dict()["pursuers"],
                "sensing": {"lambda": 1e-9},
                "list": [{"s0": [0.0, 0.0]}],
            },
        }
    )
    tg = sc.targets[0]
    Q = tg.B @ tg.w_cov @ tg.B.T
    rng = np.random.default_rng(3)
    flt = BeliefFilter(sc)
    belief = flt.initial()
    x = tg.x0.copy()
    # the Kalman filter starts where the grid's does: x0 deposited on the nodes around it
    # has x0's mean and the linear deposit's variance
    mu, P = (v[0] for v in flt.moments(belief))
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
        # grid accuracy: the deposited start is Gaussian in its moments only
        tol = 1e-3 if k < 9 else 1e-6
        np.testing.assert_allclose(mean[0], mu, atol=tol)
        np.testing.assert_allclose(cov[0], P, atol=tol)


def test_missed_detection_lowers_belief_by_the_bayes_factor() -> None:
    sc = pn.load_scenario(
        {
            **lone_target(
                [[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.0, 0.0], [[0.09, 0.0], [0.0, 0.09]], cells=40
            ),
            "pursuers": {
                **small_dict()["pursuers"],
                "sensing": {"lambda": 4.0, "f0": 0.9},
                "list": [{"s0": [-0.2, 0.3]}],
            },
        }
    )
    flt = BeliefFilter(sc)
    prior = flt.predict(flt.predict(flt.initial()))
    pos = sc.initial_positions
    post = flt.update(prior, pos, NO_DETECTION)
    miss = missed_detection_factor(flt.quad.nodes, pos, sc.lambdas, sc.f0s)
    evidence = float(prior.masses[0] @ miss + prior.outside[0])  # P(no detection)
    ok = np.abs(prior.masses[0]) > 1e-12
    np.testing.assert_allclose(
        post.masses[0][ok] / prior.masses[0][ok], miss[ok] / evidence, rtol=1e-10
    )
    near = int(np.argmin(np.sum((flt.quad.nodes - pos[0]) ** 2, axis=1)))
    assert (
        post.masses[0][near] < 0.2 * prior.masses[0][near]
    )  # 1 - 0.9 e^(-small) over the evidence
    far = int(np.argmax(np.sum((flt.quad.nodes - pos[0]) ** 2, axis=1) * ok))
    if prior.masses[0][far] > 1e-12:
        assert post.masses[0][far] > prior.masses[0][far]  # the belief moves elsewhere
    assert post.masses[0].sum() + post.outside[0] == pytest.approx(1.0, abs=1e-12)


def test_a_detection_among_misses_is_bayes_rule_node_by_node() -> None:
    """Three pursuers, the first two detect target 0 and the third misses it, nobody sees
    target 1: the posterior is the prior times f_1 N(z_1; q, R) f_2 N(z_2; q, R) (1 - f_3),
    node by node from scipy's normal density, renormalised; the outside bin drops to 0."""
    R = [[0.05, 0.01], [0.01, 0.03]]
    d = lone_target([[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.1, 0.0], [[0.2, 0.05], [0.05, 0.1]], 30)
    d["tracking"] = {"measurement_cov": R}
    d["targets"]["list"].append({**d["targets"]["list"][0], "x0": [1.0, -1.0]})
    d["pursuers"]["sensing"] = {"lambda": 1.5, "f0": 0.8}
    d["pursuers"]["list"] = [{"s0": [-0.5, 0.2]}, {"s0": [0.0, 0.6]}, {"s0": [0.4, -0.3]}]
    sc = pn.load_scenario(d)
    flt = BeliefFilter(sc)
    prior = flt.predict(flt.predict(flt.initial()))
    pos = sc.initial_positions
    z = np.full((2, 3, 2), np.nan)
    z[0, 0], z[0, 1] = [-0.3, 0.35], [-0.45, 0.2]
    meas = Measurements(np.array([[True, True, False], [False, False, False]]), z)
    post = flt.update(prior, pos, meas)
    q = flt.quad.nodes
    f = [0.8 * np.exp(-1.5 * np.sum((q - p) ** 2, axis=1)) for p in pos]
    like = f[0] * f[1] * (1 - f[2])
    like = like * multivariate_normal(z[0, 0], R).pdf(q) * multivariate_normal(z[0, 1], R).pdf(q)
    expect = prior.masses[0] * like
    np.testing.assert_allclose(post.masses[0], expect / expect.sum(), rtol=1e-9, atol=1e-300)
    assert post.outside[0] == 0.0
    miss = (1 - f[0]) * (1 - f[1]) * (1 - f[2])
    quiet = prior.masses[1] * miss / (prior.masses[1] @ miss + prior.outside[1])
    np.testing.assert_allclose(post.masses[1], quiet, rtol=1e-12, atol=1e-300)


def _bayes_scenario(
    m: int, rng: np.random.Generator, n: int, N: int, f0: float | None = None
) -> pn.Scenario:
    """``N`` alike targets and ``n`` pursuers in ``[-2, 2]^m``, each pursuer its own lambda
    and f0 (f0 = 1 included; ``f0`` for all of them if given), and a random measurement
    covariance."""
    eye = np.eye(m).tolist()
    L = rng.normal(size=(m, m)) * rng.uniform(0.02, 0.3)
    R = L @ L.T + 1e-3 * np.eye(m)
    pursuers = [
        {
            "s0": [-1.5 + j] + [0.0] * (m - 1),
            "sensing": {
                "lambda": float(rng.choice([0.25, 1.0, 4.0])),
                "f0": f0 or float(rng.choice([1.0, rng.uniform(0.3, 1.0)])),
            },
        }
        for j in range(n)
    ]
    target = {"x0": [0.0] * m, "w_mean": [0.0] * m, "w_cov": eye}
    return pn.load_scenario(
        {
            "region": {"lower": [-2.0] * m, "upper": [2.0] * m},
            "steps": 2,
            "grid": {"cells": [14, 12, 6][:m]},
            "targets": {"dynamics": {"B": (0.1 * np.eye(m)).tolist()}, "list": [target] * N},
            "pursuers": {
                "dynamics": {"A": eye, "B": eye, "u_lower": [-1.0] * m, "u_upper": [1.0] * m},
                "list": pursuers,
            },
            "tracking": {"measurement_cov": R.tolist()},
        }
    )


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_update_is_bayes_rule_for_any_detections_sensors_and_priors(seed: int) -> None:
    """Random fleets (1-4 pursuers, each its own lambda and f0, f0 = 1 included) on 1 to 3
    axes, a random measurement covariance, random priors with random outside bins, and
    random detection patterns (nobody, some, everybody): every target's posterior is its
    prior times prod_{j detects} f_j N(z_j; q, R) prod_{j misses} (1 - f_j), node by node
    from scipy's log-densities, and its outside bin keeps likelihood 1 (not seen) or 0
    (seen), all renormalised with a log-sum-exp."""
    rng = np.random.default_rng(seed)
    m, n, N = int(rng.integers(1, 4)), int(rng.integers(1, 5)), 3
    sc = _bayes_scenario(m, rng, n, N)
    R = sc.measurement_cov
    flt = BeliefFilter(sc)
    K = flt.quad.size
    raw = rng.random((N, K + 1)) ** 3
    raw[:, -1] *= rng.choice([0.0, 1.0, 50.0], N)  # no mass, some or most of it outside
    raw /= raw.sum(axis=1, keepdims=True)
    prior = Belief(raw[:, :K].copy(), raw[:, K].copy())
    pos = rng.uniform(-2.5, 2.5, (n, m))  # (anywhere, also outside Q)
    D = rng.random((N, n)) < rng.choice([0.0, 0.5, 1.0])
    z = np.where(D[..., None], rng.uniform(-1.5, 1.5, (N, n, m)), np.nan)
    post = flt.update(prior, pos, Measurements(D, z))
    q = flt.quad.nodes
    logf = np.array(
        [np.log(sc.f0s[j]) - sc.lambdas[j] * np.sum((q - pos[j]) ** 2, axis=1) for j in range(n)]
    )
    with np.errstate(divide="ignore"):
        logmiss = np.log1p(-np.exp(logf))
    for i in range(N):
        logl = sum(
            logf[j] + multivariate_normal(z[i, j], R).logpdf(q) if D[i, j] else logmiss[j]
            for j in range(n)
        )
        with np.errstate(divide="ignore"):  # (a prior's zero outside bin: log 0)
            logl = np.append(
                np.log(prior.masses[i]) + logl,
                np.log(prior.outside[i]) if not D[i].any() else -np.inf,
            )
        expect = np.exp(logl - logsumexp(logl))
        np.testing.assert_allclose(post.masses[i], expect[:K], rtol=1e-8, atol=1e-250)
        assert post.outside[i] == pytest.approx(expect[K], rel=1e-9, abs=1e-250)


def test_a_miss_that_the_prior_cannot_explain_leaves_the_belief_as_it_was() -> None:
    """All the prior's mass on one node, none outside, and two sensors with f0 = 1 exactly
    on that node that both missed: an observation of probability 0 under the prior, which
    Bayes' rule cannot update; the belief is kept as it was (a distribution, not a row of
    zeros), and a second target the sensors can miss is updated as usual."""
    rng = np.random.default_rng(0)
    sc = _bayes_scenario(2, rng, 2, 2, f0=1.0)
    flt = BeliefFilter(sc)
    q, K = flt.quad.nodes, flt.quad.size
    k = K // 2 + 3
    masses = np.zeros((2, K))
    masses[0, k] = 1.0
    masses[1] = rng.random(K)
    masses[1] /= masses[1].sum()
    prior = Belief(masses, np.zeros(2))
    missed = Measurements(np.zeros((2, 2), dtype=bool), np.full((2, 2, 2), np.nan))
    post = flt.update(prior, np.array([q[k], q[k]]), missed)
    np.testing.assert_array_equal(post.masses[0], prior.masses[0])
    assert post.outside[0] == 0.0
    assert post.masses[1, k] == 0.0 and post.masses[1].sum() == pytest.approx(1.0, abs=1e-12)
    flt.check(post, flt.means(post))


def test_a_belief_with_a_nan_mass_is_not_a_distribution(small: pn.Scenario) -> None:
    """NaN is neither negative nor off by more than the tolerance in a comparison: the
    check must still refuse it."""
    flt = BeliefFilter(small)
    belief = flt.initial()
    belief.masses[1, 5] = np.nan
    with pytest.raises(InvariantError, match=r"target 1: the belief sums to .*nan"):
        flt.check(belief, flt.means(belief))


def test_an_update_of_no_targets_is_empty(small: pn.Scenario) -> None:
    flt = BeliefFilter(small)
    K, n = flt.quad.size, small.n_pursuers
    none = Belief(np.zeros((0, K)), np.zeros(0))
    post = flt.update(
        none,
        small.initial_positions,
        Measurements(np.zeros((0, n), dtype=bool), np.zeros((0, n, 2))),
    )
    assert post.masses.shape == (0, K) and post.outside.shape == (0,)


def test_prediction_by_convolution_equals_the_transition_matrix() -> None:
    """With A = I on the midpoint grid the kernel is one stencil (an FFT convolution); with
    A a hair from I it is a sparse K x K matrix: while the belief is far from the faces of
    Q (where the matrix's rows are cut exactly and the stencil is cropped), the two
    predictions of the same belief agree to round-off, and mass is conserved."""
    B, w_mean, w_cov = [[1, 0], [0, 1]], [0.3, -0.2], [[0.04, 0.01], [0.01, 0.02]]
    near = 1.0 - 1e-13
    conv = pn.load_scenario(lone_target([[1, 0], [0, 1]], B, w_mean, w_cov, cells=30))
    mat = pn.load_scenario(lone_target([[near, 0], [0, near]], B, w_mean, w_cov, cells=30))
    f_conv, f_mat = BeliefFilter(conv), BeliefFilter(mat)
    assert f_conv.kernels[0].stencil is not None and f_mat.kernels[0].matrix is not None
    a, b = f_conv.initial(), f_mat.initial()
    np.testing.assert_array_equal(a.masses, b.masses)
    for _ in range(2):
        a, b = f_conv.predict(a), f_mat.predict(b)
        np.testing.assert_allclose(a.masses, b.masses, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.outside, b.outside, rtol=0, atol=1e-12)
        assert a.masses.sum() + a.outside[0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("drift", [[0.0, 0.0], [2.0, -0.7], [-1.5, 3.0]])
def test_prediction_by_fft_is_the_direct_convolution_cropped_to_q(drift: list[float]) -> None:
    """A belief with mass up to every face, one FFT step against scipy's direct 2-D
    convolution cropped to the grid: nothing wraps around (the FFT is only as long as the
    grid plus one stencil radius), and what leaves Q is what the crop drops."""
    sc = pn.load_scenario(
        lone_target([[1, 0], [0, 1]], [[0.2, 0], [0, 0.2]], drift, [[0.5, 0.2], [0.2, 0.3]], 24)
    )
    flt = BeliefFilter(sc)
    kernel = flt.kernels[0]
    assert kernel.stencil is not None
    rng = np.random.default_rng(5)
    masses = rng.random((1, flt.quad.size))
    masses *= 0.9 / masses.sum()
    belief = Belief(masses, np.array([0.1]))
    full = convolve2d(masses[0].reshape(flt.quad.shape), kernel.stencil, mode="full")
    r = kernel.radius
    direct = full[r[0] : r[0] + flt.quad.shape[0], r[1] : r[1] + flt.quad.shape[1]].ravel()
    got = flt.predict(belief)
    np.testing.assert_allclose(got.masses[0], direct, rtol=0, atol=1e-15)
    assert got.outside[0] == pytest.approx(1.0 - direct.sum(), abs=1e-13)


@pytest.mark.parametrize("shape", [(23,), (9, 14), (6, 7, 8)], ids=["1-D", "2-D", "3-D"])
def test_fft_convolution_of_stencils_is_the_direct_one_in_every_dimension(
    shape: tuple[int, ...],
) -> None:
    """Random nonnegative stencils of different radii, batched into one padded FFT, against
    scipy's direct convolution cropped to the grid, in 1, 2 and 3 dimensions (the inverse
    transform crops the leading axes before the last one's real transform)."""
    rng = np.random.default_rng(len(shape))

    class Stencil:  # what stencil_spectra reads of a TransitionKernel
        def __init__(self, radius: np.ndarray) -> None:
            self.radius = radius
            self.stencil = rng.random(tuple(2 * radius + 1))
            self.quad = type("Q", (), {"shape": shape})()

    radii = [rng.integers(1, 4, size=len(shape)) for _ in range(3)]
    kernels = [Stencil(r) for r in radii]
    R = np.max(radii, axis=0)
    spectra, fshape = stencil_spectra(kernels, R)  # type: ignore[arg-type]
    masses = rng.random((3, int(np.prod(shape))))
    got = convolve_stencils(masses, shape, spectra, fshape, R)
    for k, b, g in zip(kernels, masses, got, strict=True):
        full = convolve(b.reshape(shape), k.stencil, mode="full", method="direct")
        crop = tuple(slice(int(r), int(r) + n) for r, n in zip(k.radius, shape, strict=True))
        np.testing.assert_allclose(g, full[crop].ravel(), rtol=0, atol=1e-13)


def test_a_precise_detection_spanning_thousands_in_logs_is_bayes_rule() -> None:
    """A precise measurement near a corner of Q: its log-likelihood spans thousands across
    the grid (where exp underflows, and NumPy's is slow).  The posterior is the prior times
    the likelihood relative to its largest value, from scipy's logpdf, renormalised: to
    1e-9 where that ratio is above exp(-700), and exactly 0 where it is below exp(-710) (the
    filter's floor: a measurement that no mass of the prior explains to within it is
    treated as a lost track, see the next test)."""
    R = [[0.002, 0.0005], [0.0005, 0.001]]
    d = lone_target([[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.0, 0.0], [[0.3, 0.1], [0.1, 0.2]], 30)
    d["tracking"] = {"measurement_cov": R}
    d["pursuers"]["sensing"] = {"lambda": 0.5, "f0": 0.9}
    sc = pn.load_scenario(d)
    flt = BeliefFilter(sc)
    q = flt.quad.nodes
    lo, hi = sc.region.lower, sc.region.upper
    rng = np.random.default_rng(11)
    masses = rng.random((1, q.shape[0]))
    masses *= 0.95 / masses.sum()
    prior = Belief(masses, np.array([0.05]))
    pos = sc.initial_positions
    z = np.full((1, 1, 2), np.nan)
    z[0, 0] = lo + 0.9 * (hi - lo)
    post = flt.update(prior, pos, Measurements(np.array([[True]]), z))
    log_like = -0.5 * np.sum((q - pos[0]) ** 2, axis=1) + multivariate_normal(z[0, 0], R).logpdf(q)
    ratio = log_like - log_like.max()
    assert ratio.min() < -1000.0  # the case this test is for
    expect = masses[0] * np.exp(ratio)
    expect /= expect.sum()
    live = ratio > -700.0
    np.testing.assert_allclose(post.masses[0][live], expect[live], rtol=1e-9)
    assert np.all(post.masses[0][ratio < -710.0] == 0.0)
    assert post.masses[0].sum() == pytest.approx(1.0, abs=1e-12) and post.outside[0] == 0.0


def test_a_detection_that_no_mass_of_the_prior_explains_restarts_the_track() -> None:
    """The prior is one node at a corner, the measurement (two detections) at the opposite
    one, and no likelihood ratio there is above exp(-700): the belief restarts from the
    measurements, the node masses of N(z, R / 2), their mass beyond Q booked outside."""
    R = np.array([[0.01, 0.0], [0.0, 0.02]])
    d = lone_target([[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.0, 0.0], [[0.3, 0.1], [0.1, 0.2]], 20)
    d["tracking"] = {"measurement_cov": R.tolist()}
    d["pursuers"]["list"] = [{"s0": [0.0, 0.0]}, {"s0": [0.3, 0.3]}]
    sc = pn.load_scenario(d)
    flt = BeliefFilter(sc)
    masses = np.zeros((1, flt.quad.size))
    masses[0, 0] = 1.0  # the node at the lower corner
    z = np.full((1, 2, 2), np.nan)
    z[0, :] = sc.region.upper - 0.05  # just inside the upper corner
    post = flt.update(
        Belief(masses, np.zeros(1)),
        sc.initial_positions,
        Measurements(np.ones((1, 2), dtype=bool), z),
    )
    from pursuit_nlp.masses import gaussian_masses

    restart = gaussian_masses(flt.quad, sc.region, z[0, 0][None], (R / 2)[None])[0]
    np.testing.assert_array_equal(post.masses[0], restart)
    # independently: the mass in Q is scipy's probability of the box (R is diagonal)
    sd = np.sqrt(np.diag(R) / 2)
    inside = np.prod(
        norm.cdf(sc.region.upper, z[0, 0], sd) - norm.cdf(sc.region.lower, z[0, 0], sd)
    )
    assert post.masses[0].sum() == pytest.approx(inside, abs=1e-7)
    assert post.outside[0] == pytest.approx(1.0 - post.masses[0].sum(), abs=1e-15)
    assert 0.2 < post.outside[0] < 0.8  # a corner: much of N(z, R / 2) lies beyond Q


def test_a_detection_far_from_the_prior_is_the_same_by_fft_and_by_the_exact_matrix() -> None:
    """A precise detection far from a narrow prior: the FFT prediction's round-off (1e-17 of
    the mass at every node) must not explain it.  Predicted by FFT (A = I) and by the sparse
    matrix (A a hair from I, exact where the masses are tiny), the two filters give the
    same posterior: the track restarts from the measurement in both (it differed by 0.94
    while the round-off was kept)."""
    B, w_mean, w_cov = [[1, 0], [0, 1]], [0.0, 0.0], [[0.04, 0.01], [0.01, 0.02]]
    R = [[0.002, 0.0], [0.0, 0.002]]
    near = 1.0 - 1e-13
    conv = pn.load_scenario(lone_target([[1, 0], [0, 1]], B, w_mean, w_cov, 30, measurement_cov=R))
    mat = pn.load_scenario(
        lone_target([[near, 0], [0, near]], B, w_mean, w_cov, 30, measurement_cov=R)
    )
    f_conv, f_mat = BeliefFilter(conv), BeliefFilter(mat)
    assert f_conv.kernels[0].stencil is not None and f_mat.kernels[0].matrix is not None
    a, b = f_conv.predict(f_conv.initial()), f_mat.predict(f_mat.initial())
    np.testing.assert_allclose(a.masses, b.masses, rtol=0, atol=1e-13)
    assert a.masses.min() >= 0.0 and a.masses.sum() + a.outside[0] == pytest.approx(1.0, abs=1e-12)
    z = np.full((1, 1, 2), np.nan)
    z[0, 0] = [2.5, -2.5]
    meas = Measurements(np.array([[True]]), z)
    post_conv = f_conv.update(a, conv.initial_positions, meas)
    post_mat = f_mat.update(b, mat.initial_positions, meas)
    np.testing.assert_allclose(post_conv.masses, post_mat.masses, rtol=0, atol=1e-12)
    np.testing.assert_allclose(post_conv.outside, post_mat.outside, rtol=0, atol=1e-12)
    nearest = np.argmin(np.sum((f_conv.quad.nodes - z[0, 0]) ** 2, axis=1))
    assert int(np.argmax(post_conv.masses[0])) == nearest  # restarted at the measurement


def test_mass_that_leaves_the_region_stays_outside() -> None:
    """A target drifting out through x = 3: its mass moves to the outside bin (mass in Q
    and outside always add up to one), until nearly all of it is outside; a detection
    (the measurement is explained by the mass in Q) sets the bin to zero."""
    d = lone_target([[1, 0], [0, 1]], [[1, 0], [0, 1]], [0.5, 0.0], [[0.01, 0.0], [0.0, 0.01]])
    d["targets"]["list"][0]["x0"] = [2.0, 0.0]
    sc = pn.load_scenario({**d, "grid": {"cells": [30, 30]}})
    flt = BeliefFilter(sc)
    belief = flt.initial()
    assert belief.outside[0] == pytest.approx(0.0, abs=1e-12)
    for _ in range(4):
        belief = flt.update(flt.predict(belief), sc.initial_positions, NO_DETECTION)
        assert belief.masses[0].sum() + belief.outside[0] == pytest.approx(1.0, abs=1e-12)
    assert belief.outside[0] > 0.98
    seen = Measurements(np.ones((1, 1), dtype=bool), np.array([[[2.8, 0.0]]]))
    after = flt.update(flt.predict(flt.initial()), sc.initial_positions, seen)
    assert after.outside[0] == 0.0 and after.masses[0].sum() == pytest.approx(1.0)


def test_measurements_follow_the_draws() -> None:
    """Pursuer j detects target i when its uniform draw lies below f_j(||x_i - p_j||); a
    detection measures x_i + L z (L L^T = R), a miss measures nothing (NaN)."""
    R = [[0.04, 0.0], [0.0, 0.01]]
    sc = pn.load_scenario(small_dict(tracking={"measurement_cov": R}))
    truth = np.array([[0.0, 1.0], [1.5, -1.5]])
    positions = sc.initial_positions  # (0, 1) and (0, -1)
    f = np.exp(-0.25 * np.sum((truth[:, None] - positions[None]) ** 2, axis=-1))
    uniform = np.array([[0.99, 0.5], [0.0, 1.0]])
    normal = np.ones((2, 2, 2))
    meas = simulate_measurements(sc, truth, positions, uniform, normal)
    np.testing.assert_array_equal(meas.detected, uniform < f)
    assert meas.detected.tolist() == [[True, False], [True, False]]
    np.testing.assert_allclose(meas.z[0, 0], truth[0] + [0.2, 0.1])
    assert np.all(np.isnan(meas.z[~meas.detected]))


def test_missed_detection_factor_and_weights_of_a_belief(small: pn.Scenario) -> None:
    flt = BeliefFilter(small)
    nodes = flt.quad.nodes
    pos = small.initial_positions
    both = missed_detection_factor(nodes, pos, small.lambdas, small.f0s)
    first = missed_detection_factor(nodes, pos, small.lambdas, small.f0s, np.array([True, False]))
    f = [np.exp(-0.25 * np.sum((nodes - p) ** 2, axis=1)) for p in pos]
    np.testing.assert_allclose(both, (1 - f[0]) * (1 - f[1]), rtol=1e-14)
    np.testing.assert_allclose(first, 1 - f[0], rtol=1e-14)
    belief = flt.predict(flt.initial())
    np.testing.assert_allclose(flt.weights(belief), belief.masses.sum(axis=0), rtol=1e-15)
    mean, cov = flt.moments(belief)
    assert mean.shape == (2, 2) and cov.shape == (2, 2, 2)


def test_one_kernel_per_distinct_target_dynamics(small: pn.Scenario) -> None:
    """Targets that differ only in where they start share their transition kernel."""
    d = small_dict()
    d["targets"]["list"][1]["w_cov"] = d["targets"]["list"][0]["w_cov"]
    d["targets"]["list"][1]["w_mean"] = d["targets"]["list"][0]["w_mean"]
    same = BeliefFilter(pn.load_scenario(d))
    assert same.kernels[0] is same.kernels[1]
    assert isinstance(same.kernels[0], TransitionKernel)
    other = BeliefFilter(small)
    assert other.kernels[0] is not other.kernels[1]


def test_the_beliefs_of_a_maps_targets_start_as_the_map_and_diffuse_by_its_kernel() -> None:
    sc = pn.load_scenario(with_lost_person(expected=2.0, steps=3))
    flt = BeliefFilter(sc)
    b = flt.initial()
    assert b.masses.shape == (sc.n_tracked, flt.quad.size) == (4, 256)
    m0 = map_node_masses(sc.maps[0], flt.quad, sc.region, sc.grid)
    np.testing.assert_array_equal(b.masses[2], m0)
    np.testing.assert_array_equal(b.masses[3], m0)
    assert np.all(b.outside[2:] <= 1e-15)  # all the map's mass lies in Q
    flt.check(b, flt.means(b))
    # one step on, the filter's prediction is the map's own diffusion (no mass has come
    # back into Q yet)
    prior = flt.predict(b)
    inner = map_masses(sc, flt.quad, 1)[1, 0]
    np.testing.assert_allclose(prior.masses[2], inner, rtol=0, atol=1e-15)
    # and the weights of the beliefs are the open loop's at t = 0 (two targets of the map)
    np.testing.assert_allclose(flt.weights(b)[None], pn.coverage_weights(sc)[:1], atol=1e-12)


def test_the_initial_beliefs_are_made_once_and_handed_out_as_copies(small: pn.Scenario) -> None:
    """Every episode starts from the same beliefs (the targets' known x0): a filter makes
    them once, and what one episode does to its copy does not reach the next."""
    flt = BeliefFilter(small)
    first = flt.initial()
    fresh = BeliefFilter(small)._first_beliefs()
    np.testing.assert_array_equal(first.masses, fresh.masses)
    np.testing.assert_array_equal(first.outside, fresh.outside)
    first.masses[:] = -1.0
    first.outside[:] = 2.0
    again = flt.initial()
    np.testing.assert_array_equal(again.masses, fresh.masses)
    np.testing.assert_array_equal(again.outside, fresh.outside)

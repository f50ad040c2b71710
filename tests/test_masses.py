"""Node masses of Gaussian densities (masses.py and its parts): nonnegative by construction,
each density's masses summing to its exact probability of lying in Q, and integrating
smooth functions as the module says; against closed forms, scipy and independent
quadrature (references.exact_box_probability)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from factories import SCENARIOS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from references import REGION, exact_box_probability, gaussian_product_integral, line_moments
from scipy.interpolate import RegularGridInterpolator
from scipy.stats import truncnorm

import pursuit_nlp as pn
from pursuit_nlp.deposit import moment_deposit
from pursuit_nlp.exceptions import InvariantError
from pursuit_nlp.masses import gaussian_masses, gaussian_node_masses
from pursuit_nlp.quadrature import Quadrature, integration_grid
from pursuit_nlp.scenario import Grid, Region
from pursuit_nlp.targets import all_target_moments
from pursuit_nlp.weights import aggregate_weights

#: The masses' total is the exact probability to this (what lies beyond 5.5 sd: 4e-8).
MASS_TOL = 1e-6
KINDS = ("point", "line", "plane", "near-singular", "narrow", "resolved", "wide")


# ---------------------------------------------------------------------------
# random grids and Gaussians of every kind the format accepts


def random_grid(rng: np.random.Generator, m: int) -> tuple[Quadrature, Region]:
    choices = [1, 2, 3, 4, 5, 7, 8, 11, 16, 25, 40] if m < 3 else [1, 2, 3, 4, 5, 7, 9]
    cells = tuple(int(rng.choice(choices)) for _ in range(m))
    lo = rng.uniform(-3.0, 0.0, m)
    region = Region(lo, lo + rng.uniform(0.5, 6.0, m))
    rule = str(rng.choice(["midpoint", "gauss-legendre"]))
    return integration_grid(region, Grid(cells, rule)), region


def random_gaussian(
    rng: np.random.Generator, kind: str, quad: Quadrature, region: Region
) -> tuple[np.ndarray, np.ndarray]:
    """A mean inside, on a face, on a corner, outside or far outside, and a covariance of
    ``kind``: a point, a line, a plane, nearly singular, narrower than a cell, resolved, wide."""
    m, h = quad.dim, float(np.mean(quad.cell_width))
    span = region.upper - region.lower
    mean = rng.uniform(region.lower - 0.3 * span, region.upper + 0.3 * span)
    u = rng.uniform()
    if u < 0.3:
        a = rng.integers(m)
        mean[a] = rng.choice([region.lower[a], region.upper[a]])
    elif u < 0.4:
        mean = np.where(rng.uniform(size=m) < 0.5, region.lower, region.upper).astype(float)
    elif u < 0.5:
        mean = mean + rng.choice([-1, 1], m) * rng.uniform(2, 10, m) * span
    rank = min({"point": 0, "line": 1, "plane": 2}.get(kind, m), m)
    if rank == 0:
        return mean, np.zeros((m, m))
    scale = {
        "narrow": rng.uniform(0.01, 0.8),
        "resolved": rng.uniform(0.8, 20.0),
        "wide": rng.uniform(20.0, 200.0),
    }.get(kind, 10 ** rng.uniform(-2, 1.3)) * h
    A = rng.normal(size=(m, rank))
    if rng.uniform() < 0.3:  # along the axes
        A = np.zeros((m, rank))
        A[rng.choice(m, rank, replace=False), np.arange(rank)] = 1.0
    A /= np.linalg.norm(A, axis=0, keepdims=True)
    sds = scale * np.exp(rng.uniform(-1.0, 1.0, rank))
    C = (A * sds) @ (A * sds).T
    if kind == "near-singular":
        v = rng.normal(size=m)
        v /= np.linalg.norm(v)
        C = C - (1.0 - 10.0 ** -rng.uniform(4, 10)) * np.outer(v, v) * (v @ C @ v)
        w, V = np.linalg.eigh(0.5 * (C + C.T))
        C = (V * np.clip(w, 0.0, None)) @ V.T
    return mean, C


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2, 2, 3]), st.sampled_from(KINDS))
def test_masses_are_nonnegative_and_sum_to_the_exact_probability(
    seed: int, m: int, kind: str
) -> None:
    """For any grid (1-3 D, both rules, 1 to 40 cells, cells not square) and any Gaussian, in
    a batch with Gaussians of every other kind (a batch must not leak between densities)."""
    rng = np.random.default_rng(seed)
    quad, region = random_grid(rng, m)
    kind = "line" if kind == "plane" and m < 2 else kind
    cases = [
        random_gaussian(rng, k, quad, region)
        for k in (kind, *KINDS)
        if not (k == "plane" and m < 2)
    ]
    if m == 3:  # scipy's trivariate CDF is slow: the full-rank kinds only where they are tested
        cases = cases[:1] + [c for c in cases[1:] if np.linalg.matrix_rank(c[1]) < 3][:3]
    W = gaussian_masses(
        quad, region, np.array([c[0] for c in cases]), np.array([c[1] for c in cases])
    )
    assert np.all(np.isfinite(W)) and W.min() >= 0.0
    mean, cov = cases[0]
    assert (
        abs(W[0].sum() - exact_box_probability(mean, cov, region.lower, region.upper)) <= MASS_TOL
    )


@pytest.mark.parametrize("scenario_file", ["paper_fig4.yaml", "paper_table1.yaml"])
def test_every_mass_of_the_shipped_scenarios_is_nonnegative_and_exact(scenario_file: str) -> None:
    """The issue that started this: 707 (fig4) and 1202 (Table I) negative weights, down to
    -1.23, and masses missing the exact probability by up to 7e-4."""
    sc = pn.load_scenario(SCENARIOS / scenario_file)
    quad = integration_grid(sc.region, sc.grid)
    means, covs = all_target_moments(sc)
    T1, N, m = means.shape
    W = gaussian_masses(quad, sc.region, means.reshape(-1, m), covs.reshape(-1, m, m))
    assert W.min() >= 0.0
    for g in range(0, T1 * N, 7):  # every seventh density of the run
        exact = exact_box_probability(
            means.reshape(-1, m)[g], covs.reshape(-1, m, m)[g], sc.region.lower, sc.region.upper
        )
        assert abs(W[g].sum() - exact) <= MASS_TOL, g


def test_a_batch_gives_what_each_density_gives_alone() -> None:
    """Densities computed together, repeated ones once: the same masses as one by one."""
    quad = integration_grid(REGION, Grid((17, 23), "midpoint"))
    rng = np.random.default_rng(5)
    cases = [random_gaussian(rng, k, quad, REGION) for k in KINDS for _ in range(2)]
    cases += cases[:4]  # repeated densities
    means, covs = np.array([c[0] for c in cases]), np.array([c[1] for c in cases])
    alone = [gaussian_node_masses(quad, REGION, mean, cov) for mean, cov in cases]
    together = gaussian_masses(quad, REGION, means, covs)
    for g in range(len(cases)):
        np.testing.assert_allclose(together[g], alone[g], atol=1e-15)
    # without repeats (no gather), a few at a time, and with a density far from Q (no mass)
    distinct = len(cases) - 4
    np.testing.assert_allclose(
        gaussian_masses(quad, REGION, means[:distinct], covs[:distinct]), alone[:distinct],
        atol=1e-15,
    )  # fmt: skip
    far = np.concatenate([means, [[1e6, -1e6]]]), np.concatenate([covs, [np.eye(2)]])
    small = gaussian_masses(quad, REGION, *far, batch=3 * quad.size)
    np.testing.assert_allclose(small[:-1], np.array(alone), atol=1e-15)
    assert np.all(small[-1] == 0.0)


# ---------------------------------------------------------------------------
# the moment deposit


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(0.0, 0.25), st.floats(0.01, 10.0))
def test_the_moment_deposit_keeps_mass_and_mean_and_the_variance_when_it_can(
    offset: float, var: float, mass: float
) -> None:
    """Three nodes 0, 1, 2 (spacing 1) around node 1: weights >= 0 always; mass and mean
    kept always; the variance kept whenever it is at least the linear deposit's."""
    var = min(var, 0.25 - offset**2)  # a cell's variance (Bhatia-Davis)
    M, S1, S2 = np.array([mass]), np.array([mass * offset]), np.array([mass * (var + offset**2)])
    W = moment_deposit(M, S1, S2, np.array([-1.0]), np.array([1.0]))[:, 0]
    assert W.shape == (3,) and np.all(-1e-15 * mass <= W)
    t = np.array([-1.0, 0.0, 1.0])
    assert W.sum() == pytest.approx(mass, rel=1e-12)
    assert (W * t).sum() == pytest.approx(mass * offset, rel=1e-9, abs=1e-12 * mass)
    if var >= abs(offset) - offset**2 + 1e-12:
        assert (W * t * t).sum() == pytest.approx(
            mass * (var + offset**2), rel=1e-9, abs=1e-12 * mass
        )
    else:  # the linear deposit: the least variance any nonnegative deposit keeping the mean has
        assert (W * t * t).sum() == pytest.approx(mass * abs(offset), rel=1e-9, abs=1e-12 * mass)


# ---------------------------------------------------------------------------
# what each kind of density becomes


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
def test_a_point_mass_integrates_the_multilinear_interpolant(rule: str) -> None:
    """A point mass is a linear deposit along each axis: the masses integrate exactly the
    multilinear interpolant of a function through the nodes (constant beyond the outermost
    nodes), computed here by scipy."""
    quad = integration_grid(REGION, Grid((12, 9), rule))

    def g(q: np.ndarray) -> np.ndarray:
        return np.cos(q[..., 0]) * np.exp(0.3 * q[..., 1]) + q[..., 0] * q[..., 1]

    values = g(quad.nodes).reshape(quad.shape)
    interp = RegularGridInterpolator(quad.axes, values, method="linear")
    rng = np.random.default_rng(2)
    for point in [*rng.uniform(-2.0, 2.0, (20, 2)), np.array([-1.99, 1.99]), np.array([0.0, -2.0])]:
        w = gaussian_node_masses(quad, REGION, point, np.zeros((2, 2)))
        inside = np.clip(point, [a[0] for a in quad.axes], [a[-1] for a in quad.axes])
        assert w.sum() == pytest.approx(1.0, abs=1e-14)
        assert w @ g(quad.nodes) == pytest.approx(float(interp(inside[None])[0]), abs=1e-12)
        assert np.count_nonzero(w) <= 4


def test_a_line_of_mass_keeps_its_exact_mass_and_lies_on_the_line() -> None:
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    h = float(quad.cell_width[0])
    for mean, direction, sd in (
        ([0.3, -0.2], [1.0, 0.5], 0.7),
        ([-1.9, 1.0], [0.0, 1.0], 2.0),
        ([1.5, 1.5], [1.0, -1.0], 1.5),
    ):
        v = np.array(direction) / np.linalg.norm(direction)
        cov = sd**2 * np.outer(v, v)
        w = gaussian_node_masses(quad, REGION, np.array(mean), cov)
        mass, _ = line_moments(REGION, np.array(mean), cov)
        assert w.min() >= 0.0 and w.sum() == pytest.approx(mass, abs=MASS_TOL)
        normal = np.array([-v[1], v[0]])
        off = np.abs((quad.nodes - mean) @ normal) > 2.5 * h
        assert np.all(w[off] == 0.0)


@pytest.mark.parametrize("rule, tol", [("midpoint", 1e-9), ("gauss-legendre", 1e-9)])
def test_a_resolved_density_inside_integrates_a_smooth_function_spectrally(
    rule: str, tol: float
) -> None:
    quad = integration_grid(REGION, Grid((40, 40), rule))
    mean, cov = np.array([0.2, -0.3]), np.array([[0.09, 0.02], [0.02, 0.05]])
    centre, prec = np.array([0.5, 0.1]), np.array([[1.5, 0.3], [0.3, 0.8]])
    w = gaussian_node_masses(quad, REGION, mean, cov)
    d = quad.nodes - centre
    g = np.exp(-0.5 * np.einsum("ki,ij,kj->k", d, prec, d))
    assert w @ g == pytest.approx(gaussian_product_integral(mean, cov, centre, prec), rel=tol)


@pytest.mark.parametrize("sd_cells", [1.0, 2.0, 4.0])
@pytest.mark.parametrize("depth", [-1.0, 0.0, 0.5, 2.0])
def test_a_density_cut_by_a_face_keeps_its_mass_mean_and_variance(
    sd_cells: float, depth: float
) -> None:
    """1-D, resolved, its mean ``depth`` sd from the face: the truncated normal's mass, mean
    and second moment (scipy's truncnorm) are what the masses carry."""
    region = Region(np.array([-2.0]), np.array([2.0]))
    quad = integration_grid(region, Grid((40,), "midpoint"))
    sd = sd_cells * float(quad.cell_width[0])
    mean = -2.0 + depth * sd
    w = gaussian_node_masses(quad, region, np.array([mean]), np.array([[sd * sd]]))
    a, b = (-2.0 - mean) / sd, (2.0 - mean) / sd
    mass = float(truncnorm.cdf(b, -np.inf, np.inf) - truncnorm.cdf(a, -np.inf, np.inf))
    first, second = truncnorm.stats(a, b, loc=mean, scale=sd, moments="mv")
    x = quad.axes[0]
    assert w.min() >= 0.0
    assert w.sum() == pytest.approx(mass, abs=1e-10)
    if depth < 0:  # mostly between the face and the outermost node: the mean moves by < h/2
        assert abs((w @ x) / w.sum() - float(first)) <= 0.5 * float(quad.cell_width[0])
        return
    assert (w @ x) / w.sum() == pytest.approx(float(first), abs=2e-4 * sd)
    variance = (w @ x**2) / w.sum() - ((w @ x) / w.sum()) ** 2
    assert variance == pytest.approx(float(second), rel=2e-2)


def test_mass_outside_the_region_is_zero() -> None:
    quad = integration_grid(REGION, Grid((16, 16), "midpoint"))
    for mean, cov in (
        ([30.0, 0.0], np.eye(2)),
        ([1e300, 1e300], np.eye(2)),
        ([0.0, -9.0], np.zeros((2, 2))),
    ):
        w = gaussian_node_masses(quad, REGION, np.array(mean), cov)
        assert np.all(w == 0.0)


def test_a_near_singular_covariance_with_a_round_off_eigenvalue_keeps_its_mass() -> None:
    """Exactly singular in exact arithmetic, its smaller eigenvalue +3.5e-18 in floating point."""
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    v = np.array([0.6, 0.8])
    cov = 0.04 * np.outer(v, v)
    cov[0, 0] += 3.5e-18
    w = gaussian_node_masses(quad, REGION, np.array([0.1, 0.1]), cov)
    assert w.min() >= 0.0
    assert w.sum() == pytest.approx(
        line_moments(REGION, np.array([0.1, 0.1]), 0.04 * np.outer(v, v))[0], abs=MASS_TOL
    )


def test_the_union_aggregate_sees_masses_in_zero_one() -> None:
    """Node masses are probabilities: each in [0, 1], so 1 - prod(1 - m) is one too."""
    quad = integration_grid(REGION, Grid((5, 5), "midpoint"))
    w = gaussian_masses(quad, REGION, np.array([[0.0, 0.0], [0.4, 0.4]]), np.zeros((2, 2, 2)))
    assert w.min() >= 0.0 and w.max() <= 1.0
    assert math.isclose(w.sum(), 2.0)
    union = aggregate_weights(w, "union")
    assert union.min() >= 0.0 and union.max() <= 1.0
    for bad in (-0.05, 1.2):  # what the cubic stencils once gave
        broken = w.copy()
        broken[0, 12] = bad
        with pytest.raises(InvariantError, match=r"union weights need node masses in \[0, 1\]"):
            aggregate_weights(broken, "union")

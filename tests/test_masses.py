"""Node masses of Gaussian densities (masses.py): exact mass and moments inside Q, for
wide, narrow, singular and point densities, against closed forms and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from factories import SCENARIOS
from references import (
    LATTICE_TOL,
    REGION,
    box_probability,
    gaussian_product_integral,
    line_moments,
    normal_cdf,
    rectangle_probability,
    weights_with,
)
from scipy import integrate
from scipy.stats import norm

import pursuit_nlp as pn
from pursuit_nlp import masses
from pursuit_nlp.masses import gaussian_masses, gaussian_node_masses
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Grid, Region
from pursuit_nlp.sensing import joint_detection_at
from pursuit_nlp.targets import all_target_moments


@pytest.mark.parametrize(
    "mean, cov",
    [
        ([0.03, -0.51], [[0.04, 0.01], [0.01, 0.09]]),  # resolved: density at the nodes
        ([0.33, 0.71], [[1e-4, 2e-5], [2e-5, 4e-4]]),  # much narrower than a cell
        ([-1.93, 0.2], [[9e-4, 0.0], [0.0, 0.02]]),  # narrow, straddling the face x = -2
    ],
)
def test_axis_aligned_masses_match_exact_box_probabilities(
    mean: list[float], cov: list[list[float]]
) -> None:
    """Total mass inside Q equals the product of 1-D normal probabilities (diagonal covariances),
    and the first moments are exact, so a linear function is integrated exactly."""
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    mu, C = np.array(mean), np.array(cov)
    w = gaussian_node_masses(quad, REGION, mu, C)
    if C[0, 1] == 0:
        assert w.sum() == pytest.approx(box_probability(mu, C, REGION), rel=1e-6)
    else:
        assert w.sum() == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(w @ quad.nodes, mu, atol=1e-6)


def test_point_mass_lands_in_its_cell() -> None:
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    w = gaussian_node_masses(quad, REGION, np.array([0.55, -0.55]), np.zeros((2, 2)))
    assert w.sum() == pytest.approx(1.0)
    # a point at a node carries all its mass there
    k = int(np.argmax(w))
    np.testing.assert_allclose(quad.nodes[k], [0.55, -0.55])
    assert w[k] == pytest.approx(1.0)
    # off a node: still total mass one, centred on the point (first moment exact)
    w = gaussian_node_masses(quad, REGION, np.array([0.5312, 1.2]), np.zeros((2, 2)))
    assert w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w @ quad.nodes, [0.5312, 1.2], atol=1e-12)


def test_line_mass_lands_on_the_line() -> None:
    """A rank-1 covariance along x = y: the mass sits at nodes on or beside the diagonal."""
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    w = gaussian_node_masses(quad, REGION, np.zeros(2), 0.5 * np.ones((2, 2)))
    sd = math.sqrt(0.5)
    b = 2 / sd
    exact = normal_cdf(b) - normal_cdf(-b)
    assert w.sum() == pytest.approx(exact, rel=1e-6)
    x, y = quad.nodes.T
    far = np.abs(x - y) > 0.45  # beyond the cubic stencil (4 nodes a side)
    assert np.abs(w[far]).sum() < 1e-12
    # E[x y; |x| < 2] for x = y ~ N(0, sd^2) is sd^2 (P(|z| < b) - 2 b phi(b)).  Each
    # quarter-cell piece keeps its exact mass and mean but not its spread (delta^2 / 12):
    # an O(h^2) error of ~1e-4 here.
    second = sd**2 * (exact - 2 * b * math.exp(-0.5 * b * b) / math.sqrt(2 * math.pi))
    assert w @ (x * y) == pytest.approx(second, rel=5e-4)


def test_line_mass_with_a_round_off_eigenvalue() -> None:
    """A line whose covariance ``v v^T`` is exactly singular, yet whose smaller eigenvalue
    comes out of ``eigh`` as +3.5e-18: it is narrow (not a lattice candidate to invert,
    which raised LinAlgError) and keeps its mass on the line."""
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    a, b = 0.17129774360790878, 0.29518429995030965
    cov = np.array([[a * a, a * b], [a * b, b * b]])
    assert np.linalg.eigvalsh(cov)[0] > 0
    mean = np.array([0.1, -0.2])
    w = gaussian_node_masses(quad, REGION, mean, cov)
    assert w.sum() == pytest.approx(1.0, abs=1e-9)
    x, y = quad.nodes.T
    # on the line b x - a y is constant; the cubic weights integrate a linear function exactly
    assert w @ (b * x - a * y) == pytest.approx(b * mean[0] - a * mean[1], abs=1e-9)


def test_mass_outside_the_region_is_zero() -> None:
    quad = integration_grid(REGION, Grid((20, 20), "midpoint"))
    for cov in (np.zeros((2, 2)), 0.01 * np.eye(2), np.eye(2)):
        w = gaussian_node_masses(quad, REGION, np.array([9.0, 9.0]), cov)
        assert np.abs(w).sum() < 1e-12


@pytest.mark.parametrize("scenario_file", ["paper_fig4.yaml", "paper_table1.yaml"])
def test_narrow_masses_match_exact_box_probabilities(scenario_file: str) -> None:
    """Every narrow (correlated) density of the shipped scenarios: the mass it leaves in Q
    against scipy's bivariate normal CDF, to 5e-6 (3e-6 measured); the same with pieces
    along every axis (``gauss_hermite=False``) to 1e-5.  With one point per piece at its
    mean, corners (both axes cut) were off by 2e-4."""
    sc = pn.load_scenario(SCENARIOS / scenario_file)
    quad = integration_grid(sc.region, sc.grid)
    means, covs = all_target_moments(sc)
    M, C = means.reshape(-1, 2), covs.reshape(-1, 2, 2)
    sd_min = np.sqrt(np.clip(np.linalg.eigvalsh(C)[:, 0], 0.0, None))
    idx = np.flatnonzero((sd_min > 0) & (sd_min < 0.1))
    assert idx.size >= 20
    node_masses = gaussian_masses(quad, sc.region, M[idx], C[idx])
    node_pieces = gaussian_masses(quad, sc.region, M[idx], C[idx], gauss_hermite=False)
    total, pieces = node_masses.sum(axis=1), node_pieces.sum(axis=1)
    # and the mass sits where the pieces put it (first and second moments of the mass in Q)
    for power in (1, 2):
        np.testing.assert_allclose(
            (node_masses @ quad.nodes**power) / total[:, None],
            (node_pieces @ quad.nodes**power) / pieces[:, None],
            atol=5e-4,
        )
    for k, g in enumerate(idx):
        exact = rectangle_probability(M[g], C[g], sc.region)
        assert abs(total[k] - exact) <= 5e-6
        assert abs(pieces[k] - exact) <= 1e-5  # the pieces alone (no Gauss-Hermite points)


@pytest.mark.parametrize("sd", [1e-9, 1e-6, 1e-3, 0.05])
def test_correlated_densities_at_a_face_keep_their_exact_mass(sd: float) -> None:
    """Correlated densities whose narrow axis sits on, or 3-5.45 sd outside, the face x = -2:
    finite node masses, and the mass inside Q is the exact 1-D tail probability."""
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    offsets = np.array([-5.45, -5.0, -3.0, 0.0])
    means = np.column_stack([-2.0 + offsets * sd, np.full(offsets.size, 0.3)])
    cov = np.array([[sd**2, 0.9 * sd * 0.05], [0.9 * sd * 0.05, 0.05**2]])
    node_masses = gaussian_masses(
        quad, REGION, means, np.broadcast_to(cov, (offsets.size, 2, 2)).copy()
    )
    assert np.all(np.isfinite(node_masses))
    exact = [1.0 - normal_cdf(-o) for o in offsets]  # P(x > -2) for x ~ N(-2 + o sd, sd^2)
    np.testing.assert_allclose(node_masses.sum(axis=1), exact, atol=1e-8)


def test_half_cell_pieces_agree_with_pieces_four_times_finer() -> None:
    """fig4's weights with half-cell pieces against eighth-of-a-cell pieces (``piece=0.125``):
    the coverage of random fleets differs by at most 1e-5 at any step (8.3e-7 measured with
    each piece's 2-point Gauss rule, 2.8e-6 with its mean -/+ its standard deviation, 5e-5
    with one point per quarter-cell piece)."""
    sc = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    quad = integration_grid(sc.region, sc.grid)
    weights = pn.coverage_weights(sc, quad)
    np.testing.assert_array_equal(weights_with(sc, quad), weights)  # the defaults: half cells
    fine = weights_with(sc, quad, piece=0.125)
    rng = np.random.default_rng(7)
    worst = 0.0
    for t in range(1, sc.steps + 1):
        for _ in range(5):
            P = rng.uniform(sc.region.lower, sc.region.upper, (sc.n_pursuers, sc.dim))
            detect = joint_detection_at(quad.nodes, P, sc.lambdas, sc.f0s)
            worst = max(worst, abs((weights[t] - fine[t]) @ detect))
    assert 0.0 < worst <= 1e-5


@pytest.mark.parametrize("a", [1.2, 1.5, 2.5])
def test_correlated_densities_resolved_on_the_lattice_are_evaluated_at_the_nodes(a: float) -> None:
    """Table I's covariance shape a [[1, 1.5], [1.5, 3]] (cells): its narrow axis is below a
    cell for a < 5.07, yet k^T S k >= a >= 1 for every integer k != 0, so by Poisson
    summation the node values are accurate.  They go that way (not through the pieces),
    and integrate a smooth function to 1e-8 of the closed form; the same density with
    a = 0.8 (k = (1, 0) sees it narrow) is still pieced."""
    quad = integration_grid(REGION, Grid((40, 40), "midpoint"))
    h = float(quad.cell_width[0])
    shape = np.array([[1.0, 1.5], [1.5, 3.0]])
    mean = np.array([0.13, -0.21])
    centre, prec = np.array([0.4, -0.1]), np.array([[3.0, 0.5], [0.5, 2.0]])
    g = np.exp(-0.5 * np.einsum("ki,ij,kj->k", quad.nodes - centre, prec, quad.nodes - centre))
    for scale, resolved in ((a, True), (0.8, False)):
        cov = scale * h * h * shape
        eig = np.linalg.eigvalsh(cov)
        assert np.sqrt(eig.min()) < h  # the old test: narrow
        got = masses._resolved(quad, REGION, mean[None], cov[None], eig[None])
        assert bool(got[0]) is resolved
        if resolved:
            node_masses = gaussian_node_masses(quad, REGION, mean, cov)
            exact = gaussian_product_integral(mean, cov, centre, prec)
            assert abs(node_masses @ g - exact) <= 1e-8 * exact
    # a face within 5.5 sd, or the Gauss-Legendre rule (no lattice): pieced as before
    cov = a * h * h * shape
    eig = np.linalg.eigvalsh(cov)[None]
    assert not masses._resolved(quad, REGION, np.array([[-1.95, 0.0]]), cov[None], eig)[0]
    gl = integration_grid(REGION, Grid((40, 40), "gauss-legendre"))
    assert not gl.lattice and not masses._resolved(gl, REGION, mean[None], cov[None], eig)[0]


@pytest.mark.parametrize(
    ("cells", "seed"), [((50,), 0), ((40, 40), 1), ((30, 60), 2), ((12, 15, 10), 3)]
)
def test_running_products_equal_one_exp_per_node(cells: tuple[int, ...], seed: int) -> None:
    """Resolved densities (random, correlated, some far outside Q so that lines start
    underflowing) by running products along the last axis: the same node masses as one
    exp per node (``running_products=False``), to 1e-12 of each mass."""
    rng = np.random.default_rng(seed)
    m = len(cells)
    region = Region(np.full(m, -2.0), np.full(m, 2.0))
    quad = integration_grid(region, Grid(cells, "midpoint"))
    A = rng.normal(size=(120, m, m))
    covs = A @ A.transpose(0, 2, 1) * rng.uniform(0.003, 0.5, (120, 1, 1)) + 0.005 * np.eye(m)
    means = rng.uniform(-4.0, 4.0, (120, m))
    s, V = np.linalg.eigh(covs)
    fast = masses._node_masses(quad, means, s, V, running_products=True)
    slow = masses._node_masses(quad, means, s, V, running_products=False)
    assert np.all(fast >= 0.0)
    big = slow > 1e-250
    np.testing.assert_allclose(fast[big], slow[big], rtol=1e-12, atol=0)
    assert np.all(np.abs(fast[~big] - slow[~big]) <= 1e-240)
    # through gaussian_masses: the densities that are resolved (every sd at least a cell)
    wide = np.sqrt(s.min(axis=1)) >= quad.cell_width.max()
    assert wide.any()
    by_products = gaussian_masses(quad, region, means[wide], covs[wide])
    by_exp = gaussian_masses(quad, region, means[wide], covs[wide], running_products=False)
    np.testing.assert_allclose(by_products, by_exp, rtol=1e-12, atol=1e-30)
    np.testing.assert_allclose(by_exp, slow[wide], rtol=1e-12, atol=1e-30)


@pytest.mark.parametrize("sd_cells", [0.05, 0.3])
@pytest.mark.parametrize("depth", [0.0, 0.5, 2.0])
def test_pieces_integrate_a_cubic_exactly_at_a_face(sd_cells: float, depth: float) -> None:
    """1-D narrow densities on or near the face x = -2: the cubic interpolant of a cubic is
    the cubic itself, and each half-cell piece's 2-point Gauss rule integrates it exactly,
    so the node masses integrate it to 1e-9 of scipy's quad (what is left is the tail
    beyond 5.5 sd); the piece's mean -/+ its standard deviation, as before, erred by up
    to 5e-8."""
    region = Region(np.array([-2.0]), np.array([2.0]))
    quad = integration_grid(region, Grid((40,), "midpoint"))
    sd = sd_cells * float(quad.cell_width[0])
    mu = -2.0 + depth * sd

    def cubic(x: np.ndarray) -> np.ndarray:
        return 1.0 + 0.5 * x - 0.8 * x**2 + 0.3 * x**3

    node_masses = gaussian_masses(quad, region, np.array([[mu]]), np.array([[[sd * sd]]]))[0]
    exact = integrate.quad(
        lambda x: norm.pdf(x, mu, sd) * cubic(x),
        -2.0,
        mu + 12 * sd,
        epsabs=1e-15,
        epsrel=1e-13,
        limit=200,
    )[0]
    assert abs(node_masses @ cubic(quad.axes[0]) - exact) <= 1e-9 * abs(exact)


@pytest.mark.parametrize(
    "lower, upper, cells, mean, direction",
    [
        pytest.param([-2, -2], [2, 2], 16, [0.0, 1.9], [1, 1], id="2-D-diagonal"),
        pytest.param([-2, -2], [2, 2], 16, [0.3, 1.8], [1, 2], id="2-D-steep"),
        pytest.param([-2, -2], [2, 2], 16, [1.9, 0.0], [-1, 1], id="2-D-first-axis"),
        pytest.param([-1, -1, -1], [1, 1, 1], 8, [0.1, -0.2, 0.85], [1, -1, 2], id="3-D"),
    ],
)
def test_a_line_of_mass_crossing_a_face_is_cut_exactly(
    lower: list[float], upper: list[float], cells: int, mean: list[float], direction: list[float]
) -> None:
    """A singular density whose line leaves Q near its mean, through a face of a later
    axis: the mass inside and its first moment are exact.  (They used to be decided at
    quarter-cell pieces' centres: 4 % too much mass in the first case.)"""
    region = Region(np.array(lower, float), np.array(upper, float))
    quad = integration_grid(region, Grid((cells,) * region.dim, "midpoint"))
    v = np.array(direction, float) / np.linalg.norm(direction)
    mu, cov = np.array(mean), 0.3**2 * np.outer(v, v)
    w = gaussian_node_masses(quad, region, mu, cov)
    mass, first = line_moments(region, mu, cov)
    assert 0.4 < mass < 0.99
    assert w.sum() == pytest.approx(mass, abs=LATTICE_TOL)
    np.testing.assert_allclose(w @ quad.nodes, first, atol=LATTICE_TOL)

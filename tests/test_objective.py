"""The coverage objective (eq. 13): accuracy, derivatives (eq. 17) and graph size."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from factories import small_dict
from scipy.stats import multivariate_normal

import pursuit_nlp as pn
from pursuit_nlp.objective import (
    CoverageObjective,
    coverage_derivatives,
    coverage_function,
    coverage_gradient_eq17,
    coverage_value,
)
from pursuit_nlp.sensing import joint_detection_at

REF_CELLS = 1200


def _fine_reference(sc: pn.Scenario, t: int, position_sets: list[np.ndarray]) -> list[float]:
    """Independent reference: the midpoint rule on 1200 x 1200 cells (h = 1/300, at least
    9 points per standard deviation at t = 1) of the scipy Gaussian densities summed over
    targets, times eq. 8 -- no code shared with the package's quadrature."""
    lo, hi = sc.region.lower, sc.region.upper
    axes = [np.linspace(lo[a], hi[a], REF_CELLS + 1) for a in range(2)]
    centres = [0.5 * (x[1:] + x[:-1]) for x in axes]
    X, Y = np.meshgrid(*centres, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], axis=-1)
    cell = np.prod((hi - lo) / REF_CELLS)
    mu, cov = pn.target_moments(sc, t)
    dens = sum(multivariate_normal(mu[i], cov[i]).pdf(pts) for i in range(sc.n_targets))
    return [float(dens @ joint_detection_at(pts, P, sc.lambdas, sc.f0s) * cell) for P in position_sets]


@pytest.mark.parametrize("t", [1, 2, 3, 10, 30])
def test_expected_coverage_matches_fine_reference(fig4: pn.Scenario, t: int) -> None:
    rng = np.random.default_rng(100 + t)
    sets = [fig4.initial_positions] + [rng.uniform(-2, 2, (3, 2)) for _ in range(3)]
    ref = _fine_reference(fig4, t, sets)
    for P, r in zip(sets, ref, strict=True):
        assert pn.expected_coverage(fig4, t, P) == pytest.approx(r, rel=1e-3)


def test_casadi_value_equals_numpy(fig4: pn.Scenario) -> None:
    obj = CoverageObjective(fig4)
    W = obj.weights()
    rng = np.random.default_rng(0)
    for t in (1, 15, 30):
        P = rng.uniform(-2, 2, (3, 2))
        symbolic = float(obj.function(P.T, W[t]))
        assert symbolic == pytest.approx(obj.value(W[t], P), rel=1e-12)
        assert symbolic == pytest.approx(pn.expected_coverage(fig4, t, P), rel=1e-12)


def _derivatives(obj: CoverageObjective) -> tuple[ca.Function, ca.Function]:
    P = ca.MX.sym("P", obj.scenario.dim, obj.scenario.n_pursuers)
    W = ca.MX.sym("W", obj.quad.size)
    x = ca.vec(P)
    H = obj.function(P, W)
    grad = ca.Function("g", [P, W], [ca.gradient(H, x)])
    hess = ca.Function("h", [P, W], [ca.hessian(H, x)[0]])
    return grad, hess


def test_gradient_eq17_and_finite_differences(fig4: pn.Scenario) -> None:
    obj = CoverageObjective(fig4)
    W = obj.weights()[5]
    grad, _ = _derivatives(obj)
    rng = np.random.default_rng(1)
    for _ in range(3):
        P = rng.uniform(-2, 2, (3, 2))
        g_ad = np.asarray(grad(P.T, W)).reshape(3, 2)           # vec is column-major: (m, n)
        g_17 = coverage_gradient_eq17(obj.nodes, W, P, obj.lams, obj.f0s)
        np.testing.assert_allclose(g_ad, g_17, rtol=1e-10, atol=1e-12)
        eps = 1e-6
        g_fd = np.zeros_like(P)
        for i in range(3):
            for a in range(2):
                E = np.zeros_like(P)
                E[i, a] = eps
                g_fd[i, a] = (obj.value(W, P + E) - obj.value(W, P - E)) / (2 * eps)
        np.testing.assert_allclose(g_17, g_fd, rtol=1e-6, atol=1e-8)


def test_hessian_matches_finite_differences_of_gradient(fig4: pn.Scenario) -> None:
    obj = CoverageObjective(fig4)
    W = obj.weights()[10]
    grad, hess = _derivatives(obj)
    P = np.array([[0.1, 1.7], [-0.9, 0.8], [1.2, -0.3]])
    H = np.asarray(hess(P.T, W))
    np.testing.assert_allclose(H, H.T, atol=1e-12)
    eps = 1e-6
    x0 = P.T.ravel(order="F")  # the same order as ca.vec of the (m, n) matrix
    H_fd = np.zeros((6, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = eps
        gp = np.asarray(grad((x0 + e).reshape(2, 3, order="F"), W)).ravel()
        gm = np.asarray(grad((x0 - e).reshape(2, 3, order="F"), W)).ravel()
        H_fd[:, j] = (gp - gm) / (2 * eps)
    np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("shape", [(7,), (9, 6), (5, 4, 3)])
def test_separable_derivatives_equal_casadi_ad(shape: tuple[int, ...]) -> None:
    """The planner's value, gradient and Hessian (per-axis factors, nested loops, hand-written
    derivatives) against CasADi's AD of the plain per-node function, on uneven grids in 1-3
    dimensions with pursuers of different sensors."""
    rng = np.random.default_rng(len(shape))
    axes = [np.sort(rng.uniform(-1.0, 1.0, k)) for k in shape]
    nodes = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=-1)
    m, n = len(shape), 3
    lams, f0s = np.array([0.7, 2.0, 1.3]), np.array([1.0, 0.6, 0.9])
    H = coverage_function(nodes, lams, f0s)
    P, W = ca.MX.sym("P", m, n), ca.MX.sym("W", nodes.shape[0])
    h, g = ca.hessian(H(P, W), ca.vec(P))
    reference = ca.Function("ref", [P, W], [H(P, W), g, h])
    value, gradient, hessian = coverage_derivatives(axes, lams, f0s)
    for _ in range(3):
        Pv, Wv = rng.uniform(-1.2, 1.2, (m, n)), rng.uniform(0.0, 1.0, nodes.shape[0])
        r_val, r_grad, r_hess = (np.asarray(x) for x in reference(Pv, Wv))
        v2, g2 = gradient(Pv, Wv)
        np.testing.assert_allclose(float(value(Pv, Wv)), r_val.item(), rtol=1e-13)
        np.testing.assert_allclose(float(v2), r_val.item(), rtol=1e-13)
        np.testing.assert_allclose(np.asarray(g2).ravel(), r_grad.ravel(), rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(np.asarray(hessian(Pv, Wv)), r_hess, rtol=1e-11, atol=1e-13)


def test_graph_does_not_grow_with_targets_or_cells() -> None:
    one = small_dict()
    one["targets"]["list"] = one["targets"]["list"][:1]
    ten = small_dict()
    ten["targets"]["list"] = [dict(ten["targets"]["list"][i % 2], x0=[0.1 * i, 0.0]) for i in range(10)]
    fine = small_dict(grid={"cells": [64, 64]})
    sizes = {k: CoverageObjective(pn.load_scenario(d)).function.n_nodes() for k, d in
             {"one": one, "ten": ten, "fine": fine}.items()}
    assert sizes["one"] == sizes["ten"] == sizes["fine"]
    # and the value does depend on the targets (the weights), through the parameter only
    sc1, sc10 = pn.load_scenario(one), pn.load_scenario(ten)
    P = sc1.initial_positions
    assert pn.expected_coverage(sc10, 2, P) > pn.expected_coverage(sc1, 2, P)


def test_expected_coverage_checks_shape(fig4: pn.Scenario) -> None:
    with pytest.raises(ValueError, match=r"positions: must have shape \(3, 2\)"):
        pn.expected_coverage(fig4, 1, np.zeros((2, 2)))


def test_coverage_value_limits() -> None:
    """No weight, no coverage; a pursuer on a point mass with f0 = 1 covers it fully."""
    nodes = np.array([[0.0, 0.0], [1.0, 0.0]])
    lams, f0s = np.array([2.0]), np.array([1.0])
    assert coverage_value(nodes, np.zeros(2), np.array([[0.0, 0.0]]), lams, f0s) == 0.0
    assert coverage_value(nodes, np.array([1.0, 0.0]), np.array([[0.0, 0.0]]), lams, f0s) == 1.0


@pytest.mark.parametrize("cells", [(30,), (17, 23), (6, 7, 5)])
def test_values_on_the_grid_equal_eq8_at_every_node(cells: tuple[int, ...]) -> None:
    """The factorised sensor of ``coverage_values_on_grid`` (one exp per pursuer and axis
    value) against eq. 8 at every node (``coverage_values``), with pursuers of their own
    lambda and f0, some outside Q, over several steps: equal to 1e-12."""
    from pursuit_nlp.objective import coverage_values, coverage_values_on_grid
    from pursuit_nlp.quadrature import integration_grid
    from pursuit_nlp.scenario import Grid, Region

    rng = np.random.default_rng(len(cells))
    m = len(cells)
    quad = integration_grid(Region(np.full(m, -2.0), np.full(m, 2.0)), Grid(cells, "midpoint"))
    W = rng.uniform(0.0, 1.0, (7, quad.size))
    P = rng.uniform(-2.5, 2.5, (7, 4, m))
    lams, f0s = np.array([0.25, 1.0, 2.0, 0.5]), np.array([1.0, 0.8, 0.95, 0.6])
    np.testing.assert_allclose(coverage_values_on_grid(quad.axes, W, P, lams, f0s),
                               coverage_values(quad.nodes, W, P, lams, f0s), rtol=1e-12, atol=0)

"""The coverage objective of eq. 13 (objective.py): accuracy against a fine reference, the
derivatives against eq. 17, CasADi's AD and finite differences, and the sensing constants
as inputs (one compiled function for every sensor)."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from factories import small_dict
from references import central_differences, coverage_at_nodes, fine_coverage, outputs

import pursuit_nlp as pn
import pursuit_nlp.objective as objective_module
from pursuit_nlp.compiled import compile_functions
from pursuit_nlp.objective import (
    CoverageObjective,
    coverage_derivatives,
    coverage_function,
    coverage_gradient_eq17,
    coverage_value,
    coverage_values,
)
from pursuit_nlp.patch_coverage import dense_functions, kernel_available
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Grid, Pursuer, Region, Sensing


@pytest.mark.parametrize("t", [1, 2, 3, 10, 30])
def test_expected_coverage_matches_fine_reference(fig4: pn.Scenario, t: int) -> None:
    rng = np.random.default_rng(100 + t)
    sets = [fig4.initial_positions] + [rng.uniform(-2, 2, (3, 2)) for _ in range(3)]
    ref = fine_coverage(fig4, t, sets)
    for P, r in zip(sets, ref, strict=True):
        assert pn.expected_coverage(fig4, t, P) == pytest.approx(r, rel=1e-3)


def test_casadi_value_equals_numpy(fig4: pn.Scenario) -> None:
    obj = CoverageObjective(fig4)
    W = obj.weights()
    rng = np.random.default_rng(0)
    for t in (1, 15, 30):
        P = rng.uniform(-2, 2, (3, 2))
        symbolic = float(obj.function(P.T, W[t], obj.lams, obj.f0s))
        assert symbolic == pytest.approx(obj.value(W[t], P), rel=1e-12)
        assert symbolic == pytest.approx(pn.expected_coverage(fig4, t, P), rel=1e-12)


def _derivatives(obj: CoverageObjective) -> tuple[ca.Function, ca.Function]:
    """CasADi's AD of the reference form: gradient and Hessian w.r.t. ``vec(P)``."""
    P = ca.MX.sym("P", obj.scenario.dim, obj.scenario.n_pursuers)
    W = ca.MX.sym("W", obj.quad.size)
    x = ca.vec(P)
    H = obj.function(P, W, obj.lams, obj.f0s)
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
        g_ad = np.asarray(grad(P.T, W)).reshape(3, 2)  # vec is column-major: (m, n)
        g_17 = coverage_gradient_eq17(obj.nodes, W, P, obj.lams, obj.f0s)
        np.testing.assert_allclose(g_ad, g_17, rtol=1e-10, atol=1e-12)
        g_fd = central_differences(lambda Q: obj.value(W, Q), P, 1e-6)
        np.testing.assert_allclose(g_17, g_fd, rtol=1e-6, atol=1e-8)


def test_hessian_matches_finite_differences_of_gradient(fig4: pn.Scenario) -> None:
    obj = CoverageObjective(fig4)
    W = obj.weights()[10]
    grad, hess = _derivatives(obj)
    P = np.array([[0.1, 1.7], [-0.9, 0.8], [1.2, -0.3]])
    H = np.asarray(hess(P.T, W))
    np.testing.assert_allclose(H, H.T, atol=1e-12)
    x0 = P.T.ravel(order="F")  # the same order as ca.vec of the (m, n) matrix
    H_fd = central_differences(
        lambda x: np.asarray(grad(x.reshape(2, 3, order="F"), W)).ravel(), x0, 1e-6
    )
    np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("shape", [(7,), (9, 6), (5, 4, 3)])
def test_separable_derivatives_equal_casadi_ad(shape: tuple[int, ...]) -> None:
    """The planner's value, gradient and Hessian (per-axis factors, nested loops, hand-written
    derivatives) against CasADi's AD of the plain per-node function, on uneven grids in 1-3
    dimensions with pursuers of different sensors; the sensors are inputs, so the same
    functions serve two fleets of other sensors."""
    rng = np.random.default_rng(len(shape))
    axes = [np.sort(rng.uniform(-1.0, 1.0, k)) for k in shape]
    nodes = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=-1)
    m, n = len(shape), 3
    H = coverage_function(nodes, n)
    P, W = ca.MX.sym("P", m, n), ca.MX.sym("W", nodes.shape[0])
    lam, f0 = ca.MX.sym("lam", n), ca.MX.sym("f0", n)
    h, g = ca.hessian(H(P, W, lam, f0), ca.vec(P))
    reference = ca.Function("ref", [P, W, lam, f0], [H(P, W, lam, f0), g, h])
    value, gradient, hessian = coverage_derivatives(axes, n)
    sensors = [
        (np.array([0.7, 2.0, 1.3]), np.array([1.0, 0.6, 0.9])),
        (np.array([0.25, 0.25, 4.0]), np.array([0.5, 1.0, 1.0])),
    ]
    for lams, f0s in sensors:
        for _ in range(3):
            Pv, Wv = rng.uniform(-1.2, 1.2, (m, n)), rng.uniform(0.0, 1.0, nodes.shape[0])
            r_val, r_grad, r_hess = (np.asarray(x) for x in reference(Pv, Wv, lams, f0s))
            v2, g2 = gradient(Pv, Wv, lams, f0s)
            np.testing.assert_allclose(float(value(Pv, Wv, lams, f0s)), r_val.item(), rtol=1e-13)
            np.testing.assert_allclose(float(v2), r_val.item(), rtol=1e-13)
            np.testing.assert_allclose(
                np.asarray(g2).ravel(), r_grad.ravel(), rtol=1e-11, atol=1e-13
            )
            np.testing.assert_allclose(
                np.asarray(hessian(Pv, Wv, lams, f0s)), r_hess, rtol=1e-11, atol=1e-13
            )
            # and the value is eq. 13 by NumPy, eq. 8 at every node
            assert float(value(Pv, Wv, lams, f0s)) == pytest.approx(
                coverage_value(nodes, Wv, Pv.T, lams, f0s), rel=1e-12
            )


@pytest.mark.skipif(not kernel_available(), reason="the kernel needs a C compiler")
@pytest.mark.parametrize(
    ("shape", "n"), [((7,), 1), ((7,), 3), ((9, 6), 3), ((9, 6), 5), ((5, 4, 3), 3)]
)
def test_kernel_functions_equal_the_generated_ones(shape: tuple[int, ...], n: int) -> None:
    """The kernel on the whole grid (what the planner uses with a compiler) against CasADi's
    generated functions: random points and sensors, pursuers exactly on nodes with f0 = 1
    (a miss factor exactly zero: the kernel's plain path), and an input CasADi passes as
    NULL (a zero weight vector)."""
    rng = np.random.default_rng(7 * len(shape) + n)
    axes = [np.sort(rng.uniform(-1.0, 1.0, k)) for k in shape]
    m, K = len(shape), int(np.prod(shape))
    kernel = dense_functions(axes, n)
    assert kernel is not None
    reference = coverage_derivatives(axes, n)
    assert [f.name() for f in kernel] == [f.name() for f in reference]
    assert [f.name_in() for f in kernel] == [f.name_in() for f in reference]
    assert [f.name_out() for f in kernel] == [f.name_out() for f in reference]
    cases = []
    for _ in range(4):
        lams, f0s = rng.uniform(0.2, 4.0, n), rng.uniform(0.3, 1.0, n)
        cases.append((rng.uniform(-1.2, 1.2, (m, n)), rng.uniform(0.0, 1.0, K), lams, f0s))
    on_nodes = np.array([[ax[rng.integers(ax.size)] for ax in axes] for _ in range(n)]).T
    cases.append((on_nodes, rng.uniform(0.0, 1.0, K), rng.uniform(0.2, 4.0, n), np.ones(n)))
    for P, W, lams, f0s in cases:
        for mine, ref in zip(kernel, reference, strict=True):
            got, want = outputs(mine, P, W, lams, f0s), outputs(ref, P, W, lams, f0s)
            for a, b in zip(got, want, strict=True):
                scale = max(float(np.abs(b).max()), 1.0)
                np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-13 * scale)
    # a zero input reaches an external function as NULL
    P, _, lams, f0s = cases[0]
    zero = ca.MX(K, 1)
    call = ca.Function("z", [], [kernel[1](P, zero, lams, f0s)[1], kernel[2](P, zero, lams, f0s)])
    assert all(np.all(np.asarray(v) == 0.0) for v in call.call([]))


@pytest.mark.skipif(not kernel_available(), reason="the kernel needs a C compiler")
def test_kernel_functions_answer_each_call_for_its_own_point() -> None:
    """The kernel keeps what it computed at the last point for the next calls there: in a
    random order of calls, at points that differ in one input only (a position, one weight,
    a sensor), every answer equals the generated functions' at that call's point."""
    rng = np.random.default_rng(11)
    axes = [np.sort(rng.uniform(-1.0, 1.0, k)) for k in (8, 5)]
    n, K = 3, 40
    kernel, reference = dense_functions(axes, n), coverage_derivatives(axes, n)
    assert kernel is not None
    P, W = rng.uniform(-1.0, 1.0, (2, n)), rng.uniform(0.0, 1.0, K)
    lams, f0s = rng.uniform(0.5, 3.0, n), rng.uniform(0.5, 1.0, n)
    points = [(P, W, lams, f0s)]
    P2 = P.copy()
    P2[1, 2] += 1e-6
    W2 = W.copy()
    W2[17] += 1e-3
    points += [(P2, W, lams, f0s), (P, W2, lams, f0s), (P, W, lams, f0s * 0.99)]
    for _ in range(60):
        point = points[rng.integers(len(points))]
        which = int(rng.integers(3))
        got, want = outputs(kernel[which], *point), outputs(reference[which], *point)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-14)


@pytest.mark.skipif(not kernel_available(), reason="the kernel needs a C compiler")
def test_a_grid_too_large_for_the_kernels_memory_gets_the_generated_functions(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Beyond the kernel's work bound there is no kernel function, and the objective takes
    CasADi's generated ones, with the values of eq. 13."""
    import pursuit_nlp.patch_coverage as pc

    axes = [np.linspace(-1.0, 1.0, 6), np.linspace(-1.0, 1.0, 5)]
    assert dense_functions(axes, 3) is not None
    monkeypatch.setattr(pc, "DENSE_VALUES", (3 + 5) * 30 - 1)
    assert dense_functions(axes, 3) is None
    sc = pn.load_scenario(small_dict(grid={"cells": [7, 9]}))
    monkeypatch.setattr(pc, "DENSE_VALUES", 10)
    generated: list[list[ca.Function]] = []

    def compile_and_count(funcs: list[ca.Function], prefix: str) -> tuple[list, bool]:
        generated.append(funcs)
        return compile_functions(funcs, prefix)

    monkeypatch.setattr(objective_module, "compile_functions", compile_and_count)
    monkeypatch.setattr(objective_module, "_DERIVATIVES", {})  # nothing kept from before
    obj = CoverageObjective(sc)
    (value, _, _), compiled = obj.derivatives()
    assert len(generated) == 1 and [f.name() for f in generated[0]] == [
        "coverage_val",
        "coverage_grad",
        "coverage_hess",
    ]
    assert value.name() == "coverage_val" and compiled
    W = obj.weights()[2]
    P = np.array([[0.3, -0.2], [-1.0, 0.5]])
    assert float(value(P.T, W, obj.lams, obj.f0s)) == pytest.approx(obj.value(W, P), rel=1e-12)


def test_objectives_of_other_sensors_share_their_compiled_functions(small: pn.Scenario) -> None:
    """The derivatives depend on the grid and the fleet's size only: a fleet of other
    sensors gets the same (compiled) functions, and its own values through their inputs."""
    sharp = tuple(Pursuer(p.s0, Sensing(2.0, 0.7)) for p in small.pursuers)
    other = dataclasses.replace(small, pursuers=sharp)
    a, b = CoverageObjective(small), CoverageObjective(other)
    assert a.derivatives()[0] is b.derivatives()[0]
    value = a.derivatives()[0][0]
    W = a.weights()[3]
    P = np.array([[0.3, -0.2], [-1.0, 0.5]])
    for obj in (a, b):
        assert float(value(P.T, W, obj.lams, obj.f0s)) == pytest.approx(obj.value(W, P), rel=1e-12)
    assert b.value(W, P) != pytest.approx(a.value(W, P), rel=1e-3)


def test_graph_does_not_grow_with_targets_or_cells() -> None:
    one = small_dict()
    one["targets"]["list"] = one["targets"]["list"][:1]
    ten = small_dict()
    ten["targets"]["list"] = [
        dict(ten["targets"]["list"][i % 2], x0=[0.1 * i, 0.0]) for i in range(10)
    ]
    fine = small_dict(grid={"cells": [64, 64]})
    sizes = {
        k: CoverageObjective(pn.load_scenario(d)).function.n_nodes()
        for k, d in {"one": one, "ten": ten, "fine": fine}.items()
    }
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
    """The factorised sensor of ``coverage_values`` (one exp per pursuer and axis value)
    against eq. 8 at every node, with pursuers of their own lambda and f0, some outside Q,
    over several steps: equal to 1e-12."""
    rng = np.random.default_rng(len(cells))
    m = len(cells)
    quad = integration_grid(Region(np.full(m, -2.0), np.full(m, 2.0)), Grid(cells, "midpoint"))
    W = rng.uniform(0.0, 1.0, (7, quad.size))
    P = rng.uniform(-2.5, 2.5, (7, 4, m))
    lams, f0s = np.array([0.25, 1.0, 2.0, 0.5]), np.array([1.0, 0.8, 0.95, 0.6])
    np.testing.assert_allclose(
        coverage_values(quad.axes, W, P, lams, f0s),
        coverage_at_nodes(quad.nodes, W, P, lams, f0s),
        rtol=1e-12,
        atol=0,
    )

"""The patch coverage (pursuit_nlp.patches, patch_coverage): value, gradient and Hessian
against the dense evaluation of eq. 13, eq. 17 and finite differences, on random plans."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

import pursuit_nlp as pn
from pursuit_nlp import patches as pt
from pursuit_nlp.objective import coverage_gradient_eq17, coverage_value
from pursuit_nlp.patch_coverage import PatchKernel, kernel_available
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.weights import step_weights
from tests.factories import one_dimensional, swarm, three_dimensional

pytestmark = pytest.mark.skipif(
    not kernel_available(), reason="the patch kernel needs a C compiler"
)

SC = pn.load_scenario(swarm(n=12, cells=200))
QUAD = integration_grid(SC.region, SC.grid)
KERNEL = PatchKernel(QUAD.axes)


def _plan(scenario, quad, rng, lams, f0s, step=2):
    """A random plan inside the first window's reach boxes, its weights and patches."""
    W = step_weights(scenario, quad, step)
    lo, hi = pt.reach_boxes(scenario.dynamics, scenario.initial_states, scenario.region, 1)
    pos = rng.uniform(lo[0], hi[0])
    first, last = pt.patch_ranges(quad.axes, lo[0], hi[0], pt.truncation_radius(lams, f0s))
    return pos, W, first, last


@settings(max_examples=25, deadline=None)
@given(
    seed=hs.integers(0, 2**31 - 1),
    lam=hs.floats(0.5, 4.0),
    f0=hs.floats(0.3, 1.0),
    step=hs.integers(1, 4),
)
def test_value_and_gradient_equal_the_dense_evaluation(seed, lam, f0, step):
    rng = np.random.default_rng(seed)
    n = SC.n_pursuers
    lams, f0s = lam * rng.uniform(0.5, 1.5, n), np.minimum(1.0, f0 * rng.uniform(0.8, 1.2, n))
    pos, W, first, last = _plan(SC, QUAD, rng, lams, f0s, step)
    pairs = sorted(pt.overlapping_pairs(first, last))
    out = KERNEL.evaluate(pos, W, lams, f0s, first, last, pairs, hessian=False)
    dense = coverage_value(QUAD.nodes, W, pos, lams, f0s)
    assert abs(out["H"] - dense) <= 1e-6 * abs(dense)
    assert abs(out["H"] - dense) <= pt.error_bound(first, last, QUAD.shape, W) + 1e-13 * dense
    grad = coverage_gradient_eq17(QUAD.nodes, W, pos, lams, f0s)
    # the truncation's own error on the gradient, which matters for a plan whose gradient is
    # tiny anyway (every sensor far from the weights): on the weight outside patch j, sensor
    # j's dropped terms 2 lam_j d f_j(d), d >= r_j, are below 2 lam_j r_j eps; outside patch
    # i, dropping f_i < eps changes j's term by at most eps |grad f_j| <= eps sqrt(2 lam_j / e)
    grid = W.reshape((1,) * (pt.AXES - SC.dim) + QUAD.shape)
    outside = W.sum() - np.array(
        [grid[f[0] : la[0], f[1] : la[1], f[2] : la[2]].sum() for f, la in zip(first, last)]
    )
    r = pt.truncation_radius(lams, f0s)
    cut = pt.EPS * (2 * lams * r * outside + np.sqrt(2 * lams / np.e) * outside.sum())
    tol = 1e-8 * np.abs(grad).max() + cut[:, None]
    assert np.all(np.abs(out["grad"] - grad) <= tol), np.abs(out["grad"] - grad) / tol
    assert out["H"] == pytest.approx(KERNEL.value(pos, W, lams, f0s, first, last), rel=1e-14)


def test_the_truncation_is_felt_and_bounded():
    """The patches really leave nodes out (the bound is not vacuous), and stay within it."""
    rng = np.random.default_rng(3)
    pos, W, first, last = _plan(SC, QUAD, rng, SC.lambdas, SC.f0s)
    cells = np.prod(last - first, axis=1)
    assert cells.min() < 0.4 * QUAD.size and cells.max() < 0.8 * QUAD.size
    assert 0 < pt.error_bound(first, last, QUAD.shape, W) <= SC.n_pursuers * pt.EPS * W.sum()
    # a sensor made wide enough to reach past its patch gets cut: the dense value differs
    lams = np.full(SC.n_pursuers, 1e-3)
    out = KERNEL.value(pos, W, lams, SC.f0s, first, last)
    assert abs(out - coverage_value(QUAD.nodes, W, pos, lams, SC.f0s)) > 1e-6


def test_hessian_blocks_match_finite_differences_of_the_gradient():
    rng = np.random.default_rng(7)
    pos, W, first, last = _plan(SC, QUAD, rng, SC.lambdas, SC.f0s)
    pairs = sorted(pt.overlapping_pairs(first, last))
    out = KERNEL.evaluate(pos, W, SC.lambdas, SC.f0s, first, last, pairs)
    n, m, h = SC.n_pursuers, SC.dim, 1e-6
    fd = np.empty((n * m, n * m))
    for c in range(n * m):
        step = np.zeros(n * m)
        step[c] = h
        up = coverage_gradient_eq17(QUAD.nodes, W, pos + step.reshape(n, m), SC.lambdas, SC.f0s)
        down = coverage_gradient_eq17(QUAD.nodes, W, pos - step.reshape(n, m), SC.lambdas, SC.f0s)
        fd[:, c] = (up - down).ravel() / (2 * h)
    full = np.zeros_like(fd)
    for j in range(n):
        full[m * j : m * j + m, m * j : m * j + m] = out["hdiag"][j]
    for p, (j, k) in enumerate(pairs):
        full[m * j : m * j + m, m * k : m * k + m] = out["hcross"][p]
        full[m * k : m * k + m, m * j : m * j + m] = out["hcross"][p].T
    np.testing.assert_allclose(full, fd, rtol=0, atol=1e-6 * np.abs(fd).max())
    # the pairs left out really have no coupling
    apart = [(j, k) for j in range(n) for k in range(j + 1, n) if (j, k) not in set(pairs)]
    assert apart
    for j, k in apart:
        assert np.abs(fd[m * j : m * j + m, m * k : m * k + m]).max() < 1e-8 * np.abs(fd).max()


@pytest.mark.parametrize("factory", [one_dimensional, three_dimensional])
def test_other_dimensions(factory):
    sc = pn.load_scenario(factory())
    quad = integration_grid(sc.region, sc.grid)
    rng = np.random.default_rng(0)
    pos, W, first, last = _plan(sc, quad, rng, sc.lambdas, sc.f0s)
    out = PatchKernel(quad.axes).evaluate(pos, W, sc.lambdas, sc.f0s, first, last, [(0, 1)])
    dense = coverage_value(quad.nodes, W, pos, sc.lambdas, sc.f0s)
    assert out["H"] == pytest.approx(dense, rel=1e-9)
    grad = coverage_gradient_eq17(quad.nodes, W, pos, sc.lambdas, sc.f0s)
    np.testing.assert_allclose(out["grad"], grad, atol=1e-9 * np.abs(grad).max())


def test_a_node_exactly_under_a_sure_sensor():
    """f0 = 1 on a node: a miss factor is exactly 0 (the kernel's per-node path)."""
    f0s = np.ones(SC.n_pursuers)
    rng = np.random.default_rng(1)
    pos, W, first, last = _plan(SC, QUAD, rng, SC.lambdas, f0s)
    pos[0] = QUAD.nodes[np.argmin(np.sum((QUAD.nodes - pos[0]) ** 2, axis=1))]
    out = KERNEL.evaluate(
        pos, W, SC.lambdas, f0s, first, last, sorted(pt.overlapping_pairs(first, last))
    )
    assert out["H"] == pytest.approx(coverage_value(QUAD.nodes, W, pos, SC.lambdas, f0s), rel=1e-9)
    grad = coverage_gradient_eq17(QUAD.nodes, W, pos, SC.lambdas, f0s)
    np.testing.assert_allclose(out["grad"], grad, atol=1e-8 * np.abs(grad).max())


def test_reach_boxes_hold_every_feasible_step():
    rng = np.random.default_rng(2)
    dyn = SC.dynamics
    lo, hi = pt.reach_boxes(dyn, SC.initial_states, SC.region, 3)
    s = SC.initial_states
    for t in range(3):
        u = rng.uniform(dyn.u_lower, dyn.u_upper, (SC.n_pursuers, dyn.input_dim))
        s = s @ dyn.A.T + u @ dyn.B.T
        p = np.clip(s @ dyn.C.T, SC.region.lower, SC.region.upper)
        assert np.all(p >= lo[t] - 1e-12) and np.all(p <= hi[t] + 1e-12)


def test_structure_covers():
    st = pt.Structure.of({(0, 1), (1, 2)}, {(0, 1)})
    assert st.covers({(0, 1)}, set())
    assert not st.covers({(0, 2)}, set())
    assert not st.covers(set(), {(1, 2)})


def test_blocks_asked_for_after_the_gradient_are_those_of_a_fresh_evaluation():
    """The solvers ask for the gradient, then the Hessian, at one point: the diagonal blocks
    kept from the gradient's pass and the cross blocks made then are a fresh evaluation's;
    at the next point nothing kept is reused."""
    rng = np.random.default_rng(11)
    pos, W, first, last = _plan(SC, QUAD, rng, SC.lambdas, SC.f0s)
    pairs = np.array(sorted(pt.overlapping_pairs(first, last)), dtype=np.int32).reshape(-1, 2)
    n, m = SC.n_pursuers, SC.dim
    args = [np.ascontiguousarray(a, dtype=float) for a in (W, SC.lambdas, SC.f0s)]
    ranges = [np.ascontiguousarray(a, dtype=np.int32) for a in (first, last)]
    KERNEL.invalidate()
    for P in (pos, pos + 0.05):  # (the second after the fresh evaluation at the first)
        flat = np.ascontiguousarray(P.ravel())
        grad, hdiag, hcross = np.zeros(n * m), np.zeros((n, m, m)), np.zeros((len(pairs), m, m))
        KERNEL.call(flat, args[0], *args[1:], *ranges, pairs, None, grad, None, None)
        KERNEL.call(flat, args[0], *args[1:], *ranges, pairs, None, None, hdiag, hcross)
        fresh = KERNEL.evaluate(P, W, SC.lambdas, SC.f0s, first, last, pairs)
        np.testing.assert_array_equal(grad.reshape(n, m), fresh["grad"])
        np.testing.assert_array_equal(hdiag, fresh["hdiag"])
        np.testing.assert_array_equal(hcross, fresh["hcross"])


def test_what_the_kernel_keeps_is_of_one_window_step():
    """CasADi may pass two steps' weights in one buffer; at the same positions and ranges
    (steps coasting past the end) the second step's tag keeps it from the first's value."""
    rng = np.random.default_rng(5)
    pos, W, first, last = _plan(SC, QUAD, rng, SC.lambdas, SC.f0s)
    args = [np.ascontiguousarray(a, dtype=float) for a in (SC.lambdas, SC.f0s)]
    ranges = [np.ascontiguousarray(a, dtype=np.int32) for a in (first, last)]
    flat, none = np.ascontiguousarray(pos.ravel()), np.zeros((0, 2), dtype=np.int32)
    buffer, H = np.array(W, dtype=float), np.zeros(1)
    KERNEL.invalidate()
    values = []
    for step, weights in enumerate((W, 0.5 * W)):
        buffer[:] = weights  # the same address, other contents
        KERNEL.call(flat, buffer, *args, *ranges, none, H, None, None, None, step)
        values.append(H[0])
    assert values[1] == pytest.approx(0.5 * values[0], rel=1e-12)

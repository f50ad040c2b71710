"""The compiled kernel of the node masses (``_masses.c``) against the NumPy code it replaces.

The two agree to 1e-11 per node (masses are at most ~1).  Not to the last bit: the third
moment of a piece much narrower than its density is a difference of O(1) terms, and
libm's erf and exp differ from scipy's by an ulp, which that cancellation amplifies to
~1e-12."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from factories import SCENARIOS

import pursuit_nlp as pn
from pursuit_nlp import quadrature
from pursuit_nlp.scenario import Grid, Region

ATOL = 1e-11


@pytest.fixture
def kernel() -> object:
    lib = quadrature._kernel()
    if lib is None:
        pytest.skip("no C compiler: the NumPy code is the only one")
    return lib


def _numpy(monkeypatch: pytest.MonkeyPatch, fn, *args):  # type: ignore[no-untyped-def]
    with monkeypatch.context() as mp:
        mp.setattr(quadrature, "_USE_KERNEL", False)
        return fn(*args)


def _gaussians(rng: np.random.Generator, region: Region, cells: tuple[int, ...], count: int) -> tuple[np.ndarray, np.ndarray]:
    """Means over Q and a little beyond; covariances from a hundredth of a cell to several cells
    wide, correlated, some of them singular (lines, planes) and some zero (point masses)."""
    m = len(cells)
    h = (region.upper - region.lower) / np.array(cells)
    span = region.upper - region.lower
    means = region.lower - 0.1 * span + 1.2 * span * rng.random((count, m))
    covs = np.empty((count, m, m))
    for g in range(count):
        A = rng.normal(size=(m, m)) * h[None, :] * 10.0 ** rng.uniform(-2, 0.7)
        kind = g % 5
        if kind == 3 and m > 1:
            A[:, 0] = 0.0                     # singular: the mass lies on a line (or a plane)
        if kind == 4:
            A[:] = 0.0                        # a point mass
        covs[g] = A @ A.T
    # some means on a face or a corner exactly
    means[::7, 0] = region.lower[0]
    means[::11] = region.upper
    return means, covs


@pytest.mark.parametrize("cells, rule", [((13,), "midpoint"), ((12, 9), "midpoint"), ((3, 2), "midpoint"),
                                         ((6, 5, 7), "midpoint"), ((7, 6), "gauss-legendre"), ((4,), "gauss-legendre")])
def test_kernel_equals_the_numpy_masses(monkeypatch: pytest.MonkeyPatch, kernel: object, cells: tuple[int, ...],
                                        rule: str) -> None:
    """Every kind of density, in 1-3 D and on both rules (with stencils shorter than four
    nodes on the 3 x 2 grid): the two agree, node by node and in total (to 1e-12)."""
    m = len(cells)
    region = Region(-1.0 - np.arange(m, dtype=float), 2.0 + 0.5 * np.arange(m))
    quad = quadrature.integration_grid(region, Grid(cells, rule))
    means, covs = _gaussians(np.random.default_rng(len(cells) * 7 + len(rule)), region, cells, 160)
    fast = quadrature.gaussian_masses(quad, region, means, covs)
    slow = _numpy(monkeypatch, quadrature.gaussian_masses, quad, region, means, covs)
    assert np.abs(slow).max() > 0.1
    np.testing.assert_allclose(fast, slow, rtol=0.0, atol=ATOL)
    np.testing.assert_allclose(fast.sum(axis=1), slow.sum(axis=1), rtol=0.0, atol=1e-12)
    kinds = quadrature._resolved(quad, region, means, covs, np.linalg.eigvalsh(covs))
    assert kinds.any() and not kinds.all()     # both code paths were exercised


@pytest.mark.parametrize("gauss_hermite, running", [(False, True), (True, False)])
def test_kernel_follows_the_module_switches(monkeypatch: pytest.MonkeyPatch, kernel: object, gauss_hermite: bool,
                                            running: bool) -> None:
    """Pieces everywhere (no Gauss-Hermite points) and one exp per node: the kernel does what NumPy does."""
    region = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    quad = quadrature.integration_grid(region, Grid((20, 16), "midpoint"))
    means, covs = _gaussians(np.random.default_rng(5), region, (20, 16), 80)
    monkeypatch.setattr(quadrature, "_GAUSS_HERMITE", gauss_hermite)
    monkeypatch.setattr(quadrature, "_RUNNING_PRODUCTS", running)
    fast = quadrature.gaussian_masses(quad, region, means, covs)
    slow = _numpy(monkeypatch, quadrature.gaussian_masses, quad, region, means, covs)
    np.testing.assert_allclose(fast, slow, rtol=0.0, atol=ATOL)


def test_masses_summed_into_repeated_rows(monkeypatch: pytest.MonkeyPatch, kernel: object) -> None:
    """``add_gaussian_masses`` with rows shared by several densities adds them up, by both codes."""
    region = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    quad = quadrature.integration_grid(region, Grid((10, 10), "midpoint"))
    rng = np.random.default_rng(3)
    means, covs = _gaussians(rng, region, (10, 10), 60)
    rows = rng.integers(0, 4, size=60)
    each = quadrature.gaussian_masses(quad, region, means, covs)
    expected = np.stack([each[rows == r].sum(axis=0) for r in range(5)])   # row 4 gets nothing
    for use in (True, False):
        monkeypatch.setattr(quadrature, "_USE_KERNEL", use)
        out = np.zeros((5, quad.size))
        quadrature.add_gaussian_masses(quad, region, means, covs, rows, out)
        np.testing.assert_allclose(out, expected, rtol=0.0, atol=ATOL)
        assert not out[4].any()


@pytest.mark.parametrize("name", ["paper_fig4.yaml", "paper_table1.yaml", "fig3_four_targets.yaml"])
@pytest.mark.parametrize("aggregate", ["sum", "union"])
def test_coverage_weights_by_the_kernel(monkeypatch: pytest.MonkeyPatch, kernel: object, name: str,
                                        aggregate: str) -> None:
    """The shipped scenarios' weights of every step, both aggregates: kernel and NumPy agree."""
    sc = dataclasses.replace(pn.load_scenario(SCENARIOS / name), aggregate=aggregate)
    fast = quadrature.coverage_weights(sc)
    slow = _numpy(monkeypatch, quadrature.coverage_weights, sc)
    assert fast.shape == (sc.steps + 1, quadrature.integration_grid(sc.region, sc.grid).size)
    np.testing.assert_allclose(fast, slow, rtol=0.0, atol=ATOL)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")   # NumPy's own, on the NaN
def test_non_finite_moments_give_the_numpy_answer(monkeypatch: pytest.MonkeyPatch, kernel: object) -> None:
    """A NaN in a density's moments never reaches the kernel: the answer is NumPy's, NaN where it is."""
    region = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    quad = quadrature.integration_grid(region, Grid((8, 8), "midpoint"))
    means = np.array([[0.1, 0.2], [np.nan, 0.0]])
    covs = np.stack([0.001 * np.eye(2), 0.001 * np.eye(2)])
    fast = quadrature.gaussian_masses(quad, region, means, covs)
    slow = _numpy(monkeypatch, quadrature.gaussian_masses, quad, region, means, covs)
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    np.testing.assert_allclose(fast[0], slow[0], rtol=0.0, atol=ATOL)
    assert fast[0].sum() == pytest.approx(1.0, abs=1e-9)


def test_a_library_that_does_not_load_falls_back_to_numpy(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A broken file in the cache (say, built for another machine) is not fatal: NumPy does the work."""
    bad = tmp_path / "masses.so"
    bad.write_bytes(b"not a shared library")
    monkeypatch.setattr(quadrature, "build_library", lambda *a, **k: bad)
    monkeypatch.setattr(quadrature, "_LIB", None)
    monkeypatch.setattr(quadrature, "_LIB_TRIED", False)
    assert quadrature._kernel() is None
    region = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    quad = quadrature.integration_grid(region, Grid((8, 8), "midpoint"))
    w = quadrature.gaussian_masses(quad, region, np.array([[0.1, 0.2]]), 0.001 * np.eye(2)[None])
    assert w.sum() == pytest.approx(1.0, abs=1e-9)


def test_rows_and_out_are_checked_before_the_kernel_writes() -> None:
    """Rows outside ``out``, or an ``out`` of another shape or type, are refused (the kernel
    writes through raw pointers)."""
    region = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    quad = quadrature.integration_grid(region, Grid((8, 8), "midpoint"))
    means, covs = np.zeros((2, 2)), np.stack([0.01 * np.eye(2)] * 2)
    with pytest.raises(ValueError, match="rows"):
        quadrature.add_gaussian_masses(quad, region, means, covs, np.array([0, 3]), np.zeros((3, quad.size)))
    with pytest.raises(ValueError, match="out"):
        quadrature.add_gaussian_masses(quad, region, means, covs, np.array([0, 1]), np.zeros((3, quad.size), np.float32))
    with pytest.raises(ValueError, match="out"):
        quadrature.add_gaussian_masses(quad, region, means, covs, np.array([0, 1]), np.zeros((quad.size, 3)).T)

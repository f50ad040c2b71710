"""Prior heat maps on the grid: exact element integrals, diffusion, and the weights they make.

References: a brute-force overlap of every pixel with every element (rectangle areas in
plain Python); the Gaussian target of eq. 1 whose density a map samples; the exact box
probability of that Gaussian.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from factories import small_dict, three_dimensional
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

import pursuit_nlp as pn
from pursuit_nlp.box_probability import box_probability
from pursuit_nlp.heat_maps import map_masses, map_node_masses
from pursuit_nlp.masses import gaussian_masses
from pursuit_nlp.objective import coverage_value
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Grid, PriorMap, Region
from pursuit_nlp.values import frozen_array
from pursuit_nlp.weights import coverage_weights

Q = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))


def prior(values: np.ndarray, lower: Any, upper: Any, D: Any = None) -> PriorMap:
    m = values.ndim
    D = np.zeros((m, m)) if D is None else np.asarray(D, dtype=float)
    box = Region(frozen_array(lower), frozen_array(upper))
    return PriorMap("test.npy", frozen_array(values / values.sum()), box, 1.0, frozen_array(D))


def brute_force_masses(p: PriorMap, region: Region, grid: Grid) -> np.ndarray:
    """Each node's mass by looping over pixels and the nodes' elements, axis by axis: the
    overlap of the two boxes over the pixel's volume (products of the axes' lengths), times
    the pixel's mass; in any dimension."""
    _, w = np.polynomial.legendre.leggauss(2)
    share = [1.0] if grid.rule == "midpoint" else list(0.5 * w)
    out = p.masses
    for a in range(p.masses.ndim):
        h = (region.upper[a] - region.lower[a]) / grid.cells[a]
        edges = [
            region.lower[a] + (c + sum(share[:k])) * h
            for c in range(grid.cells[a])
            for k in range(len(share))
        ] + [region.upper[a]]
        px = np.linspace(p.region.lower[a], p.region.upper[a], p.masses.shape[a] + 1)
        overlap = np.zeros((len(px) - 1, len(edges) - 1))  # (pixels, elements) on this axis
        for i in range(len(px) - 1):
            for k in range(len(edges) - 1):
                length = min(px[i + 1], edges[k + 1]) - max(px[i], edges[k])
                overlap[i, k] = max(length, 0.0) / (px[i + 1] - px[i])
        out = np.tensordot(out, overlap, axes=([0], [0]))  # (this axis moves to the end)
    return out.ravel()


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
def test_node_masses_are_the_exact_element_integrals(rule: str) -> None:
    rng = np.random.default_rng(3)
    p = prior(rng.random((7, 5)), [-1.3, -2.0], [1.9, 0.7])
    grid = Grid((6, 5), rule)
    quad = integration_grid(Q, grid)
    got = map_node_masses(p, quad, Q, grid)
    np.testing.assert_allclose(got, brute_force_masses(p, Q, grid), rtol=0, atol=1e-15)
    assert got.min() >= 0 and abs(got.sum() - 1.0) <= 1e-12


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shape=st.tuples(st.integers(1, 9), st.integers(1, 9)),
    cells=st.tuples(st.integers(1, 12), st.integers(1, 12)),
    rule=st.sampled_from(["midpoint", "gauss-legendre"]),
    corners=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
    seed=st.integers(0, 2**31),
    zeros=st.floats(0.0, 0.9),
)
def test_nonnegative_and_mass_kept_for_random_rasters_and_regions(
    shape: tuple[int, int],
    cells: tuple[int, int],
    rule: str,
    corners: list[float],
    seed: int,
    zeros: float,
) -> None:
    rng = np.random.default_rng(seed)
    values = rng.random(shape) * (rng.random(shape) >= zeros)
    values.flat[rng.integers(values.size)] = 1.0  # some mass
    lo = np.array(
        [-2.0 + 3.9 * min(corners[0], corners[1]), -2.0 + 3.9 * min(corners[2], corners[3])]
    )
    hi = np.array(
        [-2.0 + 3.9 * max(corners[0], corners[1]), -2.0 + 3.9 * max(corners[2], corners[3])]
    )
    hi = np.minimum(np.maximum(hi, lo + 0.05), 2.0)
    p = prior(values, lo, hi)
    grid = Grid(cells, rule)
    got = map_node_masses(p, integration_grid(Q, grid), Q, grid)
    assert got.min() >= 0.0
    assert abs(got.sum() - 1.0) <= 1e-12
    # (a pixel's edge on an element's is where the two sums may round apart, by ulps)
    np.testing.assert_allclose(got, brute_force_masses(p, Q, grid), rtol=0, atol=1e-12)


def test_a_map_in_three_dimensions_is_the_exact_element_integrals() -> None:
    d = three_dimensional()
    sc = pn.load_scenario(d)
    rng = np.random.default_rng(0)
    lo, hi = sc.region.lower, sc.region.upper
    p = prior(rng.random((3, 4, 5)), lo + 0.1 * (hi - lo), hi - 0.3 * (hi - lo))
    quad = integration_grid(sc.region, sc.grid)
    got = map_node_masses(p, quad, sc.region, sc.grid)
    assert got.min() >= 0 and abs(got.sum() - 1.0) <= 1e-12
    np.testing.assert_allclose(got, brute_force_masses(p, sc.region, sc.grid), rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------
# A map sampled from a Gaussian against the Gaussian target


def sampled_gaussian(folder: Path, mean: np.ndarray, cov: np.ndarray, pixels: int = 512) -> Path:
    """The density of ``N(mean, cov)`` at the pixel centres of a raster over Q (.npy order)."""
    x = -2.0 + (np.arange(pixels) + 0.5) * 4.0 / pixels
    X, Y = np.meshgrid(x, x, indexing="ij")
    path = folder / "gaussian.npy"
    np.save(path, multivariate_normal(mean, cov).pdf(np.stack([X, Y], axis=-1)))
    return path


def pair(
    folder: Path, mean: np.ndarray, cov: np.ndarray, D: np.ndarray, cells: int, **extra: Any
) -> tuple[pn.Scenario, pn.Scenario]:
    """A Gaussian target of eq. 1 (``B = 0.1 I``, ``B w_cov B^T = D``) and the map of its
    density ``N(mean, cov)``, standing for its probability of lying in Q, diffused by ``D``."""
    d = small_dict(grid={"cells": [cells, cells]}, **extra)
    d["targets"]["list"] = [{"x0": list(mean), "w_mean": [0.0, 0.0], "w_cov": (D / 0.01).tolist()}]
    gauss = pn.load_scenario(d)
    mass = float(box_probability(Q, mean[None], cov[None])[0])
    entry = {
        "file": str(sampled_gaussian(folder, mean, cov)),
        "region": {"lower": [-2, -2], "upper": [2, 2]},
    }
    d = small_dict(grid={"cells": [cells, cells]}, **extra)
    d["targets"] = {"maps": [entry | {"expected": mass, "diffusion_cov": D.tolist()}]}
    return gauss, pn.load_scenario(d)


def test_a_sampled_gaussian_map_agrees_with_its_target_to_order_h_squared(tmp_path: Path) -> None:
    """The target at step 1 is ``N(x0, D)``: the map of that density at ``t = 0`` gives the
    same weights and objective up to the grid's discretisation, O(h^2): a map's masses are
    the cells' integrals, each at its node (short of the cell's own spread, ``h^2 / 12`` of
    variance per axis), where a Gaussian's node masses keep its variance (the constants are
    measured by ``python -m benchmarks.heat_maps``)."""
    mean, D = np.array([0.3, -0.2]), np.array([[0.3, 0.1], [0.1, 0.2]])
    pos, lams, f0s = np.array([[0.0, 0.0], [1.0, -0.5]]), np.array([1.0, 1.0]), np.ones(2)
    errors = []
    for cells in (16, 32, 64):
        gauss, heat = pair(tmp_path, mean, D, D, cells)
        quad = integration_grid(Q, gauss.grid)
        Wg, Wm = coverage_weights(gauss, quad)[1], coverage_weights(heat, quad)[0]
        h2 = (4.0 / cells) ** 2
        dH = coverage_value(quad.nodes, Wg, pos, lams, f0s) - coverage_value(
            quad.nodes, Wm, pos, lams, f0s
        )
        assert abs(dH) <= 0.06 * h2
        assert np.abs(Wg - Wm).sum() <= 0.4 * h2
        assert abs(Wm.sum() - Wg.sum()) <= 1e-6  # both the probability of Q
        errors.append(abs(dH))
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5  # second order


def test_a_diffused_map_follows_the_gaussian_target_out_of_q_and_back(tmp_path: Path) -> None:
    """Sampled from the target's density at step 2 and diffused by the target's noise, the
    map at ``t`` is the target at ``t + 2``: its mass in Q is the Gaussian's, though 7% of
    it is beyond the face at x = 2 by then (diffused on Q alone, mass that left would be
    lost, and none would come back).  On 32 and 64 cells: the mass within 1.5e-4 of the box
    probability (the raster over Q leaves out what lies beyond at step 2), the objective
    within 0.1 h^2 (near the face, the two are different but equally valid node masses: a
    Gaussian's keep its moments there, a map's are the cells' integrals)."""
    D = np.array([[0.04, 0.01], [0.01, 0.03]])
    mean = np.array([1.0, 0.0])
    pos, lams, f0s = np.array([[1.5, 0.0], [1.9, 0.5]]), np.array([1.0, 1.0]), np.ones(2)
    for cells in (32, 64):
        gauss, heat = pair(tmp_path, mean, 2 * D, D, cells, steps=12)
        quad = integration_grid(Q, gauss.grid)
        Wg, Wm = coverage_weights(gauss, quad), coverage_weights(heat, quad)
        for t in (0, 4, 10):
            exact = float(box_probability(Q, mean[None], ((t + 2) * D)[None])[0])
            assert abs(Wm[t].sum() - exact) <= 1.5e-4
            value = [coverage_value(quad.nodes, W, pos, lams, f0s) for W in (Wg[t + 2], Wm[t])]
            assert abs(value[0] - value[1]) <= 0.1 * (4.0 / cells) ** 2
        assert 1.0 - Wm[10].sum() > 0.05  # the test's point: mass has left Q


def test_the_diffusion_is_the_transition_kernel_of_eq_1() -> None:
    """One step of a map's diffusion is the tracking filter's prediction of a target of
    eq. 1 with ``A = I``, ``B = I``, ``w ~ N(0, D)`` (well inside Q, where no mass leaves)."""
    D = np.array([[0.02, 0.005], [0.005, 0.01]])
    values = np.zeros((8, 8))
    values[3:5, 2:6] = 1.0
    d = small_dict(steps=1)
    d["targets"] = {
        "list": [{"x0": [0.0, 0.0], "w_mean": [0, 0], "w_cov": D.tolist(), "B": [[1, 0], [0, 1]]}]
    }
    sc = pn.load_scenario(d)
    heat = PriorMap(
        "m.npy",
        frozen_array(values / values.sum()),
        Region(frozen_array([-1, -1]), frozen_array([1, 1])),
        1.0,
        frozen_array(D),
    )
    from dataclasses import replace

    sc = replace(sc, maps=(heat,))
    quad = integration_grid(sc.region, sc.grid)
    masses = map_masses(sc, quad)[:, 0]
    flt = pn.BeliefFilter(sc, quad)
    predicted = flt.kernels[0].predict(masses[0])
    np.testing.assert_allclose(masses[1], predicted, rtol=0, atol=1e-15)
    reference = gaussian_masses(
        quad, sc.region, quad.nodes, np.broadcast_to(D, (quad.size, 2, 2)).copy()
    )
    np.testing.assert_allclose(masses[1], masses[0] @ reference, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# The weights


def test_a_map_adds_expected_times_its_masses_to_the_sum_and_powers_the_union(
    tmp_path: Path,
) -> None:
    values = np.random.default_rng(1).random((6, 4))
    np.save(tmp_path / "m.npy", values)
    entry = {"file": str(tmp_path / "m.npy"), "region": {"lower": [-1, -2], "upper": [2, 1]}}
    entry |= {"expected": 2.0, "diffusion_cov": [[0.01, 0], [0, 0.02]]}
    for aggregate in ("sum", "union"):
        base = small_dict(aggregate=aggregate)
        both = small_dict(aggregate=aggregate)
        both["targets"]["maps"] = [entry]
        only = small_dict(aggregate=aggregate)
        only["targets"] = {"maps": [entry]}
        W0, W1, Wm = (coverage_weights(pn.load_scenario(x)) for x in (base, both, only))
        sc = pn.load_scenario(only)
        m = map_masses(sc, integration_grid(sc.region, sc.grid))[:, 0]
        if aggregate == "sum":
            np.testing.assert_allclose(W1, W0 + Wm, rtol=0, atol=1e-14)
            np.testing.assert_allclose(Wm, 2.0 * m, rtol=0, atol=1e-15)
        else:
            np.testing.assert_allclose(Wm, 1.0 - (1.0 - m) ** 2, rtol=0, atol=1e-15)
            np.testing.assert_allclose(1.0 - W1, (1.0 - W0) * (1.0 - Wm), rtol=0, atol=1e-12)


def test_a_scenario_of_maps_only_solves(tmp_path: Path) -> None:
    np.save(tmp_path / "m.npy", np.random.default_rng(2).random((8, 8)))
    d = small_dict()
    d["targets"] = {
        "maps": [
            {
                "file": str(tmp_path / "m.npy"),
                "region": {"lower": [-2, -2], "upper": [2, 2]},
                "expected": 1.0,
            }
        ]
    }
    sc = pn.load_scenario(d)
    res = pn.solve(sc)
    assert res.success and res.target_means.shape == (sc.steps + 1, 0, 2)
    W = coverage_weights(sc)
    np.testing.assert_allclose(W.sum(axis=1), 1.0, rtol=0, atol=1e-12)  # no diffusion: all in Q

"""Coverage weights (weights.py): the targets' likelihood on the nodes, by Boole's sum
(eqs. 11-12) or the union, for wide, point, line and departing targets."""

from __future__ import annotations

import tracemalloc
from typing import Any

import numpy as np
import pytest
from factories import one_target, small_dict
from references import LATTICE_TOL, line_moments

import pursuit_nlp as pn
from pursuit_nlp.masses import gaussian_masses
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Region
from pursuit_nlp.weights import aggregate_weights, coverage_weights, step_weights

#: Targets of rank-one noise: the mass of each step lies on a line.
LINE_TARGETS = [
    pytest.param(
        {"x0": [-1.0, -1.0], "w_mean": [3.0], "w_cov": [[2.0]], "B": [[0.1], [0.05]]},
        id="one-column-B",
    ),
    pytest.param(
        {"x0": [-1.0, 0.5], "w_mean": [1.0, -1.0], "w_cov": [[4.0, 4.0], [4.0, 4.0]]},
        id="rank-1-w_cov",
    ),
]


def test_union_aggregate_is_at_most_sum_and_at_least_max() -> None:
    rng = np.random.default_rng(3)
    m = rng.uniform(0, 0.4, (4, 50))
    u, s = aggregate_weights(m, "union"), aggregate_weights(m, "sum")
    assert np.all(u <= s + 1e-15) and np.all(u >= m.max(axis=0) - 1e-15)
    np.testing.assert_allclose(u, 1 - np.prod(1 - m, axis=0))


def _many_targets(n: int, steps: int, aggregate: str) -> pn.Scenario:
    rng = np.random.default_rng(7)
    d = small_dict(steps=steps, grid={"cells": [100, 100]}, aggregate=aggregate)
    d["targets"]["list"] = [
        {
            "x0": rng.uniform(-2, 2, 2).tolist(),
            "w_mean": [0.5, -0.5],
            "w_cov": [[1.0, 0.2], [0.2, 0.6]],
        }
        for _ in range(n)
    ]
    return pn.load_scenario(d)


@pytest.mark.parametrize("aggregate", ["sum", "union"])
def test_weights_made_a_block_at_a_time_are_the_weights(aggregate: str) -> None:
    """Folding the masses into the weights a few targets and steps at a time (down to one
    target of one step) gives the weights of all the masses at once."""
    sc = _many_targets(7, 3, aggregate)
    quad = integration_grid(sc.region, sc.grid)
    means, covs = pn.target_moments(sc, 2)
    whole = aggregate_weights(gaussian_masses(quad, sc.region, means, covs), aggregate)
    for block in (quad.size, 3 * quad.size, 10**9):
        W = coverage_weights(sc, quad, block=block)
        np.testing.assert_allclose(W[2], whole, rtol=1e-12, atol=1e-300)
        assert W.min() >= 0.0 and (aggregate == "sum" or W.max() <= 1.0)


def test_the_weights_of_600_targets_stay_in_bounded_memory() -> None:
    """The union of 600 targets on 100 x 100 cells: all their masses at once would be
    600 x 4 x 10,000 doubles (192 MB); made a block at a time the peak stays far below."""
    sc = _many_targets(600, 3, "union")
    tracemalloc.start()
    try:
        W = coverage_weights(sc)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100 * 1024**2, peak
    assert np.all((W >= 0.0) & (W <= 1.0))
    quad = integration_grid(sc.region, sc.grid)
    means, covs = pn.target_moments(sc, 3)
    masses = gaussian_masses(quad, sc.region, means, covs)  # one step's masses, at once
    np.testing.assert_allclose(W[3], 1.0 - np.prod(1.0 - masses, axis=0), rtol=1e-12)


def test_step_weights_are_one_row_of_the_weights_of_every_step(small: pn.Scenario) -> None:
    quad = integration_grid(small.region, small.grid)
    W = coverage_weights(small, quad)
    assert W.shape == (small.steps + 1, quad.size)
    for t in (0, 1, small.steps):
        np.testing.assert_allclose(step_weights(small, quad, t), W[t], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(coverage_weights(small), W)  # the scenario's grid by default


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
def test_a_point_target_is_a_unit_mass_following_its_mean(rule: str) -> None:
    """w_cov = 0: at every step the weights are a unit point mass at x0 + t B mu_w (total
    one, first moment the mean, support within the interpolation stencil)."""
    x0, w_mean = np.array([-1.3, 0.4]), np.array([1.0, -0.5])
    d = one_target(x0=x0.tolist(), w_mean=w_mean.tolist(), w_cov=[[0.0, 0.0], [0.0, 0.0]])
    d["grid"] = {"cells": [16, 16], "rule": rule}
    sc = pn.load_scenario(d)
    quad = integration_grid(sc.region, sc.grid)
    W = coverage_weights(sc, quad)
    h = float(np.max(quad.cell_width))
    means = np.array([x0 + 0.1 * t * w_mean for t in range(sc.steps + 1)])  # B = 0.1 I
    for t in range(sc.steps + 1):
        assert W[t].sum() == pytest.approx(1.0, abs=1e-12), t
        np.testing.assert_allclose(W[t] @ quad.nodes, means[t], atol=1e-12)
        far = np.max(np.abs(quad.nodes - means[t]), axis=1) > 2 * h
        assert np.all(W[t][far] == 0.0), t


def test_a_point_target_leaving_the_region_stops_counting() -> None:
    """A deterministic target crossing the face x = 2 between steps 2 and 3."""
    sc = pn.load_scenario(
        one_target(x0=[1.75, 0.0], w_mean=[1.0, 0.0], w_cov=[[0.0, 0.0], [0.0, 0.0]])
    )
    W = coverage_weights(sc)
    np.testing.assert_allclose(W.sum(axis=1), [1, 1, 1, 0, 0, 0, 0], atol=1e-12)
    assert np.all(W[3:] == 0.0)


@pytest.mark.parametrize("target", LINE_TARGETS)
def test_rank_deficient_noise_puts_the_mass_on_a_line(target: dict[str, Any]) -> None:
    """Sigma_t of rank one: the weights carry the exact mass of the line's Gaussian inside Q
    and its first moment (up to the mass between a face and the outermost nodes, which a
    nonnegative deposit must pull half a cell inside), and nothing lies off the line."""
    sc = pn.load_scenario(one_target(**target))
    quad = integration_grid(sc.region, sc.grid)
    W = coverage_weights(sc, quad)
    h = float(np.max(quad.cell_width))
    inner = Region(sc.region.lower + quad.cell_width / 2, sc.region.upper - quad.cell_width / 2)
    for t in range(1, sc.steps + 1):
        mean, cov = pn.target_moments(sc, t)
        mass, first = line_moments(sc.region, mean[0], cov[0])
        # tails beyond 5.5 standard deviations (2e-8 a side) are left out
        assert W[t].sum() == pytest.approx(mass, abs=5e-8), t
        assert W[t].min() >= 0.0
        band = mass - line_moments(inner, mean[0], cov[0])[0]
        np.testing.assert_allclose(W[t] @ quad.nodes, first, atol=band * h / 2 + LATTICE_TOL)
        # a line's piece is deposited on the two nodes around it on each cross line
        normal = np.linalg.eigh(cov[0])[1][:, 0]
        off_line = np.abs((quad.nodes - mean[0]) @ normal) > 2 * h
        assert np.all(W[t][off_line] == 0.0), t


def test_a_line_target_leaving_the_region_keeps_the_mass_left_inside() -> None:
    """One-column B: the target runs out through the corner during the run."""
    sc = pn.load_scenario(one_target(x0=[1.0, 1.2], w_mean=[3.0], w_cov=[[4.0]], B=[[0.1], [0.1]]))
    W = coverage_weights(sc)
    for t in range(1, sc.steps + 1):
        mean, cov = pn.target_moments(sc, t)
        mass = line_moments(sc.region, mean[0], cov[0])[0]
        assert W[t].sum() == pytest.approx(mass, abs=LATTICE_TOL)
    assert W[-1].sum() < 0.1


def test_targets_far_outside_the_region_have_no_weight() -> None:
    """A Gaussian, a point and a line, all far outside Q."""
    d = small_dict(steps=3)
    d["targets"]["list"] = [
        {"x0": [50.0, 50.0], "w_mean": [0.0, 0.0], "w_cov": [[1.0, 0.0], [0.0, 1.0]]},
        {"x0": [-40.0, 10.0], "w_mean": [1.0, 0.0], "w_cov": [[0.0, 0.0], [0.0, 0.0]]},
        {"x0": [0.0, -30.0], "w_mean": [0.0, 0.0], "w_cov": [[1.0, 1.0], [1.0, 1.0]]},
    ]
    assert np.all(coverage_weights(pn.load_scenario(d)) == 0.0)


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
@pytest.mark.parametrize(
    "cov", [[[0.0, 0.0], [0.0, 0.0]], [[2.5, 0.3], [0.3, 1.0]]], ids=["point", "narrow"]
)
def test_union_of_one_target_is_its_mass(rule: str, cov: list[list[float]]) -> None:
    """With one target, 'at least one target in the cell' is the target's own mass, so
    union and sum agree and the total is the target's mass (about one).  Clipping the
    interpolation lobes of narrow densities at zero used to add up to 28 %."""
    d = one_target(x0=[-1.0, -1.0], w_mean=[1.0, 1.0], w_cov=cov)
    d["grid"] = {"cells": [16, 16], "rule": rule}
    total = pn.load_scenario(d)
    d["aggregate"] = "union"
    union = pn.load_scenario(d)
    quad = integration_grid(total.region, total.grid)
    Ws, Wu = coverage_weights(total, quad), coverage_weights(union, quad)
    np.testing.assert_allclose(Wu, Ws, rtol=0, atol=1e-14)
    # one, less what has spread out of Q (at most 2e-5 by step 6)
    assert np.all(Wu.sum(axis=1) <= 1.0 + 1e-12) and np.all(Wu.sum(axis=1) >= 1.0 - 1e-4)


def test_union_total_weight_is_at_most_the_sum() -> None:
    """Boole: P(at least one) <= sum of P, also in total over Q, for overlapping targets."""
    d = small_dict(steps=4)
    d["targets"]["list"][1]["x0"] = [-0.9, -0.9]
    total = pn.load_scenario(d)
    union = pn.load_scenario({**d, "aggregate": "union"})
    quad = integration_grid(total.region, total.grid)
    Ws, Wu = coverage_weights(total, quad).sum(axis=1), coverage_weights(union, quad).sum(axis=1)
    assert np.all(Wu <= Ws + 1e-12) and np.all(Wu[1:] < Ws[1:] - 1e-3)

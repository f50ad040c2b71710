"""Monte Carlo evaluation (simulation.py): detection rates against the objective they
estimate (eq. 13 with Boole's sum is the expected number of targets detected in Q)."""

from __future__ import annotations

import numpy as np
import pytest
from factories import one_target, small_dict
from references import assert_sound, solve_strict
from scipy.interpolate import RegularGridInterpolator

import pursuit_nlp as pn
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.sensing import joint_detection_at


@pytest.fixture(scope="module")
def small_run() -> tuple[pn.Scenario, pn.RunResult]:
    sc = pn.load_scenario(small_dict(grid={"cells": [40, 40]}))
    return sc, pn.solve(sc)


def test_expected_detections_in_region_match_the_objective(small_run) -> None:
    """E[sum_i F(x_i, p_t) 1{x_i in Q}] is exactly H_bar_t (Boole's sum): the Monte Carlo
    estimate must agree with the objective within its standard error (plus the grid's 1e-3)."""
    sc, res = small_run
    ev = pn.evaluate(res, sc, runs=40_000, seed=11)
    se = np.sqrt((ev.detection_stderr**2).sum(axis=1))  # per-target terms are independent
    err = np.abs(ev.expected_detected_in_region - res.objective)
    assert np.all(err <= 4 * se + 1e-3 * res.objective), (err / se).max()


def test_evaluation_is_seeded_and_bounded(small_run) -> None:
    sc, res = small_run
    a = pn.evaluate(res, sc, runs=500, seed=3)
    b = pn.evaluate(res, sc, runs=500, seed=3)
    c = pn.evaluate(res, sc, runs=500, seed=4)
    np.testing.assert_array_equal(a.detection_probability, b.detection_probability)
    assert not np.array_equal(a.detection_probability, c.detection_probability)
    assert np.all((a.detection_probability >= 0) & (a.detection_probability <= 1))
    assert a.detection_probability.shape == (sc.steps, sc.n_targets)
    assert np.all(a.expected_detected >= a.expected_detected_in_region - 1e-15)


def test_evaluate_rejects_bad_runs(small_run) -> None:
    sc, res = small_run
    with pytest.raises(ValueError, match="runs: must be an integer >= 2"):
        pn.evaluate(res, sc, runs=1)


def test_evaluate_rejects_a_result_of_another_scenario(small_run) -> None:
    _, res = small_run
    with pytest.raises(ValueError, match="result: its positions do not match"):
        pn.evaluate(res, pn.load_scenario(small_dict(steps=3)), runs=10)


def test_monte_carlo_evaluation_repeats_with_its_seed() -> None:
    """The scenario's seed by default: the same estimate twice, another with another seed."""
    sc = pn.load_scenario(small_dict(steps=3))
    res = solve_strict(sc)
    a, b = pn.evaluate(res, sc, runs=50), pn.evaluate(res, sc, runs=50)
    np.testing.assert_array_equal(a.detection_probability, b.detection_probability)
    assert a.seed == sc.seed and a.runs == 50
    c = pn.evaluate(res, sc, runs=50, seed=1)
    assert not np.array_equal(a.detection_probability, c.detection_probability)


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
def test_a_point_target_is_detected_with_the_objective_s_probability(rule: str) -> None:
    """w_cov = 0: a point is deposited on the nodes around it with the linear (cloud-in-cell)
    weights, so the coverage is the multilinear interpolant of the fleet's detection
    probability (eq. 8) at x0 + t B mu_w; Monte Carlo, whose target is then deterministic,
    gives eq. 8 at the point itself, an interpolation error O(h^2) away."""
    x0, w_mean = np.array([-1.3, 0.4]), np.array([1.0, -0.5])
    d = one_target(x0=x0.tolist(), w_mean=w_mean.tolist(), w_cov=[[0.0, 0.0], [0.0, 0.0]])
    d["grid"] = {"cells": [16, 16], "rule": rule}
    sc = pn.load_scenario(d)
    res = solve_strict(sc)
    assert_sound(sc, res)
    quad = integration_grid(sc.region, sc.grid)
    means = [x0 + 0.1 * t * w_mean for t in range(1, sc.steps + 1)]  # B = 0.1 I
    mesh = np.stack(np.meshgrid(*quad.axes, indexing="ij"), axis=-1)
    interpolant = [
        RegularGridInterpolator(quad.axes, joint_detection_at(mesh, p, sc.lambdas, sc.f0s))(m)[0]
        for m, p in zip(means, res.positions[1:], strict=True)
    ]
    np.testing.assert_allclose(res.objective, interpolant, rtol=1e-9)
    detect = np.array(
        [joint_detection_at(m, p, sc.lambdas, sc.f0s) for m, p in zip(means, res.positions[1:])]
    )
    np.testing.assert_allclose(res.objective, detect, rtol=0.05)
    ev = pn.evaluate(res, sc, runs=5)
    np.testing.assert_allclose(ev.detection_probability[:, 0], detect, rtol=1e-12)
    assert np.all(ev.detection_stderr <= 1e-15)

"""Monte Carlo evaluation: detection rates against the objective they estimate."""

from __future__ import annotations

import numpy as np
import pytest

import pursuit_nlp as pn


@pytest.fixture(scope="module")
def small_run() -> tuple[pn.Scenario, pn.RunResult]:
    from factories import small_dict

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

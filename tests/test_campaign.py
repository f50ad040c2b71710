"""Monte Carlo campaigns (campaign.py): the same metrics on one worker, several, or a
Dask cluster; their confidence bands; and their files, staged like every output."""

from __future__ import annotations

import json
import math
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from factories import SCENARIOS, small_dict
from references import files_in
from scipy.stats import bootstrap

import pursuit_nlp as pn
from pursuit_nlp import campaign
from pursuit_nlp.campaign import run_campaign
from pursuit_nlp.campaign_files import CAMPAIGN_FILES, write_campaign
from pursuit_nlp.metrics import campaign_metrics, paired_difference, per_step_band

RUNS = 4


#: Figures that do not depend on timing or on where the episodes ran.
_TIMING = {
    "wall_s",
    "episodes_per_second",
    "workers",
    "backend",
    "episode_solve_s_mean",
    "episode_wall_s_mean",
}


def _figures(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in _TIMING}


@pytest.fixture(scope="module")
def scenario() -> pn.Scenario:
    return pn.load_scenario(small_dict(steps=5, grid={"cells": [12, 12]}))


@pytest.fixture(scope="module")
def one_worker(scenario: pn.Scenario) -> dict:
    return campaign_metrics(run_campaign(scenario, RUNS, "closed", workers=1))


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_same_metrics_on_one_and_two_workers(
    scenario: pn.Scenario, one_worker: dict, start: str
) -> None:
    """Forked workers (this process alone) and spawned ones (another thread runs here,
    which rules out forking) give the one worker's metrics, bit for bit."""
    if threading.active_count() > 1:
        pytest.skip("an earlier test left a thread running: workers are spawned anyway")
    assert campaign._context().get_start_method() == "fork"
    stop = threading.Event()
    other = threading.Thread(target=stop.wait) if start == "spawn" else None
    if other is not None:
        other.start()
    try:
        assert campaign._context().get_start_method() == start
        two = campaign_metrics(run_campaign(scenario, RUNS, "closed", workers=2))
    finally:
        stop.set()
        if other is not None:
            other.join()
    assert _figures(two) == _figures(one_worker)
    assert two["workers"] == 2 and two["backend"] == "pool"
    for key in (
        "mode",
        "runs",
        "detected_fraction_mean",
        "detected_fraction_ci95",
        "episodes_per_second",
    ):
        assert key in two
    lo, hi = two["detected_fraction_ci95"]
    assert lo <= two["detected_fraction_mean"] <= hi


def test_same_metrics_on_a_dask_local_cluster(scenario: pn.Scenario, one_worker: dict) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        on_dask = campaign_metrics(
            run_campaign(scenario, RUNS, "closed", dask=cluster.scheduler_address)
        )
    assert _figures(on_dask) == _figures(one_worker)
    assert on_dask["backend"] == "dask"


def test_paired_difference_needs_the_same_seeds(scenario: pn.Scenario) -> None:
    a = run_campaign(scenario, 2, "open", seed=1)
    b = run_campaign(scenario, 2, "open", seed=2)
    with pytest.raises(ValueError, match="share their seed"):
        paired_difference(a, b)
    with pytest.raises(ValueError, match="runs: must be a positive integer"):
        run_campaign(scenario, 0)
    with pytest.raises(ValueError, match="mode: must be one of open, closed"):
        run_campaign(scenario, 1, "half")


@pytest.mark.slow
def test_closed_loop_detects_more_than_open_loop_on_fig4() -> None:
    sc = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    closed = run_campaign(sc, 100, "closed", workers=2)
    open_ = run_campaign(sc, 100, "open", workers=2)
    diff = paired_difference(closed, open_)
    assert diff["detected_fraction_difference_ci95"][0] > 0


def test_per_step_band_is_the_normal_95_percent_interval() -> None:
    values = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]])
    band = per_step_band(values)
    half = 1.959963984540054 * 2.0 / math.sqrt(3)  # sd 2 of (0, 2, 4), 3 runs
    np.testing.assert_allclose(band["mean"], [2.0, 1.0])
    np.testing.assert_allclose(band["low"], [2.0 - half, 1.0])
    np.testing.assert_allclose(band["high"], [2.0 + half, 1.0])
    one = per_step_band(values[:1])
    assert one["low"] == one["mean"] == one["high"] == [0.0, 1.0]


def test_the_band_of_a_distance_stays_in_its_support_and_is_scipy_s_bootstrap() -> None:
    """Skewed nonnegative values (a few large errors among small ones), where the normal
    interval reaches below zero: the band of a distance is the bootstrap percentile
    interval of the mean, within [min, max] of the values, and close to scipy's own; a
    step unknown in some episodes (NaN: no belief with mass in Q) is the mean of the rest,
    a step unknown in all is null."""
    rng = np.random.default_rng(4)
    values = rng.lognormal(-2.0, 1.5, size=(12, 3))
    values[0, 1] = 40.0  # one far-off episode at step 2
    normal = per_step_band(values)
    assert normal["low"][1] < 0.0
    band = per_step_band(values, bounded=True)
    low, high = np.array(band["low"]), np.array(band["high"])
    assert np.all(low >= values.min(axis=0)) and np.all(high <= values.max(axis=0))
    ref = bootstrap((values,), np.mean, axis=0, method="percentile", n_resamples=20000, rng=1)
    np.testing.assert_allclose(low, ref.confidence_interval.low, rtol=0.25)
    np.testing.assert_allclose(high, ref.confidence_interval.high, rtol=0.25)
    unknown = values.copy()
    unknown[:4, 0] = np.nan
    unknown[:, 2] = np.nan
    part = per_step_band(unknown, bounded=True)
    assert part["mean"][0] == pytest.approx(values[4:, 0].mean())
    assert part["mean"][2] is None and part["low"][2] is None and part["high"][2] is None
    assert part["low"][0] >= values[4:, 0].min()


def test_the_band_of_a_share_stays_in_zero_one() -> None:
    """Eleven episodes that saw everything and one that saw a fifth: the normal interval
    of the mean reaches above 1, the band of a share (bootstrap percentile) stays within
    the shares seen."""
    shares = np.array([[1.0]] * 11 + [[0.2]])
    assert per_step_band(shares)["high"][0] > 1.0
    band = per_step_band(shares, bounded=True)
    assert 0.2 <= band["low"][0] <= band["mean"][0] <= band["high"][0] <= 1.0


def test_metrics_of_a_campaign(scenario: pn.Scenario) -> None:
    c = run_campaign(scenario, 3, "open", seed=2)
    assert (c.runs, c.mode, c.seed, c.workers, c.backend) == (3, "open", 2, 1, "process")
    m = campaign_metrics(c)
    assert m["detected_fraction_mean"] == pytest.approx(c.detected_fractions.mean())
    lo, hi = m["detected_fraction_ci95"]
    assert lo <= m["detected_fraction_mean"] <= hi
    assert len(m["detected_fraction_per_step"]["mean"]) == scenario.steps
    assert m["solves_not_converged"] == 0 and m["fallback_steps"] == 0  # the open loop solves once
    assert 0.0 <= m["never_detected_share"] <= 1.0
    with pytest.raises(ValueError, match="workers: must be a positive integer"):
        run_campaign(scenario, 1, workers=0)


def test_metrics_are_those_of_the_episodes(scenario: pn.Scenario) -> None:
    """Every figure of ``metrics.json`` recomputed from the episodes here: the means with
    NumPy; the paired difference's interval as the normal one (mean +- 1.96 sd / sqrt(n));
    the bootstrap bands against scipy's percentile bootstrap, within a fifth of a standard
    error of the mean (here they agree exactly; a 90 % band is a quarter off)."""
    closed = run_campaign(scenario, 30, "closed", seed=5)
    open_ = run_campaign(scenario, 30, "open", seed=5)
    for c in (closed, open_):
        m = campaign_metrics(c)
        frac = np.array([e.detected.mean() for e in c.episodes])
        assert m["detected_fraction_mean"] == pytest.approx(frac.mean(), rel=1e-12)
        se = frac.std(ddof=1) / math.sqrt(frac.size)
        ref = bootstrap((frac,), np.mean, method="percentile", n_resamples=20000, rng=1)
        interval = ref.confidence_interval
        np.testing.assert_allclose(m["detected_fraction_ci95"], interval, atol=0.2 * se)
        # first detections: the 1-based step of each target's first detection, if any
        firsts = [
            np.flatnonzero(e.detected[:, i])[0] + 1.0
            for e in c.episodes
            for i in range(e.detected.shape[1])
            if e.detected[:, i].any()
        ]
        pairs = sum(e.detected.shape[1] for e in c.episodes)
        assert m["first_detection_mean"] == pytest.approx(np.mean(firsts), rel=1e-12)
        assert m["never_detected_share"] == pytest.approx(1.0 - len(firsts) / pairs, rel=1e-12)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # (steps with no belief in Q)
            per_step = np.nanmean(np.stack([e.tracking_error for e in c.episodes]), axis=2)
            per_run = np.nanmean(per_step, axis=1)
        assert m["tracking_error_mean"] == pytest.approx(np.nanmean(per_run), rel=1e-12)
        band = m["detected_fraction_per_step"]
        steps = np.stack([e.detected.mean(axis=1) for e in c.episodes])
        np.testing.assert_allclose(band["mean"], steps.mean(axis=0), rtol=1e-12)
    diff = closed.detected_fractions - open_.detected_fractions
    half = 1.959963984540054 * diff.std(ddof=1) / math.sqrt(diff.size)
    paired = paired_difference(closed, open_)
    assert paired["detected_fraction_difference_mean"] == pytest.approx(diff.mean(), abs=1e-15)
    np.testing.assert_allclose(
        paired["detected_fraction_difference_ci95"], [diff.mean() - half, diff.mean() + half]
    )
    assert paired["closed_better_share"] == pytest.approx(np.mean(diff > 0), rel=1e-12)


def test_a_campaign_is_written_whole(scenario: pn.Scenario, tmp_path: Path) -> None:
    """metrics.json, one CSV per episode and the figures, staged and moved in together;
    with two campaigns on the same seeds, their paired difference as well."""
    closed = run_campaign(scenario, 2, "closed", seed=3)
    open_ = run_campaign(scenario, 2, "open", seed=3)
    out = tmp_path / "out"
    names = write_campaign(out, [open_, closed])
    assert names == files_in(out) == sorted(CAMPAIGN_FILES)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mode"] == "both" and metrics["runs"] == 2 and metrics["seed"] == 3
    diff = paired_difference(closed, open_)
    assert metrics["detected_fraction_difference_mean"] == diff["detected_fraction_difference_mean"]
    assert metrics["detected_fraction_mean"] == metrics["closed"]["detected_fraction_mean"]
    rows = (out / "episodes" / "open_0001.csv").read_text().splitlines()
    assert len(rows) == 1 + scenario.steps * scenario.n_targets
    assert files_in(tmp_path) == ["out"]
    # without figures, and a single campaign: its own metrics at the top
    names = write_campaign(out, [closed], plots=False)
    assert names == ["episodes", "metrics.json"] and files_in(out) == names
    assert json.loads((out / "metrics.json").read_text())["mode"] == "closed"

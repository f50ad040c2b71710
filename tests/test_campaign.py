"""Campaigns of seeded episodes: the same metrics on any number of workers, and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from factories import small_dict

import pursuit_nlp as pn
from pursuit_nlp.campaign import campaign_metrics, paired_difference, run_campaign
from pursuit_nlp.cli import main

RUNS = 4

#: Figures that do not depend on timing or on where the episodes ran.
_TIMING = {"wall_s", "episodes_per_second", "workers", "backend", "episode_solve_s_mean",
           "episode_wall_s_mean"}


def _figures(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in _TIMING}


@pytest.fixture(scope="module")
def scenario() -> pn.Scenario:
    return pn.load_scenario(small_dict(steps=5, grid={"cells": [12, 12]}))


@pytest.fixture(scope="module")
def one_worker(scenario: pn.Scenario) -> dict:
    return campaign_metrics(run_campaign(scenario, RUNS, "closed", workers=1))


def test_same_metrics_on_one_and_two_workers(scenario: pn.Scenario, one_worker: dict) -> None:
    two = campaign_metrics(run_campaign(scenario, RUNS, "closed", workers=2))
    assert _figures(two) == _figures(one_worker)
    assert two["workers"] == 2 and two["backend"] == "pool"
    for key in ("mode", "runs", "detected_fraction_mean", "detected_fraction_ci95", "episodes_per_second"):
        assert key in two
    lo, hi = two["detected_fraction_ci95"]
    assert lo <= two["detected_fraction_mean"] <= hi


def test_same_metrics_on_a_dask_local_cluster(scenario: pn.Scenario, one_worker: dict) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        on_dask = campaign_metrics(run_campaign(scenario, RUNS, "closed", dask=cluster.scheduler_address))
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


def test_cli_simulate_writes_metrics_csv_and_plots(tmp_path: Path) -> None:
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(small_dict(steps=4, grid={"cells": [12, 12]})))
    out = tmp_path / "out"
    code = main(["simulate", str(path), "--runs", "2", "--mode", "both", "-o", str(out), "--quiet"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mode"] == "both" and metrics["runs"] == 2
    assert metrics["open"]["mode"] == "open" and metrics["closed"]["runs"] == 2
    assert len(metrics["detected_fraction_ci95"]) == 2
    assert "detected_fraction_difference_ci95" in metrics
    assert sorted(p.name for p in (out / "episodes").iterdir()) == [
        "closed_0000.csv", "closed_0001.csv", "open_0000.csv", "open_0001.csv"]
    for name in ("detected_fraction.png", "tracking_error.png", "first_detection.png"):
        assert (out / name).stat().st_size > 0
    header = (out / "episodes" / "closed_0000.csv").read_text().splitlines()[0]
    assert header.startswith("step,target,true_x,true_y,belief_x,belief_y")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_cli_simulate_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(small_dict(tracking={"measurement_cov": [[1.0, 2.0], [2.0, 1.0]]})))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--runs", "2", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tracking.measurement_cov: not positive semidefinite" in err[0]
    assert not out.exists()
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(path), "--runs", "0"])
    assert exc.value.code == 2

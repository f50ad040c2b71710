"""The benchmark harness (benchmarks/): its machinery on a tiny scenario, not its timings."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks import harness, report, studies
from pursuit_nlp.loading import with_planner


@pytest.fixture(scope="module")
def tiny_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The targets and baseline studies, once, on 6 x 6 cells and 3 steps, 1 repeat."""
    out = tmp_path_factory.mktemp("bench")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PURSUIT_NLP_COMPILE", "0")  # no C compiler runs in this test
        base = studies.table1(10, 3, cells=6, steps=3)
        studies.targets(1, out, base=base, ks=(1, 2), solvers=("sqpmethod",))
        studies.baseline(1, out, scenario=base, methods=(("greedy", None, "sqpmethod"),))
    report.write_readme(out)
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _check_medians(rows: list[dict[str, str]]) -> int:
    checked = 0
    for row in rows:
        for key, med in row.items():
            if not key.endswith("_median") or med == "":
                continue
            stem = key[: -len("_median")]
            lo, hi = float(row[f"{stem}_min"]), float(row[f"{stem}_max"])
            assert lo <= float(med) <= hi, (key, lo, med, hi)
            checked += 1
    return checked


def test_targets_study_files(tiny_out: Path) -> None:
    rows = _rows(tiny_out / "targets.csv")
    assert [r["targets"] for r in rows] == ["1", "2"]
    for col in (
        "solver",
        "runs",
        "wall_s_median",
        "wall_s_min",
        "wall_s_max",
        "solve_s_median",
        "per_solve_s_median",
        "objective_median",
        "converged",
    ):
        assert col in rows[0], col
    assert all(r["runs"] == "1" and r["errors"] == "0" for r in rows)
    assert _check_medians(rows) > 10
    assert len(_rows(tiny_out / "targets_runs.csv")) == 2
    png = tiny_out / "targets.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((tiny_out / "targets.json").read_text())
    for key in ("cpu", "cores", "python", "casadi", "numpy", "scipy", "pursuit_nlp", "date"):
        assert data["machine"][key], key
    assert any("targets / 1 target" in t["target"] for t in data["targets"])


def test_baseline_study_files(tiny_out: Path) -> None:
    rows = _rows(tiny_out / "baseline.csv")
    assert [r["method"] for r in rows] == ["slsqp-greedy", "greedy sqpmethod"]
    ours = rows[1]
    for col in (
        "speedup_incl_median",
        "speedup_excl_median",
        "objective_rel_median",
        "slowdown_incl_median",
    ):
        assert ours[col] != "", col
    base = rows[0]
    assert float(base["loop_s_median"]) < float(base["wall_s_median"])  # the weights take time
    _check_medians(rows)
    assert (tiny_out / "baseline.png").exists()
    # the same problem solved two ways: the objectives agree closely
    assert abs(float(ours["objective_rel_median"])) < 1e-3


def test_readme_and_history(tiny_out: Path) -> None:
    text = (tiny_out / "README.md").read_text()
    assert "\n## Targets\n" in text and "![targets](targets.png)" in text
    assert "![baseline](baseline.png)" in text
    hist = _rows(tiny_out / "history.csv")
    assert {h["study"] for h in hist} == {"targets", "baseline"}


def test_stats_and_summary() -> None:
    assert harness.stats([3.0, 1.0, 2.0, math.nan]) == (2.0, 1.0, 3.0)
    assert all(math.isnan(x) for x in harness.stats([]))
    raw = [{"a": 1, "t": 1.0}, {"a": 1, "t": 3.0}, {"a": 2, "t": 5.0}, {"a": 2, "error": "boom"}]
    s = harness.summarize(raw, ["a"], ["t"])
    assert [(r["a"], r["runs"], r["errors"], r["t_median"]) for r in s] == [
        (1, 2, 0, 2.0),
        (2, 1, 1, 5.0),
    ]


def test_extra_pursuers_are_valid() -> None:
    sc = studies.table1(5, 10)  # load_scenario checks the region and the collision radius
    assert sc.n_pursuers == 10


def test_solver_floor_toy_is_solved_alike_by_both_solvers() -> None:
    """The toy of ``benchmarks.solver_floor``: IPOPT and sqpmethod reach the same point (so the
    per-iteration times compare like with like), IPOPT in more iterations."""
    from benchmarks.solver_floor import toy_problem

    toys = {s: toy_problem(s) for s in ("ipopt", "sqpmethod")}
    for toy in toys.values():
        toy.evaluate()
    np.testing.assert_allclose(toys["ipopt"].io["x"], toys["sqpmethod"].io["x"], atol=1e-6)
    its = {s: t.stats()["iter_count"] for s, t in toys.items()}
    assert its["ipopt"] > its["sqpmethod"] >= 1


@pytest.mark.parametrize("which", ["fig4", "table1"])
def test_the_objective_is_close_to_a_fine_reference_at_every_step(which: str) -> None:
    """``benchmarks.accuracy``'s first table at the scenarios' lambda, on a coarser reference
    (3-point Gauss-Legendre on 150^2 cells, which agrees with 500^2 to 1e-10): the 40 x 40
    grid's coverage of random fleets errs by less than 2e-4 at every step (1.2e-4 on fig4,
    3.2e-5 on Table I; 1e-3 is the promise), and every target's masses sum to its exact
    probability of Q to 1e-6."""
    from benchmarks.accuracy import coverage_errors, mass_errors, reference
    from benchmarks.studies import fig4, table1

    sc = fig4() if which == "fig4" else table1(n_targets=10)
    steps = tuple(range(1, sc.steps + 1))
    errors = coverage_errors(sc, reference(sc, steps, ref_cells=150, lambdas=(0.25,)))[0.25]
    assert set(errors) == set(steps)
    assert max(errors.values()) < 2e-4
    assert np.all(mass_errors(sc) < 1e-6)


@pytest.mark.parametrize("strategy", ["greedy", "full"])
def test_the_profile_of_auto_is_that_of_its_first_solver(
    strategy: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``auto`` windows are solved by its first solver (sqpmethod for single integrators), so
    the profile re-solves them with that solver: the same solves and iterations as the
    sqpmethod row (auto once failed here: a WindowProblem takes no ``auto``)."""
    monkeypatch.setenv("PURSUIT_NLP_COMPILE", "0")
    # (options of both solvers: auto's windows keep sqpmethod's only)
    base = studies.table1(2, 3, cells=6, steps=3)
    sc = with_planner(base, options={"ipopt.tol": 1e-8, "tol_pr": 1e-8})
    auto = studies._where(sc, strategy, "auto", {})
    sqp = studies._where(with_planner(base, options={"tol_pr": 1e-8}), strategy, "sqpmethod", {})
    assert auto["solves"] == sqp["solves"] == (3 if strategy == "greedy" else 1)
    assert auto["iterations"] == sqp["iterations"] > 0

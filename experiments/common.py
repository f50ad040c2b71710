"""What the experiment scripts share: paths, saving, and the lambda sweep of Figs. 7-8."""

from __future__ import annotations

import dataclasses
import functools
import os
import time
import warnings
from pathlib import Path

from matplotlib.figure import Figure, FigureBase

import pursuit_nlp as pn
from pursuit_nlp.loading import with_pursuers
from pursuit_nlp.plotting import save_figure
from pursuit_nlp.results import RunResult
from pursuit_nlp.run import solve
from pursuit_nlp.scenario import Scenario, Sensing

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
#: Where the PNGs go (the environment variable PURSUIT_NLP_FIGURES overrides it).
FIGURES = Path(os.environ.get("PURSUIT_NLP_FIGURES", ROOT / "docs" / "figures"))
#: The decay rates of the paper's Figs. 2, 7 and 8.
LAMBDAS = (0.25, 1.0, 2.0)


def save(fig: FigureBase, name: str) -> Path:
    """Save ``fig`` (or the figure it belongs to) as ``docs/figures/<name>.png``, atomically."""
    FIGURES.mkdir(parents=True, exist_ok=True)
    root = fig.get_figure(root=True)
    if not isinstance(root, Figure):
        raise TypeError("the figure to save has no root figure")
    path = save_figure(root, FIGURES / f"{name}.png", dpi=150)
    print(f"wrote {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
    return path


def timed_solve(sc: Scenario) -> RunResult:
    """Solve and print a one-line account (objective, time, statuses, warnings)."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = solve(sc)
    notes = sorted(
        {
            " ".join(str(w.message).split())
            for w in caught
            if not issubclass(w.category, pn.SolverWarning)
        }
    )  # statuses: printed below
    bad = f", not converged at steps {res.failed_steps}" if res.failed_steps else ""
    extra = f" (warnings: {'; '.join(notes)})" if notes else ""
    took = time.perf_counter() - t0
    print(f"  {sc.name}: objective {res.objective_total:.4f}, {took:.1f} s{bad}{extra}")
    return res


def with_lambda(sc: Scenario, lam: float) -> Scenario:
    """The scenario with every pursuer's sensing decay rate set to ``lam``."""
    pursuers = tuple(
        dataclasses.replace(p, sensing=Sensing(lam, p.sensing.f0)) for p in sc.pursuers
    )
    return dataclasses.replace(with_pursuers(sc, pursuers), name=f"{sc.name}-lambda{lam:g}")


@functools.lru_cache(maxsize=1)
def lambda_sweep() -> tuple[tuple[Scenario, ...], tuple[RunResult, ...]]:
    """The 3-pursuer, 6-target scenario (Fig. 4's) solved for lambda = 0.25, 1 and 2."""
    base = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    scenarios = tuple(with_lambda(base, lam) for lam in LAMBDAS)
    print("solving the lambda sweep (3 pursuers, 6 targets, 30 steps, greedy IPOPT):")
    return scenarios, tuple(timed_solve(sc) for sc in scenarios)

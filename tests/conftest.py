"""Fixtures shared by the tests."""

from __future__ import annotations

import warnings

import pytest
from factories import SCENARIOS, small_dict

import pursuit_nlp as pn

#: The strategies fig4 is solved with, and their horizons (None: the strategy's window).
FIG4_STRATEGIES = [("greedy", None), ("receding", 5), ("full", None)]


@pytest.fixture
def small() -> pn.Scenario:
    return pn.load_scenario(small_dict())


@pytest.fixture(scope="session")
def fig4() -> pn.Scenario:
    return pn.load_scenario(SCENARIOS / "paper_fig4.yaml")


@pytest.fixture(scope="session")
def fig4_runs(fig4: pn.Scenario) -> dict[tuple[str, str], pn.RunResult]:
    """Every strategy x solver on paper_fig4.yaml, solved once for the session (they must
    converge: a SolverWarning is an error)."""
    runs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", pn.SolverWarning)
        for strategy, horizon in FIG4_STRATEGIES:
            for solver in ("ipopt", "sqpmethod"):
                runs[strategy, solver] = pn.solve(
                    fig4, strategy=strategy, horizon=horizon, solver=solver
                )
    return runs

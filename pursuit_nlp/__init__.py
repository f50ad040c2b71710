"""pursuit-nlp: coverage and stochastic multi-target tracking by a fleet of pursuers.

The targets' forward stochastic reach densities (Lemma 2) give a likelihood map of where
they will be; the pursuers' joint detection (eq. 8), integrated against it (eq. 13), is
maximised over their reachable positions (P1); then the least-effort controls that realise
the plan are found (P2).

The names below are loaded on first use, so that ``import pursuit_nlp`` (and the command
line's ``--help`` and ``--version``) do not pay for CasADi, SciPy or matplotlib.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ._version import __version__
    from .beliefs import BeliefFilter
    from .campaign import Campaign, run_campaign
    from .episodes import Episode, EpisodeRunner
    from .exceptions import PursuitError, ResultError, ScenarioError, SolverWarning
    from .loading import load_scenario, with_planner
    from .metrics import campaign_metrics
    from .objective import CoverageObjective, expected_coverage
    from .quadrature import integration_grid
    from .results import RunResult, verify
    from .run import solve
    from .scenario import Scenario
    from .simulation import Evaluation, evaluate
    from .targets import sample_target_trajectories, target_moments
    from .weights import coverage_weights

#: Where each public name lives.
_HOMES = {
    "__version__": "_version",
    "BeliefFilter": "beliefs",
    "Campaign": "campaign",
    "CoverageObjective": "objective",
    "Episode": "episodes",
    "EpisodeRunner": "episodes",
    "Evaluation": "simulation",
    "PursuitError": "exceptions",
    "ResultError": "exceptions",
    "RunResult": "results",
    "Scenario": "scenario",
    "ScenarioError": "exceptions",
    "SolverWarning": "exceptions",
    "campaign_metrics": "metrics",
    "coverage_weights": "weights",
    "evaluate": "simulation",
    "expected_coverage": "objective",
    "integration_grid": "quadrature",
    "load_scenario": "loading",
    "run_campaign": "campaign",
    "sample_target_trajectories": "targets",
    "solve": "run",
    "target_moments": "targets",
    "verify": "results",
    "with_planner": "loading",
}

__all__ = [
    "BeliefFilter",
    "Campaign",
    "CoverageObjective",
    "Episode",
    "EpisodeRunner",
    "Evaluation",
    "PursuitError",
    "ResultError",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "SolverWarning",
    "__version__",
    "campaign_metrics",
    "coverage_weights",
    "evaluate",
    "expected_coverage",
    "integration_grid",
    "load_scenario",
    "run_campaign",
    "sample_target_trajectories",
    "solve",
    "target_moments",
    "verify",
    "with_planner",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'pursuit_nlp' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{home}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})

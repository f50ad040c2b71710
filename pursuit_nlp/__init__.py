"""pursuit-nlp: coverage and stochastic multi-target tracking by a fleet of pursuers.

The method of the paper in ``shared/paper.md``: forward stochastic reach densities of
the targets (Lemma 2), joint detection by range sensors (eq. 8), the coverage
objective (eq. 13) maximised over the pursuers' reachable positions (P1), then the
least-effort controls that realise them (P2).
"""

from __future__ import annotations

from ._version import __version__
from .campaign import Campaign, campaign_metrics, run_campaign
from .exceptions import PursuitError, ResultError, ScenarioError, SolverWarning
from .objective import CoverageObjective, expected_coverage
from .quadrature import coverage_weights, integration_grid
from .results import RunResult, verify
from .run import solve
from .scenario import Scenario, load_scenario
from .simulation import Evaluation, evaluate
from .targets import sample_target_trajectories, target_moments
from .tracking import BeliefFilter, Episode, EpisodeRunner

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
]

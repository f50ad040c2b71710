"""pursuit-nlp: coverage and stochastic multi-target tracking by a fleet of pursuers.

The method of the paper in ``shared/paper.md``: forward stochastic reach densities of
the targets (Lemma 2), joint detection by range sensors (eq. 8), the coverage
objective (eq. 13) maximised over the pursuers' reachable positions (P1), then the
least-effort controls that realise them (P2).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .exceptions import PursuitError, ResultError, ScenarioError, SolverWarning
from .objective import CoverageObjective, expected_coverage
from .quadrature import coverage_weights, integration_grid
from .results import RunResult, verify
from .run import solve
from .scenario import Scenario, load_scenario
from .simulation import Evaluation, evaluate
from .targets import sample_target_trajectories, target_moments

try:
    __version__ = version("pursuit-nlp")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = [
    "__version__",
    "PursuitError",
    "ScenarioError",
    "ResultError",
    "SolverWarning",
    "Scenario",
    "load_scenario",
    "target_moments",
    "sample_target_trajectories",
    "integration_grid",
    "coverage_weights",
    "CoverageObjective",
    "expected_coverage",
    "solve",
    "RunResult",
    "verify",
    "evaluate",
    "Evaluation",
]

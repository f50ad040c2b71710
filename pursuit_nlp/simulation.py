"""Monte Carlo evaluation of a plan against realised target trajectories.

Targets are simulated from eq. 1 (seeded); at each step the fleet's probability of
detecting each target is eq. 8 at the target's true position.  Averaged over runs
this estimates ``E[F(x_t^i, p_t)]``; summed over targets it is the expected number
of detected targets, which for targets counted only inside Q is exactly what the
objective ``H_bar_t`` (eq. 13, Boole's sum) measures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .results import RunResult
from .scenario import Scenario
from .sensing import joint_detection_at
from .targets import sample_target_trajectories

__all__ = ["Evaluation", "evaluate"]


@dataclass
class Evaluation:
    """Monte Carlo detection figures of a plan.

    Attributes
    ----------
    detection_probability : ndarray (T, N)
        Mean over runs of the fleet's detection probability of each target at step ``t = 1..T``.
    detection_stderr : ndarray (T, N)
        Its standard error.
    expected_detected : ndarray (T,)
        Expected number of detected targets per step.
    expected_detected_in_region : ndarray (T,)
        The same, counting only targets inside Q (comparable with the objective).
    runs : int
    seed : int
    """

    detection_probability: np.ndarray
    detection_stderr: np.ndarray
    expected_detected: np.ndarray
    expected_detected_in_region: np.ndarray
    runs: int
    seed: int


def evaluate(
    result: RunResult, scenario: Scenario, *, runs: int = 1000, seed: int | None = None
) -> Evaluation:
    """Estimate detection rates of ``result`` by simulating ``runs`` target realisations.

    Parameters
    ----------
    result
        A planning result for ``scenario``.
    scenario
        The scenario that was solved.
    runs
        Number of Monte Carlo realisations (``>= 2``).
    seed
        Seed of the realisations (default: the scenario's ``seed``).

    Raises
    ------
    ValueError
        If ``runs < 2`` or the result does not fit the scenario.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 2:
        raise ValueError(f"runs: must be an integer >= 2, not {runs!r}")
    T = scenario.steps
    if result.positions.shape != (T + 1, scenario.n_pursuers, scenario.dim):
        raise ValueError(
            "result: its positions do not match the scenario's steps, pursuers and dimension"
        )
    seed = scenario.seed if seed is None else seed
    x = sample_target_trajectories(scenario, runs, rng=seed)  # (runs, T+1, N, m)
    prob = np.empty((runs, T, scenario.n_tracked))
    for t in range(1, T + 1):
        prob[:, t - 1] = joint_detection_at(
            x[:, t], result.positions[t], scenario.lambdas, scenario.f0s
        )
    inside = scenario.region.contains(x[:, 1:])  # (runs, T, N)
    mean = prob.mean(axis=0)
    return Evaluation(
        detection_probability=mean,
        detection_stderr=prob.std(axis=0, ddof=1) / np.sqrt(runs),
        expected_detected=mean.sum(axis=1),
        expected_detected_in_region=(prob * inside).mean(axis=0).sum(axis=1),
        runs=runs,
        seed=seed,
    )

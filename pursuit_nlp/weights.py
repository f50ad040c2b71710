"""Coverage weights ``W_{t,k}``: the targets' likelihood of eqs. 11-12 on the grid's nodes.

The weights of step ``t`` combine every target's node masses at ``t``
(:mod:`pursuit_nlp.masses`) by the scenario's ``aggregate``: Boole's sum (eqs. 11-12) or
the union, the probability that at least one target lies at the node.  They are the
only place where targets enter the objective.
"""

from __future__ import annotations

import numpy as np

from .exceptions import InvariantError
from .masses import gaussian_masses
from .quadrature import Quadrature, integration_grid
from .scenario import Scenario
from .targets import all_target_moments, target_moments

__all__ = ["aggregate_weights", "coverage_weights", "step_weights"]


def aggregate_weights(masses: np.ndarray, aggregate: str) -> np.ndarray:
    """Combine per-target node masses ``(..., N, K)`` into the coverage weights ``(..., K)``.

    ``sum`` is Boole's bound (eqs. 11-12); ``union`` is the probability that at
    least one target lies in the node's cell, ``1 - prod_i (1 - m_i)``, which the node
    masses make a probability: each lies in [0, 1] (:mod:`pursuit_nlp.masses`), which is
    checked (:class:`~pursuit_nlp.exceptions.InvariantError` otherwise: a mass outside it
    would make a weight that is no probability, a negative one rewarding looking away).
    """
    if aggregate == "sum":
        return masses.sum(axis=-2)
    if masses.size and not (masses.min() >= 0.0 and masses.max() <= 1.0 + 1e-12):
        raise InvariantError(
            f"union weights need node masses in [0, 1], not [{masses.min():.3g}, {masses.max():.3g}]"
        )
    return 1.0 - np.prod(1.0 - masses, axis=-2)


def step_weights(scenario: Scenario, quad: Quadrature, t: int) -> np.ndarray:
    """Coverage weights ``W_{t,k}`` of one step ``t``, shape ``(K,)``."""
    means, covs = target_moments(scenario, t)
    return aggregate_weights(
        gaussian_masses(quad, scenario.region, means, covs), scenario.aggregate
    )


def coverage_weights(scenario: Scenario, quad: Quadrature | None = None) -> np.ndarray:
    """Coverage weights ``W_{t,k}`` of every step ``t = 0 .. T``, shape ``(T+1, K)``."""
    quad = quad or integration_grid(scenario.region, scenario.grid)
    means, covs = all_target_moments(scenario)  # (T+1, N, m), (T+1, N, m, m)
    T1, N, m = means.shape
    masses = gaussian_masses(
        quad, scenario.region, means.reshape(T1 * N, m), covs.reshape(T1 * N, m, m)
    )
    return aggregate_weights(masses.reshape(T1, N, quad.size), scenario.aggregate)

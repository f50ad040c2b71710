"""Coverage weights ``W_{t,k}``: the targets' likelihood of eqs. 11-12 on the grid's nodes.

The weights of step ``t`` combine every target's node masses at ``t``
(:mod:`pursuit_nlp.masses`) by the scenario's ``aggregate``: Boole's sum (eqs. 11-12) or
the union, the probability that at least one target lies at the node.  They are the
only place where targets enter the objective.  A node inside a keep-out zone that
``blocks_view`` has weight zero: no sensor sees into the zone, so it counts for no coverage.

A prior heat map (:mod:`pursuit_nlp.heat_maps`) stands for ``expected`` targets whose
node masses are the map's, diffused to step ``t``: it adds ``expected * m`` to Boole's
sum, and multiplies the union's probability of no target by ``(1 - m)^expected`` (for a
whole number of targets drawn independently from the map, exactly that probability).
"""

from __future__ import annotations

import numpy as np

from .exceptions import InvariantError
from .heat_maps import diffused_masses
from .masses import gaussian_masses
from .quadrature import Quadrature, integration_grid
from .scenario import Scenario
from .targets import all_target_moments, target_moments
from .zones import blind_nodes

__all__ = ["aggregate_weights", "coverage_weights", "step_weights"]


#: At most this many node masses (doubles) exist at once while the weights are made: the
#: masses of the steps and targets are made a block at a time and folded into the weights.
BLOCK_VALUES = 1 << 21


def _check_union(masses: np.ndarray) -> None:
    if masses.size and not (masses.min() >= 0.0 and masses.max() <= 1.0 + 1e-12):
        raise InvariantError(
            f"union weights need node masses in [0, 1], not [{masses.min():.3g}, {masses.max():.3g}]"
        )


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
    _check_union(masses)
    return 1.0 - np.prod(1.0 - masses, axis=-2)


def step_weights(scenario: Scenario, quad: Quadrature, t: int) -> np.ndarray:
    """Coverage weights ``W_{t,k}`` of one step ``t``, shape ``(K,)``."""
    means, covs = target_moments(scenario, t)
    W = _folded(scenario, quad, means[None], covs[None])
    return _seen(scenario, quad, _with_maps(scenario, quad, W, t))[0]


def coverage_weights(
    scenario: Scenario,
    quad: Quadrature | None = None,
    block: int = BLOCK_VALUES,
    moments: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Coverage weights ``W_{t,k}`` of every step ``t = 0 .. T``, shape ``(T+1, K)``; at
    most ``block`` node masses are held at once.  ``moments``: the targets' moments, when
    the caller has them already (:func:`~pursuit_nlp.targets.all_target_moments`)."""
    quad = quad or integration_grid(scenario.region, scenario.grid)
    # (T+1, N, m), (T+1, N, m, m)
    means, covs = all_target_moments(scenario) if moments is None else moments
    W = _folded(scenario, quad, means, covs, block)
    return _seen(scenario, quad, _with_maps(scenario, quad, W, 0))


def _seen(scenario: Scenario, quad: Quadrature, weights: np.ndarray) -> np.ndarray:
    """The weights with the nodes no sensor can see (in zones that block the view) at zero,
    whatever the density there (Gaussian targets and maps alike)."""
    hidden = blind_nodes(scenario.region, quad.nodes)
    if hidden is not None:
        weights[:, hidden] = 0.0
    return weights


def _with_maps(scenario: Scenario, quad: Quadrature, weights: np.ndarray, first: int) -> np.ndarray:
    """The weights ``(S, K)`` of steps ``first ..`` of the Gaussian targets with the maps
    folded in, one map at a time, each standing for its ``expected`` targets."""
    if not scenario.maps:
        return weights
    last = first + weights.shape[0] - 1
    misses = 1.0 - weights
    for prior in scenario.maps:
        masses = diffused_masses(scenario, prior, quad, last)[first:]
        if scenario.aggregate == "sum":
            weights = weights + prior.expected * masses
        else:
            _check_union(masses)
            misses = misses * np.power(1.0 - masses, prior.expected)
    return weights if scenario.aggregate == "sum" else 1.0 - misses


def _folded(
    scenario: Scenario,
    quad: Quadrature,
    means: np.ndarray,
    covs: np.ndarray,
    block: int = BLOCK_VALUES,
) -> np.ndarray:
    """The weights ``(S, K)`` of the densities ``means (S, N, m)``, ``covs (S, N, m, m)``,
    their masses made a block of steps and targets at a time (at most ``block`` of them)
    and folded into the sum or into the product of misses, so that the memory does not
    grow with the number of targets."""
    S, N, m = means.shape
    K = quad.size
    targets = max(1, min(N, block // K))
    steps = max(1, min(S, block // (targets * K)))
    union = scenario.aggregate == "union"
    out = np.full((S, K), 1.0 if union else 0.0)
    for t in range(0, S, steps):
        for i in range(0, N, targets):
            mu, cv = means[t : t + steps, i : i + targets], covs[t : t + steps, i : i + targets]
            s, n = mu.shape[:2]
            block = gaussian_masses(
                quad, scenario.region, mu.reshape(s * n, m), cv.reshape(s * n, m, m)
            ).reshape(s, n, K)
            if union:
                _check_union(block)
                out[t : t + s] *= np.prod(1.0 - block, axis=1)
            else:
                out[t : t + s] += block.sum(axis=1)
    return 1.0 - out if union else out

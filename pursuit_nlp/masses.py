"""Nonnegative node masses of Gaussians on the fixed integration grid.

The coverage objective is ``sum_k W_k F(q_k, p)`` on a fixed tensor grid of nodes ``q_k``;
a target enters only through its *node masses*: numbers, one per node, that must be
nonnegative (they are probabilities: the ``union`` aggregate and the tracking filter's
beliefs need them in [0, 1]), must sum to the target's probability of lying in Q (a step's
weights must not create or lose targets), and must integrate a smooth ``F`` accurately.

**One primitive: the moment deposit** (:func:`~pursuit_nlp.deposit.moment_deposit`).  A mass with a known
mean and variance, lying around node ``c``, goes to the nodes ``c - 1, c, c + 1`` with the
only weights that keep its mass, mean and variance.  They are nonnegative whenever the
variance is at least the smallest any nonnegative deposit can have, that of the linear
(two-node) deposit; otherwise the linear deposit is used, which keeps mass and mean.
Positivity is a property of the construction, never a clip.

**One recursion: axis by axis** (:func:`_axis_by_axis`).  A Gaussian is taken as a chain
of 1-D Gaussians: the marginal of the first axis, then the conditional of each next axis
given a point on the ones before.  At each axis, the conditional of the remaining axes is
either

* resolved by the lattice (every conditional standard deviation at least ``resolve`` cells,
  or a correlated density that no face cuts and no lattice vector sees narrow): its node
  values are taken, density x rule weight, which converge spectrally (:func:`~pursuit_nlp.node_values.node_values`).
  Only faces spoil them: on every line of the chain, the three nodes at each face are
  replaced by the moment deposit of their values plus the face's Euler-Maclaurin deficit,
  the moments the rule's nodes beyond the face would have carried in excess of the integral
  (:mod:`~pursuit_nlp.node_values`), which makes each line exact for quadratics at its faces.  The
  masses are then scaled to the exact probability of the box (:func:`~pursuit_nlp.box_probability.box_probability`),
  which removes what is left at corners (an outer line integrating the inner lines' masses);
* or not: the axis is cut into the nodes' cells, each cell's exact mass, mean and variance
  (closed-form truncated normal moments, the cells also cut where a later axis's face
  crosses, see :mod:`~pursuit_nlp.pieces`), its two Gauss points conditioning the next axis
  (:func:`~pursuit_nlp.pieces.axis_pieces`); the cells are moment-deposited from the last axis up
  (:func:`~pursuit_nlp.deposit.deposit`), along each axis per node of the later axes, which keeps the
  correlations.  The mass is exact by construction.

So a resolved density is node values with fixed faces, a point mass is a linear deposit, a
line or plane is pieces tied to its faces, and a narrow density typically becomes pieces
along its first axis whose conditionals are resolved again.

**What positivity costs** (measured by ``python -m benchmarks.accuracy``): a mass narrower than a cell cannot
keep its variance (excess up to ``h^2 / 4``), and mass between a face and the outermost node
cannot keep its mean (the midpoint rule's nodes are half a cell inside); the second is the
largest error left on the paper's scenarios.
"""

from __future__ import annotations

import functools

import numpy as np

from .deposit import deposit
from .gaussians import rest_given
from .node_values import node_values
from .pieces import axis_pieces, children
from .quadrature import Quadrature
from .scenario import Region

__all__ = ["gaussian_masses", "gaussian_node_masses"]


def gaussian_masses(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    tail: float = 5.5,
    resolve: float = 0.8,
    batch: int = 1 << 21,
) -> np.ndarray:
    """Node masses of Gaussians ``N(means[g], covs[g])``: ``(G, m)``, ``(G, m, m)`` -> ``(G, K)``.

    Every mass is >= 0 and row ``g`` sums to ``P(X_g in Q)`` (to about 1e-7; a point mass
    within 1e-9 cells of a face counts as inside, which absorbs the rounding of points that
    a singular covariance puts on a face).  ``covs`` may be singular.
    ``tail``: densities are cut off this many standard deviations from their mean (the mass
    beyond, 2e-8 per side at 5.5, is left out); ``resolve``: the smallest standard deviation,
    in cells, that the node values are trusted with (their lattice error is 7e-6 of the mass
    at 0.8 cells, then removed with the rest by the exact scaling); ``batch``: at most this
    many (Gaussian, node) values are made at once.
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    G = means.shape[0]
    # densities with no mass near Q carry none (and far means would overflow the arithmetic);
    # a density that occurs twice (targets alike, steps alike) is computed once
    near = np.flatnonzero(_near(region, means, covs, tail))
    if near.size == 0:
        return np.zeros((G, quad.size))
    keys = np.concatenate([means[near], covs[near].reshape(near.size, -1)], axis=1)
    index: dict[bytes, int] = {}  # a density's bytes -> its number
    inverse = np.empty(near.size, dtype=np.intp)  # row -> its density's number
    first: list[int] = []  # density -> its first row
    for row, key in enumerate(keys):
        inverse[row] = index.setdefault(key.tobytes(), len(index))
        if inverse[row] == len(first):
            first.append(row)
    mu, cv = means[near[first]], covs[near[first]]
    step = max(1, batch // quad.size)
    parts = [
        _axis_by_axis(quad, region, mu[k : k + step], cv[k : k + step], tail, resolve)
        for k in range(0, mu.shape[0], step)
    ]
    masses = parts[0] if len(parts) == 1 else np.concatenate(parts)
    if len(first) < near.size:
        masses = masses[inverse]
    if near.size == G:  # (no copy when every density is near and none repeats)
        return masses
    out = np.zeros((G, quad.size))
    out[near] = masses
    return out


def _near(region: Region, means: np.ndarray, covs: np.ndarray, tail: float) -> np.ndarray:
    """``(G,)``: whether Gaussian ``g``'s box of ``tail`` marginal standard deviations meets Q
    (beyond it the mass in Q is below what ``tail`` leaves out anyway)."""
    with np.errstate(over="ignore", invalid="ignore"):
        sd = np.sqrt(np.clip(np.einsum("gii->gi", covs), 0.0, None))
        reach = tail * sd
        meets = (means + reach >= region.lower) & (means - reach <= region.upper)
    return np.all(meets & np.isfinite(means) & np.isfinite(sd), axis=1)


def _axis_by_axis(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    tail: float,
    resolve: float,
) -> np.ndarray:
    """Node masses ``(G, K)``, one axis after another.

    At axis ``a`` every point so far (at first, each Gaussian itself) has a Gaussian
    conditional for the remaining axes ``a ..``.  Where the lattice resolves it
    (:func:`_resolved_rest`), its node values are taken (:func:`node_values`) and the point
    is done.  Elsewhere axis ``a`` is cut into exact cell pieces (:func:`axis_pieces`), whose
    Gauss points are the next axis's points, and the pieces are deposited from the last axis
    up (:func:`deposit`).  Every Gaussian's points are carried together; node values are made
    for all points of an axis at once (a harmless covariance standing in where they are not
    used), so that the large arrays are made once and never gathered.
    """
    G, m = means.shape
    owner, points = np.arange(G), np.zeros((G, 0))
    steps: list[dict] = []
    for a in range(m):
        gain, rest = rest_given(covs, a)
        resolved, fixed = _resolved_rest(quad, region, means, covs, rest, a, tail, resolve)
        here = resolved[owner]
        todo = np.flatnonzero(~here)
        step: dict = dict(n=owner.size, todo=todo, block=None)
        if np.any(here):
            mu = means[owner, a:] + np.einsum("pi,pij->pj", points - means[owner, :a], gain[owner])
            stand_in = np.diag(np.asarray(quad.cell_width[a:], dtype=float) ** 2)
            cov = np.where(here[:, None, None], rest[owner], stand_in)
            step["block"] = node_values(quad, region, mu, cov, fixed[owner] & here, a, tail)
        steps.append(step)
        if todo.size == 0:
            break
        step["pieces"] = axis_pieces(quad, region, means, covs, owner[todo], points[todo], a, tail)
        if a < m - 1:
            owner, points = children(step["pieces"], owner[todo], points[todo])
    return deposit(quad, steps)


def _resolved_rest(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    rest: np.ndarray,
    a: int,
    tail: float,
    resolve: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(resolved, fixed)`` per Gaussian at axis ``a``: whether the node values of the remaining
    axes are trusted, and whether their faces need the fixes.

    Node values need every line of their chain resolved: a conditional standard deviation of
    at least ``resolve`` cells, which the smallest eigenvalue of ``rest`` bounds from below;
    the face fixes need three nodes per face (six per axis).  On the midpoint lattice a whole
    correlated density that is narrower but cut by no face is resolved too when no lattice
    vector sees it narrow (:func:`_lattice_resolved`); it needs no fixes.
    """
    h = np.asarray(quad.cell_width[a:], dtype=float)
    lam_min = np.linalg.eigvalsh(rest)[:, 0]
    fixed = (lam_min >= (resolve * float(np.max(h))) ** 2) & (min(quad.shape[a:]) >= 6)
    resolved = fixed.copy()
    if a == 0 and quad.lattice:
        sd = np.sqrt(np.clip(np.einsum("gii->gi", covs), 0.0, None))
        uncut = np.all(
            (means - tail * sd >= region.lower) & (means + tail * sd <= region.upper), axis=1
        )
        cand = np.flatnonzero(~fixed & uncut & (lam_min > 0))
        if cand.size:
            resolved[cand] = _lattice_resolved(covs[cand] / np.outer(h, h))
    return resolved, fixed


@functools.lru_cache(maxsize=4)
def _lattice_vectors(m: int, reach: int = 3) -> np.ndarray:
    """Integer vectors ``k != 0`` with ``|k_a| <= reach``, one of each pair ``+-k``."""
    grid = np.stack(
        np.meshgrid(*[np.arange(-reach, reach + 1)] * m, indexing="ij"), axis=-1
    ).reshape(-1, m)
    first = np.argmax(grid != 0, axis=1)
    keep = np.any(grid != 0, axis=1) & (grid[np.arange(grid.shape[0]), first] > 0)
    return grid[keep].astype(float)


def _lattice_resolved(S: np.ndarray, reach: int = 3) -> np.ndarray:
    """Covariances ``S`` in cell units whose lattice sums are accurate: by Poisson summation the
    node sum of the density differs from its integral by ``sum_k exp(-2 pi^2 k^T S k)``, a few
    times 2.7e-9 when ``k^T S k >= 1`` for every integer ``k != 0``.  Vectors beyond ``reach``
    are not searched, so a density that needs them (``(S^-1)_aa > (reach + 1)^2``) is refused."""
    m = S.shape[1]
    ok = np.linalg.eigvalsh(S)[:, 0] >= 1.0 / (16.0 * m)
    out = np.zeros(S.shape[0], dtype=bool)
    if not np.any(ok):
        return out
    Sk = S[ok]
    within = np.all(np.einsum("gii->gi", np.linalg.inv(Sk)) < (reach + 1) ** 2, axis=1)
    K = _lattice_vectors(m, reach)
    lowest = np.einsum("kd,gde,ke->gk", K, Sk, K).min(axis=1)
    out[ok] = within & (lowest >= 1.0)
    return out


def gaussian_node_masses(
    quad: Quadrature, region: Region, mean: np.ndarray, cov: np.ndarray, **options: float
) -> np.ndarray:
    """The masses of one Gaussian ``N(mean, cov)``, shape ``(K,)`` (see :func:`gaussian_masses`)."""
    means = np.asarray(mean, dtype=float)[None]
    return gaussian_masses(quad, region, means, np.asarray(cov, dtype=float)[None], **options)[0]

"""Gaussian conditionals along the axes: what the node masses integrate axis after axis.

A Gaussian over the grid's axes is taken as a chain: the marginal of the first axis, then
the conditional of each next axis given the axes before, ``N(mean + gain (x - mean),
variance)``.  Covariances may be singular (a line, a plane, a point): the pseudo-inverse
gives the least-squares gain, and an axis without spread of its own is tied to the others.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SQRT2PI", "conditional", "pinv", "rest_given"]

SQRT2PI = math.sqrt(2.0 * math.pi)


def conditional(
    covs: np.ndarray, known: int, b: int, full_rank: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``(G, known)`` and variances ``(G,)`` of axis ``b`` given axes ``0 .. known-1``.

    A singular covariance gets the pseudo-inverse (the least-squares gain); ``full_rank``
    promises that the known block is invertible (a plain solve).
    """
    if known == 0:
        return np.zeros((covs.shape[0], 0)), covs[:, b, b].copy()
    if full_rank:
        gain = np.linalg.solve(covs[:, :known, :known], covs[:, :known, b : b + 1])[..., 0]
    else:
        gain = np.einsum("gij,gj->gi", pinv(covs[:, :known, :known]), covs[:, :known, b])
    return gain, covs[:, b, b] - np.einsum("gi,gi->g", covs[:, b, :known], gain)


def pinv(A: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """Pseudo-inverses of a stack of symmetric PSD matrices (1 x 1 ones in closed form)."""
    if A.shape[-1] == 1:  # (pinv cuts nothing but an exact zero here)
        return np.where(A > 0, 1.0 / np.where(A > 0, A, 1.0), 0.0)
    return np.linalg.pinv(A, rcond=rcond, hermitian=True)


def rest_given(covs: np.ndarray, a: int) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``(G, a, m - a)`` and covariance ``(G, m - a, m - a)`` of axes ``a ..`` given axes
    ``0 .. a-1`` (the pseudo-inverse: a singular covariance gives the least-squares gain)."""
    if a == 0:
        return np.zeros((covs.shape[0], 0, covs.shape[1])), covs
    gain = pinv(covs[:, :a, :a]) @ covs[:, :a, a:]
    rest = covs[:, a:, a:] - covs[:, a:, :a] @ gain
    return gain, 0.5 * (rest + np.swapaxes(rest, 1, 2))

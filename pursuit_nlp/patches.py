"""Where each pursuer's sensor can matter in a window: reach boxes, patches, neighbour pairs.

The sensor of eq. 6 falls below a level ``eps`` beyond the distance
``r_j = sqrt(ln(f0_j / eps) / lambda_j)`` (:func:`~pursuit_nlp.sensing.footprint_radius`).
Over a window, pursuer ``j``'s position at step ``t`` lies in its *reach box* (interval
arithmetic on the linear dynamics and the input box, intersected with Q), so only the
nodes within ``r_j`` of that box, its *patch* (a sub-tensor-grid, given by index ranges),
see it above ``eps``.  The patch coverage drops ``f_j`` outside pursuer ``j``'s patch.  At a
node where ``c`` sensors are dropped, eq. 8 changes by
``prod_{kept} g_i (1 - prod_{dropped} g_j) <= sum_{dropped} f_j < c eps``, so for every plan
inside the reach boxes

.. math:: |H - H_{dense}| \\le c_{max}\\, \\varepsilon \\sum_k W_k

with ``c_max`` the most patches that leave out any one node (:func:`error_bound`).

Two pursuers interact in the objective only where their patches share a node (the
Hessian's cross blocks, :func:`overlapping_pairs`), and in the constraints only where their
reach boxes come within the collision radius (:func:`close_pairs`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .scenario import PursuerDynamics, Region
from .sensing import footprint_radius

if TYPE_CHECKING:
    from .mixed import MixedDynamics

__all__ = [
    "EPS",
    "Structure",
    "close_pairs",
    "error_bound",
    "overlapping_pairs",
    "patch_ranges",
    "patch_work",
    "reach_boxes",
    "truncation_radius",
]

#: The level below which the patch coverage drops a sensor: the relative error it allows,
#: ``c_max eps sum W / H``, stays far below the 1e-6 the plans are compared at.
EPS = 1e-10

#: Internal axes of the patch kernel: a grid of ``m < 3`` axes is padded in front.
AXES = 3


def truncation_radius(lams: np.ndarray, f0s: np.ndarray, eps: float = EPS) -> np.ndarray:
    """Distance beyond which each sensor is below ``eps`` (0 when it never reaches it)."""
    radius = [footprint_radius(float(lam), float(f0), eps) for lam, f0 in zip(lams, f0s)]
    return np.nan_to_num(np.asarray(radius, dtype=float), nan=0.0)


def reach_boxes(
    dynamics: PursuerDynamics | MixedDynamics, s0: np.ndarray, region: Region, length: int
) -> tuple[np.ndarray, np.ndarray]:
    """Position boxes ``(lo, hi)``, each ``(length, n, m)``, that hold every feasible plan.

    ``p_t = C A^t s_0 + sum_{tau < t} C A^{t-1-tau} B u_tau`` with ``u`` in its box: the
    centre of the input box plus ``|C A^k B| u_half`` per term, intersected with Q (a live
    step's positions lie in Q).  A mixed fleet's, model by model.
    """
    if dynamics.mixed:
        lo = np.empty((length, s0.shape[0], region.dim))
        hi = np.empty_like(lo)
        for model, who in dynamics.groups(s0.shape[0]):
            part = reach_boxes(model, s0[who, : model.state_dim], region, length)
            lo[:, who], hi[:, who] = part
        return lo, hi
    A, B, C = dynamics.A, dynamics.B, dynamics.C
    u_mid = 0.5 * (dynamics.u_lower + dynamics.u_upper)
    u_half = 0.5 * (dynamics.u_upper - dynamics.u_lower)
    n = s0.shape[0]
    lo = np.empty((length, n, C.shape[0]))
    hi = np.empty_like(lo)
    s = np.asarray(s0, dtype=float)
    spread = np.zeros(C.shape[0])
    power = np.eye(A.shape[0])  # A^t
    for t in range(length):
        s = s @ A.T + u_mid @ B.T
        spread = spread + np.abs(C @ power @ B) @ u_half
        centre = s @ C.T
        lo[t] = np.maximum(centre - spread, region.lower)
        hi[t] = np.minimum(centre + spread, region.upper)
        power = A @ power
    return lo, hi


def patch_ranges(
    axes: Sequence[np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    radius: np.ndarray,
    margin: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Index ranges ``[first, last)`` per pursuer, each ``(n, 3)`` int32, of the nodes within
    ``radius + margin`` of each box (``lo``, ``hi``: ``(n, m)``; ``radius``: ``(n,)``).

    The ranges are on the kernel's 3 internal axes: the ``m`` real axes last, padded in
    front with one-node axes (range ``[0, 1)``).
    """
    n, m = lo.shape
    pad = AXES - m
    first = np.zeros((n, AXES), dtype=np.int32)
    last = np.ones((n, AXES), dtype=np.int32)
    grow = radius + margin
    for a in range(m):
        first[:, pad + a] = np.searchsorted(axes[a], lo[:, a] - grow, side="left")
        last[:, pad + a] = np.searchsorted(axes[a], hi[:, a] + grow, side="right")
    return first, last


def _upper_pairs(mask: np.ndarray) -> set[tuple[int, int]]:
    j, k = np.nonzero(np.triu(mask, 1))
    return set(zip(j.tolist(), k.tolist(), strict=True))


def overlapping_pairs(first: np.ndarray, last: np.ndarray) -> set[tuple[int, int]]:
    """Pairs ``j < k`` whose index ranges overlap on every axis (patches sharing a node)."""
    lo = np.maximum(first[:, None, :], first[None, :, :])
    hi = np.minimum(last[:, None, :], last[None, :, :])
    return _upper_pairs(np.all(hi > lo, axis=-1))


def close_pairs(lo: np.ndarray, hi: np.ndarray, distance: float) -> set[tuple[int, int]]:
    """Pairs ``j < k`` whose boxes (``(n, m)`` each) come closer than ``distance``."""
    gap = np.maximum(0.0, np.maximum(lo[:, None, :] - hi[None, :, :], lo[None, :, :] - hi[:, None]))
    return _upper_pairs(np.sum(gap**2, axis=-1) < distance**2)


def patch_work(first: np.ndarray, last: np.ndarray) -> int:
    """Nodes the patch coverage visits for the value, gradient and Hessian of one step: every
    patch's cells plus every overlapping pair's shared cells (the dense objective visits
    ``n (n + 1) / 2`` times the grid for the same)."""
    cells = int(np.sum(np.prod(last - first, axis=1)))
    lo = np.maximum(first[:, None, :], first[None, :, :])
    hi = np.minimum(last[:, None, :], last[None, :, :])
    shared = np.prod(np.maximum(hi - lo, 0), axis=-1)
    return cells + int(np.sum(np.triu(shared, 1)))


def error_bound(
    first: np.ndarray, last: np.ndarray, shape: Sequence[int], W: np.ndarray, eps: float = EPS
) -> float:
    """``c_max eps sum W``: a bound on ``|H - H_dense|`` for positions inside the boxes the
    patches were made from, with ``c_max`` the most patches that leave out any one node."""
    cover = np.zeros((1,) * (AXES - len(shape)) + tuple(shape), dtype=np.int32)
    for f, la in zip(first, last, strict=True):
        cover[f[0] : la[0], f[1] : la[1], f[2] : la[2]] += 1
    return (first.shape[0] - int(cover.min())) * eps * float(np.sum(W))


def _as_pairs(pairs: set[tuple[int, int]]) -> np.ndarray:
    return np.array(sorted(pairs), dtype=np.int32).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class Structure:
    """What a patch NLP is built for: the Hessian's pursuer pairs and the collision pairs.

    Both ``(p, 2)`` int32 arrays of ``j < k``, sorted.
    """

    hessian: np.ndarray
    collision: np.ndarray

    @classmethod
    def of(cls, hessian: set[tuple[int, int]], collision: set[tuple[int, int]]) -> Structure:
        """The structure of two pair sets."""
        return cls(_as_pairs(hessian), _as_pairs(collision))

    def covers(self, hessian: set[tuple[int, int]], collision: set[tuple[int, int]]) -> bool:
        """Whether an NLP of this structure holds every pair of the two sets."""
        have_h = set(map(tuple, self.hessian.tolist()))
        have_c = set(map(tuple, self.collision.tolist()))
        return hessian <= have_h and collision <= have_c

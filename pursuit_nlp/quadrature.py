"""The fixed integration grid over Q: a tensor-product rule whose nodes never move.

The objective (eq. 13) is the integral of the joint detection probability against the
aggregate target likelihood, evaluated as a weighted sum over fixed nodes ``q_k``:

.. math:: \\bar H_t(p) \\approx \\sum_k W_{t,k}\\, \\mathcal{F}(q_k, p).

The nodes are the same for every step and every target: the targets enter only through
the weights ``W_{t,k}`` (:mod:`pursuit_nlp.weights`), so the optimisation costs the same
for one target or a hundred, and the compiled objective depends on the grid alone.

The midpoint rule carries end corrections (weights ``1 +- 1/24`` of a cell at the two
outermost nodes of each axis), which cancel its ``O(h^2)`` error at the faces of Q.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .scenario import Grid, Region
from .values import Value

__all__ = ["Quadrature", "integration_grid", "rule_cell"]


@dataclass(frozen=True, eq=False)
class Quadrature(Value):
    """A tensor-product rule over the box Q.

    Attributes
    ----------
    axes
        Node coordinates along each axis (sorted).
    axis_weights
        The rule's weights along each axis (they sum to the box's side).
    cell_width
        Width of one cell along each axis.
    """

    axes: tuple[np.ndarray, ...]
    axis_weights: tuple[np.ndarray, ...]
    cell_width: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.size for a in self.axes)

    @property
    def size(self) -> int:
        """Number of nodes ``K``."""
        return int(np.prod(self.shape))

    @cached_property
    def nodes(self) -> np.ndarray:
        """Node coordinates, shape ``(K, m)``, in C order over ``shape``."""
        mesh = np.meshgrid(*self.axes, indexing="ij")
        return np.stack([g.ravel() for g in mesh], axis=-1)

    @cached_property
    def lattice(self) -> bool:
        """True when the nodes along every axis are one cell apart (the midpoint rule)."""
        return all(
            a.size < 2 or np.allclose(np.diff(a), h, rtol=1e-9, atol=0.0)
            for a, h in zip(self.axes, self.cell_width, strict=True)
        )

    @cached_property
    def weights(self) -> np.ndarray:
        """The rule's weight of each node (its share of the volume), shape ``(K,)``."""
        w = self.axis_weights[0]
        for a in self.axis_weights[1:]:
            w = np.multiply.outer(w, a)
        return np.asarray(w, dtype=float).ravel()


def integration_grid(region: Region, grid: Grid) -> Quadrature:
    """The nodes and weights of ``grid.rule`` on ``grid.cells`` cells over ``region``."""
    if grid.rule == "midpoint":
        ref_x, ref_w = np.array([0.5]), np.array([1.0])
    else:
        x, w = np.polynomial.legendre.leggauss(grid.nodes_per_cell)
        ref_x, ref_w = 0.5 * (x + 1.0), 0.5 * w
    axes, weights, widths = [], [], []
    for lo, hi, n in zip(region.lower, region.upper, grid.cells, strict=True):
        h = (hi - lo) / n
        left = lo + h * np.arange(n)
        axes.append((left[:, None] + h * ref_x[None, :]).ravel())
        w = np.tile(h * ref_w, n)
        if grid.rule == "midpoint" and n >= 4:
            # End corrections: the midpoint rule's error on [a, b] is
            # -(h^2/24) (g'(b) - g'(a)); estimating g' from the two outer nodes
            # removes it, leaving O(h^3) at the faces of Q (Euler-Maclaurin).
            w[[0, -1]] += h / 24.0
            w[[1, -2]] -= h / 24.0
        weights.append(w)
        widths.append(h)
    return Quadrature(tuple(axes), tuple(weights), np.array(widths))


@functools.lru_cache(maxsize=8)
def rule_cell(per_cell: int) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (in cells) and weights (summing to 1) of the rule's nodes within a cell."""
    if per_cell == 1:
        return np.array([0.5]), np.array([1.0])
    x, w = np.polynomial.legendre.leggauss(per_cell)
    return 0.5 * (x + 1.0), 0.5 * w

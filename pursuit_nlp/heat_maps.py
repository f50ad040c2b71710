"""Prior heat maps on the integration grid: exact integrals of a raster, diffused by eq. 1.

A map (``targets.maps``, :class:`~pursuit_nlp.scenario.PriorMap`) is a density constant
over each of its pixels.  Its node masses are exact integrals over the nodes' elements:
along each axis a node owns an interval of its cell, the cell itself for the midpoint
rule and, for Gauss-Legendre, the share of the cell its weight gives it (the nodes'
weights partition the cell in order, so each node's interval contains it).  A pixel's
mass goes to the elements in proportion to the volume they share with it, which
factorises over the axes (:func:`element_fractions`): the node masses are the raster
contracted with one small matrix of interval overlaps per axis.  So they are nonnegative
(sums of products of nonnegative numbers) and keep the map's mass, each pixel's fractions
along an axis summing to 1; the map lies inside Q (checked when it is read).

From step to step the map's targets move by eq. 1 with ``A = I``, ``B = I`` and
``w ~ N(0, D)`` (``D`` = ``diffusion_cov``): their node masses are predicted by the same
transition kernel as a tracked target's belief (:class:`~pursuit_nlp.transition.TransitionKernel`),
on the grid extended beyond Q (midpoint rule), so that mass may leave Q and come back, as
a Gaussian target's may; the weights take the masses of the nodes in Q.  A map enters the objective only through the coverage weights
(:mod:`pursuit_nlp.weights`), as ``expected`` targets of these node masses.

In a simulated episode a map stands for exactly ``expected`` targets (a whole number,
:func:`~pursuit_nlp.targets.map_target_counts`), independent of each other: each starts at
a point drawn from the map (a pixel by its mass, then uniformly within it) and moves by its
own random walk (:func:`~pursuit_nlp.targets.sample_map_trajectories`); the tracking
filter's initial belief of each is the map's node masses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .quadrature import Quadrature, integration_grid, rule_cell
from .scenario import Grid, PriorMap, Region, Scenario, Target
from .transition import TransitionKernel
from .values import frozen_array

__all__ = [
    "diffused_masses",
    "diffusion_target",
    "element_edges",
    "element_fractions",
    "map_masses",
    "map_node_masses",
]


def element_edges(lower: float, upper: float, cells: int, per_cell: int) -> np.ndarray:
    """Edges of the nodes' elements along one axis of the grid: ``cells * per_cell + 1``
    increasing values from ``lower`` to ``upper`` (the cells' edges, and within a cell the
    running sums of the rule's weights)."""
    h = (upper - lower) / cells
    _, w = rule_cell(per_cell)
    inner = np.concatenate([[0.0], np.cumsum(w)[:-1]])  # each node's start within its cell
    starts = lower + h * (np.arange(cells)[:, None] + inner[None, :])
    return np.append(starts.ravel(), upper)


def element_fractions(pixel_edges: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``F[p, e]``: the share of pixel ``p``'s width that element ``e`` covers (``(P, E)``,
    nonnegative; a row sums to 1 when the elements cover the pixel)."""
    lo = np.maximum(pixel_edges[:-1, None], edges[None, :-1])
    hi = np.minimum(pixel_edges[1:, None], edges[None, 1:])
    return np.clip(hi - lo, 0.0, None) / np.diff(pixel_edges)[:, None]


def map_node_masses(prior: PriorMap, quad: Quadrature, region: Region, grid: Grid) -> np.ndarray:
    """The map's node masses at ``t = 0``, shape ``(K,)`` (summing to 1 to rounding).

    Raises
    ------
    ValueError
        If the map does not lie inside ``region`` (a loaded scenario's maps always do).
    """
    if not np.all((prior.region.lower >= region.lower) & (prior.region.upper <= region.upper)):
        raise ValueError("the map's region must lie inside the grid's region")
    out = np.asarray(prior.masses, dtype=float)
    for a in range(quad.dim):
        lo, hi = prior.region.lower[a], prior.region.upper[a]
        pixels = np.linspace(lo, hi, prior.masses.shape[a] + 1)
        edges = element_edges(region.lower[a], region.upper[a], grid.cells[a], grid.nodes_per_cell)
        # contract the pixels of axis a with their fractions; the element axis goes last,
        # so after every axis the array is indexed by the elements in the grid's order
        out = np.tensordot(out, element_fractions(pixels, edges), axes=([0], [0]))
    return out.ravel()


def diffusion_target(prior: PriorMap) -> Target:
    """A target of eq. 1 that moves as the map's targets do: ``A = I``, ``B = I``,
    ``w ~ N(0, diffusion_cov)`` (its ``x0``, unused by the kernel, at the map's centre)."""
    m = prior.region.dim
    centre = 0.5 * (prior.region.lower + prior.region.upper)
    eye = frozen_array(np.eye(m))
    return Target(frozen_array(centre), frozen_array(np.zeros(m)), prior.diffusion_cov, eye, eye)


def map_masses(scenario: Scenario, quad: Quadrature, last: int | None = None) -> np.ndarray:
    """Node masses of every map at ``t = 0 .. last`` (default: the scenario's steps), shape
    ``(last + 1, M, K)`` (:func:`diffused_masses` of each map)."""
    last = scenario.steps if last is None else int(last)
    out = np.empty((last + 1, len(scenario.maps), quad.size))
    for j, prior in enumerate(scenario.maps):
        out[:, j] = diffused_masses(scenario, prior, quad, last)
    return out


def diffused_masses(scenario: Scenario, prior: PriorMap, quad: Quadrature, last: int) -> np.ndarray:
    """Node masses of one map of ``scenario`` at ``t = 0 .. last``, shape ``(last + 1, K)``:
    the map at ``t = 0``, then one step of its diffusion after another.

    The map's targets move freely, as Gaussian targets do (eq. 1 knows no region): mass
    that leaves Q may come back.  So on the midpoint lattice the diffusion runs on the grid
    extended beyond Q by :data:`PAD_SIGMAS` standard deviations of the whole run's spread
    (at most by Q's own width on each side; a step there is an FFT convolution), and each
    step's masses are those of the nodes in Q.  On a Gauss-Legendre grid the kernel is a
    sparse matrix whose cost grows with the square of the nodes, and the diffusion stays
    on Q's own grid: mass that leaves Q is dropped there (as the tracking filter drops it).
    """
    if last == 0 or not np.any(prior.diffusion_cov != 0.0):
        m0 = map_node_masses(prior, quad, scenario.region, scenario.grid)
        return np.broadcast_to(m0, (last + 1, quad.size)).copy()
    pad = scenario.grid.rule == "midpoint"
    big, crop = _padded(scenario, prior.diffusion_cov, last if pad else 0)
    bquad = integration_grid(big.region, big.grid)
    masses = map_node_masses(prior, bquad, big.region, big.grid)
    kernel = TransitionKernel(diffusion_target(prior), bquad, big.region, big.grid)
    out = np.empty((last + 1, quad.size))
    out[0] = masses.reshape(bquad.shape)[crop].ravel()
    for t in range(1, last + 1):
        # a convolution of nonnegative masses dips below zero only by the FFT's round-off
        masses = np.maximum(kernel.predict(masses), 0.0)
        out[t] = masses.reshape(bquad.shape)[crop].ravel()
    return out


#: How far beyond Q a map's diffusion is followed: this many standard deviations of its
#: spread over the whole run (the mass beyond, 1e-10 of it, cannot come back into Q).
PAD_SIGMAS = 6.5


@dataclass(frozen=True)
class _Extended:
    region: Region
    grid: Grid


def _padded(scenario: Scenario, cov: np.ndarray, steps: int) -> tuple[_Extended, tuple[slice, ...]]:
    """The scenario's grid extended by whole cells on every side, and the slices of its
    nodes that are Q's."""
    cells = np.asarray(scenario.grid.cells)
    h = (scenario.region.upper - scenario.region.lower) / cells
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None) * steps)
    pad = np.minimum(np.ceil(PAD_SIGMAS * sd / h).astype(int), cells)
    region = Region(scenario.region.lower - pad * h, scenario.region.upper + pad * h)
    grid = Grid(tuple(int(c) for c in cells + 2 * pad), scenario.grid.rule)
    per = scenario.grid.nodes_per_cell
    crop = tuple(slice(int(p) * per, int(p + c) * per) for p, c in zip(pad, cells, strict=True))
    return _Extended(region, grid), crop

"""The moment deposit: mass placed on three nodes so that its mass, mean and variance stay.

The one primitive of the node masses (:mod:`pursuit_nlp.masses`).  A mass ``M`` with mean
and variance known, lying around node ``c``, goes to the nodes ``c - 1, c, c + 1`` with the
only weights that keep all three moments; they are nonnegative whenever the variance is at
least that of the linear (two-node) deposit, the smallest a nonnegative deposit can have,
and otherwise the linear deposit is taken, which keeps mass and mean.  Positivity is a
property of the construction, never a clip.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from .quadrature import Quadrature

__all__ = ["deposit", "moment_deposit"]


def _three_node_weights(
    x: np.ndarray, centre: np.ndarray | int, M: np.ndarray, S1: np.ndarray, S2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Deposit masses ``M`` with moments ``S1 = sum m (x - x_c)``, ``S2 = sum m (x - x_c)^2``
    about node ``c = centre`` on the nodes ``c - 1, c, c + 1`` of axis ``x``
    (:func:`moment_deposit`); on an axis of two nodes, or one, the linear deposit, or all at
    the node.  Returns the node offsets and the masses ``(k, ...)``.  ``centre`` must have a
    neighbour on each side (see :func:`_stencil_centre`)."""
    n = x.size
    if n == 1:
        return np.array([0]), np.asarray(M)[None]
    if n == 2:
        mu = S1 * np.where(M > 1e-290, 1.0 / np.where(M > 1e-290, M, 1.0), 0.0)
        t = np.clip(mu / (x[1] - x[0]), 0.0, 1.0)  # centre 0
        return np.array([0, 1]), np.stack([M * (1.0 - t), M * t])
    extra = (1,) * (np.ndim(M) - np.ndim(centre))
    tm = np.reshape(x[np.asarray(centre) - 1] - x[centre], np.shape(centre) + extra)
    tp = np.reshape(x[np.asarray(centre) + 1] - x[centre], np.shape(centre) + extra)
    return np.array([-1, 0, 1]), moment_deposit(M, S1, S2, tm, tp)


def moment_deposit(
    M: np.ndarray, S1: np.ndarray, S2: np.ndarray, tm: np.ndarray, tp: np.ndarray
) -> np.ndarray:
    """The nonnegative masses ``(3, ...)`` on three nodes at offsets ``tm < 0 < tp`` from the
    centre node that keep the mass ``M`` and moments ``S1 = sum m t``, ``S2 = sum m t^2``.

    They are the expectations of the quadratic Lagrange basis through the nodes, the only
    weights that keep mass, mean and variance: ``w_- = (E t^2 - t_+ E t) / (t_- (t_- - t_+))``,
    ``w_+ = (E t^2 - t_- E t) / (t_+ (t_+ - t_-))``, ``w_0 = 1 - w_- - w_+``; nonnegative iff the
    variance is at least the linear deposit's (and at most what the outer nodes allow).
    Otherwise the linear deposit between the two nodes around the mean is used (mass and
    mean kept; a mean beyond the outer nodes goes to the nearer one).
    """
    live = M > 1e-290  # (a denormal mass stays at its centre node)
    r = np.where(live, 1.0 / np.where(live, M, 1.0), 0.0)
    mu = S1 * r
    e2 = S2 * r
    wm = (e2 - tp * mu) / (tm * (tm - tp))
    wp = (e2 - tm * mu) / (tp * (tp - tm))
    W = np.stack(np.broadcast_arrays(wm, 1.0 - wm - wp, wp))
    bad = np.flatnonzero((W.min(axis=0) < 0.0).ravel())
    if bad.size:
        mb, tmb, tpb = (np.broadcast_to(u, W.shape[1:]).ravel()[bad] for u in (mu, tm, tp))
        lm = np.where(mb < 0.0, np.clip(mb / tmb, 0.0, 1.0), 0.0)
        lp = np.where(mb < 0.0, 0.0, np.clip(mb / tpb, 0.0, 1.0))
        W.reshape(3, -1)[:, bad] = np.stack([lm, 1.0 - lm - lp, lp])
    W *= M
    return W


def _stencil_centre(cell: np.ndarray, n: int) -> np.ndarray:
    """The node whose 3-node stencil carries the cell of node ``cell``: the cell's own node,
    except at the two outermost cells of each side, which share the second node's stencil
    (a face cell alone has no node beyond it, and its mass between the face and its node
    could not keep its variance; the two cells together can)."""
    return np.clip(cell, 1, n - 2) if n >= 3 else np.zeros_like(cell)


def deposit(quad: Quadrature, steps: list[dict]) -> np.ndarray:
    """Assemble the masses from the last axis up: ``(G, K)``.

    At axis ``a`` each point's row over the nodes of axes ``a ..`` is either its node values
    (resolved) or the deposit of its pieces.  On the last axis each piece's mass, mean and
    variance go to its stencil (:func:`_stencil_centre`), the pieces of one stencil summed
    first.  On an earlier axis a piece's two Gauss points carry the rows of their
    conditionals ``B`` (over the later axes' nodes); for every later node (column) the pieces
    of one stencil give a mass ``sum w B``, a first moment ``sum w t B`` and a second
    ``sum w t^2 B`` along this axis, deposited as one.  So the deposit keeps the mean and
    variance along this axis of the mass at each later node, and with them the correlation.
    """
    block = None
    for a in range(len(steps) - 1, -1, -1):
        step = steps[a]
        x = quad.axes[a]
        out = step["block"]
        if out is None:
            out = np.zeros((step["n"], int(np.prod(quad.shape[a:]))))
        if "pieces" in step:
            rows = np.zeros((step["todo"].size, out.shape[1]))
            _deposit_pieces(x, step["pieces"], block, rows)
            out[step["todo"]] = rows
        block = out
    assert block is not None
    return block


def _deposit_pieces(
    x: np.ndarray, p: dict[str, np.ndarray], below: np.ndarray | None, rows: np.ndarray
) -> None:
    """Add the deposit of the pieces ``p`` along axis ``x`` to ``rows`` (one per owner, over the
    nodes of this axis and the later ones; ``below``: the rows of the pieces' Gauss points over
    the later axes, None on the last axis)."""
    n = x.size
    if p["owner"].size == 0:  # no piece reached Q
        return
    centre = _stencil_centre(p["cell"], n)
    key = p["owner"] * n + centre  # sorted: pieces come by owner, then position
    new_group = np.r_[True, key[1:] != key[:-1]]
    group = np.cumsum(new_group) - 1
    g_parent, g_centre = p["owner"][new_group], centre[new_group]
    ng = g_parent.size
    if below is None:
        t = p["mean"] - x[centre]
        sums = [np.bincount(group, p["mass"] * f, ng)[:, None] for f in (1.0, t, t * t + p["var"])]
    else:
        t = p["child_x"] - x[centre][:, None]
        r, cols = np.repeat(group, 2), np.arange(t.size)
        sums = [
            sparse.csr_array(((p["child_w"] * f).ravel(), (r, cols)), shape=(ng, t.size)) @ below
            for f in (1.0, t, t * t)
        ]
    offsets, W = _three_node_weights(x, g_centre, *sums)
    grid = rows.reshape(rows.shape[0], n, -1)
    for o, Wo in zip(offsets, W, strict=True):
        grid[g_parent, g_centre + o] += Wo

"""Exact pieces of densities the lattice does not resolve: narrow, singular, cut.

Along one axis, each conditional density is cut into the nodes' cells (and where a later
axis's face or a box corner crosses it), with each cell's exact mass, mean and variance
(closed-form truncated normal moments); each cell's two Gauss points condition the next
axis.  The cells are then moment-deposited from the last axis up
(:func:`~pursuit_nlp.deposit.deposit`).
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from .gaussians import SQRT2PI, conditional, rest_given
from .quadrature import Quadrature
from .scenario import Region

__all__ = ["axis_pieces", "children"]


def axis_pieces(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    owner: np.ndarray,
    points: np.ndarray,
    a: int,
    tail: float,
) -> dict[str, np.ndarray]:
    """The exact pieces along axis ``a`` of the conditional of each point (of Gaussian
    ``owner``, at ``points`` on the axes before): the nodes' cells cut at the faces, and at
    the faces of later axes mapped onto axis ``a`` (:func:`_later_faces`)."""
    h = float(quad.cell_width[a])
    gain, var = conditional(covs, a, a)
    c = means[owner, a] + np.einsum("ki,ki->k", points - means[owner, :a], gain[owner])
    s = np.sqrt(np.clip(var, 0.0, None))[owner]
    s = np.where(s <= 1e-12 * h, 0.0, s)
    clo, chi, breaks = _later_faces(region, means, covs, owner, points, a, h)
    edges = np.concatenate(
        [[region.lower[a]], 0.5 * (quad.axes[a][1:] + quad.axes[a][:-1]), [region.upper[a]]]
    )
    return _cell_pieces(
        edges,
        c,
        s,
        np.maximum(clo, region.lower[a]),
        np.minimum(chi, region.upper[a]),
        breaks,
        tail,
        1e-9 * h,
        a < quad.dim - 1,
    )


def _later_faces(
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    owner: np.ndarray,
    points: np.ndarray,
    a: int,
    h: float,
) -> tuple[np.ndarray, np.ndarray, tuple]:
    """What the faces of the later axes do to axis ``a``, given the points on the axes before.

    A later axis ``b`` is an affine function of axes ``0 .. a`` plus a Gaussian of spread
    ``s_b``.  Without spread (a singular covariance: the mass lies on a line or plane) its
    faces bound axis ``a``: the interval ``[clo, chi]``.  With a spread that is sharp on the
    scale of a cell (``s_b / |gain| < 4`` cells), its probability of lying in Q is a smooth
    step in ``x_a`` of width ``w = s_b / |gain|`` about each mapped face: break points
    every ``w / 4`` within ``7 w`` of it resolve the step for the cells' 2-point rules.
    """
    clo = np.full(owner.size, -np.inf)
    chi = np.full(owner.size, np.inf)
    bo, bx = [np.zeros(0, dtype=np.intp)], [np.zeros(0)]
    for b in range(a + 1, means.shape[1]):
        gb, vb = conditional(covs, a + 1, b)
        g, sb = gb[owner, a], np.sqrt(np.clip(vb, 0.0, None))[owner]
        scale = np.sqrt(covs[owner, b, b] + h * h)
        base = _fixed_part(means, gb[:, :, None], owner, points, a, slice(b, b + 1))[:, 0]
        moves = np.abs(g) * h > 1e-12 * scale
        tied = moves & (sb <= 1e-6 * scale)
        with np.errstate(divide="ignore", invalid="ignore"):
            ends = np.sort(
                np.stack([(region.lower[b] - base) / g, (region.upper[b] - base) / g]), axis=0
            )
            width = sb / np.abs(g)
        clo = np.where(tied, np.maximum(clo, ends[0]), clo)
        chi = np.where(tied, np.minimum(chi, ends[1]), chi)
        sharp = np.flatnonzero(moves & ~tied & (width < 4.0 * h))
        for e in ends:
            _add_breaks(bo, bx, sharp, e[sharp], width[sharp])
    if means.shape[1] - a - 1 == 2:
        _corner_breaks(region, means, covs, owner, points, a, h, bo, bx)
    return clo, chi, (np.concatenate(bo), np.concatenate(bx))


def _fixed_part(
    means: np.ndarray,
    gain: np.ndarray,
    owner: np.ndarray,
    points: np.ndarray,
    a: int,
    later: slice,
) -> np.ndarray:
    """``(k, l)``: the conditional mean of the ``later`` axes given axes ``0 .. a`` is
    ``base + gain_a x_a`` at each point (its axes before ``a`` fixed); this is ``base``.
    ``gain``: ``(G, a + 1, l)``, the conditional's gains on axes ``0 .. a``."""
    g = gain[owner]
    moved = np.einsum("ki,kij->kj", points - means[owner, :a], g[:, :a])
    return means[owner, later] + moved - g[:, a] * means[owner, a, None]


def _add_breaks(bo: list, bx: list, sel: np.ndarray, at: np.ndarray, width: np.ndarray) -> None:
    """Break points every ``width / 4`` within ``7 width`` of ``at`` (one point for a kink,
    ``width = 0``), for the owners ``sel``."""
    if sel.size:
        k = np.arange(-28, 29) / 4.0
        bo.append(np.repeat(sel, k.size))
        bx.append((at[:, None] + width[:, None] * k[None, :]).ravel())


def _corner_breaks(
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    owner: np.ndarray,
    points: np.ndarray,
    a: int,
    h: float,
    bo: list,
    bx: list,
) -> None:
    """Break points along axis ``a`` where the two later axes' conditional, narrow along some
    direction ``u`` (or flat: a plane), has a corner of their box cross its centre line: the
    probability of the box is a smooth step there (a kink for a plane), of width
    ``sd_u / |u . gain|`` in ``x_a``."""
    later = slice(a + 1, a + 3)
    gain, rest = rest_given(covs, a + 1)  # axes a+1, a+2 given axes 0 .. a
    lam, vec = np.linalg.eigh(rest[owner])
    u = vec[:, :, 0]  # the narrow direction
    g = gain[owner, a, :]
    base = _fixed_part(means, gain, owner, points, a, later)
    ug = np.einsum("kj,kj->k", u, g)
    with np.errstate(divide="ignore", invalid="ignore"):
        width = np.sqrt(np.clip(lam[:, 0], 0.0, None)) / np.abs(ug)
    sharp = np.flatnonzero(
        (np.abs(ug) * h > 1e-12 * np.sqrt(np.einsum("kii->k", rest[owner]) + h * h))
        & (width < 4.0 * h)
    )
    lo, hi = region.lower[later], region.upper[later]
    for corner in ((lo[0], lo[1]), (lo[0], hi[1]), (hi[0], lo[1]), (hi[0], hi[1])):
        at = np.einsum("kj,kj->k", u[sharp], np.asarray(corner)[None, :] - base[sharp]) / ug[sharp]
        _add_breaks(bo, bx, sharp, at, width[sharp])


def _cell_pieces(
    edges: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    clo: np.ndarray,
    chi: np.ndarray,
    breaks: tuple[np.ndarray, np.ndarray],
    tail: float,
    tol: float,
    skew: bool,
) -> dict[str, np.ndarray]:
    """The pieces of each 1-D Gaussian ``N(c[j], s[j]^2)`` on ``[clo[j], chi[j]]`` (within ``tail``
    sd), cut at the cell ``edges`` and at ``breaks`` (owner, position), with their exact mass,
    mean, variance (and skewness); a point mass (``s = 0``) is one piece at ``c`` when it lies in
    its interval.  Pieces come out sorted by owner, then position."""
    n = edges.size - 1
    point = s <= 0
    a = np.maximum(clo, c - tail * s)
    b = np.minimum(chi, c + tail * s)
    alive = (a <= b) & ~point
    k0 = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, n - 1)
    k1 = np.maximum(np.clip(np.searchsorted(edges, b, side="left") - 1, 0, n - 1), k0)
    count = np.where(alive, k1 - k0 + 2, 0)
    own = np.repeat(np.arange(c.size), count)
    j = np.arange(own.size) - np.repeat(np.cumsum(count) - count, count)
    pos = np.clip(edges[k0[own] + j], a[own], b[own])
    bo, bx = breaks
    inside = alive[bo] & (bx > a[bo]) & (bx < b[bo])
    if np.any(inside):
        own = np.concatenate([own, bo[inside]])
        pos = np.concatenate([pos, bx[inside]])
        order = np.lexsort((pos, own))
        own, pos = own[order], pos[order]
    keep = (own[1:] == own[:-1]) & (pos[1:] > pos[:-1])
    first = np.flatnonzero(keep)
    owner = own[first]
    moments = _edge_moments(pos, c[own], np.where(point[own], 1.0, s[own]), first, skew)
    moments += [pos[first], pos[first + 1]]
    pts = np.flatnonzero(point & (c >= clo - tol) & (c <= chi + tol))
    if pts.size:
        # point masses: one piece at the mean, merged in owner order
        zero, at = np.zeros(pts.size), c[pts]
        extra = [np.ones(pts.size), at, zero] + ([zero] if skew else []) + [at, at]
        owner = np.concatenate([owner, pts])
        order = np.argsort(owner, kind="stable")
        owner = owner[order]
        moments = [np.concatenate([u, e])[order] for u, e in zip(moments, extra, strict=True)]
    left, right = moments[-2], moments[-1]
    mean = moments[1]
    cell = np.clip(np.searchsorted(edges, mean, side="right") - 1, 0, n - 1)
    out = dict(
        owner=owner, cell=cell, mass=moments[0], mean=mean, var=moments[2], left=left, right=right
    )
    if skew:
        out["skew"] = moments[3]
    return out


def _edge_moments(
    pos: np.ndarray, c: np.ndarray, s: np.ndarray, first: np.ndarray, skew: bool
) -> list[np.ndarray]:
    """Mass, mean, variance (and skewness) of ``N(c, s^2)`` between edge ``first`` and the next.

    The normal tail and density are evaluated once per edge (pieces share them); the mass is
    a difference of the tails on the side away from the mean, so that it does not cancel far
    out, and the moments follow from ``int_a^b z^k phi = (k - 1) M_(k-2) + a^(k-1) phi(a) -
    b^(k-1) phi(b)``.  Pieces whose mass underflows get mass 0.
    """
    z = (pos - c) / s
    q = ndtr(-np.abs(z))  # the smaller tail at each edge
    pdf = np.exp(-0.5 * z * z) / SQRT2PI
    za, zb, qa, qb = z[first], z[first + 1], q[first], q[first + 1]
    pa, pb = pdf[first], pdf[first + 1]
    mass = np.where(za >= 0, qa - qb, np.where(zb <= 0, qb - qa, 1.0 - qa - qb))
    ok = mass > 1e-300
    M = np.where(ok, mass, 1.0)
    m1 = (pa - pb) / M
    ez2 = 1.0 + (za * pa - zb * pb) / M
    vz = np.clip(ez2 - m1 * m1, 0.0, None)
    sc, cc = s[first], c[first]
    mean = np.where(
        ok, np.clip(cc + sc * m1, pos[first], pos[first + 1]), 0.5 * (pos[first] + pos[first + 1])
    )
    var = np.where(ok, np.minimum(sc * sc * vz, 0.25 * (pos[first + 1] - pos[first]) ** 2), 0.0)
    out = [np.where(ok, mass, 0.0), mean, var]
    if skew:
        m3 = 2.0 * m1 + (za * za * pa - zb * zb * pb) / M - 3.0 * m1 * ez2 + 2.0 * m1**3
        spread = ok & (vz > 1e-150)
        g = np.where(spread, m3 / np.where(spread, vz, 1.0) ** 1.5, 0.0)
        out.append(np.clip(g, -2.0, 2.0))  # a log-concave density's skewness lies within +-2
    return out


def children(
    p: dict[str, np.ndarray], owner: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The two points of each piece's Gauss rule (its exact moments 0-3: nodes ``mean + t sd``
    with ``t1 t2 = -1``, ``t1 + t2 = skew``), stored in the piece as ``child_x``, ``child_w``;
    returns the new points' owners (Gaussians) and coordinates."""
    root = np.sqrt(p["skew"] ** 2 + 4.0)
    t_lo, t_hi = 0.5 * (p["skew"] - root), 0.5 * (p["skew"] + root)
    sd = np.sqrt(p["var"])
    p["child_x"] = np.stack(
        [
            np.clip(p["mean"] + t_lo * sd, p["left"], p["right"]),
            np.clip(p["mean"] + t_hi * sd, p["left"], p["right"]),
        ],
        axis=1,
    )
    p["child_w"] = np.stack([t_hi / root, -t_lo / root], axis=1) * p["mass"][:, None]
    parent = p["owner"]
    return np.repeat(owner[parent], 2), np.column_stack(
        [np.repeat(points[parent], 2, axis=0), p["child_x"].ravel()]
    )

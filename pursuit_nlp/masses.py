"""Node masses of Gaussian densities: how much of a target's probability each node carries.

A target's Gaussian becomes node masses in one of two ways, by how wide it is:

* **resolved** (every standard deviation at least one cell; on the midpoint rule's
  lattice also a correlated density that no face cuts and that no lattice vector sees
  narrow, see :func:`_resolved`): the density is evaluated at the nodes and multiplied
  by the rule's weight.  For a smooth density the midpoint rule converges spectrally.
* **narrow or singular** (some standard deviation below a cell, down to a point mass
  or a line): the density is integrated exactly, one axis after another, on pieces of
  half a cell (the marginal of the first axis, then the conditional of each next axis
  given the pieces before), each piece's mass carried by the two points of its own Gauss
  rule (exact mass, mean, variance and third moment).  The points' masses are shared
  between the nearest nodes by tensor Lagrange (cubic) interpolation weights, so the sum
  equals the integral of the piecewise-cubic interpolant of ``F`` against the density.
  Along an axis where no face of Q cuts the density (and none cuts it along the later
  axes), the pieces are replaced by the few points of a Gauss-Hermite rule.

Mass outside Q is not counted (the integral is over Q).  The accuracy of both regimes
against fine references is measured by ``python -m benchmarks.accuracy``.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from scipy import sparse
from scipy.special import ndtr

from .quadrature import Quadrature
from .scenario import Region

__all__ = ["gaussian_masses", "gaussian_node_masses"]

#: Half-width of the pieces of a narrow density, in standard deviations (mass beyond: < 4e-8).
_Z_MAX = 5.5

#: Largest number of (Gaussian, node) pairs evaluated in one vectorised batch.
_BATCH = 1 << 21


def gaussian_node_masses(
    quad: Quadrature, region: Region, mean: np.ndarray, cov: np.ndarray, **options: Any
) -> np.ndarray:
    """The mass of ``N(mean, cov)`` inside Q that each node carries, shape ``(K,)``.

    ``cov`` may be singular.  ``options``: those of :func:`gaussian_masses`.
    """
    means = np.asarray(mean, dtype=float)[None]
    return gaussian_masses(quad, region, means, np.asarray(cov, dtype=float)[None], **options)[0]


def gaussian_masses(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    *,
    running_products: bool = True,
    gauss_hermite: bool = True,
    piece: float = 0.5,
) -> np.ndarray:
    """Node masses of many Gaussians at once: means ``(G, m)``, covariances ``(G, m, m)`` -> ``(G, K)``.

    Resolved densities are evaluated at the nodes in vectorised batches; narrow or singular
    ones go, all together, through the exact axis-by-axis integration.

    Parameters
    ----------
    running_products
        Evaluate resolved densities along the lattice's last axis by running products
        (one ``exp`` per line and node of the axis) instead of one ``exp`` per node.
    gauss_hermite
        Along axes that no face cuts, take Gauss-Hermite points instead of pieces (and
        integrate the most deeply cut axes first).
    piece
        Width of the pieces of narrow densities, in cells.
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    out = np.zeros((means.shape[0], quad.size))
    # densities with no mass near Q carry none (and far means would overflow the arithmetic)
    near = np.flatnonzero(_near(region, means, covs))
    if near.size < means.shape[0]:
        opts = {
            "running_products": running_products,
            "gauss_hermite": gauss_hermite,
            "piece": piece,
        }
        if near.size:
            out[near] = gaussian_masses(quad, region, means[near], covs[near], **opts)
        return out
    s, V = np.linalg.eigh(covs)
    wide = _resolved(quad, region, means, covs, s)
    idx = np.flatnonzero(wide)
    narrow = np.flatnonzero(~wide)
    chunk = max(1, _BATCH // quad.size)
    for k in range(0, idx.size, chunk):
        j = idx[k : k + chunk]
        out[j] = _node_masses(quad, means[j], s[j], V[j], running_products)
    if narrow.size:
        out[narrow] = _narrow_masses(
            quad, region, means[narrow], covs[narrow], gauss_hermite=gauss_hermite, piece=piece
        )
    return out


def _near(region: Region, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """``(G,)``: whether Gaussian ``g`` may carry mass in Q, i.e. its box of ``2 _Z_MAX``
    marginal standard deviations meets Q (beyond, its mass is below 1e-25)."""
    with np.errstate(over="ignore", invalid="ignore"):
        sd = np.sqrt(np.clip(np.einsum("gii->gi", covs), 0.0, None))
        reach = 2.0 * _Z_MAX * sd
        meets = (means + reach >= region.lower) & (means - reach <= region.upper)
    return np.all(meets & np.isfinite(means), axis=1)


def _along(x: np.ndarray, a: int, ndim: int) -> np.ndarray:
    """Per-axis values ``(g, K_a)`` shaped to broadcast along axis ``a`` of ``(g, K_0, ..., K_(ndim-1))``."""
    return x.reshape((x.shape[0],) + tuple(x.shape[1] if b == a else 1 for b in range(ndim)))


def _uncut(region: Region, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """``(G, m)``: whether no face of Q lies within ``_Z_MAX`` marginal standard deviations
    of Gaussian ``g``'s mean along axis ``a``."""
    sd = np.sqrt(np.clip(np.einsum("gii->gi", covs), 0.0, None))
    return (means - _Z_MAX * sd >= region.lower) & (means + _Z_MAX * sd <= region.upper)


#: Evaluate the resolved densities along the lattice's last axis by running products
#: (False: every node by its own exp; the tests compare the two).
def _node_masses(
    quad: Quadrature,
    means: np.ndarray,
    eigvals: np.ndarray,
    eigvecs: np.ndarray,
    running_products: bool,
) -> np.ndarray:
    """Density x rule weight at every node for Gaussians ``(g, m)`` given by their
    eigen-decompositions (all eigenvalues positive): ``(g, K)``.

    The log of a node's mass is a quadratic form in its offsets from the mean, a sum of
    per-axis terms and cross terms (the grid is a tensor product).  On the lattice, along
    the last axis the log grows by a per-axis increment plus a cross increment that is
    constant along the axis, so the masses of a line are a running product of factors
    that cost one exp per line and one per node of the last axis, instead of one per
    node.  The product is exact to a few ulps per node; a line whose first mass would
    underflow, or whose factors would overflow, is evaluated node by node instead.
    """
    g, m = means.shape
    prec = np.einsum("gad,gd,gbd->gab", eigvecs, 1.0 / eigvals, eigvecs)  # Sigma^-1, (g, m, m)
    d = [quad.axes[a][None, :] - means[:, a, None] for a in range(m)]  # (g, K_a)

    # per-axis terms (the rule's weight in log, the constant folded into axis 0's)
    norm = 0.5 * m * np.log(2 * np.pi)
    terms = [
        -0.5 * prec[:, a, a, None] * d[a] ** 2 + np.log(quad.axis_weights[a]) for a in range(m)
    ]
    terms[0] += (-0.5 * np.sum(np.log(eigvals), axis=1) - norm)[:, None]
    last = m - 1
    if running_products and quad.lattice and quad.shape[last] > 1:
        lead_shape = quad.shape[:last]
        # log mass at the first node of every line, and the cross increment along the line
        lead = np.zeros((g, *lead_shape))
        step = np.zeros((g, *lead_shape))
        for a in range(last):
            lead += _along(terms[a], a, last)
            for b in range(a + 1, last):
                lead -= _along(prec[:, a, b, None] * d[a], a, last) * _along(d[b], b, last)
            tilt = _along(prec[:, a, last, None] * d[a], a, last)
            lead -= tilt * d[last][:, :1].reshape((g,) + (1,) * last)
            step -= tilt
        lead += terms[last][:, :1].reshape((g,) + (1,) * last)
        step *= float(quad.cell_width[last])
        rise = np.diff(terms[last], axis=1)  # (g, K_last - 1)
        safe = (
            (lead.reshape(g, -1).min(axis=1) > -700.0)
            & (np.abs(step.reshape(g, -1)).max(axis=1) < 300.0)
            & (np.abs(rise).max(axis=1) < 300.0)
        )
        masses = np.empty((g, *lead_shape, quad.shape[last]))
        np.exp(lead, out=masses[..., 0])
        np.multiply(
            np.exp(step)[..., None],
            np.exp(rise).reshape((g,) + (1,) * last + (-1,)),
            out=masses[..., 1:],
        )
        np.multiply.accumulate(masses, axis=-1, out=masses)
        out = masses.reshape(g, quad.size)
        if np.all(safe):
            return out
        rest = np.flatnonzero(~safe)
        out[rest] = _node_masses_by_exp(
            quad, [t[rest] for t in terms], prec[rest], [x[rest] for x in d]
        )
        return out
    return _node_masses_by_exp(quad, terms, prec, d)


def _node_masses_by_exp(
    quad: Quadrature, terms: list[np.ndarray], prec: np.ndarray, d: list[np.ndarray]
) -> np.ndarray:
    """:func:`_node_masses` with one exp per node: the log masses built in one array, in place."""
    g, m = prec.shape[0], quad.dim
    log_mass = np.empty((g, *quad.shape))
    log_mass[...] = _along(terms[0], 0, m)
    for a in range(1, m):
        log_mass += _along(terms[a], a, m)
    for a in range(m):
        for b in range(a + 1, m):
            log_mass -= _along(prec[:, a, b, None] * d[a], a, m) * _along(d[b], b, m)
    np.exp(log_mass, out=log_mass)
    return log_mass.reshape(g, quad.size)


#: Integer vectors ``k`` (one of each pair ``+-k``) searched for the lattice test of
#: :func:`_resolved`, per dimension.
@functools.lru_cache(maxsize=4)
def _lattice_vectors(m: int, reach: int = 3) -> np.ndarray:
    grid = np.stack(
        np.meshgrid(*[np.arange(-reach, reach + 1)] * m, indexing="ij"), axis=-1
    ).reshape(-1, m)
    first = np.argmax(grid != 0, axis=1)  # keep k whose first nonzero entry is positive
    keep = np.any(grid != 0, axis=1) & (grid[np.arange(grid.shape[0]), first] > 0)
    return grid[keep].astype(float)


def _resolved(
    quad: Quadrature, region: Region, means: np.ndarray, covs: np.ndarray, eigvals: np.ndarray
) -> np.ndarray:
    """Which Gaussians the node values integrate accurately (``(G,)`` booleans).

    Always those whose every standard deviation is at least one cell.  On the midpoint
    rule's lattice (nodes one cell apart), also the correlated ones that no face of Q cuts
    within ``_Z_MAX`` standard deviations and whose covariance in cell units ``S`` has
    ``k^T S k >= 1`` for every integer ``k != 0``: by Poisson summation the node sum of
    such a density differs from its integral by ``sum_k exp(-2 pi^2 k^T S k)``, at most
    a few times ``exp(-2 pi^2) = 2.7e-9``, as for the densities of the first kind.  (A
    density stretched along a diagonal is narrow across it, yet its lattice sum is just
    as accurate as long as no lattice vector sees it narrow.)
    """
    sd = np.sqrt(np.clip(eigvals, 0.0, None))
    h = np.asarray(quad.cell_width, dtype=float)
    wide = sd.min(axis=1) >= float(np.max(h))
    if not quad.lattice or np.all(wide):
        return wide
    m = quad.dim
    inside = np.all(_uncut(region, means, covs), axis=1)
    cand = np.flatnonzero(~wide & inside & (eigvals.min(axis=1) > 0))
    if cand.size == 0:
        return wide
    S = covs[cand] / np.outer(h, h)[None]
    # k^T S k < 1 needs |k_a| < sqrt((S^-1)_aa) (Cauchy-Schwarz): beyond the searched reach, give up.
    # Below lambda_min(S) = 1 / (16 m) some (S^-1)_aa > 16 (its trace is >= 1 / lambda_min), so
    # the search is out of reach anyway: those are dropped first, and S^-1 is then well defined
    keep = np.linalg.eigvalsh(S)[:, 0] >= 1.0 / (16.0 * m)
    cand, S = cand[keep], S[keep]
    if cand.size == 0:
        return wide
    reach = np.sqrt(np.einsum("gii->gi", np.linalg.inv(S)))
    K = _lattice_vectors(m)
    searched = np.all(reach < K.max() + 1, axis=1)
    lowest = np.einsum("kd,gde,ke->gk", K, S, K).min(axis=1)
    wide[cand] = searched & (lowest >= 1.0)
    return wide


def _narrow_masses(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    *,
    gauss_hermite: bool,
    piece: float,
) -> np.ndarray:
    """:func:`_lattice_masses`, each density with its axes in the order that suits it best.

    The axes that a face of Q cuts deepest go first, those it does not cut last: the last
    ones then take the few Gauss-Hermite points instead of pieces (see
    :func:`_interval_pieces`).
    Densities with the same order are handled together.
    """
    m = quad.dim
    out = np.empty((means.shape[0], quad.size))
    for perm, sel in _axis_orders(region, means, covs, gauss_hermite):
        if perm == list(range(m)):
            out[sel] = _lattice_masses(quad, region, means[sel], covs[sel], gauss_hermite, piece)
            continue
        pquad = Quadrature(
            tuple(quad.axes[a] for a in perm),
            tuple(quad.axis_weights[a] for a in perm),
            quad.cell_width[perm],
        )
        pregion = Region(region.lower[perm], region.upper[perm])
        masses = _lattice_masses(
            pquad,
            pregion,
            means[sel][:, perm],
            covs[sel][:, perm][:, :, perm],
            gauss_hermite,
            piece,
        )
        # back to the grid's own axis order
        grid = masses.reshape((sel.size, *pquad.shape)).transpose(0, *(1 + np.argsort(perm)))
        out[sel] = grid.reshape(sel.size, quad.size)
    return out


def _axis_order(
    region: Region, means: np.ndarray, covs: np.ndarray, gauss_hermite: bool
) -> np.ndarray:
    """``(G, m)``: the order in which each narrow density's axes are integrated, the axes a
    face of Q cuts deepest (in standard deviations) first."""
    G, m = means.shape
    if not gauss_hermite or m == 1:
        return np.broadcast_to(np.arange(m), (G, m))
    sd = np.sqrt(np.clip(np.einsum("gii->gi", covs), 0.0, None))
    # distance to the nearer face in standard deviations: the most deeply cut axis first
    depth = np.minimum(means - region.lower, region.upper - means) / np.where(sd > 0, sd, np.inf)
    return np.argsort(np.minimum(depth, _Z_MAX), axis=1, kind="stable")


def _axis_orders(
    region: Region, means: np.ndarray, covs: np.ndarray, gauss_hermite: bool
) -> list[tuple[list[int], np.ndarray]]:
    """The axis orders of :func:`_axis_order` that occur, each with its densities."""
    orders = _axis_order(region, means, covs, gauss_hermite)
    return [
        ([int(a) for a in order], np.flatnonzero(np.all(orders == order, axis=1)))
        for order in np.unique(orders, axis=0)
    ]


#: Gauss-Hermite points along axes no face cuts (False: pieces everywhere, in the grid's
#: own axis order; the tests compare the two).
@functools.lru_cache(maxsize=64)
def _hermite_rule(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the ``k``-point Gauss-Hermite rule for ``N(0, 1)`` (weights sum to 1)."""
    z, w = np.polynomial.hermite_e.hermegauss(k)
    return z, w / w.sum()


def _interval_pieces(
    lo: float,
    hi: float,
    step: float,
    mean: np.ndarray,
    sd: np.ndarray,
    clip_lo: np.ndarray | None = None,
    clip_hi: np.ndarray | None = None,
    smooth: np.ndarray | None = None,
    gauss_hermite: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``[lo, hi]`` into pieces of width ``step`` and give, for each of a set of 1-D
    Gaussians ``N(mean[j], sd[j]^2)``, points carrying the mass of every piece it reaches.

    ``clip_lo[j]``, ``clip_hi[j]`` (optional) narrow Gaussian ``j``'s interval further: its
    pieces are cut exactly at them.  Returns, per point, the owner index ``j``, its mass and
    its position: each piece gives the two points and weights of the 2-point Gauss rule of
    the Gaussian restricted to it (exact for cubics over the piece, which lies between two
    nodes, where the interpolant of :func:`_deposit` is one cubic); point masses
    (``sd = 0``) give one point at ``mean`` when it lies in the interval.

    Where ``smooth[j]`` is true (what follows the axis does not depend sharply on it) and
    the interval does not cut Gaussian ``j`` within ``_Z_MAX`` standard deviations, its
    pieces are replaced by the points and weights of a Gauss-Hermite rule of
    ``4 + ceil(2 sd / cell)`` points (exact for polynomials of degree 7 and more).
    """
    npieces = max(round(float(hi - lo) / step), 1)
    step = (hi - lo) / npieces
    c_lo = np.full(mean.shape, lo) if clip_lo is None else np.maximum(clip_lo, lo)
    c_hi = np.full(mean.shape, hi) if clip_hi is None else np.minimum(clip_hi, hi)
    owners, masses, centres = [], [], []
    point = sd <= 1e-12 * step
    if np.any(point):
        j = np.flatnonzero(point & (mean >= c_lo) & (mean <= c_hi))
        owners.append(j)
        masses.append(np.ones(j.size))
        centres.append(mean[j])
    pieced = ~point & (c_lo < c_hi)
    if gauss_hermite:
        # Gaussians that the faces do not cut: Gauss-Hermite points instead of pieces
        free = pieced & (mean - _Z_MAX * sd >= c_lo) & (mean + _Z_MAX * sd <= c_hi)
        if smooth is not None:
            free &= smooth
        pieced &= ~free
        counts = np.clip(4 + np.ceil(sd / step), 4, 64).astype(np.intp)  # 4 + ceil(2 sd / cell)
        for k in np.unique(counts[free]):
            j = np.flatnonzero(free & (counts == k))
            z, w = _hermite_rule(int(k))
            owners.append(np.repeat(j, k))
            masses.append(np.tile(w, j.size))
            centres.append((mean[j, None] + sd[j, None] * z[None, :]).ravel())
    j = np.flatnonzero(pieced)
    if j.size:
        first = np.clip(
            np.floor((np.maximum(mean[j] - _Z_MAX * sd[j], c_lo[j]) - lo) / step), 0, npieces - 1
        ).astype(np.intp)
        last = np.clip(
            np.ceil((np.minimum(mean[j] + _Z_MAX * sd[j], c_hi[j]) - lo) / step), 1, npieces
        ).astype(np.intp)
        count = np.maximum(last - first, 0)
        # the pieces' edges, cut at the clips; consecutive pieces share one
        n_edges = np.where(count > 0, count + 1, 0)
        e_own = np.repeat(np.arange(j.size), n_edges)
        k = np.repeat(first, n_edges) + (
            np.arange(n_edges.sum()) - np.repeat(np.cumsum(n_edges) - n_edges, n_edges)
        )
        edge = np.clip(lo + step * k, c_lo[j][e_own], c_hi[j][e_own])
        z = (edge - mean[j][e_own]) / sd[j][e_own]
        cdf = ndtr(z)
        pdf = np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
        # piece i lies between edges i and i + 1 of its owner: drop each owner's last edge
        last_edge = np.zeros(e_own.size, dtype=bool)
        last_edge[np.cumsum(n_edges)[n_edges > 0] - 1] = True
        piece = np.flatnonzero(~last_edge)
        own = j[e_own[piece]]
        mu, s = mean[own], sd[own]
        left, right = edge[piece], edge[piece + 1]
        a, b = z[piece], z[piece + 1]
        mass = np.where(right > left, cdf[piece + 1] - cdf[piece], 0.0)
        # mean of the Gaussian restricted to the piece: mu + s (phi(a) - phi(b)) / mass
        dens = pdf[piece] - pdf[piece + 1]
        ok = mass > 1e-300
        centre = np.where(ok, mu + s * dens / np.where(ok, mass, 1.0), 0.5 * (left + right))
        centre = np.clip(centre, left, np.maximum(left, right))
        # its variance and third central moment within the piece (truncated normal, in units
        # of s: E z^k from M_k = (k - 1) M_(k-2) + a^(k-1) phi(a) - b^(k-1) phi(b))
        za = np.where(np.isfinite(a), a, 0.0)
        zb = np.where(np.isfinite(b), b, 0.0)
        pa, pb = pdf[piece], pdf[piece + 1]
        okm = np.where(ok, mass, 1.0)
        m1 = dens / okm
        ez2 = 1.0 + (za * pa - zb * pb) / okm
        vz = ez2 - m1 * m1
        m3 = 2.0 * m1 + (za * za * pa - zb * zb * pb) / okm - 3.0 * m1 * ez2 + 2.0 * m1 * m1 * m1
        var = s * s * vz
        # (far in a tail the formulas cancel: keep them finite and within the piece's bound w^2/4)
        var = np.where(ok & np.isfinite(var), var, 0.0)
        piece_sd = np.sqrt(np.clip(var, 0.0, 0.25 * (right - left) ** 2))
        spread = vz > 1e-150
        vs = np.where(spread, vz, 1.0)
        skew = np.where(spread & np.isfinite(m3), m3 / (vs * np.sqrt(vs)), 0.0)
        skew = np.clip(
            skew, -2.0, 2.0
        )  # a truncated normal's skewness lies within +-2 (the exponential's)
        # the piece's 2-point Gauss rule: nodes at centre + piece_sd t with t1 t2 = -1,
        # t1 + t2 = skew, weights t2 / (t2 - t1) and -t1 / (t2 - t1).  It keeps the piece's
        # first four moments (0..3), so a cubic is integrated exactly over it
        root = np.sqrt(skew * skew + 4.0)
        t_lo, t_hi = 0.5 * (skew - root), 0.5 * (skew + root)
        keep = mass > 0
        top = np.maximum(left, right)
        for t, share in ((t_lo, t_hi / root), (t_hi, -t_lo / root)):
            owners.append(own[keep])
            masses.append((mass * share)[keep])
            centres.append(np.clip(centre + t * piece_sd, left, top)[keep])
    if not owners:  # every Gaussian's interval is empty
        return np.zeros(0, dtype=np.intp), np.zeros(0), np.zeros(0)
    return np.concatenate(owners), np.concatenate(masses), np.concatenate(centres)


def _conditional(
    covs: np.ndarray, known: int, b: int, inv: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``(G, known)`` and variances ``(G,)`` of axis ``b`` given axes ``0 .. known-1``.

    ``covs`` ``(G, m, m)`` may be singular (the pseudo-inverse gives the least-squares gain);
    ``inv``: that pseudo-inverse of ``covs[:, :known, :known]``, when already computed.
    """
    if known == 0:
        return np.zeros((covs.shape[0], 0)), covs[:, b, b].copy()
    if inv is None:
        inv = np.linalg.pinv(covs[:, :known, :known], rcond=1e-12)
    gain = np.einsum("gij,gj->gi", inv, covs[:, :known, b])
    return gain, covs[:, b, b] - np.einsum("gi,gi->g", covs[:, b, :known], gain)


def _lattice_masses(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    gauss_hermite: bool,
    piece: float,
) -> np.ndarray:
    """Node masses ``(G, K)`` of narrow or singular Gaussians, by exact 1-D masses axis after axis.

    The first axis is split into pieces of half a cell, each with its exact mass and first
    three moments (two points); given a point on the axes before it, the next axis is Gaussian again (the
    conditional distribution), and is split the same way.  The points' masses are then
    shared between nodes by :func:`_deposit`.  Truncation at the faces of Q is exact
    along every axis; a later axis without spread of its own (a singular covariance: the
    mass lies on a line or a plane) is an affine function of the earlier ones, so its
    faces are mapped onto the axis being split and cut there, not at a piece's centre.
    Every Gaussian's points are carried together, each tagged with its owner.
    """
    G, m = means.shape
    owner = np.arange(G)
    points = np.zeros((G, 0))
    mass = np.ones(G)
    levels: list[tuple[np.ndarray, np.ndarray]] = []
    inside = _uncut(region, means, covs)
    for a in range(m):
        step = piece * float(quad.cell_width[a])
        gain, var = _conditional(covs, a, a)
        cmean = means[owner, a] + np.einsum("ki,ki->k", points - means[owner, :a], gain[owner])
        sd = np.sqrt(np.clip(var, 0.0, None))[owner]
        clip_lo = np.full(owner.size, -np.inf)
        clip_hi = np.full(owner.size, np.inf)
        for b in range(a + 1, m):
            gb, vb = _conditional(covs, a + 1, b)
            g = gb[:, a]
            cbb = covs[:, b, b]
            # axis b without spread of its own that depends on axis a: x_b = base + g x_a
            tied = (vb <= 1e-12 * (step**2 + cbb)) & (
                np.abs(g) * step > 1e-12 * np.sqrt(cbb + step**2)
            )
            sel = np.flatnonzero(tied[owner])
            if sel.size == 0:
                continue
            o = owner[sel]
            base = (
                means[o, b]
                + np.einsum("ki,ki->k", points[sel] - means[o, :a], gb[o, :a])
                - g[o] * means[o, a]
            )
            ends = np.stack([(region.lower[b] - base) / g[o], (region.upper[b] - base) / g[o]])
            clip_lo[sel] = np.maximum(clip_lo[sel], ends.min(axis=0))
            clip_hi[sel] = np.minimum(clip_hi[sel], ends.max(axis=0))
        # a rule of few points along axis a is safe when no later axis is cut by a face: the
        # cut would depend on this axis as sharply as the density is narrow
        smooth = np.all(inside[:, a + 1 :], axis=1)[owner]
        own, pmass, centre = _interval_pieces(
            region.lower[a],
            region.upper[a],
            step,
            cmean,
            sd,
            clip_lo,
            clip_hi,
            smooth,
            gauss_hermite,
        )
        levels.append((owner[own] if a == 0 else own, centre))
        points = np.column_stack([points[own], centre])
        mass = mass[own] * pmass
        owner = owner[own]
        if mass.size == 0:
            return np.zeros((G, quad.size))
    return _deposit(quad, levels, mass, G)


def _uniform(axis: np.ndarray) -> bool:
    """The test of :func:`_lagrange_stencils` for evenly spaced nodes."""
    if axis.size < 2:
        return False
    h = (axis[-1] - axis[0]) / (axis.size - 1)
    return float(np.max(np.abs(np.diff(axis) - h))) <= 1e-9 * abs(h)


def _lagrange_stencils(
    axis: np.ndarray, y: np.ndarray, order: int
) -> tuple[np.ndarray, np.ndarray]:
    """First node index and Lagrange weights of the ``order``-degree stencil around each ``y``."""
    p = min(order, axis.size - 1)
    if p == 0:
        return np.zeros(y.size, dtype=np.intp), np.ones((y.size, 1))
    offsets = np.arange(p + 1)
    h = (axis[-1] - axis[0]) / (axis.size - 1)
    if _uniform(axis):
        # evenly spaced nodes (the midpoint rule): the cell by division, and the weights
        # in units of the spacing, prod_{k != j} (t - k) / prod_{k != j} (j - k)
        u = (y - axis[0]) / h
        cell = np.floor(np.clip(u, -1.0, axis.size)).astype(np.intp)
        start = np.clip(cell - (p - 1) // 2, 0, axis.size - p - 1)
        diff = (u - start)[None, :] - offsets[:, None]  # (p + 1, npts): rows contiguous
        gaps = offsets[:, None] - offsets[None, :] + np.eye(p + 1, dtype=np.intp)
        denom = gaps.prod(axis=1).astype(float)[:, None]  # the same for every stencil
    else:
        cell = np.searchsorted(axis, y, side="right") - 1
        start = np.clip(cell - (p - 1) // 2, 0, axis.size - p - 1)
        diff = y[None, :] - axis[start[None, :] + offsets[:, None]]
        # denominators prod_{k != j} (x_j - x_k) depend on the stencil's first node only
        xs = axis[np.arange(axis.size - p)[:, None] + offsets[None, :]]
        gaps = xs[:, :, None] - xs[:, None, :]
        gaps[:, offsets, offsets] = 1.0
        denom = gaps.prod(axis=2)[start].T
    # numerators prod_{k != j} (y - x_k): products of the factors before j and after j
    before = np.ones_like(diff)
    after = np.ones_like(diff)
    for j in range(1, p + 1):
        np.multiply(before[j - 1], diff[j - 1], out=before[j])
        np.multiply(after[p - j + 1], diff[p - j + 1], out=after[p - j])
    L = before
    L *= after
    L /= denom
    return start, L.T


def _deposit(
    quad: Quadrature,
    levels: list[tuple[np.ndarray, np.ndarray]],
    mass: np.ndarray,
    count: int,
    order: int = 3,
) -> np.ndarray:
    """Share the lattice's masses between nearby nodes by tensor Lagrange interpolation weights.

    ``levels[a] = (parent, coord)``: the points found on axis ``a``, each with its parent
    on axis ``a - 1`` (on axis 0, the density it belongs to, of ``count``) and its
    coordinate; ``mass`` is the leaves' (the last axis's points).  Returns ``(count, K)``.
    With these weights ``sum_k W_k g(q_k)`` equals the integral of the degree-``order``
    interpolant of ``g`` through the nodes, which differs from ``g`` by ``O(h^(order+1))``.

    The tensor weights are applied one axis at a time, from the leaves up: each point's
    mass (or, above the leaves, its children's deposit) goes to ``order + 1`` nodes of
    its own axis, summed per parent, so no point is expanded to ``(order + 1)^m`` nodes.
    """
    block: np.ndarray | None = None  # deposit of each point of the level below: (n_a, nodes below)
    for a in range(quad.dim - 1, -1, -1):
        parent, coord = levels[a]
        n_parent = count if a == 0 else levels[a - 1][0].size
        n_nodes = quad.shape[a]
        if coord.size == 0:
            return np.zeros((count, quad.size))
        start, L = _lagrange_stencils(quad.axes[a], coord, order)
        rows = (parent[:, None] * n_nodes + start[:, None] + np.arange(L.shape[1])[None, :]).ravel()
        if block is None:
            block = np.bincount(
                rows, weights=(L * mass[:, None]).ravel(), minlength=n_parent * n_nodes
            ).reshape(n_parent, n_nodes)
        else:
            cols = np.repeat(np.arange(coord.size), L.shape[1])
            spread = sparse.csr_array(
                (L.ravel(), (rows, cols)), shape=(n_parent * n_nodes, coord.size)
            )
            block = (spread @ block).reshape(n_parent, n_nodes * block.shape[1])
    assert block is not None
    return block

"""Node values of densities the lattice resolves, with their faces made exact.

Density times the rule's weight at every node converges spectrally where no face of Q
cuts the density.  On every line of the axis chain that a face cuts, the three nodes at
the face are replaced by the moment deposit of their values plus the face's
Euler-Maclaurin deficit (what the rule's nodes beyond the face would have carried), which
makes each line exact for quadratics at its faces; the masses are then scaled to the exact
probability of the box, which removes what is left at the corners.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from scipy.special import bernoulli

from .box_probability import box_probability
from .deposit import moment_deposit
from .gaussians import SQRT2PI, conditional
from .quadrature import Quadrature, rule_cell
from .scenario import Region

__all__ = ["node_values"]


@functools.lru_cache(maxsize=8)
def _euler_maclaurin(per_cell: int, order: int = 10) -> np.ndarray:
    """``beta_r = sum_i w_i B_r(x_i) / r!``, ``r = 0 .. order``: the rule's Euler-Maclaurin
    coefficients, ``sum_k h sum_i w_i f(a + (k + x_i) h) = int_a^inf f - sum_r h^r beta_r f^(r-1)(a)``."""
    x, w = rule_cell(per_cell)
    B = bernoulli(order)
    beta = np.zeros(order + 1)
    for r in range(order + 1):
        Br = sum(math.comb(r, k) * B[k] * x ** (r - k) for k in range(r + 1))
        beta[r] = float(np.dot(w, Br)) / math.factorial(r)
    return beta


def _axis_rule(quad: Quadrature, region: Region, a: int) -> tuple[int, np.ndarray]:
    """Nodes per cell and the rule's plain weights (no end corrections) along axis ``a``."""
    h = float(quad.cell_width[a])
    cells = max(round((region.upper[a] - region.lower[a]) / h), 1)
    per = quad.shape[a] // cells
    return per, np.tile(h * rule_cell(per)[1], cells)


def node_values(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    fixed: np.ndarray,
    a: int,
    tail: float,
) -> np.ndarray:
    """Node masses ``(P, K_a)`` of Gaussians on the axes ``a ..`` of the grid: the product of the
    1-D rules of a chain of conditionals (:func:`_unit_lines`), scaled to the exact probability
    of the box (:func:`box_probability`).

    The fixes make each line's rule exact for quadratics at its faces; what the scaling then
    removes is the outer rules' error on the inner lines' masses where an inner face crosses
    near an outer one (a corner: up to 4e-5 of the mass on Table I), and the lattice error of
    lines narrower than a cell (7e-6 at 0.8 cells).
    """
    sub = Quadrature(
        tuple(quad.axes[a:]), tuple(quad.axis_weights[a:]), np.asarray(quad.cell_width[a:])
    )
    box = Region(np.asarray(region.lower[a:]), np.asarray(region.upper[a:]))
    P = means.shape[0]
    lines = _unit_lines(sub, box, means, covs, fixed, tail)
    total = lines[-1].sum(axis=-1)  # the mass below each line of the chain, from the last axis up
    for v in reversed(lines[:-1]):
        total = np.einsum("...k,...k->...", v, total)
    exact = box_probability(box, means, covs)
    factor = np.where(total > 0, exact / np.where(total > 0, total, 1.0), 0.0)
    out = lines[0] * factor[:, None]
    for v in lines[1:]:
        out = np.multiply(v, out[..., None], out=v)
    return out.reshape(P, sub.size)


def _unit_lines(
    quad: Quadrature,
    region: Region,
    means: np.ndarray,
    covs: np.ndarray,
    fixed: np.ndarray,
    tail: float,
) -> list[np.ndarray]:
    """The 1-D rules of the chain, ``v_a`` of shape ``(G, n_0, ..., n_a)``: the marginal of axis 0
    at its nodes, then the conditional of each next axis at every node of the ones before (a
    Gaussian again; the product of the ``v_a`` is the density's node values), each line of
    unit mass before its faces are fixed where ``fixed`` (:func:`_fix_faces`).
    """
    G, m = means.shape
    shape: tuple[int, ...] = (G,)
    lines = []
    for a in range(m):
        x = quad.axes[a]
        w = _axis_rule(quad, region, a)[1]
        gain, var = conditional(covs, a, a, full_rank=True)
        c = means[:, a].reshape((G,) + (1,) * a)
        for b in range(a):
            xb = quad.axes[b].reshape((1,) * (b + 1) + (-1,) + (1,) * (a - 1 - b))
            c = c + gain[:, b].reshape((G,) + (1,) * a) * (
                xb - means[:, b].reshape((G,) + (1,) * a)
            )
        c = np.broadcast_to(c, shape).reshape(-1, 1)
        s = np.repeat(np.sqrt(var), c.shape[0] // G)[:, None]
        v = _gaussian_lines(x, w, c, s)
        lines.append((v, c[:, 0], s[:, 0], np.repeat(fixed, c.shape[0] // G)))
        shape = shape + (x.size,)
    _fix_faces(quad, region, lines, _axis_rule(quad, region, 0)[0], tail)
    return [v.reshape((G,) + quad.shape[: a + 1]) for a, (v, *_) in enumerate(lines)]


def _gaussian_lines(
    x: np.ndarray, w: np.ndarray, c: np.ndarray, s: np.ndarray, chunk: int = 1 << 16
) -> np.ndarray:
    """``w_j N(x_j; c_l, s_l^2)`` for lines ``l`` (``c``, ``s``: ``(L, 1)``) -> ``(L, n)``, as
    ``exp(log(w / (sqrt(2 pi) s)) - (x - c)^2 / (2 s^2))`` made in place, a block of lines of
    about ``chunk`` values at a time (the five passes then run in cache)."""
    out = np.empty((c.shape[0], x.size))
    k = math.sqrt(0.5) / s
    ck = c * k
    uniform = bool(np.all(w == w[0]))  # (the midpoint rule: one weight per line)
    logf = np.log((w[0] if uniform else 1.0) / (SQRT2PI * s))
    step = max(1, chunk // x.size)
    for i in range(0, c.shape[0], step):
        v = out[i : i + step]
        np.multiply(x[None, :], k[i : i + step], out=v)
        v -= ck[i : i + step]
        np.square(v, out=v)
        np.subtract(logf[i : i + step], v, out=v)
        if not uniform:
            v += np.log(w)[None, :]
        np.exp(v, out=v)
    return out


def _fix_faces(quad: Quadrature, region: Region, lines: list[tuple], per: int, tail: float) -> None:
    """Replace, in the node values of the unit lines ``(v, c, s, fixed)`` of each axis, the three
    nodes at each face of the lines by the moment deposit of their node values plus the face's
    deficit.

    The node values miss, at each face, their Euler-Maclaurin boundary term
    (:func:`_boundary_term`): the mass, first and second moments that the rule's nodes beyond
    the face would have carried in excess of the integral there.  That is what the three nodes
    at the face must carry in addition to their own values; the moment deposit keeps all
    three moments when it can, which makes the line's rule exact for quadratics at the face
    (nonnegative always, see :func:`moment_deposit`).  Faces farther than ``tail`` standard
    deviations from a line's mean are left as they are.  All faces of all axes go together.
    """
    sel = []  # (axis, rows, node at the layer's centre, sign)
    for a, (_, c, s, fixed) in enumerate(lines):
        n = quad.shape[a]
        for face, centre, sign in ((region.lower[a], 1, -1.0), (region.upper[a], n - 2, 1.0)):
            z = (c - face) / s
            h = float(quad.cell_width[a])
            # faces within reach whose deficit is not negligible: its leading terms,
            # (h^2 / 24) N'(face) in the mass and (h^2 / 24) N(face) in the first moment
            lead = (h / s) ** 2 * (1.0 + np.abs(z)) * np.exp(-0.5 * z * z) / (24.0 * SQRT2PI)
            rows = np.flatnonzero(fixed & (np.abs(z) < tail) & (lead > 1e-10))
            if rows.size:
                sel.append((a, rows, centre, sign, float(face)))
    if not sel:
        return

    def cat(f: Any) -> np.ndarray:
        return np.concatenate([f(*e) for e in sel])

    face = cat(lambda a, r, ctr, sg, f: np.full(r.size, f))
    cc = cat(lambda a, r, ctr, sg, f: lines[a][1][r])
    ss = cat(lambda a, r, ctr, sg, f: lines[a][2][r])
    ref = cat(lambda a, r, ctr, sg, f: np.full(r.size, quad.axes[a][ctr]))
    h = cat(lambda a, r, ctr, sg, f: np.full(r.size, float(quad.cell_width[a])))
    sign = cat(lambda a, r, ctr, sg, f: np.full(r.size, sg))
    B = sign * _boundary_term(face, cc, ss, ref, h, per)  # + B(hi) at hi, - B(lo) at lo
    blocks, tm, tp = [], [], []
    for a, rows, ctr, _, _ in sel:
        x = quad.axes[a]
        blocks.append(lines[a][0][rows, ctr - 1 : ctr + 2])
        tm.append(np.full(rows.size, x[ctr - 1] - x[ctr]))
        tp.append(np.full(rows.size, x[ctr + 1] - x[ctr]))
    block, tm, tp = np.concatenate(blocks), np.concatenate(tm), np.concatenate(tp)
    M = np.maximum(block[:, 0] + block[:, 1] + block[:, 2] + B[0], 0.0)
    S1 = block[:, 0] * tm + block[:, 2] * tp + B[1]
    S2 = block[:, 0] * tm * tm + block[:, 2] * tp * tp + B[2]
    W = moment_deposit(M, S1, S2, tm, tp)
    at = 0
    for a, rows, ctr, _, _ in sel:
        lines[a][0][rows, ctr - 1 : ctr + 2] = W[:, at : at + rows.size].T
        at += rows.size


def _boundary_term(
    face: np.ndarray, c: np.ndarray, s: np.ndarray, ref: np.ndarray, h: np.ndarray, per: int
) -> np.ndarray:
    """``B_p = -sum_r h^r beta_r f_p^(r-1)(face)`` for ``f_p = (x - ref)^p N(x; c, s^2)``,
    ``p = 0, 1, 2``: the rule's sum over the nodes beyond ``face`` minus the integral there,
    up to the sign of the side (:func:`_euler_maclaurin`).  ``(3, L)``.  Five terms (to ``h^10``)
    leave about 1e-7 of the line's mass for ``s >= h`` wherever the face is (up to ~1e-5 at 0.8 h;
    the exact scaling of :func:`node_values` takes it out of the mass).

    With ``t = face - ref`` and ``D_j = sum_r h^r beta_r N^(r-1-j)(face) (r-1)! / (r-1-j)!``:
    ``B_0 = -D_0``, ``B_1 = -(t D_0 + D_1)``, ``B_2 = -(t^2 D_0 + 2 t D_1 + D_2)`` (Leibniz).
    """
    # five terms (to h^10) where s < 2 h, three (to h^6, 1e-9 of the line) where wider
    wide = h <= 0.5 * s
    if np.any(wide) and not np.all(wide):
        out = np.empty((3, face.size))
        for part, terms in ((wide, 6), (~wide, 10)):
            i = np.flatnonzero(part)
            out[:, i] = _boundary_series(face[i], c[i], s[i], ref[i], h[i], per, terms)
        return out
    return _boundary_series(face, c, s, ref, h, per, 6 if np.all(wide) else 10)


def _boundary_series(
    face: np.ndarray, c: np.ndarray, s: np.ndarray, ref: np.ndarray, h: np.ndarray, per: int, R: int
) -> np.ndarray:
    """:func:`_boundary_term` to ``h^R``."""
    coef = _boundary_coefficients(per)[:, :R]
    z = (face - c) / s
    u = -h / s
    H = np.empty((R, z.size))  # H_k = He_k(z) (-h/s)^k, so h^k N^(k) = H_k N
    H[0], H[1] = 1.0, u * z
    for k in range(1, R - 1):
        H[k + 1] = u * (z * H[k] - k * u * H[k - 1])
    D0, D1, D2 = (coef @ H) * (np.exp(-0.5 * z * z) / (SQRT2PI * s))
    D0 *= h
    D1 *= h * h
    D2 *= h * h * h
    t = face - ref
    return -np.stack([D0, t * D0 + D1, t * t * D0 + 2.0 * t * D1 + D2])


@functools.lru_cache(maxsize=4)
def _boundary_coefficients(per: int) -> np.ndarray:
    """``coef[j, k] = beta_(k+j+1) (k+j)! / k!``: ``D_j = h^(j+1) sum_k coef[j, k] h^k N^(k)``."""
    beta = _euler_maclaurin(per)
    R = beta.size - 1
    coef = np.zeros((3, R))
    for j in range(3):
        for k in range(R - j):
            coef[j, k] = beta[k + j + 1] * math.perm(k + j, j)
    return coef

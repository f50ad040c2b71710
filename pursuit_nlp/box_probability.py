"""Exact probabilities of a Gaussian in a box: what the node masses must sum to.

Products of 1-D normal probabilities for axis-aligned densities, the bivariate normal by
Genz's method (Gauss-Legendre in the correlation) for correlated pairs, and in 3-D an
outer Gauss-Legendre rule over the first axis times the bivariate probability of the
other two.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.special import ndtr

from .gaussians import SQRT2PI
from .quadrature import rule_cell
from .scenario import Region

__all__ = ["box_probability"]


def box_probability(region: Region, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """``P(X_g in Q)`` for full-rank Gaussians in 1-3 D, to about 1e-12.

    1-D: normal CDFs; 2-D: four bivariate normal CDFs (:func:`_bvn_upper`); 3-D: the first
    axis by composite Gauss-Legendre over its cells (4 points each, within 8 sd), the
    bivariate probability of the other two given each point.
    """
    lo, hi = region.lower, region.upper
    m = means.shape[1]
    sd = np.sqrt(np.einsum("gii->gi", covs))
    if m == 1:
        return _interval_probability(lo[0], hi[0], means[:, 0], sd[:, 0])
    if m == 2:
        return _rectangle_probability(lo, hi, means, sd, covs[:, 0, 1] / (sd[:, 0] * sd[:, 1]))
    gain = covs[:, 1:, 0] / covs[:, 0, 0][:, None]  # axes 1, 2 given axis 0
    cc = covs[:, 1:, 1:] - np.einsum("gi,gj->gij", covs[:, 1:, 0], gain)
    csd = np.sqrt(np.einsum("gii->gi", cc))
    lam, vec = np.linalg.eigh(cc)
    with np.errstate(divide="ignore"):
        # the faces of axes 1, 2 are steps in x_0 of width csd / |gain|, the corners of their
        # box steps of width sd_u / |u . gain| along their narrow direction u: resolve them too
        corner = np.sqrt(lam[:, 0]) / np.abs(np.einsum("gj,gj->g", vec[:, :, 0], gain))
        width = 0.5 * np.minimum(np.minimum(sd[:, 0], np.min(csd / np.abs(gain), axis=1)), corner)
    owner, x, w = _gauss_points(float(lo[0]), float(hi[0]), means[:, 0], sd[:, 0], width, 8.0, 4)
    rho = cc[:, 0, 1] / (csd[:, 0] * csd[:, 1])
    cm = means[owner, 1:] + (x - means[owner, 0])[:, None] * gain[owner]
    p = _rectangle_probability(lo[1:], hi[1:], cm, csd[owner], rho[owner])
    return np.bincount(owner, w * p, minlength=means.shape[0])


def _interval_probability(lo: float, hi: float, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    za, zb = (lo - c) / s, (hi - c) / s
    return np.where(za > 0, ndtr(-za) - ndtr(-zb), ndtr(zb) - ndtr(za))


def _rectangle_probability(
    lo: np.ndarray, hi: np.ndarray, mean: np.ndarray, sd: np.ndarray, rho: np.ndarray
) -> np.ndarray:
    a = (lo[None, :] - mean) / sd
    b = (hi[None, :] - mean) / sd
    p = (
        _bvn_upper(a[:, 0], a[:, 1], rho)
        - _bvn_upper(b[:, 0], a[:, 1], rho)
        - _bvn_upper(a[:, 0], b[:, 1], rho)
        + _bvn_upper(b[:, 0], b[:, 1], rho)
    )
    return np.clip(p, 0.0, 1.0)


@functools.lru_cache(maxsize=1)
def _gl20() -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(20)


def _bvn_upper(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``P(X > h, Y > k)`` for standard bivariate normals with correlation ``r`` (Genz 2004's
    method after Drezner & Wesolowsky 1990: Gauss-Legendre in the correlation for |r| < 0.925,
    an expansion about |r| = 1 plus Gauss-Legendre for the rest; accurate to about 1e-15)."""
    h, k, r = np.broadcast_arrays(np.asarray(h, float), np.asarray(k, float), np.asarray(r, float))
    out = np.empty(h.shape)
    xg, wg = _gl20()
    small = np.abs(r) < 0.925
    if np.any(small):
        hh, kk, rr = h[small], k[small], r[small]
        asr = np.arcsin(rr)
        sn = np.sin(asr[:, None] * 0.5 * (xg[None, :] + 1.0))
        e = np.exp((sn * (hh * kk)[:, None] - 0.5 * (hh * hh + kk * kk)[:, None]) / (1.0 - sn * sn))
        out[small] = (e @ wg) * asr / (4.0 * np.pi) + ndtr(-hh) * ndtr(-kk)
    big = ~small
    if np.any(big):
        out[big] = _bvn_near_one(h[big], k[big], r[big], xg, wg)
    return out


def _bvn_near_one(
    h: np.ndarray, k: np.ndarray, r: np.ndarray, xg: np.ndarray, wg: np.ndarray
) -> np.ndarray:
    """:func:`_bvn_upper` for |r| >= 0.925 (Genz's expansion about |r| = 1)."""
    k = np.where(r < 0, -k, k)
    hk = h * k
    as_ = (1.0 - r) * (1.0 + r)
    bvn = np.zeros(h.shape)
    inner = as_ > 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        a = np.sqrt(as_)
        bs = (h - k) ** 2
        c = (4.0 - hk) / 8.0
        d = (12.0 - hk) / 16.0
        asr = -(bs / np.where(inner, as_, 1.0) + hk) / 2.0
        t1 = np.where(
            asr > -100,
            a * np.exp(asr) * (1 - c * (bs - as_) * (1 - d * bs / 5) / 3 + c * d * as_ * as_ / 5),
            0.0,
        )
        b = np.sqrt(bs)
        sp = SQRT2PI * ndtr(-b / np.where(inner, a, 1.0))
        t2 = np.where(
            hk > -100, np.exp(-hk / 2) * sp * b * (1 - c * bs * (1 - d * bs / 5) / 3), 0.0
        )
        half = a / 2.0
        xs = (half[:, None] * (xg[None, :] + 1.0)) ** 2
        rs = np.sqrt(1.0 - xs)
        asr2 = -(bs[:, None] / np.where(xs > 0, xs, 1.0) + hk[:, None]) / 2.0
        ep = np.exp(-hk[:, None] * (1.0 - rs) / (2.0 * (1.0 + rs))) / rs
        spx = 1.0 + c[:, None] * xs * (1.0 + d[:, None] * xs)
        terms = np.where(asr2 > -100, np.exp(asr2) * (ep - spx), 0.0)
        t3 = half * (terms @ wg)
        bvn = np.where(inner, -(t1 - t2 + t3) / (2.0 * np.pi), 0.0)
    return np.where(
        r > 0, bvn + ndtr(-np.maximum(h, k)), -bvn + np.maximum(0.0, ndtr(-h) - ndtr(-k))
    )


def _gauss_points(
    lo: float, hi: float, c: np.ndarray, s: np.ndarray, width: np.ndarray, reach: float, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre points (``order`` per piece, pieces no wider than ``width``) of
    ``N(c, s^2)`` over ``[lo, hi]`` within ``reach`` sd: owner, point, weight (density x weight)."""
    a = np.maximum(lo, c - reach * s)
    b = np.minimum(hi, c + reach * s)
    count = np.where(b > a, np.maximum(np.ceil((b - a) / width), 1.0), 0).astype(np.intp)
    owner = np.repeat(np.arange(c.size), count)
    j = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    step = ((b - a) / np.maximum(count, 1))[owner]
    left = a[owner] + j * step
    xg, wg = rule_cell(order)
    x = (left[:, None] + step[:, None] * xg[None, :]).ravel()
    ow = np.repeat(owner, order)
    z = (x - c[ow]) / s[ow]
    w = (step[:, None] * wg[None, :]).ravel() * np.exp(-0.5 * z * z) / (SQRT2PI * s[ow])
    return ow, x, w

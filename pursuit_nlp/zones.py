"""Keep-out zones in NumPy: signed distances, the half-planes that keep a pursuer out, and
the grid nodes a zone hides.

A zone is a convex set ``Z`` (a disc or ball, a box, a convex polygon) with a ``margin``;
a position ``p`` keeps out of it when ``dist(p, Z) >= margin``.  That constraint is not
convex, so a window NLP keeps it by one linear row per pursuer, step and zone,
``a . p >= b``, made from a *reference* position ``q0`` that keeps out
(:func:`references`):

- ``q0`` outside ``Z``: with ``z`` the point of ``Z`` nearest ``q0``, ``a`` the unit vector
  from ``z`` to ``q0`` and ``b = a . z + margin``.  ``a`` is a normal of ``Z`` at ``z``, so
  ``a . x <= a . z`` on all of ``Z`` and ``a . x < b`` wherever ``dist(x, Z) < margin``:
  the half-plane holds only positions that keep out.  And ``a . q0 - b`` is exactly
  ``dist(q0, Z) - margin``: a reference that keeps out satisfies its own rows.
- ``q0`` inside ``Z`` (or on its boundary), where ``z = q0`` gives no direction: the face
  of ``Z`` (for a disc, the direction from its centre) with the largest signed distance.

The rows are sufficient, never unsafe: a position that satisfies them keeps out by at
least the margin; near a zone's far side they are stricter than the zone.
"""

from __future__ import annotations

import functools

import numpy as np

from .scenario import KeepOut, Region
from .values import frozen_array

__all__ = [
    "blind_nodes",
    "clearance_violation",
    "half_planes",
    "nearest_points",
    "references",
    "signed_distance",
]

#: A reference this close to a zone (relative to the zone's size) takes the face rule:
#: the direction from the nearest point is then numerically meaningless.
_EDGE = 1e-9
#: Tolerance with which a guessed position counts as keeping out (:func:`references`).
KEEP_TOL = 1e-9


@functools.lru_cache(maxsize=256)
def _faces(zone: KeepOut) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward normals ``(F, m)`` and offsets ``(F,)`` of a box's or polygon's faces:
    the zone is ``{x : normals @ x <= offsets}``."""
    if zone.shape == "box":
        lo, hi = zone.points
        eye = np.eye(lo.size)
        normal, offset = np.concatenate([eye, -eye]), np.concatenate([hi, -lo])
    else:
        v = zone.points  # counter-clockwise
        edge = np.roll(v, -1, axis=0) - v
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        offset = np.einsum("fm,fm->f", normal, v)
    return frozen_array(normal), frozen_array(offset)  # (kept per zone: read-only)


def nearest_points(zone: KeepOut, points: np.ndarray) -> np.ndarray:
    """The point of the zone (its margin not included) nearest each of ``points`` ``(..., m)``
    (the point itself when it lies inside)."""
    p = np.asarray(points, dtype=float)
    if zone.shape == "disc":
        c = zone.points[0]
        gap = p - c
        norm = np.linalg.norm(gap, axis=-1, keepdims=True)
        scale = np.minimum(1.0, zone.radius / np.maximum(norm, 1e-300))
        return c + gap * scale
    if zone.shape == "box":
        return np.clip(p, zone.points[0], zone.points[1])
    v = zone.points
    w = np.roll(v, -1, axis=0)
    edge = w - v
    t = np.einsum("...fm,fm->...f", p[..., None, :] - v, edge) / np.einsum("fm,fm->f", edge, edge)
    on_edge = v + np.clip(t, 0.0, 1.0)[..., None] * edge  # (..., F, m)
    d2 = np.sum((p[..., None, :] - on_edge) ** 2, axis=-1)
    best = np.take_along_axis(on_edge, np.argmin(d2, axis=-1)[..., None, None], axis=-2)[..., 0, :]
    normal, offset = _faces(zone)
    inside = np.all(p @ normal.T <= offset, axis=-1)
    return np.where(inside[..., None], p, best)


def signed_distance(zone: KeepOut, points: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` ``(..., m)`` to the zone (its margin not included);
    inside, minus the depth (the distance to its boundary)."""
    p = np.asarray(points, dtype=float)
    if zone.shape == "disc":
        return np.linalg.norm(p - zone.points[0], axis=-1) - zone.radius
    outside = np.linalg.norm(p - nearest_points(zone, p), axis=-1)
    normal, offset = _faces(zone)
    depth = np.max(p @ normal.T - offset, axis=-1)
    return np.where(outside > 0.0, outside, np.minimum(depth, 0.0))


def clearance_violation(zones: tuple[KeepOut, ...], points: np.ndarray) -> float:
    """How far any of ``points`` ``(..., m)`` comes inside a zone grown by its margin
    (``max(margin - signed distance, 0)``, the largest; 0 when every point keeps out)."""
    worst = 0.0
    for zone in zones:
        gap = zone.margin - signed_distance(zone, points)
        worst = max(worst, float(np.max(gap, initial=0.0)))
    return worst


def half_planes(zones: tuple[KeepOut, ...], refs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``a . p >= b`` that keep a position out of every zone, made at the reference
    positions ``refs`` ``(..., m)``: ``a (..., Z, m)`` (unit vectors) and ``b (..., Z)``."""
    q = np.asarray(refs, dtype=float)
    A = np.empty((*q.shape[:-1], len(zones), q.shape[-1]))
    b = np.empty((*q.shape[:-1], len(zones)))
    for k, zone in enumerate(zones):
        z = nearest_points(zone, q)
        gap = q - z
        dist = np.linalg.norm(gap, axis=-1)
        size = _EDGE * max(1.0, float(np.max(np.abs(zone.points))), zone.radius)
        if zone.shape == "disc":
            c = zone.points[0]
            radial = q - c
            norm = np.linalg.norm(radial, axis=-1, keepdims=True)
            first = np.zeros(q.shape[-1])
            first[0] = 1.0  # the centre itself: any direction serves
            a_in = np.where(norm > 0.0, radial / np.maximum(norm, 1e-300), first)
            b_in = a_in @ c + zone.radius
        else:
            normal, offset = _faces(zone)
            face = np.argmax(q @ normal.T - offset, axis=-1)
            a_in, b_in = normal[face], offset[face]
        out = dist > size
        a = np.where(out[..., None], gap / np.maximum(dist, 1e-300)[..., None], a_in)
        A[..., k, :] = a
        b[..., k] = np.where(out, np.einsum("...m,...m->...", a, z), b_in) + zone.margin
    return A, b


def references(zones: tuple[KeepOut, ...], guess: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Reference positions ``(L, n, m)`` of a window's half-planes: each step's guessed
    position ``guess (L, n, m)`` where it keeps out of every zone, else the reference of
    the step before (``current (n, m)``, where the pursuers are, before the first).

    Every reference keeps out, so every step's rows hold a point that does; a guess that
    keeps out satisfies its rows (a plan moved on a step, or standing still, stays feasible).
    """
    refs = np.array(guess, dtype=float)
    prev = np.asarray(current, dtype=float)
    for t in range(refs.shape[0]):
        bad = np.zeros(refs.shape[1], dtype=bool)
        for zone in zones:
            bad |= signed_distance(zone, refs[t]) < zone.margin - KEEP_TOL
        refs[t, bad] = prev[bad]
        prev = refs[t]
    return refs


def blind_nodes(region: Region, nodes: np.ndarray) -> np.ndarray | None:
    """Which grid ``nodes`` ``(K, m)`` lie inside (or on) a zone with ``blocks_view``: the
    nodes no sensor sees, whose coverage weight is zero; None when no zone blocks the view."""
    blocking = [z for z in region.keep_out if z.blocks_view]
    if not blocking:
        return None
    hidden = np.zeros(len(nodes), dtype=bool)
    for zone in blocking:
        hidden |= signed_distance(zone, nodes) <= 0.0
    return hidden

"""The region's ``keep_out`` list in a scenario file: each zone read and checked, every
error naming its field's path (``region.keep_out[1].box.upper[0]``).

A zone is one of ``disc: {center, radius}`` (a ball in 3-D), ``box: {lower, upper}`` or
``polygon: [[x, y], ...]`` (convex, 2-D only, its vertices in any order, kept
counter-clockwise), with an optional ``margin`` (extra clearance, default 0) and
``blocks_view`` (default false: the cells inside still count for coverage).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .exceptions import ScenarioError
from .fields import kind, mapping, matrix, number, vector
from .scenario import ZONE_SHAPES, KeepOut
from .values import frozen_array

__all__ = ["keep_out_section"]

#: Relative tolerance of the convexity check: a turn smaller than this (three vertices on
#: a line, a repeated vertex) is refused, since that edge would have no direction.
_TURN_TOL = 1e-9


def keep_out_section(data: Any, m: int) -> tuple[KeepOut, ...]:
    """The ``region.keep_out`` list for a region of dimension ``m`` (absent or null: none)."""
    if data is None:
        return ()
    if not isinstance(data, list):
        raise ScenarioError("region.keep_out", f"must be a list of zones, not {kind(data)}")
    return tuple(_zone(item, f"region.keep_out[{i}]", m) for i, item in enumerate(data))


def _zone(data: Any, path: str, m: int) -> KeepOut:
    data = mapping(data, path, (), (*ZONE_SHAPES, "margin", "blocks_view"))
    given = [s for s in ZONE_SHAPES if s in data]
    if len(given) != 1:
        what = "none" if not given else " and ".join(given)
        raise ScenarioError(path, f"must give exactly one of disc, box or polygon, not {what}")
    shape = given[0]
    margin = number(data.get("margin", 0.0), f"{path}.margin")
    if margin < 0:
        raise ScenarioError(f"{path}.margin", f"must be at least 0, not {margin:g}")
    blocks = data.get("blocks_view", False)
    if not isinstance(blocks, bool):
        raise ScenarioError(f"{path}.blocks_view", f"must be true or false, not {kind(blocks)}")
    where = f"{path}.{shape}"
    radius = 0.0
    if shape == "disc":
        disc = mapping(data["disc"], where, ("center", "radius"), ())
        centre = vector(disc["center"], f"{where}.center", m, "the region's dimension")
        radius = number(disc["radius"], f"{where}.radius")
        if radius < 0:
            raise ScenarioError(f"{where}.radius", f"must be at least 0, not {radius:g}")
        points = frozen_array(centre[None])
    elif shape == "box":
        box = mapping(data["box"], where, ("lower", "upper"), ())
        lo = vector(box["lower"], f"{where}.lower", m, "the region's dimension")
        hi = vector(box["upper"], f"{where}.upper", m, "the region's dimension")
        bad = np.flatnonzero(hi <= lo)
        if bad.size:
            i = int(bad[0])
            raise ScenarioError(
                f"{where}.upper[{i}]",
                f"must exceed {where}.lower[{i}] ({hi[i]:g} <= {lo[i]:g})",
            )
        points = frozen_array(np.stack([lo, hi]))
    else:
        points = _polygon(data["polygon"], where, m)
    return KeepOut(shape, points, radius, margin, blocks)


def _polygon(data: Any, path: str, m: int) -> np.ndarray:
    """A convex polygon's vertices, counter-clockwise (they may be given in any order: they
    are sorted by their angle about their centroid, which lies inside a convex polygon)."""
    if m != 2:
        raise ScenarioError(path, f"is for 2-D regions only (this one has dimension {m})")
    if not isinstance(data, list) or len(data) < 3:
        got = f"{len(data)} vertices" if isinstance(data, list) else kind(data)
        raise ScenarioError(path, f"must be a list of at least 3 vertices [x, y], not {got}")
    v = np.array(matrix(data, path, (None, 2), "a vertex is [x, y]"))
    gap = v - v.mean(axis=0)
    v = v[np.argsort(np.arctan2(gap[:, 1], gap[:, 0]), kind="stable")]
    edge, turn = _turns(v)
    scale = float(np.max(np.sum(edge * edge, axis=1)))
    flat = np.flatnonzero(turn <= _TURN_TOL * scale)
    if flat.size:
        k = int(flat[0])
        i = (k + 1) % len(v)
        line = abs(turn[k]) <= _TURN_TOL * scale
        why = "three vertices on a line (or one repeated)" if line else "a dent"
        raise ScenarioError(path, f"must be a convex polygon: {why} at the vertex {_shown(v[i])}")
    return frozen_array(v)


def _turns(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A polygon's edges (``v[i] -> v[i + 1]``) and the turn at the end of each (the cross
    product of it and the next edge: positive for a left turn)."""
    edge = np.roll(v, -1, axis=0) - v
    nxt = np.roll(edge, -1, axis=0)
    return edge, edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]


def _shown(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:g}" for x in p) + "]"

"""Ways home around the keep-out zones: a certificate that a pursuer can still be home on
time, and the step that keeps it.

The boxes of :mod:`pursuit_nlp.homes` are exact without zones: each axis moves on its own,
so a position is within reach of home in ``k`` steps exactly when it lies in the box
``home - k [lo, hi]`` (widened by the tolerance).  A zone in the way breaks that: the box
still holds every position from which home can be reached (the box is necessary), but a
position in it may need a detour the remaining steps do not allow.  A planner that only
keeps to the boxes can then walk a pursuer into a corner behind a zone, from which every
step home is blocked.

What is kept instead is a path home.  Through each homed pursuer's start lies a lattice
of spacing ``h`` per axis, the largest move a step can make both ways along it
(``min(-lo, hi)``); its nodes in Q and clear of every zone (with its margin) are the places
a pursuer may pass.  A breadth-first search over the moves of one lattice step (any axis,
either way, several axes at once) gives each node the steps of its shortest path home:
0 for a node within the tolerance of home, 1 for one whose one-step box reaches a clear
point within it (the last step need not end on the lattice).  Counted from the start,
that is the boxes' count when nothing is in the way and each axis moves as far both ways.  A position ``p`` is
**certified** for ``k`` steps when it is home, or reaches home's tolerance in one step, or
some node in its one-step box ``p + [lo, hi]`` has a path of at most ``k - 1`` steps: that
node, then the path, is a plan home that keeps out of the zones at every step.  From a
certified position the step to its best node (:meth:`~HomePaths.step_home`) is certified
one step later.  The certificate is sufficient, not necessary (off the lattice a position
can lose up to a step), so a start it cannot certify is refused when the scenario is
read, with the steps the lattice needs.

Several pursuers: :meth:`~HomePaths.joint_plan` finds paths for all of them at once, apart
at every step (a search in space and time, one pursuer after another), and the planner
applies a step only if a joint plan exists from where it leads (:mod:`pursuit_nlp.fallbacks`).

"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from .zones import signed_distance

__all__ = ["HomePaths"]


class HomePaths:
    """The lattice paths home of pursuers around keep-out zones.

    Parameters
    ----------
    homes, tolerances
        ``(h, m)`` and ``(h,)``: each homed pursuer's home and tolerance.
    lo, hi
        ``(h, m)``: each one's box of one step's displacements.
    region
        The scenario's region with its zones.
    """

    def __init__(
        self,
        homes: np.ndarray,
        tolerances: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        region: object,
        anchors: np.ndarray | None = None,
    ) -> None:
        self.home, self.tolerance, self.lo, self.hi = homes, tolerances, lo, hi
        # each lattice passes through its pursuer's start: counted from there, the steps home
        # are the boxes' own when nothing is in the way
        self.anchor = homes if anchors is None else anchors
        self.spacing = np.minimum(-lo, hi)  # (h, m): a lattice step is a move both ways
        self.region = region
        self._first: list[np.ndarray] = []  # lattice index of each node's first axis
        self._dist: list[np.ndarray] = []
        self._nodes_of: list[np.ndarray] = []  # each lattice's node positions (..., m)
        self._landings: list[np.ndarray] = []  # and where each lands in one step (or NaN)
        for j in range(homes.shape[0]):
            first, dist = self._search(j)
            self._first.append(first)
            self._dist.append(dist)

    def _search(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """The lattice of pursuer ``j``'s home (its lowest index per axis) and each node's
        steps home (``inf``: none, or not a node a pursuer may be at)."""
        anchor, h = self.anchor[j], self.spacing[j]
        lower, upper = self.region.lower, self.region.upper  # type: ignore[attr-defined]
        moves = h > 0
        first = np.where(moves, -np.floor((anchor - lower) / np.where(moves, h, 1.0) + 1e-9), 0)
        last = np.where(moves, np.floor((upper - anchor) / np.where(moves, h, 1.0) + 1e-9), 0)
        axes = [np.arange(a, b + 1) for a, b in zip(first, last, strict=True)]
        grids = np.meshgrid(*axes, indexing="ij")
        nodes = anchor + np.stack(grids, axis=-1) * h  # (..., m)
        free = np.ones(nodes.shape[:-1], dtype=bool)
        for zone in self.region.keep_out:  # type: ignore[attr-defined]
            free &= signed_distance(zone, nodes) >= zone.margin
        dist = np.full(free.shape, np.inf)
        # home: the nodes within its tolerance; then those one step from a clear point there
        # (the last step need not end on the lattice)
        reached = free & np.all(np.abs(nodes - self.home[j]) <= self.tolerance[j] + 1e-12, axis=-1)
        landings = self._landing(j, nodes)
        self._nodes_of.append(nodes)
        self._landings.append(landings)
        lands = free & ~np.isnan(landings[..., 0])
        frontier, k = reached.copy(), 0
        dist[reached] = 0.0
        ball = np.ones((3,) * free.ndim, dtype=bool)
        while frontier.any() or k == 0:
            k += 1
            frontier = ndimage.binary_dilation(frontier, ball) & free & ~reached
            if k == 1:
                frontier |= lands & ~reached
            reached |= frontier
            dist[frontier] = k
        return first, dist

    def _landing(self, j: int, p: np.ndarray) -> np.ndarray:
        """Positions ``(..., m)`` within the tolerance of pursuer ``j``'s home that one step
        from ``p`` ``(..., m)`` reaches, nearest home, in Q and clear of the zones; NaN where
        there is none."""
        home, tol = self.home[j], self.tolerance[j]
        lo = np.maximum(home - tol, p + self.lo[j])
        hi = np.minimum(home + tol, p + self.hi[j])
        q = np.clip(home, lo, hi)
        ok = np.all(lo <= hi + 1e-12, axis=-1)
        if not ok.any():  # (the common case far from home: no zone to look at)
            return np.full(q.shape, np.nan)
        for zone in self.region.keep_out:  # type: ignore[attr-defined]
            ok &= signed_distance(zone, q) >= zone.margin
        ok &= np.all((q >= self.region.lower) & (q <= self.region.upper), axis=-1)  # type: ignore[attr-defined]
        return np.where(ok[..., None], q, np.nan)

    def direct(self, j: int, p: np.ndarray, limit: int) -> np.ndarray | None:
        """Positions ``(k + 1, m)`` of pursuer ``j`` going straight from ``p`` (row 0) to the
        nearest point within the tolerance of home, as fast as each axis goes (``k`` is then
        the boxes' count), when that takes at most ``limit`` steps and keeps in Q and clear of
        every zone; else None."""
        home, tol, lo, hi = self.home[j], self.tolerance[j], self.lo[j], self.hi[j]
        gap = np.clip(p, home - tol, home + tol) - p  # to the nearest point within tolerance
        rate = np.where(gap > 0, hi, -lo)  # each axis at its fastest that way
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(gap == 0, 0.0, np.ceil(np.abs(gap) / rate - 1e-9))
        steps = int(need.max(initial=0.0)) if np.all(np.isfinite(need)) else limit + 1
        if steps > max(limit, 0):
            return None
        k = np.arange(steps + 1)[:, None]
        path = p + np.clip(gap, k * lo, k * hi)  # (the nearest point stays the same on the way)
        lower, upper = self.region.lower, self.region.upper  # type: ignore[attr-defined]
        if np.any(path < lower - 1e-12) or np.any(path > upper + 1e-12):
            return None
        for zone in self.region.keep_out:  # type: ignore[attr-defined]
            if np.any(signed_distance(zone, path[1:]) < zone.margin):
                return None
        return path

    def steps_home(self, j: int, p: np.ndarray) -> float:
        """The steps of pursuer ``j``'s certified plan home from position ``p``: 0 when it
        is home, the boxes' count when the straight way is clear (:meth:`direct`), else the
        lattice's (``inf`` when it has none)."""
        home, tol = self.home[j], self.tolerance[j]
        if np.all(np.abs(p - home) <= tol + 1e-12):
            return 0.0
        if not np.isnan(self._landing(j, p)[0]):
            return 1.0
        window = self._window(j, p)
        lattice = (
            math.inf if window is None else 1.0 + float(self._dist[j][window].min(initial=np.inf))
        )
        cap = int(lattice) if math.isfinite(lattice) else sum(self._dist[j].shape)
        straight = self.direct(j, p, cap)
        return lattice if straight is None else min(lattice, float(len(straight) - 1))

    def _window(self, j: int, p: np.ndarray, reach: int = 1) -> tuple[slice, ...] | None:
        """The lattice nodes in ``p``'s box of ``reach`` steps, as slices of the search's arrays."""
        h, home, first = self.spacing[j], self.anchor[j], self._first[j]
        shape = self._dist[j].shape
        out = []
        for a in range(p.size):
            low, high = reach * self.lo[j, a], reach * self.hi[j, a]
            if h[a] > 0:
                lo = math.ceil((p[a] + low - home[a]) / h[a] - 1e-9) - first[a]
                hi = math.floor((p[a] + high - home[a]) / h[a] + 1e-9) - first[a]
            else:  # an axis the lattice cannot move along: the node must be on its line
                on = low - 1e-12 <= home[a] - p[a] <= high + 1e-12
                lo, hi = (0, 0) if on else (1, 0)
            lo, hi = max(int(lo), 0), min(int(hi), shape[a] - 1)
            if hi < lo:
                return None
            out.append(slice(lo, hi + 1))
        return tuple(out)

    def certified(self, j: int, p: np.ndarray, left: int) -> bool:
        """Whether pursuer ``j`` at ``p`` has a plan home in ``left`` steps."""
        return self.steps_home(j, p) <= max(left, 0)

    def step_home(self, j: int, p: np.ndarray) -> np.ndarray:
        """The next position of pursuer ``j``'s plan home from ``p``: ``p`` itself when it
        is home, else the node of its one-step box nearest home by the lattice."""
        steps = self.steps_home(j, p)
        if steps == 0.0:
            return p.copy()
        land = self._landing(j, p)
        if not np.isnan(land[0]):
            return land
        straight = self.direct(j, p, int(steps)) if math.isfinite(steps) else None
        if straight is not None:
            return straight[1]
        window = self._window(j, p)
        if window is None:
            return p.copy()
        dist = self._dist[j][window]
        if not np.isfinite(dist.min(initial=np.inf)):
            return p.copy()
        best = np.unravel_index(int(np.argmin(dist)), dist.shape)
        index = np.array([s.start + b for s, b in zip(window, best, strict=True)])
        return self.anchor[j] + (index + self._first[j]) * self.spacing[j]

    def waypoint(self, j: int, p: np.ndarray, want: np.ndarray, left: int) -> np.ndarray | None:
        """A node for pursuer ``j``'s next position to stay within one step of: of those two
        steps from ``p`` with a path of at most ``left - 1`` steps, the nearest to ``want``
        (None: none).  Every position in the box ``node - [lo, hi]`` is certified for
        ``left`` steps, and the box meets ``p``'s one-step box: a bound a planner can keep."""
        window = self._window(j, p, reach=2)
        if window is None:
            return None
        dist = self._dist[j][window]
        ok = dist <= left - 1
        if not ok.any():
            return None
        index = np.stack(np.nonzero(ok), axis=-1) + [s.start for s in window]
        nodes = self.anchor[j] + (index + self._first[j]) * self.spacing[j]
        return nodes[int(np.argmin(np.linalg.norm(nodes - want, axis=1)))]

    def _nodes(self, j: int) -> np.ndarray:
        """The positions ``(..., m)`` of pursuer ``j``'s lattice nodes."""
        return self._nodes_of[j]

    def timed_path(
        self,
        j: int,
        p: np.ndarray,
        left: int,
        horizon: int,
        others: list[np.ndarray],
        radius: float,
    ) -> np.ndarray | None:
        """Positions ``(horizon + 1, m)`` of pursuer ``j`` from ``p`` (row 0) that are home by
        step ``left`` and stay there to ``horizon``, each at least ``radius`` from the
        positions ``(horizon + 1, m)`` of every path in ``others`` at the same step, or None
        when the lattice has no such path (a breadth-first search in space and time)."""
        home, tol = self.home[j], self.tolerance[j]

        def free_at(t: int, x: np.ndarray) -> np.ndarray:
            ok = np.ones(x.shape[:-1], dtype=bool)
            for o in others:
                ok &= np.linalg.norm(x - o[t], axis=-1) >= radius + 1e-9
            return ok

        def stays(x: np.ndarray, t: int) -> bool:  # x free of the others from step t on
            return all(free_at(k, x) for k in range(t, horizon + 1))

        if np.all(np.abs(p - home) <= tol + 1e-12):  # home already: it stays
            path = np.repeat(p[None], horizon + 1, axis=0)
            return path if stays(p, 1) else None
        straight = self.direct(j, p, left)  # the straight way, when clear of the others too
        if straight is not None:
            path = np.concatenate(
                [straight, np.repeat(straight[-1:], horizon + 1 - len(straight), 0)]
            )
            if all(free_at(t, path[t]) for t in range(1, horizon + 1)):
                return path
        land = self._landing(j, p)
        if left >= 1 and not np.isnan(land[0]) and stays(land, 1):  # home in one step
            return np.concatenate([p[None], np.repeat(land[None], horizon, axis=0)])
        window = self._window(j, p)
        if window is None or left < 1:
            return None
        return self._lattice_path(j, p, window, left, horizon, free_at, stays)

    def _lattice_path(self, j, p, window, left, horizon, free_at, stays):  # type: ignore[no-untyped-def]
        """:meth:`timed_path` on the lattice: the reachable nodes step by step (each layer
        grown by one move, less what the others occupy then), until one is within the
        tolerance of home and can stay, or one step from a point there that can; then back
        through the layers."""
        nodes, landings = self._nodes(j), self._landings[j]
        free = np.isfinite(self._dist[j])
        homes = self._dist[j] == 0  # the nodes within the tolerance of home
        start = np.zeros_like(free)
        start[window] = True
        layers = [start & free & free_at(1, nodes)]
        ball = np.ones((3,) * free.ndim, dtype=bool)
        arrive, at, end, landed = None, None, None, False
        for t in range(1, left + 1):
            there = next(
                (q for q in np.argwhere(layers[-1] & homes) if stays(nodes[tuple(q)], t)), None
            )
            if there is not None:
                arrive, at, end = t, there, nodes[tuple(there)]
                break
            if t < left:  # or from a node, one step into the tolerance of home
                near = np.argwhere(layers[-1] & ~np.isnan(landings[..., 0]))
                hit = next((q for q in near if stays(landings[tuple(q)], t + 1)), None)
                if hit is not None:
                    arrive, at, end, landed = t + 1, hit, landings[tuple(hit)], True
                    break
            if t < left:
                layers.append(
                    ndimage.binary_dilation(layers[-1], ball) & free & free_at(t + 1, nodes)
                )
        if arrive is None:
            return None
        path = np.empty((horizon + 1, p.size))
        path[0] = p
        path[arrive:] = end
        if landed:  # the last lattice node, a step before
            path[arrive - 1] = nodes[tuple(at)]
            arrive -= 1
        for t in range(arrive - 1, 0, -1):  # back from home through the layers
            lo = np.maximum(at - 1, 0)
            box = tuple(
                slice(a, b) for a, b in zip(lo, np.minimum(at + 2, free.shape), strict=True)
            )
            at = np.argwhere(layers[t - 1][box])[0] + lo
            path[t] = nodes[tuple(at)]
        return path

    def joint_plan(
        self,
        positions: np.ndarray,
        who: np.ndarray,
        left: np.ndarray,
        radius: float,
    ) -> np.ndarray | None:
        """Paths ``(H + 1, n, m)`` home for the pursuers ``who`` (the ``j``-th of this object's
        homes each) from ``positions`` ``(n, m)``, ``left`` steps each, that keep ``radius``
        from each other and from the other pursuers where they are; None when this search
        finds none.  The pursuers are planned in turn, each around the paths already planned
        (prioritised planning: a plan found is a plan, but a plan may exist that it does not
        find): the one with the least time to spare first, else those already home first
        (they stay, and the others go round them), else the most time to spare first."""
        left = np.maximum(left, 0)  # past return_by: home, and staying
        horizon = int(left.max(initial=0))
        spare = np.array([left[j] - self.steps_home(j, positions[i]) for j, i in enumerate(who)])
        if spare.size and spare.min() < 0:
            return None
        first = np.argsort(spare, kind="stable")
        home = np.array([self.steps_home(j, positions[i]) == 0 for j, i in enumerate(who)])
        orders = [first, np.r_[first[home[first]], first[~home[first]]], first[::-1]]
        tried: set[tuple[int, ...]] = set()
        for order in orders:
            if tuple(order) in tried:
                continue
            tried.add(tuple(order))
            plan = self._planned_in(order, positions, who, left, horizon, radius)
            if plan is not None:
                return plan
        return None

    def _planned_in(
        self,
        order: np.ndarray,
        positions: np.ndarray,
        who: np.ndarray,
        left: np.ndarray,
        horizon: int,
        radius: float,
    ) -> np.ndarray | None:
        """The joint plan of :meth:`joint_plan` with the homed pursuers planned in ``order``."""
        n = positions.shape[0]
        out = np.repeat(np.asarray(positions, dtype=float)[None], horizon + 1, axis=0)
        homed = set(int(i) for i in who)
        others = [out[:, i] for i in range(n) if i not in homed]
        for j in order:
            i = int(who[j])
            path = self.timed_path(int(j), positions[i], int(left[j]), horizon, others, radius)
            if path is None:
                return None
            out[:, i] = path
            others.append(path)
        return out

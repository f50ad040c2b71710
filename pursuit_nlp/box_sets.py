"""Braking inside boxes: the safe set of the one-step planner, as linear rows computed once.

For a model whose independent parts (:func:`~pursuit_nlp.linear_models.components`) each move one
position axis with at most two observable states (single and double integrators, with or
without drag, in 1 to 3 dimensions), the set

    ``P = {(s, l, u) : s can be brought to rest within N_b steps with C s_k in [l, u]}``

(boxes ``[l, u]`` inside Q) is, per part, a polytope of dimension 3 or 4: a projection of
the braking LP's feasible set, convex in ``(s, l, u)`` jointly.  It is found once by facet
discovery with an LP oracle (beneath-beyond: the hull of support points, each facet
confirmed by one LP or refined by the point it missed; :func:`polytope`) and kept as rows
``Gs s + Gl l + Gu u <= g``: the hull of LP solutions, inside ``P`` up to the LP's
tolerance, and within ``1e-7`` of it.  ``P`` is that of U shrunk a little
(:func:`~pursuit_nlp.braking.held_inputs`), so that the tolerance never carries a state out
of the true set.

Why boxes: give every pursuer a box, every two boxes ``collision_radius`` apart along some
axis, and every pursuer a state in its box's set.  Then every pursuer can stop inside its
box, so the fleet can stop inside Q without any two pursuers closer than the radius, and
the rows are linear in ``s``: a cheap constraint for the planner's next state.  For a
fixed box the set is control invariant (braking plans move on a step), which keeps a
planner that stays inside it feasible forever.  :class:`BoxSet` evaluates the rows for
boxes, finds boxes for states (:meth:`BoxSet.boxes`), and picks the few rows a step can
reach (:meth:`BoxSet.screen`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .braking import LP, braking_lp, held_inputs
from .constraints import pairs
from .linear_models import LinearModel, components, observable_rows

__all__ = ["ROUND_OFF", "SHRINK", "BoxSet", "box_set", "polytope", "separated"]

#: The solver is handed the rows of boxes shrunk by up to this much (relative to Q's
#: largest side) and a step is accepted against the boxes themselves: the solver's own
#: tolerance then never carries a state out of the set.
SHRINK = 1e-6
#: How far past its rows a state still counts as inside, relative to their bounds: the
#: round-off of the step that led there (sqpmethod's steps land on a row to 1e-16).  The
#: rows lie inside the exact sets by far more (:data:`~pursuit_nlp.braking.INPUT_SHRINK`).
ROUND_OFF = 1e-12
#: Largest dimension of a part's lifted set that :func:`box_set` computes.
MAX_PART_DIM = 4


def polytope(
    oracle: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], dim: int, eps: float = 1e-7
) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(G, g)`` of a full-dimensional polytope known by its support function.

    ``oracle(directions (k, dim)) -> (h (k,), maximisers (k, dim))``.  Start from the hull
    of the maximisers in ``+-e_i`` and a few other directions; ask the oracle for every facet
    ``(a, b)`` of the hull: where ``h(a) > b + eps`` its maximiser is a new vertex, else the
    facet is one of the polytope's.  Raises ``ValueError`` when the points are degenerate (a
    set that is not full-dimensional) or the search does not end.
    """
    from scipy.spatial import ConvexHull, QhullError

    rng = np.random.default_rng(0)
    first = np.vstack([np.eye(dim), -np.eye(dim), rng.normal(size=(dim + 1, dim))])
    pts = list(oracle(first)[1])
    confirmed: set[bytes] = set()
    for _ in range(60):
        try:
            hull = ConvexHull(np.array(pts))
        except QhullError as exc:
            raise ValueError(f"degenerate safe set ({str(exc).splitlines()[0]})") from None
        eq = np.unique(np.round(hull.equations, 9), axis=0)
        todo = [row for row in eq if row.tobytes() not in confirmed]
        if not todo:
            return eq[:, :-1], -eq[:, -1]
        rows = np.array(todo)
        h, x = oracle(rows[:, :-1])
        new = h > -rows[:, -1] + eps * np.maximum(1.0, np.abs(rows[:, -1]))
        confirmed.update(row.tobytes() for row in rows[~new])
        pts += list(x[new])
    raise ValueError("the safe set's facets were not all found")


def _box_lp(model: LinearModel, N: int) -> tuple[LP, np.ndarray]:
    """The braking LP with a box ``[l, u]`` (new last variables) in place of Q, and the
    projection ``z -> (V s_0, l, u)``."""
    from scipy.sparse import csr_matrix, eye, hstack, kron, vstack

    lp = braking_lp(model, N)
    m, d = model.m, model.d
    n_pos = (N + 1) * m
    region = lp.A_ub[:n_pos]
    box = kron(np.ones((N + 1, 1)), eye(m))
    order = hstack([csr_matrix((m, lp.nz)), eye(m), -eye(m)])  # l <= u
    A_ub = vstack(
        [
            hstack([region, csr_matrix((n_pos, m)), -box]),
            hstack([-region, box, csr_matrix((n_pos, m))]),
            order,
        ]
    )
    A_eq = hstack([lp.A_eq, csr_matrix((lp.A_eq.shape[0], 2 * m))])
    bounds = np.vstack(
        [lp.bounds, np.c_[model.lower, model.upper], np.c_[model.lower, model.upper]]
    )
    big = LP(
        A_eq.tocsr(),
        lp.b_eq,
        A_ub.tocsr(),
        np.zeros(A_ub.shape[0]),
        bounds,
        d,
        lp.states,
        lp.inputs,
        lp.hold,
    )
    V = observable_rows(model.A, model.C)
    P = np.zeros((len(V) + 2 * m, big.nz))
    P[: len(V), :d] = V
    P[len(V) :, lp.nz :] = np.eye(2 * m)
    return big, P


def _part_rows(model: LinearModel, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lifted set of one part as rows ``(Gy_s, Gy_box, g)`` in ``(V s, l, u)``."""
    lp, P = _box_lp(model, N)
    dim = P.shape[0]

    def oracle(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = len(directions)
        res = lp.stacked(k).solve(-(directions @ P).ravel())
        if res.status != 0:
            raise ValueError(f"a support LP failed ({res.message})")
        y = res.x.reshape(k, lp.nz) @ P.T
        return np.einsum("ij,ij->i", directions, y), y

    G, g = polytope(oracle, dim)
    k = dim - 2 * model.m
    return G[:, :k] @ observable_rows(model.A, model.C), G[:, k:], g


@dataclass(frozen=True, eq=False)
class BoxSet:
    """The rows ``Gs s + Gl l + Gu u <= g`` of the whole model (every part's rows stacked)
    and the region's bounds."""

    Gs: np.ndarray  # (F, d)
    Gl: np.ndarray  # (F, m)
    Gu: np.ndarray  # (F, m)
    g: np.ndarray  # (F,)
    lower: np.ndarray
    upper: np.ndarray

    @property
    def margin(self) -> float:
        """How much :meth:`shrunk` shrinks a box on each side."""
        return SHRINK * max(1.0, float(np.max(self.upper - self.lower)))

    def rhs(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Right-hand sides ``(n, F)`` of the rows for boxes ``lo, hi`` ``(n, m)``."""
        return self.g - lo @ self.Gl.T - hi @ self.Gu.T

    def shrunk(self, S: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Right-hand sides for a solve from the states ``S``: each pursuer's box shrunk by up to
        :attr:`margin` on every side, as much as keeps its state ``S_i`` inside the smaller
        box's set.  That set is control invariant too, so the solve is feasible, and its
        answer, even with the solver's tolerance, stays inside the box's own set."""
        rhs = self.rhs(lo, hi)
        slack = rhs - S @ self.Gs.T
        shrink = (self.Gl - self.Gu).sum(axis=1)  # how each row tightens as the box shrinks
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(shrink > 1e-12, slack / shrink, np.inf).min(axis=1)
        delta = np.clip(room, 0.0, self.margin)
        return rhs - delta[:, None] * shrink

    def violated(self, S: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """The rows ``(n, F)`` that the states ``S`` ``(n, d)`` break, beyond round-off
        (:data:`ROUND_OFF`), with bounds ``rhs`` ``(n, F)``."""
        return S @ self.Gs.T - rhs > ROUND_OFF * np.maximum(1.0, np.abs(rhs))

    def inside(self, S: np.ndarray, rhs: np.ndarray) -> bool:
        """Whether every state of ``S`` ``(n, d)`` satisfies its rows ``rhs`` ``(n, F)``."""
        return not self.violated(S, rhs).any()

    def boxes(self, S: np.ndarray, gap: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Boxes ``(lo, hi)`` certifying the states ``S``, or None when none are found.

        The set is monotone in the box (braking inside a box is braking inside any larger
        one), so each pursuer's smallest box follows row by row in closed form, one axis at
        a time; each pair is split along the axis where those boxes leave the widest gap
        (at least ``gap``), in its middle.  The boxes found are then checked exactly
        (:meth:`certifies`).
        """
        n, m = S.shape[0], self.lower.size
        lq, hq = np.tile(self.lower, (n, 1)), np.tile(self.upper, (n, 1))
        slack = self.rhs(lq, hq) - S @ self.Gs.T
        (up_scale, up_off), (down_scale, down_off) = self._ratios
        up = (slack[:, :, None] * up_scale + up_off).min(axis=1)
        down = (slack[:, :, None] * down_scale + down_off).max(axis=1)
        low_end, high_end = np.minimum(hq, lq + up), np.maximum(lq, hq + down)
        lo, hi = lq.copy(), hq.copy()
        half = gap / 2 * (1 + 1e-9)  # the cut a hair wider than gap: no round-off below it
        for i, j in itertools.combinations(range(n), 2):
            gaps = np.r_[low_end[j] - high_end[i], low_end[i] - high_end[j]]
            k = int(np.argmax(gaps))
            if not gaps[k] >= gap:
                return None
            a, (below, above) = k % m, ((i, j) if k < m else (j, i))
            mid = (high_end[below, a] + low_end[above, a]) / 2
            hi[below, a] = min(hi[below, a], mid - half)
            lo[above, a] = max(lo[above, a], mid + half)
        return (lo, hi) if self.certifies(S, lo, hi, gap) else None

    def certifies(self, S: np.ndarray, lo: np.ndarray, hi: np.ndarray, gap: float) -> bool:
        """Whether the boxes certify ``S``: inside Q, ``gap`` apart, each state in its set."""
        if not (np.all(lo >= self.lower) and np.all(hi <= self.upper) and np.all(lo <= hi)):
            return False
        if not separated(lo, hi, gap):
            return False
        return self.inside(S, self.rhs(lo, hi))

    def screen(
        self,
        reach: tuple[np.ndarray, np.ndarray],
        rhs: np.ndarray,
        slots: int,
        forced: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ``slots`` rows per pursuer that its next state comes closest to violating.

        ``reach``: the next states' centre ``A s + B c`` ``(n, d)`` and the matrix ``B diag(h)``
        of the input box ``c +- h``, so that a row's worst value over U is
        ``G (A s + B c) + |G B diag(h)| 1 - rhs`` in closed form.  Rows no input can bring
        within ``1e-9`` of their bound cannot constrain this step and are left out (a row
        ``0 <= 1`` pads the slots); ``forced`` ``(n, F)`` marks rows to take first (rows a
        solve violated).  With as many slots as rows on the state (:attr:`state_rows`) every
        one of them is taken.  Returns the rows ``(n, slots, d)`` and their bounds
        ``(n, slots)``.
        """
        centre, spread = reach
        n, d = centre.shape
        G, b = np.zeros((n, slots, d)), np.ones((n, slots))
        if slots >= self.state_rows.size:
            k = self.state_rows.size
            G[:, :k], b[:, :k] = self.Gs[self.state_rows], rhs[:, self.state_rows]
            return G, b
        worst = centre @ self.Gs.T + np.abs(self.Gs @ spread).sum(axis=1) - rhs
        if forced is not None:
            worst = np.where(forced, np.inf, worst)
        order = np.argsort(-worst, axis=1)[:, :slots]
        for i in range(n):
            live = order[i][worst[i, order[i]] > -1e-9]
            G[i, : live.size], b[i, : live.size] = self.Gs[live], rhs[i, live]
        return G, b

    @cached_property
    def _ratios(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """``1 / Gl`` where a row limits raising ``l`` (``+inf`` elsewhere, by an offset), and
        ``1 / Gu`` where it limits lowering ``u`` (``-inf`` elsewhere): the ratios of
        :meth:`boxes` without divisions."""
        up, down = self.Gl > 1e-12, self.Gu < -1e-12
        with np.errstate(divide="ignore"):
            return (
                (np.where(up, 1.0 / self.Gl, 0.0), np.where(up, 0.0, np.inf)),
                (np.where(down, 1.0 / self.Gu, 0.0), np.where(down, 0.0, -np.inf)),
            )

    @cached_property
    def state_rows(self) -> np.ndarray:
        """The rows that involve the state (the others bound the box alone)."""
        return np.flatnonzero(np.abs(self.Gs).max(axis=1) > 0)


def separated(lo: np.ndarray, hi: np.ndarray, gap: float) -> bool:
    """Whether every two boxes are at least ``gap`` apart along some axis."""
    i, j = pairs(lo.shape[0])
    apart = (hi[i] + gap <= lo[j]) | (hi[j] + gap <= lo[i])
    return bool(np.all(apart.any(axis=1)))


def box_set(model: LinearModel, N: int) -> BoxSet | None:
    """The :class:`BoxSet` of a model with braking horizon ``N``, or None when the model
    does not split into parts of one position axis and at most two observable states, or a
    part's set cannot be computed (then the planner uses the braking tail instead)."""
    if N < 1:
        return None
    parts = [p for p in components(model.A, model.B, model.C) if p[2]]
    if not parts:
        return None
    rows, known = [], {}
    for states, inputs, axes in parts:
        part = model.part(states, inputs, axes)
        if len(axes) != 1 or len(observable_rows(part.A, part.C)) + 2 > MAX_PART_DIM:
            return None
        if part.key() not in known:  # (the axes of a square are one problem)
            try:
                known[part.key()] = _part_rows(held_inputs(part), N)
            except ValueError:
                return None
        Gs, Gb, g = known[part.key()]
        full = np.zeros((len(g), model.d + 2 * model.m))
        full[:, states] = Gs
        full[:, model.d + axes[0]] = Gb[:, 0]
        full[:, model.d + model.m + axes[0]] = Gb[:, 1]
        rows.append((full, g))
    G, g = np.vstack([r[0] for r in rows]), np.concatenate([r[1] for r in rows])
    d, m = model.d, model.m
    return BoxSet(G[:, :d], G[:, d : d + m], G[:, d + m :], g, model.lower, model.upper)

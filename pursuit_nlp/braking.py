"""Rest states and braking: which states of a linear pursuer can be stopped inside Q.

Model: ``s+ = A s + B u``, ``u`` in the box ``U = [u_lower, u_upper]``, position ``p = C s``
in the box ``Q = [lower, upper]``.

A *rest* pair ``(s, u_r)``: holding ``u_r`` keeps every later position equal to ``C s``.
Only the part of the state that positions can see matters, the row space ``V`` of the
observability matrix ``[C; CA; ...; CA^(d-1)]``; the condition is
``V ((A - I) s + B u_r) = 0``, for an observable ``(A, C)`` (a double integrator) plainly
``s = A s + B u_r`` (:func:`~pursuit_nlp.linear_models.rest_equations`).

``K_N``, the states that can be brought to rest within ``N`` steps with every position in
Q, grows with ``N`` (a rest state stays at rest) and is *control invariant*: from a state
of ``K_N`` the first step of its braking plan lands in ``K_(N-1)``, a subset of ``K_N``.
So a planner that only ever applies steps ending in ``K_N`` can go on forever: the next
step always has the braking plan moved on a step (the shift argument of model predictive
control).  Whether any rest state exists is decided by one LP, and it is the right test:
the states that can be kept in Q forever form a convex compact set (in observable
coordinates), and the map ``s -> (A s + B U)`` restricted to it has a fixed point by
Kakutani's theorem, a rest state.  No rest state in Q therefore means that no start
whatsoever can be kept in Q indefinitely.

:func:`braking_steps` gives the braking horizon ``N_b``: the smallest ``N`` with
``K_(N+1) = K_N`` (support functions in a few directions, to a relative ``1e-3``), per
independent part of the model (:func:`~pursuit_nlp.linear_models.components`); 0 when
every state with its position in Q can be held where it is (without any LP for a single
integrator with ``0`` in U).
The LPs are SciPy's HiGHS, imported when first needed.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from .linear_models import LinearModel, components, observable_rows, rest_equations

__all__ = [
    "HORIZON_CAP",
    "INPUT_SHRINK",
    "LP_TOL",
    "braking_lp",
    "braking_steps",
    "held_inputs",
    "holds_everywhere",
    "holds_in_region",
    "linprog",
    "rest_problem",
]

#: Feasibility tolerance the LPs are trusted to (HiGHS' own primal tolerance is 1e-7).
LP_TOL = 1e-7
#: Longest braking horizon computed (when ``K_N`` only converges asymptotically).
HORIZON_CAP = 60
#: A certificate's held input (after the braking tail, and in the braking sets of boxes)
#: is kept in U shrunk by this share of its width on every side (:func:`held_inputs`).
#: A state a hair past what the solvers were asked for (their tolerance, the sets'
#: rounding) then still brakes with inputs in U, and its held input lies strictly inside
#: U.  Without it a state on the edge of where an unstable model can be held
#: (``x+ = 1.3 x + 0.2 u`` at ``u = -2``) could be let past it, from where nothing holds it
#: and it drifts out of Q, ever faster.
INPUT_SHRINK = 1e-6


def linprog(c: np.ndarray, **kw: Any) -> Any:
    """SciPy's HiGHS LP, with non-finite data and solver errors reported as status 4."""
    from scipy.optimize import OptimizeResult
    from scipy.optimize import linprog as scipy_linprog

    data = [
        np.asarray(c),
        *(v.data if hasattr(v, "data") else v for k, v in kw.items() if k != "bounds"),
    ]
    if not all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in data):
        return OptimizeResult(status=4, x=None, fun=np.nan, message="non-finite LP data")
    try:
        with np.errstate(all="ignore"):
            return scipy_linprog(c, method="highs", **kw)
    except (ValueError, OverflowError) as exc:
        return OptimizeResult(status=4, x=None, fun=np.nan, message=str(exc))


@dataclass
class LP:
    """A linear program's data in SciPy's form, with where the states and inputs sit in ``z``."""

    A_eq: Any
    b_eq: np.ndarray
    A_ub: Any
    b_ub: np.ndarray
    bounds: np.ndarray  # (nz, 2)
    d: int
    states: slice
    inputs: slice
    hold: slice

    @property
    def nz(self) -> int:
        """Number of variables."""
        return int(self.bounds.shape[0])

    def solve(self, c: np.ndarray) -> Any:
        """``min c z`` over the LP (:func:`linprog`)."""
        kw = {"A_eq": self.A_eq, "b_eq": self.b_eq, "A_ub": self.A_ub, "b_ub": self.b_ub}
        return linprog(c, bounds=self.bounds, **kw)

    def stacked(self, copies: int) -> LP:
        """``copies`` independent copies of the LP in one (one SciPy call for many objectives)."""
        from scipy.sparse import block_diag

        return LP(
            block_diag([self.A_eq] * copies, format="csr"),
            np.tile(self.b_eq, copies),
            block_diag([self.A_ub] * copies, format="csr"),
            np.tile(self.b_ub, copies),
            np.tile(self.bounds, (copies, 1)),
            self.d,
            self.states,
            self.inputs,
            self.hold,
        )


def braking_lp(model: LinearModel, N: int) -> LP:
    """The LP whose feasible set, projected on ``s_0``, is ``K_N``.

    Variables ``z = [s_0 .. s_N, u_0 .. u_(N-1), u_r]`` (the states kept as variables, not
    eliminated: powers of an unstable ``A`` would make the LP ill-conditioned).  Rows: the
    dynamics, the rest equations ``E [s_N; u_r] = 0``, ``lower <= C s_k <= upper`` for
    ``k = 0 .. N``; ``u_k`` and ``u_r`` in U.
    """
    from scipy.sparse import csr_matrix, eye, hstack, kron, vstack

    d, r, m = model.d, model.r, model.m
    E = rest_equations(model.A, model.B, model.C)
    ns, nu = (N + 1) * d, N * r
    shift = eye(N, N + 1, k=1) if N else csr_matrix((0, N + 1))
    stay = eye(N, N + 1) if N else csr_matrix((0, N + 1))
    dynamics = hstack(
        [kron(shift, eye(d)) - kron(stay, model.A), -kron(eye(N), model.B), csr_matrix((N * d, r))]
    )
    last = csr_matrix(([1.0], ([0], [N])), shape=(1, N + 1))
    rest = hstack([kron(last, E[:, :d]), csr_matrix((E.shape[0], nu)), E[:, d:]])
    region = hstack([kron(eye(N + 1), model.C), csr_matrix(((N + 1) * m, nu + r))])
    bounds = np.vstack(
        [
            np.tile([-np.inf, np.inf], (ns, 1)),
            np.tile(np.c_[model.u_lower, model.u_upper], (N + 1, 1)),
        ]
    )
    return LP(
        vstack([dynamics, rest], format="csr"),
        np.zeros(N * d + E.shape[0]),
        vstack([region, -region], format="csr"),
        np.concatenate([np.tile(model.upper, N + 1), -np.tile(model.lower, N + 1)]),
        bounds,
        d,
        slice(0, ns),
        slice(ns, ns + nu),
        slice(ns + nu, ns + nu + r),
    )


def held_inputs(model: LinearModel) -> LinearModel:
    """The model with U shrunk by :data:`INPUT_SHRINK`, or itself when that one cannot rest
    anywhere in Q (a model that rests only with an input on U's edge: a double integrator
    with ``0 <= u <= 1``)."""
    inner = model.inner(INPUT_SHRINK)
    return inner if rest_problem(inner) is None else model


def rest_problem(model: LinearModel) -> str | None:
    """Why no state with its position in Q can be held at rest, or None when one can.

    One LP; when it is infeasible a second one gives the least drift per step that the
    inputs leave uncancelled, for the message.
    """
    lp = braking_lp(model, 0)
    res = lp.solve(np.zeros(lp.nz))
    if res.status == 0:
        return None
    if res.status == 4:
        return f"the braking analysis failed numerically ({res.message}); rescale the model"
    # minimise t with |E [s; u]| <= t: the same LP with its rest rows relaxed
    k = lp.A_eq.shape[0]
    from scipy.sparse import hstack, vstack

    E = lp.A_eq
    A_ub = vstack(
        [
            hstack([lp.A_ub, np.zeros((lp.A_ub.shape[0], 1))]),
            hstack([E, -np.ones((k, 1))]),
            hstack([-E, -np.ones((k, 1))]),
        ]
    )
    b_ub = np.concatenate([lp.b_ub, np.zeros(2 * k)])
    c = np.zeros(lp.nz + 1)
    c[-1] = 1.0
    drift = linprog(c, A_ub=A_ub.tocsr(), b_ub=b_ub, bounds=np.vstack([lp.bounds, [0.0, np.inf]]))
    least = f"{drift.fun:.3g}" if drift.status == 0 else "unknown"
    return (
        "no input in [u_lower, u_upper] holds any position of the region at rest "
        f"((A - I) s + B u = 0 has no solution there; the least drift per step is {least}), "
        "so no pursuer can be kept inside the region indefinitely"
    )


def _directions(V: np.ndarray) -> np.ndarray:
    """Test directions in the observable subspace: ``+-v_i`` and ``+-(v_i +- v_j)/sqrt 2``."""
    out = list(V)
    for i, j in itertools.combinations(range(len(V)), 2):
        out += [(V[i] + V[j]) / np.sqrt(2), (V[i] - V[j]) / np.sqrt(2)]
    return np.vstack([np.array(out), -np.array(out)])


def support(lp: LP, directions: np.ndarray) -> np.ndarray:
    """``max c^T s_0`` over the LP's ``K_N`` for every row ``c`` of ``directions`` (one LP).

    ``-inf`` where the set is empty (or the LP failed), ``inf`` where it is unbounded.
    """
    D = len(directions)
    big = lp.stacked(D)
    c = np.zeros((D, lp.nz))
    c[:, : lp.d] = -directions
    res = big.solve(c.ravel())
    if res.status == 3:
        return np.full(D, np.inf)
    if res.status != 0:
        return np.full(D, -np.inf)
    z = res.x.reshape(D, lp.nz)
    return np.einsum("ij,ij->i", directions, z[:, : lp.d])


def holds_everywhere(model: LinearModel) -> bool:
    """Whether every state can be held where it is: ``V (A - I) = 0`` and some ``u`` in U
    has ``V B u = 0`` (decided without an LP when ``0`` is in U)."""
    V = observable_rows(model.A, model.C)
    scale = max(1.0, float(np.abs(model.A).max(initial=0.0)))
    if np.abs(V @ (model.A - np.eye(model.d))).max(initial=0.0) > 1e-12 * scale:
        return False
    if np.all((model.u_lower <= 0.0) & (model.u_upper >= 0.0)):
        return True
    return _holdable(model, V, np.zeros(model.d))


def _holdable(model: LinearModel, V: np.ndarray, s: np.ndarray) -> bool:
    """Whether some ``u`` in U holds the state ``s`` where it is: ``V ((A - I) s + B u) = 0``."""
    res = linprog(
        np.zeros(model.r),
        A_eq=V @ model.B,
        b_eq=-V @ (model.A - np.eye(model.d)) @ s,
        bounds=np.c_[model.u_lower, model.u_upper],
    )
    return bool(res.status == 0)


def braking_steps(model: LinearModel, tol: float = 1e-3, cap: int = HORIZON_CAP) -> int:
    """The braking horizon ``N_b``: the smallest ``N`` with ``K_(N+1) = K_N`` (to ``tol``).

    Growth is measured by the support of ``K_N`` in the directions of :func:`_directions`,
    relative to the set's width in each, for each independent part (:func:`components`);
    ``N_b`` is the largest; 0 when every state can be held where it is (no LP when ``0`` is
    in U), or when the sets stop growing at once and every state in Q can be held
    (:func:`holds_in_region`).  ``cap`` bounds it when ``K_N`` only converges
    asymptotically: any ``N >= 1`` keeps the guarantee, a smaller one only restricts
    speeds.  Assumes a rest state exists (:func:`rest_problem`).
    """
    if holds_everywhere(model):
        return 0
    worst, seen = 0, set()
    for states, inputs, rows in components(model.A, model.B, model.C):
        part = model.part(states, inputs, rows)
        if rows and part.key() not in seen:  # (the axes of a square are one problem)
            seen.add(part.key())
            worst = max(worst, _part_steps(part, tol, cap))
    # sets that stop growing at once mean "nothing needed" only when all of Q can be held;
    # else (x+ = 2^31 x + u: a sliver of it) the windows need the constraints of 1 step
    return worst if worst > 0 or holds_in_region(model) else 1


def holds_in_region(model: LinearModel) -> bool:
    """Whether every state whose position is in Q can be held where it is, each by an input
    of its own: only when the positions fix the observable state, and then exactly when
    Q's corners can be (the states that can be held, ``V ((A - I) s + B u) = 0`` for some
    ``u`` in U, are a convex set); one LP per corner."""
    V = observable_rows(model.A, model.C)
    if len(V) != np.linalg.matrix_rank(model.C):
        return False  # (a state the positions do not fix, a velocity say, must be at rest)
    corners = itertools.product(*zip(model.lower, model.upper, strict=True))
    states = np.linalg.pinv(model.C)
    return all(_holdable(model, V, states @ np.asarray(c)) for c in corners)


def _part_steps(model: LinearModel, tol: float, cap: int) -> int:
    """:func:`braking_steps` of one independent part."""
    V = observable_rows(model.A, model.C)
    if len(V) == 0:
        # its position rows are nonzero but numerically blind (entries like 1e-300): no
        # position sees this part's states, as for a part with no position row at all
        return 0
    D = _directions(V)
    half = len(D) // 2
    prev = support(braking_lp(model, 0), D)
    for N in range(1, cap + 1):
        h = support(braking_lp(model, N), D)
        width = np.tile(h[:half] + h[half:], 2)
        scale = 1e-12 * max(1.0, float(np.abs(model.upper - model.lower).max()))
        with np.errstate(invalid="ignore"):
            growth = np.where(
                np.isfinite(h) & np.isfinite(prev), (h - prev) / np.maximum(width, scale), np.inf
            )
        if np.all(growth <= tol):
            return N - 1
        prev = h
    return cap

"""A pursuer's linear model and its structure: the arrays, what positions can see of the
state, the equations of rest, and the independent parts.

Model: ``s+ = A s + B u``, ``u`` in the box ``U = [u_lower, u_upper]``, position ``p = C s``
in the box ``Q = [lower, upper]``.  Only the part of the state that positions can see
matters: the row space ``V`` of the observability matrix ``[C; CA; ...; CA^(d-1)]``
(:func:`observable_rows`).  With box U and box Q a model splits into independent parts
(:func:`components`), a double integrator into one per axis.  The braking analysis on top
of this is :mod:`pursuit_nlp.braking`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

__all__ = ["LinearModel", "components", "observable_rows", "rest_equations"]


@dataclass(frozen=True, eq=False)
class LinearModel:
    """The arrays of one pursuer model (or one independent part of it) and its region."""

    A: np.ndarray
    B: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def of(cls, dynamics: Any, lower: np.ndarray, upper: np.ndarray) -> LinearModel:
        """The model of a :class:`~pursuit_nlp.scenario.PursuerDynamics` on ``[lower, upper]``."""
        arrays = (dynamics.A, dynamics.B, dynamics.u_lower, dynamics.u_upper, dynamics.C)
        return cls(*(np.asarray(a, dtype=float) for a in (*arrays, lower, upper)))

    @property
    def d(self) -> int:
        """State dimension."""
        return int(self.A.shape[0])

    @property
    def r(self) -> int:
        """Input dimension."""
        return int(self.B.shape[1])

    @property
    def m(self) -> int:
        """Position dimension."""
        return int(self.C.shape[0])

    def key(self) -> bytes:
        """The model's arrays as bytes (equal models, equal keys)."""
        arrays = (self.A, self.B, self.u_lower, self.u_upper, self.C, self.lower, self.upper)
        return b"|".join(np.ascontiguousarray(a).tobytes() + str(a.shape).encode() for a in arrays)

    def part(self, states: list[int], inputs: list[int], rows: list[int]) -> LinearModel:
        """The sub-model of some states, inputs and position rows (a :func:`components` part)."""
        return LinearModel(
            self.A[np.ix_(states, states)],
            self.B[np.ix_(states, inputs)],
            self.u_lower[inputs],
            self.u_upper[inputs],
            self.C[np.ix_(rows, states)],
            self.lower[rows],
            self.upper[rows],
        )

    def inner(self, share: float) -> LinearModel:
        """The model with U shrunk by ``share`` of its width on every side."""
        cut = share * (self.u_upper - self.u_lower)
        return replace(self, u_lower=self.u_lower + cut, u_upper=self.u_upper - cut)


def observable_rows(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Orthonormal rows ``V`` spanning the row space of ``[C; CA; ...; CA^(d-1)]``.

    Two states with the same ``V s`` give the same positions forever under the same inputs,
    so only ``V s`` matters to Q and to collisions.
    """
    blocks, M = [], C
    for _ in range(A.shape[0]):
        blocks.append(M)
        M = M @ A
    rows = np.vstack(blocks)
    # rows of unit length (the same row space), so that a large A's powers do not hide C's
    # own rows below the rank's tolerance (diag(2^31, 1, 1) with C = I came out of rank 1);
    # rows below 1e-10 are blind as before, not scaled up (a position row of 1e-300)
    with np.errstate(all="ignore"):
        norms = np.linalg.norm(rows, axis=1)
        seen = norms > 1e-10
        _, sv, Vt = np.linalg.svd(rows[seen] / norms[seen, None])
    return np.asarray(Vt[: int(np.sum(sv > 1e-10))])


def rest_equations(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``E`` with ``E [s; u] = 0`` exactly when holding ``u`` keeps ``C s`` where it is.

    ``[A - I, B]`` for an observable ``(A, C)``, else ``V [A - I, B]``: a change of the state
    that no position ever sees (a hidden clock, say) is allowed.
    """
    step = np.hstack([A - np.eye(A.shape[0]), B])
    V = observable_rows(A, C)
    return step if len(V) == A.shape[0] else V @ step


def components(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> list[tuple[list[int], ...]]:
    """The independent parts ``(states, inputs, position rows)`` of a model.

    With box U and box Q the constraints split along the connected components of the graph
    that links state ``i`` to state ``j`` (``A[i, j] != 0``), to input ``k`` (``B[i, k] != 0``)
    and to position row ``q`` (``C[q, i] != 0``): a double integrator is one part per axis.
    """
    d, r, m = A.shape[0], B.shape[1], C.shape[0]
    parent = list(range(d + r + m))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    links = [(int(i), int(j)) for i, j in zip(*np.nonzero(A), strict=True)]
    links += [(int(i), d + int(k)) for i, k in zip(*np.nonzero(B), strict=True)]
    links += [(int(i), d + r + int(q)) for q, i in zip(*np.nonzero(C), strict=True)]
    for a, b in links:
        parent[find(a)] = find(b)
    groups: dict[int, list[int]] = {}
    for v in range(d + r + m):
        groups.setdefault(find(v), []).append(v)
    out = []
    for g in groups.values():
        states = [v for v in g if v < d]
        if states:
            out.append(
                (states, [v - d for v in g if d <= v < d + r], [v - d - r for v in g if v >= d + r])
            )
    return out

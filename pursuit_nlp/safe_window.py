"""The window NLP of a fleet with inertia: every plan it finds leaves the fleet able to stop.

:class:`SafeWindowProblem` is P1 over a window (:class:`~pursuit_nlp.nlp.WindowProblem`)
with one of two ways to keep its plan recoverable (:func:`~pursuit_nlp.safety.method`):

- ``tail``: ``N_b`` more steps after the window, with the same dynamics, input bounds,
  region and collision constraints, ending at rest (``E [s_end; u_r] = 0``,
  :func:`~pursuit_nlp.linear_models.rest_equations`, with the held input ``u_r`` a variable
  in U shrunk a little, :func:`~pursuit_nlp.braking.held_inputs`).  The tail carries no
  weight, so the objective is the window's; a window plan with a tail after it stays
  feasible when moved on a step (the tail's rest state is held once more), which is
  recursive feasibility for any linear model.  Window steps past the run's end are more
  tail (constrained, free inputs, no weight).
- ``terminal``: the one-step problem with ``slots`` linear rows ``G s_1 <= b`` per pursuer
  on its next state, their coefficients parameters of each solve (the rows of the safe set
  :class:`~pursuit_nlp.box_sets.BoxSet` that this step can reach).

The tail's region is shrunk and its radius grown by :data:`MARGIN` (with IPOPT every step's),
so that a plan the solver returns, within its tolerance, keeps the exact constraints.  The
constraints are
built in SX (their Jacobian and Hessian evaluate several times faster than MX's over a
long tail) and called from the MX graph of the compiled objective.  A position map that
picks state coordinates becomes bounds on them instead of rows.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .braking import held_inputs
from .buffered import BufferedSolver
from .linear_models import LinearModel
from .nlp import WindowProblem
from .nlp_functions import derivative_functions, objective_terms
from .objective import CoverageObjective
from .records import StepRecord, WindowSolution
from .scenario import Planner, Scenario

__all__ = ["MARGIN", "SafeWindowProblem", "selection_columns"]

#: How much a step's region is shrunk and its collision radius grown (:meth:`make_bounds`).
MARGIN = 1e-6


def selection_columns(C: np.ndarray) -> list[int] | None:
    """The state coordinates that ``C`` picks when each row is a distinct unit vector."""
    cols = []
    for row in C:
        nz = np.flatnonzero(row)
        if nz.size != 1 or row[nz[0]] != 1.0:
            return None
        cols.append(int(nz[0]))
    return cols if len(set(cols)) == len(cols) else None


def _held_bounds(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(n, r)`` of the held inputs after a braking tail: each pursuer's U as
    :func:`~pursuit_nlp.braking.held_inputs` shrinks it (a mixed fleet's padding as it is)."""
    dyn, region, n = scenario.dynamics, scenario.region, scenario.n_pursuers
    lo, hi = (np.broadcast_to(b, (n, dyn.input_dim)).copy() for b in (dyn.u_lower, dyn.u_upper))
    for md, who in dyn.groups(n):
        model = held_inputs(LinearModel.of(md, region.lower, region.upper))
        lo[who, : model.r], hi[who, : model.r] = model.u_lower, model.u_upper
    return lo, hi


class SafeWindowProblem(WindowProblem):
    """P1 over a window of ``length`` steps kept recoverable by ``method`` (``tail`` with
    ``steps`` braking steps, or ``terminal`` with ``slots`` rows per pursuer).

    Other parameters as :class:`~pursuit_nlp.nlp.WindowProblem`.
    """

    def __init__(
        self,
        scenario: Scenario,
        planner: Planner,
        objective: CoverageObjective,
        length: int,
        verbose: bool = False,
        *,
        method: str,
        steps: int,
        slots: int = 10,
    ) -> None:
        dyn = scenario.dynamics
        self.method = method
        self.tail = steps if method == "tail" else 0
        self.slots = slots if method == "terminal" else 0
        self.total = length + self.tail
        each = [dyn.matrices(i) for i in range(scenario.n_pursuers)]
        picks = [selection_columns(C) for _, _, C in each]  # a mixed fleet's: each pursuer's
        self.columns = picks[0] if all(p == picks[0] for p in picks) else None
        self.rest = [dyn.rest_equations(i) for i in range(scenario.n_pursuers)]  # after the tail
        self._held = _held_bounds(scenario) if self.tail else None
        self._rows: tuple[np.ndarray, np.ndarray] | None = None
        self._sqp = planner.solver == "sqpmethod"
        # IPOPT relaxes every bound by this (times max(1, |bound|)) before it starts, and
        # its answers sit on the relaxed ones: handed rows tightened by as much, its steps
        # keep the rows themselves (a step onto the edge of where an unstable model can be
        # held, 1e-8 past the rows, was refused, and refused again at every step after)
        relax = dict(planner.options).get("ipopt.bound_relax_factor", 1e-8)
        self._relax = 0.0 if planner.solver != "ipopt" else float(relax)
        self._regular: BufferedSolver | None = None
        self._use_regular = False
        super().__init__(scenario, planner, objective, length, verbose)
        if self._sqp and method == "terminal":
            # sqpmethod's eigenvalue clipping gives up, without a status, on some of these
            # Hessians (it does in the problem without inertia too); regularising does not
            nlp, funcs, _ = self._formulate(objective)
            extra = {"convexify_strategy": "regularize"}
            self._regular = BufferedSolver(self._nlpsol(planner, nlp, funcs, "p1_regular", extra))

    @property
    def rest_rows(self) -> int:
        """The rows of rest after the tail, the fleet's."""
        return sum(E.shape[0] for E in self.rest)

    def _split(self, x: ca.SX | ca.MX) -> tuple[list[list], list[list], list]:
        """States ``S[t][i]``, inputs ``U[t][i]`` and held inputs ``hold[i]`` of ``x``."""
        T, n, d, r = self.total, self.n, self.d, self.r
        ns = T * n * d
        S = [[x[(t * n + i) * d : (t * n + i + 1) * d] for i in range(n)] for t in range(T)]
        U = [
            [x[ns + (t * n + i) * r : ns + (t * n + i + 1) * r] for i in range(n)] for t in range(T)
        ]
        base = ns + T * n * r
        hold = [x[base + i * r : base + (i + 1) * r] for i in range(n)] if self.tail else []
        return S, U, hold

    def _safe_constraints(
        self, x: ca.SX, s_prev: ca.SX, rows: ca.SX, zone_rows: tuple[ca.SX, ca.SX]
    ) -> ca.SX:
        """Each step's dynamics, positions (unless they are bounds), pairs and keep-out rows
        (the tail's steps too: a braking plan must keep out of the zones as well); then the
        rest rows after a tail, or the terminal rows on the last state."""
        n, d, k, z = self.n, self.d, self.slots, len(self.zones)
        zone_a, zone_b = zone_rows
        A, B, C = self.matrices()
        S, U, hold = self._split(x)
        parts = []
        for t in range(self.total):
            prev = [s_prev[i * d : (i + 1) * d] for i in range(n)] if t == 0 else S[t - 1]
            parts += [
                S[t][i] - ca.mtimes(A[i], prev[i]) - ca.mtimes(B[i], U[t][i]) for i in range(n)
            ]
            pos = [ca.mtimes(C[i], S[t][i]) for i in range(n)]
            if self.columns is None:
                parts += pos
            parts += [ca.sumsqr(pos[i] - pos[j]) for i, j in self.pairs]
            for i in range(n if z else 0):
                c = (t * n + i) * z
                parts.append(ca.mtimes(zone_a[:, c : c + z].T, pos[i]) - zone_b[c : c + z])
        E = [ca.DM(Ei) for Ei in self.rest]
        parts += [ca.mtimes(E[i], ca.vertcat(S[-1][i], hold[i])) for i in range(len(hold))]
        for i in range(n if k else 0):
            parts.append(ca.mtimes(ca.reshape(rows[i * k * d : (i + 1) * k * d], k, d), S[-1][i]))
        return ca.vertcat(*parts)

    def _formulate(self, objective: CoverageObjective) -> tuple[dict, dict, bool]:
        T, L, n, d, r = self.total, self.length, self.n, self.d, self.r
        nx = T * n * (d + r) + (n * r if self.tail else 0)
        xs, sp, rows = (
            ca.SX.sym("x", nx),
            ca.SX.sym("s_prev", n * d),
            ca.SX.sym("rows", n * self.slots * d),
        )
        nz = T * n * len(self.zones)  # keep-out rows: step (of the window and tail), pursuer, zone
        za, zb = ca.SX.sym("zone_a", self.m, nz), ca.SX.sym("zone_b", nz)
        g_sx = self._safe_constraints(xs, sp, rows, (za, zb))
        lam_sx = ca.SX.sym("lam", g_sx.numel())
        g_fun = ca.Function("g_safe", [xs, sp, rows, za, zb], [g_sx])
        hg_fun = ca.Function(
            "hg_safe", [xs, sp, rows, lam_sx], [ca.hessian(ca.dot(lam_sx, g_sx), xs)[0]]
        )  # (the keep-out rows are linear: no part of the Hessian)
        x, s_prev, rows_mx = (
            ca.MX.sym("x", nx),
            ca.MX.sym("s_prev", n * d),
            ca.MX.sym("rows", rows.numel()),
        )
        zone_a, zone_b = ca.MX.sym("zone_a", self.m, nz), ca.MX.sym("zone_b", nz)
        W = ca.MX.sym("W", objective.quad.size, L)
        lam, f0 = ca.MX.sym("lam", n), ca.MX.sym("f0", n)
        S, _, _ = self._split(x)
        C = self.matrices()[2]
        positions = [[ca.mtimes(C[i], S[t][i]) for i in range(n)] for t in range(L)]
        # the dense window's parameters first (its keep-out rows are filled there), then the rows
        p = ca.vertcat(s_prev, ca.vec(W), lam, f0, ca.vec(zone_a), zone_b, rows_mx)
        g = g_fun(x, s_prev, rows_mx, zone_a, zone_b)
        terms, compiled = objective_terms(objective, x, positions, W, lam, f0)
        lam_g = ca.MX.sym("lam_g", g.numel())
        hess_g = hg_fun(x, s_prev, rows_mx, lam_g)
        nlp, funcs = derivative_functions(x, p, g, terms, lam_g, hess_g)
        return nlp, funcs, compiled

    def make_bounds(self, active: int) -> tuple[np.ndarray, ...]:
        """Bounds when the first ``active`` steps are live: the region shrunk and the radius
        grown by :data:`MARGIN` for the steps past the run's end and the tail, and for IPOPT
        (whose bounds are relaxed by its tolerance) the live steps too; an active-set QP keeps
        the live steps' constraints exactly."""
        T, n, d, dyn = self.total, self.n, self.d, self.dynamics
        lo, hi = self.region.lower, self.region.upper
        live = 0.0 if self._sqp else MARGIN
        margin = np.where(np.arange(T) < active, live, MARGIN)[:, None]
        s_lo, s_hi = np.full((T, n, d), -np.inf), np.full((T, n, d), np.inf)
        if self.columns is not None:
            s_lo[:, :, self.columns] = (lo + margin)[:, None, :]
            s_hi[:, :, self.columns] = (hi - margin)[:, None, :]
        steps_u = T + (1 if self.tail else 0)
        u_lo, u_hi = (
            np.tile(np.broadcast_to(b, (n, self.r)).ravel(), steps_u)
            for b in (dyn.u_lower, dyn.u_upper)
        )
        if self._held is not None:  # (the held input after the tail)
            u_lo[-n * self.r :], u_hi[-n * self.r :] = (b.ravel() for b in self._held)
        u_lo, u_hi = self._unrelaxed(u_lo, u_hi)
        lbg, ubg = [], []
        for t in range(T):
            mu = float(margin[t, 0])
            lbg.append(np.zeros(n * d))
            ubg.append(np.zeros(n * d))
            if self.columns is None:
                lbg.append(np.tile(lo + mu, n))
                ubg.append(np.tile(hi - mu, n))
            lbg.append(np.full(len(self.pairs), (self.radius + mu) ** 2))
            ubg.append(np.full(len(self.pairs), np.inf))
            lbg.append(np.full(n * len(self.zones), mu))
            ubg.append(np.full(n * len(self.zones), np.inf))
        extra = (self.rest_rows if self.tail else 0, n * self.slots)
        lbg += [np.zeros(extra[0]), np.full(extra[1], -np.inf)]
        ubg += [np.zeros(extra[0]), np.full(extra[1], np.inf)]
        lbx = np.concatenate([s_lo.ravel(), u_lo])
        ubx = np.concatenate([s_hi.ravel(), u_hi])
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)

    def _unrelaxed(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds tightened by what IPOPT relaxes them by, where that leaves them apart (its
        inputs then stay in U: clipped back into it, an input 2e-8 past it had carried the
        state past the rows); as they are for sqpmethod."""
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        if not self._relax:
            return lo, hi
        cut_lo, cut_hi = (
            np.where(np.isfinite(b), self._relax * np.maximum(1.0, np.abs(b)), 0.0)
            for b in (lo, hi)
        )  # (an infinite bound is not relaxed)
        wide = hi - lo > 4 * (cut_lo + cut_hi)
        return np.where(wide, lo + cut_lo, lo), np.where(wide, hi - cut_hi, hi)

    def pick_solver(self, warm: tuple[np.ndarray, np.ndarray] | None) -> BufferedSolver:
        """The regularising twin when :meth:`solve` was asked for it, else as the base class."""
        if self._use_regular and self._regular is not None:
            return self._regular
        return super().pick_solver(warm)

    @property
    def has_regular(self) -> bool:
        """Whether :meth:`solve` can use a regularising twin (sqpmethod, terminal rows)."""
        return self._regular is not None

    def fill_parameters(self, io: dict[str, np.ndarray]) -> None:
        """The terminal rows of this solve: coefficients into the parameters, bounds into
        ``ubg``."""
        if not self.slots or self._rows is None:
            return
        G, b = self._rows
        io["p"][io["p"].size - G.size :] = np.concatenate([Gi.ravel(order="F") for Gi in G])
        io["ubg"][io["ubg"].size - b.size :] = self._unrelaxed(-np.inf, b)[1].ravel()

    def solve(
        self,
        s_prev: np.ndarray,
        weights: np.ndarray,
        active: int,
        x0: np.ndarray,
        sensing: tuple[np.ndarray, np.ndarray],
        warm: tuple[np.ndarray, np.ndarray] | None = None,
        rows: tuple[np.ndarray, np.ndarray] | None = None,
        regular: bool = False,
    ) -> WindowSolution:
        """As :meth:`WindowProblem.solve`; ``rows``: the terminal rows ``(G (n, slots, d),
        b (n, slots))`` (``terminal`` only); ``regular``: with the regularising twin."""
        self._rows, self._use_regular = rows, regular
        return super().solve(s_prev, weights, active, x0, sensing, warm)

    def pack(
        self, states: np.ndarray, inputs: np.ndarray, hold: np.ndarray | None = None
    ) -> np.ndarray:
        """Decision vector from states ``(T, n, d)``, inputs ``(T, n, r)`` and, after a tail,
        the held inputs ``(n, r)``."""
        parts = [np.ravel(states), np.ravel(inputs)]
        if self.tail:
            parts.append(np.ravel(hold) if hold is not None else np.zeros(self.n * self.r))
        return np.concatenate(parts)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(T, n, d)`` and inputs ``(T, n, r)`` of a decision vector (``T`` the
        window and its tail)."""
        T, n, d, r = self.total, self.n, self.d, self.r
        k = T * n * d
        return x[:k].reshape(T, n, d), x[k : k + T * n * r].reshape(T, n, r)

    def solution(self, x: np.ndarray, record: StepRecord) -> WindowSolution:
        states, inputs = self.unpack(x)
        k = self.total * self.n * (self.d + self.r)
        hold = x[k:].reshape(self.n, self.r) if self.tail else None
        return WindowSolution(states, inputs, record, hold)

    def shift_multipliers(
        self, lam_x: np.ndarray, lam_g: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers moved one step on with the plan (the last step's repeated; those of the
        held inputs, the rest rows and the terminal rows kept)."""
        T, n, d, r = self.total, self.n, self.d, self.r
        a, b = T * n * d, T * n * (d + r)
        per_step = lam_g.size - (self.rest_rows if self.tail else 0) - n * self.slots
        parts = [
            lam_x[:a].reshape(T, -1),
            lam_x[a:b].reshape(T, -1),
            lam_g[:per_step].reshape(T, -1),
        ]
        moved = [np.concatenate([m[1:], m[-1:]]).ravel() for m in parts]
        return np.concatenate([moved[0], moved[1], lam_x[b:]]), np.concatenate(
            [moved[2], lam_g[per_step:]]
        )

"""P1 over one window of steps, as a parametric CasADi NLP built once and re-solved.

Over a window of ``L`` steps the decision variables are every pursuer's states and
inputs; the constraints are the dynamics ``s_{t+1} = A s_t + B u_t`` with
``u in [u_lower, u_upper]`` (the one-step reach set of eq. 5), positions ``C s`` inside
Q, ``||p_i - p_j||^2 >= r_min^2`` for every pair and step and, when the region has
keep-out zones, one row ``a . p_i >= b`` per pursuer, step and zone whose coefficients are
parameters, made before each solve from its start (:mod:`pursuit_nlp.zones`).  The
objective is ``-sum_t H_t(C s_t)`` (eq. 13).

The current states, the coverage weights of the window, the sensing constants and the
warm start change from solve to solve as parameters and initial guesses, never by
rebuilding, and reach the solver through CasADi's buffer interface (in-place arrays, no
conversion).  Steps of a window that lie beyond the last step (``receding`` near the end)
get zero weights, fixed (coasting) inputs and no region or collision constraints, so one
NLP serves every window.  Both solvers can also start from the previous solve's
multipliers: sqpmethod's QP begins with their active set, IPOPT has a warm-start twin (a
small barrier parameter).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from .buffered import BufferedSolver
from .convexify import clipped_options
from .homes import bound_states, position_columns
from .nlp_functions import derivative_functions, objective_terms
from .objective import CoverageObjective
from .records import StepRecord, WindowSolution, run_solver
from .scenario import Planner, Scenario
from .solver_options import IPOPT_WARM_START, option_error, solver_defaults
from .values import thaw
from .zones import half_planes, references

__all__ = ["WindowProblem"]


class WindowProblem:
    """P1 over a window of ``length`` steps, built once and re-solved with parameters.

    Parameters
    ----------
    scenario
        The problem: dynamics, region, collision radius, number of pursuers (its targets
        and sensors are not read: they are parameters of every solve).
    planner
        The method: solver, iteration limit, options and strategy.
    objective
        The coverage objective (its grid and compiled derivatives).
    length
        Number of steps ``L`` in the window.
    verbose
        Whether the solver prints its own log.

    Attributes
    ----------
    normalise
        Whether :meth:`solve` scales a window's weights down to one expected target in Q
        per step where more are expected (True for sqpmethod, whose tolerances are
        absolute).
    """

    def __init__(
        self,
        scenario: Scenario,
        planner: Planner,
        objective: CoverageObjective,
        length: int,
        verbose: bool = False,
    ) -> None:
        t0 = time.perf_counter()
        if planner.solver not in ("ipopt", "sqpmethod"):
            raise ValueError(f"a window is solved by ipopt or sqpmethod, not {planner.solver!r}")
        dyn = scenario.dynamics
        self.dynamics, self.region, self.radius = dyn, scenario.region, scenario.collision_radius
        self.solver_name = planner.solver
        self.length = length
        self.verbose = verbose
        self.n, self.d, self.r, self.m = (
            scenario.n_pursuers,
            dyn.state_dim,
            dyn.input_dim,
            scenario.dim,
        )
        self.identity_position = (
            not dyn.mixed and self.d == self.m and np.array_equal(dyn.C, np.eye(self.m))
        )
        self.position_columns = position_columns(dyn.C)  # None: C does not pick coordinates
        self.zones = scenario.region.keep_out
        n = self.n
        self.pairs = self.collision_pairs()
        self._nx_states = length * n * self.d
        self.n_weights = objective.quad.size * length
        self._build(planner, objective)
        self.build_s = time.perf_counter() - t0

    def restart(self) -> None:
        """Begin a new run (a problem that adapts its NLP during a run, the patch one, goes
        back to the NLP it started with: a run's answers never depend on earlier runs)."""

    def collision_pairs(self) -> list[tuple[int, int]]:
        """The pairs ``i < j`` whose distance is constrained: all of them (when ``r_min > 0``)."""
        n = self.n
        return [(i, j) for i in range(n) for j in range(i + 1, n)] if self.radius > 0 else []

    def _build(self, planner: Planner, objective: CoverageObjective) -> None:
        """Formulate the NLP and build its solvers (and forget the bounds of an earlier one)."""
        length = self.length
        self._callbacks: list = []  # Python functions the solvers call: kept alive with them
        nlp, funcs, self.compiled = self._formulate(objective)
        self.solver = self._nlpsol(planner, nlp, funcs, f"p1_window{length}", {})
        self._cold = BufferedSolver(self.solver)
        # sqpmethod stops on absolute tolerances (tol_du on the Lagrangian's gradient), so
        # where more than one target is expected in Q per step its windows are solved with
        # the weights scaled down to one: the same accuracy per target, and about as many
        # iterations, for 1 target or 10.  A positive factor does not move the optimum.
        # (Scaling up as well would only chase targets that have all but left Q.)  IPOPT's
        # test already scales the dual infeasibility by the multipliers' size.
        self.normalise = planner.solver == "sqpmethod"
        self._warm: BufferedSolver | None = None
        if planner.solver == "ipopt" and planner.strategy != "full":
            # A twin that starts from the previous solve's multipliers with a small barrier
            # parameter: IPOPT then needs markedly fewer iterations per step.
            name = f"p1_window{length}_warm"
            self._warm = BufferedSolver(self._nlpsol(planner, nlp, funcs, name, IPOPT_WARM_START))
        self._last = self._cold
        self._bounds_cache: dict[int, tuple[np.ndarray, ...]] = {}

    def _formulate(
        self, objective: CoverageObjective
    ) -> tuple[dict[str, ca.MX], dict[str, ca.Function], bool]:
        """The NLP's expressions and its derivative functions, and whether they are compiled."""
        L, n, d, r = self.length, self.n, self.d, self.r
        S = [[ca.MX.sym(f"s_{t}_{i}", d) for i in range(n)] for t in range(L)]
        U = [[ca.MX.sym(f"u_{t}_{i}", r) for i in range(n)] for t in range(L)]
        s_prev = ca.MX.sym("s_prev", n * d)
        W = ca.MX.sym("W", objective.quad.size, L)
        lam, f0 = ca.MX.sym("lam", n), ca.MX.sym("f0", n)
        rows = L * n * len(self.zones)  # zone rows: step, pursuer, zone
        zone_a, zone_b = ca.MX.sym("zone_a", self.m, rows), ca.MX.sym("zone_b", rows)
        x = ca.vertcat(
            *[S[t][i] for t in range(L) for i in range(n)],
            *[U[t][i] for t in range(L) for i in range(n)],
        )
        p = ca.vertcat(s_prev, ca.vec(W), lam, f0, ca.vec(zone_a), zone_b)
        g, positions = self._constraints(S, U, s_prev, (zone_a, zone_b))
        terms, compiled = objective_terms(objective, x, positions, W, lam, f0)
        lam_g = ca.MX.sym("lam_g", g.numel())
        # the constraints, their Jacobian and their Hessian as SX functions, called once each
        # in the solver's functions: CasADi's virtual machine then runs an instruction per
        # scalar operation, not an MX node per matrix operation and Jacobian seed (fig4's
        # nlp_jac_fg: 185 -> 34 instructions, and 10 us less a call)
        hess_g = ca.Function("hg_window", [x, p, lam_g], [ca.hessian(ca.dot(lam_g, g), x)[0]])
        jac_g = ca.Function("jac_g_window", [x, p], [ca.jacobian(g, x)])
        g_fn = ca.Function("g_window", [x, p], [g])
        nlp, funcs = derivative_functions(
            x,
            p,
            g_fn.expand()(x, p),
            terms,
            lam_g,
            hess_g.expand()(x, p, lam_g),
            jac_g.expand()(x, p),
        )
        return nlp, funcs, compiled

    def _constraints(
        self,
        S: list[list[ca.MX]],
        U: list[list[ca.MX]],
        s_prev: ca.MX,
        zone_rows: tuple[ca.MX, ca.MX],
    ) -> tuple[ca.MX, list[list[ca.MX]]]:
        """Dynamics, positions (when not the state itself), collision and keep-out
        constraints, step by step, and each step's position expressions."""
        n, d, z = self.n, self.d, len(self.zones)
        zone_a, zone_b = zone_rows
        A, B, C = self.matrices()
        g_parts, positions = [], []
        for t in range(self.length):
            prev = [s_prev[i * d : (i + 1) * d] for i in range(n)] if t == 0 else S[t - 1]
            g_parts += [
                S[t][i] - ca.mtimes(A[i], prev[i]) - ca.mtimes(B[i], U[t][i]) for i in range(n)
            ]
            pos = [ca.mtimes(C[i], S[t][i]) for i in range(n)]
            if not self.identity_position:
                g_parts += pos
            g_parts += [ca.sumsqr(pos[i] - pos[j]) for i, j in self.pairs]
            for i in range(n if z else 0):
                k = (t * n + i) * z
                g_parts.append(ca.mtimes(zone_a[:, k : k + z].T, pos[i]) - zone_b[k : k + z])
            positions.append(pos)
        return ca.vertcat(*g_parts), positions

    def matrices(self) -> tuple[list[ca.DM], list[ca.DM], list[ca.DM]]:
        """Each pursuer's ``A``, ``B`` and ``C`` (a mixed fleet's padded, :mod:`pursuit_nlp.mixed`)."""
        each = [[ca.DM(M) for M in self.dynamics.matrices(i)] for i in range(self.n)]
        return tuple(list(col) for col in zip(*each, strict=True))  # type: ignore[return-value]

    def _nlpsol(
        self,
        planner: Planner,
        nlp: dict[str, ca.MX],
        funcs: dict[str, ca.Function],
        name: str,
        extra: Any,
    ) -> ca.Function:
        """The CasADi solver of ``nlp`` with the planner's settings (its options last)."""
        options = thaw(planner.options)
        qpsol = options.get("qpsol", "qrqp")
        opts: dict[str, Any] = solver_defaults(
            planner.solver, planner.max_iter, self.verbose, qpsol
        )
        opts["calc_lam_p"] = False  # no sensitivities to the parameters are needed
        if planner.solver == "sqpmethod" and planner.strategy == "full":
            # started from the greedy plan, the first step is ~0 but brings the duals; without a
            # second iteration sqpmethod stops on the tiny step before checking them
            opts["min_iter"] = 2
        if planner.solver == "ipopt":
            opts.update(grad_f=funcs["grad_f"], hess_lag=funcs["hess_triu"])
        else:
            opts.update(jac_fg=funcs["jac_fg"], hess_lag=funcs["hess"])
        opts.update(extra)
        opts.update(options)
        if planner.solver == "sqpmethod":
            opts, keep = clipped_options(opts, opts["hess_lag"])
            self._callbacks += keep
        try:
            return ca.nlpsol(name, planner.solver, nlp, opts)
        except RuntimeError as exc:
            raise option_error(planner.solver, options, str(exc)) from None

    def stats(self) -> Mapping[str, Any]:
        """The solver's statistics of the last :meth:`solve` (that call's timers and counts)."""
        return self._last.stats()

    def shift_multipliers(
        self, lam_x: np.ndarray, lam_g: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers moved one step on, as a window's plan is (last step repeated)."""
        L, k = self.length, self._nx_states
        parts = [lam_x[:k].reshape(L, -1), lam_x[k:].reshape(L, -1), lam_g.reshape(L, -1)]
        moved = [np.concatenate([a[1:], a[-1:]]).ravel() for a in parts]
        return np.concatenate(moved[:2]), moved[2]

    def _bounds(self, active: int) -> tuple[np.ndarray, ...]:
        """Bounds of x and g when the first ``active`` steps are live (cached: at most L sets)."""
        if active not in self._bounds_cache:
            self._bounds_cache[active] = self.make_bounds(active)
        return self._bounds_cache[active]

    def pick_solver(self, warm: tuple[np.ndarray, np.ndarray] | None) -> BufferedSolver:
        """The solver of a solve: the warm-start twin when there are multipliers to start from."""
        return self._cold if warm is None or self._warm is None else self._warm

    def fill_parameters(self, io: dict[str, np.ndarray]) -> None:
        """Write what a subclass adds to the parameters and bounds of a solve (nothing here)."""

    def make_bounds(self, active: int) -> tuple[np.ndarray, ...]:
        """Bounds ``lbx, ubx, lbg, ubg`` when the first ``active`` steps are live (the later
        ones coast, unconstrained)."""
        L, n, d, r, dyn = self.length, self.n, self.d, self.r, self.dynamics
        lo, hi = self.region.lower, self.region.upper
        s_lo = np.full((L, n, d), -np.inf)
        s_hi = np.full((L, n, d), np.inf)
        if self.identity_position:
            s_lo[:active] = lo
            s_hi[:active] = hi
        u_lo = np.broadcast_to(dyn.u_lower, (L, n, r)).copy()
        u_hi = np.broadcast_to(dyn.u_upper, (L, n, r)).copy()
        # steps past the end: inputs fixed (coasting), so those variables are determined
        u_lo[active:] = dyn.coast_input
        u_hi[active:] = dyn.coast_input
        lbx = np.concatenate([s_lo.ravel(), u_lo.ravel()])
        ubx = np.concatenate([s_hi.ravel(), u_hi.ravel()])
        lbg, ubg = [], []
        for t in range(L):
            on = t < active
            lbg.append(np.zeros(n * d))
            ubg.append(np.zeros(n * d))
            if not self.identity_position:
                lbg.append(np.tile(lo, n) if on else np.full(n * self.m, -np.inf))
                ubg.append(np.tile(hi, n) if on else np.full(n * self.m, np.inf))
            lbg.append(np.full(len(self.pairs), self.radius**2 if on else -np.inf))
            ubg.append(np.full(len(self.pairs), np.inf))
            lbg.append(np.full(n * len(self.zones), 0.0 if on else -np.inf))
            ubg.append(np.full(n * len(self.zones), np.inf))
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)

    def pack(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Decision vector from states ``(L, n, d)`` and inputs ``(L, n, r)``."""
        return np.concatenate([np.ravel(states), np.ravel(inputs)])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(L, n, d)`` and inputs ``(L, n, r)`` of a decision vector."""
        k = self._nx_states
        return x[:k].reshape(self.length, self.n, self.d), x[k:].reshape(
            self.length, self.n, self.r
        )

    def solve(
        self,
        s_prev: np.ndarray,
        weights: np.ndarray,
        active: int,
        x0: np.ndarray,
        sensing: tuple[np.ndarray, np.ndarray],
        warm: tuple[np.ndarray, np.ndarray] | None = None,
        positions: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> WindowSolution:
        """Solve the window from states ``s_prev`` ``(n, d)`` with weights ``(>= active, K)``.

        Only the first ``active`` steps carry weight and constraints (later rows are ignored).
        ``sensing``: the pursuers' ``(lambda, f0)``; ``warm``: multipliers ``(lam_x, lam_g)``
        to start from (by sqpmethod, and by IPOPT's warm-start twin);
        ``positions``: bounds ``(lo, hi)`` ``(L, n, m)`` on the positions of the window's
        steps, on top of Q (the boxes of :mod:`pursuit_nlp.homes`).
        """
        lbx, ubx, lbg, ubg = self._bounds(active)
        L = self.length
        if positions is not None:  # copies: the cached bounds stay as they are
            lbx, ubx, k, shape = lbx.copy(), ubx.copy(), self._nx_states, (L, self.n, self.d)
            lo_s, hi_s = lbx[:k].reshape(shape), ubx[:k].reshape(shape)
            bound_states(lo_s, hi_s, positions, self.position_columns, active)
        solver = self.pick_solver(warm)
        io = solver.io
        ns, n, nw = s_prev.size, self.n, self.n_weights
        io["p"][:ns] = np.ravel(s_prev)
        W = io["p"][ns : ns + nw].reshape(self.length, -1)  # vec of (K, L) = rows of (L, K)
        W[:active] = weights[:active]
        W[active:] = 0.0
        if self.normalise:
            mass = float(W[:active].sum()) / active
            if mass > 1.0:
                W[:active] *= 1.0 / mass
        io["p"][ns + nw : ns + nw + 2 * n] = np.concatenate([sensing[0], sensing[1]])
        np.clip(x0, lbx, ubx, out=io["x0"])
        x0 = io["x0"].copy()
        for name, value in zip(("lbx", "ubx", "lbg", "ubg"), (lbx, ubx, lbg, ubg), strict=True):
            io[name][:] = value
        if self.zones:
            self._zone_parameters(io["p"][ns + nw + 2 * n :], s_prev, x0)
        self.fill_parameters(io)
        if solver is self._warm or self.solver_name == "sqpmethod":
            # sqpmethod's first QP starts its active set from these multipliers: the bounds
            # and pairs active at the last step are active at the first guess of this one,
            # which on a large fleet saves most of the QP's one-change-at-a-time iterations
            # (a third of the time per step at 100 pursuers); without them, from none
            io["lam_x0"][:], io["lam_g0"][:] = (0.0, 0.0) if warm is None else warm
        self._last = solver
        return self.run_solver(solver, x0)

    def _zone_parameters(self, out: np.ndarray, s_prev: np.ndarray, x0: np.ndarray) -> None:
        """Write the keep-out rows' coefficients ``a`` then ``b`` into ``out``, made at the
        positions of the start ``x0`` (those that keep out; :func:`~pursuit_nlp.zones.references`)."""
        position = self.dynamics.position
        guess = position(self.unpack(x0)[0])
        a, b = half_planes(self.zones, references(self.zones, guess, position(s_prev)))
        out[: a.size] = a.ravel()
        out[a.size : a.size + b.size] = b.ravel()  # subclasses' parameters may follow

    def run_solver(self, solver: BufferedSolver, x0: np.ndarray) -> WindowSolution:
        """Call ``solver`` on its prepared buffers; its iterate, record and multipliers
        (:func:`~pursuit_nlp.records.run_solver`)."""
        sol = self.solution(*run_solver(solver, x0, self.solver_name))
        sol.multipliers = (solver.io["lam_x"].copy(), solver.io["lam_g"].copy())
        return sol

    def solution(self, x: np.ndarray, record: StepRecord) -> WindowSolution:
        """The solution of a decision vector ``x``."""
        states, inputs = self.unpack(x)
        return WindowSolution(states, inputs, record)

"""P1: pursuer trajectories that maximise expected coverage, as a parametric CasADi NLP.

Over a window of ``L`` steps the decision variables are every pursuer's states and
inputs; the constraints are the dynamics ``s_{t+1} = A s_t + B u_t`` with
``u in [u_lower, u_upper]`` (this is the one-step reach set of eq. 5), positions
``C s`` inside Q, and ``||p_i - p_j||^2 >= r_min^2`` for every pair and step.  The
objective is ``-sum_t H_t(C s_t)`` (eq. 13).

The NLP is built once per problem shape (:func:`window_problem` keeps it for later
runs in the same thread); the current states, the coverage weights of the window and
the warm start change from solve to solve as parameters and initial guesses, never by
rebuilding, and reach the solver through CasADi's buffer interface (in-place arrays,
no conversion).  Steps of a window that lie beyond the last step (``receding`` near
the end) get zero weights, fixed (coasting) inputs and no region or collision
constraints, so one NLP serves every window.  Each window starts from the previous
one moved on a step, its last input repeated; IPOPT also starts from the previous
multipliers (a warm-start twin of the solver).

Strategies (see :func:`plan`): ``greedy`` (window 1, as in the paper), ``receding``
(window ``horizon``, apply the first step, re-solve) and ``full`` (one window of all
steps).  Solvers: ``ipopt`` and ``sqpmethod``.
"""

from __future__ import annotations

import re
import threading
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from . import status as st
from .constraints import TOL, step_violation
from .exceptions import ScenarioError, SolverWarning
from .objective import CoverageObjective
from .scenario import Scenario

__all__ = ["Plan", "StepRecord", "WindowProblem", "check_solver_options", "plan", "solver_defaults", "window_problem"]


#: IPOPT options of the warm-started twin (the scenario's planner.options still come last).
IPOPT_WARM_START: Mapping[str, Any] = MappingProxyType({
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-6,
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
})


class _Buffered:
    """A CasADi solver called through its buffer interface.

    Its inputs and outputs are the arrays of ``io``, read and written in place: a call with
    NumPy arguments converts every entry (~0.4 ms per solve for fig4's 1606 parameters,
    more than an SQP iteration).
    """

    def __init__(self, solver: ca.Function) -> None:
        self.io = {name: np.zeros(solver.nnz_in(i)) for i, name in enumerate(solver.name_in())}
        self.io.update({name: np.zeros(solver.nnz_out(i)) for i, name in enumerate(solver.name_out())})
        self._buffer, self._trigger = solver.buffer()
        # (CasADi's stubs spell out the C signature (pointer, size); Python passes a memoryview)
        for i, name in enumerate(solver.name_in()):
            self._buffer.set_arg(i, memoryview(self.io[name]))  # type: ignore[call-arg, arg-type]
        for i, name in enumerate(solver.name_out()):
            self._buffer.set_res(i, memoryview(self.io[name]))  # type: ignore[call-arg, arg-type]
        self._totals: dict[str, float] = {}
        self._stats: dict[str, Any] | None = None

    def evaluate(self) -> None:
        """Solve with the current ``io`` inputs; the outputs land in ``io``."""
        self._stats = None
        self._trigger()
        try:
            stats = dict(self._buffer.stats())
        except RuntimeError:
            return
        # the buffer's timers and call counters add up over its calls: keep this call's share
        for key, value in stats.items():
            if key.startswith(("t_wall_", "t_proc_", "n_call_")) and isinstance(value, (int, float)):
                stats[key] = value - self._totals.get(key, 0)
                self._totals[key] = value
        self._stats = stats

    def stats(self) -> dict[str, Any]:
        """Statistics of the last :meth:`evaluate` (RuntimeError when the solver gave none)."""
        if self._stats is None:
            raise RuntimeError("no statistics for the last solve")
        return dict(self._stats)


def solver_defaults(solver: str, max_iter: int) -> dict[str, Any]:
    """CasADi options used unless the scenario's ``planner.options`` overrides them."""
    if solver == "ipopt":
        return {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-9,
            "ipopt.acceptable_tol": 1e-6,
            # the adaptive barrier update needs about half the iterations of the monotone
            # default on these small problems (fig4 greedy: 99 against 188, same optimum)
            "ipopt.mu_strategy": "adaptive",
        }
    return {
        "print_time": False,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "max_iter": max_iter,
        "tol_pr": 1e-8,
        "tol_du": 1e-8,
        "hessian_approximation": "exact",
        "convexify_strategy": "eigen-clip",
        "max_iter_eig": 10000,  # the default 50 is not enough for a double integrator's Hessian
        "qpsol": "qrqp",
        "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
        "error_on_fail": False,
    }


@dataclass
class StepRecord:
    """What happened in one solve (and, for applied steps, which fallback if any)."""

    status: str
    raw_status: str
    iterations: int
    solve_s: float
    fallback: str | None = None


@dataclass
class WindowSolution:
    states: np.ndarray   # (L, n, d)
    inputs: np.ndarray   # (L, n, r)
    record: StepRecord


class WindowProblem:
    """P1 over a window of ``length`` steps, built once and re-solved with parameters.

    Parameters
    ----------
    scenario
        The scenario.
    objective
        Its coverage objective (shared by every window).
    length
        Number of steps ``L`` in the window.

    Attributes
    ----------
    normalise
        Whether :meth:`solve` scales a window's weights down to one expected target in Q
        per step where more are expected (True for sqpmethod, whose tolerances are
        absolute).
    """

    def __init__(self, scenario: Scenario, objective: CoverageObjective, length: int) -> None:
        t0 = time.perf_counter()
        self.scenario = scenario
        self.length = L = length
        dyn = scenario.dynamics
        n, d, r, m = scenario.n_pursuers, dyn.state_dim, dyn.input_dim, scenario.dim
        K = objective.quad.size
        self.n, self.d, self.r = n, d, r
        self.identity_position = d == m and np.array_equal(dyn.C, np.eye(m))
        A, B, C = ca.DM(dyn.A), ca.DM(dyn.B), ca.DM(dyn.C)

        S = [[ca.MX.sym(f"s_{t}_{i}", d) for i in range(n)] for t in range(L)]
        U = [[ca.MX.sym(f"u_{t}_{i}", r) for i in range(n)] for t in range(L)]
        s_prev = ca.MX.sym("s_prev", n * d)
        W = ca.MX.sym("W", K, L)
        self._nx_states = L * n * d
        x = ca.vertcat(*[S[t][i] for t in range(L) for i in range(n)], *[U[t][i] for t in range(L) for i in range(n)])
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)] if scenario.collision_radius > 0 else []
        self.pairs = pairs

        (val_c, grad_fn, hess_fn), self.compiled = objective.derivatives()
        val_fn = _with_gradient(val_c, grad_fn)
        g_parts, positions = [], []
        for t in range(L):
            prev = [s_prev[i * d : (i + 1) * d] for i in range(n)] if t == 0 else S[t - 1]
            g_parts += [S[t][i] - ca.mtimes(A, prev[i]) - ca.mtimes(B, U[t][i]) for i in range(n)]
            pos = [ca.mtimes(C, S[t][i]) for i in range(n)]
            if not self.identity_position:
                g_parts += pos
            g_parts += [ca.sumsqr(pos[i] - pos[j]) for i, j in pairs]
            positions.append(pos)
        g = ca.vertcat(*g_parts)
        p = ca.vertcat(s_prev, ca.vec(W))

        # The objective -sum_t H(P_t, W_t) and its derivatives, assembled from the
        # coverage functions' own gradient and Hessian: P_t = M_t x is linear in x, so
        # grad = -sum M_t^T dH and hess = -sum M_t^T d2H M_t (block diagonal over steps).
        # The gradient function returns the value as well: grad_f / jac_fg take f from it.
        f, f_g, grad, hess_f = ca.MX(0), ca.MX(0), ca.MX(x.numel(), 1), ca.MX(x.numel(), x.numel())
        for t, pos in enumerate(positions):
            Pt = ca.horzcat(*pos)
            Mt = ca.DM(ca.Function("M", [x], [ca.jacobian(ca.vec(Pt), x)])(0))
            f = f - val_fn(Pt, W[:, t])
            h_t, dh_t = grad_fn(Pt, W[:, t])
            f_g = f_g - h_t
            grad = grad - ca.mtimes(Mt.T, dh_t)
            hess_f = hess_f - ca.mtimes([Mt.T, hess_fn(Pt, W[:, t]), Mt])
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", g.numel())
        hess_g = ca.hessian(ca.dot(lam_g, g), x)[0]
        hess_l = lam_f * hess_f + hess_g
        nlp = {"x": x, "p": p, "f": f, "g": g}

        pl = scenario.planner
        opts: dict[str, Any] = solver_defaults(pl.solver, pl.max_iter)
        opts["calc_lam_p"] = False  # no sensitivities to the parameters are needed
        if pl.solver == "sqpmethod" and pl.strategy == "full":
            # started from the greedy plan, the first step is ~0 but brings the duals; without a
            # second iteration sqpmethod stops on the tiny step before checking them
            opts["min_iter"] = 2
        if pl.solver == "ipopt":
            opts["grad_f"] = ca.Function("nlp_grad_f", [x, p], [f_g, ca.densify(grad)], ["x", "p"], ["f", "grad_f_x"])
            opts["hess_lag"] = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(hess_l)],
                                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        else:
            opts["jac_fg"] = ca.Function("nlp_jac_fg", [x, p], [f_g, ca.densify(grad), g, ca.jacobian(g, x)],
                                         ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"])
            opts["hess_lag"] = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess_l],
                                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        opts.update(pl.options)
        try:
            self.solver = ca.nlpsol(f"p1_window{L}", pl.solver, nlp, opts)
        except RuntimeError as exc:
            raise _option_error(pl.solver, dict(pl.options), str(exc)) from None
        self._cold = _Buffered(self.solver)
        # sqpmethod stops on absolute tolerances (tol_du on the Lagrangian's gradient), so
        # where more than one target is expected in Q per step its windows are solved with
        # the weights scaled down to one: the same accuracy per target, and about as many
        # iterations, for 1 target or 10.  A positive factor does not move the optimum.
        # (Scaling up as well would only chase targets that have all but left Q.)  IPOPT's
        # test already scales the dual infeasibility by the multipliers' size; there it
        # gained nothing.
        self.normalise = pl.solver == "sqpmethod"
        self._warm: _Buffered | None = None
        if pl.solver == "ipopt" and pl.strategy != "full":
            # A twin that starts from the previous solve's multipliers with a small barrier
            # parameter: IPOPT then needs about a third fewer iterations per step.
            self._warm = _Buffered(ca.nlpsol(f"p1_window{L}_warm", "ipopt", nlp,
                                             {**opts, **IPOPT_WARM_START, **pl.options}))
        self._last = self._cold
        self._bounds_cache: dict[int, tuple[np.ndarray, ...]] = {}
        self.build_s = time.perf_counter() - t0

    def stats(self) -> dict[str, Any]:
        """The solver's statistics of the last :meth:`solve`."""
        return self._last.stats()

    def multipliers(self) -> tuple[np.ndarray, np.ndarray]:
        """The last solve's multipliers of the bounds and of the constraints (copies)."""
        return self._last.io["lam_x"].copy(), self._last.io["lam_g"].copy()

    def shift_multipliers(self, lam_x: np.ndarray, lam_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers moved one step on, like :func:`_shift` moves the primal guess."""
        L, k = self.length, self._nx_states
        parts = [lam_x[:k].reshape(L, -1), lam_x[k:].reshape(L, -1), lam_g.reshape(L, -1)]
        moved = [np.concatenate([a[1:], a[-1:]]).ravel() for a in parts]
        return np.concatenate(moved[:2]), moved[2]

    def _bounds(self, active: int) -> tuple[np.ndarray, ...]:
        """Bounds of x and g when the first ``active`` steps are live (cached: at most L sets)."""
        if active not in self._bounds_cache:
            self._bounds_cache[active] = self._make_bounds(active)
        return self._bounds_cache[active]

    def _make_bounds(self, active: int) -> tuple[np.ndarray, ...]:
        sc, L, n, d, r = self.scenario, self.length, self.n, self.d, self.r
        lo, hi = sc.region.lower, sc.region.upper
        s_lo = np.full((L, n, d), -np.inf)
        s_hi = np.full((L, n, d), np.inf)
        if self.identity_position:
            s_lo[:active] = lo
            s_hi[:active] = hi
        u_lo = np.broadcast_to(sc.dynamics.u_lower, (L, n, r)).copy()
        u_hi = np.broadcast_to(sc.dynamics.u_upper, (L, n, r)).copy()
        # steps past the end: inputs fixed (coasting), so those variables are determined
        coast = np.clip(0.0, sc.dynamics.u_lower, sc.dynamics.u_upper)
        u_lo[active:] = coast
        u_hi[active:] = coast
        lbx = np.concatenate([s_lo.ravel(), u_lo.ravel()])
        ubx = np.concatenate([s_hi.ravel(), u_hi.ravel()])
        lbg, ubg = [], []
        for t in range(L):
            on = t < active
            lbg.append(np.zeros(n * d))
            ubg.append(np.zeros(n * d))
            if not self.identity_position:
                lbg.append(np.tile(lo, n) if on else np.full(n * sc.dim, -np.inf))
                ubg.append(np.tile(hi, n) if on else np.full(n * sc.dim, np.inf))
            rr = sc.collision_radius**2
            lbg.append(np.full(len(self.pairs), rr if on else -np.inf))
            ubg.append(np.full(len(self.pairs), np.inf))
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)

    def pack(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Decision vector from states ``(L, n, d)`` and inputs ``(L, n, r)``."""
        return np.concatenate([np.ravel(states), np.ravel(inputs)])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self._nx_states
        return x[:k].reshape(self.length, self.n, self.d), x[k:].reshape(self.length, self.n, self.r)

    def solve(self, s_prev: np.ndarray, weights: np.ndarray, active: int, x0: np.ndarray,
              warm: tuple[np.ndarray, np.ndarray] | None = None) -> WindowSolution:
        """Solve the window from states ``s_prev`` ``(n, d)`` with weights ``(>= active, K)``.

        Only the first ``active`` steps carry weight and constraints (later rows are ignored).
        ``warm``: multipliers ``(lam_x, lam_g)`` to start from (used by IPOPT's warm-start
        twin; ignored by solvers without one).
        """
        lbx, ubx, lbg, ubg = self._bounds(active)
        solver = self._cold if warm is None or self._warm is None else self._warm
        io = solver.io
        ns = s_prev.size
        io["p"][:ns] = np.ravel(s_prev)
        W = io["p"][ns:].reshape(self.length, -1)       # vec of (K, L) = rows of (L, K)
        W[:active] = weights[:active]
        W[active:] = 0.0
        if self.normalise:
            mass = float(W[:active].sum()) / active
            if mass > 1.0:
                W[:active] *= 1.0 / mass
        np.clip(x0, lbx, ubx, out=io["x0"])
        x0 = io["x0"].copy()
        for name, value in zip(("lbx", "ubx", "lbg", "ubg"), (lbx, ubx, lbg, ubg), strict=True):
            io[name][:] = value
        if warm is not None and solver is self._warm:
            io["lam_x0"][:], io["lam_g0"][:] = warm
        self._last = solver
        t0 = time.perf_counter()
        stats: dict[str, Any]
        try:
            solver.evaluate()
            x = io["x"].copy()
        except RuntimeError as exc:  # a solver that throws instead of returning a status
            x, stats = x0, {"return_status": f"exception: {str(exc).strip()[:120]}", "success": False}
        else:
            try:
                stats = solver.stats()
            except RuntimeError:  # e.g. sqpmethod stopped by a failed convexification
                stats = {"return_status": "no_status", "success": False}
        elapsed = time.perf_counter() - t0
        status, raw = st.classify(stats)
        states, inputs = self.unpack(x)
        record = StepRecord(status, raw, int(stats.get("iter_count", 0)), elapsed)
        return WindowSolution(states, inputs, record)


#: Window problems kept for reuse, per thread (a CasADi solver is not re-entrant), oldest dropped first.
_PROBLEMS = threading.local()
_KEEP_PROBLEMS = 8


def _problem_key(scenario: Scenario, objective: CoverageObjective, length: int) -> tuple[object, ...]:
    """Everything a :class:`WindowProblem` reads from its scenario and objective."""
    sc, dyn, pl = scenario, scenario.dynamics, scenario.planner
    arrays = (dyn.A, dyn.B, dyn.C, dyn.u_lower, dyn.u_upper, sc.region.lower, sc.region.upper,
              *objective.quad.axes, objective.lams, objective.f0s)
    return (length, sc.n_pursuers, float(sc.collision_radius), pl.solver, pl.strategy, pl.max_iter,
            repr(sorted(pl.options.items())), tuple(np.asarray(a, dtype=float).tobytes() for a in arrays),
            tuple(np.shape(a) for a in arrays))


def window_problem(scenario: Scenario, objective: CoverageObjective, length: int) -> WindowProblem:
    """A :class:`WindowProblem`, built once per problem shape and kept for the thread.

    Solving does not change a window problem (states, weights and warm starts are its
    inputs), so a later run of the same shape -- the same dynamics, region, sensors,
    grid, window length and solver settings -- reuses it instead of building it again;
    its ``build_s`` is then the time of the lookup.
    """
    t0 = time.perf_counter()
    cache: dict[tuple[object, ...], WindowProblem] = _PROBLEMS.__dict__.setdefault("cache", {})
    key = _problem_key(scenario, objective, length)
    problem = cache.pop(key, None)
    if problem is None:
        problem = WindowProblem(scenario, objective, length)
        built = problem.build_s
    else:
        built = time.perf_counter() - t0
    cache[key] = problem                       # most recently used last
    while len(cache) > _KEEP_PROBLEMS:
        cache.pop(next(iter(cache)))
    problem.build_s = built
    return problem


def _casadi_reason(text: str) -> str:
    """The informative line of a CasADi error, without its source-file prefix."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    keys = ("Unknown option", "No such", "mismatch", "Invalid", "not")
    line = next((ln for ln in lines if any(k in ln for k in keys)), lines[-1] if lines else "rejected")
    return re.sub(r"^\S*\.(?:cpp|hpp):\d+:\s*", "", line)[:160]


def check_solver_options(scenario: Scenario) -> None:
    """Raise :class:`ScenarioError` naming the ``planner.options`` entry that CasADi rejects.

    Builds a one-variable NLP with the scenario's solver and options (cheap); used by
    ``pursuit-nlp validate`` so that a bad option is caught without planning.
    """
    pl = scenario.planner
    if not pl.options:
        return
    x = ca.MX.sym("x")
    try:
        ca.nlpsol("probe", pl.solver, {"x": x, "f": x**2}, dict(pl.options))
    except RuntimeError as exc:
        raise _option_error(pl.solver, dict(pl.options), str(exc)) from None


def _option_error(solver: str, options: dict[str, Any], text: str) -> ScenarioError:
    """Name the option that CasADi rejected, by trying the user's options one at a time."""
    x = ca.MX.sym("x")
    for key, value in options.items():
        try:
            ca.nlpsol("probe", solver, {"x": x, "f": x**2}, {key: value})
        except RuntimeError as exc:
            return ScenarioError(f"planner.options.{key}", f"rejected by CasADi {solver}: {_casadi_reason(str(exc))}")
    return ScenarioError("planner.options", f"rejected by CasADi {solver}: {_casadi_reason(text)}")


def _with_gradient(value: ca.Function, gradient: ca.Function) -> ca.Function:
    """``value`` with its Jacobian supplied by ``gradient`` (compiled code has no AD of its own).

    Only ``P`` is differentiable; ``W`` is a parameter of the NLP.
    """
    P = ca.MX.sym("P", value.sparsity_in(0))
    W = ca.MX.sym("W", value.sparsity_in(1))
    out = ca.MX.sym("out_H", 1)
    jac = ca.Function("jac_coverage_ad", [P, W, out], [gradient(P, W)[1].T, ca.MX(1, W.numel())],
                      ["P", "W", "out_H"], ["jac_H_P", "jac_H_W"])
    return ca.Function("coverage_ad", [P, W], [value(P, W)], ["P", "W"], ["H"],
                       {"custom_jacobian": jac, "jac_penalty": 0, "is_diff_in": [True, False]})


@dataclass
class Plan:
    """The outcome of P1 over all steps."""

    states: np.ndarray                 # (T+1, n, d)
    inputs: np.ndarray                 # (T, n, r)
    records: list[StepRecord] = field(default_factory=list)
    build_s: float = 0.0
    solve_s: float = 0.0


def _shift(states: np.ndarray, inputs: np.ndarray, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The previous window moved one step on: drop the first step, and end it with the
    window's last input once more (for ``greedy``: the step just taken, repeated; pursuers
    that follow their targets keep much of their heading, which saves iterations)."""
    u_last = inputs[-1:]
    s = np.concatenate([states[1:], (states[-1] @ A.T + u_last[0] @ B.T)[None]], axis=0)
    u = np.concatenate([inputs[1:], u_last], axis=0)
    return s, u


def _coast(scenario: Scenario, s0: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
    """States and inputs of ``length`` steps with zero input (clipped into U) from ``s0``."""
    dyn = scenario.dynamics
    u = np.broadcast_to(np.clip(0.0, dyn.u_lower, dyn.u_upper), (length, s0.shape[0], dyn.input_dim)).copy()
    states = np.empty((length,) + s0.shape)
    s = s0
    for k in range(length):
        s = s @ dyn.A.T + u[k] @ dyn.B.T
        states[k] = s
    return states, u


class _Repair:
    """Feasible fallbacks for a step whose solve failed (built lazily, only when needed)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._nlp: Any = None

    def feasible(self, s_prev: np.ndarray, s: np.ndarray, u: np.ndarray) -> bool:
        return max(step_violation(self.scenario, s_prev, s, u).values()) <= TOL

    def least_motion(self, s_prev: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Closest feasible step to ``target`` positions (an NLP with the same constraints)."""
        sc = self.scenario
        dyn = sc.dynamics
        n, d, r = sc.n_pursuers, dyn.state_dim, dyn.input_dim
        if self._nlp is None:
            u = ca.MX.sym("u", n * r)
            sp = ca.MX.sym("sp", n * d)
            tgt = ca.MX.sym("tgt", n * sc.dim)
            s = [ca.mtimes(ca.DM(dyn.A), sp[i * d : (i + 1) * d]) + ca.mtimes(ca.DM(dyn.B), u[i * r : (i + 1) * r]) for i in range(n)]
            pos = [ca.mtimes(ca.DM(dyn.C), s[i]) for i in range(n)]
            f = sum(ca.sumsqr(pos[i] - tgt[i * sc.dim : (i + 1) * sc.dim]) for i in range(n)) + 1e-6 * ca.sumsqr(u)
            g = pos + [ca.sumsqr(pos[i] - pos[j]) for i in range(n) for j in range(i + 1, n)]
            self._nlp = ca.nlpsol("p1_repair", "ipopt", {"x": u, "p": ca.vertcat(sp, tgt), "f": f, "g": ca.vertcat(*g)},
                                  {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 500})
        npairs = n * (n - 1) // 2
        lbg = np.concatenate([np.tile(sc.region.lower, n), np.full(npairs, sc.collision_radius**2)])
        ubg = np.concatenate([np.tile(sc.region.upper, n), np.full(npairs, np.inf)])
        lbx, ubx = np.tile(dyn.u_lower, n), np.tile(dyn.u_upper, n)
        sol = self._nlp(x0=np.clip(0.0, lbx, ubx), p=np.concatenate([s_prev.ravel(), target.ravel()]),
                        lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        u_opt = np.asarray(sol["x"]).ravel().reshape(n, r)
        s_new = s_prev @ dyn.A.T + u_opt @ dyn.B.T
        return (s_new, u_opt) if self.feasible(s_prev, s_new, u_opt) else None

    def step(self, s_prev: np.ndarray, candidates: list[tuple[str, np.ndarray, np.ndarray]],
             target: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
        """The first feasible candidate, else the closest feasible step to ``target``."""
        dyn = self.scenario.dynamics
        for name, s, u in candidates:
            if self.feasible(s_prev, s, u):
                return name, s, u
        u0 = np.clip(np.zeros((s_prev.shape[0], dyn.input_dim)), dyn.u_lower, dyn.u_upper)
        s0 = s_prev @ dyn.A.T + u0 @ dyn.B.T
        if self.feasible(s_prev, s0, u0):
            return "hold", s0, u0
        fixed = self.least_motion(s_prev, target)
        if fixed is not None:
            return "repair", fixed[0], fixed[1]
        name, s, u = candidates[0]
        return "none_feasible", s, u


def plan(scenario: Scenario, objective: CoverageObjective, weights: np.ndarray,
         progress: Any = None, *, steps: int | None = None) -> Plan:
    """Solve P1 with the scenario's planner settings.

    Parameters
    ----------
    scenario
        The scenario (its ``planner`` section picks strategy, horizon and solver).
    objective
        The coverage objective.
    weights
        Coverage weights of every step, shape ``(T+1, K)``.
    progress
        Optional callable ``progress(n_steps_done)`` called after each applied step.
    steps
        Plan only the first ``T = steps`` steps (default: the scenario's ``steps``).

    Returns
    -------
    Plan
        States ``(T+1, n, d)``, inputs ``(T, n, r)`` and one record per applied step.
    """
    sc = scenario
    T = sc.steps if steps is None else min(int(steps), sc.steps)
    pl = sc.planner
    L = {"greedy": 1, "receding": min(pl.horizon, T), "full": T}[pl.strategy]
    problem = window_problem(sc, objective, L)
    dyn = sc.dynamics
    n, d, r = sc.n_pursuers, dyn.state_dim, dyn.input_dim
    repair = _Repair(sc)
    states = np.empty((T + 1, n, d))
    inputs = np.empty((T, n, r))
    states[0] = sc.initial_states
    records: list[StepRecord] = []
    s_guess: np.ndarray
    u_guess: np.ndarray
    if L > 1:
        # a window of several steps (full's one, receding's first) starts from the greedy
        # plan over its steps: a feasible trajectory that already follows the targets.
        # From a coasting start sqpmethod stalls far away on long windows (fig4 receding
        # h = 30: 16 s, 3 steps not converged, below greedy).  The greedy plan is only a
        # guess, so it is made by the solver that is fastest on one-step problems
        # (sqpmethod: a few iterations of ~0.3 ms, where IPOPT's interior point needs ~10),
        # without the options meant for the main solver.
        with warnings.catch_warnings():  # the warm start's own trouble is not the result's
            warnings.simplefilter("ignore", SolverWarning)
            warm = plan(sc.with_planner(strategy="greedy", horizon=1, solver="sqpmethod", options={}),
                        objective, weights, steps=L)
        s_guess, u_guess = warm.states[1:].copy(), warm.inputs.copy()
        warm_s = warm.build_s + warm.solve_s
    else:
        s_guess, u_guess = _coast(sc, states[0], L)
        warm_s = 0.0
    solve_s = warm_s
    lam_guess: tuple[np.ndarray, np.ndarray] | None = None
    t = 0
    while t < T:
        active = min(L, T - t)
        Wwin = weights[t + 1 : t + 1 + active]
        sol = problem.solve(states[t], Wwin, active, problem.pack(s_guess, u_guess), warm=lam_guess)
        solve_s += sol.record.solve_s
        if sol.record.status not in st.CONVERGED and (t > 0 or (L > 1 and pl.strategy == "receding")):
            # a warm start (the shifted plan, or receding's first greedy guess) can leave an
            # SQP stuck; try once more from coasting
            retry = problem.solve(states[t], Wwin, active, problem.pack(*_coast(sc, states[t], L)))
            solve_s += retry.record.solve_s
            retry.record.iterations += sol.record.iterations
            if retry.record.status in st.CONVERGED:
                sol = retry
        apply = active if pl.strategy == "full" else 1
        good = sol.record.status in st.CONVERGED
        prev_s, prev_u = s_guess, u_guess
        for k in range(apply):
            cands = [("iterate", sol.states[k], sol.inputs[k])]
            if not good and pl.strategy != "full" and t > 0:
                cands.append(("previous_plan", prev_s[k], prev_u[k]))
            if good and repair.feasible(states[t], sol.states[k], sol.inputs[k]):
                name, s_new, u_new = None, sol.states[k], sol.inputs[k]
            else:
                name, s_new, u_new = repair.step(states[t], cands, sol.states[k] @ dyn.C.T)
                if name == "iterate" and not good:
                    name = "iterate_feasible"
            # apply exactly what the pursuers can do: inputs inside U, states from the dynamics
            u_new = np.clip(u_new, dyn.u_lower, dyn.u_upper)
            s_new = states[t] @ dyn.A.T + u_new @ dyn.B.T
            rec = sol.record if k == 0 else StepRecord(sol.record.status, sol.record.raw_status, 0, 0.0)
            records.append(StepRecord(rec.status, rec.raw_status, rec.iterations, rec.solve_s, name))
            if name is not None:
                good = False  # later steps of a full plan no longer match the dynamics
            states[t + 1] = s_new
            inputs[t] = u_new
            t += 1
            if progress is not None:
                progress(t)
        if t < T:
            s_guess, u_guess = _shift(sol.states, sol.inputs, dyn.A, dyn.B)
            lam_guess = None              # the multipliers are worth starting from only after a clean solve
            if good:
                lam = problem.multipliers()
                lam_guess = problem.shift_multipliers(*lam) if L > 1 else lam
    failed = [i + 1 for i, rec in enumerate(records) if rec.status not in st.CONVERGED]
    if failed and pl.strategy == "full" and L > 1:
        # a full window that did not converge may end below the greedy plan it started
        # from (a stalled SQP, say); that plan is feasible, so the better of the two is kept
        C, W = dyn.C.T, weights[1 : T + 1]
        if objective.values(W, warm.states[1:] @ C).sum() > objective.values(W, states[1:] @ C).sum():
            states, inputs = warm.states.copy(), warm.inputs.copy()
            records = [StepRecord(r.status, r.raw_status, r.iterations, r.solve_s, "warm_start") for r in records]
    if failed:
        shown = ", ".join(map(str, failed[:10])) + (" ..." if len(failed) > 10 else "")
        warnings.warn(f"{len(failed)} of {len(records)} steps did not converge (steps {shown})", SolverWarning, stacklevel=2)
    return Plan(states, inputs, records, problem.build_s, solve_s)

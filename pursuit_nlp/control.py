"""P2: the least-effort inputs that realise a planned trajectory.

.. math::

    \\min_{u} \\sum_t u_t^\\top P_t u_t \\quad \\text{s.t.} \\quad
    B_p u_t = s_t - A_p s_{t-1}, \\qquad u_t \\in \\mathcal{U}^n

with ``P_t = I_n kron W`` (``W`` the scenario's ``control.weight``).  One sparse QP over
every step and pursuer, solved by OSQP through :func:`qpsolvers.solve_problem`.

When ``B_p`` has full column rank (as in the paper, and for the double integrator) the
equality constraints leave a single feasible input per step and pursuer, so that point is
the QP's answer whatever the weight: it is computed directly (least squares) and used
when it lies in U and reproduces the plan; otherwise, and whenever ``B_p`` has more
columns than rank, OSQP solves the QP.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sp  # qpsolvers depends on scipy; OSQP takes sparse matrices

from .scenario import PursuerDynamics, Scenario

__all__ = ["RESIDUAL_TOL", "ControlSolution", "synthesize_controls"]

#: Largest ``|B u_t - (s_t - A s_{t-1})|`` for which P2's inputs reproduce the plan.
RESIDUAL_TOL = 1e-8


@dataclass
class ControlSolution:
    """P2's answer: the inputs and how well they reproduce the trajectory."""

    controls: np.ndarray  # (T, n, r)
    found: bool
    residual: float  # max |B u_t - (s_t - A s_{t-1})|
    effort: np.ndarray  # (n,) 2-norm of each pursuer's input sequence
    solve_s: float
    osqp_status: str = ""  # OSQP's status, or "unique" when B's full column rank pinned the inputs


def synthesize_controls(
    scenario: Scenario,
    states: np.ndarray,
    guess: np.ndarray | None = None,
    *,
    qp: bool = False,
    max_iter: int = 4000,
) -> ControlSolution:
    """Solve P2 for states ``(T+1, n, d)``.

    ``guess`` (optional, ``(T, n, r)``): inputs to warm-start OSQP from, e.g. the planner's.
    The answer does not depend on it (P2 is strictly convex); OSQP's ADMM only needs fewer
    iterations when inputs sit on their bounds.  ``qp``: solve the QP with OSQP even when
    ``B``'s full column rank pins the inputs (the module's docstring); ``max_iter``: OSQP's
    iteration limit.

    Returns
    -------
    ControlSolution
        ``found`` is False (and the controls NaN) when OSQP fails.
    """
    dyn = scenario.dynamics
    if dyn.mixed:
        return _per_model(scenario, states, guess, qp, max_iter)
    return _synthesize(dyn, scenario.control_weight, states, guess, qp, max_iter)


def _per_model(
    scenario: Scenario, states: np.ndarray, guess: np.ndarray | None, qp: bool, max_iter: int
) -> ControlSolution:
    """P2 of a mixed fleet: one QP per model, on its pursuers' own coordinates (P2 has no
    coupling between pursuers), put back in the fleet's padded inputs."""
    dyn = scenario.dynamics
    T, n = states.shape[0] - 1, states.shape[1]
    u = np.zeros((T, n, dyn.input_dim))
    effort = np.empty(n)
    found, residual, elapsed, statuses = True, 0.0, 0.0, []
    for model, who in dyn.groups(n):
        d, r = model.state_dim, model.input_dim
        own = None if guess is None else guess[:, who, :r]
        weight = scenario.control_weight[:r, :r]  # a number's: its sizes differ only then
        part = _synthesize(model, weight, states[:, who, :d], own, qp, max_iter)
        u[:, who, :r] = part.controls
        effort[who] = part.effort
        found &= part.found
        residual = max(residual, part.residual)
        elapsed += part.solve_s
        statuses.append(part.osqp_status)
    status = statuses[0] if len(set(statuses)) == 1 else ", ".join(statuses)
    return ControlSolution(u, found, residual, effort, elapsed, status)


def _synthesize(
    dyn: PursuerDynamics,
    weight: np.ndarray,
    states: np.ndarray,
    guess: np.ndarray | None,
    qp: bool,
    max_iter: int,
) -> ControlSolution:
    """P2 for pursuers that all follow ``dyn`` (states ``(T+1, n, d)``)."""
    T, n = states.shape[0] - 1, states.shape[1]
    d, r = dyn.state_dim, dyn.input_dim
    blocks = T * n
    delta = (states[1:] - states[:-1] @ dyn.A.T).reshape(blocks * d)
    # bounds widened by a hair, so that round-off in the states cannot make the QP infeasible;
    # the answer is clipped back into U and the residual reports what that costs
    slack = 1e-9 * np.maximum(1.0, np.abs(np.concatenate([dyn.u_lower, dyn.u_upper])).max())
    if not qp:
        pinned = _pinned(dyn, delta.reshape(T, n, d), slack)
        if pinned is not None:
            return pinned
    # the weight scaled to a largest eigenvalue of one (a positive factor does not move the
    # answer, and OSQP's tolerances are absolute), and a tiny ridge that keeps the QP
    # strictly convex when the weight is only semidefinite
    weight = np.asarray(weight, dtype=float)
    top = float(np.max(np.abs(np.linalg.eigvalsh(weight)), initial=0.0))
    weight = weight / (top if top > 0 else 1.0) * 2.0 + 1e-12 * np.eye(
        r
    )  # (2 W overflows at 1e308)
    P = sp.kron(sp.identity(blocks), sp.csc_matrix(weight), format="csc")
    A = sp.kron(sp.identity(blocks), sp.csc_matrix(dyn.B), format="csc")
    problem = qpsolvers.Problem(
        P,
        np.zeros(blocks * r),
        A=A,
        b=delta,
        lb=np.tile(dyn.u_lower - slack, blocks),
        ub=np.tile(dyn.u_upper + slack, blocks),
    )
    t0 = time.perf_counter()
    with warnings.catch_warnings():  # 'solved inaccurate' is judged below, by the residual
        warnings.filterwarnings("ignore", message="OSQP exited with status", category=UserWarning)
        sol = qpsolvers.solve_problem(
            problem,
            solver="osqp",
            eps_abs=1e-9,
            eps_rel=1e-9,
            polishing=True,
            max_iter=max_iter,
            verbose=False,
            raise_error=False,
            initvals=None
            if guess is None
            else np.clip(np.asarray(guess, dtype=float).ravel(), problem.lb, problem.ub),
        )
    elapsed = time.perf_counter() - t0
    info = sol.extras.get("info")
    osqp_status = str(getattr(info, "status", "solved" if sol.found else "failed"))
    if sol.x is None or not np.all(np.isfinite(sol.x)):
        u = np.full((T, n, r), np.nan)
        return ControlSolution(u, False, float("inf"), np.full(n, np.nan), elapsed, osqp_status)
    # OSQP calls tight tolerances 'solved inaccurate' when it cannot certify them: the answer
    # counts when its own residual, checked here, is small (and not when OSQP alone says so)
    return _solution(dyn, delta.reshape(T, n, d), sol.x.reshape(T, n, r), elapsed, osqp_status)


def _pinned(dyn: PursuerDynamics, delta: np.ndarray, slack: float) -> ControlSolution | None:
    """The one input of each step when ``B`` has full column rank (the constraints pin it),
    if it lies in U and reproduces the plan; else None (the QP decides)."""
    T, n, d = delta.shape
    r = dyn.input_dim
    if np.linalg.matrix_rank(dyn.B) != r:
        return None
    t0 = time.perf_counter()
    pinned = np.linalg.lstsq(dyn.B, delta.reshape(T * n, d).T, rcond=None)[0].T.reshape(T, n, r)
    if not np.all((pinned >= dyn.u_lower - slack) & (pinned <= dyn.u_upper + slack)):
        return None
    solution = _solution(dyn, delta, pinned, time.perf_counter() - t0, "unique")
    return solution if solution.found else None


def _solution(
    dyn: PursuerDynamics, delta: np.ndarray, u: np.ndarray, elapsed: float, status: str
) -> ControlSolution:
    """Inputs ``(T, n, r)`` clipped into U, with the residual against ``delta`` ``(T, n, d)``
    (``s_t - A s_(t-1)``), their effort and whether they reproduce the plan."""
    u = np.clip(u, dyn.u_lower, dyn.u_upper)
    residual = float(np.max(np.abs(u @ dyn.B.T - delta), initial=0.0))
    effort = np.linalg.norm(u.transpose(1, 0, 2).reshape(u.shape[1], -1), axis=1)
    return ControlSolution(u, residual <= RESIDUAL_TOL, residual, effort, elapsed, status)

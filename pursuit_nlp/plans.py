"""Braking plans: one pursuer's by an LP, the whole fleet's, and their check by re-simulation.

:func:`braking_plan` brings one pursuer to rest inside a box within a number of steps,
moving it as little as possible (one LP, :func:`~pursuit_nlp.braking.braking_lp`).

A :class:`Plan` is what keeps an inertial fleet safe: inputs for some steps, then an input
held forever that keeps every pursuer at rest.  It is trusted only after
:func:`plan_violation` has re-simulated it in NumPy from the fleet's actual states (its
inputs clipped into U first, so that it is exactly what the pursuers can do) and found every
position in Q and every two pursuers ``collision_radius`` apart, up to the package's
tolerance, over its own steps and over :data:`HOLD_CHECK` held steps after them (or to the
end of the run): a rest state is exact only up to round-off, and holding it drifts.  The
planner applies a plan's steps with the same floating-point operations as the check, so the
steps it applies are the ones checked.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .braking import braking_lp, linprog
from .constraints import TOL, pairs
from .linear_models import LinearModel
from .scenario import PursuerDynamics, Scenario
from .zones import clearance_violation

__all__ = [
    "HOLD_CHECK",
    "BrakingPlan",
    "Plan",
    "braking_plan",
    "fleet_plan",
    "plan_violation",
    "settled",
    "simulate",
]

#: Held steps after a plan's own steps that its check covers (or to the end of the run).
HOLD_CHECK = 1024
#: A held step that moves a state by at most this (relative to its size) holds it at rest:
#: what round-off leaves of an exact rest.
REST_TOL = 1e-12


@dataclass
class Plan:
    """Inputs ``(k, n, r)`` for the next ``k`` steps, then ``hold`` ``(n, r)`` for ever."""

    inputs: np.ndarray
    hold: np.ndarray

    def first(self) -> np.ndarray:
        """The input of the next step ``(n, r)``."""
        return self.inputs[0] if len(self.inputs) else self.hold

    def moved(self, steps: int = 1) -> Plan:
        """The plan ``steps`` steps on (what is left of it after they are applied)."""
        return Plan(self.inputs[steps:], self.hold)

    def padded(self, length: int) -> np.ndarray:
        """Its first ``length`` inputs ``(length, n, r)``, the held input repeated as needed."""
        extra = max(0, length - len(self.inputs))
        return np.concatenate(
            [self.inputs[:length], np.broadcast_to(self.hold, (extra, *self.hold.shape))]
        )

    def of(self, who: list[int]) -> Plan:
        """The plan of the pursuers ``who`` alone."""
        return Plan(self.inputs[:, who], self.hold[who])

    def clipped(self, dynamics: PursuerDynamics) -> Plan:
        """The plan with its inputs clipped into U (what the pursuers can do)."""
        lo, hi = dynamics.u_lower, dynamics.u_upper
        return Plan(np.clip(self.inputs, lo, hi), np.clip(self.hold, lo, hi))


def simulate(dynamics: PursuerDynamics, s: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """States ``(k, n, d)`` after each of ``inputs`` ``(k, n, r)`` from ``s``, step by step
    (the same operations as the planner's applied steps)."""
    out = np.empty((len(inputs), *s.shape))
    for k, u in enumerate(inputs):
        s = dynamics.step(s, u)
        out[k] = s
    return out


@functools.lru_cache(maxsize=32)
def _rest_solver(dynamics: PursuerDynamics, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each of ``n`` pursuers' rest rows ``E`` ``(n, k, d + r)`` (zero rows padding a mixed
    fleet's models to the most rows) and the pseudo-inverse ``(n, r, k)`` of their input
    columns: worked out once per model (a fleet of one model has one, broadcast)."""
    d = dynamics.state_dim
    rows = [dynamics.rest_equations(i) for i in range(n if dynamics.mixed else 1)]
    E = np.zeros((len(rows), max(len(r) for r in rows), rows[0].shape[1]))
    for i, r in enumerate(rows):
        E[i, : len(r)] = r
    pinv = np.linalg.pinv(E[..., d:])
    return np.broadcast_to(E, (n, *E.shape[1:])), np.broadcast_to(pinv, (n, *pinv.shape[1:]))


def settled(
    dynamics: PursuerDynamics, s: np.ndarray, plan: Plan, states: np.ndarray | None = None
) -> Plan:
    """``plan`` as the pursuers fly it from ``s``: its inputs clipped into U, and each held
    input the one that holds where those inputs end, solved from its rest rows (least
    squares, clipped into U) where that holds it at rest (to :data:`REST_TOL`) and the
    plan's own does not (a plan that does not end at rest keeps its own).  The LPs and
    NLPs keep rest only to their tolerance (1e-9 or so), and held for ever such an input
    drifts, without bound for an unstable ``A`` (``x+ = 1.3 x + 0.2 u`` held by ``u = -2``
    from ``x = 4/3 - 3e-10``, where ``-1.9999999995`` holds): its plan would be refused.
    ``states``: the clipped plan's states from ``s``, when the caller has them."""
    plan = plan.clipped(dynamics)
    n, d = s.shape[0], dynamics.state_dim
    if states is None:
        states = simulate(dynamics, s, plan.inputs)
    end = states[-1] if len(states) else s
    E, pinv = _rest_solver(dynamics, n)
    off = np.einsum("ikd,id->ik", E[..., :d], end)
    exact = np.clip(-np.einsum("irk,ik->ir", pinv, off), dynamics.u_lower, dynamics.u_upper)
    drift = [
        np.abs(off + np.einsum("ikr,ir->ik", E[..., d:], u)).max(axis=1) for u in (exact, plan.hold)
    ]
    rest = drift[0] <= REST_TOL * np.maximum(1.0, np.abs(end).max(axis=1))
    return Plan(plan.inputs, np.where((rest & (drift[0] < drift[1]))[:, None], exact, plan.hold))


def _step_violation(sc: Scenario, p: np.ndarray) -> float:
    """The largest violation of Q, of its keep-out zones and of the collision radius by
    positions ``(..., n, m)``."""
    lo, hi = sc.region.lower, sc.region.upper
    worst = float(np.max(np.maximum(lo - p, p - hi), initial=0.0))
    if sc.region.keep_out:
        worst = max(worst, clearance_violation(sc.region.keep_out, p))
    n, r = p.shape[-2], sc.collision_radius
    if r > 0 and n > 1:
        i, j = pairs(n)
        gaps = np.sqrt(((p[..., i, :] - p[..., j, :]) ** 2).sum(axis=-1))
        worst = max(worst, r - float(gaps.min()))
    return worst if math.isfinite(worst) else math.inf


def _held(dynamics: PursuerDynamics, s: np.ndarray, u: np.ndarray, steps: int) -> np.ndarray:
    """Positions ``(steps, n, m)`` of holding ``u`` from ``s``, by powers of the held step
    (a few matrix products instead of ``steps`` small ones; one held step per pursuer, the
    fleet's ``A`` and ``B`` broadcast to each, a mixed fleet's its own)."""
    d, r, n = dynamics.state_dim, u.shape[1], s.shape[0]
    step = np.zeros((n, d + r, d + r))
    step[:, :d, :d], step[:, :d, d:], step[:, d:, d:] = dynamics.A, dynamics.B, np.eye(r)
    power = step.transpose(0, 2, 1)  # rows: z_(k+1) = z_k @ power, per pursuer
    z = np.concatenate([s, u], axis=1)[:, None, :]
    Z = (z @ power)[None]  # (k, n, 1, d + r)
    # a pursuer whose held step leaves its state where it is (to round-off) stays there: its
    # powers would only grow that round-off, without bound for an unstable A (x+ = 3.5 x + u
    # held by u = -2.5 x), and refuse every plan that ends at its rest
    moved = np.abs(Z[0, :, 0, :d] - s).max(axis=1)
    rest = moved <= REST_TOL * np.maximum(1.0, np.abs(s).max(axis=1))
    while len(Z) < steps:
        Z = np.concatenate([Z, Z @ power])
        power = power @ power
    p = dynamics.position(Z[:steps, :, 0, :d])
    if rest.any():
        p[:, rest] = dynamics.position(s)[rest]
    return p


def plan_violation(
    sc: Scenario, s: np.ndarray, plan: Plan, hold: int, states: np.ndarray | None = None
) -> float:
    """How far ``plan`` flown from ``s`` violates Q, its zones and the collision radius:
    at most :data:`~pursuit_nlp.constraints.TOL` exactly when it keeps them.

    Its own steps are simulated one by one, and their largest violation is returned when
    it is beyond the tolerance (enough to refuse the plan); else the ``min(hold,
    HOLD_CHECK)`` held steps after them are checked by :func:`_held` (with half the
    tolerance, for the round-off between the two ways).  Collisions while holding are
    bounded by how far each pursuer drifts from where it stopped: an over-estimate for a
    plan that does not end at rest, so such a plan may be refused when it is safe, never
    accepted when it is not.  ``inf`` for non-finite states.  ``states``: the plan's states
    from ``s`` (:func:`simulate`), when the caller has them.
    """
    dyn = sc.dynamics
    with np.errstate(all="ignore"):
        states = simulate(dyn, s, plan.inputs) if states is None else states
        worst = _step_violation(sc, dyn.position(states)) if len(states) else 0.0
        steps = min(hold, HOLD_CHECK)
        if steps <= 0 or worst > TOL:
            return worst
        last = states[-1] if len(states) else s
        p = _held(dyn, last, plan.hold, steps)
        stop = dyn.position(last)
        lo, hi = sc.region.lower, sc.region.upper
        region = float(np.max(np.maximum(lo - p, p - hi), initial=0.0))
        if sc.region.keep_out:  # held still or drifting: out of the zones all the while
            region = max(region, clearance_violation(sc.region.keep_out, p))
        drift = np.sqrt(((p - stop) ** 2).sum(axis=-1)).max(axis=0)
        apart = 0.0
        n = s.shape[0]
        if sc.collision_radius > 0 and n > 1:
            i, j = pairs(n)
            gaps = np.sqrt(((stop[i] - stop[j]) ** 2).sum(axis=-1)) - drift[i] - drift[j]
            apart = sc.collision_radius - float(gaps.min())
    held = max(region, apart)
    held = held if math.isfinite(held) else math.inf
    return max(worst, held + TOL / 2 if held > 0 else held)


@dataclass
class BrakingPlan:
    """Inputs ``(N, r)`` that bring a state to rest, the input ``hold`` that keeps it there,
    and ``overshoot``: 0, or how far the least bad plan leaves the box (then not a plan)."""

    inputs: np.ndarray
    hold: np.ndarray
    overshoot: float


def fleet_plan(dynamics: PursuerDynamics, plans: list[BrakingPlan]) -> Plan:
    """The fleet's plan of each pursuer's braking plan (``plans[i]`` in pursuer ``i``'s own
    inputs: a mixed fleet's padded with zeros to the fleet's)."""
    r = dynamics.input_dim
    inputs = np.zeros((len(plans[0].inputs), len(plans), r))
    hold = np.zeros((len(plans), r))
    for i, p in enumerate(plans):
        inputs[:, i, : p.hold.size] = p.inputs
        hold[i, : p.hold.size] = p.hold
    return Plan(inputs, hold)


def braking_plan(model: LinearModel, s0: np.ndarray, N: int) -> BrakingPlan | None:
    """A braking plan from ``s0`` within ``N`` steps that moves the position least.

    One LP: rest within ``N`` steps, every position in the model's box, minimising
    ``sum_k |C s_k - C s_0|_1`` (a compact plan is the likeliest to clear other pursuers).
    When there is none a second LP relaxes the box for ``k >= 1`` by ``t >= 0`` and the
    plan returned is the least ``t``'s, with ``overshoot = t`` (``inf``, and no plan, when it
    cannot stop within ``N`` steps at all).  None when an LP fails numerically.
    """
    from scipy.sparse import csr_matrix, eye, hstack, kron, vstack

    lp = braking_lp(model, N)
    d, m, nw = model.d, model.m, (N + 1) * model.m
    fixed = lp.bounds.copy()
    fixed[:d] = np.c_[s0, s0]
    positions = hstack([kron(eye(N + 1), model.C), csr_matrix((nw, lp.nz - (N + 1) * d))])
    spread = vstack([hstack([positions, -eye(nw)]), hstack([-positions, -eye(nw)])])
    p0 = np.tile(model.C @ s0, N + 1)
    A_ub = vstack([hstack([lp.A_ub, csr_matrix((lp.A_ub.shape[0], nw))]), spread], format="csr")
    A_eq = hstack([lp.A_eq, csr_matrix((lp.A_eq.shape[0], nw))], format="csr")
    c = np.r_[np.zeros(lp.nz), np.ones(nw)]
    res = linprog(
        c,
        A_ub=A_ub,
        b_ub=np.r_[lp.b_ub, p0, -p0],
        A_eq=A_eq,
        b_eq=lp.b_eq,
        bounds=np.vstack([fixed, np.tile([0.0, np.inf], (nw, 1))]),
    )
    overshoot = 0.0
    if res.status == 2:
        # the least overshoot: the box rows of k >= 1 relaxed by t
        relax = -np.r_[np.zeros(m), np.ones(N * m)]
        A_ub = hstack([lp.A_ub, np.r_[relax, relax][:, None]], format="csr")
        res = linprog(
            np.r_[np.zeros(lp.nz), 1.0],
            A_ub=A_ub,
            b_ub=lp.b_ub,
            A_eq=hstack([lp.A_eq, csr_matrix((lp.A_eq.shape[0], 1))], format="csr"),
            b_eq=lp.b_eq,
            bounds=np.vstack([fixed, [0.0, np.inf]]),
        )
        if res.status == 2:  # it cannot even stop within N steps
            hold = np.clip(0.0, model.u_lower, model.u_upper)
            return BrakingPlan(np.tile(hold, (N, 1)), hold, np.inf)
        if res.status != 0:  # (HiGHS gave up on it: the callers say it failed numerically)
            return None
        overshoot = float(res.fun)
    if res.status != 0:
        return None
    z = res.x
    inputs = np.clip(z[lp.inputs].reshape(N, model.r), model.u_lower, model.u_upper)
    return BrakingPlan(inputs, np.clip(z[lp.hold], model.u_lower, model.u_upper), overshoot)

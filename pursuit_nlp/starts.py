"""Starts a fleet with inertia can be kept safe from, and the braking plan that shows it.

A pursuer that starts at speed may be unable to stop before it leaves Q, and two pursuers
may be on a collision course they cannot brake or swerve out of: no planner can then keep
the constraints, so such a start is a scenario error naming ``pursuers.list[i].s0``
(:func:`check_safe_start`, called when a scenario is read or its pursuers changed).  A start
that can be kept safe has a fleet braking :class:`~pursuit_nlp.plans.Plan`
(:func:`initial_plan`), the planner's first fallback:

- each pursuer alone, one LP: brought to rest within ``2 N_b`` steps inside Q, moving as
  little as possible (:func:`~pursuit_nlp.braking.braking_plan`); when there is none the
  least overshoot is the message;
- the fleet: those compact plans, re-simulated and checked (:func:`~pursuit_nlp.plans.plan_violation`);
  when two of them come closer than the radius, an NLP over the fleet's braking inputs that
  maximises the smallest distance (IPOPT, started from the compact plans and from them
  pushed sideways, since a head-on start is a saddle point that the solver does not leave),
  and, if it falls short, the same NLP per conflicting pair, to name the pair.  An NLP is a
  local search: a pair it finds no way to separate is reported as "closest found".
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import replace
from typing import Any

import numpy as np

from .braking import LP_TOL
from .constraints import TOL, pairs
from .exceptions import ScenarioError
from .linear_models import LinearModel
from .plans import HOLD_CHECK, Plan, braking_plan, fleet_plan, plan_violation, settled, simulate
from .safety import analyse
from .scenario import Scenario
from .values import fingerprint
from .zones import signed_distance

__all__ = ["check_safe_start", "initial_plan", "start_horizon"]

_PLANS: dict[str, Plan] = {}
_LOCK = threading.Lock()
_KEEP = 64


def start_horizon(steps: int) -> int:
    """Steps a start may take to come to rest: twice the braking horizon ``steps``."""
    return 2 * steps


def _model(sc: Scenario, i: int) -> LinearModel:
    """Pursuer ``i``'s model on Q."""
    return LinearModel.of(sc.dynamics.model(i), sc.region.lower, sc.region.upper)


def _alone(sc: Scenario, S0: np.ndarray, N: int) -> Plan:
    """Each pursuer's compact braking plan (one LP each, in its own model); a ScenarioError
    for one that cannot stop inside Q."""
    plans = []
    scale = max(1.0, float(np.abs(sc.region.upper - sc.region.lower).max()))
    for i, s0 in enumerate(S0):
        model = _model(sc, i)
        s0 = s0[: model.d]
        plan = braking_plan(model, s0, N)
        if plan is None:
            raise ScenarioError(
                f"pursuers.list[{i}].s0",
                "the braking analysis failed numerically (rescale the model)",
            )
        if plan.overshoot > LP_TOL * scale:
            raise ScenarioError(f"pursuers.list[{i}].s0", _overshoot(model, s0, N, plan.overshoot))
        plans.append(plan)
    return settled(sc.dynamics, S0, fleet_plan(sc.dynamics, plans))


def _overshoot(model: LinearModel, s0: np.ndarray, N: int, over: float) -> str:
    """Why a start cannot be kept in Q: how far it leaves Q before it can stop (with a longer
    horizon when it cannot stop within ``N`` steps at all)."""
    steps = N
    while not np.isfinite(over) and steps < 64 * max(N, 1):
        steps *= 2
        plan = braking_plan(model, s0, steps)
        over = np.inf if plan is None else plan.overshoot
    head = "cannot be kept inside the region: braking as hard as [u_lower, u_upper] allows, it"
    if not np.isfinite(over):
        return f"{head} does not even stop within {steps} steps"
    return f"{head} still leaves the region by {over:.3g} before it can stop (within {steps} steps)"


def _separation_nlp(sc: Scenario, S0: np.ndarray, N: int) -> tuple[Any, dict[str, np.ndarray]]:
    """IPOPT over the braking plans of the pursuers ``S0`` (states and inputs of ``N`` steps,
    the held inputs) that maximises ``e``, the squared distance every two keep (capped a little
    above the radius's square), with positions in Q and rest at the end.  Returns the solver
    and its bounds; ``x = [states (N, k, d), inputs (N, k, r), holds (k, r), e]``."""
    import casadi as ca

    dyn, k = sc.dynamics, len(S0)
    d, r = dyn.state_dim, dyn.input_dim
    each = [dyn.matrices(i) for i in range(k)]
    A, B, C = ([ca.DM(m[a]) for m in each] for a in range(3))
    E = [ca.DM(dyn.rest_equations(i)) for i in range(k)]
    x = ca.SX.sym("x", N * k * (d + r) + k * r + 1)
    S = [[x[(t * k + i) * d : (t * k + i + 1) * d] for i in range(k)] for t in range(N)]
    base = N * k * d
    U = [
        [x[base + (t * k + i) * r : base + (t * k + i + 1) * r] for i in range(k)] for t in range(N)
    ]
    hold = [x[base + N * k * r + i * r : base + N * k * r + (i + 1) * r] for i in range(k)]
    e = x[-1]
    g, lbg, ubg = [], [], []
    for t in range(N):
        for i in range(k):
            prev = ca.DM(S0[i]) if t == 0 else S[t - 1][i]
            g += [
                S[t][i] - ca.mtimes(A[i], prev) - ca.mtimes(B[i], U[t][i]),
                ca.mtimes(C[i], S[t][i]),
            ]
            lbg += [np.zeros(d), sc.region.lower]
            ubg += [np.zeros(d), sc.region.upper]
        for i, j in itertools.combinations(range(k), 2):
            g.append(ca.sumsqr(ca.mtimes(C[i], S[t][i]) - ca.mtimes(C[j], S[t][j])) - e)
            lbg.append(np.zeros(1))
            ubg.append(np.full(1, np.inf))
    for i in range(k):
        g.append(ca.mtimes(E[i], ca.vertcat(S[-1][i], hold[i])))
        lbg.append(np.zeros(E[i].shape[0]))
        ubg.append(np.zeros(E[i].shape[0]))
    cap = (1.05 * sc.collision_radius) ** 2
    lo, hi = (np.broadcast_to(b, (k, r)).ravel() for b in (dyn.u_lower, dyn.u_upper))
    inputs = np.tile(lo, N + 1), np.tile(hi, N + 1)
    lbx = np.r_[np.full(N * k * d, -np.inf), inputs[0], 0.0]
    ubx = np.r_[np.full(N * k * d, np.inf), inputs[1], cap]
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 200}
    solver = ca.nlpsol("brake_apart", "ipopt", {"x": x, "f": -e, "g": ca.vertcat(*g)}, opts)
    bounds = {"lbx": lbx, "ubx": ubx, "lbg": np.concatenate(lbg), "ubg": np.concatenate(ubg)}
    return solver, bounds


def _apart(sc: Scenario, S0: np.ndarray, compact: Plan, N: int) -> tuple[Plan | None, float]:
    """A braking plan of the pursuers ``S0`` that keeps them apart (by the NLP), re-simulated
    and checked, or None; and the smallest distance of the best try."""
    solver, bounds = _separation_nlp(sc, S0, N)
    dyn, k, r = sc.dynamics, len(S0), sc.dynamics.input_dim
    centre = dyn.position(S0).mean(axis=0)
    best, closest = None, 0.0
    for push in (0.0, 0.5, -0.5):
        u0 = compact.padded(N).copy()  # (N, k, r)
        for i in range(k):
            side = dyn.position(S0)[i] - centre
            side = np.array([-side[1], side[0]]) if side.size == 2 else side
            norm = max(float(np.linalg.norm(side)), 1e-9)
            _, B, C = dyn.matrices(i)
            u0[:, i] += push * np.linalg.lstsq(C @ B, side / norm, rcond=None)[0]
        u0 = np.clip(u0, dyn.u_lower, dyn.u_upper)
        x0 = np.r_[simulate(dyn, S0, u0).ravel(), u0.ravel(), compact.hold.ravel(), 0.0]
        x = np.asarray(solver(x0=x0, **bounds)["x"]).ravel()
        base = N * k * dyn.state_dim
        inputs = x[base : base + N * k * r].reshape(N, k, r)
        plan = settled(dyn, S0, Plan(inputs, x[base + N * k * r : -1].reshape(k, r)))
        closest = max(closest, sc.collision_radius - _gap_violation(sc, S0, plan))
        if plan_violation(sc, S0, plan, HOLD_CHECK) <= TOL:
            best = plan
            break
    return best, closest


def _some(sc: Scenario, who: list[int]) -> Scenario:
    """The scenario of the pursuers ``who`` alone (for a mixed fleet, with their own models
    padded as the fleet's; any other fleet's model takes any number of pursuers)."""
    if not sc.dynamics.mixed:
        return sc
    pursuers = tuple(sc.pursuers[k] for k in who)
    return replace(sc, pursuers=pursuers, dynamics=sc.dynamics.part(who))


def _gap_violation(sc: Scenario, S0: np.ndarray, plan: Plan) -> float:
    """How far a plan's closest pair comes inside the radius (region ignored)."""
    p = sc.dynamics.position(simulate(sc.dynamics, S0, plan.inputs))
    i, j = pairs(len(S0))
    gaps = np.sqrt(((p[:, i] - p[:, j]) ** 2).sum(axis=-1))
    return sc.collision_radius - float(gaps.min(initial=np.inf))


def _conflicts(sc: Scenario, S0: np.ndarray, plan: Plan) -> list[tuple[int, int]]:
    """Pairs whose compact plans come closer than the radius."""
    from .plans import simulate

    p = sc.dynamics.position(
        np.concatenate([S0[None], simulate(sc.dynamics, S0, plan.padded(len(plan.inputs) + 1))])
    )
    out = []
    for i, j in itertools.combinations(range(len(S0)), 2):
        if (
            float(np.sqrt(((p[:, i] - p[:, j]) ** 2).sum(axis=-1)).min())
            < sc.collision_radius - TOL
        ):
            out.append((i, j))
    return out


def _fleet_plan(sc: Scenario, S0: np.ndarray, steps: int) -> Plan:
    """The braking plan of the whole fleet, or a ScenarioError naming an unsafe start."""
    N = start_horizon(steps)
    compact = _alone(sc, S0, N)
    if plan_violation(sc, S0, compact, HOLD_CHECK) <= TOL:
        return compact
    _check_zones(sc, S0, compact)
    for i in range(len(S0)):
        if plan_violation(_some(sc, [i]), S0[[i]], compact.of([i]), HOLD_CHECK) > TOL:
            # not a collision (it fails with nobody else there): its LP said it stops
            # inside Q, its re-simulation says not, which is round-off
            raise ScenarioError(
                f"pursuers.list[{i}].s0",
                "the braking analysis failed numerically (rescale the model)",
            )
    conflicts = _conflicts(sc, S0, compact)
    plan, closest = _apart(sc, S0, compact, N)
    if plan is not None:  # (checked against the zones too, by plan_violation)
        return plan
    r = sc.collision_radius
    for i, j in conflicts:
        found = None
        if len(S0) > 2:  # (with two pursuers the fleet was the pair)
            pair = np.array([S0[i], S0[j]])
            found, closest = _apart(_some(sc, [i, j]), pair, compact.of([i, j]), N)
        if found is None:
            raise ScenarioError(
                f"pursuers.list[{j}].s0",
                f"on a collision course with pursuer {i}: no braking inputs in [u_lower, u_upper] "
                f"found that keep them collision_radius {r:g} apart (closest found {closest:.3g})",
            )
    who = sorted({k for pair in conflicts for k in pair}) or list(range(len(S0)))
    raise ScenarioError(
        f"pursuers.list[{who[-1]}].s0",
        f"pursuers {', '.join(map(str, who))} cannot all brake clear of each other: no braking "
        f"inputs found that keep every two collision_radius {r:g} apart",
    )


def _check_zones(sc: Scenario, S0: np.ndarray, plan: Plan) -> None:
    """A ScenarioError naming the first pursuer whose braking from its start (``plan``, then
    at rest) comes inside a keep-out zone with its margin; nothing when none does.  (The
    braking plans are the hardest braking per pursuer, which know Q but not the zones: a
    start that needs to steer around a zone while it brakes is refused.)"""
    zones = sc.region.keep_out
    if not zones:
        return
    states = simulate(sc.dynamics, S0, plan.inputs)
    p = sc.dynamics.position(np.concatenate([S0[None], states]))  # (then at rest there)
    for i in range(p.shape[1]):
        for k, zone in enumerate(zones):
            inside = zone.margin - np.asarray(signed_distance(zone, p[:, i]))
            if inside.max() > TOL:
                t = int(np.argmax(inside))
                raise ScenarioError(
                    f"pursuers.list[{i}].s0",
                    f"cannot be kept out of region.keep_out[{k}]: braking as hard as "
                    f"[u_lower, u_upper] allows, it comes {inside[t]:.3g} inside it (with its "
                    f"margin) at step {t}",
                )


def initial_plan(sc: Scenario, S0: np.ndarray) -> Plan:
    """The fleet's braking plan from the states ``S0`` (kept for the process), or a
    :class:`~pursuit_nlp.exceptions.ScenarioError` naming a start that cannot be kept safe."""
    steps = analyse(sc.dynamics, sc.region).steps
    key = fingerprint(
        sc.dynamics, sc.region, sc.collision_radius, np.asarray(S0, dtype=float), steps
    )
    with _LOCK:
        plan = _PLANS.get(key)
    if plan is None:
        plan = _fleet_plan(sc, np.asarray(S0, dtype=float), steps)
        with _LOCK:
            _PLANS[key] = plan
            while len(_PLANS) > _KEEP:
                _PLANS.pop(next(iter(_PLANS)))
    return plan


def _check_mixed(sc: Scenario) -> None:
    """A mixed fleet's models must each be able to hold a pursuer at rest in Q (the error
    names the first pursuer of a model that cannot)."""
    for model, who in sc.dynamics.groups(sc.n_pursuers):
        problem = analyse(model, sc.region).problem
        if problem is not None:
            i = who[0]
            own = sc.pursuers[i].dynamics is not None
            where = f"pursuers.list[{i}].dynamics" if own else "pursuers.dynamics"
            raise ScenarioError(f"{where}.A", problem)


def check_safe_start(sc: Scenario) -> None:
    """Raise :class:`~pursuit_nlp.exceptions.ScenarioError` for a model that cannot be held
    inside Q (``pursuers.dynamics.A``) or a start that cannot be kept safe
    (``pursuers.list[i].s0``); nothing for a model that needs no braking (``N_b = 0``)."""
    safety = analyse(sc.dynamics, sc.region)
    if sc.dynamics.mixed:
        _check_mixed(sc)
    if safety.problem is not None:
        raise ScenarioError("pursuers.dynamics.A", safety.problem)
    if safety.steps > 0:
        initial_plan(sc, sc.initial_states)

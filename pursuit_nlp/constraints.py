"""The constraints of P1, checked in NumPy, independently of any solver.

Used by the planner to decide whether a solver's answer may be applied, and by
:func:`pursuit_nlp.results.verify` to re-check a finished result.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .homes import homes_of
from .scenario import Scenario
from .zones import clearance_violation

__all__ = ["TOL", "pairs", "step_violation", "trajectory_violations"]

#: Default tolerance of the checks.
TOL = 1e-6


def step_violation(
    scenario: Scenario, s_prev: np.ndarray, s: np.ndarray, u: np.ndarray, step: int | None = None
) -> dict[str, float]:
    """Largest violation of each constraint for one step of the fleet.

    Parameters
    ----------
    s_prev, s
        States before and after the step, shape ``(n, d)``.
    u
        Inputs of the step, shape ``(n, r)``.
    step
        The run's step of ``s`` (``s_prev`` is at ``step - 1``); given, and when pursuers
        have homes, the positions are checked against their boxes
        (:meth:`~pursuit_nlp.homes.Homes.bounds`).

    Returns
    -------
    dict
        ``dynamics``, ``input``, ``region`` and ``collision``: the largest violation of
        each (0 when satisfied); collision in distance units; and ``keep_out`` when the
        region has zones: how far a position comes inside a zone grown by its margin;
        ``home`` (with ``step``, when pursuers have homes): how far a position is outside
        the box from which its home is still reachable by ``return_by`` (after it: the box
        of ``home_tolerance`` around home).
    """
    dyn = scenario.dynamics
    zones = scenario.region.keep_out
    if not (np.isfinite(s).all() and np.isfinite(u).all()):
        return dict.fromkeys(_names(scenario), float("inf"))
    p = dyn.position(s)
    lo, hi = scenario.region.lower, scenario.region.upper
    out = {
        "dynamics": float(np.abs(dyn.step(s_prev, u) - s).max(initial=0.0)),
        "input": float(np.maximum(dyn.u_lower - u, u - dyn.u_upper).max(initial=0.0)),
        "region": float(np.maximum(lo - p, p - hi).max(initial=0.0)),
        "collision": 0.0,
    }
    if zones:
        out["keep_out"] = clearance_violation(zones, p)
    homes = homes_of(scenario)
    if homes and step is not None:
        out["home"] = homes.violation(step, p)
    r = scenario.collision_radius
    n = p.shape[0]
    if r > 0 and n > 1:
        i, j = pairs(n)
        gaps = p[i] - p[j]
        out["collision"] = max(r - math.sqrt(float((gaps * gaps).sum(axis=1).min())), 0.0)
    return out


def _names(scenario: Scenario) -> tuple[str, ...]:
    """The constraints :func:`step_violation` checks for a scenario."""
    zones = ("keep_out",) if scenario.region.keep_out else ()
    homes = ("home",) if homes_of(scenario) else ()
    return ("dynamics", "input", "region", "collision", *zones, *homes)


@functools.lru_cache(maxsize=16)
def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``i < j`` of every pair of ``n`` pursuers."""
    return np.triu_indices(n, 1)


def trajectory_violations(
    scenario: Scenario, states: np.ndarray, controls: np.ndarray
) -> dict[str, float]:
    """Largest violation of each constraint over a whole trajectory: what
    :func:`step_violation` finds at its worst step, computed for all steps at once.

    ``states`` has shape ``(T+1, n, d)`` (row 0 the initial states), ``controls``
    ``(T, n, r)``.  The initial states must equal the scenario's.
    """
    dyn = scenario.dynamics
    S, U = np.asarray(states, dtype=float), np.asarray(controls, dtype=float)
    names = _names(scenario)
    if not (np.isfinite(S[1:]).all() and np.isfinite(U).all()):
        worst = dict.fromkeys(names, float("inf"))
    else:
        P = dyn.position(S[1:])  # (T, n, m)
        lo, hi = scenario.region.lower, scenario.region.upper
        worst = {
            "dynamics": float(np.abs(dyn.step(S[:-1], U) - S[1:]).max(initial=0.0)),
            "input": float(np.maximum(dyn.u_lower - U, U - dyn.u_upper).max(initial=0.0)),
            "region": float(np.maximum(lo - P, P - hi).max(initial=0.0)),
            "collision": 0.0,
        }
        if scenario.region.keep_out:
            worst["keep_out"] = clearance_violation(scenario.region.keep_out, P)
        homes = homes_of(scenario)
        if homes:
            worst["home"] = max((homes.violation(t + 1, P[t]) for t in range(len(P))), default=0.0)
        r, n = scenario.collision_radius, P.shape[1]
        if r > 0 and n > 1 and len(P):
            i, j = pairs(n)
            gaps = P[:, i] - P[:, j]
            worst["collision"] = max(r - math.sqrt(float((gaps * gaps).sum(axis=-1).min())), 0.0)
    worst["initial"] = float(np.max(np.abs(S[0] - scenario.initial_states)))
    return worst

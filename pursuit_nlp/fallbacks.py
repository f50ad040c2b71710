"""Feasible fallbacks for a step whose solve did not give an applicable answer.

A step is applied only if it satisfies every constraint of P1 (checked in NumPy by
:func:`~pursuit_nlp.constraints.step_violation`).  When the solver's answer does not,
:meth:`Fallbacks.step` takes the first feasible of the candidates it is offered (the
solver's iterate, the previous plan's next step), else holding still (the coasting
input), else the closest feasible step to where the solver wanted to go (a small repair
NLP with the same constraints; keep-out zones by the half-planes of
:mod:`pursuit_nlp.zones` made where the pursuers are).  The name of what was applied is recorded in the result.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .constraints import TOL, step_violation
from .homes import homes_of
from .scenario import Scenario
from .zones import half_planes

__all__ = ["Fallbacks"]


class Fallbacks:
    """The fallbacks of one scenario (the repair NLP is built lazily, only when needed)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._nlp: Any = None

    def feasible(
        self, s_prev: np.ndarray, s: np.ndarray, u: np.ndarray, step: int | None = None
    ) -> bool:
        """Whether the step ``s_prev -> s`` with inputs ``u`` satisfies P1's constraints
        (``step``: the run's step of ``s``, for the boxes of the homes)."""
        return max(step_violation(self.scenario, s_prev, s, u, step).values()) <= TOL

    def _repair_nlp(self) -> Any:
        sc = self.scenario
        dyn = sc.dynamics
        n, d, r, m = sc.n_pursuers, dyn.state_dim, dyn.input_dim, sc.dim
        z = len(sc.region.keep_out)
        u = ca.MX.sym("u", n * r)
        sp = ca.MX.sym("sp", n * d)
        tgt = ca.MX.sym("tgt", n * m)
        zone_a, zone_b = ca.MX.sym("zone_a", m, n * z), ca.MX.sym("zone_b", n * z)
        A, B, C = ca.DM(dyn.A), ca.DM(dyn.B), ca.DM(dyn.C)
        s = [
            ca.mtimes(A, sp[i * d : (i + 1) * d]) + ca.mtimes(B, u[i * r : (i + 1) * r])
            for i in range(n)
        ]
        pos = [ca.mtimes(C, s[i]) for i in range(n)]
        f = sum(ca.sumsqr(pos[i] - tgt[i * m : (i + 1) * m]) for i in range(n)) + 1e-6 * ca.sumsqr(
            u
        )
        g = pos + [ca.sumsqr(pos[i] - pos[j]) for i in range(n) for j in range(i + 1, n)]
        g += [
            ca.mtimes(zone_a[:, i * z : (i + 1) * z].T, pos[i]) - zone_b[i * z : (i + 1) * z]
            for i in range(n if z else 0)
        ]
        p = ca.vertcat(sp, tgt, ca.vec(zone_a), zone_b)
        nlp = {"x": u, "p": p, "f": f, "g": ca.vertcat(*g)}
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 500,
        }
        return ca.nlpsol("p1_repair", "ipopt", nlp, opts)

    def least_motion(
        self, s_prev: np.ndarray, target: np.ndarray, step: int | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The closest feasible step to ``target`` positions, or None when none is found
        (``step``: the run's step it reaches, whose home boxes bound the positions too)."""
        sc = self.scenario
        dyn = sc.dynamics
        n, r = sc.n_pursuers, dyn.input_dim
        if self._nlp is None:
            self._nlp = self._repair_nlp()
        npairs = n * (n - 1) // 2
        zones = sc.region.keep_out
        rows = n * len(zones)
        p_lo, p_hi = np.tile(sc.region.lower, (n, 1)), np.tile(sc.region.upper, (n, 1))
        homes = homes_of(sc)
        if homes and step is not None:
            h_lo, h_hi = homes.bounds(step)
            p_lo, p_hi = np.maximum(p_lo, h_lo), np.minimum(p_hi, h_hi)
        lbg = np.concatenate(
            [p_lo.ravel(), np.full(npairs, sc.collision_radius**2), np.zeros(rows)]
        )
        ubg = np.concatenate([p_hi.ravel(), np.full(npairs, np.inf), np.full(rows, np.inf)])
        lbx, ubx = np.tile(dyn.u_lower, n), np.tile(dyn.u_upper, n)
        a, b = half_planes(zones, s_prev @ dyn.C.T)  # where the pursuers are: they keep out
        sol = self._nlp(
            x0=np.clip(0.0, lbx, ubx),
            p=np.concatenate([s_prev.ravel(), target.ravel(), a.ravel(), b.ravel()]),
            lbx=lbx,
            ubx=ubx,
            lbg=lbg,
            ubg=ubg,
        )
        u_opt = np.asarray(sol["x"]).ravel().reshape(n, r)
        s_new = s_prev @ dyn.A.T + u_opt @ dyn.B.T
        return (s_new, u_opt) if self.feasible(s_prev, s_new, u_opt, step) else None

    def step(
        self,
        s_prev: np.ndarray,
        candidates: list[tuple[str, np.ndarray, np.ndarray]],
        target: np.ndarray,
        step: int | None = None,
    ) -> tuple[str, np.ndarray, np.ndarray]:
        """The first feasible candidate ``(name, states, inputs)``, else holding still, else
        the closest feasible step to ``target``; ``none_feasible`` (the first candidate)
        when there is none.  ``step``: the run's step the fleet reaches (for the homes'
        boxes, which holding still keeps only while a home is in reach)."""
        dyn = self.scenario.dynamics
        for name, s, u in candidates:
            if self.feasible(s_prev, s, u, step):
                return name, s, u
        u0 = np.broadcast_to(dyn.coast_input, (s_prev.shape[0], dyn.input_dim)).copy()
        s0 = s_prev @ dyn.A.T + u0 @ dyn.B.T
        if self.feasible(s_prev, s0, u0, step):
            return "hold", s0, u0
        fixed = self.least_motion(s_prev, target, step)
        if fixed is not None:
            return "repair", fixed[0], fixed[1]
        name, s, u = candidates[0]
        return "none_feasible", s, u

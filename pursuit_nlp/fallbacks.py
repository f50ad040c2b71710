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
from .homes import homes_of, inputs_for
from .scenario import Scenario
from .zones import half_planes

__all__ = ["Fallbacks"]


class Fallbacks:
    """The fallbacks of one scenario (the repair NLP is built lazily, only when needed)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._nlp: Any = None
        self._homes = homes_of(scenario)
        # around zones, the plan home of the last applied step, and that of the last
        # step found feasible (kept when it is applied): (step, positions, plan)
        self._plan: tuple[int, np.ndarray, np.ndarray] | None = None
        self._offer: tuple[int, np.ndarray, np.ndarray] | None = None

    def start(self, s0: np.ndarray) -> None:
        """Begin a run from states ``s0`` (step 0): its plan home around the zones."""
        self._plan = self._offer = None
        if self._joint():
            p = self.scenario.dynamics.position(s0)
            plan = self._homes.joint_plan(0, p, self.scenario.collision_radius)
            self._plan = None if plan is None else (0, p, plan)

    def applied(self, step: int, s: np.ndarray) -> None:
        """The states ``s`` were applied at the run's ``step``: their plan home is kept."""
        if not self._joint():
            return
        p = self.scenario.dynamics.position(s)
        offer = self._offer
        if offer is not None and offer[0] == step and np.allclose(offer[1], p, rtol=0, atol=1e-9):
            self._plan = offer
        else:
            self._plan = None  # a step applied without a plan (none was feasible)

    def _joint(self) -> bool:
        return self._homes.paths is not None

    def feasible(
        self, s_prev: np.ndarray, s: np.ndarray, u: np.ndarray, step: int | None = None
    ) -> bool:
        """Whether the step ``s_prev -> s`` with inputs ``u`` satisfies P1's constraints
        (``step``: the run's step of ``s``, for the boxes of the homes) and, around keep-out
        zones, leaves the fleet a joint plan home (:meth:`~pursuit_nlp.homes.Homes.joint_plan`,
        kept for the step if it is applied)."""
        if max(step_violation(self.scenario, s_prev, s, u, step).values()) > TOL:
            return False
        if step is None or not self._joint():
            return True
        # the plan from where the step really leads: the states the stepper applies (its
        # inputs clipped into U, then the dynamics), not a solver's states (within its
        # tolerance of them), so that the plan kept is the applied step's
        dyn = self.scenario.dynamics
        p = dyn.position(dyn.step(s_prev, np.clip(u, dyn.u_lower, dyn.u_upper)))
        plan = self._homes.joint_plan(step, p, self.scenario.collision_radius)
        if plan is None:
            return False
        self._offer = (step, p, plan)
        return True

    def moved_to(
        self, s_prev: np.ndarray, u: np.ndarray, target: np.ndarray, who: list[int]
    ) -> tuple[np.ndarray, np.ndarray]:
        """States and inputs of the step with inputs ``u`` ``(n, r)``, but for the pursuers
        ``who``, which move to their ``target`` positions (in their one-step boxes)."""
        dyn = self.scenario.dynamics
        p = dyn.position(s_prev)
        u = np.array(u, dtype=float)
        for i in who:
            model = dyn.model(i)
            u[i] = 0.0
            u[i, : model.input_dim] = inputs_for(model, target[i] - p[i])
        return dyn.step(s_prev, u), u

    def _way_home(
        self, s_prev: np.ndarray, candidates: list[tuple[str, np.ndarray, np.ndarray]], step: int
    ) -> tuple[str, np.ndarray, np.ndarray] | None:
        """The first candidate with only the pursuers that lost their way home sent one step
        along it, else every homed pursuer one step along its way, clear of the others
        (:meth:`~pursuit_nlp.homes.Homes.steps_home`); None when neither is feasible."""
        sc = self.scenario
        homes, dyn = self._homes, sc.dynamics
        paths = homes.paths
        assert paths is not None
        _, s, u = candidates[0]
        p_now, p = dyn.position(s_prev), dyn.position(s)
        left = homes.return_by - step
        lost = [
            int(i) for j, i in enumerate(homes.who) if not paths.certified(j, p[i], int(left[j]))
        ]
        sent = p.copy()
        for j, i in enumerate(homes.who):
            if int(i) in lost:
                sent[i] = paths.step_home(j, p_now[i])
        s1, u1 = self.moved_to(s_prev, u, sent, lost)
        if self.feasible(s_prev, s1, u1, step):
            return "iterate_way_home", s1, u1
        plan = self._plan
        if plan is None or plan[0] != step - 1 or len(plan[2]) < 2:
            return None
        # the plan of the last step, one step on: feasible by construction (checked still)
        coast = np.broadcast_to(dyn.coast_input, u.shape)
        s1, u1 = self.moved_to(s_prev, coast, plan[2][1], [int(i) for i in homes.who])
        if max(step_violation(sc, s_prev, s1, u1, step).values()) > TOL:
            return None
        self._offer = (step, dyn.position(s1), plan[2][1:])
        return "way_home", s1, u1

    def _repair_nlp(self) -> Any:
        sc = self.scenario
        dyn = sc.dynamics
        n, d, r, m = sc.n_pursuers, dyn.state_dim, dyn.input_dim, sc.dim
        z = len(sc.region.keep_out)
        u = ca.MX.sym("u", n * r)
        sp = ca.MX.sym("sp", n * d)
        tgt = ca.MX.sym("tgt", n * m)
        zone_a, zone_b = ca.MX.sym("zone_a", m, n * z), ca.MX.sym("zone_b", n * z)
        A, B, C = zip(*[[ca.DM(M) for M in dyn.matrices(i)] for i in range(n)], strict=True)
        s = [
            ca.mtimes(A[i], sp[i * d : (i + 1) * d]) + ca.mtimes(B[i], u[i * r : (i + 1) * r])
            for i in range(n)
        ]
        pos = [ca.mtimes(C[i], s[i]) for i in range(n)]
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
        homes = self._homes
        if homes and step is not None:
            h_lo, h_hi = homes.bounds(step)
            p_lo, p_hi = np.maximum(p_lo, h_lo), np.minimum(p_hi, h_hi)
            # around zones, near the waypoints of the ways home too
            homes.kept_home(step, dyn.position(s_prev), target, (p_lo, p_hi))
        lbg = np.concatenate(
            [p_lo.ravel(), np.full(npairs, sc.collision_radius**2), np.zeros(rows)]
        )
        ubg = np.concatenate([p_hi.ravel(), np.full(npairs, np.inf), np.full(rows, np.inf)])
        lbx = np.broadcast_to(dyn.u_lower, (n, r)).ravel()
        ubx = np.broadcast_to(dyn.u_upper, (n, r)).ravel()
        a, b = half_planes(zones, dyn.position(s_prev))  # where the pursuers are: they keep out
        sol = self._nlp(
            x0=np.clip(0.0, lbx, ubx),
            p=np.concatenate([s_prev.ravel(), target.ravel(), a.ravel(), b.ravel()]),
            lbx=lbx,
            ubx=ubx,
            lbg=lbg,
            ubg=ubg,
        )
        u_opt = np.asarray(sol["x"]).ravel().reshape(n, r)
        s_new = dyn.step(s_prev, u_opt)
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
        if step is not None and self._joint():
            found = self._way_home(s_prev, candidates, step)
            if found is not None:
                return found
        u0 = np.broadcast_to(dyn.coast_input, (s_prev.shape[0], dyn.input_dim)).copy()
        s0 = dyn.step(s_prev, u0)
        if self.feasible(s_prev, s0, u0, step):
            return "hold", s0, u0
        fixed = self.least_motion(s_prev, target, step)
        if fixed is not None:
            return "repair", fixed[0], fixed[1]
        name, s, u = candidates[0]
        return "none_feasible", s, u

"""The step-advance of a fleet with inertia: only steps after which the fleet can still stop.

The fleet always holds a *certificate* that it can still brake to rest inside Q with every
two pursuers ``collision_radius`` apart: an explicit :class:`~pursuit_nlp.plans.Plan`,
checked by re-simulation (:func:`~pursuit_nlp.plans.plan_violation`), or :class:`Boxes`,
one per pursuer, that :meth:`~pursuit_nlp.box_sets.BoxSet.certifies` (each pursuer can stop
inside its box, the boxes are apart).  The first comes from the start check
(:func:`~pursuit_nlp.starts.initial_plan`).  A step is applied only with a new certificate
for the state it leads to; otherwise the fleet follows its certificate a step (recorded as
``previous_plan``), which by construction leaves it a certificate one step shorter.  So no
applied step ever leaves Q or brings two pursuers too close, and none ever will, whatever
the solver does: a solver that fails costs coverage, never safety.

``tail`` windows (:class:`~pursuit_nlp.safe_window.SafeWindowProblem`): the window's plan
with its braking tail is the new certificate.  ``terminal`` (the one-step planner of a
model with box rows): the step is solved with the rows of the region's safe set on its
next state; its certificate is boxes found around the new states, else (rarely) the step is
solved again inside the current boxes, which invariance keeps feasible; a step that leaves
no boxes is certified by braking plans (LPs) only while the fleet holds no boxes itself.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import status as st
from .box_sets import BoxSet
from .braking import LinearModel
from .constraints import TOL, step_violation
from .nlp import StepRecord, WindowSolution
from .plans import HOLD_CHECK, Plan, braking_plan, plan_violation, simulate
from .safe_window import MARGIN, SafeWindowProblem
from .safety import analyse
from .scenario import Scenario
from .starts import initial_plan

__all__ = ["Boxes", "Guard"]

#: One applied step: the fleet's new states, its inputs and the record of the solve.
Applied = tuple[np.ndarray, np.ndarray, StepRecord]


@dataclass
class Boxes:
    """One box ``[lo_i, hi_i]`` per pursuer, ``(n, m)`` each: a certificate of the fleet."""

    lo: np.ndarray
    hi: np.ndarray


class Guard:
    """Chooses the applied steps of :class:`~pursuit_nlp.stepping.Stepper` for a fleet with
    inertia (a :class:`~pursuit_nlp.safe_window.SafeWindowProblem`).

    Parameters
    ----------
    scenario
        The scenario.
    problem
        Its window NLP, with a braking tail or terminal rows.
    retry
        Whether a solve that did not converge is tried once more from the certificate.
    """

    def __init__(self, scenario: Scenario, problem: SafeWindowProblem, retry: bool = True) -> None:
        self.sc, self.problem, self.retry = scenario, problem, retry
        self.dynamics = scenario.dynamics
        self.sensing = (scenario.lambdas, scenario.f0s)
        safety = analyse(scenario.dynamics, scenario.region)
        self.steps = safety.steps
        self.sets: BoxSet | None = safety.boxes if problem.method == "terminal" else None
        self.gap = scenario.collision_radius + MARGIN
        self.cert: Plan | Boxes | None = None
        self._guess: Plan | None = None
        self._multipliers: tuple[np.ndarray, np.ndarray] | None = None
        n = scenario.n_pursuers
        self._q = (np.tile(scenario.region.lower, (n, 1)), np.tile(scenario.region.upper, (n, 1)))

    def start(self, guess: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Begin a run; its first window starts from ``guess`` (states and inputs of the
        window's steps, extended by braking plans), or from the start's braking plan."""
        self.cert, self._multipliers = None, None
        self._pending = guess

    def advance(
        self, s_prev: np.ndarray, weights: np.ndarray, active: int, apply: int
    ) -> list[Applied]:
        """Solve the window from ``s_prev`` and apply its first ``apply`` steps, or follow the
        certificate; returns the applied steps."""
        if self.cert is None:
            self.cert = self._initial(s_prev)
            self._guess = self._first_guess(s_prev)
        if self.problem.method == "terminal":
            return [self._terminal(s_prev, weights)]
        return self._tail(s_prev, weights, active, apply)

    # -- certificates -------------------------------------------------------------------

    def _initial(self, S: np.ndarray) -> Plan | Boxes:
        """The certificate of the run's first states: boxes when they are found, else the
        start's braking plan (a ScenarioError for a start that has none)."""
        if self.sets is not None:
            found = self.sets.boxes(S, self.gap)
            if found is not None:
                return Boxes(*found)
        return initial_plan(self.sc, S)

    def _checked(self, S: np.ndarray, plan: Plan) -> Plan | None:
        """``plan`` with its inputs clipped into U when, flown from ``S``, it keeps every
        constraint to the end of its hold (:data:`~pursuit_nlp.plans.HOLD_CHECK`), else None."""
        plan = plan.clipped(self.dynamics)
        return plan if plan_violation(self.sc, S, plan, HOLD_CHECK) <= TOL else None

    def _brake(self, S: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Plan | None:
        """Each pursuer's compact braking plan inside its box (one LP each), checked as a
        fleet; None when there is none."""
        plans = []
        for i, s in enumerate(S):
            model = LinearModel.of(self.dynamics, lo[i], hi[i])
            plan = braking_plan(model, s, self.steps)
            if plan is None or plan.overshoot > 0:
                return None
            plans.append(plan)
        fleet = Plan(np.stack([p.inputs for p in plans], axis=1), np.stack([p.hold for p in plans]))
        return self._checked(S, fleet)

    def _follow(self, S: np.ndarray) -> tuple[Plan, str]:
        """The plan the fleet follows when no new step is certified, and its fallback name:
        the certificate's plan (checked again, braked afresh if its hold has drifted), the
        braking plan inside its boxes; ``none_feasible`` (the old plan) if neither checks."""
        cert = self.cert
        if isinstance(cert, Plan):
            if self._checked(S, cert) is not None:
                return cert, "previous_plan"
            fresh = self._brake(S, *self._q)
            return (fresh, "previous_plan") if fresh is not None else (cert, "none_feasible")
        assert isinstance(cert, Boxes)
        plan = self._brake(S, cert.lo, cert.hi) or self._brake(S, *self._q)
        if plan is None:
            hold = np.broadcast_to(self.dynamics.coast_input, (S.shape[0], self.dynamics.input_dim))
            return Plan(np.zeros((0, *hold.shape)), hold.copy()), "none_feasible"
        return plan, "previous_plan"

    # -- guesses --------------------------------------------------------------------------

    def _first_guess(self, S: np.ndarray) -> Plan:
        """The first window's guess: the given states' inputs, then braking plans from where
        they end (a guess only: not checked); else the certificate's plan."""
        dyn = self.dynamics
        if self._pending is not None:
            states, inputs = self._pending
            model = LinearModel.of(dyn, self.sc.region.lower, self.sc.region.upper)
            plans = [braking_plan(model, s, max(self.steps, 1)) for s in states[-1]]
            coast = np.broadcast_to(dyn.coast_input, (max(self.steps, 1), dyn.input_dim))
            tail = np.stack([p.inputs if p is not None else coast for p in plans], axis=1)
            hold = np.stack([p.hold if p is not None else coast[0] for p in plans])
            return Plan(np.concatenate([inputs, tail]), hold)
        if isinstance(self.cert, Plan):
            return self.cert
        hold = np.broadcast_to(dyn.coast_input, (S.shape[0], dyn.input_dim)).copy()
        return Plan(np.zeros((0, *hold.shape)), hold)

    def _x0(self, S: np.ndarray, guess: Plan) -> np.ndarray:
        """The decision vector of ``guess`` flown from ``S`` (states re-simulated)."""
        inputs = guess.padded(self.problem.total)
        return self.problem.pack(simulate(self.dynamics, S, inputs), inputs, guess.hold)

    # -- tail windows ---------------------------------------------------------------------

    def _solve(
        self, S: np.ndarray, weights: np.ndarray, active: int, guess: Plan, warm, rows=None
    ) -> WindowSolution:
        return self.problem.solve(
            S, weights, active, self._x0(S, guess), self.sensing, warm=warm, rows=rows
        )

    def _tail(self, S: np.ndarray, weights: np.ndarray, active: int, apply: int) -> list[Applied]:
        """A window with its braking tail: its plan is applied if it checks, else the
        certificate is followed."""
        assert self._guess is not None
        sol = self._solve(S, weights, active, self._guess, self._multipliers)
        rec = sol.record
        plan = self._checked(S, Plan(sol.inputs, sol.hold))
        if (
            plan is None
            and rec.status not in st.CONVERGED
            and self.retry
            and self._guess is not self.cert
        ):
            again = self._solve(S, weights, active, self.cert, None)  # a feasible start
            again.record.iterations += rec.iterations
            again.record.solve_s += rec.solve_s
            sol, rec = again, again.record
            plan = self._checked(S, Plan(sol.inputs, sol.hold))
        good = plan is not None and rec.status in st.CONVERGED
        name = None if good else "iterate_feasible"
        if plan is None:
            plan, name = self._follow(S)
        applied = self._apply(S, plan, apply, replace(rec, fallback=name))
        self.cert = plan.moved(apply)
        self._next_guess(applied[-1][0], plan, good)
        return applied

    def _apply(self, S: np.ndarray, plan: Plan, count: int, rec: StepRecord) -> list[Applied]:
        """The first ``count`` steps of ``plan`` from ``S`` (exactly as checked)."""
        inputs = plan.padded(count)
        states = simulate(self.dynamics, S, inputs)
        later = replace(rec, iterations=0, solve_s=0.0)
        return [(states[k], inputs[k], rec if k == 0 else later) for k in range(count)]

    def _next_guess(self, S: np.ndarray, plan: Plan, good: bool) -> None:
        """The next window starts from this plan moved on a step (feasible by construction);
        a one-step window first tries the same plan again from the new state, which costs
        the solver about one iteration while the tail is not braking."""
        self._multipliers = None
        moved = self.cert
        assert isinstance(moved, Plan)
        if good:
            lam = self.problem.multipliers()
            if self.problem.length == 1 and plan_violation(self.sc, S, plan, 0) <= TOL:
                self._guess, self._multipliers = plan, lam
                return
            self._multipliers = self.problem.shift_multipliers(*lam)
        self._guess = moved

    # -- the one-step planner with terminal rows ------------------------------------------

    def _rows_solve(
        self,
        S: np.ndarray,
        weights: np.ndarray,
        starts: list,
        shrunk: np.ndarray,
        outer: np.ndarray,
    ) -> tuple[WindowSolution, np.ndarray, np.ndarray, bool]:
        """The one-step solve with the rows ``shrunk`` screened into its slots, solved again
        with any row it violated put in, and from the next of ``starts`` (``(guess,
        multipliers)`` pairs) when it does not converge (an SQP can stall where it was warm
        started); returns the solution, its clipped inputs, the next states and whether they
        satisfy the step's constraints and every row of ``outer`` exactly (converged or not:
        a feasible iterate is as safe as an optimal one)."""
        sets, dyn = self.sets, self.dynamics
        assert sets is not None
        centre_u = (dyn.u_lower + dyn.u_upper) / 2
        reach = (S @ dyn.A.T + centre_u @ dyn.B.T, dyn.B * ((dyn.u_upper - dyn.u_lower) / 2))
        forced, iters, secs, k = None, 0, 0.0, 0
        for _ in range(4):
            rows = sets.screen(reach, shrunk, self.problem.slots, forced)
            sol = self._solve(S, weights, 1, *starts[k], rows)
            iters, secs = iters + sol.record.iterations, secs + sol.record.solve_s
            u = np.clip(sol.inputs[0], dyn.u_lower, dyn.u_upper)
            s1 = S @ dyn.A.T + u @ dyn.B.T
            over = s1 @ sets.Gs.T - outer > 0
            if sol.record.status not in st.CONVERGED:
                if k + 1 == len(starts):
                    break
                k += 1
            elif over.any():
                forced = over if forced is None else forced | over
            else:
                break
        sol.record.iterations, sol.record.solve_s = iters, secs
        ok = not over.any() and max(step_violation(self.sc, S, s1, u).values()) <= TOL
        return sol, u, s1, ok

    def _terminal(self, S: np.ndarray, weights: np.ndarray) -> Applied:
        """One step inside the region's safe set, certified by boxes (or braking plans), else
        inside the current boxes, else the certificate followed."""
        sets = self.sets
        assert sets is not None and self._guess is not None
        lo, hi = self._q
        coast = np.broadcast_to(
            self.dynamics.coast_input, S.shape[:1] + self.dynamics.coast_input.shape
        )
        starts = [(self._guess, self._multipliers), (Plan(coast[None], coast), None)]
        sol, u, s1, ok = self._rows_solve(
            S, weights, starts, sets.shrunk(S, lo, hi), sets.rhs(lo, hi)
        )
        rec = sol.record
        cert: Plan | Boxes | None = None
        if ok:
            found = sets.boxes(s1, self.gap)
            if found is not None:
                cert = Boxes(*found)
            elif isinstance(self.cert, Plan):
                cert = self._brake(s1, lo, hi)
        if cert is None and isinstance(self.cert, Boxes):
            b = self.cert
            starts = [(self._guess, None), starts[1]]
            sol2, u, s1, ok = self._rows_solve(
                S, weights, starts, sets.shrunk(S, b.lo, b.hi), sets.rhs(b.lo, b.hi)
            )
            sol2.record.iterations += rec.iterations
            sol2.record.solve_s += rec.solve_s
            sol, rec = sol2, sol2.record
            if ok and sets.certifies(s1, b.lo, b.hi, self.gap):
                cert = b
        name = None if rec.status in st.CONVERGED else "iterate_feasible"
        if cert is None:
            plan, name = self._follow(S)
            u = plan.first()
            s1 = S @ self.dynamics.A.T + u @ self.dynamics.B.T
            cert = plan.moved(1)
        self.cert = cert
        self._multipliers = None
        if name is None:  # the multipliers are worth starting from only after a clean solve
            lam_x, lam_g = self.problem.multipliers()
            lam_g[lam_g.size - self.problem.n * self.problem.slots :] = 0.0  # rows change per step
            self._multipliers = (lam_x, lam_g)
        self._guess = Plan(u[None], u)
        return s1, u, replace(rec, fallback=name)

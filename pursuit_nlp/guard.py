"""The step-advance of a fleet with inertia: only steps after which the fleet can still stop.

The fleet always holds a certificate (:mod:`pursuit_nlp.certificates`) that it can still
brake to rest inside Q with every two pursuers ``collision_radius`` apart; the first comes
from the start check.  A window's steps are applied only with a new certificate for the
states they lead to; otherwise the fleet follows its certificate (recorded as
``previous_plan``), which by construction leaves it one.  So no applied step ever leaves Q
or brings two pursuers too close, and none ever will, whatever the targets and the solver
do: a solver that fails costs coverage, never safety.

``tail`` windows (:class:`~pursuit_nlp.safe_window.SafeWindowProblem`): the window's plan
with its braking tail is the new certificate.  ``terminal`` windows (models with braking
sets of boxes): the window is solved with the rows of the region's braking set on its last
state; its certificate is the window's steps and boxes found around the states they reach,
else the window is solved again inside the boxes of the current certificate, which stays
feasible (the current certificate's steps, then one braking step inside its boxes); a
window that leaves no boxes is certified by braking plans (LPs) only while the fleet holds
no boxes itself.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import status as st
from .certificates import Boxes, Certificate, Certifier, Chain
from .plans import Plan, simulate
from .records import StepRecord, WindowSolution
from .safe_window import MARGIN, SafeWindowProblem
from .safety import analyse
from .scenario import Scenario

__all__ = ["Guard"]

#: One applied step: the fleet's new states, its inputs and the record of the solve.
Applied = tuple[np.ndarray, np.ndarray, StepRecord]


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
        Whether a solve that did not converge is tried once more from another start.
    """

    def __init__(self, scenario: Scenario, problem: SafeWindowProblem, retry: bool = True) -> None:
        self.sc, self.problem, self.retry = scenario, problem, retry
        self.dynamics = scenario.dynamics
        self.sensing = (scenario.lambdas, scenario.f0s)
        safety = analyse(scenario.dynamics, scenario.region)
        self.sets = safety.boxes if problem.method == "terminal" else None
        self.certs = Certifier(
            scenario, safety.steps, self.sets, scenario.collision_radius + MARGIN
        )
        self.cert: Certificate | None = None
        self._guess: np.ndarray | None = None  # the next window's inputs (L or more steps)
        self._hold: np.ndarray | None = None  # and the held input after its tail
        self._multipliers: tuple[np.ndarray, np.ndarray] | None = None
        self._pending: tuple[np.ndarray, np.ndarray] | None = None

    def start(self, guess: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Begin a run; its first window starts from ``guess`` (states and inputs of the
        window's steps), or from the start's certificate."""
        self.cert, self._multipliers, self._pending = None, None, guess

    def advance(self, S: np.ndarray, weights: np.ndarray, active: int, apply: int) -> list[Applied]:
        """Solve the window from ``S`` and apply its first ``apply`` steps, or follow the
        certificate; returns the applied steps."""
        if self.cert is None:
            self.cert = self.certs.initial(S)
            self._first_guess(S)
        if self.problem.method == "terminal":
            return self._terminal(S, weights, active, apply)
        return self._tail(S, weights, active, apply)

    # -- guesses --------------------------------------------------------------------------

    def _first_guess(self, S: np.ndarray) -> None:
        """The first window's inputs: the given ones (a braking plan from where they end
        after them, for a tail), else the certificate's, else coasting."""
        dyn, n = self.dynamics, S.shape[0]
        coast = np.broadcast_to(dyn.coast_input, (n, dyn.input_dim)).copy()
        self._guess, self._hold = coast[None], coast
        if self._pending is not None:
            states, inputs = self._pending
            self._guess = inputs
            if self.problem.tail:
                brake = self.certs.brake(states[-1], *self.certs.q)
                if brake is not None:
                    self._guess = np.concatenate([inputs, brake.inputs])
                    self._hold = brake.hold
        elif isinstance(self.cert, Plan):
            self._guess, self._hold = self.cert.inputs, self.cert.hold

    def _x0(self, S: np.ndarray, inputs: np.ndarray, hold: np.ndarray | None) -> np.ndarray:
        """The decision vector of ``inputs`` (padded to the window) flown from ``S``."""
        hold = inputs[-1] if hold is None else hold
        padded = Plan(inputs, hold).padded(self.problem.total)
        return self.problem.pack(simulate(self.dynamics, S, padded), padded, hold)

    def _solve(self, S, weights, active, start, rows=None, regular=False) -> WindowSolution:  # type: ignore[no-untyped-def]
        """One solve from ``start = (inputs, hold, multipliers)``."""
        x0 = self._x0(S, start[0], start[1])
        warm = None if regular else start[2]
        return self.problem.solve(S, weights, active, x0, self.sensing, warm, rows, regular)

    def _apply(
        self, S: np.ndarray, cert: Certificate, count: int, rec: StepRecord
    ) -> list[Applied]:
        """The first ``count`` steps of ``cert`` from ``S`` (exactly as checked); the
        certificate moves on by as many."""
        if isinstance(cert, Plan):
            inputs = cert.padded(count)
        else:  # (a chain shorter than count only when nothing checked: coast after it)
            coast = np.broadcast_to(self.dynamics.coast_input, cert.inputs.shape[1:])
            inputs = Plan(cert.inputs, coast.copy()).padded(count)
        states = simulate(self.dynamics, S, inputs)
        self.cert = cert.moved(count)
        later = replace(rec, iterations=0, solve_s=0.0)
        return [(states[k], inputs[k], rec if k == 0 else later) for k in range(count)]

    # -- tail windows ---------------------------------------------------------------------

    def _tail(self, S: np.ndarray, weights: np.ndarray, active: int, apply: int) -> list[Applied]:
        """A window with its braking tail: its plan is applied if it checks, else the
        certificate is followed."""
        sol = self._solve(S, weights, active, (self._guess, self._hold, self._multipliers))
        rec = sol.record
        plan = self.certs.checked(S, Plan(sol.inputs, sol.hold))
        cert = self.cert
        if (
            plan is None
            and rec.status not in st.CONVERGED
            and self.retry
            and isinstance(cert, Plan)
        ):
            again = self._solve(S, weights, active, (cert.inputs, cert.hold, None))  # feasible
            again.record.iterations += rec.iterations
            again.record.solve_s += rec.solve_s
            sol, rec = again, again.record
            plan = self.certs.checked(S, Plan(sol.inputs, sol.hold))
        good = plan is not None and rec.status in st.CONVERGED
        name: str | None = None if good else "iterate_feasible"
        follow: Certificate | None = plan
        if follow is None:
            follow, name = self.certs.follow(S, cert, apply)
        applied = self._apply(S, follow, apply, replace(rec, fallback=name))
        self._next_tail_guess(applied[-1][0], follow, sol if good else None)
        return applied

    def _next_tail_guess(
        self, S: np.ndarray, plan: Certificate, sol: WindowSolution | None
    ) -> None:
        """The next window starts from this plan moved on a step (feasible by construction);
        a one-step window first tries the same plan again from the new state, which costs
        the solver about one iteration while the tail is not braking.  ``sol``: the clean
        solve whose plan it is, whose multipliers the next one starts from (None: none)."""
        self._multipliers = None
        moved = self.cert
        assert isinstance(plan, Plan) and isinstance(moved, Plan)
        self._guess, self._hold = moved.inputs, moved.hold
        if sol is not None:
            lam = sol.multipliers
            assert lam is not None
            if self.problem.length == 1 and self.certs.checked(S, plan, 0) is not None:
                self._guess, self._multipliers = plan.inputs, lam
                return
            self._multipliers = self.problem.shift_multipliers(*lam)

    # -- terminal windows -----------------------------------------------------------------

    def _rows_solve(
        self, S: np.ndarray, weights: np.ndarray, active: int, starts: list, rows: tuple
    ) -> tuple[WindowSolution, np.ndarray, bool]:
        """The window solved with the rows ``rows[0]`` (bounds per pursuer) on its last state,
        screened into the slots, solved again with any row it violated put in, and from the
        next of ``starts`` when it does not converge (an SQP can stall where it was warm
        started).  Returns the solution, its inputs clipped into U, and whether they keep every
        constraint of the window and put the last states inside ``rows[1]`` exactly (converged
        or not: a feasible iterate is as safe as an optimal one)."""
        sets, dyn, L = self.sets, self.dynamics, self.problem.length
        assert sets is not None
        half = dyn.B * ((dyn.u_upper - dyn.u_lower) / 2)
        forced, iters, secs, k = None, 0, 0.0, 0
        near = Plan(starts[0][0], starts[0][0][-1]).padded(L)  # where the rows are screened
        for _ in range(5):
            guess = Plan(starts[k][0], starts[k][0][-1]).padded(L)
            before = simulate(dyn, S, near[: L - 1])[-1] if L > 1 else S  # the last step's start
            centre = before @ dyn.A.T + ((dyn.u_lower + dyn.u_upper) / 2) @ dyn.B.T
            screened = sets.screen((centre, half), rows[0], self.problem.slots, forced)
            sol = self._solve(S, weights, active, (guess, None, starts[k][1]), screened)
            if not sol.record.iterations and self.problem.has_regular:  # (see has_regular)
                sol = self._solve(S, weights, active, (guess, None, None), screened, True)
            iters, secs = iters + sol.record.iterations, secs + sol.record.solve_s
            inputs = np.clip(sol.inputs[:L], dyn.u_lower, dyn.u_upper)
            last = simulate(dyn, S, inputs)[-1]
            over = sets.violated(last, rows[1])
            if sol.record.status not in st.CONVERGED:
                if k + 1 == len(starts):
                    break
                k += 1
                near = Plan(starts[k][0], starts[k][0][-1]).padded(L)
            elif over.any():  # screen again around the answer, the rows it broke first
                forced = over if forced is None else forced | over
                near = inputs
            else:
                break
        sol.record.iterations, sol.record.solve_s = iters, secs
        ok = not over.any() and self.certs.checked(S, Plan(inputs, inputs[-1]), 0) is not None
        return sol, inputs, ok

    def _terminal(
        self, S: np.ndarray, weights: np.ndarray, active: int, apply: int
    ) -> list[Applied]:
        """The window with its last state in a braking set: of the region (a one-step window
        first, the cheaper problem), certified by boxes found around where it ends (or braking
        plans), else of the boxes certifying where the current certificate is a step before
        the window's end (feasible: that certificate, then a braking step); else the
        certificate followed."""
        sets, certs, L = self.sets, self.certs, self.problem.length
        assert sets is not None and self._guess is not None and self.cert is not None
        e, boxes = certs.end(S, self.cert, L - 1, redraw=L > 1)  # (a step's own boxes hold)
        coast = np.broadcast_to(
            self.dynamics.coast_input, (1, *S.shape[:1], self.dynamics.input_dim)
        )
        starts = [(self._guess, self._multipliers), (coast.copy(), None)]
        order = ["region", "boxes"] if L == 1 or boxes is None else ["boxes", "region"]
        sol, cert, total = None, None, (0, 0.0)
        for which in order:
            if cert is not None or (which == "boxes" and boxes is None):
                continue
            lo, hi = certs.q if which == "region" else (boxes.lo, boxes.hi)
            rows = (sets.shrunk(e, lo, hi), sets.rhs(lo, hi))
            sol, inputs, ok = self._rows_solve(S, weights, active, starts, rows)
            total = (total[0] + sol.record.iterations, total[1] + sol.record.solve_s)
            starts = [(self._guess, None), starts[1]]
            cert = self._certify(S, inputs, ok, boxes if which == "boxes" else None)
        assert sol is not None
        rec = replace(sol.record, iterations=total[0], solve_s=total[1])
        name: str | None = None if rec.status in st.CONVERGED else "iterate_feasible"
        if cert is None:
            cert, name = certs.follow(S, self.cert, apply)
        applied = self._apply(S, cert, apply, replace(rec, fallback=name))
        self._next_terminal_guess(cert, apply, sol if name is None else None)
        return applied

    def _certify(
        self, S: np.ndarray, inputs: np.ndarray, ok: bool, boxes: Boxes | None
    ) -> Certificate | None:
        """The certificate of a window whose inputs keep its constraints and its braking set
        (``ok``): the ``boxes`` it was solved in, if they certify where it ends, else boxes
        found around there, else, while the fleet holds no boxes, braking plans from there
        (LPs); None when none is found."""
        if not ok:
            return None
        sets, certs = self.sets, self.certs
        assert sets is not None
        last = simulate(self.dynamics, S, inputs)[-1]
        if boxes is not None and sets.certifies(last, boxes.lo, boxes.hi, certs.gap):
            return Chain(inputs, boxes)
        found = sets.boxes(last, certs.gap)
        if found is not None:
            return Chain(inputs, Boxes(*found))
        if isinstance(self.cert, Plan):
            brake = certs.brake(last, *certs.q)
            if brake is not None:
                return Plan(np.concatenate([inputs, brake.inputs]), brake.hold)
        return None

    def _next_terminal_guess(
        self, cert: Certificate, apply: int, clean: WindowSolution | None
    ) -> None:
        """The next window starts from the inputs just certified or followed, moved on and
        the last repeated (the pursuers keep much of their heading); from the multipliers of
        ``clean``, the clean solve applied (None: none), with those of the terminal rows,
        which change, set to 0."""
        applied = self.cert  # (moved on already)
        assert applied is not None
        inputs = applied.inputs if len(applied.inputs) else None
        if inputs is None:
            last = cert.inputs[apply - 1] if len(cert.inputs) >= apply else self._guess[-1]
            inputs = last[None]
        self._guess = inputs
        self._multipliers = None
        if clean is not None:
            assert clean.multipliers is not None
            lam_x, lam_g = (m.copy() for m in clean.multipliers)
            lam_g[lam_g.size - self.problem.n * self.problem.slots :] = 0.0
            lam = (lam_x, lam_g)
            self._multipliers = (
                self.problem.shift_multipliers(*lam) if self.problem.length > 1 else lam
            )

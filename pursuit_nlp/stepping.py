"""The one step-advance of the fleet: solve a window, check its answer, fall back, apply.

Open loop (:func:`pursuit_nlp.planner.plan`) and closed loop
(:class:`pursuit_nlp.episodes.EpisodeRunner`) move the fleet the same way, through
:meth:`Stepper.advance`:

1. solve the window from the current states, starting from the last window's plan moved
   on a step, and from its multipliers;
2. if that did not converge and the start was a plan (not coasting), solve once more from
   coasting: a warm start can leave an SQP stuck; if that did not converge either and
   there is a backup solver (``auto``: IPOPT behind sqpmethod), solve with it;
3. apply the first step (all of them for a window that is applied whole): the solver's
   step if it converged and is feasible, else the first feasible fallback
   (:class:`~pursuit_nlp.fallbacks.Fallbacks`), recorded by name;
4. apply exactly what the pursuers can do: inputs clipped into U, states re-simulated from
   the dynamics.

A fleet with inertia (a :class:`~pursuit_nlp.safe_window.SafeWindowProblem`) is advanced
by its :class:`~pursuit_nlp.guard.Guard` instead: a step is applied only when the fleet can
still brake to rest inside Q after it, else the fleet follows its last braking plan.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from . import status as st
from .fallbacks import Fallbacks
from .guard import Guard
from .homes import homes_of
from .nlp import WindowProblem
from .records import StepRecord, WindowSolution
from .safe_window import SafeWindowProblem
from .scenario import PursuerDynamics, Scenario

__all__ = ["AppliedStep", "Stepper", "coast", "shift"]


def coast(dynamics: PursuerDynamics, s0: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
    """States ``(length, n, d)`` and inputs ``(length, n, r)`` of coasting from ``s0``."""
    n = s0.shape[0]
    u = np.broadcast_to(dynamics.coast_input, (length, n, dynamics.input_dim)).copy()
    states = np.empty((length, *s0.shape))
    s = s0
    for k in range(length):
        s = dynamics.step(s, u[k])
        states[k] = s
    return states, u


def shift(
    states: np.ndarray, inputs: np.ndarray, dynamics: PursuerDynamics
) -> tuple[np.ndarray, np.ndarray]:
    """A window's plan moved one step on: its first step dropped, its last input repeated.

    For ``greedy`` that is the step just taken, repeated: pursuers that follow their
    targets keep much of their heading, which saves iterations.
    """
    u_last = inputs[-1:]
    s = np.concatenate([states[1:], dynamics.step(states[-1], u_last[0])[None]])
    return s, np.concatenate([inputs[1:], u_last])


@dataclass
class AppliedStep:
    """One step as applied: the fleet's new states ``(n, d)``, its inputs ``(n, r)``, and the
    record of the solve (with the fallback used, if any)."""

    state: np.ndarray
    inputs: np.ndarray
    record: StepRecord


class Stepper:
    """Moves a fleet window by window with one :class:`~pursuit_nlp.nlp.WindowProblem`.

    Parameters
    ----------
    scenario
        The scenario (dynamics, constraints, sensors).
    problem
        The window NLP.
    retry
        Whether a solve that did not converge from a plan is tried again from coasting
        (not for a window applied whole, whose caller keeps a fallback plan of its own).
    backup
        Makes the window NLP of another solver, which solves a window again when
        ``problem``'s solver did not converge on it (called when first needed).
    """

    def __init__(
        self,
        scenario: Scenario,
        problem: WindowProblem,
        *,
        retry: bool = True,
        backup: Callable[[], WindowProblem] | None = None,
    ) -> None:
        self.dynamics = scenario.dynamics
        self.problem = problem
        self.backup = backup
        self._backup: WindowProblem | None = None
        self._solved_by = problem
        self.fallbacks = Fallbacks(scenario)
        self.homes = homes_of(scenario)
        self.sensing = (scenario.lambdas, scenario.f0s)
        self.retry = retry
        self.solve_s = 0.0
        self._guess: tuple[np.ndarray, np.ndarray] | None = None
        self._coasting = True
        self._planned = False
        self._multipliers: tuple[np.ndarray, np.ndarray] | None = None
        self._fresh = True
        self.guard = (
            Guard(scenario, problem, retry) if isinstance(problem, SafeWindowProblem) else None
        )

    def start(self, guess: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Begin a new run; its first window starts from ``guess`` (states, inputs of the
        window), or from coasting."""
        self._guess, self._coasting = guess, guess is None
        self.problem.restart()
        if self._backup is not None:
            self._backup.restart()
        self._planned = False
        self._multipliers = None
        self._fresh = True  # the fallbacks start the run from its first states
        if self.guard is not None:
            self.guard.start(guess)

    @property
    def build_s(self) -> float:
        """Seconds spent building the window NLPs (the backup's too, once it was needed)."""
        return self.problem.build_s + (0.0 if self._backup is None else self._backup.build_s)

    def _solve(
        self, s_prev: np.ndarray, weights: np.ndarray, active: int, step: int
    ) -> WindowSolution:
        sol = self._answer(s_prev, weights, active, step)
        if sol.record.status not in st.CONVERGED or not self.homes or self.homes.paths is None:
            return sol
        return self._way_home(self._solved_by, sol, s_prev, weights, active, step)

    def _answer(
        self, s_prev: np.ndarray, weights: np.ndarray, active: int, step: int
    ) -> WindowSolution:
        """The window's answer: the first solver's, else its retry from coasting, else
        the backup's (the first solver's iterate when none converged)."""
        problem = self._solved_by = self.problem
        if self._guess is None:
            self._guess = coast(self.dynamics, s_prev, problem.length)
        start = problem.pack(*self._guess)
        # the homes' boxes at the window's steps bound its positions (passed only when any)
        boxes = (
            {"positions": self.homes.bounds(step + 1 + np.arange(problem.length))}
            if self.homes
            else {}
        )
        sol = problem.solve(
            s_prev, weights, active, start, self.sensing, warm=self._multipliers, **boxes
        )
        self.solve_s += sol.record.solve_s
        if sol.record.status in st.CONVERGED:
            return sol
        if self.retry and not self._coasting:
            x0 = problem.pack(*coast(self.dynamics, s_prev, problem.length))
            again = problem.solve(s_prev, weights, active, x0, self.sensing, **boxes)
            self.solve_s += again.record.solve_s
            again.record.iterations += sol.record.iterations
            if again.record.status in st.CONVERGED:
                return again
        if self.backup is None:
            return sol
        if self._backup is None:
            self._backup = self.backup()
        other = self._backup.solve(s_prev, weights, active, start, self.sensing, **boxes)
        self.solve_s += other.record.solve_s
        if other.record.status not in st.CONVERGED:
            return sol  # neither converged: the first solver's iterate goes to the fallbacks
        self._solved_by = self._backup
        return other

    def _way_home(
        self,
        problem: WindowProblem,
        sol: WindowSolution,
        s_prev: np.ndarray,
        weights: np.ndarray,
        active: int,
        step: int,
    ) -> WindowSolution:
        """A converged window whose first step would cost a pursuer its way home around the
        zones (:mod:`pursuit_nlp.home_paths`) solved again, from its answer, with that
        pursuer's next position kept near a waypoint of the way; the first answer when the
        second does not converge (the fallbacks then apply a certified step)."""
        lo, hi = self.homes.bounds(step + 1 + np.arange(problem.length))
        now, want = self.dynamics.position(s_prev), self.dynamics.position(sol.states[0])
        if not self.homes.kept_home(step + 1, now, want, (lo[0], hi[0])):
            return sol
        x0 = problem.pack(sol.states, sol.inputs)
        again = problem.solve(s_prev, weights, active, x0, self.sensing, positions=(lo, hi))
        self.solve_s += again.record.solve_s
        again.record.iterations += sol.record.iterations
        return again if again.record.status in st.CONVERGED else sol

    def advance(
        self, s_prev: np.ndarray, weights: np.ndarray, active: int, apply: int = 1, step: int = 0
    ) -> list[AppliedStep]:
        """Solve the window from ``s_prev`` with ``weights`` (its first ``active`` rows live)
        and apply its first ``apply`` steps; returns them as applied.  ``step``: the run's
        step of ``s_prev`` (where the homes' boxes of :mod:`pursuit_nlp.homes` are)."""
        if self.guard is not None:
            steps = self.guard.advance(s_prev, weights, active, apply)
            self.solve_s += sum(rec.solve_s for _, _, rec in steps)
            return [AppliedStep(*step) for step in steps]
        if self._fresh:
            self.fallbacks.start(s_prev)
            self._fresh = False
        sol = self._solve(s_prev, weights, active, step)
        good = sol.record.status in st.CONVERGED
        previous = self._guess if self._planned and self.retry else None
        applied: list[AppliedStep] = []
        s = s_prev
        for k in range(apply):
            candidates = [("iterate", sol.states[k], sol.inputs[k])]
            if not good and previous is not None:
                candidates.append(("previous_plan", previous[0][k], previous[1][k]))
            name: str | None = None
            u_new = sol.inputs[k]
            at = step + k + 1
            if not (good and self.fallbacks.feasible(s, sol.states[k], sol.inputs[k], at)):
                name, _, u_new = self.fallbacks.step(
                    s, candidates, self.dynamics.position(sol.states[k]), at
                )
                if name == "iterate" and not good:
                    name = "iterate_feasible"
                good = False  # later steps of the window no longer start where it planned
            u_new = np.clip(u_new, self.dynamics.u_lower, self.dynamics.u_upper)
            s = self.dynamics.step(s, u_new)
            self.fallbacks.applied(at, s)
            rec = sol.record if k == 0 else replace(sol.record, iterations=0, solve_s=0.0)
            applied.append(AppliedStep(s, u_new, replace(rec, fallback=name)))
        self._guess = shift(sol.states, sol.inputs, self.dynamics)
        self._coasting, self._planned = False, True
        # the multipliers are worth starting from only after a clean solve
        self._multipliers = None
        if good and self._solved_by is self.problem:  # the backup's are not the first solver's
            # those of the answer applied (not of a re-solve on the way home that was dropped)
            lam = sol.multipliers
            assert lam is not None
            self._multipliers = (
                self.problem.shift_multipliers(*lam) if self.problem.length > 1 else lam
            )
        return applied

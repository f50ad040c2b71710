"""What shows that a fleet with inertia can still stop: certificates, made, checked, followed.

A certificate is either

- a :class:`~pursuit_nlp.plans.Plan`: inputs for some steps, then a held input that keeps
  every pursuer at rest, trusted once :func:`~pursuit_nlp.plans.plan_violation` has
  re-simulated it from the fleet's states and found it inside Q and apart; or
- a :class:`Chain`: inputs for some steps (re-simulated and checked the same way) and
  :class:`Boxes` for the states they reach, one box per pursuer, every two boxes
  ``collision_radius`` apart along an axis, each state in its box's braking set
  (:meth:`~pursuit_nlp.box_sets.BoxSet.certifies`): each pursuer can then stop inside its
  box, so none can meet another.

:class:`Certifier` makes them (braking LPs per pursuer, :func:`~pursuit_nlp.plans.braking_plan`)
and says what the fleet does when no new step is certified (:meth:`Certifier.follow`):
the certificate's next steps, which by construction leave it a certificate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .box_sets import BoxSet
from .constraints import TOL
from .linear_models import LinearModel
from .plans import HOLD_CHECK, Plan, braking_plan, fleet_plan, plan_violation, settled, simulate
from .scenario import Scenario
from .starts import initial_plan, start_horizon

__all__ = ["Boxes", "Certificate", "Certifier", "Chain"]


@dataclass
class Boxes:
    """One box ``[lo_i, hi_i]`` per pursuer, ``(n, m)`` each."""

    lo: np.ndarray
    hi: np.ndarray


@dataclass
class Chain:
    """Inputs ``(k, n, r)`` for the next ``k`` steps, and boxes that certify the fleet's
    states after them."""

    inputs: np.ndarray
    boxes: Boxes

    def moved(self, steps: int = 1) -> Chain:
        """The chain ``steps`` steps on."""
        return Chain(self.inputs[steps:], self.boxes)


Certificate = Plan | Chain


class Certifier:
    """Makes, checks and follows the certificates of one scenario's fleet.

    Parameters
    ----------
    scenario
        The scenario.
    steps
        Its braking horizon ``N_b``.
    sets
        Its braking sets of boxes, or None (then certificates are plans only).
    gap
        How far apart boxes must be (the collision radius and a margin).
    """

    def __init__(self, scenario: Scenario, steps: int, sets: BoxSet | None, gap: float) -> None:
        self.sc, self.steps, self.sets, self.gap = scenario, steps, sets, gap
        n = scenario.n_pursuers
        self.q = (np.tile(scenario.region.lower, (n, 1)), np.tile(scenario.region.upper, (n, 1)))

    def initial(self, S: np.ndarray) -> Certificate:
        """The certificate of a run's first states: boxes when they are found, else the
        start's braking plan (a ScenarioError for a start that has none)."""
        if self.sets is not None:
            found = self.sets.boxes(S, self.gap)
            if found is not None:
                return Chain(np.zeros((0, *S.shape[:1], self.sc.dynamics.input_dim)), Boxes(*found))
        return initial_plan(self.sc, S)

    def checked(self, S: np.ndarray, plan: Plan, hold: int = HOLD_CHECK) -> Plan | None:
        """``plan`` as flown (:func:`~pursuit_nlp.plans.settled`: its inputs clipped into U,
        held exactly where it ends) when, from ``S``, it keeps every constraint over its
        steps and ``hold`` held steps; else None."""
        dyn = self.sc.dynamics
        plan = plan.clipped(dyn)
        with np.errstate(all="ignore"):  # (flown once: settled and checked on the same states)
            states = simulate(dyn, S, plan.inputs)
        if hold > 0:  # (no held steps, no held input to settle)
            plan = settled(dyn, S, plan, states)
        return plan if plan_violation(self.sc, S, plan, hold, states) <= TOL else None

    def brake(
        self, S: np.ndarray, lo: np.ndarray, hi: np.ndarray, strict: bool = True
    ) -> Plan | None:
        """Each pursuer's compact braking plan inside its box (one LP each), checked as a
        fleet; None when there is none.  Not ``strict``: the least bad plans, unchecked
        (None only when an LP fails)."""
        plans = []
        for i, s in enumerate(S):
            own = self.sc.dynamics.model(i)
            model = LinearModel.of(own, lo[i], hi[i])
            plan = braking_plan(model, s[: own.state_dim], start_horizon(self.steps))
            if plan is None or (strict and plan.overshoot > 0):
                return None
            plans.append(plan)
        fleet = fleet_plan(self.sc.dynamics, plans)
        return self.checked(S, fleet) if strict else fleet

    def end(
        self, S: np.ndarray, cert: Certificate, steps: int, redraw: bool
    ) -> tuple[np.ndarray, Boxes | None]:
        """The states a certificate reaches from ``S`` after ``steps`` steps (a chain's: after
        its own steps, if it has no more), and boxes certifying them: boxes found around them
        when ``redraw`` or none are known, else the chain's own (None when there are none)."""
        if isinstance(cert, Chain) and len(cert.inputs) <= steps:
            e = simulate(self.sc.dynamics, S, cert.inputs)[-1] if len(cert.inputs) else S
            known: Boxes | None = cert.boxes
        else:
            inputs = cert.padded(steps) if isinstance(cert, Plan) else cert.inputs[:steps]
            e = simulate(self.sc.dynamics, S, inputs)[-1] if steps else S
            known = None
        if (known is not None and not redraw) or self.sets is None:
            return e, known
        found = self.sets.boxes(e, self.gap)
        return e, Boxes(*found) if found is not None else known

    def explicit(self, S: np.ndarray, chain: Chain, strict: bool = True) -> Plan | None:
        """A chain as a plan: its steps, then braking plans inside its boxes (else Q);
        checked, or not ``strict``: the least bad such plan, unchecked."""
        dyn, boxes = self.sc.dynamics, chain.boxes
        e = simulate(dyn, S, chain.inputs)[-1] if len(chain.inputs) else S
        brake = self.brake(e, boxes.lo, boxes.hi, strict) or self.brake(e, *self.q, strict)
        if brake is None:
            return None
        plan = Plan(np.concatenate([chain.inputs, brake.inputs]), brake.hold)
        return self.checked(S, plan) if strict else plan.clipped(dyn)

    def follow(self, S: np.ndarray, cert: Certificate, steps: int) -> tuple[Certificate, str]:
        """What the fleet follows for ``steps`` steps when no new step is certified, and its
        fallback name: the certificate's own steps (a plan checked again, and braked afresh if
        its hold has drifted; a chain's braking plans inside its boxes once its steps run
        out); ``none_feasible`` with the old certificate if nothing checks (a chain: its
        steps, then the least bad braking plans, unchecked; coasting would be the worst a
        fleet with inertia could do).  Only round-off beyond the tolerance leads there."""
        if isinstance(cert, Chain) and len(cert.inputs) >= steps:
            return cert, "previous_plan"
        if isinstance(cert, Chain):
            plan = self.explicit(S, cert)
        else:
            plan = self.checked(S, cert) or self.brake(S, *self.q)
        if plan is None:
            if isinstance(cert, Chain):
                return self.explicit(S, cert, strict=False) or cert, "none_feasible"
            return cert, "none_feasible"
        return plan, "previous_plan"

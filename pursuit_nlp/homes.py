"""Coming home: a pursuer at its ``home`` by step ``return_by`` and there for the rest of the run.

For a single integrator whose inputs each move one axis (``A = I``, the position map ``C``
picking coordinates of the state, each column of ``C B`` with at most one non-zero entry
and ``0`` in U) one step moves a position by any vector of the box ``[lo, hi]`` of
:func:`step_box` (exactly that box: the linear image of U is a box when every input moves
one axis).  ``k`` such steps reach exactly the box ``k [lo, hi]``, so the positions from which
home is reachable, within ``tol`` along each axis, in ``k`` steps are the box

.. math::

    P_t = [h - (R - t)^+ \\, hi - tol, \\; h - (R - t)^+ \\, lo + tol]

at step ``t`` for ``return_by = R``.  :meth:`Homes.bounds` gives it: the planner intersects
its position bounds with it at every step (linear bounds, no new constraints), and the
checks of :mod:`pursuit_nlp.constraints` measure how far a position is outside it
(``home``).  The boxes are recursively feasible: from any point of ``P_t`` inside Q some
input reaches ``P_{t+1}`` inside Q (``0`` is in ``[lo, hi]`` and home in Q), so holding
within reach of home never runs out of moves.  They know Q but neither the keep-out zones
(a home inside one is refused) nor the other pursuers (two homes closer than
``collision_radius`` are refused); a path home around a zone may still be blocked.

Fleets with inertia are refused: their reachable sets are not boxes.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .exceptions import ScenarioError
from .home_paths import HomePaths
from .scenario import PursuerDynamics, Scenario
from .zones import signed_distance

__all__ = [
    "DEFAULT_TOLERANCE",
    "Homes",
    "bound_states",
    "check_homes",
    "homes_of",
    "position_columns",
    "step_box",
]

#: ``home_tolerance`` when it is left out.
DEFAULT_TOLERANCE = 1e-3
#: How far inside a waypoint's box the planner is asked to stay (:meth:`Homes.kept_home`).
_INSIDE = 1e-7


def position_columns(C: np.ndarray) -> np.ndarray | None:
    """The state coordinate each position axis is, when ``C`` picks coordinates of the state
    (each row 0 but for one 1); None otherwise.  For a mixed fleet's ``C`` ``(n, m, d)``,
    each pursuer's ``(n, m)``, with ``-1`` for a pursuer whose map does not pick (None when
    none does)."""
    picks = np.all((C == 0) | (C == 1), axis=(-2, -1)) & np.all(
        np.count_nonzero(C, axis=-1) == 1, axis=-1
    )
    if not np.any(picks):
        return None
    if C.ndim == 2:
        return np.argmax(C, axis=-1)
    return np.where(picks[:, None], np.argmax(C, axis=-1), -1)


def bound_states(
    s_lo: np.ndarray,
    s_hi: np.ndarray,
    positions: tuple[np.ndarray, np.ndarray],
    columns: np.ndarray | None,
    active: int,
) -> None:
    """Tighten state bounds ``s_lo, s_hi`` ``(L, n, d)`` in place by position bounds
    ``(lo, hi)`` ``(L, n, m)`` on their first ``active`` steps, through the state coordinates
    ``columns`` that the positions are (:func:`position_columns`).  A pursuer whose map does
    not pick coordinates may only have infinite bounds (no home: the homes' models pick)."""
    lo, hi = positions
    cols = None if columns is None else np.broadcast_to(columns, lo.shape[1:])  # (n, m)
    bounded = np.any(np.isfinite(lo[:active]) | np.isfinite(hi[:active]), axis=(0, 2))
    ok = np.zeros(lo.shape[1], dtype=bool) if cols is None else np.all(cols >= 0, axis=1)
    if np.any(bounded & ~ok):
        raise ValueError("position bounds need a position map that picks coordinates")
    for i in np.flatnonzero(bounded):
        c = cols[i]  # type: ignore[index]
        s_lo[:active, i, c] = np.maximum(s_lo[:active, i, c], lo[:active, i])
        s_hi[:active, i, c] = np.minimum(s_hi[:active, i, c], hi[:active, i])


def _model_problem(dyn: PursuerDynamics) -> str | None:
    """Why homes cannot be planned exactly for these dynamics, or None when they can."""
    d = dyn.state_dim
    if not np.array_equal(dyn.A, np.eye(d)):
        return (
            "needs a single integrator (pursuers.dynamics.A = I); a fleet with inertia has no home"
        )
    C = dyn.C
    if position_columns(C) is None:
        return "needs pursuers.dynamics.position to pick coordinates of the state (rows of 0 and one 1)"
    M = C @ dyn.B
    if np.any(np.count_nonzero(M, axis=0) > 1):
        return "needs each input to move one axis (each column of position x B with one non-zero)"
    if np.any(dyn.u_lower > 0) or np.any(dyn.u_upper < 0):
        return "needs inputs that can hold a pursuer still (0 in [u_lower, u_upper])"
    return None


def step_box(dyn: PursuerDynamics) -> tuple[np.ndarray, np.ndarray]:
    """The box ``[lo, hi]`` of the displacements ``C B u``, ``u in U``, of one step (per axis:
    the sum of each input's interval ``M_aj [u_lower_j, u_upper_j]``, ``M = C B``)."""
    M = dyn.C @ dyn.B
    a, b = M * dyn.u_lower, M * dyn.u_upper
    return np.minimum(a, b).sum(axis=1), np.maximum(a, b).sum(axis=1)


def inputs_for(dyn: PursuerDynamics, move: np.ndarray) -> np.ndarray:
    """Inputs ``u`` in U with ``C B u = move``, for a ``move`` ``(m,)`` inside the step box
    of a model :func:`_model_problem` accepts (each input moves one axis).  Along each axis
    its inputs go the same fraction of the way from the end of U that moves least to the
    end that moves most: the sum is then linear in that fraction, from ``lo`` to ``hi``."""
    M = dyn.C @ dyn.B
    lo, hi = step_box(dyn)
    u = np.array(dyn.coast_input, dtype=float)
    for a in range(M.shape[0]):
        cols = np.flatnonzero(M[a])
        if cols.size == 0 or hi[a] <= lo[a]:
            continue
        least = np.where(M[a, cols] > 0, dyn.u_lower[cols], dyn.u_upper[cols])
        most = np.where(M[a, cols] > 0, dyn.u_upper[cols], dyn.u_lower[cols])
        frac = float(np.clip((move[a] - lo[a]) / (hi[a] - lo[a]), 0.0, 1.0))
        u[cols] = least + frac * (most - least)
    return u


class Homes:
    """The homes of a scenario's fleet, as per-axis boxes step by step.

    Attributes
    ----------
    who
        Indices of the pursuers that have a home.
    home, tolerance, return_by
        Their homes ``(h, m)``, tolerances ``(h,)`` and steps ``(h,)`` (``return_by`` when
        left out: the run's last step).
    lo, hi
        The boxes ``(h, m)`` of one step's displacements of each (:func:`step_box`).
    """

    def __init__(self, scenario: Scenario) -> None:
        ps = scenario.pursuers
        self.n, self.m = scenario.n_pursuers, scenario.dim
        self.who = np.array([i for i, p in enumerate(ps) if p.home is not None], dtype=int)
        self.home = np.array([ps[i].home for i in self.who], dtype=float).reshape(-1, self.m)
        self.tolerance = np.array([ps[i].home_tolerance for i in self.who], dtype=float)
        self.return_by = np.array(
            [scenario.steps if ps[i].return_by is None else ps[i].return_by for i in self.who],
            dtype=int,
        )
        boxes = [step_box(scenario.dynamics.model(i)) for i in self.who]
        self.lo = np.array([b[0] for b in boxes]).reshape(-1, self.m)
        self.hi = np.array([b[1] for b in boxes]).reshape(-1, self.m)
        self.region = scenario.region
        # around zones the boxes are not enough: a certified way home is kept as well
        self.paths = (
            HomePaths(
                self.home,
                self.tolerance,
                self.lo,
                self.hi,
                self.region,
                scenario.initial_positions[self.who],
            )
            if self.who.size and self.region.keep_out
            else None
        )

    def __bool__(self) -> bool:
        return bool(self.who.size)

    def joint_plan(self, step: int, positions: np.ndarray, radius: float) -> np.ndarray | None:
        """Positions ``(H + 1, n, m)`` of a plan that brings every homed pursuer home on time
        from ``positions`` ``(n, m)`` at the run's ``step``, around the zones and ``radius``
        apart (the others where they are), or None when none is found
        (:meth:`~pursuit_nlp.home_paths.HomePaths.joint_plan`; needs zones: ``paths``)."""
        assert self.paths is not None
        return self.paths.joint_plan(positions, self.who, self.return_by - step, radius)

    def kept_home(
        self, step: int, now: np.ndarray, want: np.ndarray, bounds: tuple[np.ndarray, np.ndarray]
    ) -> bool:
        """Tighten the position bounds ``(lo, hi)`` ``(n, m)`` of the run's ``step`` (in
        place) so that each homed pursuer that would lose its way home by going from
        ``now`` to ``want`` keeps it (:meth:`~pursuit_nlp.home_paths.HomePaths.waypoint`);
        whether any bound changed."""
        if self.paths is None:
            return False
        lo, hi = bounds
        changed = False
        for j, i in enumerate(self.who):
            left = int(self.return_by[j] - step)
            if self.paths.certified(j, want[i], left):
                continue
            node = self.paths.waypoint(j, now[i], want[i], left)
            if node is None:
                continue
            # a hair inside, so that a solver's bound tolerance cannot step out of it
            lo[i] = np.maximum(lo[i], node - self.hi[j] + _INSIDE)
            hi[i] = np.minimum(hi[i], node - self.lo[j] - _INSIDE)
            changed = True
        return changed

    def bounds(self, steps: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Position bounds ``(lo, hi)``, each ``(len(steps), n, m)`` (``(n, m)`` for one step),
        at the run's ``steps``: the box :math:`P_t` for a pursuer with a home, inside Q;
        infinite for the others."""
        t = np.atleast_1d(np.asarray(steps, dtype=int))
        lo = np.full((t.size, self.n, self.m), -np.inf)
        hi = np.full((t.size, self.n, self.m), np.inf)
        if self.who.size:
            k = np.maximum(self.return_by[None, :] - t[:, None], 0)[..., None]  # (T, h, 1)
            tol = self.tolerance[None, :, None]
            lo[:, self.who] = np.maximum(self.home - k * self.hi - tol, self.region.lower)
            hi[:, self.who] = np.minimum(self.home - k * self.lo + tol, self.region.upper)
        return (lo[0], hi[0]) if np.ndim(steps) == 0 else (lo, hi)

    def violation(self, step: int, positions: np.ndarray) -> float:
        """How far the positions ``(n, m)`` at ``step`` are outside their boxes (0 inside)."""
        lo, hi = self.bounds(step)
        with np.errstate(invalid="ignore"):  # inf - inf of the pursuers without a home
            out = np.maximum(lo - positions, positions - hi)[self.who]
        return float(out.max(initial=0.0))


@functools.lru_cache(maxsize=32)
def homes_of(scenario: Scenario) -> Homes:
    """The :class:`Homes` of a scenario (kept for the last few scenarios)."""
    return Homes(scenario)


def _shown(p: np.ndarray) -> str:
    return ", ".join(f"{x:g}" for x in p)


def steps_needed(
    dyn: PursuerDynamics, start: np.ndarray, home: np.ndarray, tol: float
) -> tuple[float, int, float, float]:
    """The binding axis's distance, the steps it needs (``math.inf``: never), its axis and
    the most a step moves along it, from position ``start`` to within ``tol`` of ``home``."""
    lo, hi = step_box(dyn)
    worst = (0.0, 0, 0, float(hi[0]))
    for a, diff in enumerate(home - start):
        rate = float(hi[a] if diff > 0 else -lo[a])
        gap = max(abs(float(diff)) - tol, 0.0)
        if gap == 0.0:
            need: float = 0
        elif rate <= 0.0:
            need = math.inf
        else:
            need = math.ceil(gap / rate - 1e-9)
        if need > worst[1] or (need == worst[1] and abs(diff) > worst[0]):
            worst = (abs(float(diff)), need, a, rate)
    return worst  # type: ignore[return-value]


def _check_reach(sc: Scenario, i: int) -> None:
    """Pursuer ``i``'s home lies in Q outside the zones, and is reachable from its start by
    its ``return_by`` (by its box, and around the zones by its lattice's way)."""
    p, path, dyn = sc.pursuers[i], f"pursuers.list[{i}]", sc.dynamics.model(i)
    home = np.asarray(p.home, dtype=float)
    if not sc.region.contains(home):
        raise ScenarioError(f"{path}.home", f"lies outside the region (position {_shown(home)})")
    for k, zone in enumerate(sc.region.keep_out):
        if float(signed_distance(zone, home)) < zone.margin:
            raise ScenarioError(
                f"{path}.home",
                f"lies in region.keep_out[{k}] (with its margin; position {_shown(home)})",
            )
    given = sc.steps if p.return_by is None else p.return_by
    if given > sc.steps:
        raise ScenarioError(f"{path}.return_by", f"must be at most steps ({sc.steps}), not {given}")
    start = p.s0 @ dyn.C.T
    default = "" if p.return_by is not None else " (the run's steps)"
    dist, need, a, rate = steps_needed(dyn, start, home, p.home_tolerance)
    if need > given:
        along = f" along {'xyz'[a]}" if sc.dim > 1 else ""
        needs = "can never get there" if math.isinf(need) else f"needs {need} steps"
        raise ScenarioError(
            f"{path}.return_by",
            f"home is {dist:.3g} away{along}, at most {rate:.3g} per step: {needs}, given "
            f"{given}{default}",
        )
    homes = homes_of(sc)
    paths = homes.paths
    if paths is None:
        return
    j = int(np.flatnonzero(homes.who == i)[0])
    around = paths.steps_home(j, start)
    if around > given:
        needs = (
            "no way home was found"
            if math.isinf(around)
            else f"the way home needs {around:.0f} steps"
        )
        raise ScenarioError(
            f"{path}.return_by",
            f"around region.keep_out {needs} (moving {_shown(paths.spacing[j])} per step along a "
            f"lattice from home), given {given}{default}",
        )


def check_homes(sc: Scenario) -> None:
    """Every home must be planned exactly (:func:`_model_problem`) in a fleet without
    inertia, lie in Q outside the keep-out zones, be reachable from its start by
    ``return_by`` (:func:`_check_reach`), keep ``collision_radius`` from every other home,
    and around zones the fleet must start with a joint plan home (errors name
    ``pursuers.list[i].home`` or ``.return_by``)."""
    from .safety import (
        analyse,
    )  # (here: safety's modules import the constraints, which import this)

    homed = [(i, p) for i, p in enumerate(sc.pursuers) if p.home is not None]
    for i, _ in homed:
        problem = _model_problem(sc.dynamics.model(i))
        if problem is not None:
            raise ScenarioError(f"pursuers.list[{i}].home", problem)
    if homed and analyse(sc.dynamics, sc.region).steps > 0:
        # a mixed fleet's other pursuers have inertia: its steps are the braking guard's,
        # whose certificates end at rest anywhere, not at a home
        raise ScenarioError(
            f"pursuers.list[{homed[0][0]}].home",
            "needs a fleet without inertia (another pursuer's model cannot hold every state "
            "still); a fleet with inertia has no homes yet",
        )
    for i, _ in homed:
        _check_reach(sc, i)
    r = sc.collision_radius
    for x, (i, p) in enumerate(homed):
        for j, q in homed[:x]:
            gap = float(np.linalg.norm(np.asarray(p.home) - np.asarray(q.home)))
            if gap < r:
                raise ScenarioError(
                    f"pursuers.list[{i}].home",
                    f"is {gap:.3g} from pursuer {j}'s home, closer than collision_radius {r:g}",
                )
    # around zones the run starts from a joint plan home (:mod:`pursuit_nlp.home_paths`)
    paths = homes_of(sc).paths if homed else None
    if paths is not None and homes_of(sc).joint_plan(0, sc.initial_positions, r) is None:
        raise ScenarioError(
            f"pursuers.list[{homed[-1][0]}].return_by",
            "around region.keep_out no joint way home was found that keeps the pursuers "
            f"collision_radius {r:g} apart on the way (each alone has one): give them more "
            "steps, or homes and starts whose ways do not cross",
        )

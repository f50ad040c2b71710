"""The fleet's part of a scenario file: pursuer dynamics, sensors, starts, and the check
that the starts satisfy P1's constraints (every error names its field's path).

For pursuers with inertia the check goes further (:func:`~pursuit_nlp.starts.check_safe_start`):
the model must be able to hold a pursuer at rest somewhere in Q, and every start must be
one from which the fleet can still stop inside Q without two pursuers coming closer than
``collision_radius``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .exceptions import ScenarioError
from .fields import integer, kind, mapping, matrix, number, vector
from .homes import DEFAULT_TOLERANCE, check_homes
from .mixed import MixedDynamics, fleet_dynamics
from .scenario import Pursuer, PursuerDynamics, Scenario, Sensing
from .starts import check_safe_start
from .values import frozen_array
from .zones import signed_distance

__all__ = ["check_start", "pursuers_section"]


#: The sharpest sensor: ``lambda`` times the smallest cell width squared.  Beyond it the
#: footprint ``1/sqrt(lambda)`` is under a hundredth of a cell, which the grid's nodes cannot
#: resolve (the objective is zero but on the nodes); the second derivatives hold ``lambda**2``.
MAX_SHARPNESS = 1e4
#: The largest ``lambda`` whose square (in the objective's Hessian) is a float with room left.
MAX_LAMBDA = 1e150


def _sensing(data: Any, path: str, default: Sensing | None, finest: float) -> Sensing:
    data = mapping(data, path, (), ("lambda", "f0"))
    if "lambda" in data:
        lam = number(data["lambda"], f"{path}.lambda")
        if lam <= 0:
            raise ScenarioError(f"{path}.lambda", f"must be positive, not {lam:g}")
        if lam > MAX_LAMBDA:
            raise ScenarioError(
                f"{path}.lambda", f"must be at most {MAX_LAMBDA:g} (its square must stay finite)"
            )
        if math.isfinite(finest) and lam * finest * finest > MAX_SHARPNESS:
            raise ScenarioError(
                f"{path}.lambda",
                f"{lam:g} makes a footprint (1/sqrt(lambda) = {lam**-0.5:.3g}) under a hundredth "
                f"of the smallest cell ({finest:.3g}), which the grid cannot resolve: "
                "use more cells or a smaller lambda",
            )
    elif default is not None:
        lam = default.lam
    else:
        raise ScenarioError(f"{path}.lambda", "is required")
    f0 = number(data["f0"], f"{path}.f0") if "f0" in data else (default.f0 if default else 1.0)
    if not 0.0 < f0 <= 1.0:
        raise ScenarioError(f"{path}.f0", f"must lie in (0, 1], not {f0:g}")
    return Sensing(lam, f0)


_DYNAMICS_KEYS = ("A", "B", "u_lower", "u_upper")


def _pursuer_dynamics(
    data: Any, m: int, path: str = "pursuers.dynamics", base: Any = None
) -> PursuerDynamics:
    """A model from its mapping at ``path``; ``base``: the fleet's mapping, whose keys a
    pursuer's ``dynamics`` leaves out are taken from (and must fit what it overrides)."""
    if base is None:
        dyn = mapping(data, path, _DYNAMICS_KEYS, ("position",))
    else:
        dyn = {**base, **mapping(data, path, (), (*_DYNAMICS_KEYS, "position"))}
    A = matrix(dyn["A"], f"{path}.A")
    d = A.shape[0]
    if A.shape[1] != d:
        raise ScenarioError(f"{path}.A", f"must be square, not {A.shape[0]} x {A.shape[1]}")
    B = matrix(dyn["B"], f"{path}.B", (d, None), "the rows of A")
    r = B.shape[1]
    lo = vector(dyn["u_lower"], f"{path}.u_lower", r, "the columns of B")
    hi = vector(dyn["u_upper"], f"{path}.u_upper", r, "the columns of B")
    bad = np.flatnonzero(hi < lo)
    if bad.size:
        i = int(bad[0])
        raise ScenarioError(
            f"{path}.u_upper[{i}]", f"must not be below u_lower[{i}] ({hi[i]:g} < {lo[i]:g})"
        )
    if dyn.get("position") is None:
        if d != m:
            raise ScenarioError(
                f"{path}.position",
                f"is required when the state dimension ({d}) differs from the region's ({m})",
            )
        C = frozen_array(np.eye(m))
    else:
        C = matrix(
            dyn["position"], f"{path}.position", (m, d), "region dimension x state dimension"
        )
    return PursuerDynamics(A=A, B=B, u_lower=lo, u_upper=hi, C=C)


def _home(item: dict[str, Any], path: str, m: int) -> tuple[np.ndarray | None, int | None, float]:
    """A pursuer's ``home``, ``return_by`` (None: the run's last step) and ``home_tolerance``."""
    if "home" not in item:
        for key in ("return_by", "home_tolerance"):
            if key in item:
                raise ScenarioError(f"{path}.{key}", "needs a home (pursuers.list[i].home)")
        return None, None, DEFAULT_TOLERANCE
    home = vector(item["home"], f"{path}.home", m, "the region's dimension")
    back = integer(item["return_by"], f"{path}.return_by", 1) if "return_by" in item else None
    tol = DEFAULT_TOLERANCE
    if "home_tolerance" in item:
        tol = number(item["home_tolerance"], f"{path}.home_tolerance")
        if tol < 0:
            raise ScenarioError(f"{path}.home_tolerance", f"must be at least 0, not {tol:g}")
    return home, back, tol


def pursuers_section(
    data: Any, m: int, finest: float = math.inf
) -> tuple[PursuerDynamics | MixedDynamics, tuple[Pursuer, ...], float]:
    """The ``pursuers`` section: the fleet's dynamics (mixed when pursuers override it), its pursuers and the collision radius
    (``finest``: the smallest cell width, which bounds how sharp a sensor may be)."""
    data = mapping(data, "pursuers", ("dynamics", "list"), ("sensing", "collision_radius"))
    dynamics = _pursuer_dynamics(data["dynamics"], m)
    default = (
        _sensing(data["sensing"], "pursuers.sensing", None, finest) if "sensing" in data else None
    )
    radius = number(data.get("collision_radius", 0.0), "pursuers.collision_radius")
    if radius < 0:
        raise ScenarioError("pursuers.collision_radius", f"must be at least 0, not {radius:g}")
    items = data["list"]
    if not isinstance(items, list) or not items:
        got = "an empty list" if isinstance(items, list) else kind(items)
        raise ScenarioError("pursuers.list", f"must be a non-empty list of pursuers, not {got}")
    pursuers = []
    for i, item in enumerate(items):
        path = f"pursuers.list[{i}]"
        item = mapping(
            item, path, ("s0",), ("dynamics", "sensing", "home", "return_by", "home_tolerance")
        )
        own = None
        if "dynamics" in item:
            own = _pursuer_dynamics(item["dynamics"], m, f"{path}.dynamics", data["dynamics"])
        model = own or dynamics
        s0 = vector(item["s0"], f"{path}.s0", model.state_dim, "the state dimension")
        if "sensing" in item:
            sensing = _sensing(item["sensing"], f"{path}.sensing", default, finest)
        elif default is not None:
            sensing = default
        else:
            raise ScenarioError(f"{path}.sensing", "is required when pursuers.sensing is not given")
        pursuers.append(Pursuer(s0, sensing, *_home(item, path, m), dynamics=own))
    fleet = fleet_dynamics([p.dynamics or dynamics for p in pursuers])
    return fleet, tuple(pursuers), radius


def check_start(sc: Scenario) -> None:
    """Initial positions must lie in Q, keep out of its zones and keep the collision radius (a planned
    trajectory could not otherwise satisfy the constraints from the start); a fleet with
    inertia must also be able to brake to rest from its starts without breaking them; homes
    must be reachable in time (:func:`~pursuit_nlp.homes.check_homes`)."""
    with np.errstate(
        over="ignore", invalid="ignore"
    ):  # huge finite entries give inf or nan: outside
        pos = sc.initial_positions
    for i, p in enumerate(pos):
        if not sc.region.contains(p, tol=1e-12):
            shown = ", ".join(f"{x:g}" for x in p)
            raise ScenarioError(
                f"pursuers.list[{i}].s0", f"starts outside the region (position {shown})"
            )
    for i, p in enumerate(pos):
        for k, zone in enumerate(sc.region.keep_out):
            gap = float(signed_distance(zone, p))
            if gap < zone.margin - 1e-12:
                shown = ", ".join(f"{x:g}" for x in p)
                where = (
                    "inside"
                    if gap <= 0
                    else f"{gap:.3g} from (closer than its margin {zone.margin:g})"
                )
                raise ScenarioError(
                    f"pursuers.list[{i}].s0",
                    f"starts {where} region.keep_out[{k}] (position {shown})",
                )
    r = sc.collision_radius
    for i in range(len(pos)):
        for j in range(i):
            with np.errstate(over="ignore"):
                dist = float(np.linalg.norm(pos[i] - pos[j]))
            if dist < r - 1e-12:
                raise ScenarioError(
                    f"pursuers.list[{i}].s0",
                    f"starts {dist:.3g} from pursuer {j}, closer than collision_radius {r:g}",
                )
    check_safe_start(sc)
    check_homes(sc)

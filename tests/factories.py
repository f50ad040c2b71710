"""Scenario factories shared by the tests: plain dicts (loaded by the tests) and their edits.

Every factory returns a fresh dict, so a test may change it in place.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def small_dict(**changes: Any) -> dict[str, Any]:
    """A small valid 2-D scenario (2 pursuers, 2 targets, 6 steps, 16 x 16 cells) as a dict."""
    d: dict[str, Any] = {
        "name": "small",
        "region": {"lower": [-2.0, -2.0], "upper": [2.0, 2.0]},
        "steps": 6,
        "grid": {"cells": [16, 16]},
        "targets": {
            "dynamics": {"A": [[1.0, 0.0], [0.0, 1.0]], "B": [[0.1, 0.0], [0.0, 0.1]]},
            "list": [
                {"x0": [-1.0, -1.0], "w_mean": [1.0, 1.0], "w_cov": [[2.5, 0.3], [0.3, 1.0]]},
                {"x0": [1.0, 1.0], "w_mean": [0.0, -1.0], "w_cov": [[1.0, 1.5], [1.5, 3.0]]},
            ],
        },
        "pursuers": {
            "dynamics": {
                "A": [[1.0, 0.0], [0.0, 1.0]],
                "B": [[0.1, 0.0], [0.0, 0.1]],
                "u_lower": [-1.0, -1.0],
                "u_upper": [1.0, 1.0],
            },
            "sensing": {"lambda": 0.25, "f0": 1.0},
            "collision_radius": 0.2,
            "list": [{"s0": [0.0, 1.0]}, {"s0": [0.0, -1.0]}],
        },
    }
    d = copy.deepcopy(d)
    d.update(copy.deepcopy(changes))
    return d


#: The steps of :func:`tiny`.
TINY_STEPS = 4


def tiny(**changes: Any) -> dict[str, Any]:
    """``small_dict`` on 4 steps and 10 x 10 cells: the command line's and the figures' case."""
    return small_dict(**{"steps": TINY_STEPS, "grid": {"cells": [10, 10]}, **changes})


def one_dimensional(
    steps: int = 4, cells: int = 32, starts: tuple[float, ...] = (-1.0, 1.0)
) -> dict[str, Any]:
    """A valid 1-D scenario on [-2, 2]: one target drifting right, pursuers at ``starts``."""
    return {
        "name": "line",
        "region": {"lower": [-2.0], "upper": [2.0]},
        "steps": steps,
        "grid": {"cells": [cells]},
        "targets": {
            "dynamics": {"B": [[0.1]]},
            "list": [{"x0": [0.0], "w_mean": [1.0], "w_cov": [[1.0]]}],
        },
        "pursuers": {
            "dynamics": {"A": [[1.0]], "B": [[0.1]], "u_lower": [-1.0], "u_upper": [1.0]},
            "sensing": {"lambda": 1.0},
            "list": [{"s0": [x]} for x in starts],
        },
    }


def three_dimensional() -> dict[str, Any]:
    """A valid 3-D scenario: the box [0, 1] x [0, 2] x [0, 3], Gauss-Legendre, one pursuer."""

    def eye() -> list[list[float]]:  # (a list of its own for each field: edits stay local)
        return [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]

    return {
        "name": "box",
        "region": {"lower": [0, 0, 0], "upper": [1, 2, 3]},
        "steps": 3,
        "grid": {"cells": 8, "rule": "gauss-legendre"},
        "targets": {
            "dynamics": {"B": eye()},
            "list": [{"x0": [0.5, 1, 1], "w_mean": [0, 0, 0], "w_cov": eye()}],
        },
        "pursuers": {
            "dynamics": {"A": eye(), "B": eye(), "u_lower": [-1, -1, -1], "u_upper": [1, 1, 1]},
            "sensing": {"lambda": 0.5},
            "list": [{"s0": [0.5, 0.5, 0.5]}],
        },
    }


def line_region() -> dict[str, Any]:
    """A 1-D run with two pursuers and two targets (one of them a point mass)."""
    return {
        "name": "line",
        "region": {"lower": [-2.0], "upper": [2.0]},
        "steps": 4,
        "grid": {"cells": [16]},
        "targets": {
            "dynamics": {"A": [[1.0]], "B": [[0.1]]},
            "list": [
                {"x0": [-1.0], "w_mean": [1.0], "w_cov": [[1.0]]},
                {"x0": [1.5], "w_mean": [-0.5], "w_cov": [[0.0]]},
            ],
        },
        "pursuers": {
            "dynamics": {"A": [[1.0]], "B": [[0.1]], "u_lower": [-1.0], "u_upper": [1.0]},
            "sensing": {"lambda": 1.0},
            "collision_radius": 0.2,
            "list": [{"s0": [-0.5]}, {"s0": [0.5]}],
        },
    }


def box_region() -> dict[str, Any]:
    """A 3-D run on [-1, 1]^3 with two pursuers and two targets (one of them a point mass)."""
    eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    tenth = [[0.1 * x for x in row] for row in eye]
    return {
        "name": "box",
        "region": {"lower": [-1.0] * 3, "upper": [1.0] * 3},
        "steps": 3,
        "grid": {"cells": [6, 6, 6]},
        "targets": {
            "dynamics": {"A": eye, "B": tenth},
            "list": [
                {
                    "x0": [0.5, 0.5, 0.0],
                    "w_mean": [0.0, 0.0, 1.0],
                    "w_cov": [[0.5 * x for x in row] for row in eye],
                },
                {"x0": [-0.5, 0.0, 0.0], "w_mean": [0.0] * 3, "w_cov": [[0.0] * 3] * 3},
            ],
        },
        "pursuers": {
            "dynamics": {"A": eye, "B": tenth, "u_lower": [-1.0] * 3, "u_upper": [1.0] * 3},
            "sensing": {"lambda": 1.0},
            "collision_radius": 0.2,
            "list": [{"s0": [0.0, 0.0, 0.5]}, {"s0": [0.0, 0.0, -0.5]}],
        },
    }


def double_integrator(n: int = 2, steps: int = 6, **planner: Any) -> dict[str, Any]:
    """``small_dict`` with ``n`` (at most 3) double integrators: state ``[x, y, vx, vy]``,
    acceleration input (``dt = 0.2``), position ``p = C s``; ``planner`` its planner section."""
    dt = 0.2
    d = small_dict(steps=steps)
    d["pursuers"]["dynamics"] = {
        "A": [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]],
        "B": [[0.5 * dt**2, 0], [0, 0.5 * dt**2], [dt, 0], [0, dt]],
        "u_lower": [-2.0, -2.0],
        "u_upper": [2.0, 2.0],
        "position": [[1, 0, 0, 0], [0, 1, 0, 0]],
    }
    starts = [[0.0, 1.0, 0.0, 0.0], [0.0, -1.0, 0.3, 0.0], [1.0, 0.0, 0.0, -0.3]]
    d["pursuers"]["list"] = [{"s0": s} for s in starts[:n]]
    planner = {k: v for k, v in planner.items() if v is not None}
    if planner:
        d["planner"] = planner
    return d


def integrator_dynamics(m: int, dt: float, a: float, drag: float = 0.0) -> dict[str, Any]:
    """The ``pursuers.dynamics`` of an ``m``-D double integrator with time step ``dt``,
    accelerations in ``[-a, a]`` and velocity decay ``drag`` (state ``[p, v]``)."""
    eye, zero = np.eye(m), np.zeros((m, m))
    A = np.block([[eye, dt * eye], [zero, (1.0 - drag * dt) * eye]])
    B = np.vstack([0.5 * dt**2 * eye, dt * eye])
    return {
        "A": A.tolist(),
        "B": B.tolist(),
        "u_lower": [-a] * m,
        "u_upper": [a] * m,
        "position": np.hstack([eye, zero]).tolist(),
    }


def inertial(
    lower: list[float],
    upper: list[float],
    starts: list[list[float]],
    steps: int = 8,
    dt: float = 0.2,
    a: float = 2.0,
    pull: list[float] | None = None,
    cells: int = 12,
    radius: float = 0.2,
    **planner: Any,
) -> dict[str, Any]:
    """Double integrators (``starts``: full states ``[p, v]``) on the box ``[lower, upper]``
    with one fast narrow target per pursuer, starting where the pursuer does and drifting by
    ``pull`` per unit time (default: out of Q along the first axis), so that the coverage
    pulls the pursuers against the walls."""
    m = len(lower)
    pull = pull if pull is not None else [3.0] + [0.0] * (m - 1)
    eye = np.eye(m)
    targets = [{"x0": list(s[:m]), "w_mean": pull, "w_cov": (0.05 * eye).tolist()} for s in starts]
    d: dict[str, Any] = {
        "name": "inertial",
        "region": {"lower": lower, "upper": upper},
        "steps": steps,
        "grid": {"cells": [cells] * m},
        "targets": {"dynamics": {"A": eye.tolist(), "B": (0.1 * eye).tolist()}, "list": targets},
        "pursuers": {
            "dynamics": integrator_dynamics(m, dt, a),
            "sensing": {"lambda": 2.0},
            "collision_radius": radius,
            "list": [{"s0": list(s)} for s in starts],
        },
    }
    planner = {k: v for k, v in planner.items() if v is not None}
    if planner:
        d["planner"] = planner
    return d


#: The three fleets of the README's inertia examples: a square with one pursuer, a 6 x 3
#: rectangle with four, a 3-D box with two (the model of docs/scenario.md: dt = 0.1,
#: |u| <= 1), each chased by targets that leave Q at the right.
SQUARE = ([0.0, 0.0], [4.0, 4.0], [[1.0, 2.0, 0.0, 0.0]])
RECTANGLE = (
    [0.0, 0.0],
    [6.0, 3.0],
    [[1.0, 0.5, 0.0, 0.0], [1.0, 1.5, 0.0, 0.0], [1.0, 2.5, 0.0, 0.0], [2.5, 1.5, 0.0, 0.0]],
)
BOX = ([0.0, 0.0, 0.0], [3.0, 2.0, 2.0], [[0.5, 1.0, 1.0, 0, 0, 0], [1.0, 0.5, 1.5, 0, 0, 0]])


def inertia_example(which: tuple, steps: int = 40, **planner: Any) -> dict[str, Any]:
    """One of :data:`SQUARE`, :data:`RECTANGLE`, :data:`BOX` with the model of
    docs/scenario.md (``dt = 0.1``, ``|u| <= 1``) and targets drifting right at 1.5."""
    lower, upper, starts = which
    m = len(lower)
    pull = [1.5] + [0.0] * (m - 1)
    d = inertial(lower, upper, starts, steps, 0.1, 1.0, pull, 20, **planner)
    for t in d["targets"]["list"]:
        t["w_cov"] = (0.2 * np.eye(m)).tolist()
    d["pursuers"]["sensing"] = {"lambda": 0.25}
    return d


def redundant_inputs(steps: int = 6) -> dict[str, Any]:
    """``small_dict`` with three inputs acting on a 2-D position (``B`` 2 x 3, rank 2): P2 is
    then a QP (many inputs fly the plan), not the unique answer of a full-rank ``B``."""
    d = small_dict(steps=steps)
    d["pursuers"]["dynamics"] = {
        "A": [[1.0, 0.0], [0.0, 1.0]],
        "B": [[0.1, 0.0, 0.05], [0.0, 0.1, 0.05]],
        "u_lower": [-1.0, -1.0, -1.0],
        "u_upper": [1.0, 1.0, 1.0],
    }
    return d


def one_target(**target: Any) -> dict[str, Any]:
    """``small_dict`` with a single target (``B = 0.1 I`` unless the target says otherwise)."""
    d = small_dict()
    d["targets"]["list"] = [target]
    return d


def hard(**planner: Any) -> dict[str, Any]:
    """Fast pursuers, sharp-ish sensors and a fast target: with ``max_iter`` 1 or 2 no
    strategy x solver converges at every step (small_dict's scenario is too easy for that:
    full + sqpmethod converges in 2 iterations from its greedy warm start)."""
    d = small_dict(steps=4, grid={"cells": [12, 12]}, planner=dict(planner))
    d["pursuers"]["dynamics"]["u_lower"] = [-3.0, -3.0]
    d["pursuers"]["dynamics"]["u_upper"] = [3.0, 3.0]
    d["pursuers"]["sensing"] = {"lambda": 2.0, "f0": 1.0}
    d["targets"]["list"][0]["w_mean"] = [5.0, 0.0]
    return d


def lone_target(
    A: Any, B: Any, w_mean: Any, w_cov: Any, cells: int = 60, **tracking: Any
) -> dict[str, Any]:
    """One target in the middle of [-3, 3]^2 over 12 steps, one pursuer whose sensor reaches
    nowhere near it; ``tracking`` the tracking section, when given."""
    d = small_dict(
        region={"lower": [-3.0, -3.0], "upper": [3.0, 3.0]},
        steps=12,
        grid={"cells": [cells, cells]},
    )
    d["targets"] = {"list": [{"x0": [-0.4, 0.3], "w_mean": w_mean, "w_cov": w_cov, "A": A, "B": B}]}
    d["pursuers"]["sensing"] = {"lambda": 50.0, "f0": 1.0}
    d["pursuers"]["list"] = [{"s0": [2.9, -2.9]}]
    if tracking:
        d["tracking"] = tracking
    return d


def skewed_target() -> dict[str, Any]:
    """One target with a non-symmetric, non-identity ``A``, a 2 x 3 ``B`` and a full noise
    covariance, over 12 steps."""
    d = small_dict(steps=12)
    d["targets"] = {
        "list": [
            {
                "x0": [0.3, -0.2],
                "A": [[0.95, 0.2], [-0.1, 0.9]],
                "B": [[0.1, 0.0, 0.05], [0.0, 0.1, -0.02]],
                "w_mean": [1.0, -0.5, 0.2],
                "w_cov": [[1.0, 0.2, 0.0], [0.2, 0.5, 0.1], [0.0, 0.1, 0.3]],
            }
        ]
    }
    return d


# ---------------------------------------------------------------------------
# Edits of a scenario dict by field path, and files


def _split(path: str) -> list[str | int]:
    """``"targets.list[0].w_cov"`` -> ``["targets", "list", 0, "w_cov"]``."""
    keys: list[str | int] = []
    for part in path.split("."):
        name, *indices = re.split(r"\[", part)
        if name:
            keys.append(name)
        keys.extend(int(i.rstrip("]")) for i in indices)
    return keys


def put(d: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """Set the field at ``path`` (creating mappings on the way) and return ``d``."""
    *parents, last = _split(path)
    node: Any = d
    for k in parents:
        if isinstance(k, str) and k not in node:
            node[k] = {}
        node = node[k]
    node[last] = value
    return d


def drop(d: dict[str, Any], path: str) -> dict[str, Any]:
    """Delete the field at ``path`` and return ``d``."""
    *parents, last = _split(path)
    node: Any = d
    for k in parents:
        node = node[k]
    del node[last]
    return d


def write_text(folder: Path, text: str | bytes, name: str = "case.yaml") -> Path:
    """``text`` (or bytes) written to ``folder / name``; the path."""
    path = folder / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def swarm(n: int = 9, cells: int = 60, steps: int = 4, **planner: Any) -> dict[str, Any]:
    """``n`` narrow sensors (lambda 1, f0 0.9) on a lattice over a square of ``cells / 10``
    per side on ``cells x cells`` cells, 3 targets: a fleet whose sensors see a small part
    of the region each (``planner.coverage: auto`` takes the patches)."""
    side = cells / 10
    cols = -(-n // int(n**0.5))
    rows = -(-n // cols)
    lattice = [
        [(i + 0.5) * side / cols, (j + 0.5) * side / rows] for j in range(rows) for i in range(cols)
    ]
    return {
        "name": f"swarm-{n}",
        "region": {"lower": [0.0, 0.0], "upper": [side, side]},
        "steps": steps,
        "grid": {"cells": [cells, cells]},
        "targets": {
            "dynamics": {"A": [[1.0, 0.0], [0.0, 1.0]], "B": [[0.3, 0.0], [0.0, 0.3]]},
            "list": [
                {
                    "x0": [0.3 * side, 0.4 * side],
                    "w_mean": [1.0, 0.5],
                    "w_cov": [[1.0, 0.2], [0.2, 1.0]],
                },
                {
                    "x0": [0.7 * side, 0.6 * side],
                    "w_mean": [-0.5, 0.0],
                    "w_cov": [[2.0, 0.0], [0.0, 1.0]],
                },
                {
                    "x0": [0.5 * side, 0.8 * side],
                    "w_mean": [0.0, -1.0],
                    "w_cov": [[0.5, 0.1], [0.1, 0.5]],
                },
            ],
        },
        "pursuers": {
            "dynamics": {
                "A": [[1.0, 0.0], [0.0, 1.0]],
                "B": [[0.5, 0.0], [0.0, 0.5]],
                "u_lower": [-1.0, -1.0],
                "u_upper": [1.0, 1.0],
            },
            "sensing": {"lambda": 1.0, "f0": 0.9},
            "collision_radius": 0.5,
            "list": [{"s0": p} for p in lattice[:n]],
        },
        "planner": {"strategy": "greedy", "solver": "sqpmethod", **planner},
    }


def with_lost_person(expected: float = 2.0, steps: int = 6, **changes: Any) -> dict[str, Any]:
    """``small_dict`` with the shipped lost-person map (a 6 x 3 raster) laid over
    [-2, 2] x [-1, 1], standing for ``expected`` targets, diffusing by 0.01 I per step, mixed
    with the two Gaussian targets."""
    d = small_dict(steps=steps, **changes)
    d["targets"]["maps"] = [
        {
            "file": str(SCENARIOS / "lost_person.npy"),
            "region": {"lower": [-2.0, -1.0], "upper": [2.0, 1.0]},
            "expected": expected,
            "diffusion_cov": [[0.01, 0.0], [0.0, 0.01]],
        }
    ]
    return d


#: The zones of :func:`zoned`: a disc with a margin, a box and a triangle, on [0, 6] x [0, 3].
ZONES = [
    {"disc": {"center": [2.0, 1.5], "radius": 0.5}, "margin": 0.05},
    {"box": {"lower": [4.0, 0.0], "upper": [4.5, 1.0]}},
    {"polygon": [[1.0, 2.0], [1.5, 2.8], [0.5, 2.6]]},
]


def zoned(steps: int = 8, **changes: Any) -> dict[str, Any]:
    """Three pursuers on [0, 6] x [0, 3] with the keep-out zones :data:`ZONES` in the way
    of targets that drift east through them (24 x 12 cells)."""
    d = small_dict(steps=steps, grid={"cells": [24, 12]}, **changes)
    d["name"] = "zoned"
    d["region"] = {"lower": [0.0, 0.0], "upper": [6.0, 3.0], "keep_out": copy.deepcopy(ZONES)}
    d["targets"]["list"] = [
        {"x0": [2.6, 1.4], "w_mean": [1.0, 0.0], "w_cov": [[1.0, 0.0], [0.0, 0.5]]},
        {"x0": [4.0, 1.5], "w_mean": [1.0, -1.0], "w_cov": [[0.8, 0.2], [0.2, 0.6]]},
    ]
    d["pursuers"]["sensing"]["lambda"] = 1.0
    d["pursuers"]["list"] = [{"s0": [1.3, 1.5]}, {"s0": [3.6, 0.5]}, {"s0": [1.2, 2.9]}]
    return d

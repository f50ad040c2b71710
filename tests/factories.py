"""Small scenario factories shared by the tests (plain dicts, loaded by the tests)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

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
    d.update(changes)
    return d


def one_dimensional(steps: int = 4, cells: int = 32, starts: tuple[float, ...] = (-1.0, 1.0)) -> dict[str, Any]:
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

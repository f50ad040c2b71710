"""What a fleet with inertia needs to stay safe, worked out once per model and kept on disk.

A planner that looks one step (or a short window) ahead can steer a pursuer with inertia
into a state from which it can no longer stop inside Q, or no longer avoid another.  The
planner therefore only applies steps after which the fleet can still brake to rest inside
Q with every two pursuers ``collision_radius`` apart (recursive feasibility; the argument
is in :mod:`pursuit_nlp.braking`).  :func:`analyse` gives what that takes for a model:

- ``steps``, the braking horizon ``N_b`` (:func:`~pursuit_nlp.braking.braking_steps`): 0
  for a model whose every state can be held where it is (a single integrator with ``0``
  in U), whose planning is then exactly as it always was;
- ``boxes``, the safe sets of the one-step planner as linear rows
  (:mod:`pursuit_nlp.box_sets`), for models made of per-axis parts; None otherwise;
- ``problem``: why no state can be held at rest inside Q, for a model that cannot be
  kept there at all (a scenario error).

They take a second or two of LPs for a new model, so they are kept on disk next to the
compiled objective (:func:`~pursuit_nlp.compiled.cache_dir`), keyed by a fingerprint of
the dynamics and the region, and in memory for the process.  :func:`method` says how a
window keeps the guarantee: ``terminal`` (the box rows on its last state, for models with
box sets), ``tail`` (a braking tail of ``N_b`` constrained steps ending at rest appended
to the window: exact for any linear model) or ``none``.
"""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .box_sets import BoxSet, box_set
from .braking import braking_steps, holds_everywhere, rest_problem
from .compiled import cache_dir
from .linear_models import LinearModel
from .scenario import PursuerDynamics, Region

if TYPE_CHECKING:
    from .mixed import MixedDynamics
from .values import fingerprint

__all__ = [
    "METHODS",
    "ONE_STEP_SLOTS",
    "Safety",
    "analyse",
    "cache_file",
    "method",
    "stored",
    "terminal_slots",
]

#: How a window keeps a fleet with inertia safe (:func:`method`).
METHODS = ("none", "terminal", "tail")
#: Rows of the braking set a one-step window holds per pursuer (:func:`terminal_slots`).
ONE_STEP_SLOTS = 10
#: Bumped when what is stored changes, so that older files are not read.
_VERSION = "safety-4"
_MEMORY: dict[str, Safety] = {}
_LOCK = threading.Lock()


@dataclass(frozen=True, eq=False)
class Safety:
    """The braking horizon, the box rows (or None) and the model's problem (or None)."""

    steps: int
    boxes: BoxSet | None
    problem: str | None = None


def method(safety: Safety, length: int) -> str:
    """How a window of ``length`` steps keeps the fleet safe: ``none`` when nothing is needed
    (``N_b = 0``), ``terminal`` for a model with braking sets of boxes, else ``tail``."""
    if safety.steps == 0 or safety.problem is not None:
        return "none"
    return "terminal" if safety.boxes is not None else "tail"


def terminal_slots(safety: Safety, length: int) -> int:
    """Rows of the braking set a ``terminal`` window holds per pursuer: a few, picked per
    step, for a one-step window (its next state reaches only a few facets); every row on the
    state for a longer one (its last state can reach any)."""
    if safety.boxes is None:
        return 0
    return ONE_STEP_SLOTS if length == 1 else int(safety.boxes.state_rows.size)


def _compute(dynamics: PursuerDynamics, region: Region) -> Safety:
    model = LinearModel.of(dynamics, region.lower, region.upper)
    problem = rest_problem(model)
    if problem is not None:
        return Safety(0, None, problem)
    steps = braking_steps(model)
    return Safety(steps, box_set(model, steps) if steps else None)


_FIELDS = ("Gs", "Gl", "Gu", "g", "lower", "upper")


def _save(path: os.PathLike[str], safety: Safety) -> None:
    """Write ``safety`` to ``path`` atomically (a staged file renamed into place)."""
    meta = {"steps": safety.steps, "problem": safety.problem, "boxes": safety.boxes is not None}
    arrays = {k: getattr(safety.boxes, k) for k in _FIELDS} if safety.boxes is not None else {}
    staged = f"{os.fspath(path)}.{os.getpid()}.part"
    with open(staged, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(staged, path)


def _load(path: os.PathLike[str]) -> Safety | None:
    """The :class:`Safety` stored at ``path``, or None when it cannot be read."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            boxes = BoxSet(*(np.array(data[k]) for k in _FIELDS)) if meta["boxes"] else None
        return Safety(int(meta["steps"]), boxes, meta["problem"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def cache_file(dynamics: PursuerDynamics, region: Region) -> Path:
    """Where the analysis of a model is kept on disk."""
    return cache_dir() / f"safety_{fingerprint(_VERSION, dynamics, region)[:24]}.npz"


def stored(dynamics: PursuerDynamics, region: Region) -> Safety | None:
    """The analysis of a model as kept on disk, or None (not computed, or unreadable)."""
    path = cache_file(dynamics, region)
    return _load(path) if path.exists() else None


def analyse(dynamics: PursuerDynamics | MixedDynamics, region: Region) -> Safety:
    """The :class:`Safety` of a model on a region: from memory, from disk, or computed (and
    kept in both).  A model whose every state can be held is answered without LPs.  A mixed
    fleet's is its models' (the longest braking, the first problem; no box rows), which
    :func:`~pursuit_nlp.starts.check_safe_start` accepts only without braking."""
    if dynamics.mixed:
        parts = [analyse(md, region) for md, _ in dynamics.groups(len(dynamics.models))]
        problem = next((part.problem for part in parts if part.problem is not None), None)
        return Safety(max(part.steps for part in parts), None, problem)
    key = fingerprint(_VERSION, dynamics, region)
    with _LOCK:
        known = _MEMORY.get(key)
    if known is not None:
        return known
    model = LinearModel.of(dynamics, region.lower, region.upper)
    if holds_everywhere(model):  # a single integrator with 0 in U: no LP, nothing changes
        safety = Safety(0, None)
    else:
        path = cache_file(dynamics, region)
        safety = stored(dynamics, region)
        if safety is None:
            safety = _compute(dynamics, region)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                _save(path, safety)
            except OSError:
                pass  # an unwritable cache only costs the computation next time
    with _LOCK:
        _MEMORY[key] = safety
    return safety

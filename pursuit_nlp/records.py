"""What one window solve gave: its iterate and record, from a solver's status, an error it
raised, or a signal it caught (which is raised again, as the signal)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import status as st
from .console import pending

__all__ = ["StepRecord", "WindowSolution", "interrupt_in", "run_solver"]


@dataclass
class StepRecord:
    """What happened in one solve (and, for applied steps, which fallback if any)."""

    status: str
    raw_status: str
    iterations: int
    solve_s: float
    fallback: str | None = None
    solver: str = ""  # the solver whose answer this is (``auto`` runs two)


@dataclass
class WindowSolution:
    """A window solve's iterate and record."""

    states: np.ndarray  # (L, n, d)
    inputs: np.ndarray  # (L, n, r)
    record: StepRecord
    hold: np.ndarray | None = None  # (n, r): the input held after a braking tail
    #: ``(lam_x, lam_g)`` of the solve that gave it (copies: a later solve of the same NLP,
    #: a discarded re-solve say, does not change them)
    multipliers: tuple[np.ndarray, np.ndarray] | None = None


def interrupt_in(exc: BaseException) -> BaseException | None:
    """The ``KeyboardInterrupt`` that CasADi wrapped into ``exc``, if any.

    A signal handler that raises while CasADi checks for signals inside a solve leaves the
    interrupt as the context of CasADi's own error (``KeyboardInterruptException``, or a
    ``SystemError`` from the buffer call); it is what the caller must see.
    """
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return seen
        seen = seen.__cause__ or seen.__context__
    if "KeyboardInterrupt" in str(exc):  # CasADi kept only the name: which signal was it?
        return pending() or KeyboardInterrupt()
    return None


def run_solver(solver: Any, x0: np.ndarray, solver_name: str) -> tuple[np.ndarray, StepRecord]:
    """Call ``solver`` on its prepared buffers; its iterate and record.

    ``solver`` is a :class:`~pursuit_nlp.buffered.BufferedSolver` whose buffers are
    prepared, or anything with its ``evaluate()``, ``io`` and ``stats()``; ``x0`` is the
    start, kept as the iterate when the solver raises.
    """
    t0 = time.perf_counter()
    stats: Mapping[str, Any]
    try:
        solver.evaluate()
        x = solver.io["x"].copy()
    except (RuntimeError, SystemError) as exc:
        interrupt = interrupt_in(exc)
        if interrupt is not None:  # Ctrl-C (or a signal) caught by CasADi's own check
            raise interrupt from None
        # a solver that throws instead of returning a status
        x, stats = (
            x0,
            {"return_status": f"exception: {str(exc).strip()[:120]}", "success": False},
        )
    else:
        try:
            stats = solver.stats()
        except RuntimeError:  # e.g. sqpmethod stopped by a failed convexification
            stats = {"return_status": "no_status", "success": False}
    elapsed = time.perf_counter() - t0
    status, raw = st.classify(stats)
    iterations = int(stats.get("iter_count", 0))
    return x, StepRecord(status, raw, iterations, elapsed, solver=solver_name)

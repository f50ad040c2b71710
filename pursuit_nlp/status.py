"""One small status vocabulary for every solver (after cvxpy's).

Each solve keeps its solver's own return code as well (``raw``); the statuses below
are what the rest of the library reasons with.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ACCEPTABLE", "CONVERGED", "FAILED", "INFEASIBLE", "MAX_ITER", "OPTIMAL", "classify"]

OPTIMAL = "optimal"
"""The solver met its tolerances."""
ACCEPTABLE = "optimal_inaccurate"
"""IPOPT's 'acceptable level': converged to looser tolerances."""
MAX_ITER = "max_iter"
"""Stopped at the iteration or time limit."""
INFEASIBLE = "infeasible"
"""The solver found (or got stuck on) an infeasible point."""
FAILED = "failed"
"""Any other failure: step computation, invalid numbers, restoration, QP failure."""

#: Statuses that count as converged.
CONVERGED = frozenset({OPTIMAL, ACCEPTABLE})

_BY_RAW = {
    "Solve_Succeeded": OPTIMAL,
    "Solved_To_Acceptable_Level": ACCEPTABLE,
    "Maximum_Iterations_Exceeded": MAX_ITER,
    "Maximum_CpuTime_Exceeded": MAX_ITER,
    "Maximum_WallTime_Exceeded": MAX_ITER,
    "Infeasible_Problem_Detected": INFEASIBLE,
    "Restoration_Failed": INFEASIBLE,
    "Search_Direction_Becomes_Too_Small": FAILED,
    "Diverging_Iterates": FAILED,
    "Error_In_Step_Computation": FAILED,
    "Invalid_Number_Detected": FAILED,
    "Not_Enough_Degrees_Of_Freedom": FAILED,
}


def classify(stats: dict[str, Any]) -> tuple[str, str]:
    """Map a CasADi solver's ``stats()`` to ``(status, raw_code)``."""
    raw = str(stats.get("return_status", "unknown"))
    if raw in _BY_RAW:
        status = _BY_RAW[raw]
    elif stats.get("success", False):
        status = OPTIMAL
    elif "iter" in raw.lower():
        status = MAX_ITER
    elif "infeasib" in raw.lower():
        status = INFEASIBLE
    else:
        status = FAILED
    if status == OPTIMAL and not stats.get("success", True):
        status = FAILED
    return status, raw

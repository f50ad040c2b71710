"""The one-screen summaries the commands print at the end of a run."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .constraints import TOL
from .results import RunResult
from .scenario import Scenario

__all__ = ["count", "simulate_summary", "solve_summary"]


def count(k: int, what: str) -> str:
    """``"1 step"``, ``"3 steps"``."""
    return f"{k} {what}" + ("" if k == 1 else "s")


def solve_summary(
    result: RunResult,
    sc: Scenario,
    violations: dict[str, float],
    outdir: Path,
    names: list[str],
    t_plots: float,
) -> str:
    """What ``solve`` did: the scenario, planner, objective, statuses, feasibility, times, files."""
    counts = Counter(result.status)
    statuses = ", ".join(f"{c} {s}" for s, c in counts.most_common())
    if result.failed_steps:
        shown = ", ".join(map(str, result.failed_steps[:8])) + (
            " ..." if len(result.failed_steps) > 8 else ""
        )
        fallbacks = ", ".join(sorted({f for f in result.fallback if f}))
        statuses += f" (not converged: steps {shown}; applied: {fallbacks or 'solver iterate'})"
    if not result.control_found:
        statuses += "; control QP (P2) not solved"
    worst = max(violations.values())
    feas = (
        f"{'ok' if worst <= TOL else 'VIOLATED'}: largest violation {worst:.1e} (tolerance {TOL:g})"
    )
    tm = result.timings
    phases = [
        ("weights", "weights_s"),
        ("build", "build_s"),
        ("solve", "solve_s"),
        ("control", "control_s"),
    ]
    times = ", ".join(f"{label} {tm[key]:.2f} s" for label, key in phases if key in tm)
    if t_plots:
        times += f", figures {t_plots:.2f} s"
    if "total_s" in tm:
        times += f" (planning total {tm['total_s']:.2f} s)"
    horizon = f", horizon {result.horizon}" if result.strategy == "receding" else ""
    size = ", ".join(
        count(k, what)
        for k, what in (
            (sc.n_pursuers, "pursuer"),
            (sc.n_targets, "target"),
            *(((len(sc.maps), "prior map"),) if sc.maps else ()),
            (sc.steps, "step"),
        )
    )
    H = result.objective
    objective = f"total {result.objective_total:.6g} (per step {np.min(H):.4g} .. {np.max(H):.4g})"
    solver = result.solver
    if solver == "auto" and result.solved_by:
        used = Counter(result.solved_by)
        solver += " (" + ", ".join(f"{s} {count(c, 'step')}" for s, c in used.most_common()) + ")"
    rows = [
        ("scenario", f"{result.scenario}: {size}"),
        ("planner", f"{result.strategy}{horizon}, {solver}"),
        ("objective", objective),
        ("statuses", statuses),
        ("feasibility", feas),
        ("time", times),
        ("output", f"{outdir}{os.sep}  ({', '.join(names)})"),
    ]
    return "\n".join(f"{k:<12} {v}" for k, v in rows)


def simulate_summary(
    metrics: list[dict[str, Any]], outdir: Path, paired: dict[str, Any] | None = None
) -> str:
    """What ``simulate`` found: per mode the detected share with its interval, the tracking
    error and the speed; with both loops, their paired difference; where the outputs are."""
    lines = []
    for m in metrics:
        lo, hi = m["detected_fraction_ci95"]
        err = m["tracking_error_mean"]  # None when no belief kept any mass in Q
        lines.append(
            f"{m['mode']:>6} loop: {m['runs']} runs, detected {m['detected_fraction_mean']:.3f} "
            f"[{lo:.3f}, {hi:.3f}] of target-steps, tracking error "
            f"{'n/a' if err is None else f'{err:.3f}'}, {m['episodes_per_second']:.2f} episodes/s"
        )
    if paired is not None:
        lo, hi = paired["detected_fraction_difference_ci95"]
        verdict = "a gain" if lo > 0 else ("a loss" if hi < 0 else "no clear difference")
        lines.append(
            f"closed - open: {paired['detected_fraction_difference_mean']:+.3f} [{lo:+.3f}, {hi:+.3f}] "
            f"of target-steps, paired by episode ({verdict}); the closed loop did better in "
            f"{100 * paired['closed_better_share']:.0f} % of the episodes"
        )
    lines.append(f"outputs in {outdir}")
    return "\n".join(lines)

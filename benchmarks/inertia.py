"""Study ``inertia``: what keeping a fleet with inertia able to stop costs, and that it does.

Cost: greedy on the Fig. 4 scenario with double integrators (its targets, grid, steps and
starts, at rest; ``dt = 0.1``, ``|u| <= 1`` as its single integrators' speed) against the
single-integrator Fig. 4 greedy run, alternating in one process, ``repeats`` times, both
solvers; the whole ``solve()`` call, ratio per pair, target ``<= 2``.  The braking analysis
of a new model (done once, kept on disk) is timed apart, in fresh processes with an empty
cache.  Safety: the three examples of the README (a square with one pursuer, a 6 x 3
rectangle with four, a 3-D box with two, targets leaving Q at the right) solved by greedy
with both solvers and by ``receding`` (horizon 10) and ``full`` with IPOPT: how far any
pursuer gets outside Q, how close any two come, fallbacks and unconverged steps.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import pursuit_nlp as pn
from pursuit_nlp.scenario import SOLVERS, Scenario

from .harness import (
    SCENARIOS,
    Config,
    finish,
    machine_info,
    prime,
    round_robin,
    run_solve,
    stats,
    summarize,
    target,
)
from .plotting import COLORS, footer, plt, save

__all__ = ["EXAMPLES", "fig4_inertial", "inertia", "section"]

#: The double integrator of docs/scenario.md for ``m`` axes: ``dt = 0.1``, ``|u| <= 1``.
DT, ACCEL = 0.1, 1.0
#: The README's examples: (name, lower, upper, starts at rest).
EXAMPLES = (
    ("square", [0.0, 0.0], [4.0, 4.0], [[1.0, 2.0]]),
    ("rectangle 6 x 3", [0.0, 0.0], [6.0, 3.0], [[1.0, 0.5], [1.0, 1.5], [1.0, 2.5], [2.5, 1.5]]),
    ("3-D box", [0.0] * 3, [3.0, 2.0, 2.0], [[0.5, 1.0, 1.0], [1.0, 0.5, 1.5]]),
)
#: How the examples are solved.
EXAMPLE_PLANNERS = (
    ("greedy", None, "ipopt"),
    ("greedy", None, "sqpmethod"),
    ("receding", 10, "ipopt"),
    ("full", None, "ipopt"),
)


def _dynamics(m: int) -> dict[str, Any]:
    eye, zero = np.eye(m), np.zeros((m, m))
    return {
        "A": np.block([[eye, DT * eye], [zero, eye]]).tolist(),
        "B": np.vstack([0.5 * DT**2 * eye, DT * eye]).tolist(),
        "u_lower": [-ACCEL] * m,
        "u_upper": [ACCEL] * m,
        "position": np.hstack([eye, zero]).tolist(),
    }


def fig4_inertial_dict() -> dict[str, Any]:
    """``paper_fig4.yaml`` with double integrators starting at rest where its pursuers do."""
    data = yaml.safe_load((SCENARIOS / "paper_fig4.yaml").read_text())
    data["name"] = "paper-fig4-inertial"
    data["pursuers"]["dynamics"] = _dynamics(2)
    data["pursuers"]["list"] = [
        {"s0": list(p["s0"]) + [0.0, 0.0]} for p in data["pursuers"]["list"]
    ]
    return data


def fig4_inertial() -> Scenario:
    """The fleet of :func:`fig4_inertial_dict`."""
    return pn.load_scenario(fig4_inertial_dict())


def example_dict(name: str, lower: list[float], upper: list[float], starts: list) -> dict[str, Any]:
    """One example: the pursuers at rest at ``starts``, one target each drifting right at
    1.5 (leaving Q), 40 steps."""
    m = len(lower)
    eye = np.eye(m)
    pull = [1.5] + [0.0] * (m - 1)
    return {
        "name": name.replace(" ", "-"),
        "region": {"lower": lower, "upper": upper},
        "steps": 40,
        "grid": {"cells": [20] * m},
        "targets": {
            "dynamics": {"A": eye.tolist(), "B": (0.1 * eye).tolist()},
            "list": [{"x0": s, "w_mean": pull, "w_cov": (0.2 * eye).tolist()} for s in starts],
        },
        "pursuers": {
            "dynamics": _dynamics(m),
            "sensing": {"lambda": 0.25},
            "collision_radius": 0.2,
            "list": [{"s0": list(s) + [0.0] * m} for s in starts],
        },
    }


def _cost(repeats: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The single-integrator and the inertial Fig. 4, greedy, alternating: raw rows, summary."""
    single = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    inertial = fig4_inertial()
    configs = []
    for solver in SOLVERS:
        for fleet, sc in (("single integrator", single), ("double integrator", inertial)):
            configs.append(
                Config(
                    keys={"solver": solver, "fleet": fleet},
                    run=lambda sc=sc, solver=solver: run_solve(sc, "greedy", None, solver),
                    prime=lambda sc=sc, solver=solver: prime(sc, solver),
                    prime_key=(sc.name, solver),
                )
            )
    raw = round_robin(configs, repeats, "inertia")
    summary = summarize(raw, ["solver", "fleet"], ("wall_s", "solve_s", "iterations", "objective"))
    for solver in SOLVERS:
        pairs = {(r["fleet"], r["repeat"]): r["wall_s"] for r in raw if r["solver"] == solver}
        ratios = [
            pairs[("double integrator", k)] / pairs[("single integrator", k)]
            for (fleet, k) in pairs
            if fleet == "single integrator" and ("double integrator", k) in pairs
        ]
        med, lo, hi = stats(ratios)
        summary.append(
            {
                "solver": solver,
                "fleet": "ratio",
                "ratio_median": med,
                "ratio_min": lo,
                "ratio_max": hi,
            }
        )
    return raw, summary


def _outside(sc: Scenario, P: np.ndarray) -> float:
    """How far any position of ``P`` ``(T+1, n, m)`` lies outside Q (0 when none does)."""
    return float(
        np.max(np.maximum(sc.region.lower - P, P - sc.region.upper), initial=0.0).clip(0.0)
    )


def _closest(sc: Scenario, P: np.ndarray) -> float:
    """The smallest distance between two pursuers over the run, minus the collision radius."""
    n = P.shape[1]
    if n < 2:
        return float("nan")
    i, j = np.triu_indices(n, 1)
    return float(np.sqrt(((P[:, i] - P[:, j]) ** 2).sum(axis=-1)).min()) - sc.collision_radius


def _examples() -> list[dict[str, Any]]:
    """Each example solved by each of :data:`EXAMPLE_PLANNERS`, once."""
    rows = []
    for name, lower, upper, starts in EXAMPLES:
        sc = pn.load_scenario(example_dict(name, lower, upper, starts))
        for strategy, horizon, solver in EXAMPLE_PLANNERS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                res = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
                wall = time.perf_counter() - t0
            P = res.positions
            rows.append(
                {
                    "example": name,
                    "pursuers": sc.n_pursuers,
                    "strategy": strategy if horizon is None else f"{strategy}-{horizon}",
                    "solver": solver,
                    "outside_q": _outside(sc, P),
                    "closest_minus_radius": _closest(sc, P),
                    "reach_x": float(P[:, :, 0].max()),
                    "fallbacks": sum(1 for f in res.fallback if f),
                    "failed_steps": len(res.failed_steps),
                    "wall_s": wall,
                    "objective": res.objective_total,
                }
            )
            print(f"[inertia example] {name} {strategy} {solver}: {wall:.2f} s", file=sys.stderr)
    return rows


_COLD = """
import json, sys, time
import pursuit_nlp as pn
from benchmarks.inertia import EXAMPLES, example_dict, fig4_inertial_dict
out = []
for name, data in [("paper-fig4-inertial", fig4_inertial_dict())] + [(e[0], example_dict(*e)) for e in EXAMPLES]:
    for kind in ("first", "again"):
        t0 = time.perf_counter()
        sc = pn.load_scenario(data)
        out.append({"model": name, "load": kind, "load_s": time.perf_counter() - t0})
print(json.dumps(out))
"""


def _cold() -> list[dict[str, Any]]:
    """Loading each scenario with an empty cache (the braking analysis runs) and again in the
    same process (it is read from memory), in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PURSUIT_NLP_CACHE": tmp}
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        proc = subprocess.run(
            [sys.executable, "-c", _COLD],
            capture_output=True,
            text=True,
            env=env,
            timeout=900,
            check=True,
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def inertia(repeats: int, out: Path) -> dict[str, Any]:
    """The cost of the guarantee on Fig. 4's fleet, the analysis of new models, the examples."""
    machine = machine_info()
    cold = _cold()
    raw, summary = _cost(repeats)
    examples = _examples()
    tgts = []
    for row in (r for r in summary if r["fleet"] == "ratio"):
        med = row["ratio_median"]
        tgts.append(
            target(
                f"greedy, Fig. 4 with double integrators / with single integrators, {row['solver']}",
                med,
                "<= 2",
                bool(med <= 2),
                f"whole solve() call, per alternating pair, min-max {row['ratio_min']:.2f}-"
                f"{row['ratio_max']:.2f}",
            )
        )
    worst = max(r["outside_q"] for r in examples)
    tgts.append(
        target(
            "the README's inertia examples: largest distance outside Q",
            worst,
            "== 0",
            bool(worst <= 1e-6),
            "square, rectangle 6 x 3 (4 pursuers), 3-D box; greedy with both solvers, receding-10 "
            "and full with IPOPT (1e-6 is the tolerance of every check)",
        )
    )
    gaps = [r["closest_minus_radius"] for r in examples if np.isfinite(r["closest_minus_radius"])]
    tgts.append(
        target(
            "the README's inertia examples: closest two pursuers minus collision_radius",
            min(gaps),
            ">= 0",
            bool(min(gaps) >= -1e-6),
        )
    )
    _plot(summary, examples, machine, repeats, out)
    params = {
        "scenario": "paper-fig4 with double integrators (dt 0.1, |u| <= 1), greedy",
        "solvers": list(SOLVERS),
        "repeats": repeats,
        "examples": [e[0] for e in EXAMPLES],
    }
    extra = {"examples": examples, "cold": cold}
    return finish(out, "inertia", params, raw, summary, machine, extra, tgts)


def _plot(
    summary: list[dict[str, Any]],
    examples: list[dict[str, Any]],
    machine: dict[str, Any],
    repeats: int,
    out: Path,
) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    x = np.arange(len(SOLVERS))
    for k, fleet in enumerate(("single integrator", "double integrator")):
        rows = [
            next(r for r in summary if r["solver"] == s and r["fleet"] == fleet) for s in SOLVERS
        ]
        med = np.array([r["wall_s_median"] for r in rows])
        err = np.array(
            [
                [r["wall_s_median"] - r["wall_s_min"] for r in rows],
                [r["wall_s_max"] - r["wall_s_median"] for r in rows],
            ]
        )
        axes[0].bar(
            x + (k - 0.5) * 0.38,
            med,
            0.36,
            yerr=err,
            capsize=3,
            label=fleet,
            color=("tab:blue", "tab:orange")[k],
        )
    for xi, s in zip(x, SOLVERS, strict=True):
        ratio = next(r for r in summary if r["solver"] == s and r["fleet"] == "ratio")[
            "ratio_median"
        ]
        axes[0].annotate(
            f"x {ratio:.2f}", (xi + 0.19, 0), xytext=(0, 4), textcoords="offset points", ha="center"
        )
    axes[0].set_xticks(x, list(SOLVERS))
    axes[0].set_ylabel("whole solve() call [s] (median, min-max)")
    axes[0].set_title("Fig. 4 greedy: single vs double integrators (target: x <= 2)")
    axes[0].legend()
    labels = [f"{r['example']}\n{r['strategy']} {r['solver']}" for r in examples]
    gaps = [
        r["closest_minus_radius"] if np.isfinite(r["closest_minus_radius"]) else 0.0
        for r in examples
    ]
    y = np.arange(len(examples))
    axes[1].barh(
        y,
        [r["reach_x"] - next(e[2][0] for e in EXAMPLES if e[0] == r["example"]) for r in examples],
        color=[COLORS.get(r["solver"], "k") for r in examples],
    )
    axes[1].set_yticks(y, labels, fontsize=6)
    axes[1].axvline(0.0, color="k", lw=1)
    axes[1].set_xlabel("largest x reached minus the right wall of Q (<= 0: inside)")
    axes[1].set_title(
        f"examples: outside Q {max(r['outside_q'] for r in examples):.1e}, closest gap {min(gaps):+.3f}"
    )
    footer(fig, machine, repeats, "each repeat: both fleets, alternating, in one process")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, out / "inertia.png")


def section(d: dict[str, Any], rel: str) -> list[str]:
    """The README section of this study."""
    rows = d["summary"]
    lines = [
        "## Fleets with inertia: the cost of staying able to stop (`inertia`)",
        "",
        "Greedy on the Fig. 4 scenario with double integrators (`dt = 0.1`, `|u| <= 1`, starting "
        "at rest where Fig. 4's pursuers start) against Fig. 4's single integrators, alternating "
        f"in one process, {d['params']['repeats']} repeats, the whole `solve()` call. Every step "
        "of the double integrators must leave the fleet able to brake to rest inside Q and apart "
        "(`docs/scenario.md`); for this model that is the braking set's rows on the next state.",
        "",
        "| solver | fleet | whole solve() [s] | P1 solves [s] | iterations | objective |",
        "|---|---|---|---|---|---|",
    ]
    for r in (r for r in rows if r["fleet"] != "ratio"):
        lines.append(
            f"| {r['solver']} | {r['fleet']} | {r['wall_s_median']:.3f} ({r['wall_s_min']:.3f}–{r['wall_s_max']:.3f}) "
            f"| {r['solve_s_median']:.3f} | {r['iterations_median']:.0f} | {r['objective_median']:.3f} |"
        )
    ratios = ", ".join(
        f"{r['solver']} {r['ratio_median']:.2f} ({r['ratio_min']:.2f}–{r['ratio_max']:.2f})"
        for r in rows
        if r["fleet"] == "ratio"
    )
    cold = {(c["model"], c["load"]): c["load_s"] for c in d.get("cold", [])}
    models = sorted({c["model"] for c in d.get("cold", [])})
    first = ", ".join(f"{m} {cold[(m, 'first')]:.2f} s" for m in models)
    lines += [
        "",
        f"Ratio double / single integrators per pair (median, min–max): {ratios}.",
        "",
        f"The braking analysis of a new model (N_b, the braking sets of boxes, the start check) "
        f"runs when its scenario is first read with an empty cache: {first}; it is then read from "
        "the cache (the same model later in the process: "
        f"{max(cold[(m, 'again')] for m in models):.3f} s at most).",
        "",
        "The README's examples, targets leaving Q at the right, 40 steps:",
        "",
        "| example | pursuers | planner | outside Q | closest − radius | fallbacks | not converged | time [s] | objective |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in d["examples"]:
        gap = (
            "–"
            if r["closest_minus_radius"] is None or not np.isfinite(r["closest_minus_radius"])
            else f"{r['closest_minus_radius']:+.3f}"
        )
        lines.append(
            f"| {r['example']} | {r['pursuers']} | {r['strategy']} {r['solver']} | {r['outside_q']:.1e} | {gap} "
            f"| {r['fallbacks']} | {r['failed_steps']} | {r['wall_s']:.2f} | {r['objective']:.3f} |"
        )
    lines += ["", f"![inertia]({rel}inertia.png)", ""]
    return lines

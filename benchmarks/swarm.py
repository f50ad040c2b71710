"""Study ``swarm``: large fleets of narrow sensors, the patch coverage against the dense one.

The footprint is the same in physical units for every case: 10 cells per unit, lambda 1,
f0 0.9 (the sensor falls below 1e-10 at 4.8 units), 10 Gaussian targets (seeded), the
pursuers on a lattice, ``A = I``, ``B = 0.5 I``, inputs in [-1, 1]^2, collision radius 0.5;
10 pursuers on 100^2 cells, 30 on 200^2, 100 on 500^2, 300 on 1000^2 (greedy).  Each run is
a fresh process (its peak memory is the run's); it times the NLP construction (compile
cache warm), every step (the P1 solves, the rebuilds of the patch NLP) and checks the plan's
objective: the patch coverage of the plan against the dense evaluation of eq. 13.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .harness import finish, machine_info, stats, target
from .plotting import footer, plt, save

__all__ = ["CASES", "section", "swarm", "swarm_dict"]

#: (pursuers, cells per axis, steps, forms): ``auto`` is what a user who writes nothing gets
#: (at 10 pursuers the dense form, so the patches are asked for by name there).
CASES = (
    (10, 100, 20, ("patches", "dense")),
    (30, 200, 20, ("auto",)),
    (30, 200, 2, ("dense",)),
    (100, 500, 10, ("auto",)),
    (300, 1000, 3, ("auto",)),
)
CELLS_PER_UNIT = 10


def swarm_dict(n: int, cells: int, steps: int, solver: str, coverage: str = "auto") -> dict:
    """The scenario of ``n`` pursuers on ``cells x cells`` cells (side ``cells / 10``)."""
    side = cells / CELLS_PER_UNIT
    rng = np.random.default_rng(0)
    targets = []
    for _ in range(10):
        x0 = rng.uniform(0.15 * side, 0.85 * side, 2)
        drift = rng.normal(0.0, 1.0, 2)
        a = rng.uniform(0.5, 2.0)
        c = rng.uniform(-0.4, 0.4) * a
        targets.append({"x0": x0.tolist(), "w_mean": drift.tolist(), "w_cov": [[a, c], [c, a]]})
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    lattice = [
        [(i + 0.5) * side / cols, (j + 0.5) * side / rows] for j in range(rows) for i in range(cols)
    ]
    return {
        "name": f"swarm-{n}p-{cells}c",
        "region": {"lower": [0.0, 0.0], "upper": [side, side]},
        "steps": steps,
        "grid": {"cells": [cells, cells]},
        "targets": {
            "dynamics": {"A": [[1.0, 0.0], [0.0, 1.0]], "B": [[0.3, 0.0], [0.0, 0.3]]},
            "list": targets,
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
        "planner": {"strategy": "greedy", "solver": solver, "coverage": coverage},
    }


_RUN = """
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
import numpy as np
import pursuit_nlp as pn
from pursuit_nlp import status as st
from pursuit_nlp.objective import CoverageObjective
from pursuit_nlp.patch_window import PatchWindowProblem
from pursuit_nlp.patches import patch_ranges, truncation_radius
from pursuit_nlp.patch_coverage import PatchKernel
from pursuit_nlp.planner import window_problem
from pursuit_nlp.stepping import Stepper
from benchmarks.swarm import swarm_dict
n, cells, steps, solver, form = json.loads(sys.argv[1])
sc = pn.load_scenario(swarm_dict(n, cells, steps, solver, form))
obj = CoverageObjective(sc)
t0 = time.perf_counter(); W = obj.weights(); weights_s = time.perf_counter() - t0
t0 = time.perf_counter()
problem = window_problem(sc, sc.planner, obj, 1)
build_s = time.perf_counter() - t0
stepper = Stepper(sc, problem); stepper.start()
s, states, recs, step_s = sc.initial_states, [sc.initial_states], [], []
for t in range(steps):
    t0 = time.perf_counter()
    (applied,) = stepper.advance(s, W[t + 1 : t + 2], 1)
    step_s.append(time.perf_counter() - t0)
    s = applied.state; states.append(s); recs.append(applied.record)
P = np.array(states[1:]) @ sc.dynamics.C.T
dense = obj.values(W[1:], P)
kernel = PatchKernel(obj.quad.axes)
radius = truncation_radius(sc.lambdas, sc.f0s)
patched = np.array([kernel.value(p, w, sc.lambdas, sc.f0s, *patch_ranges(obj.quad.axes, p, p, radius))
                    for p, w in zip(P, W[1:])])
print(json.dumps({
    "form": "patches" if isinstance(problem, PatchWindowProblem) else "dense",
    "weights_s": weights_s, "build_s": build_s,
    "step_s": float(np.median(step_s)), "step_s_max": float(np.max(step_s)),
    "solve_s": float(np.median([r.solve_s for r in recs])),
    "iterations": float(np.median([r.iterations for r in recs])),
    "iterations_max": int(max(r.iterations for r in recs)),
    "converged_steps": int(sum(r.status in st.CONVERGED for r in recs)), "steps": steps,
    "fallbacks": int(sum(r.fallback is not None for r in recs)),
    "rebuilds": getattr(problem, "rebuilds", 0),
    "hessian_pairs": len(getattr(problem, "structure", None).hessian) if hasattr(problem, "structure") else None,
    "collision_pairs": len(problem.pairs),
    "objective": float(dense.sum()),
    "objective_rel_error": float(np.max(np.abs(patched - dense) / np.abs(dense))),
    "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
}))
"""


def _run(n: int, cells: int, steps: int, solver: str, form: str) -> dict[str, Any]:
    """One run in a fresh process.  OpenBLAS runs on one thread: on this shared 2-core
    machine its threads cost more than they save on the Hessian's small blocks."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    args = [sys.executable, "-c", _RUN, json.dumps([n, cells, steps, solver, form])]
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=3600, cwd=root)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1][:200] if proc.stderr else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


METRICS = ("build_s", "step_s", "solve_s", "iterations", "peak_rss_mb", "objective_rel_error")


def swarm(repeats: int, out: Path, solvers: tuple[str, ...] = ("sqpmethod", "ipopt")) -> dict:
    """Every case of :data:`CASES`, each solver, ``repeats`` times in round-robin order."""
    machine = machine_info()
    configs = [
        (n, c, steps, solver, form)
        for n, c, steps, forms in CASES
        for form in forms
        for solver in solvers
        # sqpmethod's clipped Hessian is dense on the fleet's connected block: 600 x 600
        # at 300 pursuers, a minute per step in the QP; that case is left to IPOPT
        if not (n >= 300 and solver == "sqpmethod")
    ]
    raw = []
    for rep in range(repeats):
        for n, c, steps, solver, form in configs:
            print(f"  swarm {n}p {c}^2 {solver} {form} ({rep + 1}/{repeats})", file=sys.stderr)
            row = _run(n, c, steps, solver, form)
            raw.append(
                {"repeat": rep, "pursuers": n, "cells": c, "solver": solver, "asked": form, **row}
            )
    summary = []
    for n, c, steps, solver, form in configs:
        runs = [
            r
            for r in raw
            if (r["pursuers"], r["cells"], r["solver"], r["asked"]) == (n, c, solver, form)
        ]
        good = [r for r in runs if "error" not in r]
        row: dict[str, Any] = {
            "pursuers": n,
            "cells": c,
            "steps": steps,
            "solver": solver,
            "form": good[0]["form"] if good else form,
            "runs": len(good),
            "errors": len(runs) - len(good),
        }
        for m in METRICS:
            row[f"{m}_median"], row[f"{m}_min"], row[f"{m}_max"] = stats(r[m] for r in good)
        for m in ("converged_steps", "fallbacks", "rebuilds", "hessian_pairs", "collision_pairs"):
            row[m] = min((r[m] for r in good if r[m] is not None), default=None)
        row["converged"] = bool(good) and all(r["converged_steps"] == steps for r in good)
        summary.append(row)
    tgts = _targets(summary)
    _plot(summary, machine, repeats, out)
    params = {"cases": [list(map(str, case)) for case in CASES], "repeats": repeats}
    return finish(out, "swarm", params, raw, summary, machine, targets=tgts)


def _find(summary: list[dict], n: int, solver: str, form: str, steps: int | None = None) -> dict:
    for r in summary:
        if (r["pursuers"], r["solver"], r["form"]) == (n, solver, form) and steps in (
            None,
            r["steps"],
        ):
            return r
    return {}


def _targets(summary: list[dict]) -> list[dict]:
    """The targets of the study (per-step times are medians over the steps and the runs)."""
    out = []
    for solver, main_s in (("sqpmethod", 2.3), ("ipopt", 4.3)):
        r = _find(summary, 30, solver, "patches")
        d = _find(summary, 30, solver, "dense")
        out.append(
            target(
                f"swarm: 30 pursuers 200^2 {solver}, s per step <= main's {main_s} s / 20",
                r.get("step_s_median", math.nan),
                f"<= {main_s / 20:.3f} s",
                bool(r) and r["step_s_median"] <= main_s / 20 and r["converged"],
                f"converged {r.get('converged_steps')}/{r.get('steps')} steps; dense (this "
                f"branch) {d.get('step_s_median', math.nan):.3g} s per step",
            )
        )
    for solver in ("sqpmethod", "ipopt"):
        r = _find(summary, 100, solver, "patches")
        out.append(
            target(
                f"swarm: 100 pursuers 500^2 {solver}, s per step",
                r.get("step_s_median", math.nan),
                "<= 1 s",
                bool(r) and r["step_s_median"] <= 1.0,
                f"converged {r.get('converged_steps')}/{r.get('steps')}",
            )
        )
        out.append(
            target(
                f"swarm: 100 pursuers 500^2 {solver}, NLP construction",
                r.get("build_s_median", math.nan),
                "<= 2 s",
                bool(r) and r["build_s_median"] <= 2.0,
                "compile cache warm",
            )
        )
    peak = max((r["peak_rss_mb_max"] for r in summary if r["runs"]), default=math.nan)
    out.append(target("swarm: peak memory of any run", peak, "<= 2048 MB", peak <= 2048))
    err = max((r["objective_rel_error_max"] for r in summary if r["runs"]), default=math.nan)
    out.append(
        target(
            "swarm: patch objective of the plans vs dense, relative", err, "<= 1e-6", err <= 1e-6
        )
    )
    for solver in ("sqpmethod", "ipopt"):
        p, d = _find(summary, 10, solver, "patches"), _find(summary, 10, solver, "dense")
        worse = (p.get("steps", 0) - (p.get("converged_steps") or 0)) - (
            d.get("steps", 0) - (d.get("converged_steps") or 0)
        )
        out.append(
            target(
                f"swarm: 10 pursuers 100^2 {solver}, non-converged steps patches minus dense",
                float(worse),
                "<= 0",
                bool(p and d) and worse <= 0,
                f"patches {p.get('step_s_median', math.nan):.3g} s, dense "
                f"{d.get('step_s_median', math.nan):.3g} s per step",
            )
        )
    return out


def _plot(summary: list[dict], machine: dict, repeats: int, out: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for solver, marker in (("sqpmethod", "o"), ("ipopt", "s")):
        for form, ls in (("patches", "-"), ("dense", "--")):
            rows = [r for r in summary if (r["solver"], r["form"]) == (solver, form) and r["runs"]]
            if not rows:
                continue
            x = [r["pursuers"] for r in rows]
            y = [r["step_s_median"] for r in rows]
            lo = [r["step_s_median"] - r["step_s_min"] for r in rows]
            hi = [r["step_s_max"] - r["step_s_median"] for r in rows]
            ax.errorbar(x, y, yerr=[lo, hi], marker=marker, ls=ls, label=f"{solver}, {form}")
    ax.axhline(1.0, color="tab:red", ls=":", lw=1, label="1 s (100 pursuers on 500²)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks([10, 30, 100, 300], ["10\n100²", "30\n200²", "100\n500²", "300\n1000²"])
    ax.set_xlabel("pursuers, grid cells")
    ax.set_ylabel("time per greedy step [s] (median, min-max)")
    ax.set_title("Swarm scale: patch coverage against dense")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    footer(fig, machine, repeats)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    save(fig, out / "swarm.png")


def _g(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, int):
        return str(x)
    return f"{x:.2e}" if 0 < abs(x) < 1e-3 else f"{x:.{digits}g}"


def _t(row: dict[str, Any], m: str, digits: int = 3) -> str:
    """``median (min–max)`` of a metric."""
    med, lo, hi = (row.get(f"{m}_{k}") for k in ("median", "min", "max"))
    return f"{_g(med, digits)} ({_g(lo, digits)}–{_g(hi, digits)})"


def section(d: dict[str, Any], rel: str) -> list[str]:
    """The README's section of the study."""
    lines = [
        "## Swarm scale (`swarm`)",
        "",
        (
            "The same sensor in physical units on every grid (10 cells per unit, lambda 1, f0 0.9, "
            "10 Gaussian targets, pursuers on a lattice, B = 0.5 I, greedy). `auto` is what "
            "`planner.coverage` gives when the scenario says nothing (here: the patch coverage); "
            "`dense` is `coverage: dense`, every node against every sensor. Each run is a fresh "
            "process (OpenBLAS on one thread); times per step are medians over the steps, then "
            "median (min–max) over the runs; `rel. error` is the patch coverage of the plans "
            "against the dense evaluation of eq. 13. sqpmethod is not run at 300 pursuers: its "
            "clipped Hessian is one dense 600 × 600 block. Before the patch coverage and the "
            "LAPACK clip (`convexify.py`), sqpmethod stopped at its first iteration on every step "
            "from about 30 pursuers (CasADi's eigen-clip gave up), so the `dense` sqpmethod row "
            "at 30 pursuers is also new; dense 100 pursuers took more than a minute to build. "
            "Run: `python -m benchmarks swarm` (about 7 minutes with `--repeats 2`)."
        ),
        "",
    ]
    rows = [
        [
            f"{r['pursuers']}",
            f"{r['cells']}²",
            r["solver"],
            r["form"],
            _t(r, "step_s"),
            _t(r, "iterations", digits=2),
            f"{_g(r['converged_steps'])}/{r['steps']}",
            _t(r, "build_s"),
            _g(r["rebuilds"]),
            _g(r["hessian_pairs"]),
            _g(r["collision_pairs"]),
            _t(r, "peak_rss_mb", digits=3),
            _g(r["objective_rel_error_max"]),
        ]
        for r in d["summary"]
    ]
    header = (
        "pursuers",
        "grid",
        "solver",
        "coverage",
        "s / step",
        "iterations",
        "converged",
        "build [s]",
        "rebuilds",
        "Hessian pairs",
        "collision pairs",
        "peak MB",
        "rel. error",
    )
    lines += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return [*lines, "", f"![swarm]({rel}swarm.png)", ""]

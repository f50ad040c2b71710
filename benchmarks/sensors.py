"""Study ``sensors``: a sweep over the sensors costs one compile and one NLP.

The sensors' ``lambda`` and ``f0`` are parameters of the compiled objective and of the
window NLP, so solving the Fig. 4 scenario for five decay rates in one process compiles
the objective once (the first run) and reuses the NLP for the other four.  Each repeat
runs the sweep in a fresh process with an empty cache of compiled code, and counts the
libraries the cache holds afterwards.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .harness import SCENARIOS, finish, machine_info, stats, target
from .plotting import footer, plt, save

__all__ = ["LAMBDAS", "section", "sensors"]

LAMBDAS = (0.25, 0.5, 1.0, 2.0, 4.0)

_SWEEP = """
import dataclasses, json, sys, time, warnings
warnings.simplefilter("ignore")
import pursuit_nlp as pn
from pursuit_nlp.loading import with_pursuers
from pursuit_nlp.scenario import Sensing
base = pn.load_scenario(sys.argv[1])
rows = []
for lam in json.loads(sys.argv[2]):
    pursuers = tuple(dataclasses.replace(p, sensing=Sensing(lam, p.sensing.f0)) for p in base.pursuers)
    sc = with_pursuers(base, pursuers)
    t0 = time.perf_counter()
    res = pn.solve(sc, solver=sys.argv[3])
    rows.append({"lambda": lam, "wall_s": time.perf_counter() - t0, "build_s": res.timings["build_s"],
                 "objective": res.objective_total, "success": res.success})
print(json.dumps(rows))
"""


def _sweep(solver: str) -> tuple[list[dict[str, Any]], int]:
    """One sweep in a fresh process with an empty compile cache: its runs, and the number of
    compiled libraries the cache holds afterwards."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PURSUIT_NLP_CACHE": tmp}
        args = [
            sys.executable,
            "-c",
            _SWEEP,
            str(SCENARIOS / "paper_fig4.yaml"),
            json.dumps(LAMBDAS),
            solver,
        ]
        proc = subprocess.run(
            args, capture_output=True, text=True, env=env, timeout=600, check=True
        )
        libraries = len(list(Path(tmp).glob("*.so")))
    return json.loads(proc.stdout.strip().splitlines()[-1]), libraries


def sensors(repeats: int, out: Path, solver: str = "sqpmethod") -> dict[str, Any]:
    """Fig. 4 solved for five decay rates in one fresh process, ``repeats`` times."""
    machine = machine_info()
    raw = []
    libraries = []
    for r in range(repeats):
        rows, libs = _sweep(solver)
        libraries.append(libs)
        for k, row in enumerate(rows):
            raw.append({"repeat": r, "order": k, "libraries": libs, **row})
    summary = []
    for lam in LAMBDAS:
        runs = [row for row in raw if row["lambda"] == lam]
        b, b_lo, b_hi = stats(row["build_s"] for row in runs)
        w, w_lo, w_hi = stats(row["wall_s"] for row in runs)
        summary.append(
            {
                "lambda": lam,
                "build_s_median": b,
                "build_s_min": b_lo,
                "build_s_max": b_hi,
                "wall_s_median": w,
                "wall_s_min": w_lo,
                "wall_s_max": w_hi,
                "objective": runs[0]["objective"],
                "success": all(x["success"] for x in runs),
            }
        )
    later = max(row["build_s_median"] for row in summary[1:])
    tgts = [
        target(
            f"sensor sweep of {len(LAMBDAS)} lambdas, {solver}: compiled libraries",
            float(max(libraries)),
            "== 1",
            max(libraries) == 1,
            f"per repeat: {libraries}; the first run compiles, the others reuse it",
        ),
        target(
            f"sensor sweep, {solver}: build_s of the later lambdas / the first",
            later / summary[0]["build_s_median"],
            "reported",
            None,
            f"first {summary[0]['build_s_median']:.3f} s (compiles), later at most {later:.2e} s",
        ),
    ]
    _plot(summary, machine, repeats, out, solver)
    params = {
        "scenario": "paper-fig4",
        "lambdas": list(LAMBDAS),
        "solver": solver,
        "repeats": repeats,
    }
    return finish(out, "sensors", params, raw, summary, machine, targets=tgts)


def _plot(
    summary: list[dict[str, Any]], machine: dict[str, Any], repeats: int, out: Path, solver: str
) -> None:
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    x = np.arange(len(summary))
    med = np.array([r["build_s_median"] for r in summary])
    err = np.array(
        [
            [r["build_s_median"] - r["build_s_min"] for r in summary],
            [r["build_s_max"] - r["build_s_median"] for r in summary],
        ]
    )
    ax.bar(x, med, yerr=err, color="tab:purple", capsize=3)
    ax.set_yscale("log")
    ax.set_xticks(x, [f"λ = {r['lambda']:g}" for r in summary])
    ax.set_ylabel("build_s of the run [s] (median, min-max)")
    ax.set_title(f"Fig. 4 solved for five sensors in one process ({solver}): one compile")
    ax.grid(True, axis="y", alpha=0.3)
    footer(fig, machine, repeats, "each repeat a fresh process with an empty compile cache")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, out / "sensors.png")


def section(d: dict[str, Any], rel: str) -> list[str]:
    """The README section of this study."""
    lines = [
        "## A sweep over sensors compiles once (`sensors`)",
        "",
        f"Scenario `{d['params']['scenario']}`, greedy, `{d['params']['solver']}`, solved for "
        f"λ = {', '.join(f'{v:g}' for v in d['params']['lambdas'])} one after another in one fresh "
        "process with an empty cache of compiled code. The sensors are parameters of the "
        "compiled objective and of the NLP: the first run compiles, the others find both.",
        "",
        "| λ | build_s [s] | whole solve() [s] | objective |",
        "|---|---|---|---|",
    ]
    for r in d["summary"]:
        lines.append(
            f"| {r['lambda']:g} | {r['build_s_median']:.3g} ({r['build_s_min']:.3g}–{r['build_s_max']:.3g}) | "
            f"{r['wall_s_median']:.3g} | {r['objective']:.6f} |"
        )
    libs = sorted({row["libraries"] for row in d.get("runs", [])}) if d.get("runs") else None
    note = [t["note"] for t in d["targets"] if "libraries" in t["target"]]
    lines += [
        "",
        f"Compiled libraries in the cache after the sweep: {note[0] if note else libs}.",
        "",
        f"![sensors]({rel}sensors.png)",
        "",
    ]
    return lines

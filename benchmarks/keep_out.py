"""Study ``keep_out``: what keep-out zones cost a greedy Fig. 4-sized run.

``paper_fig4.yaml`` (3 pursuers, 6 targets, 40 x 40 cells, 30 steps, greedy, the default
solver) solved with three zones in Q (a disc with a margin, a box, a triangle) and
without, alternately in one process, so that each pair sees the same machine load; the
ratio of the whole ``solve()`` (the zones' rows are made in NumPy before each solve, outside
the solver's time) is taken per pair.  Both NLPs are built before the timed runs.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import pursuit_nlp as pn
from pursuit_nlp.zones import clearance_violation

from .harness import SCENARIOS, finish, machine_info, stats, target
from .plotting import footer, plt, save

__all__ = ["ZONES", "keep_out", "section"]

#: The zones added to Fig. 4's Q = [-2, 2]^2, away from the pursuers' starts.
ZONES = [
    {"disc": {"center": [-0.5, -0.2], "radius": 0.45}, "margin": 0.05},
    {"box": {"lower": [0.6, 0.6], "upper": [1.2, 1.1]}},
    {"polygon": [[-1.6, 0.2], [-0.9, 0.3], [-1.3, 0.9]]},
]


def _scenarios() -> tuple[pn.Scenario, pn.Scenario]:
    data = yaml.safe_load((SCENARIOS / "paper_fig4.yaml").read_text())
    plain = pn.load_scenario(data)
    data["region"]["keep_out"] = ZONES
    return plain, pn.load_scenario(data)


def _run(sc: pn.Scenario) -> dict[str, Any]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        res = pn.solve(sc)
    return {
        "solve_s": res.timings["solve_s"],
        "wall_s": res.timings.get("total_s", float("nan")),
        "objective": res.objective_total,
        "success": res.success,
        "fallbacks": sum(1 for f in res.fallback if f),
        "intrusion": clearance_violation(sc.region.keep_out, res.positions),
    }


def keep_out(repeats: int, out: Path) -> dict[str, Any]:
    """Fig. 4 greedy with three zones and without, alternating, ``repeats`` pairs."""
    machine = machine_info()
    plain, zoned = _scenarios()
    _run(plain), _run(zoned)  # build (and compile) both first
    raw = []
    for r in range(repeats):
        for zones, sc in (("none", plain), ("three", zoned)):
            raw.append({"repeat": r, "zones": zones, **_run(sc)})
    ratios = [b["wall_s"] / a["wall_s"] for a, b in zip(raw[::2], raw[1::2], strict=True)]
    summary = []
    for zones in ("none", "three"):
        runs = [row for row in raw if row["zones"] == zones]
        s, s_lo, s_hi = stats(row["wall_s"] for row in runs)
        summary.append(
            {
                "zones": zones,
                "solve_s": stats(row["solve_s"] for row in runs)[0],
                "wall_s_median": s,
                "wall_s_min": s_lo,
                "wall_s_max": s_hi,
                "objective": runs[0]["objective"],
                "fallbacks": max(row["fallbacks"] for row in runs),
                "intrusion": max(row["intrusion"] for row in runs),
                "success": all(row["success"] for row in runs),
            }
        )
    ratio, r_lo, r_hi = stats(ratios)
    tgts = [
        target(
            "greedy Fig. 4 with three keep-out zones / without: whole solve(), per alternating pair",
            ratio,
            "<= 2",
            ratio <= 2.0,
            f"median of {repeats} pairs (min {r_lo:.3g}, max {r_hi:.3g})",
        ),
        target(
            "greedy Fig. 4 with three keep-out zones: deepest position inside a zone",
            summary[1]["intrusion"],
            "<= 1e-6",
            summary[1]["intrusion"] <= 1e-6,
            "max over the runs of (margin - signed distance), 0 when every position keeps out",
        ),
    ]
    _plot(summary, ratios, machine, repeats, out)
    params = {"scenario": "paper-fig4", "zones": ZONES, "repeats": repeats}
    extra = {"ratios": ratios}
    return finish(out, "keep_out", params, raw, summary, machine, extra=extra, targets=tgts)


def _plot(
    summary: list[dict[str, Any]],
    ratios: list[float],
    machine: dict[str, Any],
    repeats: int,
    out: Path,
) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.8))
    x = np.arange(len(summary))
    med = np.array([r["wall_s_median"] for r in summary])
    err = np.array(
        [
            [r["wall_s_median"] - r["wall_s_min"] for r in summary],
            [r["wall_s_max"] - r["wall_s_median"] for r in summary],
        ]
    )
    axes[0].bar(x, med, yerr=err, color=["tab:blue", "tab:orange"], capsize=3)
    axes[0].set_xticks(x, ["no zones", "three zones"])
    axes[0].set_ylabel("whole solve() [s] (median, min-max)")
    axes[0].set_title("Fig. 4, greedy, default solver")
    axes[0].grid(True, axis="y", alpha=0.3)
    axes[1].plot(np.arange(1, len(ratios) + 1), ratios, "o-", color="tab:orange")
    axes[1].axhline(2.0, color="tab:red", ls=":", lw=1, label="limit 2")
    axes[1].set_ylim(0, max(2.2, max(ratios) * 1.1))
    axes[1].set_xlabel("pair")
    axes[1].set_ylabel("solve() with zones / without")
    axes[1].set_title("ratio per alternating pair")
    axes[1].legend(fontsize=8)
    axes[1].grid(True, alpha=0.3)
    footer(fig, machine, repeats, "runs alternate without, with zones in one process")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, out / "keep_out.png")


def section(d: dict[str, Any], rel: str) -> list[str]:
    """The README section of this study."""
    zones = "; ".join(", ".join(f"{k}: {v}" for k, v in z.items()) for z in d["params"]["zones"])
    lines = [
        "## Keep-out zones (`keep_out`)",
        "",
        f"Scenario `{d['params']['scenario']}`, greedy, the default solver, with three "
        f"keep-out zones ({zones}) and without, alternating in one process after both NLPs "
        "are built; the ratio is taken per pair.",
        "",
        "| zones | whole solve() [s] | solver time [s] | objective | fallback steps | deepest intrusion |",
        "|---|---|---|---|---|---|",
    ]
    for r in d["summary"]:
        lines.append(
            f"| {r['zones']} | {r['wall_s_median']:.3g} ({r['wall_s_min']:.3g}–"
            f"{r['wall_s_max']:.3g}) | {r['solve_s']:.3g} | {r['objective']:.6f} | {r['fallbacks']} | "
            f"{r['intrusion']:.2g} |"
        )
    ratios = ", ".join(f"{x:.3g}" for x in d.get("ratios", []))
    lines += ["", f"Ratios per pair: {ratios}.", "", f"![keep_out]({rel}keep_out.png)", ""]
    return lines

"""The benchmark studies.  Each writes ``<study>.csv``, ``<study>_runs.csv``,
``<study>.json`` and ``<study>.png`` into ``out`` and returns the JSON data.

``horizon``   receding horizons 1..30 and ``full`` on ``paper_fig4.yaml``, both solvers;
``targets``   Fig. 5: 5 pursuers, the first k = 1..10 targets of Table I;
``pursuers``  Fig. 6: the first 5 targets, n = 1..10 pursuers;
``baseline``  the scipy-SLSQP greedy loop against ``pursuit_nlp.solve``, alternating runs;
``scale``     10 pursuers on 100 x 100 cells over 100 steps (greedy), and ``full`` with 10 pursuers;
``profile``   where the solve time goes, NLP construction time, peak memory of the CLI;
``inertia``   Fig. 4 greedy with double integrators against single ones, and the examples
              of fleets with inertia (``benchmarks/inertia.py``);
``keep_out``  Fig. 4 greedy with three keep-out zones against none (``benchmarks/keep_out.py``);
``campaign``  closed-loop episodes against solve(), one worker against two, 1000 episodes
              (``benchmarks/campaign.py``).
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import pursuit_nlp as pn
from pursuit_nlp.loading import with_planner, with_pursuers, with_targets
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import SOLVERS, Pursuer, Scenario
from pursuit_nlp.weights import coverage_weights

from .baseline import slsqp_greedy
from .campaign import campaign
from .harness import (
    SCENARIOS,
    SOLVE_METRICS,
    Config,
    finish,
    machine_info,
    prime,
    round_robin,
    run_solve,
    stats,
    summarize,
    target,
    write_csv,
)
from .inertia import inertia
from .keep_out import keep_out
from .plotting import COLORS, bars, errorbar, footer, log_axis, plt, save
from .sensors import sensors
from .swarm import swarm

__all__ = [
    "EXTRA_PURSUERS",
    "STUDIES",
    "baseline",
    "fig4",
    "horizon",
    "profile",
    "pursuers",
    "scale",
    "table1",
    "targets",
]

#: Start points of pursuers 6-10 (pursuers 1-5 are those of ``paper_table1.yaml``); chosen
#: spread over Q = [-2, 2]^2, at least 0.7 from each other and from pursuers 1-5
#: (the collision radius is 0.2).
EXTRA_PURSUERS = ((1.5, 1.5), (-1.5, 0.0), (0.0, -1.5), (1.5, -0.5), (0.0, 0.5))

HORIZONS = (1, 2, 3, 5, 10, 20, 30)


# ---------------------------------------------------------------------------
# Scenarios


def fig4() -> Scenario:
    """``scenarios/paper_fig4.yaml``: 3 pursuers, 6 targets, 40 x 40 cells, 30 steps."""
    return pn.load_scenario(SCENARIOS / "paper_fig4.yaml")


def table1_dict() -> dict[str, Any]:
    """``scenarios/paper_table1.yaml`` as a dictionary, with pursuers 6-10 appended."""
    data = yaml.safe_load((SCENARIOS / "paper_table1.yaml").read_text())
    data["pursuers"]["list"] = list(data["pursuers"]["list"]) + [
        {"s0": list(p)} for p in EXTRA_PURSUERS
    ]
    return data


def table1(
    n_targets: int = 10, n_pursuers: int = 5, cells: int | None = None, steps: int | None = None
) -> Scenario:
    """The Table I scenario with the first ``n_targets`` targets and ``n_pursuers`` pursuers."""
    data = table1_dict()
    data["targets"]["list"] = data["targets"]["list"][:n_targets]
    data["pursuers"]["list"] = data["pursuers"]["list"][:n_pursuers]
    if cells is not None:
        data["grid"]["cells"] = [cells, cells]
    if steps is not None:
        data["steps"] = steps
    data["name"] = f"table1-{n_pursuers}p-{n_targets}t-{data['grid']['cells'][0]}c-{data['steps']}s"
    return pn.load_scenario(data)


def _all_pursuers(sc: Scenario) -> tuple[Pursuer, ...]:
    """The scenario's pursuers followed by :data:`EXTRA_PURSUERS` (same sensing, zero velocity
    states beyond the position when the state is larger)."""
    extra = []
    sensing = sc.pursuers[0].sensing
    d = sc.dynamics.state_dim
    for p in EXTRA_PURSUERS:
        s0 = np.zeros(d)
        s0[: len(p)] = p
        extra.append(Pursuer(s0=s0, sensing=sensing))
    return tuple(sc.pursuers) + tuple(extra)


def _solve_config(
    sc: Scenario,
    keys: dict[str, Any],
    strategy: str,
    horizon: int | None,
    solver: str,
    prime_key: Any = None,
) -> Config:
    return Config(
        keys=keys,
        run=lambda: run_solve(sc, strategy, horizon, solver),
        prime=lambda: prime(sc, solver),
        prime_key=(sc.name, sc.n_pursuers, sc.grid.cells, solver)
        if prime_key is None
        else prime_key,
    )


def _label(strategy: str, horizon: int | None) -> str:
    return f"receding-{horizon}" if strategy == "receding" else strategy


# ---------------------------------------------------------------------------
# horizon


def horizon(
    repeats: int,
    out: Path,
    *,
    scenario: Scenario | None = None,
    horizons: Sequence[int] = HORIZONS,
    solvers: Sequence[str] = SOLVERS,
) -> dict[str, Any]:
    """Receding horizon length vs runtime (per solve and whole run) and objective."""
    machine = machine_info()
    sc = scenario or fig4()
    hs = [h for h in horizons if h <= sc.steps]
    configs = []
    for s in solvers:
        for h in hs:
            configs.append(
                _solve_config(
                    sc,
                    {"solver": s, "strategy": "receding", "horizon": h, "label": f"h={h}"},
                    "receding",
                    h,
                    s,
                )
            )
        configs.append(
            _solve_config(
                sc,
                {"solver": s, "strategy": "full", "horizon": sc.steps, "label": "full"},
                "full",
                None,
                s,
            )
        )
    raw = round_robin(configs, repeats, "horizon")
    keys = ["solver", "strategy", "horizon", "label"]
    summary = summarize(raw, keys, SOLVE_METRICS)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    labels = [f"{h}" for h in hs] + ["full"]
    x = np.arange(len(labels))
    for k, s in enumerate(solvers):
        rows = [r for r in summary if r["solver"] == s]
        off = (k - (len(solvers) - 1) / 2) * 0.08
        errorbar(axes[0], x + off, rows, "wall_s", label=s, color=COLORS.get(s))
        errorbar(axes[1], x + off, rows, "per_solve_s", scale=1e3, label=s, color=COLORS.get(s))
        errorbar(axes[2], x + off, rows, "objective", label=s, color=COLORS.get(s))
        for xi, r in zip(x, rows, strict=True):
            if not r.get("converged", True):
                for ax, m in ((axes[0], "wall_s"), (axes[2], "objective")):
                    ax.annotate(
                        "not converged",
                        (xi + off, r[f"{m}_median"]),
                        fontsize=7,
                        textcoords="offset points",
                        xytext=(-30, -12),
                        color=COLORS.get(s),
                    )
    titles = (
        "whole solve() call",
        "per NLP solve (solve_s / number of solves)",
        "objective reached, sum_t H_t",
    )
    ylabels = ("time [s]", "time per solve [ms]", "objective")
    for ax, t, yl in zip(axes, titles, ylabels, strict=True):
        ax.set_xticks(x, labels)
        ax.set_xlabel("receding horizon length [steps]  ('full' = one NLP over all steps)")
        ax.set_ylabel(yl)
        ax.set_title(t)
        ax.grid(True, alpha=0.3)
        ax.legend()
    log_axis(axes[0])
    log_axis(axes[1])
    axes[2].ticklabel_format(axis="y", useOffset=False)
    fig.suptitle(
        f"Horizon length vs runtime: {sc.name} ({sc.n_pursuers} pursuers, {sc.n_targets} targets, "
        f"{sc.grid.cells[0]}x{sc.grid.cells[1]} cells, {sc.steps} steps)"
    )
    footer(
        fig,
        machine,
        repeats,
        "full: solve_s includes its greedy warm start; per solve = solve_s / 1",
    )
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, out / "horizon.png")
    params = {"scenario": sc.name, "horizons": hs, "solvers": list(solvers), "repeats": repeats}
    return finish(out, "horizon", params, raw, summary, machine)


# ---------------------------------------------------------------------------
# targets (Fig. 5) and pursuers (Fig. 6)


def _paired_ratio(
    raw: Sequence[dict[str, Any]], key: str, hi: Any, lo: Any, solver: str, metric: str
) -> tuple[float, float, float]:
    """Median, min, max over repeats of ``metric(key=hi) / metric(key=lo)`` (same repeat)."""
    by = {(r[key], r["repeat"]): r for r in raw if r["solver"] == solver and not r.get("error")}
    ratios = [
        by[(hi, rep)][metric] / by[(lo, rep)][metric]
        for (k, rep) in by
        if k == hi and (lo, rep) in by
    ]
    return stats(ratios)


def _count_plot(
    out: Path,
    name: str,
    summary: Sequence[dict[str, Any]],
    key: str,
    xlabel: str,
    title: str,
    machine: dict[str, Any],
    repeats: int,
    solvers: Sequence[str],
    notes: dict[str, str],
) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    for k, s in enumerate(solvers):
        rows = [r for r in summary if r["solver"] == s]
        x = np.array([r[key] for r in rows], dtype=float) + (k - (len(solvers) - 1) / 2) * 0.1
        c = COLORS.get(s)
        errorbar(
            axes[0],
            x,
            rows,
            "wall_s",
            color=c,
            label=f"{s}: whole solve() call  {notes.get(s, '')}",
        )
        errorbar(
            axes[0],
            x,
            rows,
            "solve_s",
            color=c,
            linestyle="--",
            marker="s",
            label=f"{s}: P1 solves only (solve_s)",
        )
        if k == 0:  # the same computation whichever the solver
            errorbar(
                axes[0],
                x,
                rows,
                "weights_s",
                color="tab:green",
                linestyle=":",
                marker="^",
                label=f"coverage weights (weights_s, in the {s} runs)",
            )
        errorbar(axes[1], x, rows, "per_solve_s", scale=1e3, color=c, label=f"{s}")
    axes[0].set_ylabel("time [s]")
    axes[0].set_title("run time")
    axes[1].set_ylabel("time per one-step solve [ms]")
    axes[1].set_title("per NLP solve (solve_s / steps)")
    for ax, room in zip(axes, (1.6, 1.3), strict=True):  # from 0, with room for the legend
        ax.set_ylim(0, room * ax.get_ylim()[1])
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.set_xticks(sorted({r[key] for r in summary}))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(title)
    footer(fig, machine, repeats)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    save(fig, out / f"{name}.png")


def targets(
    repeats: int,
    out: Path,
    *,
    base: Scenario | None = None,
    ks: Sequence[int] = range(1, 11),
    solvers: Sequence[str] = SOLVERS,
) -> dict[str, Any]:
    """Fig. 5: 5 pursuers, the first k targets of Table I, greedy; ratio 10 targets / 1 target."""
    machine = machine_info()
    base = base or table1(10, 5)
    ks = [k for k in ks if k <= base.n_targets]
    configs = [
        _solve_config(
            with_targets(base, base.targets[:k]),
            {"solver": s, "targets": k},
            "greedy",
            None,
            s,
            prime_key=s,
        )
        for s in solvers
        for k in ks
    ]
    raw = round_robin(configs, repeats, "targets")
    summary = summarize(raw, ["solver", "targets"], SOLVE_METRICS)
    hi, lo = max(ks), min(ks)
    ratios, tgts, notes = {}, [], {}
    for s in solvers:
        wall = _paired_ratio(raw, "targets", hi, lo, s, "wall_s")
        solve = _paired_ratio(raw, "targets", hi, lo, s, "solve_s")
        ratios[s] = {"wall_s": wall, "solve_s": solve}
        notes[s] = f"({hi}/{lo}: {wall[0]:.2f})"
        tgts.append(
            target(
                f"{hi} targets / {lo} target, whole solve(), greedy {s}",
                wall[0],
                "<= 1.10",
                bool(wall[0] <= 1.10),
                f"min-max {wall[1]:.2f}-{wall[2]:.2f}",
            )
        )
        tgts.append(
            target(
                f"{hi} targets / {lo} target, P1 solves only (solve_s), greedy {s}",
                solve[0],
                "<= 1.10",
                bool(solve[0] <= 1.10),
                f"min-max {solve[1]:.2f}-{solve[2]:.2f}; the coverage weights, computed once "
                "before the solves, are the part that grows with the targets",
            )
        )
        per_it = _paired_ratio(raw, "targets", hi, lo, s, "per_iteration_s")
        ratios[s]["per_iteration_s"] = per_it
        tgts.append(
            target(
                f"{hi} targets / {lo} target, P1 time per solver iteration, greedy {s}",
                per_it[0],
                "<= 1.10",
                bool(per_it[0] <= 1.10),
                f"min-max {per_it[1]:.2f}-{per_it[2]:.2f}; what the NLP costs does not depend on the "
                "targets, only how many iterations their weights take",
            )
        )
    _count_plot(
        out,
        "targets",
        summary,
        "targets",
        "number of targets (first k of Table I)",
        f"Fig. 5: runtime vs number of targets ({base.n_pursuers} pursuers, greedy, "
        f"{base.grid.cells[0]}x{base.grid.cells[1]} cells, {base.steps} steps)",
        machine,
        repeats,
        solvers,
        notes,
    )
    params = {
        "scenario": base.name,
        "pursuers": base.n_pursuers,
        "targets": ks,
        "solvers": list(solvers),
        "strategy": "greedy",
        "repeats": repeats,
    }
    extra = {
        "ratios": {
            s: {m: dict(zip(("median", "min", "max"), v, strict=True)) for m, v in r.items()}
            for s, r in ratios.items()
        }
    }
    return finish(out, "targets", params, raw, summary, machine, extra, tgts)


def pursuers(
    repeats: int,
    out: Path,
    *,
    base: Scenario | None = None,
    ns: Sequence[int] = range(1, 11),
    solvers: Sequence[str] = SOLVERS,
) -> dict[str, Any]:
    """Fig. 6: the first 5 targets of Table I, 1..10 pursuers, greedy."""
    machine = machine_info()
    base = base or table1(5, 5)
    everyone = _all_pursuers(base)
    ns = [n for n in ns if n <= len(everyone)]
    configs = [
        _solve_config(
            with_pursuers(base, everyone[:n]),
            {"solver": s, "pursuers": n},
            "greedy",
            None,
            s,
            prime_key=(n, s),
        )
        for s in solvers
        for n in ns
    ]
    raw = round_robin(configs, repeats, "pursuers")
    summary = summarize(raw, ["solver", "pursuers"], SOLVE_METRICS)
    notes = {}
    for s in solvers:
        r = _paired_ratio(raw, "pursuers", max(ns), min(ns), s, "wall_s")
        notes[s] = f"({max(ns)}/{min(ns)}: {r[0]:.2f})"
    _count_plot(
        out,
        "pursuers",
        summary,
        "pursuers",
        "number of pursuers",
        f"Fig. 6: runtime vs number of pursuers ({base.n_targets} targets, greedy, "
        f"{base.grid.cells[0]}x{base.grid.cells[1]} cells, {base.steps} steps)",
        machine,
        repeats,
        solvers,
        notes,
    )
    params = {
        "scenario": base.name,
        "targets": base.n_targets,
        "pursuers": ns,
        "solvers": list(solvers),
        "strategy": "greedy",
        "repeats": repeats,
        "start_points": [[float(v) for v in p.s0] for p in everyone[: max(ns)]],
        "extra_pursuers": [list(p) for p in EXTRA_PURSUERS],
    }
    return finish(out, "pursuers", params, raw, summary, machine)


# ---------------------------------------------------------------------------
# baseline


DEFAULT_METHODS: tuple[tuple[str, int | None, str], ...] = tuple(
    (strategy, h, s)
    for strategy, h in (("greedy", None), ("receding", 5), ("full", None))
    for s in SOLVERS
)


def run_baseline(sc: Scenario) -> dict[str, Any]:
    """One SLSQP greedy run, timed with and without computing the coverage weights."""
    t0 = time.perf_counter()
    quad = integration_grid(sc.region, sc.grid)
    weights = coverage_weights(sc, quad)
    nodes = quad.nodes
    t1 = time.perf_counter()
    _, values = slsqp_greedy(sc, nodes, weights)
    t2 = time.perf_counter()
    return {
        "wall_s": t2 - t0,
        "loop_s": t2 - t1,
        "weights_s": t1 - t0,
        "objective": float(np.sum(values)),
        "success": True,
    }


def baseline(
    repeats: int,
    out: Path,
    *,
    scenario: Scenario | None = None,
    methods: Sequence[tuple[str, int | None, str]] = DEFAULT_METHODS,
) -> dict[str, Any]:
    """SLSQP greedy vs ``pursuit_nlp.solve``: runs alternate baseline, ours, baseline, ours, ...

    Every run of ours is paired with the baseline run just before it; the ratios are
    per pair, then the median (and min, max) over the pairs.
    """
    machine = machine_info()
    sc = scenario or fig4()
    labelled = [(f"{_label(st, h)} {s}", st, h, s) for st, h, s in methods]
    # untimed: one run of each (solver plugins loaded, compiled code cached)
    for _, st, h, s in [("", None, None, "")] + labelled:
        try:
            run_baseline(sc) if st is None else run_solve(sc, st, h, s)
        except Exception as exc:  # noqa: BLE001 - shows again in the timed runs
            print(f"[baseline] priming {st} {s} failed: {exc!r}", file=sys.stderr)
    raw: list[dict[str, Any]] = []
    for r in range(repeats):
        for name, st, h, s in labelled:
            b = run_baseline(sc)
            raw.append(
                {
                    "method": "slsqp-greedy",
                    "strategy": "greedy",
                    "solver": "slsqp",
                    "horizon": 1,
                    "pair": name,
                    "repeat": r,
                    **b,
                }
            )
            print(
                f"[baseline {r + 1}/{repeats}] slsqp-greedy: {b['wall_s']:.3f} s "
                f"(loop {b['loop_s']:.3f} s)",
                file=sys.stderr,
                flush=True,
            )
            try:
                o = run_solve(sc, st, h, s)
            except Exception as exc:  # noqa: BLE001
                raw.append(
                    {
                        "method": name,
                        "strategy": st,
                        "solver": s,
                        "horizon": h,
                        "repeat": r,
                        "error": f"{type(exc).__name__}: {exc}"[:200],
                    }
                )
                continue
            o.update(
                speedup_incl=b["wall_s"] / o["wall_s"],  # SLSQP incl. weights / ours
                speedup_excl=b["loop_s"] / o["wall_s"],  # SLSQP loop only / ours
                slowdown_incl=o["wall_s"] / b["wall_s"],
                slowdown_excl=o["wall_s"] / b["loop_s"],
                objective_diff=o["objective"] - b["objective"],
                objective_rel=(o["objective"] - b["objective"]) / abs(b["objective"]),
            )
            raw.append(
                {
                    "method": name,
                    "strategy": st,
                    "solver": s,
                    "horizon": {"greedy": 1, "full": sc.steps}.get(st, h),
                    "repeat": r,
                    **o,
                }
            )
            print(
                f"[baseline {r + 1}/{repeats}] {name}: {o['wall_s']:.3f} s, SLSQP/ours "
                f"{o['speedup_incl']:.2f} (loop only {o['speedup_excl']:.2f})",
                file=sys.stderr,
                flush=True,
            )
    metrics: tuple[str, ...] = (
        "wall_s",
        "loop_s",
        *SOLVE_METRICS[1:],
        "speedup_incl",
        "speedup_excl",
        "slowdown_incl",
        "slowdown_excl",
        "objective_diff",
        "objective_rel",
    )
    metrics = tuple(dict.fromkeys(metrics))
    summary = summarize(raw, ["method", "strategy", "solver", "horizon"], metrics)
    base_row = summary[0]
    for row in summary[1:]:
        row["speedup_of_medians_incl"] = base_row["wall_s_median"] / row["wall_s_median"]
        row["speedup_of_medians_excl"] = base_row["loop_s_median"] / row["wall_s_median"]

    tgts = []
    for row in summary[1:]:
        name, st, s = row["method"], row["strategy"], row["solver"]
        inc, loop_only = row["speedup_incl_median"], row["speedup_excl_median"]
        rel = row["objective_rel_median"]
        obj_note = (
            f"objective {row['objective_median']:.6f} vs SLSQP {base_row['objective_median']:.6f} "
            f"(rel. diff {rel:+.2e})"
        )
        if st == "greedy":
            # the default solver is held to 10x, the others to the 5x of their first study
            need = 10 if s == "auto" else 5
            tgts.append(
                target(
                    f"greedy {s}: SLSQP greedy (incl. weights) / solve() >= {need}",
                    inc,
                    f">= {need}",
                    bool(inc >= need and rel >= -1e-6),
                    obj_note,
                )
            )
            tgts.append(
                target(
                    f"greedy {s}: SLSQP greedy (loop only) / solve() >= {need}",
                    loop_only,
                    f">= {need}",
                    bool(loop_only >= need and rel >= -1e-6),
                    "baseline without computing the weights",
                )
            )
            tgts.append(
                target(
                    f"greedy {s}: objective >= SLSQP's (1e-6 relative)",
                    rel,
                    ">= -1e-6",
                    bool(rel >= -1e-6),
                    obj_note,
                )
            )
        elif st == "full":
            tgts.append(
                target(
                    f"full {s}: solve() / SLSQP greedy (incl. weights) <= 1",
                    row["slowdown_incl_median"],
                    "<= 1",
                    bool(row["slowdown_incl_median"] <= 1),
                    f"vs loop only: {row['slowdown_excl_median']:.2f}; {obj_note}",
                )
            )
        elif st == "receding" and row["horizon"] == 5:
            tgts.append(
                target(
                    f"receding-5 {s}: solve() / SLSQP greedy (incl. weights) <= 1.5",
                    row["slowdown_incl_median"],
                    "<= 1.5",
                    bool(row["slowdown_incl_median"] <= 1.5),
                    f"vs loop only: {row['slowdown_excl_median']:.2f}; {obj_note}",
                )
            )

    _baseline_plot(out, sc, summary, machine, repeats)
    params = {
        "scenario": sc.name,
        "methods": [n for n, *_ in labelled],
        "repeats": repeats,
        "order": "baseline, ours, baseline, ours, ... (each of ours paired with the baseline run before it)",
    }
    return finish(out, "baseline", params, raw, summary, machine, targets=tgts)


def _baseline_plot(
    out: Path,
    sc: Scenario,
    summary: Sequence[dict[str, Any]],
    machine: dict[str, Any],
    repeats: int,
) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.2), gridspec_kw={"width_ratios": [1.2, 1]})
    base = summary[0]
    ours = list(summary[1:])
    loop_row = {f"wall_s_{k}": base[f"loop_s_{k}"] for k in ("median", "min", "max")}
    rows = [base, loop_row, *ours]
    names = ["SLSQP greedy (incl. weights)", "SLSQP greedy (loop only)"] + [
        r["method"] for r in ours
    ]
    colors = [COLORS["slsqp"], "lightgray"] + [COLORS.get(r["solver"], "k") for r in ours]
    y = np.arange(len(rows))[::-1]
    bars(axes[0], y, rows, "wall_s", color=colors)
    axes[0].set_yticks(y, names)
    log_axis(axes[0], "x")
    axes[0].set_xlabel("time of the whole run [s] (log scale)")
    axes[0].set_title("time: baseline vs pursuit_nlp.solve()")
    for yi, r in zip(y, rows, strict=True):
        axes[0].annotate(
            f"{r['wall_s_median']:.3f} s",
            (r["wall_s_median"], yi),
            xytext=(4, -10),
            textcoords="offset points",
            fontsize=8,
        )
    axes[0].grid(True, axis="x", which="both", alpha=0.3)

    y2 = np.arange(len(ours))[::-1]
    bars(axes[1], y2, ours, "speedup_incl", color=[COLORS.get(r["solver"], "k") for r in ours])
    axes[1].set_yticks(y2, [r["method"] for r in ours])
    log_axis(axes[1], "x")
    axes[1].axvline(1.0, color="k", lw=1)
    axes[1].axvline(5.0, color="tab:green", ls="--", lw=1, label="target for greedy: 5x")
    axes[1].axvline(
        10.0, color="tab:green", ls="-.", lw=1, label="for greedy auto (the default): 10x"
    )
    axes[1].axvline(1 / 1.5, color="tab:red", ls=":", lw=1, label="target for receding-5: 1/1.5")
    axes[1].set_xlabel("SLSQP greedy (incl. weights) / ours, per pair (log; > 1: ours faster)")
    axes[1].set_title("speed-up over the baseline")
    for yi, r in zip(y2, ours, strict=True):
        axes[1].annotate(
            f"{r['speedup_incl_median']:.2f}x, obj {r['objective_rel_median']:+.1e}",
            (r["speedup_incl_median"], yi),
            xytext=(4, -10),
            textcoords="offset points",
            fontsize=8,
        )
    axes[1].legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    axes[1].grid(True, axis="x", which="both", alpha=0.3)
    fig.suptitle(
        f"Baseline (scipy SLSQP greedy, analytic gradient of eq. 17) vs pursuit-nlp on {sc.name}"
    )
    footer(
        fig, machine, repeats, "obj: relative objective difference, ours - SLSQP (> 0: ours better)"
    )
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, out / "baseline.png")


# ---------------------------------------------------------------------------
# scale


def scale(
    repeats: int,
    out: Path,
    *,
    big: Scenario | None = None,
    full10: Scenario | None = None,
    solvers: Sequence[str] = SOLVERS,
) -> dict[str, Any]:
    """10 pursuers x 100^2 cells x 100 steps (greedy), and ``full`` with 10 pursuers (40^2, 30 steps)."""
    machine = machine_info()
    big = big or table1(10, 10, cells=100, steps=100)
    full10 = full10 or table1(10, 10)
    configs = []
    for sc, st in ((big, "greedy"), (full10, "full")):
        for s in solvers:
            keys = {
                "case": f"{st} {sc.n_pursuers}p {sc.grid.cells[0]}x{sc.grid.cells[1]} {sc.steps} steps",
                "strategy": st,
                "solver": s,
                "pursuers": sc.n_pursuers,
                "targets": sc.n_targets,
                "cells": sc.grid.cells[0] * sc.grid.cells[1],
                "steps": sc.steps,
            }
            configs.append(_solve_config(sc, keys, st, None, s))
    raw = round_robin(configs, repeats, "scale")
    summary = summarize(
        raw, ["case", "strategy", "solver", "pursuers", "targets", "cells", "steps"], SOLVE_METRICS
    )
    tgts = [
        target(
            f"scale: greedy {r['pursuers']} x {int(math.sqrt(r['cells']))}^2 x {r['steps']} {r['solver']} "
            "<= 10 s",
            r["wall_s_median"],
            "<= 10 s",
            bool(r["wall_s_median"] <= 10),
            f"min-max {r['wall_s_min']:.2f}-{r['wall_s_max']:.2f} s; build {r['build_s_median']:.2f} s, "
            f"weights {r['weights_s_median']:.2f} s",
        )
        for r in summary
        if r["strategy"] == "greedy"
    ]

    fig, ax = plt.subplots(figsize=(11, 4.8))
    # (the case's words on two lines: on one, neighbouring labels run into each other)
    names = [f"{textwrap.fill(r['case'], 18)}\n{r['solver']}" for r in summary]
    x = np.arange(len(summary))
    bottom = np.zeros(len(summary))
    parts = (
        ("weights_s", "coverage weights", "tab:green"),
        ("build_s", "NLP construction", "tab:purple"),
        ("solve_s", "P1 solves", "tab:blue"),
        ("control_s", "P2 controls", "tab:brown"),
        ("other_s", "rest of solve() (objective set-up, values of H_t)", "tab:pink"),
    )
    for m, lab, c in parts:
        v = np.array([r[f"{m}_median"] for r in summary], dtype=float)
        ax.bar(x, v, bottom=bottom, color=c, label=lab, width=0.6)
        bottom += np.nan_to_num(v)
    bars(
        ax,
        x,
        summary,
        "wall_s",
        horizontal=False,
        color="none",
        edgecolor="k",
        width=0.6,
        label="whole solve() call (min-max)",
    )
    for xi, r in zip(x, summary, strict=True):
        note = "" if r.get("converged", True) else " (not conv.)"
        ax.annotate(
            f"{r['wall_s_median']:.2f} s{note}",
            (xi, r["wall_s_max"]),
            xytext=(0, 4),
            textcoords="offset points",
            ha="center",
            fontsize=8,
        )
    ax.axhline(10, color="tab:red", ls="--", lw=1, label="target for greedy: 10 s")
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylabel("time [s] (medians, stacked)")
    ax.set_title("Scale: 10 pursuers, 10 targets (Table I)")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    footer(fig, machine, repeats)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    save(fig, out / "scale.png")
    params = {
        "greedy_scenario": big.name,
        "full_scenario": full10.name,
        "solvers": list(solvers),
        "repeats": repeats,
        "start_points": [[float(v) for v in p.s0] for p in big.pursuers],
    }
    return finish(out, "scale", params, raw, summary, machine, targets=tgts)


# ---------------------------------------------------------------------------
# profile: where the time goes, NLP construction, memory


def _coast_guess(sc: Scenario, s_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dyn = sc.dynamics
    u = np.broadcast_to(dyn.coast_input, (1, sc.n_pursuers, dyn.input_dim)).copy()
    s = (s_prev @ dyn.A.T + u[0] @ dyn.B.T)[None]
    return s, u


def _breakdown(problem: Any, calls: Sequence[tuple[Any, ...]]) -> dict[str, float]:
    """Solve ``problem`` once per call and add up the solver's ``stats()`` timers."""
    acc: dict[str, float] = {}
    outer = solver = 0.0
    iters = 0
    for args in calls:
        t0 = time.perf_counter()
        sol = problem.solve(*args)
        outer += time.perf_counter() - t0
        solver += sol.record.solve_s
        st = problem.stats()
        iters += int(st.get("iter_count", 0))
        for k, v in st.items():
            if k.startswith(("t_wall_", "n_call_")) and isinstance(v, (int, float)):
                acc[k] = acc.get(k, 0.0) + float(v)
    evals = sum(v for k, v in acc.items() if k.startswith("t_wall_nlp_"))
    qp = acc.get("t_wall_QP", 0.0)
    conv = acc.get("t_wall_convexify", 0.0)
    internals = solver - evals - qp - conv
    n = max(len(calls), 1)
    out = {
        "solves": float(len(calls)),
        "iterations": float(iters),
        "outer_s": outer,
        "solver_s": solver,
        "fn_eval_s": evals,
        "qp_s": qp,
        "convexify_s": conv,
        "internals_s": internals,
        "wrapper_s": outer - solver,
        "share_fn_eval": evals / solver,
        "share_qp": qp / solver,
        "share_convexify": conv / solver,
        "share_internals": internals / solver,
        "ms_per_solve": 1e3 * solver / n,
        "ms_per_iteration": 1e3 * solver / max(iters, 1),
    }
    for k, v in acc.items():
        out[k] = v
        if k.startswith("t_wall_nlp_"):
            calls_k = acc.get("n_call_" + k[len("t_wall_") :], 0.0)
            out["us_per_call_" + k[len("t_wall_") :]] = 1e6 * v / calls_k if calls_k else math.nan
    return out


def _where(sc: Scenario, strategy: str, solver: str, cache: dict[str, Any]) -> dict[str, Any]:
    """One profiled run: ``pursuit_nlp.solve`` (for build_s and the trajectory), then the
    same NLPs rebuilt as :class:`~pursuit_nlp.nlp.WindowProblem` and re-solved with
    the same inputs to read their ``stats()``."""
    from pursuit_nlp.nlp import WindowProblem
    from pursuit_nlp.objective import CoverageObjective
    from pursuit_nlp.planner import window_problem
    from pursuit_nlp.planner_options import options_of
    from pursuit_nlp.values import thaw

    res_run = run_solve(sc, strategy, None, solver)
    out: dict[str, Any] = {
        "run_wall_s": res_run["wall_s"],
        "build_s": res_run["build_s"],
        "run_solve_s": res_run["solve_s"],
        "success": res_run["success"],
    }
    if solver not in cache:  # the greedy trajectory: start points of each step, warm start of full
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cache[solver] = pn.solve(sc, strategy="greedy", solver=solver)
    greedy = cache[solver]
    scp = with_planner(sc, strategy=strategy, solver=solver)
    objective = CoverageObjective(scp)
    sensing = (scp.lambdas, scp.f0s)
    weights = objective.weights()
    T = sc.steps
    if solver == "auto":  # its windows are its first solver's (a backup solves only failures)
        first = window_problem(scp, scp.planner, objective, 1 if strategy == "greedy" else T)
        options = options_of(first.solver_name, thaw(scp.planner.options))
        scp = with_planner(sc, strategy=strategy, solver=first.solver_name, options=options)
    if strategy == "greedy":
        problem = WindowProblem(scp, scp.planner, objective, 1)
        calls = []
        for t in range(T):
            s, u = _coast_guess(sc, greedy.states[t])
            calls.append((greedy.states[t], weights[t + 1 : t + 2], 1, problem.pack(s, u), sensing))
    else:
        problem = WindowProblem(scp, scp.planner, objective, T)
        x0 = problem.pack(greedy.states[1:], greedy.plan_controls)
        calls = [(greedy.states[0], weights[1 : T + 1], T, x0, sensing)]
    out["window_build_s"] = problem.build_s
    out.update(_breakdown(problem, calls))
    out["wall_s"] = out["outer_s"]
    return out


_COLD = """
import json, sys, warnings
warnings.simplefilter("ignore")
import pursuit_nlp as pn
sc = pn.load_scenario(sys.argv[1])
res = pn.solve(sc, strategy=sys.argv[2], solver=sys.argv[3])
print(json.dumps(res.timings))
"""


def _cold_build(path: Path, strategy: str, solver: str) -> dict[str, Any]:
    """``build_s`` in a fresh process with an empty cache of compiled code (a first run)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PURSUIT_NLP_CACHE": tmp}
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _COLD, str(path), strategy, solver],
            check=False,
            capture_output=True,
            text=True,
            env=env,
            timeout=600,
        )
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"strategy": strategy, "solver": solver, "error": proc.stderr.strip()[-300:]}
    timings = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"strategy": strategy, "solver": solver, "process_wall_s": wall, **timings}


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("pursuit-nlp")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "pursuit_nlp"]


_RUSAGE = """
import resource, subprocess, sys, time
t0 = time.perf_counter()
rc = subprocess.run(sys.argv[1:]).returncode
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.perf_counter() - t0, rc)
"""


def peak_memory(path: Path) -> dict[str, Any]:
    """Peak resident memory and wall time of ``pursuit-nlp solve PATH --no-plots``."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [*_cli(), "solve", str(path), "--no-plots", "-q", "-o", str(Path(tmp) / "out")]
        gnu_time = Path("/usr/bin/time")
        if gnu_time.exists():
            proc = subprocess.run(
                [str(gnu_time), "-v", *cmd],
                check=False,
                capture_output=True,
                text=True,
                timeout=600,
            )
            rss = re.search(r"Maximum resident set size \(kbytes\):\s*(\d+)", proc.stderr)
            el = re.search(
                r"Elapsed \(wall clock\) time.*:\s*(?:(\d+):)?(\d+):([\d.]+)\s*$",
                proc.stderr,
                re.MULTILINE,
            )
            if rss is None:
                return {"error": proc.stderr.strip()[-300:], "method": "/usr/bin/time -v"}
            wall = math.nan
            if el:
                wall = 3600 * float(el.group(1) or 0) + 60 * float(el.group(2)) + float(el.group(3))
            return {
                "method": "/usr/bin/time -v",
                "peak_rss_mb": int(rss.group(1)) / 1024,
                "cli_wall_s": wall,
                "returncode": proc.returncode,
                "command": " ".join(cmd[:-1] + ["<tmp>"]),
            }
        proc = subprocess.run(
            [sys.executable, "-c", _RUSAGE, *cmd],
            check=False,
            capture_output=True,
            text=True,
            timeout=600,
        )
        kb, took, rc = proc.stdout.split()[-3:]
        return {
            "method": "getrusage(RUSAGE_CHILDREN)",
            "peak_rss_mb": int(kb) / 1024,
            "cli_wall_s": float(took),
            "returncode": int(rc),
            "command": " ".join(cmd[:-1] + ["<tmp>"]),
        }


WHERE_METRICS = (
    "wall_s",
    "run_wall_s",
    "build_s",
    "window_build_s",
    "run_solve_s",
    "solves",
    "iterations",
    "outer_s",
    "solver_s",
    "fn_eval_s",
    "qp_s",
    "convexify_s",
    "internals_s",
    "wrapper_s",
    "share_fn_eval",
    "share_qp",
    "share_convexify",
    "share_internals",
    "ms_per_solve",
    "ms_per_iteration",
)


def profile(
    repeats: int,
    out: Path,
    *,
    scenario: Scenario | None = None,
    path: Path | None = None,
    solvers: Sequence[str] = SOLVERS,
    cold: bool = True,
    memory_runs: int | None = None,
) -> dict[str, Any]:
    """Where the time goes (function evaluations vs solver internals), build_s, peak memory."""
    machine = machine_info()
    path = path or SCENARIOS / "paper_fig4.yaml"
    sc = scenario or pn.load_scenario(path)
    cache: dict[str, Any] = {}
    configs = []
    for st in ("greedy", "full"):
        for s in solvers:
            configs.append(
                Config(
                    keys={"strategy": st, "solver": s},
                    run=functools.partial(_where, sc, st, s, cache),
                    prime=functools.partial(prime, sc, s),
                    prime_key=s,
                )
            )
    raw = round_robin(configs, repeats, "profile")
    extra_metrics = sorted(
        {k for r in raw for k in r if k.startswith(("t_wall_", "n_call_", "us_per_call_"))}
    )
    summary = summarize(raw, ["strategy", "solver"], WHERE_METRICS + tuple(extra_metrics))

    cold_rows = []
    if cold:
        for st in ("greedy", "full"):
            for s in solvers:
                row = _cold_build(path, st, s)
                cold_rows.append(row)
                print(
                    f"[profile cold] {st} {s}: build {row.get('build_s', math.nan):.3f} s",
                    file=sys.stderr,
                )
        write_csv(out / "profile_cold.csv", cold_rows)
    n_mem = memory_runs if memory_runs is not None else min(repeats, 3)
    mem_rows = []
    for i in range(n_mem):
        m = peak_memory(path)
        mem_rows.append({"run": i, **m})
        print(
            f"[profile memory {i + 1}/{n_mem}] {m.get('peak_rss_mb', math.nan):.0f} MB",
            file=sys.stderr,
        )
    if mem_rows:
        write_csv(out / "profile_memory.csv", mem_rows)
    mem = stats(r.get("peak_rss_mb", math.nan) for r in mem_rows)
    cli_wall = stats(r.get("cli_wall_s", math.nan) for r in mem_rows)

    tgts = []
    for r in summary:
        st, s = r["strategy"], r["solver"]
        limit = 0.5 if st == "greedy" else 1.0
        cold_b = next(
            (c.get("build_s") for c in cold_rows if c["strategy"] == st and c["solver"] == s), None
        )
        cold_note = (
            f"; first run (empty compile cache, C compiled): {cold_b:.2f} s"
            if cold_b is not None
            else ""
        )
        tgts.append(
            target(
                f"NLP construction, {st} {s} <= {limit:g} s",
                r["window_build_s_median"],
                f"<= {limit:g} s",
                bool(r["window_build_s_median"] <= limit),
                f"a new WindowProblem, compiled code on disk: min-max {r['window_build_s_min']:.3f}-"
                f"{r['window_build_s_max']:.3f} s; reused by a later solve() in the process: "
                f"{r['build_s_median']:.1e} s{cold_note}",
            )
        )
    if mem_rows:
        tgts.append(
            target(
                "peak memory of pursuit-nlp solve paper_fig4.yaml --no-plots <= 300 MB",
                mem[0],
                "<= 300 MB",
                bool(mem[0] <= 300),
                f"{mem_rows[0].get('method')}, {len(mem_rows)} runs, min-max {mem[1]:.0f}-{mem[2]:.0f} MB; "
                f"CLI wall time {cli_wall[0]:.2f} s",
            )
        )
    for r in summary:
        tgts.append(
            target(
                f"where the time goes, {r['strategy']} {r['solver']}: share of solve time in "
                "function evaluations",
                r["share_fn_eval_median"],
                "reported",
                None,
                f"QP {100 * r['share_qp_median']:.0f}%, convexify {100 * r['share_convexify_median']:.0f}%, "
                f"other solver internals {100 * r['share_internals_median']:.0f}%; "
                f"{r['ms_per_solve_median']:.2f} ms per solve, {r['ms_per_iteration_median']:.2f} ms "
                f"per iteration; Python wrapper {1e3 * r['wrapper_s_median']:.1f} ms per run",
            )
        )

    _profile_plot(out, sc, summary, cold_rows, mem, machine, repeats)
    params = {
        "scenario": sc.name,
        "solvers": list(solvers),
        "repeats": repeats,
        "memory_runs": n_mem,
        "method": "pursuit_nlp.solve for build_s; the same NLPs as WindowProblem, re-solved from the "
        "greedy trajectory (greedy: coasting start per step; full: the greedy plan as warm "
        "start), summing solver.stats() over the solves",
    }
    extra = {
        "memory": {
            "median_mb": mem[0],
            "min_mb": mem[1],
            "max_mb": mem[2],
            "runs": mem_rows,
            "cli_wall_s": cli_wall[0],
        },
        "cold": cold_rows,
    }
    return finish(out, "profile", params, raw, summary, machine, extra, tgts)


def _profile_plot(
    out: Path,
    sc: Scenario,
    summary: Sequence[dict[str, Any]],
    cold_rows: Sequence[dict[str, Any]],
    mem: tuple[float, float, float],
    machine: dict[str, Any],
    repeats: int,
) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.8), gridspec_kw={"width_ratios": [1.5, 1]})
    names = [
        f"{r['strategy']} {r['solver']}\n{r['ms_per_solve_median']:.2f} ms/solve" for r in summary
    ]
    y = np.arange(len(summary))[::-1]
    left = np.zeros(len(summary))
    parts = (
        ("fn_eval_s", "function evaluations (t_wall_nlp_*)", "tab:blue"),
        ("qp_s", "QP solves (t_wall_QP)", "tab:orange"),
        ("convexify_s", "convexify", "tab:olive"),
        ("internals_s", "other solver internals", "tab:gray"),
        ("wrapper_s", "Python wrapper (bounds, parameters)", "lightgray"),
    )
    # medians of each part, scaled so that they add up to 100% (medians need not add up)
    total = np.array([sum(r[f"{m}_median"] for m, _, _ in parts) for r in summary], dtype=float)
    for m, lab, c in parts:
        v = np.array([100 * r[f"{m}_median"] for r in summary], dtype=float) / total
        axes[0].barh(y, v, left=left, color=c, label=lab)
        for yi, li, vi in zip(y, left, v, strict=True):
            if vi >= 6:
                axes[0].text(li + vi / 2, yi, f"{vi:.0f}%", ha="center", va="center", fontsize=8)
        left += v
    axes[0].set_yticks(y, names, fontsize=8)
    axes[0].set_xlim(0, 100)
    axes[0].set_xlabel(
        "share of the time of WindowProblem.solve [%] (medians of each part, normalised)"
    )
    axes[0].set_title(f"where the time goes ({sc.name}, {sc.steps} steps)")
    axes[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3)

    x = np.arange(len(summary))
    bars(
        axes[1],
        x,
        summary,
        "window_build_s",
        horizontal=False,
        color=[COLORS.get(r["solver"], "k") for r in summary],
        label="new WindowProblem, compiled code on disk (median, min-max)",
    )
    axes[1].plot(
        x,
        [r["build_s_median"] for r in summary],
        "k.",
        markersize=8,
        label="reused by a later solve() in the process",
    )
    labelled = False
    for i, r in enumerate(summary):
        first = next(
            (c for c in cold_rows if c["strategy"] == r["strategy"] and c["solver"] == r["solver"]),
            None,
        )
        if first is not None and "build_s" in first:
            axes[1].plot(
                [i],
                [first["build_s"]],
                "kx",
                markersize=8,
                label=None if labelled else "first run (empty compile cache)",
            )
            labelled = True
    axes[1].axhline(0.5, color="tab:green", ls="--", lw=1, label="target greedy 0.5 s")
    axes[1].axhline(1.0, color="tab:red", ls=":", lw=1, label="target full 1 s")
    axes[1].set_xticks(x, [f"{r['strategy']}\n{r['solver']}" for r in summary], fontsize=8)
    log_axis(axes[1])
    axes[1].set_ylabel("NLP construction [s] (log)")
    axes[1].set_title(f"NLP construction; CLI peak memory {mem[0]:.0f} MB")
    axes[1].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    axes[1].grid(True, axis="y", which="both", alpha=0.3)
    footer(fig, machine, repeats)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    save(fig, out / "profile.png")


STUDIES: dict[str, Callable[..., dict[str, Any]]] = {
    "baseline": baseline,
    "inertia": inertia,
    "keep_out": keep_out,
    "campaign": campaign,
    "sensors": sensors,
    "profile": profile,
    "targets": targets,
    "pursuers": pursuers,
    "horizon": horizon,
    "scale": scale,
    "swarm": swarm,
}
#: Repeats used when ``--repeats`` is not given.
DEFAULT_REPEATS = {
    "baseline": 5,
    "inertia": 7,
    "keep_out": 7,
    "campaign": 3,
    "sensors": 3,
    "profile": 5,
    "targets": 5,
    "pursuers": 5,
    "horizon": 5,
    "scale": 3,
    "swarm": 3,
}

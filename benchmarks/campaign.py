"""Study ``campaign``: how fast closed-loop campaigns run, on one worker and on two.

On ``paper_fig4_tracking.yaml`` with the default solver, all in one process:

- a closed-loop episode against an open-loop greedy ``solve()`` of the same scenario,
  alternating, ``repeats`` pairs after one untimed run of each (target: ratio <= 1.2);
- 100 closed-loop episodes on 1 worker and on 2, alternating, ``repeats`` pairs (target:
  2 workers >= 1.7 x one), and whether both give the same metrics bit for bit;
- 1000 closed-loop episodes on 2 workers, once (target: <= 60 s).

Campaign times are the whole :func:`~pursuit_nlp.campaign.run_campaign` call: the workers'
start-up and their NLP builds are in them.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import pursuit_nlp as pn
from pursuit_nlp.campaign import run_campaign
from pursuit_nlp.episodes import EpisodeRunner
from pursuit_nlp.status import CONVERGED

from .harness import SCENARIOS, finish, machine_info, stats, target
from .plotting import COLORS, footer, plt, save

__all__ = ["campaign", "section"]

#: Episodes of the worker comparison and of the long campaign.
SHORT, LONG = 100, 1000


def _scenario() -> pn.Scenario:
    return pn.load_scenario(SCENARIOS / "paper_fig4_tracking.yaml")


def _episode_vs_solve(sc: pn.Scenario, repeats: int) -> list[dict[str, Any]]:
    runner = EpisodeRunner(sc)
    runner.run(0, "closed")
    pn.solve(sc)
    rows = []
    for r in range(repeats):
        t0 = time.perf_counter()
        runner.run(r + 1, "closed")
        closed = time.perf_counter() - t0
        t0 = time.perf_counter()
        pn.solve(sc)
        solve = time.perf_counter() - t0
        rows.append({"part": "episode", "repeat": r, "closed_s": closed, "solve_s": solve})
        print(f"[campaign] closed episode {closed:.3f} s, solve {solve:.3f} s", file=sys.stderr)
    return rows


def _workers(sc: pn.Scenario, repeats: int) -> tuple[list[dict[str, Any]], bool]:
    rows, same = [], True
    for r in range(repeats):
        timed = {}
        for w in (1, 2):
            t0 = time.perf_counter()
            c = run_campaign(sc, SHORT, "closed", workers=w)
            timed[w] = (time.perf_counter() - t0, c.detected_fractions.copy())
        same = same and bool(np.array_equal(timed[1][1], timed[2][1]))
        print(
            f"[campaign] {SHORT} episodes: 1 worker {timed[1][0]:.1f} s, 2 workers {timed[2][0]:.1f} s",
            file=sys.stderr,
        )
        rows.append({"part": "workers", "repeat": r, "one_s": timed[1][0], "two_s": timed[2][0]})
    return rows, same


def campaign(repeats: int, out: Path) -> dict[str, Any]:
    """Episode against solve, one worker against two, and a campaign of 1000 episodes."""
    machine = machine_info()
    sc = _scenario()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)  # counted in the campaign's metrics
        episodes = _episode_vs_solve(sc, max(repeats, 5))
        run_campaign(sc, 4, "closed", workers=2)  # untimed: compile cache and imports warm
        pairs, same = _workers(sc, repeats)
        t0 = time.perf_counter()
        long = run_campaign(sc, LONG, "closed", workers=2)
        long_s = time.perf_counter() - t0
        print(f"[campaign] {LONG} episodes on 2 workers: {long_s:.1f} s", file=sys.stderr)
    ratio = stats(e["closed_s"] / e["solve_s"] for e in episodes)
    speedup = stats(p["one_s"] / p["two_s"] for p in pairs)
    summary = [
        {
            "measure": "closed episode / open-loop solve()",
            "median": ratio[0],
            "min": ratio[1],
            "max": ratio[2],
            "closed_ms": 1e3 * stats(e["closed_s"] for e in episodes)[0],
            "solve_ms": 1e3 * stats(e["solve_s"] for e in episodes)[0],
        },
        {
            "measure": f"{SHORT} closed episodes: 1 worker / 2 workers",
            "median": speedup[0],
            "min": speedup[1],
            "max": speedup[2],
            "one_s": stats(p["one_s"] for p in pairs)[0],
            "two_s": stats(p["two_s"] for p in pairs)[0],
        },
        {
            "measure": f"{LONG} closed episodes on 2 workers [s]",
            "median": long_s,
            "min": long_s,
            "max": long_s,
            "episodes_per_s": LONG / long_s,
            "not_converged": int(sum(s not in CONVERGED for e in long.episodes for s in e.status)),
        },
    ]
    tgts = [
        target(
            "closed-loop episode / open-loop greedy solve(), paper_fig4_tracking",
            ratio[0],
            "<= 1.2",
            bool(ratio[0] <= 1.2),
            f"per alternating pair, min-max {ratio[1]:.2f}-{ratio[2]:.2f}",
        ),
        target(
            f"{SHORT} closed-loop episodes, 2 workers against 1",
            speedup[0],
            ">= 1.7",
            bool(speedup[0] >= 1.7),
            f"whole run_campaign call, min-max {speedup[1]:.2f}-{speedup[2]:.2f}; "
            f"metrics bit for bit equal: {same}",
        ),
        target(f"{LONG} closed-loop episodes on 2 workers [s]", long_s, "<= 60", long_s <= 60),
    ]
    _plot(summary, machine, repeats, out)
    params = {"scenario": sc.name, "solver": sc.planner.solver, "repeats": repeats}
    extra = {"same_metrics": same}
    return finish(out, "campaign", params, [*episodes, *pairs], summary, machine, extra, tgts)


def _plot(summary: list[dict[str, Any]], machine: dict[str, Any], repeats: int, out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    ep, wk = summary[0], summary[1]
    axes[0].bar(
        ["closed episode", "open-loop solve()"],
        [ep["closed_ms"], ep["solve_ms"]],
        color=[COLORS["auto"], COLORS["slsqp"]],
    )
    axes[0].set_ylabel("median time [ms]")
    axes[0].set_title(f"one episode: ratio {ep['median']:.2f} (target <= 1.2)", fontsize=9)
    axes[1].bar(
        ["1 worker", "2 workers"],
        [wk["one_s"], wk["two_s"]],
        color=[COLORS["slsqp"], COLORS["auto"]],
    )
    axes[1].set_ylabel(f"{SHORT} closed episodes [s]")
    axes[1].set_title(f"speed-up {wk['median']:.2f} (target >= 1.7)", fontsize=9)
    footer(fig, machine, repeats)
    save(fig, out / "campaign.png")


def section(d: dict[str, Any], rel: str) -> list[str]:
    """The README section of this study."""
    rows = d["summary"]
    lines = [
        "## Campaigns: closed-loop episodes on one and two workers (`campaign`)",
        "",
        f"`paper_fig4_tracking.yaml` with solver `{d['params']['solver']}`, in one process: a "
        "closed-loop episode against an open-loop greedy `solve()` (alternating pairs), "
        f"{SHORT} closed-loop episodes on 1 and on 2 workers (alternating, the whole "
        f"`run_campaign` call with the workers' start-up), and {LONG} episodes on 2 workers.",
        "",
        "| measure | median | min | max |",
        "|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['measure']} | {r['median']:.2f} | {r['min']:.2f} | {r['max']:.2f} |")
    ep, wk, long = rows
    lines += [
        "",
        f"A closed episode takes {ep['closed_ms']:.1f} ms, the open-loop solve "
        f"{ep['solve_ms']:.1f} ms; {SHORT} episodes take {wk['one_s']:.1f} s on one worker and "
        f"{wk['two_s']:.1f} s on two; {LONG} episodes run at {long['episodes_per_s']:.1f} "
        f"episodes/s ({long['not_converged']} solves not converged). The metrics of one and two "
        f"workers are equal bit for bit: {d.get('same_metrics')}.",
        "",
        f"![campaign]({rel}campaign.png)",
        "",
    ]
    return lines

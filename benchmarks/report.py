"""``benchmarks/README.md`` from the studies' JSON files (rewritten after every study)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .campaign import section as campaign_section
from .harness import RESULTS, load_study
from .inertia import section as inertia_section
from .keep_out import section as keep_out_section
from .sensors import section as sensors_section
from .swarm import section as swarm_section

__all__ = ["readme_path", "write_readme"]


def readme_path(out: Path) -> Path:
    """``benchmarks/README.md`` for the default results folder, else ``<out>/README.md``."""
    return (
        out.resolve().parent / "README.md"
        if out.resolve() == RESULTS.resolve()
        else out / "README.md"
    )


def _g(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if x == 0:
            return "0"
        if abs(x) >= 1000:
            return f"{x:.0f}"
        if abs(x) < 1e-3:
            return f"{x:.2e}"
        return f"{x:.{digits}g}"
    return str(x)


def _pct(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{100 * x:.0f}%"


def _sg(x: Any) -> str:
    """A signed small number (a relative difference)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:+.2e}"


def _t(row: dict[str, Any], m: str, scale: float = 1.0, digits: int = 3) -> str:
    """``median (min–max)`` of a metric."""
    med, lo, hi = (row.get(f"{m}_{k}") for k in ("median", "min", "max"))
    if med is None or lo is None or hi is None:
        return "–"
    return f"{_g(scale * med, digits)} ({_g(scale * lo, digits)}–{_g(scale * hi, digits)})"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


def _conv(row: dict[str, Any]) -> str:
    if row.get("errors"):
        return f"{row['errors']} error(s)"
    return (
        "yes" if row.get("converged", True) else f"**no** ({_g(row.get('failed_steps_max'))} steps)"
    )


def _machine(data: dict[str, Any]) -> str:
    m = data["machine"]
    return (
        f"{m.get('date')}, {m.get('cpu')} ({m.get('cores')} cores, load {m.get('load_average_1_5_15')} "
        f"before / {m.get('load_average_after')} after), Python {m.get('python')}, CasADi {m.get('casadi')}, "
        f"NumPy {m.get('numpy')}, SciPy {m.get('scipy')}, pursuit-nlp {m.get('pursuit_nlp')}"
        f"{', commit ' + m['commit'] if m.get('commit') else ''}, "
        f"C compiler {m.get('c_compiler') or 'none'}; {data['params'].get('repeats')} repeats"
    )


def _img(name: str, rel: str) -> str:
    return f"![{name}]({rel}{name}.png)"


def _section_baseline(d: dict[str, Any], rel: str) -> list[str]:
    s = d["summary"]
    base = s[0]
    lines = [
        "## Baseline: scipy SLSQP greedy vs `pursuit_nlp.solve` (`baseline`)",
        "",
        (
            f"Scenario `{d['params']['scenario']}`. Order of the runs: {d['params']['order']}. "
            "The SLSQP loop (`benchmarks/baseline.py`: `scipy.optimize.minimize(method='SLSQP')` with "
            "the analytic gradient of eq. 17, the same grid and weights) is timed twice in the same "
            "run: with the computation of the coverage weights (`integration_grid` + `coverage_weights`, "
            "what a user has to do; `solve()` does it too) and without (the loop only). Ratios are "
            "per pair of consecutive runs, then median (min–max) over the pairs."
        ),
        "",
        (
            f"SLSQP greedy: **{_t(base, 'wall_s')} s** incl. weights, {_t(base, 'loop_s')} s loop only "
            f"(weights {_t(base, 'weights_s')} s); objective {_g(base['objective_median'], 9)}."
        ),
        "",
    ]
    rows = []
    for r in s[1:]:
        rows.append(
            [
                r["method"],
                _t(r, "wall_s"),
                _t(r, "speedup_incl", digits=3),
                _t(r, "speedup_excl"),
                _g(r.get("objective_median"), 9),
                _sg(r.get("objective_rel_median")),
                _conv(r),
            ]
        )
    lines += _table(
        [
            "ours",
            "whole solve() [s]",
            "SLSQP (incl. weights) / ours",
            "SLSQP (loop only) / ours",
            "objective",
            "rel. diff vs SLSQP",
            "converged",
        ],
        rows,
    )
    return lines + [_img("baseline", rel), ""]


def _section_profile(d: dict[str, Any], rel: str) -> list[str]:
    s = d["summary"]
    lines = [
        "## Where the time goes, NLP construction, memory (`profile`)",
        "",
        (
            f"Scenario `{d['params']['scenario']}`. {d['params']['method']}. Function evaluations are the "
            "sum of the solver's `t_wall_nlp_*` timers (IPOPT: f, g, grad_f, jac_g, hess_l; sqpmethod: fg, "
            "jac_fg, hess_l); `t_wall_QP` and `t_wall_convexify` are sqpmethod's QP solves and Hessian "
            'regularisation; the rest of the solver call is "other solver internals" (IPOPT\'s linear '
            "algebra, line search, ...). The Python wrapper is `WindowProblem.solve` around the solver "
            "call."
        ),
        "",
    ]
    rows = []
    for r in s:
        rows.append(
            [
                f"{r['strategy']} {r['solver']}",
                _g(r.get("solves_median")),
                _g(r.get("iterations_median")),
                _t(r, "ms_per_solve"),
                _t(r, "ms_per_iteration"),
                _pct(r.get("share_fn_eval_median")),
                _pct(r.get("share_qp_median")),
                _pct(r.get("share_convexify_median")),
                _pct(r.get("share_internals_median")),
                _t(r, "wrapper_s", 1e3),
                _t(r, "window_build_s"),
                _t(r, "build_s"),
            ]
        )
    lines += _table(
        [
            "run",
            "solves",
            "iterations",
            "ms / solve",
            "ms / iteration",
            "fn. evals",
            "QP",
            "convexify",
            "other internals",
            "wrapper [ms]",
            "new NLP [s]",
            "reused NLP [s]",
        ],
        rows,
    )
    lines += [
        (
            "'new NLP': a `WindowProblem` built in a warm process, the compiled objective on disk; "
            "'reused NLP': `build_s` of a later `solve()` of the same problem shape, which takes "
            "the one kept by `pursuit_nlp.planner.window_problem`."
        ),
        "",
    ]
    calls = []
    for r in s:
        entries = [
            k[len("us_per_call_") : -len("_median")]
            for k in r
            if k.startswith("us_per_call_")
            and k.endswith("_median")
            and r[k] is not None
            and r.get(f"n_call_{k[12:-7]}_median")
        ]
        calls.append(
            [
                f"{r['strategy']} {r['solver']}",
                ", ".join(
                    f"{e[4:]}: {_g(r[f'us_per_call_{e}_median'])} µs × {_g(r[f'n_call_{e}_median'])}"
                    for e in entries
                ),
            ]
        )
    lines += ["Cost per call of each function (median µs × calls per run):", ""]
    lines += _table(["run", "per call"], calls)
    cold = [c for c in d.get("cold", []) if "build_s" in c]
    if cold:
        lines += [
            (
                "First run with an empty cache of compiled code (fresh process, `PURSUIT_NLP_CACHE` "
                "pointing to an empty folder; one run each):"
            ),
            "",
        ]
        lines += _table(
            ["run", "build_s [s]", "total_s [s]", "process incl. imports [s]"],
            [
                [
                    f"{c['strategy']} {c['solver']}",
                    _g(c["build_s"]),
                    _g(c.get("total_s")),
                    _g(c.get("process_wall_s")),
                ]
                for c in cold
            ],
        )
    mem = d.get("memory", {})
    if mem.get("runs"):
        r0 = mem["runs"][0]
        lines += [
            (
                f"Peak memory of `{r0.get('command')}` ({r0.get('method')}, {len(mem['runs'])} runs): "
                f"**{_g(mem['median_mb'])} MB** ({_g(mem['min_mb'])}–{_g(mem['max_mb'])}); wall time of "
                f"the CLI incl. start-up {_g(mem.get('cli_wall_s'))} s."
            ),
            "",
        ]
    return lines + [_img("profile", rel), ""]


def _section_counts(d: dict[str, Any], rel: str, key: str, title: str, what: str) -> list[str]:
    s = d["summary"]
    solvers = list(dict.fromkeys(r["solver"] for r in s))
    p = d["params"]
    lines = [title, "", what, ""]
    header = [key]
    for sv in solvers:
        header += [f"{sv}: whole solve() [s]", f"{sv}: P1 solve_s [s]", f"{sv}: ms / solve"]
    rows = []
    for v in dict.fromkeys(r[key] for r in s):
        row = [str(v)]
        for sv in solvers:
            r = next(x for x in s if x[key] == v and x["solver"] == sv)
            note = "" if r.get("converged", True) else " (not conv.)"
            row += [_t(r, "wall_s") + note, _t(r, "solve_s"), _t(r, "per_solve_s", 1e3)]
        rows.append(row)
    lines += _table(header, rows)
    if "ratios" in d:
        for sv, rr in d["ratios"].items():
            w, so = rr["wall_s"], rr["solve_s"]
            lines.append(
                f"- {sv}: {max(p['targets'])} targets / {min(p['targets'])} target = "
                f"**{_g(w['median'])}** ({_g(w['min'])}–{_g(w['max'])}) for the whole call, "
                f"{_g(so['median'])} ({_g(so['min'])}–{_g(so['max'])}) for the P1 solves alone "
                "(ratio per repeat, then median)."
            )
        lines.append("")
    return lines + [_img(d["study"], rel), ""]


def _section_horizon(d: dict[str, Any], rel: str) -> list[str]:
    s = d["summary"]
    lines = [
        "## Horizon length vs runtime (`horizon`)",
        "",
        (
            f"Scenario `{d['params']['scenario']}`, `receding` with horizons {d['params']['horizons']} and "
            "`full`. Per solve = `solve_s` / number of NLP solves (one per step; one for `full`, whose "
            "`solve_s` includes its greedy warm start)."
        ),
        "",
    ]
    rows = [
        [
            r["solver"],
            r["label"],
            _t(r, "wall_s"),
            _t(r, "per_solve_s", 1e3),
            _g(r.get("iterations_median")),
            _g(r.get("objective_median"), 9),
            _conv(r),
        ]
        for r in s
    ]
    lines += _table(
        [
            "solver",
            "horizon",
            "whole solve() [s]",
            "per solve [ms]",
            "iterations",
            "objective",
            "converged",
        ],
        rows,
    )
    return lines + [_img("horizon", rel), ""]


def _section_scale(d: dict[str, Any], rel: str) -> list[str]:
    s = d["summary"]
    lines = [
        "## Scale (`scale`)",
        "",
        (
            "Built from `paper_table1.yaml` (all 10 targets) with pursuers 1–10 (see `pursuers` for the "
            "start points 6–10): greedy on 100 × 100 cells over 100 steps, and `full` on the paper's "
            "40 × 40 grid over 30 steps. The targets drift out of Q = [-2, 2]² during the 100 steps, so "
            "the late steps carry little weight."
        ),
        "",
    ]
    rows = [
        [
            r["case"],
            r["solver"],
            _t(r, "wall_s"),
            _t(r, "weights_s"),
            _t(r, "build_s"),
            _t(r, "solve_s"),
            _t(r, "per_solve_s", 1e3),
            _g(r.get("objective_median"), 7),
            _conv(r),
        ]
        for r in s
    ]
    lines += _table(
        [
            "case",
            "solver",
            "whole solve() [s]",
            "weights [s]",
            "build [s]",
            "P1 solves [s]",
            "ms / solve",
            "objective",
            "converged",
        ],
        rows,
    )
    return lines + [_img("scale", rel), ""]


def _targets(studies: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "## Targets",
        "",
        (
            "Measured by the studies below (medians; ratios per alternating pair of runs, then median). "
            "Each line names the study that measures it."
        ),
        "",
    ]
    rows = []
    for name in ORDER:
        d = studies.get(name)
        if d is None:
            continue
        for t in d.get("targets", []):
            passed = t.get("passed")
            if passed is None:
                mark = (
                    "not measured" if t.get("note", "").startswith("not measured") else "reported"
                )
            else:
                mark = "**pass**" if passed else "**FAIL**"
            m = t.get("measured")
            if m is None:
                shown = "–"
            elif isinstance(m, float) and "share" in t["target"]:
                shown = _pct(m)
            elif isinstance(m, float) and "MB" in t.get("limit", ""):
                shown = f"{m:.0f} MB"
            elif isinstance(m, float) and (t.get("limit", "").split()[-1] == "s"):
                shown = f"{m:.3g} s"
            elif isinstance(m, float) and abs(m) < 1e-3:
                shown = _sg(m)
            else:
                shown = _g(m)
            rows.append(
                [t["target"], t.get("limit", ""), shown, mark, f"`{name}`", t.get("note", "")]
            )
    missing = [n for n in ("baseline", "profile", "targets", "scale") if n not in studies]
    lines += _table(["target", "limit", "measured", "result", "study", "notes"], rows)
    if missing:
        lines += [f"Not measured yet: {', '.join(missing)}.", ""]
    return lines


def _problems(studies: dict[str, dict[str, Any]]) -> list[str]:
    out = []
    for name in ORDER:
        d = studies.get(name)
        if d is None:
            continue
        for r in d["summary"]:
            what = " ".join(
                str(r[k])
                for k in r
                if not k.endswith(("_median", "_min", "_max"))
                and k not in ("runs", "errors", "converged")
                and not k.startswith("speedup_of")
                and r[k] is not None
            )
            if r.get("errors"):
                out.append(
                    f"- `{name}` {what}: {r['errors']} run(s) raised an error (see `{name}_runs.csv`)"
                )
            elif r.get("converged") is False:
                out.append(
                    f"- `{name}` {what}: some steps did not converge (up to "
                    f"{_g(r.get('failed_steps_max'))} steps per run; the fallback steps were applied)"
                )
    if not out:
        return []
    return ["## Runs that did not converge", "", *out, ""]


HEAD = """# Benchmarks

A harness that times pursuit-nlp as its work grows. Every study writes
`results/<study>.csv` (one row per configuration: median, min and max of each metric),
`results/<study>_runs.csv` (every run), `results/<study>.json` (parameters, machine and
versions, summary, targets) and `results/<study>.png`; `results/history.csv` gains one line
per target and run, so that figures from before and after each change stay side by side.
This README is rewritten from the JSON files after every study.

## How to run

From the repository root, with the package installed (`pip install -e .`):

```
python -m benchmarks all                    # every study below (about 4 minutes)
python -m benchmarks baseline               # SLSQP greedy vs solve(), alternating runs
python -m benchmarks profile                # where the time goes, build_s, peak memory
python -m benchmarks targets                # Fig. 5: 5 pursuers, 1-10 targets
python -m benchmarks pursuers               # Fig. 6: 5 targets, 1-10 pursuers
python -m benchmarks horizon                # receding horizons 1-30 and full
python -m benchmarks scale                  # 10 pursuers x 100^2 cells x 100 steps; full with 10
python -m benchmarks swarm                  # 10-300 pursuers on 100^2-1000^2 cells (about 10 min)
python -m benchmarks report                 # rewrite this README from results/*.json
python -m benchmarks.solver_floor           # fixed cost of an IPOPT / sqpmethod iteration; the GIL
python -m benchmarks.kernel_flags           # the coverage kernel and the generated code with each set of compiler flags
python -m benchmarks.episode_parts          # a closed-loop episode's parts against an open solve()
python -m benchmarks.accuracy               # coverage weights against fine references; cost of more accuracy
python -m benchmarks.heat_maps              # prior heat maps against exact and Gaussian references; cost
python -m benchmarks targets --repeats 3 --out /tmp/bench   # fewer repeats, elsewhere
```

Default repeats: 5 (3 for `scale` and `swarm`). `--repeats N` sets every study's.

How the numbers are taken:

- configurations run in round-robin order (each once, then each again, ...), so the load
  of this shared 2-core machine spreads over them alike; every figure is the median of the
  repeats, with min and max;
- before the timed runs each scenario is primed by an untimed two-step solve (solver
  plugins loaded, compiled code of the objective in pursuit-nlp's disk cache): the figures
  are those of a second and later run; `profile` measures a first run separately;
- "whole solve() call" is `pursuit_nlp.solve` timed from outside (weights, NLP
  construction, P1 solves, P2 controls); `solve_s`, `build_s`, ... are its `timings`;
- ratios between two methods are taken per pair of consecutive runs in the same process,
  then the median over the pairs.
"""


def _section_targets(d: dict[str, Any], rel: str) -> list[str]:
    return _section_counts(
        d,
        rel,
        "targets",
        "## Number of targets vs runtime, Fig. 5 (`targets`)",
        f"Scenario `{d['params']['scenario']}`: {d['params']['pursuers']} pursuers, "
        "greedy, the first k targets of Table I. The targets enter only the "
        "coverage weights, so the NLPs are the same size for any k.",
    )


def _section_pursuers(d: dict[str, Any], rel: str) -> list[str]:
    pts = ", ".join(f"({p[0]:g}, {p[1]:g})" for p in d["params"]["extra_pursuers"])
    return _section_counts(
        d,
        rel,
        "pursuers",
        "## Number of pursuers vs runtime, Fig. 6 (`pursuers`)",
        f"Scenario `{d['params']['scenario']}` with the first "
        f"{d['params']['targets']} targets of Table I, greedy, the first n "
        "pursuers: 1–5 are those of `paper_table1.yaml`, 6–10 start at "
        f"{pts} (chosen here, spread over Q, at least 0.7 apart and from "
        "pursuers 1–5; the collision radius is 0.2).",
    )


#: Each study's README section, from its JSON data and the figures' relative folder.
SECTIONS: dict[str, Callable[[dict[str, Any], str], list[str]]] = {
    "baseline": _section_baseline,
    "profile": _section_profile,
    "sensors": sensors_section,
    "inertia": inertia_section,
    "keep_out": keep_out_section,
    "campaign": campaign_section,
    "targets": _section_targets,
    "pursuers": _section_pursuers,
    "horizon": _section_horizon,
    "scale": _section_scale,
    "swarm": swarm_section,
}
#: The studies in the order the README shows them.
ORDER = tuple(SECTIONS)


def write_readme(out: Path) -> Path:
    """Write the README for the studies found in ``out``; returns its path."""
    studies = {n: d for n in ORDER if (d := load_study(out, n)) is not None}
    path = readme_path(out)
    rel = "results/" if path.parent != out else ""
    lines = [HEAD]
    lines += _targets(studies)
    if studies:
        lines += ["Machines and versions of the runs shown:", ""]
        lines += [f"- `{n}`: {_machine(d)}" for n, d in studies.items()]
        lines.append("")
    lines += _problems(studies)
    for name in ORDER:
        d = studies.get(name)
        if d is not None:
            lines += SECTIONS[name](d, rel)
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path

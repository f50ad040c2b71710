"""The benchmark machinery: timed runs, medians with min and max, CSV/JSON files, machine info.

Every study (see :mod:`benchmarks.studies`) is a list of configurations, each run
``repeats`` times in *round-robin* order (every configuration once, then every
configuration again, ...), so that the load of this shared machine spreads over all
configurations alike instead of hitting one of them.  Before the timed runs each
scenario is *primed* with an untimed two-step solve, which loads the solver plugins
and fills pursuit-nlp's on-disk cache of compiled code; the timings are therefore those
of a user's second and later runs (the first run's compile is measured separately,
in the ``profile`` study).

Raw runs go to ``<study>_runs.csv``; the summary (median, min and max of each metric
per configuration) to ``<study>.csv``; parameters, machine, versions, summary and the
issue-5 targets to ``<study>.json``, from which :mod:`benchmarks.report` writes the
README.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import math
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import pursuit_nlp as pn
from pursuit_nlp.scenario import Scenario

__all__ = [
    "RESULTS",
    "ROOT",
    "SCENARIOS",
    "Config",
    "append_history",
    "load_study",
    "machine_info",
    "prime",
    "round_robin",
    "run_solve",
    "stats",
    "summarize",
    "write_csv",
    "write_json",
]

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
RESULTS = Path(__file__).resolve().parent / "results"

#: The entries of ``RunResult.timings``.
TIMINGS = ("weights_s", "build_s", "solve_s", "control_s", "total_s")
#: The metrics of one ``pursuit_nlp.solve`` run (see :func:`run_solve`).
SOLVE_METRICS = (
    "wall_s",
    *TIMINGS,
    "other_s",
    "per_solve_s",
    "per_iteration_s",
    "objective",
    "iterations",
    "failed_steps",
)


# ---------------------------------------------------------------------------
# Machine and versions


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mem_total_gb() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 1024**2, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _commit() -> str | None:
    """The checked-out commit, read from ``.git`` (no git command is run)."""
    git = ROOT / ".git"
    try:
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head[:12]
        ref = head.split(None, 1)[1]
        path = git / ref
        if path.exists():
            return path.read_text().strip()[:12]
        packed = git / "packed-refs"
        if packed.exists():
            for line in packed.read_text().splitlines():
                if line.endswith(" " + ref):
                    return line.split()[0][:12]
    except (OSError, IndexError):
        pass
    return None


#: HEAD when this process started: the package's code was imported then, so the figures
#: belong to this commit (plus any uncommitted changes), even if HEAD moves during a run.
_COMMIT_AT_START = _commit()


def _version(module: str) -> str:
    try:
        return str(__import__(module).__version__)
    except Exception:  # noqa: BLE001 - a missing optional package is reported, not fatal
        return "not installed"


def _compiler() -> str | None:
    try:
        from pursuit_nlp.compiled import compiler

        return compiler()
    except Exception:  # noqa: BLE001 - the package's internals may change
        return None


def machine_info() -> dict[str, Any]:
    """CPU, cores, load, memory, versions and date of this run."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = []
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "load_average_1_5_15": load,
        "memory_gb": _mem_total_gb(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "casadi": _version("casadi"),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "matplotlib": _version("matplotlib"),
        "pursuit_nlp": pn.__version__,
        "commit": _COMMIT_AT_START,
        "commit_now": _commit() if _commit() != _COMMIT_AT_START else None,
        "c_compiler": _compiler(),
        "PURSUIT_NLP_COMPILE": os.environ.get("PURSUIT_NLP_COMPILE", ""),
    }


# ---------------------------------------------------------------------------
# Statistics


def stats(values: Iterable[float]) -> tuple[float, float, float]:
    """``(median, min, max)`` of the finite values (NaNs when there are none)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    return (float(np.median(v)), float(v.min()), float(v.max()))


def summarize(
    raw: Sequence[dict[str, Any]], keys: Sequence[str], metrics: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per configuration (the distinct values of ``keys``, in first-seen order).

    Each row holds the keys, ``runs`` (successful runs), ``errors`` (runs that raised),
    ``converged`` (every run's every step converged) and, for each metric,
    ``<metric>_median``, ``<metric>_min`` and ``<metric>_max``.
    """
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in raw:
        groups.setdefault(tuple(row.get(k) for k in keys), []).append(row)
    out = []
    for key, rows in groups.items():
        ok = [r for r in rows if not r.get("error")]
        summary: dict[str, Any] = dict(zip(keys, key, strict=True))
        summary["runs"] = len(ok)
        summary["errors"] = len(rows) - len(ok)
        if any("success" in r for r in ok):
            summary["converged"] = all(bool(r.get("success", True)) for r in ok) and bool(ok)
        for m in metrics:
            med, lo, hi = stats(_num(r.get(m)) for r in ok)
            summary[f"{m}_median"], summary[f"{m}_min"], summary[f"{m}_max"] = med, lo, hi
        out.append(summary)
    return out


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


# ---------------------------------------------------------------------------
# Running


@dataclasses.dataclass
class Config:
    """One configuration of a study: its identifying ``keys`` and what to run.

    ``run`` returns a dictionary of metrics; ``prime`` (optional, untimed) is called once
    per distinct ``prime_key`` before the timed runs.
    """

    keys: dict[str, Any]
    run: Callable[[], dict[str, Any]]
    prime: Callable[[], None] | None = None
    prime_key: Any = None


def round_robin(configs: Sequence[Config], repeats: int, label: str) -> list[dict[str, Any]]:
    """Run every configuration ``repeats`` times, cycling through them; the raw rows."""
    primed: set[Any] = set()
    for cfg in configs:
        if cfg.prime is not None and cfg.prime_key not in primed:
            primed.add(cfg.prime_key)
            try:
                cfg.prime()
            except Exception as exc:  # noqa: BLE001 - a failure shows again in the timed run
                print(f"[{label}] priming {cfg.keys} failed: {exc!r}", file=sys.stderr)
    raw = []
    for r in range(repeats):
        for cfg in configs:
            try:
                metrics = cfg.run()
            except Exception as exc:  # noqa: BLE001 - record, report and carry on
                metrics = {"error": f"{type(exc).__name__}: {str(exc).strip()[:200]}"}
            row = {**cfg.keys, "repeat": r, **metrics}
            raw.append(row)
            _progress(label, r, repeats, cfg.keys, metrics)
    return raw


def _progress(label: str, r: int, repeats: int, keys: dict[str, Any], m: dict[str, Any]) -> None:
    what = " ".join(f"{k}={v}" for k, v in keys.items())
    if m.get("error"):
        tail = f"ERROR {m['error']}"
    else:
        t = m.get("wall_s", math.nan)
        tail = f"{t:.3f} s" + (
            "" if m.get("success", True) else f" (not converged: {m.get('failed_steps')} steps)"
        )
    print(f"[{label} {r + 1}/{repeats}] {what}: {tail}", file=sys.stderr, flush=True)


def run_solve(
    sc: Scenario, strategy: str | None = None, horizon: int | None = None, solver: str | None = None
) -> dict[str, Any]:
    """One timed ``pursuit_nlp.solve`` call and what it reports.

    ``wall_s`` is the whole call timed here; ``other_s`` is ``total_s`` minus its four parts;
    ``per_solve_s`` is ``solve_s`` divided by
    the number of NLP solves (one per step for ``greedy``/``receding``, one for ``full``,
    whose ``solve_s`` also holds its greedy warm start).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-convergence is recorded below, not printed
        t0 = time.perf_counter()
        res = pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)
        wall = time.perf_counter() - t0
    n_solves = 1 if res.strategy == "full" else sc.steps
    out: dict[str, Any] = {"wall_s": wall}
    out.update({k: float(res.timings.get(k, math.nan)) for k in TIMINGS})
    parts = out["weights_s"] + out["build_s"] + out["solve_s"] + out["control_s"]
    out.update(
        other_s=out["total_s"]
        - parts,  # the rest of solve(): objective set-up, the values of H_t, ...
        per_solve_s=out["solve_s"] / n_solves,
        n_solves=n_solves,
        objective=res.objective_total,
        iterations=int(np.sum(res.iterations)),
        per_iteration_s=out["solve_s"] / max(int(np.sum(res.iterations)), 1),
        failed_steps=len(res.failed_steps),
        success=bool(res.success),
    )
    return out


def prime(sc: Scenario, solver: str) -> None:
    """An untimed two-step greedy solve: loads the solver and compiles/caches the objective."""
    short = dataclasses.replace(sc, steps=min(2, sc.steps))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pn.solve(short, strategy="greedy", solver=solver)


# ---------------------------------------------------------------------------
# Files


def _cell(x: Any) -> Any:
    if isinstance(x, float):
        return "" if math.isnan(x) else repr(x)
    if isinstance(x, (np.floating, np.integer)):
        return _cell(x.item())
    return x


def write_csv(
    path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None
) -> Path:
    """Write ``rows`` as CSV (columns: ``columns``, else every key in first-seen order)."""
    if columns is None:
        seen: dict[str, None] = {}
        for row in rows:
            seen.update(dict.fromkeys(row))
        columns = list(seen)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: _cell(row.get(k, "")) for k in columns})
    tmp.replace(path)
    return path


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: Path, data: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_jsonable(data), indent=2) + "\n")
    tmp.replace(path)
    return path


def load_study(out: Path, study: str) -> dict[str, Any] | None:
    path = out / f"{study}.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def append_history(
    out: Path, study: str, machine: dict[str, Any], targets: Sequence[dict[str, Any]]
) -> None:
    """Append the study's target figures to ``history.csv`` (one line per target and run),
    so that numbers before and after each change of the package stay side by side."""
    path = out / "history.csv"
    columns = ["date", "commit", "pursuit_nlp", "study", "target", "measured", "limit", "passed"]
    new = not path.exists()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        if new:
            w.writeheader()
        for t in targets:
            w.writerow(
                {
                    "date": machine["date"],
                    "commit": machine.get("commit") or "",
                    "pursuit_nlp": machine["pursuit_nlp"],
                    "study": study,
                    "target": t["target"],
                    "measured": _cell(t.get("measured")),
                    "limit": t.get("limit", ""),
                    "passed": t.get("passed", ""),
                }
            )


def finish(
    out: Path,
    study: str,
    params: dict[str, Any],
    raw: Sequence[dict[str, Any]],
    summary: Sequence[dict[str, Any]],
    machine: dict[str, Any],
    extra: dict[str, Any] | None = None,
    targets: Sequence[dict[str, Any]] = (),
    summary_columns: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Write ``<study>_runs.csv``, ``<study>.csv`` and ``<study>.json``; return the JSON data."""
    machine = {**machine, "load_average_after": _load()}
    write_csv(out / f"{study}_runs.csv", raw)
    write_csv(out / f"{study}.csv", summary, summary_columns)
    data = {
        "study": study,
        "machine": machine,
        "params": params,
        "summary": list(summary),
        "targets": list(targets),
        **(extra or {}),
    }
    write_json(out / f"{study}.json", data)
    if targets:
        append_history(out, study, machine, targets)
    return data


def _load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def target(
    name: str, measured: float, limit: str, passed: bool | None, note: str = ""
) -> dict[str, Any]:
    """One issue-5 target with its measured figure (``passed`` None: reported only, or not measured)."""
    if measured is None or not math.isfinite(measured):
        passed, note = None, ("not measured (the runs failed); " + note).rstrip("; ")
    return {"target": name, "measured": measured, "limit": limit, "passed": passed, "note": note}

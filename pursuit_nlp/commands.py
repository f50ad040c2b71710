"""The commands of ``pursuit-nlp``: what each does between reading its input and its exit status.

Each command turns bad input into one line on stderr and exit status 2 before anything is
written; ``solve`` and ``simulate`` stage their outputs (:func:`~pursuit_nlp.files.staged_folder`)
so that a failed or interrupted run leaves no partial file.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
import warnings
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from .console import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, print_error
from .constraints import TOL
from .exceptions import ResultError, ScenarioError, SolverWarning
from .files import staged_folder
from .loading import load_scenario, with_planner
from .results import RunResult, verify
from .scenario import Scenario
from .solver_options import check_solver_options

__all__ = ["OUTPUT_FILES", "check", "simulate", "solve", "validate"]

#: Every file ``solve`` may write into OUTDIR.
OUTPUT_FILES = (
    "result.json",
    "result.npz",
    "trajectories.png",
    "density.png",
    "control_effort.png",
    "objective.png",
    "animation.gif",
)

class _Interrupt:
    """SIGINT while CasADi runs a solver is caught by CasADi, which ends that solve with a
    failure status, and the planner would go on.  This handler remembers the interrupt, so
    that the progress callback (or the end of the solve) can raise it again."""

    def __init__(self) -> None:
        self.seen = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.seen = True
        raise KeyboardInterrupt

    def check(self) -> None:
        if self.seen:
            raise KeyboardInterrupt


@contextlib.contextmanager
def _sigint(handler: Any) -> Iterator[None]:
    """Install a SIGINT handler for the block (only possible in the main thread)."""
    try:
        old = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _count(k: int, what: str) -> str:
    return f"{k} {what}" + ("" if k == 1 else "s")


def _check_outdir(outdir: Path) -> str | None:
    """Why the outputs could not be written to ``outdir``, or None."""
    if outdir.exists() and not outdir.is_dir():
        return "exists and is not a folder"
    probe = outdir
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"cannot write in {probe} (permission denied)"
    return None


# ---------------------------------------------------------------------------
# validate


def _load_checked(path: str) -> Scenario | None:
    """The scenario, with its solver options probed; on bad input print the one-line error."""
    try:
        sc = load_scenario(path)
        check_solver_options(sc.planner)
    except ScenarioError as exc:
        print_error(exc.message, path, exc.path)
        return None
    return sc


def validate(args: argparse.Namespace) -> int:
    """``pursuit-nlp validate``."""
    sc = _load_checked(args.scenario)
    if sc is None:
        return EXIT_BAD_INPUT
    pl = sc.planner
    horizon = f", horizon {pl.horizon}" if pl.strategy == "receding" else ""
    cells = " x ".join(map(str, sc.grid.cells))
    size = ", ".join(
        _count(k, what)
        for k, what in ((sc.steps, "step"), (sc.n_pursuers, "pursuer"), (sc.n_targets, "target"))
    )
    print(
        f"ok: {args.scenario}: {sc.name}: {sc.dim}-D, {size}, grid {cells} ({sc.grid.rule}), "
        f"{pl.strategy}{horizon}, {pl.solver}"
    )
    return EXIT_OK


# ---------------------------------------------------------------------------
# solve


def _with_options(sc: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario with the command line's planner options, by the file's rules
    (:func:`~pursuit_nlp.loading.with_planner`); a ScenarioError names the option."""
    changes = {"strategy": args.strategy, "horizon": args.horizon, "solver": args.solver}
    try:
        return with_planner(sc, **changes)
    except ScenarioError as exc:
        field = exc.path.removeprefix("planner.")
        if changes.get(field) is not None and exc.path.startswith("planner."):
            raise ScenarioError(f"--{field}", exc.message) from None
        raise


def _run_solver(sc: Scenario, quiet: bool) -> tuple[RunResult, list[str]]:
    """Solve with a progress bar; returns the result and the warnings, summarised."""
    from tqdm import tqdm

    from .run import solve

    interrupt = _Interrupt()
    bar = tqdm(
        total=sc.steps,
        desc=f"planning {sc.name}",
        unit="step",
        file=sys.stderr,
        disable=quiet or not sys.stderr.isatty(),
        leave=False,
        dynamic_ncols=True,
    )

    def progress(done: int) -> None:
        interrupt.check()
        bar.update(done - bar.n)

    try:
        with _sigint(interrupt), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = solve(sc, progress=progress)
            interrupt.check()
    finally:
        bar.close()
    notes = []
    for w in caught:
        kind = "" if issubclass(w.category, SolverWarning) else f"{w.category.__name__}: "
        line = f"{kind}{' '.join(str(w.message).split())}"
        if line not in notes:
            notes.append(line)
    return result, notes


def _write_outputs(
    result: RunResult, sc: Scenario, outdir: Path, plots: bool, animate: bool
) -> tuple[list[str], float]:
    """Write every output, staged next to ``outdir`` and moved in at the end.

    Returns the names written and the seconds spent on the figures.
    """
    t_plots = 0.0
    with staged_folder(outdir, OUTPUT_FILES) as tmp:
        result.to_json(tmp / "result.json")
        result.to_npz(tmp / "result.npz")
        if plots:
            from .plots import save_figures

            t0 = time.perf_counter()
            save_figures(result, sc, tmp, animation=animate)
            t_plots = time.perf_counter() - t0
        names = sorted(p.name for p in tmp.iterdir())
    return names, t_plots


def solve(args: argparse.Namespace) -> int:
    """``pursuit-nlp solve``."""
    try:
        sc = _with_options(load_scenario(args.scenario), args)
    except ScenarioError as exc:
        print_error(exc.message, args.scenario, exc.path)
        return EXIT_BAD_INPUT
    outdir: Path = args.output if args.output is not None else Path("results") / sc.name
    problem = _check_outdir(outdir)
    if problem is not None:
        print_error(problem, outdir)
        return EXIT_BAD_INPUT
    try:
        result, notes = _run_solver(sc, args.quiet)
    except ScenarioError as exc:  # e.g. planner.options that CasADi rejects
        print_error(exc.message, args.scenario, exc.path)
        return EXIT_BAD_INPUT
    violations = verify(sc, result)
    feasible = max(violations.values()) <= TOL
    try:
        names, t_plots = _write_outputs(
            result, sc, outdir, plots=not args.no_plots, animate=args.animate
        )
    except OSError as exc:
        print_error(
            f"cannot write the outputs ({exc.strerror or exc}); nothing was written", outdir
        )
        return EXIT_BAD_INPUT
    if sc.dim != 2 and not args.no_plots:
        notes.append(f"the region is {sc.dim}-D: no trajectory, density or animation figures")
    for note in notes:
        print(f"warning: {note}", file=sys.stderr)
    if not feasible:
        worst = ", ".join(f"{k} {v:.2g}" for k, v in violations.items() if v > TOL)
        print(
            f"warning: the result violates constraints by more than {TOL:g}: {worst}",
            file=sys.stderr,
        )
    if not args.quiet:
        print(_summary(result, sc, violations, outdir, names, t_plots))
    return EXIT_OK if result.success and feasible else EXIT_FAILED


def _summary(
    result: RunResult,
    sc: Scenario,
    violations: dict[str, float],
    outdir: Path,
    names: list[str],
    t_plots: float,
) -> str:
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
        _count(k, what)
        for k, what in ((sc.n_pursuers, "pursuer"), (sc.n_targets, "target"), (sc.steps, "step"))
    )
    H = result.objective
    objective = f"total {result.objective_total:.6g} (per step {np.min(H):.4g} .. {np.max(H):.4g})"
    rows = [
        ("scenario", f"{result.scenario}: {size}"),
        ("planner", f"{result.strategy}{horizon}, {result.solver}"),
        ("objective", objective),
        ("statuses", statuses),
        ("feasibility", feas),
        ("time", times),
        ("output", f"{outdir}{os.sep}  ({', '.join(names)})"),
    ]
    return "\n".join(f"{k:<12} {v}" for k, v in rows)


# ---------------------------------------------------------------------------
# check


def _read_result(path: str) -> RunResult:
    if not Path(path).is_file():
        raise ResultError("no such file" if not Path(path).exists() else "is not a file")
    reader = RunResult.from_npz if path.endswith(".npz") else RunResult.from_json
    return reader(path)


def _shape_problems(result: RunResult, sc: Scenario) -> list[str]:
    T, n, d, m, r = sc.steps, sc.n_pursuers, sc.dynamics.state_dim, sc.dim, sc.dynamics.input_dim
    want = {
        "states": (T + 1, n, d),
        "positions": (T + 1, n, m),
        "controls": (T, n, r),
        "plan_controls": (T, n, r),
        "objective": (T,),
    }
    out = [
        f"{name} has shape {tuple(np.shape(getattr(result, name)))}, the scenario needs {shape}"
        for name, shape in want.items()
        if np.shape(getattr(result, name)) != shape
    ]
    out += [
        f"{name} has {len(getattr(result, name))} entries, the scenario has {T} steps"
        for name in ("status", "solver_status")
        if len(getattr(result, name)) != T
    ]
    return out


def _objective_error(result: RunResult, sc: Scenario) -> float:
    """Largest relative difference between the stored and the recomputed ``H_bar_t(p_t)``
    (eq. 8 node by node, not the factorised form the planner reports with)."""
    from .objective import coverage_value
    from .quadrature import integration_grid
    from .weights import coverage_weights

    quad = integration_grid(sc.region, sc.grid)
    W = coverage_weights(sc, quad)
    H = np.array([coverage_value(quad.nodes, W[t], result.positions[t], sc.lambdas, sc.f0s)
                  for t in range(1, sc.steps + 1)])
    if not np.all(np.isfinite(result.objective)):
        return float("inf")
    return float(np.max(np.abs(H - result.objective) / np.maximum(1.0, np.abs(H)), initial=0.0))


def check(args: argparse.Namespace) -> int:
    """``pursuit-nlp check``."""
    try:
        result = _read_result(args.result)
    except ResultError as exc:
        message = str(exc).removeprefix(f"{args.result}: ")
        print_error(message, args.result)
        return EXIT_BAD_INPUT
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        print_error(exc.message, args.scenario, exc.path)
        return EXIT_BAD_INPUT
    print(f"check {args.result} against {args.scenario} (tolerance {TOL:g})")
    if result.scenario != sc.name:
        print(
            f"note: the result is of scenario {result.scenario!r}, the file is {sc.name!r}",
            file=sys.stderr,
        )
    shapes = _shape_problems(result, sc)
    if shapes:
        for line in shapes:
            print(f"  shape        {line}")
        print_error(f"does not match the scenario: {shapes[0]}", args.result)
        return EXIT_FAILED
    with np.errstate(invalid="ignore", over="ignore"):
        values = verify(sc, result)
        values["objective"] = _objective_error(result, sc)
    for name, v in values.items():
        print(f"  {name:<17} {v:10.3g}   {'ok' if v <= TOL else 'VIOLATED'}")
    bad = {k: v for k, v in values.items() if not v <= TOL}
    if not result.success:
        print(
            f"note: steps {result.failed_steps} did not converge (the check is of feasibility)",
            file=sys.stderr,
        )
    if bad:
        listed = ", ".join(f"{k} {v:.3g}" for k, v in bad.items())
        print_error(f"violated (tolerance {TOL:g}): {listed}", args.result)
        return EXIT_FAILED
    print("ok: every constraint holds and the objective matches")
    return EXIT_OK


# ---------------------------------------------------------------------------
# simulate


def simulate(args: argparse.Namespace) -> int:
    """``pursuit-nlp simulate``."""
    from tqdm import tqdm

    from .campaign import campaign_metrics, run_campaign, write_campaign

    sc = _load_checked(args.scenario)
    if sc is None:
        return EXIT_BAD_INPUT
    if args.seed is not None and args.seed < 0:
        print_error(f"--seed: must be at least 0, not {args.seed}")
        return EXIT_BAD_INPUT
    if args.dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            print_error("--dask: dask.distributed is not installed (pip install 'pursuit-nlp[dask]')")
            return EXIT_BAD_INPUT
    outdir: Path = (args.output if args.output is not None
                    else Path("results") / sc.name / f"simulate-{args.mode}")
    problem = _check_outdir(outdir)
    if problem is not None:
        print_error(problem, outdir)
        return EXIT_BAD_INPUT
    modes = ("open", "closed") if args.mode == "both" else (args.mode,)
    campaigns = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SolverWarning)
        for mode in modes:
            bar = tqdm(total=args.runs, desc=f"{mode} loop", unit="episode", file=sys.stderr,
                       disable=args.quiet or not sys.stderr.isatty(), leave=False,
                       dynamic_ncols=True)
            def advance(done: int, bar: Any = bar) -> None:
                bar.update(done - bar.n)

            try:
                campaigns.append(run_campaign(
                    sc, args.runs, mode, seed=args.seed, workers=args.workers, dask=args.dask,
                    progress=advance))
            except OSError as exc:  # e.g. a Dask scheduler that cannot be reached
                print_error(f"cannot run the campaign ({' '.join(str(exc).split())[:200]}); "
                             "nothing was written", args.dask or "")
                return EXIT_BAD_INPUT
            finally:
                bar.close()
    try:
        write_campaign(outdir, campaigns, plots=not args.no_plots)
    except OSError as exc:
        print_error(f"cannot write the outputs ({exc.strerror or exc}); nothing was written", outdir)
        return EXIT_BAD_INPUT
    metrics = [campaign_metrics(c) for c in campaigns]
    if not args.quiet:
        for m in metrics:
            lo, hi = m["detected_fraction_ci95"]
            print(f"{m['mode']:>6} loop: {m['runs']} runs, detected {m['detected_fraction_mean']:.3f} "
                  f"[{lo:.3f}, {hi:.3f}] of target-steps, tracking error "
                  f"{m['tracking_error_mean']:.3f}, {m['episodes_per_second']:.2f} episodes/s")
        print(f"outputs in {outdir}")
    failed = sum(m["solves_not_converged"] for m in metrics)
    return EXIT_OK if failed == 0 else EXIT_FAILED

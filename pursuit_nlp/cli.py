"""The ``pursuit-nlp`` command line: ``solve``, ``validate``, ``check`` and ``simulate`` (SPEC section 3).

Exit status: 0 solved (or valid, or the check passed); 1 finished but some solve did
not converge (the result is still written), or a check found a violation; 2 bad input
(bad scenario, missing file, bad option) with one line ``error: <file>: <field>: <what>``
on stderr and nothing written; 130 interrupted, nothing written.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import sys
import tempfile
import time
import warnings
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import Any, NoReturn

import numpy as np

from .constraints import TOL
from .exceptions import ResultError, ScenarioError, SolverWarning
from .planner import check_solver_options
from .results import RunResult, verify
from .scenario import SOLVERS, STRATEGIES, Scenario, load_scenario

__all__ = ["OUTPUT_FILES", "build_parser", "main"]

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

#: Exit statuses: solved; not converged (or a check failed); bad input; interrupted.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

_DESCRIPTION = """\
Plan trajectories for a fleet of UAV pursuers with range sensors that cover a region
and track targets that move stochastically (CasADi/IPOPT), then the least-effort
controls that fly them.

quick start:
  pursuit-nlp validate scenarios/paper_fig4.yaml     check a scenario file
  pursuit-nlp solve scenarios/paper_fig4.yaml        plan; results in results/paper-fig4/
  pursuit-nlp check results/paper-fig4/result.json scenarios/paper_fig4.yaml

The scenario format is described in docs/scenario.md.  Run 'pursuit-nlp solve --help'
for the options of a command."""

_EPILOG = """\
exit status:
  0    solved (validate: the scenario is valid; check: every constraint holds)
  1    finished, but some solve did not converge (the result is still written;
       its 'failed_steps' say which); check: some constraint is violated
  2    bad input: bad scenario, missing file, bad option (one line on stderr,
       nothing written)
  130  interrupted (nothing written)"""

_SOLVE_EPILOG = """\
outputs (in OUTDIR, default results/<scenario name>):
  result.json          positions, states, controls, objective, statuses, timings
  result.npz           the same arrays for NumPy (RunResult.from_npz)
  trajectories.png     pursuer paths and targets at four times (paper Fig. 4)
  density.png          aggregate target density under the fleet at the last step (Fig. 3)
  control_effort.png   2-norm of each pursuer's controls, and |u| per step (Fig. 8)
  objective.png        expected coverage per step
  animation.gif        with --animate: the density under the moving fleet
Files are written into a temporary folder next to OUTDIR and moved in at the end:
a failed or interrupted run leaves no partial file.  Files of these names left
by an earlier run that this run does not make are removed.

examples:
  pursuit-nlp solve scenarios/paper_fig4.yaml -o out/fig4 --animate
  pursuit-nlp solve scenarios/paper_fig4.yaml --strategy receding --horizon 5
  pursuit-nlp solve scenarios/paper_fig4.yaml --solver sqpmethod --no-plots --quiet"""


_SIMULATE_EPILOG = """\
outputs (in OUTDIR, default results/<scenario name>/simulate-<mode>):
  metrics.json             mode, runs, detected_fraction_mean, detected_fraction_ci95,
                           episodes_per_second, tracking error, time to first detection
  episodes/<mode>_NNNN.csv one row per step and target: truth, belief mean, detections
  detected_fraction.png    share of targets detected per step with a 95 % band
  tracking_error.png       distance of the belief mean to the target per step
  first_detection.png      histogram of the step of each target's first detection
Written atomically, like 'solve'.  Exit status 1 when some solve did not converge.

examples:
  pursuit-nlp simulate scenarios/paper_fig4.yaml --runs 200 --mode both --workers 2
  pursuit-nlp simulate scenarios/paper_fig4.yaml --runs 1000 --dask tcp://scheduler:8786"""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        _print_error(f"{message} (see '{self.prog} --help')")
        raise SystemExit(EXIT_BAD_INPUT)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pursuit-nlp``."""
    from . import __version__

    fmt = argparse.RawDescriptionHelpFormatter
    parser = _Parser(
        prog="pursuit-nlp", description=_DESCRIPTION, epilog=_EPILOG, formatter_class=fmt
    )
    parser.add_argument("--version", action="version", version=f"pursuit-nlp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")

    p = sub.add_parser(
        "solve",
        help="plan a scenario and write the result and figures",
        description="Plan the pursuers' trajectories (P1) and controls (P2) for a scenario,\n"
        "write result.json, result.npz and figures, and print a summary.",
        epilog=_SOLVE_EPILOG,
        formatter_class=fmt,
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file")
    p.add_argument(
        "-o",
        "--output",
        metavar="OUTDIR",
        type=Path,
        help="folder for the outputs (default: results/<scenario name>)",
    )
    p.add_argument(
        "--strategy",
        choices=STRATEGIES,
        help="greedy: one step at a time (the paper); receding: look ahead --horizon steps, "
        "apply one; full: one problem over all steps (default: the scenario's planner.strategy)",
    )
    p.add_argument(
        "--horizon",
        metavar="H",
        type=_positive_int,
        help="look-ahead steps of the receding strategy, 1 <= H <= steps",
    )
    p.add_argument(
        "--solver", choices=SOLVERS, help="NLP solver (default: the scenario's planner.solver)"
    )
    p.add_argument("--no-plots", action="store_true", help="write result.json and result.npz only")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(run=_solve)

    p = sub.add_parser(
        "validate",
        help="check a scenario file and describe it",
        description="Read and validate a scenario file: exit 0 when it is valid, else 2\n"
        "with one line naming the field that is wrong.",
        formatter_class=fmt,
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file")
    p.set_defaults(run=_validate)

    p = sub.add_parser(
        "check",
        help="re-verify a result against its scenario",
        description="Re-check a result (result.json or result.npz) against its scenario,\n"
        "independently of the planner: dynamics, input bounds, region, collisions,\n"
        f"P2's controls and the objective.  Exit 0 when every violation is at most {TOL:g},\n"
        "else 1 with what is violated (2 when a file cannot be read).",
        formatter_class=fmt,
    )
    p.add_argument(
        "result", metavar="RESULT.json", help="a result.json (or result.npz) written by solve"
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file it was solved from")
    p.set_defaults(run=_check)

    p = sub.add_parser(
        "simulate",
        help="run a Monte Carlo campaign of open- or closed-loop tracking episodes",
        description="Run N seeded episodes: open loop (the plan of 'solve', from the priors) or\n"
        "closed loop (replanned every step from Bayes beliefs updated with detections and\n"
        "missed detections), and write metrics.json, one CSV per episode and figures.",
        epilog=_SIMULATE_EPILOG,
        formatter_class=fmt,
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file")
    p.add_argument("--runs", type=_positive_int, default=100, metavar="N",
                   help="number of episodes (default 100)")
    p.add_argument("--mode", choices=("open", "closed", "both"), default="closed",
                   help="open: the open-loop plan; closed: replan from the beliefs; both: the two "
                   "on the same seeds, with their paired difference (default closed)")
    p.add_argument("--workers", type=_positive_int, default=1, metavar="K",
                   help="local worker processes (default 1)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on an existing dask.distributed cluster (scheduler address)")
    p.add_argument("--seed", type=int, default=None,
                   help="campaign seed (default: the scenario's seed)")
    p.add_argument("-o", "--output", metavar="OUTDIR", type=Path,
                   help="folder for the outputs (default: results/<scenario name>/simulate-<mode>)")
    p.add_argument("--no-plots", action="store_true", help="write metrics.json and the CSVs only")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(run=_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.error("a command is required: solve, validate, check or simulate")
    try:
        return int(args.run(args))
    except KeyboardInterrupt:
        _print_error("interrupted; nothing was written")
        return EXIT_INTERRUPTED


# ---------------------------------------------------------------------------
# helpers


def _print_error(message: str, file: str | os.PathLike[str] | None = None, path: str = "") -> None:
    """One line on stderr: ``error: <file>: <path>: <message>`` (empty parts left out)."""
    parts = [os.fspath(file)] if file is not None else []
    parts += [path] if path else []
    line = ": ".join([*parts, message])
    print("error: " + " ".join(line.split()), file=sys.stderr)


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
        check_solver_options(sc)
    except ScenarioError as exc:
        _print_error(exc.message, path, exc.path)
        return None
    return sc


def _validate(args: argparse.Namespace) -> int:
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
    """The scenario with the command line's planner options; ScenarioError names the option."""
    given = {"strategy": args.strategy, "horizon": args.horizon, "solver": args.solver}
    changes = {k: v for k, v in given.items() if v is not None}
    if args.strategy == "greedy" and args.horizon is None:
        changes["horizon"] = 1
    try:
        sc = sc.with_planner(**changes) if changes else sc
    except ScenarioError as exc:
        field = exc.path.removeprefix("planner.")
        if field in changes and exc.path.startswith("planner."):
            raise ScenarioError(f"--{field}", exc.message) from None
        raise
    if args.horizon is not None and sc.planner.strategy != "receding":
        raise ScenarioError(
            "--horizon",
            f"is used by the receding strategy only (this run is "
            f"{sc.planner.strategy}); add --strategy receding",
        )
    return sc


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
    """Write every output into a temporary folder next to ``outdir``, then move them in.

    Returns the names written and the seconds spent on the figures.
    """
    created = []  # folders made here, removed again if the run fails before the end
    parent = outdir.parent
    for d in reversed([parent, *parent.parents]):
        if not d.exists():
            d.mkdir()
            created.append(d)
    tmp = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.", suffix=".tmp", dir=parent))
    t_plots = 0.0
    try:
        result.to_json(tmp / "result.json")
        result.to_npz(tmp / "result.npz")
        if plots:
            from .plots import save_figures

            t0 = time.perf_counter()
            save_figures(result, sc, tmp, animation=animate)
            t_plots = time.perf_counter() - t0
        names = sorted(p.name for p in tmp.iterdir())
        umask = os.umask(0)
        os.umask(umask)
        for name in names:
            os.chmod(tmp / name, 0o666 & ~umask)
        _commit(tmp, outdir, names, umask)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    return names, t_plots


def _commit(tmp: Path, outdir: Path, names: list[str], umask: int) -> None:
    """Move the finished files into ``outdir``, Ctrl-C ignored for the moment it takes."""
    with _sigint(signal.SIG_IGN):
        if not outdir.exists():
            os.chmod(tmp, 0o777 & ~umask)
            os.rename(tmp, outdir)  # one atomic step
        else:
            for name in names:
                os.replace(tmp / name, outdir / name)
            for stale in set(OUTPUT_FILES) - set(names):
                (outdir / stale).unlink(missing_ok=True)
            tmp.rmdir()


def _solve(args: argparse.Namespace) -> int:
    try:
        sc = _with_options(load_scenario(args.scenario), args)
    except ScenarioError as exc:
        _print_error(exc.message, args.scenario, exc.path)
        return EXIT_BAD_INPUT
    outdir: Path = args.output if args.output is not None else Path("results") / sc.name
    problem = _check_outdir(outdir)
    if problem is not None:
        _print_error(problem, outdir)
        return EXIT_BAD_INPUT
    try:
        result, notes = _run_solver(sc, args.quiet)
    except ScenarioError as exc:  # e.g. planner.options that CasADi rejects
        _print_error(exc.message, args.scenario, exc.path)
        return EXIT_BAD_INPUT
    violations = verify(sc, result)
    feasible = max(violations.values()) <= TOL
    try:
        names, t_plots = _write_outputs(
            result, sc, outdir, plots=not args.no_plots, animate=args.animate
        )
    except OSError as exc:
        _print_error(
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
    """Largest relative difference between the stored and the recomputed ``H_bar_t(p_t)``."""
    from .objective import coverage_value
    from .quadrature import coverage_weights, integration_grid

    quad = integration_grid(sc.region, sc.grid)
    W = coverage_weights(sc, quad)
    nodes = quad.nodes
    H = np.array(
        [
            coverage_value(nodes, W[t], result.positions[t], sc.lambdas, sc.f0s)
            for t in range(1, sc.steps + 1)
        ]
    )
    err = np.abs(H - result.objective) / np.maximum(1.0, np.abs(H))
    return (
        float(np.max(err, initial=0.0)) if np.all(np.isfinite(result.objective)) else float("inf")
    )


def _check(args: argparse.Namespace) -> int:
    try:
        result = _read_result(args.result)
    except ResultError as exc:
        message = str(exc).removeprefix(f"{args.result}: ")
        _print_error(message, args.result)
        return EXIT_BAD_INPUT
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        _print_error(exc.message, args.scenario, exc.path)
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
        _print_error(f"does not match the scenario: {shapes[0]}", args.result)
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
        _print_error(f"violated (tolerance {TOL:g}): {listed}", args.result)
        return EXIT_FAILED
    print("ok: every constraint holds and the objective matches")
    return EXIT_OK


# ---------------------------------------------------------------------------
# simulate


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .campaign import campaign_metrics, run_campaign, write_campaign

    sc = _load_checked(args.scenario)
    if sc is None:
        return EXIT_BAD_INPUT
    if args.seed is not None and args.seed < 0:
        _print_error(f"--seed: must be at least 0, not {args.seed}")
        return EXIT_BAD_INPUT
    if args.dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            _print_error("--dask: dask.distributed is not installed (pip install 'pursuit-nlp[dask]')")
            return EXIT_BAD_INPUT
    outdir: Path = (args.output if args.output is not None
                    else Path("results") / sc.name / f"simulate-{args.mode}")
    problem = _check_outdir(outdir)
    if problem is not None:
        _print_error(problem, outdir)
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
                _print_error(f"cannot run the campaign ({' '.join(str(exc).split())[:200]}); "
                             "nothing was written", args.dask or "")
                return EXIT_BAD_INPUT
            finally:
                bar.close()
    try:
        write_campaign(outdir, campaigns, plots=not args.no_plots)
    except OSError as exc:
        _print_error(f"cannot write the outputs ({exc.strerror or exc}); nothing was written", outdir)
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

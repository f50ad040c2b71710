"""The commands of ``pursuit-nlp``: what each does between reading its input and its exit status.

Each command turns bad input into one line on stderr and exit status 2 before anything is
written; ``solve`` and ``simulate`` stage their outputs (:func:`~pursuit_nlp.files.staged_folder`)
so that a failed or interrupted run leaves no partial file.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .console import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, deferred, print_error, raise_pending
from .constraints import TOL
from .exceptions import ResultError, ScenarioError, SolverWarning
from .files import staged_folder
from .loading import load_scenario, with_planner
from .planner import build
from .results import RunResult, objective_error, read_result, shape_problems, verify
from .scenario import Scenario
from .summary import count, solve_summary

__all__ = ["OUTPUT_FILES", "check", "check_outdir", "examples", "load_checked", "solve", "validate"]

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


def check_outdir(outdir: Path) -> str | None:
    """Why the outputs could not be written to ``outdir``, or None."""
    try:
        if outdir.exists() and not outdir.is_dir():
            return "exists and is not a folder"
        probe = outdir
        while not probe.exists():
            probe = probe.parent
    except OSError as exc:  # a folder on the way that may not be searched
        return f"cannot reach it ({exc.strerror or exc})"
    if not probe.is_dir():
        return f"{probe} is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"cannot write in {probe} (permission denied)"
    return None


# ---------------------------------------------------------------------------
# validate


def load_checked(path: str) -> Scenario | None:
    """The scenario, with its solver options probed; on bad input print the one-line error."""
    try:
        sc = load_scenario(path)
        build(sc)  # what solve builds: CasADi refuses a bad option here
    except ScenarioError as exc:
        print_error(exc.message, path, exc.path)
        return None
    return sc


def validate(args: argparse.Namespace) -> int:
    """``pursuit-nlp validate``."""
    sc = load_checked(args.scenario)
    if sc is None:
        return EXIT_BAD_INPUT
    pl = sc.planner
    horizon = f", horizon {pl.horizon}" if pl.strategy == "receding" else ""
    cells = " x ".join(map(str, sc.grid.cells))
    size = ", ".join(
        count(k, what)
        for k, what in (
            (sc.steps, "step"),
            (sc.n_pursuers, "pursuer"),
            (sc.n_targets, "target"),
            *(((len(sc.maps), "prior map"),) if sc.maps else ()),
        )
    )
    print(
        f"ok: {args.scenario}: {sc.name}: {sc.dim}-D, {size}, grid {cells} ({sc.grid.rule}), "
        f"{pl.strategy}{horizon}, {pl.solver}"
    )
    return EXIT_OK


# ---------------------------------------------------------------------------
# solve


def _overwrites_input(outdir: Path, scenario: str) -> str | None:
    """Why writing into ``outdir`` would overwrite the scenario file itself, or None."""
    for name in OUTPUT_FILES:
        with contextlib.suppress(OSError):
            if (outdir / name).exists() and os.path.samefile(outdir / name, scenario):
                return f"{name} there is the scenario file itself; choose another folder with -o"
    return None


def _with_options(sc: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario with the command line's planner options, by the file's rules
    (:func:`~pursuit_nlp.loading.with_planner`); a ScenarioError names the option."""
    if args.strategy == "receding" and args.horizon is None and sc.planner.strategy != "receding":
        raise ScenarioError(
            "--horizon", "is required with --strategy receding (how many steps to look ahead)"
        )
    changes = {"strategy": args.strategy, "horizon": args.horizon, "solver": args.solver}
    try:
        return with_planner(sc, **changes)
    except ScenarioError as exc:
        field = exc.path.removeprefix("planner.")
        if changes.get(field) is not None and exc.path.startswith("planner."):
            raise ScenarioError(f"--{field}", exc.message) from None
        raise


def _run_solver(sc: Scenario, quiet: bool, verbose: bool) -> tuple[RunResult, list[str]]:
    """Solve with a progress bar; returns the result and the warnings, summarised."""
    from tqdm import tqdm

    from .run import solve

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
        raise_pending()  # a signal a solver swallowed
        bar.update(done - bar.n)

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = solve(sc, progress=progress, verbose=verbose)
            raise_pending()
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
            with deferred():  # a signal stops the run after the figure being drawn
                save_figures(
                    result, sc, tmp, animation=animate, on_figure=lambda _: raise_pending()
                )
            t_plots = time.perf_counter() - t0
        names = sorted(p.name for p in tmp.iterdir())
    return names, t_plots


def solve(args: argparse.Namespace) -> int:
    """``pursuit-nlp solve``."""
    if args.animate and args.no_plots:
        print_error("--animate: makes a figure, so it cannot go with --no-plots")
        return EXIT_BAD_INPUT
    try:
        sc = _with_options(load_scenario(args.scenario), args)
    except ScenarioError as exc:
        print_error(exc.message, args.scenario, exc.path)
        return EXIT_BAD_INPUT
    outdir: Path = args.output if args.output is not None else Path("results") / sc.name
    problem = check_outdir(outdir) or _overwrites_input(outdir, args.scenario)
    if problem is not None:
        print_error(problem, outdir)
        return EXIT_BAD_INPUT
    try:
        result, notes = _run_solver(sc, args.quiet, args.verbose)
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
        print(solve_summary(result, sc, violations, outdir, names, t_plots))
    return EXIT_OK if result.success and feasible else EXIT_FAILED


# ---------------------------------------------------------------------------
# check


def check(args: argparse.Namespace) -> int:
    """``pursuit-nlp check``."""
    try:
        result = read_result(args.result)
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
    shapes = shape_problems(sc, result)
    if shapes:
        for line in shapes:
            print(f"  shape        {line}")
        print_error(f"does not match the scenario: {shapes[0]}", args.result)
        return EXIT_FAILED
    with np.errstate(invalid="ignore", over="ignore"):
        values = verify(sc, result)
        values["objective"] = objective_error(sc, result)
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


def examples(args: argparse.Namespace) -> int:
    """``pursuit-nlp examples``."""
    from .examples import copy_examples
    from .examples import examples as shipped

    if args.folder is None:
        for name, description in shipped().items():
            print(f"{name:<22} {description}")
        return EXIT_OK
    try:
        written = copy_examples(args.folder)
    except OSError as exc:
        print_error(f"{exc.strerror or exc}; nothing was copied", exc.filename or args.folder)
        return EXIT_BAD_INPUT
    for path in written:
        print(f"wrote {path}")
    return EXIT_OK

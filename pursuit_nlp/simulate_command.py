"""``pursuit-nlp simulate``: a campaign of seeded tracking episodes, from the command line."""

from __future__ import annotations

import argparse
import os
import re
import sys
import warnings
from pathlib import Path
from typing import Any

from .campaign import max_runs, run_campaign
from .campaign_files import write_campaign
from .commands import check_outdir, load_checked
from .console import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, print_error
from .exceptions import ScenarioError, SolverWarning
from .metrics import campaign_metrics, paired_difference
from .scenario import Scenario
from .summary import simulate_summary
from .targets import map_target_counts

__all__ = ["simulate"]

#: A Dask scheduler address: ``tcp://host:8786``, ``host:8786`` (or another protocol).
_ADDRESS = re.compile(r"^(?:[a-z][a-z0-9+.-]*://)?[^\s:/]+:\d{1,5}$")
#: What ``simulate`` writes into ``OUTDIR/episodes``.
_EPISODE = re.compile(r"^(?:open|closed)_\d{4,}\.csv$")


def _flag_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with the command line's flags (before the scenario is read), or None."""
    if args.dask is not None:
        if not _ADDRESS.match(args.dask):
            return f"--dask: {args.dask!r} is not a scheduler address (such as tcp://host:8786)"
        if args.workers != 1:
            return "--workers: not used with --dask (the cluster's workers run the episodes)"
        try:
            import distributed  # noqa: F401
        except ImportError:
            return "--dask: dask.distributed is not installed (pip install 'pursuit-nlp[dask]')"
    cpus = os.cpu_count() or 1
    if args.workers > cpus:
        return f"--workers: at most {cpus} (the CPUs of this machine), not {args.workers}"
    if args.seed is not None and args.seed < 0:
        return f"--seed: must be at least 0, not {args.seed}"
    return None


def _foreign_episodes(outdir: Path) -> str | None:
    """Why ``outdir/episodes`` may not be replaced (it holds files simulate did not write)."""
    folder = outdir / "episodes"
    if not folder.is_dir():
        return None
    foreign = [p.name for p in folder.iterdir() if not _EPISODE.match(p.name)]
    if foreign:
        return f"{folder} holds files simulate did not write ({foreign[0]}, ...); choose another folder"
    return None


def _simulate_input(args: argparse.Namespace) -> tuple[Scenario, Path] | None:
    """The scenario and output folder of ``simulate``, or None after a one-line error."""
    flags = _flag_problem(args)
    if flags is not None:
        print_error(flags)
        return None
    sc = load_checked(args.scenario)
    if sc is None:
        return None
    try:
        map_target_counts(sc)  # an episode draws each map's expected number of targets
    except ScenarioError as exc:
        print_error(exc.message, args.scenario, exc.path)
        return None
    if args.runs > max_runs(sc):
        print_error(
            f"--runs: at most {max_runs(sc):,} for this scenario (the episodes are kept in "
            f"memory until the metrics are written), not {args.runs:,}"
        )
        return None
    default = Path("results") / sc.name / f"simulate-{args.mode}"
    outdir: Path = args.output if args.output is not None else default
    problem = check_outdir(outdir) or _foreign_episodes(outdir)
    if problem is not None:
        print_error(problem, outdir)
        return None
    return sc, outdir


def _campaigns(sc: Scenario, args: argparse.Namespace) -> list[Any]:
    """Run the campaign of each mode asked for, with a progress bar each."""
    from tqdm import tqdm

    # no monitor thread: with none, the campaign's workers can be forked (quick to start)
    tqdm.monitor_interval = 0
    modes = ("open", "closed") if args.mode == "both" else (args.mode,)
    campaigns = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SolverWarning)
        for mode in modes:
            shown = not args.quiet and sys.stderr.isatty()
            bar = tqdm(
                total=args.runs,
                desc=f"{mode} loop",
                unit="episode",
                file=sys.stderr,
                disable=not shown,
                leave=False,
                dynamic_ncols=True,
            )
            try:
                campaigns.append(
                    run_campaign(
                        sc,
                        args.runs,
                        mode,
                        seed=args.seed,
                        workers=args.workers,
                        dask=args.dask,
                        progress=lambda done, bar=bar: bar.update(done - bar.n),
                    )
                )
            finally:
                bar.close()
    return campaigns


def simulate(args: argparse.Namespace) -> int:
    """``pursuit-nlp simulate``."""
    given = _simulate_input(args)
    if given is None:
        return EXIT_BAD_INPUT
    sc, outdir = given
    try:
        campaigns = _campaigns(sc, args)
    except OSError as exc:  # e.g. a Dask scheduler that cannot be reached
        reason = " ".join(str(exc).split())[:200]
        print_error(f"cannot run the campaign ({reason}); nothing was written", args.dask or "")
        return EXIT_BAD_INPUT
    try:
        write_campaign(outdir, campaigns, plots=not args.no_plots)
    except OSError as exc:
        print_error(
            f"cannot write the outputs ({exc.strerror or exc}); nothing was written", outdir
        )
        return EXIT_BAD_INPUT
    metrics = [campaign_metrics(c) for c in campaigns]
    if not args.quiet:
        by = {c.mode: c for c in campaigns}
        paired = paired_difference(by["closed"], by["open"]) if len(by) == 2 else None
        print(simulate_summary(metrics, outdir, paired))
    failed = sum(m["solves_not_converged"] for m in metrics)
    return EXIT_OK if failed == 0 else EXIT_FAILED

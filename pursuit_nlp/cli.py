"""The ``pursuit-nlp`` command line: ``solve``, ``validate``, ``check`` and ``simulate``.

Exit status: 0 solved (or valid, or the check passed); 1 finished but some solve did
not converge (the result is still written), or a check found a violation; 2 bad input
(bad scenario, missing file, bad option) with one line ``error: <file>: <field>: <what>``
on stderr and nothing written; 130 interrupted, nothing written.

This module holds the parser only and imports the method when a command runs
(:mod:`pursuit_nlp.commands`), so that ``--help`` and ``--version`` answer at once.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from .console import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    exit_status,
    pending,
    print_error,
    signals_stop,
)

__all__ = ["build_parser", "main"]

#: The module that runs each command.
_COMMANDS = {
    "solve": "commands",
    "validate": "commands",
    "check": "commands",
    "examples": "commands",
    "simulate": "simulate_command",
}

_DESCRIPTION = """\
Plan trajectories for a fleet of UAV pursuers with range sensors that cover a region
and track targets that move stochastically (CasADi/IPOPT), then the least-effort
controls that fly them.

quick start:
  pursuit-nlp examples                               the shipped scenarios
  pursuit-nlp validate paper_fig4                    check a scenario (a file, or a shipped name)
  pursuit-nlp solve paper_fig4                       plan; results in results/paper-fig4/
  pursuit-nlp check results/paper-fig4/result.json paper_fig4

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
        print_error(f"{message} (see '{self.prog} --help')")
        raise SystemExit(EXIT_BAD_INPUT)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {text!r}")
    return value


_FMT = argparse.RawDescriptionHelpFormatter


def _add_solve(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from .scenario import SOLVERS, STRATEGIES

    p = sub.add_parser(
        "solve",
        help="plan a scenario and write the result and figures",
        description="Plan the pursuers' trajectories (P1) and controls (P2) for a scenario,\n"
        "write result.json, result.npz and figures, and print a summary.",
        epilog=_SOLVE_EPILOG,
        formatter_class=_FMT,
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
        help="greedy: one step at a time (the paper); receding: look ahead --horizon "
        "steps, apply one; full: one problem over all steps (default: the scenario's "
        "planner.strategy)",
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
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="show the NLP solver's own log (its iterations) on standard output",
    )
    p.set_defaults(run="solve")


def _add_validate_and_check(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from .constraints import TOL

    p = sub.add_parser(
        "validate",
        help="check a scenario file and describe it",
        description="Read and validate a scenario file: exit 0 when it is valid, else 2\n"
        "with one line naming the field that is wrong.",
        formatter_class=_FMT,
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file")
    p.set_defaults(run="validate")
    p = sub.add_parser(
        "check",
        help="re-verify a result against its scenario",
        description="Re-check a result (result.json or result.npz) against its scenario,\n"
        "independently of the planner: dynamics, input bounds, region, collisions,\n"
        f"P2's controls and the objective.  Exit 0 when every violation is at most {TOL:g},\n"
        "else 1 with what is violated (2 when a file cannot be read).",
        formatter_class=_FMT,
    )
    p.add_argument(
        "result", metavar="RESULT.json", help="a result.json (or result.npz) written by solve"
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file it was solved from")
    p.set_defaults(run="check")


def _add_simulate(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "simulate",
        help="run a Monte Carlo campaign of open- or closed-loop tracking episodes",
        description="Run N seeded episodes: open loop (the plan of 'solve', from the priors) or\n"
        "closed loop (replanned every step from Bayes beliefs updated with detections and\n"
        "missed detections), and write metrics.json, one CSV per episode and figures.",
        epilog=_SIMULATE_EPILOG,
        formatter_class=_FMT,
    )
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file")
    p.add_argument(
        "--runs",
        type=_positive_int,
        default=100,
        metavar="N",
        help="number of episodes (default 100)",
    )
    p.add_argument(
        "--mode",
        choices=("open", "closed", "both"),
        default="closed",
        help="open: the open-loop plan; closed: replan from the beliefs; both: the two "
        "on the same seeds, with their paired difference (default closed)",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        metavar="K",
        help="local worker processes (default 1)",
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on an existing dask.distributed cluster (scheduler address)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="campaign seed (default: the scenario's seed)"
    )
    p.add_argument(
        "-o",
        "--output",
        metavar="OUTDIR",
        type=Path,
        help="folder for the outputs (default: results/<scenario name>/simulate-<mode>)",
    )
    p.add_argument("--no-plots", action="store_true", help="write metrics.json and the CSVs only")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(run="simulate")


def _add_examples(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "examples",
        help="list the shipped scenarios, or copy them into a folder",
        description="List the scenarios shipped with pursuit-nlp (usable by name anywhere:\n"
        "'pursuit-nlp solve paper_fig4'), or with a folder, copy them there to edit.",
        formatter_class=_FMT,
    )
    p.add_argument(
        "folder",
        metavar="DIR",
        nargs="?",
        type=Path,
        help="copy the shipped scenarios into this folder (no file is overwritten)",
    )
    p.set_defaults(run="examples")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pursuit-nlp``."""
    from ._version import describe_versions

    parser = _Parser(
        prog="pursuit-nlp", description=_DESCRIPTION, epilog=_EPILOG, formatter_class=_FMT
    )
    parser.add_argument("--version", action="version", version=describe_versions())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    _add_solve(sub)
    _add_validate_and_check(sub)
    _add_simulate(sub)
    _add_examples(sub)
    return parser


def _interrupted(name: str, status: int, final: bool) -> int:
    """Say that a signal stopped the run; the process's own command line then ends at once.

    The run has unwound (staged outputs removed, workers stopped).  A solve cut short can
    leave CasADi objects whose destruction at interpreter exit prints through Python without
    holding the GIL, which aborts the process (rc -6) after the clean stop was reported.
    So the exit handlers run (multiprocessing releases its semaphores there) and the
    process ends without tearing the modules down, which has nothing left to do.
    """
    print_error(f"interrupted ({name}); nothing was written")
    if not final:
        return status
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Signals stop it cleanly from here on (:func:`~pursuit_nlp.console.signals_stop`): the
    method is imported only now, inside the handlers.
    """
    # file names that are not UTF-8 are printed escaped, not refused
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    try:
        with signals_stop(final=argv is None):
            parser = build_parser()
            args = parser.parse_args(argv)
            if args.command is None:
                parser.error("a command is required: solve, validate, check, simulate or examples")
            from .examples import scenario_path

            if getattr(args, "scenario", None) is not None:
                args.scenario = str(scenario_path(args.scenario))
            home = importlib.import_module(f".{_COMMANDS[args.run]}", __package__)
            return int(getattr(home, args.run)(args))
    except BrokenPipeError:  # the reader of standard output went away (| head, say)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # nothing more to flush at exit
        return 128 + signal.SIGPIPE
    except KeyboardInterrupt as exc:
        name = getattr(exc, "args", ("SIGINT",))[0] if getattr(exc, "signum", None) else "SIGINT"
        return _interrupted(name, exit_status(exc), argv is None)
    except Exception as exc:  # a bug: one line, and the traceback on request
        interrupt = pending()
        if interrupt is not None:  # a library turned the signal into an error of its own
            return _interrupted(interrupt.args[0], exit_status(interrupt), argv is None)
        if os.environ.get("PURSUIT_NLP_TRACEBACK"):
            raise
        reason = " ".join(str(exc).split())[:200]
        print_error(
            f"internal error ({type(exc).__name__}: {reason}); nothing was written. "
            "Please report it; PURSUIT_NLP_TRACEBACK=1 shows where it happened"
        )
        return EXIT_INTERNAL

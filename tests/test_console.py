"""Signals stop every command cleanly: one line, exit status 128 + signal, nothing written,
no staging folder left, no worker left running (console.py, files.py, campaign.py).

The signals are sent from the moment the command's handlers are installed (the first
thing ``main`` does) at random moments of its run: the imports of the method, the
weights, the NLP's build, the solves, P2, the figures and the staging of the outputs.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from factories import SCENARIOS

from pursuit_nlp.console import SIGNALS

#: A run long enough to be stopped at any phase: imports, weights, build, solve, P2, figures.
SOLVE = [
    sys.executable,
    "-m",
    "pursuit_nlp",
    "solve",
    str(SCENARIOS / "paper_table1.yaml"),
    "--strategy",
    "full",
    "-q",
]
#: A campaign that runs for several seconds on 2 workers (40 episodes were over within 2 s,
#: a few tenths after the workers test's signal: the run could finish before it).
SIMULATE = [
    sys.executable,
    "-m",
    "pursuit_nlp",
    "simulate",
    str(SCENARIOS / "paper_fig4_tracking.yaml"),
    "--runs",
    "400",
    "--workers",
    str(min(2, os.cpu_count() or 1)),
    "-q",
]


def _stop(cmd: list[str], out: Path, sig: int, delay: float) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen(
        [*cmd, "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    time.sleep(delay)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _assert_stopped_cleanly(done: subprocess.CompletedProcess[str], sig: int, folder: Path) -> None:
    """Either the run finished before the signal (rc 0 and whole outputs) or it stopped with
    128 + signal, one line, and left nothing at all."""
    left = sorted(p.name for p in folder.iterdir())
    if done.returncode == 0:
        assert left == ["out"], left
        return
    assert done.returncode == 128 + sig, (done.returncode, done.stderr[-500:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: interrupted"), done.stderr[-500:]
    assert left == [], left  # no output folder, no staging folder, no partial file


def _chaos(cmd: list[str], tmp_path: Path, cases: int, seed: int, span: float) -> None:
    rng = random.Random(seed)
    stopped = 0
    for k in range(cases):
        sig = rng.choice(SIGNALS)
        folder = tmp_path / f"case{k}"
        folder.mkdir()
        done = _stop(cmd, folder / "out", sig, rng.uniform(0.0, span))
        _assert_stopped_cleanly(done, sig, folder)
        stopped += done.returncode != 0
    # (a run over before its signal passes its case: some must have been stopped)
    assert stopped >= cases // 2, f"only {stopped} of {cases} runs were stopped"


def test_signals_at_random_moments_of_solve_leave_nothing(tmp_path: Path) -> None:
    _chaos(SOLVE, tmp_path, cases=6, seed=1, span=2.5)


@pytest.mark.slow
def test_many_signals_at_random_moments_of_solve_and_simulate(tmp_path: Path) -> None:
    for name, cmd, cases, seed, span in (
        ("solve", SOLVE, 30, 2, 3.0),
        ("simulate", SIMULATE, 10, 3, 6.0),
    ):
        (tmp_path / name).mkdir()
        _chaos(cmd, tmp_path / name, cases=cases, seed=seed, span=span)


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_each_signal_during_the_solves(tmp_path: Path, sig: int) -> None:
    """Stopped inside an NLP solve (CasADi checks for signals there itself): the signal is
    sent when the solver's log shows its iterations' header, and the run must stop."""
    cmd = [*SOLVE[:-1], "--verbose", "-o", str(tmp_path / "out")]  # (the log, not -q)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # each log line as it is printed
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    log = []
    for line in proc.stdout:
        log.append(line)
        if line.startswith("iter"):
            break
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    done = subprocess.CompletedProcess(proc.args, proc.returncode, "".join(log) + stdout, stderr)
    assert done.returncode == 128 + sig, (done.returncode, done.stdout[-500:])
    # the solve itself was stopped: it printed no outcome (sqpmethod's or IPOPT's)
    assert "MESSAGE(sqpmethod)" not in stdout and "EXIT:" not in stdout, stdout[-500:]
    _assert_stopped_cleanly(done, sig, tmp_path)


def _alive(pid: str) -> bool:
    """Whether process ``pid`` runs (a zombie, dead and not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the workers in /proc")
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_each_signal_stops_the_campaign_workers_too(tmp_path: Path, sig: int) -> None:
    """SIGINT, SIGTERM and SIGHUP sent to ``simulate --workers 2`` (to it alone, not to its
    process group) stop its worker process as well (the command itself is the other
    worker): a second after it exits (with 128 + signal and one line) none is left
    running, and nothing is written."""
    proc = subprocess.Popen(
        [*SIMULATE, "-o", str(tmp_path / "out")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    workers: list[str] = []
    while time.monotonic() < deadline and not workers:
        time.sleep(0.2)
        # the command's children: its forked worker (a spawned one would run spawn_main,
        # beside a resource tracker)
        found = subprocess.run(
            ["pgrep", "-P", str(proc.pid)], capture_output=True, text=True
        ).stdout.split()
        workers = found
    time.sleep(1.0)
    proc.send_signal(sig)
    # wait for the command itself (not for its pipes: a worker left running would hold
    # them open), then give its workers a second
    proc.wait(timeout=60)
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline and any(map(_alive, workers)):
        time.sleep(0.05)
    left = [w for w in workers if _alive(w)]
    stdout, stderr = proc.communicate(timeout=60)
    assert len(workers) == min(2, os.cpu_count() or 1) - 1, workers
    assert not left, (left, stderr[-500:])
    assert proc.returncode == 128 + sig, stderr[-500:]
    done = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    _assert_stopped_cleanly(done, sig, tmp_path)  # one line, nothing written


def test_what_a_killed_run_staged_is_swept_by_the_next(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [*SOLVE, "-o", str(tmp_path / "out")], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    staged: list[Path] = []
    while time.monotonic() < deadline and not staged:
        time.sleep(0.05)
        staged = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    proc.kill()  # SIGKILL: no handler runs, the staging folder stays
    proc.wait()
    assert staged and all(p.exists() for p in staged)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pursuit_nlp",
            "solve",
            str(SCENARIOS / "paper_fig4.yaml"),
            "--no-plots",
            "-q",
            "-o",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_live_runs_staging_folder_is_not_swept(tmp_path: Path) -> None:
    live = tmp_path / f".out.{os.getpid()}.abcdefgh.tmp"
    live.mkdir()
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pursuit_nlp",
            "solve",
            str(SCENARIOS / "paper_fig4.yaml"),
            "--no-plots",
            "-q",
            "-o",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert live.exists()

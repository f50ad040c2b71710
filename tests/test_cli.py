"""The ``pursuit-nlp`` command line (cli.py, commands.py, console.py): its commands end to
end, mostly through ``python -m pursuit_nlp`` in a subprocess on a tiny scenario; bad input
is one line and nothing written; a signal stops a run with nothing written."""

from __future__ import annotations

import contextlib
import copy
import fnmatch
import importlib.resources
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from factories import ROOT, SCENARIOS, TINY_STEPS, put, small_dict, tiny
from PIL import Image
from references import assert_sound, files_in

import pursuit_nlp as pn
from pursuit_nlp.cli import main
from pursuit_nlp.commands import OUTPUT_FILES
from pursuit_nlp.results import RunResult

N_PURSUERS, DIM = 2, 2


def write_scenario(folder: Path, data: dict[str, Any], name: str = "tiny.yaml") -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(data))
    return path


def run(
    *args: str | os.PathLike[str], cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pursuit_nlp", *map(str, args)],
        check=False,
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def solved(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, Path, subprocess.CompletedProcess[str]]:
    """One solve of the tiny scenario with every output (figures and animation)."""
    work = tmp_path_factory.mktemp("solved")
    scenario = write_scenario(work, tiny())
    out = work / "out"
    proc = run("solve", scenario, "-o", out, "--animate")
    return scenario, out, proc


# ---------------------------------------------------------------------------
# solve: success


def test_solve_exits_0_and_writes_every_output(solved):
    scenario, out, proc = solved
    assert proc.returncode == 0, proc.stderr
    assert files_in(out) == sorted(OUTPUT_FILES)
    assert files_in(out.parent) == sorted(["out", scenario.name])  # no temporary folder left
    assert proc.stderr == ""  # no bar off a terminal, no warnings


def test_result_json_has_the_documented_fields_and_shapes(solved):
    """The fields of ``docs/result.md``."""
    _, out, _ = solved
    d = json.loads((out / "result.json").read_text())
    for key in (
        "scenario",
        "strategy",
        "solver",
        "horizon",
        "states",
        "positions",
        "controls",
        "objective",
        "objective_total",
        "solver_status",
        "success",
        "timings",
        "versions",
        "failed_steps",
        "solved_by",
    ):
        assert key in d, key
    assert (d["scenario"], d["strategy"], d["solver"], d["horizon"]) == (
        "small",
        "greedy",
        "auto",
        1,
    )
    assert d["solved_by"] == ["sqpmethod"] * TINY_STEPS  # auto: IPOPT was not needed
    assert np.shape(d["states"]) == (TINY_STEPS + 1, N_PURSUERS, 2)
    assert np.shape(d["positions"]) == (TINY_STEPS + 1, N_PURSUERS, DIM)
    assert np.shape(d["controls"]) == (TINY_STEPS, N_PURSUERS, 2)
    assert np.shape(d["objective"]) == (TINY_STEPS,)
    assert (
        len(d["solver_status"]) == TINY_STEPS and d["success"] is True and d["failed_steps"] == []
    )
    assert d["objective_total"] == pytest.approx(sum(d["objective"]))
    assert {"build_s", "solve_s", "control_s"} <= set(d["timings"])
    assert {"pursuit_nlp", "casadi", "python"} <= set(d["versions"])
    assert np.allclose(d["positions"][0], [[0.0, 1.0], [0.0, -1.0]])


def test_result_npz_holds_the_same_arrays(solved):
    _, out, _ = solved
    a, b = RunResult.from_npz(out / "result.npz"), RunResult.from_json(out / "result.json")
    for name in ("states", "positions", "controls", "objective"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_outputs_have_normal_permissions(solved):
    _, out, _ = solved
    umask = os.umask(0)
    os.umask(umask)
    for name in OUTPUT_FILES:
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


@pytest.mark.parametrize(
    "name", ["trajectories.png", "density.png", "control_effort.png", "objective.png"]
)
def test_pngs_are_real_non_blank_images(solved, name):
    _, out, _ = solved
    with Image.open(out / name) as img:
        assert img.format == "PNG"
        assert img.width >= 400 and img.height >= 300
        rgb = np.asarray(img.convert("RGB"))
    assert rgb.astype(float).std() > 10.0  # not one flat colour
    packed = (
        (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
    )
    assert np.unique(packed).size > 50


def test_animation_has_one_frame_per_step(solved):
    _, out, _ = solved
    with Image.open(out / "animation.gif") as img:
        assert img.format == "GIF"
        assert img.n_frames == TINY_STEPS + 1


def test_summary_table_on_stdout(solved):
    _, out, proc = solved
    text = proc.stdout
    for word in (
        "objective",
        "total",
        "statuses",
        f"{TINY_STEPS} optimal",
        "solve",
        "control",
        str(out),
    ):
        assert word in text, word
    total = json.loads((out / "result.json").read_text())["objective_total"]
    assert f"{total:.6g}" in text


def test_default_outdir_is_results_name_and_quiet_prints_nothing(tmp_path):
    scenario = write_scenario(tmp_path, tiny())
    proc = run("solve", scenario.name, "--no-plots", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (proc.stdout, proc.stderr) == ("", "")
    assert files_in(tmp_path / "results" / "small") == ["result.json", "result.npz"]


def test_options_override_the_scenario(tmp_path):
    scenario = write_scenario(tmp_path, tiny())
    out = tmp_path / "out"
    proc = run(
        "solve",
        scenario,
        "-o",
        out,
        "--strategy",
        "receding",
        "--horizon",
        "2",
        "--solver",
        "sqpmethod",
        "--no-plots",
    )
    assert proc.returncode in (0, 1), proc.stderr
    d = json.loads((out / "result.json").read_text())
    assert (d["strategy"], d["horizon"], d["solver"]) == ("receding", 2, "sqpmethod")


def test_rerun_replaces_outputs_and_removes_stale_figures(tmp_path):
    scenario = write_scenario(tmp_path, tiny())
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "trajectories.png").write_text("stale")
    proc = run("solve", scenario, "-o", out, "--no-plots", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert files_in(out) == ["notes.txt", "result.json", "result.npz"]
    assert files_in(tmp_path) == ["out", "tiny.yaml"]


# ---------------------------------------------------------------------------
# solve: not converged


def test_non_convergence_exits_1_and_still_writes_the_result(tmp_path):
    scenario = write_scenario(tmp_path, tiny(planner={"max_iter": 1, "solver": "ipopt"}))
    out = tmp_path / "out"
    proc = run("solve", scenario, "-o", out, "--no-plots")
    assert proc.returncode == 1, proc.stderr
    d = json.loads((out / "result.json").read_text())
    assert d["success"] is False
    assert d["failed_steps"] == list(range(1, TINY_STEPS + 1))
    # one summarised warning, not a Python warning per step
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "did not converge" in lines[0]
    assert "not converged" in proc.stdout
    assert run("check", out / "result.json", scenario).returncode == 0  # feasible all the same


# ---------------------------------------------------------------------------
# Bad input: exit 2, one line naming the file and the field, nothing written


def _bad_scenario(kind: str) -> dict[str, Any]:
    d = tiny()
    if kind == "not_psd":
        d["targets"]["list"][1]["w_cov"] = [[4.0, 6.0], [6.0, 3.0]]
    elif kind == "typo":
        d["pursuers"]["sensing"] = {"lamda": 0.25}
    elif kind == "casadi_option":
        d["planner"] = {"options": {"ipopt.no_such_option": 1}}
    elif kind == "sqpmethod_option":
        d["planner"] = {"solver": "sqpmethod", "options": {"max_iter": 3, "bogus": 1}}
    return d


@pytest.mark.parametrize(
    ("kind", "extra", "needle"),
    [
        ("not_psd", [], "targets.list[1].w_cov: not positive semidefinite"),
        ("typo", [], "pursuers.sensing.lamda: unknown key"),
        (
            "casadi_option",
            [],
            "planner.options.ipopt.no_such_option: not an option pursuit-nlp passes on",
        ),
        (
            "sqpmethod_option",
            [],
            "planner.options.bogus: not an option pursuit-nlp passes on",
        ),
        ("missing_file", [], "no_such.yaml: no such file"),
        ("good", ["--strategy", "bogus"], "argument --strategy: invalid choice"),
        ("good", ["--strategy", "receding", "--horizon", "99"], "--horizon: must not exceed steps"),
        ("good", ["--horizon", "0"], "argument --horizon: must be a positive integer"),
        ("good", ["--horizon", "2"], "--horizon: is used by the receding strategy only"),
        (
            "good",
            ["--strategy", "greedy", "--horizon", "3"],
            "--horizon: is used by the receding strategy only (greedy plans 1 step at a time)",
        ),
        (
            "good",
            ["--strategy", "full", "--horizon", "2"],
            "--horizon: is used by the receding strategy only (full plans 4 steps at a time)",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, kind, extra, needle):
    scenario = (
        tmp_path / "no_such.yaml"
        if kind == "missing_file"
        else write_scenario(tmp_path, _bad_scenario(kind))
    )
    out = tmp_path / "out"
    proc = run("solve", scenario, "-o", out, *extra)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and needle in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    assert proc.stdout == ""


def test_outdir_that_is_a_file_is_bad_input(tmp_path, capsys):
    scenario = write_scenario(tmp_path, tiny())
    (tmp_path / "taken").write_text("x")
    assert main(["solve", str(scenario), "-o", str(tmp_path / "taken")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0] == f"error: {tmp_path / 'taken'}: exists and is not a folder"


def test_no_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: a command is required")


Mutation = Callable[[dict[str, Any]], Any]


def _set(path: str, value: Any) -> Mutation:
    """A mutation that sets the field at ``a.b[1].c`` to ``value``."""
    return lambda d: put(d, path, value)


NAN, INF = float("nan"), float("inf")
CASES: list[tuple[str, Mutation, str]] = [
    # shape mismatches against the region's dimension (2) and between matrices
    ("target A", _set("targets.dynamics.A", [[1.0]]), "targets.dynamics.A"),
    ("target B rows", _set("targets.dynamics.B", [[0.1, 0.0]]), "targets.dynamics.B"),
    ("x0 length", _set("targets.list[0].x0", [0.0, 0.0, 0.0]), "targets.list[0].x0"),
    ("w_mean length", _set("targets.list[0].w_mean", [1.0]), "targets.list[0].w_mean"),
    ("w_cov size", _set("targets.list[1].w_cov", [[1.0]]), "targets.list[1].w_cov"),
    ("pursuer A square", _set("pursuers.dynamics.A", [[1.0, 0.0]]), "pursuers.dynamics.A"),
    ("pursuer B rows", _set("pursuers.dynamics.B", [[0.1, 0.0]]), "pursuers.dynamics.B"),
    ("u_lower length", _set("pursuers.dynamics.u_lower", [-1.0]), "pursuers.dynamics.u_lower"),
    (
        "u_upper length",
        _set("pursuers.dynamics.u_upper", [1.0, 1.0, 1.0]),
        "pursuers.dynamics.u_upper",
    ),
    (
        "position shape",
        _set("pursuers.dynamics.position", [[1.0, 0.0]]),
        "pursuers.dynamics.position",
    ),
    ("s0 length", _set("pursuers.list[0].s0", [0.0]), "pursuers.list[0].s0"),
    ("cells per axis", _set("grid.cells", [10, 10, 10]), "grid.cells"),
    # non-finite numbers
    ("nan x0", _set("targets.list[0].x0", [NAN, 0.0]), "targets.list[0].x0[0]"),
    (
        "inf w_cov",
        _set("targets.list[0].w_cov", [[INF, 0.0], [0.0, 1.0]]),
        "targets.list[0].w_cov[0][0]",
    ),
    ("nan lambda", _set("pursuers.sensing", {"lambda": NAN}), "pursuers.sensing.lambda"),
    # matrices that are not symmetric / not PSD
    (
        "asymmetric w_cov",
        _set("targets.list[0].w_cov", [[1.0, 0.5], [0.2, 1.0]]),
        "targets.list[0].w_cov",
    ),
    (
        "Table I Sigma_5",
        _set("targets.list[1].w_cov", [[4.0, 6.0], [6.0, 3.0]]),
        "targets.list[1].w_cov",
    ),
    ("weight not PSD", _set("control", {"weight": [[1.0, 2.0], [2.0, 1.0]]}), "control.weight"),
    # inverted bounds, starts outside Q
    ("inverted region", _set("region.upper", [2.0, -3.0]), "region.upper[1]"),
    (
        "inverted input bounds",
        _set("pursuers.dynamics.u_upper", [1.0, -2.0]),
        "pursuers.dynamics.u_upper[1]",
    ),
    ("start outside", _set("pursuers.list[1].s0", [0.0, -2.5]), "pursuers.list[1].s0"),
    ("same start", _set("pursuers.list[1].s0", [0.0, 1.0]), "pursuers.list[1].s0"),
    # counts
    ("steps zero", _set("steps", 0), "steps"),
    ("steps float", _set("steps", 2.5), "steps"),
    ("cells negative", _set("grid.cells", [16, -1]), "grid.cells[1]"),
    ("horizon zero", _set("planner", {"horizon": 0}), "planner.horizon"),
    (
        "horizon past end",
        _set("planner", {"strategy": "receding", "horizon": 99}),
        "planner.horizon",
    ),
    ("max_iter zero", _set("planner", {"max_iter": 0}), "planner.max_iter"),
    ("grid too large", _set("grid.cells", [200_000, 200_000]), "grid.cells"),
    # unknown keys and choices
    ("typo lamda", _set("pursuers.sensing", {"lamda": 0.25}), "pursuers.sensing.lamda"),
    ("unknown top key", _set("horizon", 3), "horizon"),
    ("unknown strategy", _set("planner", {"strategy": "mpc"}), "planner.strategy"),
    ("unknown solver", _set("planner", {"solver": "snopt"}), "planner.solver"),
    ("unknown rule", _set("grid.rule", "simpson"), "grid.rule"),
    ("unknown aggregate", _set("aggregate", "max"), "aggregate"),
    (
        "casadi option",
        _set("planner", {"options": {"ipopt.no_such_option": 1}}),
        "planner.options.ipopt.no_such_option",
    ),
]


RAW: list[tuple[str, bytes, str]] = [
    ("empty file", b"", "the scenario must be a mapping"),
    ("yaml syntax", b"region: {lower: [0, 0]\nsteps: 3\n", "YAML syntax error: line"),
    ("top-level list", b"- 1\n- 2\n", "the scenario must be a mapping"),
    ("binary garbage", bytes(range(256)) * 4, "not"),
    ("python tag", b'name: !!python/object/apply:os.system ["echo pwned"]\n', "YAML tag !!python"),
]


def _one_error_line(err: str, file: Path, needle: str) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {file}: "), lines[0]
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err


def _run_both(capsys: pytest.CaptureFixture[str], file: Path, out: Path, needle: str) -> None:
    for argv in (["validate", str(file)], ["solve", str(file), "-o", str(out), "--quiet"]):
        assert main(argv) == 2, argv
        captured = capsys.readouterr()
        _one_error_line(captured.err, file, needle)
        assert not out.exists(), argv


@pytest.mark.parametrize(("label", "mutate", "field"), CASES, ids=[c[0] for c in CASES])
def test_bad_value_is_one_line_naming_the_field(
    tmp_path: Path, capsys, label: str, mutate: Mutation, field: str
) -> None:
    d = copy.deepcopy(small_dict(steps=3, grid={"cells": [16, 16]}))
    mutate(d)
    file = tmp_path / "bad.yaml"
    file.write_text(yaml.safe_dump(d))
    _run_both(capsys, file, tmp_path / "out", f"{field}: ")


@pytest.mark.parametrize(("label", "content", "needle"), RAW, ids=[c[0] for c in RAW])
def test_unreadable_file_is_one_line(
    tmp_path: Path, capsys, label: str, content: bytes, needle: str
) -> None:
    file = tmp_path / "bad.yaml"
    file.write_bytes(content)
    _run_both(capsys, file, tmp_path / "out", needle)
    assert not (tmp_path / "pwned").exists()


def test_missing_file_is_one_line(tmp_path: Path, capsys) -> None:
    _run_both(capsys, tmp_path / "nope.yaml", tmp_path / "out", "no such file")


# ---------------------------------------------------------------------------
# Signals: exit 128 + signal, one line, nothing written


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal and SIGINT")
def test_ctrl_c_on_a_terminal_shows_progress_then_exits_130(tmp_path):
    import fcntl
    import pty
    import struct
    import termios

    scenario = write_scenario(tmp_path, small_dict(steps=150, grid={"cells": [12, 12]}))
    out = tmp_path / "out"
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "pursuit_nlp", "solve", str(scenario), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=slave,
    )
    os.close(slave)
    seen = b""
    try:
        deadline = time.monotonic() + 60
        while b"step" not in seen and time.monotonic() < deadline and proc.poll() is None:
            if select.select([master], [], [], 0.2)[0]:
                seen += os.read(master, 4096)
        assert b"planning small" in seen, seen  # the tqdm bar, on the terminal
        proc.send_signal(signal.SIGINT)
        status = proc.wait(timeout=30)
        with contextlib.suppress(OSError):  # EIO once the child has closed the terminal
            while select.select([master], [], [], 0.2)[0]:
                seen += os.read(master, 4096)
        assert status == 130, seen[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert b"error: interrupted (SIGINT); nothing was written" in seen
    assert b"Traceback" not in seen
    assert not out.exists() and files_in(tmp_path) == ["tiny.yaml"]


@contextlib.contextmanager
def _signal_after(delay: float, signum: int) -> Iterator[list[int]]:
    """Send ``signum`` to this process ``delay`` seconds into the block.

    For the block, the test's own handler stands in for pytest's: a signal that landed
    outside ``main`` (which installs its own handlers) is recorded, not fatal to the session.
    """
    outside: list[int] = []
    old = signal.signal(signum, lambda s, frame: outside.append(s))
    timer = threading.Timer(delay, os.kill, (os.getpid(), signum))
    timer.start()
    try:
        yield outside
    finally:
        timer.cancel()
        timer.join()
        signal.signal(signum, old)


#: A signal that lands while Python runs a weakref callback or a finaliser has its
#: interrupt printed as "Exception ignored" there (pytest warns of it); the run's next step
#: raises it again (``raise_pending``), which is what these tests check.
_LANDS_ANYWHERE = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")

#: Where a signal lands: (scenario changes, options, delays in seconds).  A long run with
#: no figures is stopped while it loads, builds or plans (24000 steps: about 5 s with the
#: NLP already built, so the last delay lands well before the end); a short run with an
#: animation while its figures are written into the staging folder.
_PHASES = {
    "planning": ({"steps": 24000, "grid": {"cells": [12, 12]}}, ["--no-plots"], (0.02, 0.3, 1.0)),
    "writing": ({"steps": 120, "grid": {"cells": [12, 12]}}, ["--animate"], (0.8, 1.6)),
}


@_LANDS_ANYWHERE
@pytest.mark.parametrize(
    ("phase", "delay"), [(p, d) for p, (_, _, delays) in _PHASES.items() for d in delays]
)
def test_a_signal_stops_solve_with_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], phase: str, delay: float
) -> None:
    """SIGINT whenever it lands: exit status 130, one line on stderr, no output folder, no
    parent folder made for it, no staging folder left."""
    changes, options, _ = _PHASES[phase]
    scenario = write_scenario(tmp_path, small_dict(**changes))
    out = tmp_path / "new" / "out"
    t0 = time.perf_counter()
    with _signal_after(delay, signal.SIGINT) as outside:
        rc = main(["solve", str(scenario), "-o", str(out), *options])
    assert outside == [] and time.perf_counter() - t0 >= delay
    assert rc == 130
    captured = capsys.readouterr()
    assert captured.err.splitlines() == ["error: interrupted (SIGINT); nothing was written"]
    assert captured.out == ""
    assert files_in(tmp_path) == ["tiny.yaml"]


def test_a_signal_a_library_turned_into_its_own_error_still_exits_130(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A library that catches the interrupt and raises an error of its own (as CasADi's
    functions do when they check for signals) stops the run as the signal, not as a bug."""
    import pursuit_nlp.run

    def interrupted_in_a_library(*args: Any, **kwargs: Any) -> None:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        except KeyboardInterrupt:
            raise RuntimeError("Error in Function::call for 'f': interrupted") from None

    monkeypatch.setattr(pursuit_nlp.run, "solve", interrupted_in_a_library)
    scenario = write_scenario(tmp_path, small_dict())
    rc = main(["solve", str(scenario), "-o", str(tmp_path / "out"), "--no-plots"])
    assert rc == 130
    assert capsys.readouterr().err.splitlines() == [
        "error: interrupted (SIGINT); nothing was written"
    ]
    assert files_in(tmp_path) == ["tiny.yaml"]


@_LANDS_ANYWHERE
def test_sigterm_stops_solve_like_ctrl_c(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``kill`` (SIGTERM) stops a run the same way, with exit status 128 + 15; an old
    output folder is left as it was."""
    scenario = write_scenario(tmp_path, small_dict(steps=4000, grid={"cells": [12, 12]}))
    old = tmp_path / "old"
    old.mkdir()
    (old / "result.json").write_text("previous")
    with _signal_after(0.3, signal.SIGTERM) as outside:
        rc = main(["solve", str(scenario), "-o", str(old), "--no-plots"])
    assert outside == [] and rc == 143
    assert capsys.readouterr().err.splitlines() == [
        "error: interrupted (SIGTERM); nothing was written"
    ]
    assert files_in(old) == ["result.json"] and (old / "result.json").read_text() == "previous"
    assert files_in(tmp_path) == ["old", "tiny.yaml"]


@_LANDS_ANYWHERE
def test_a_signal_stops_simulate_with_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = write_scenario(tmp_path, small_dict(steps=8, grid={"cells": [12, 12]}))
    out = tmp_path / "out"
    with _signal_after(0.5, signal.SIGINT) as outside:
        rc = main(["simulate", str(scenario), "--runs", "2000", "-o", str(out), "--quiet"])
    assert outside == [] and rc == 130
    assert capsys.readouterr().err.splitlines() == [
        "error: interrupted (SIGINT); nothing was written"
    ]
    assert files_in(tmp_path) == ["tiny.yaml"]


# ---------------------------------------------------------------------------
# check and validate


def test_check_passes_on_the_result(solved):
    scenario, out, _ = solved
    proc = run("check", out / "result.json", scenario)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "ok: every constraint holds" in proc.stdout
    assert run("check", out / "result.npz", scenario).returncode == 0


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda d: d["states"][2][0].__setitem__(0, d["states"][2][0][0] + 0.5), "dynamics"),
        (lambda d: d["controls"][1][1].__setitem__(1, 3.0), "control_input"),
        (lambda d: d["objective"].__setitem__(0, d["objective"][0] + 1.0), "objective"),
        (lambda d: d["positions"][3][1].__setitem__(0, 9.0), "positions"),
    ],
)
def test_check_fails_on_a_tampered_result(solved, tmp_path, change, needle):
    scenario, out, _ = solved
    d = json.loads((out / "result.json").read_text())
    change(d)
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(d))
    proc = run("check", tampered, scenario)
    assert proc.returncode == 1
    assert proc.stderr.splitlines()[-1].startswith(f"error: {tampered}: violated")
    assert needle in proc.stderr


def test_check_of_another_scenario_fails_on_shapes(solved):
    _, out, _ = solved
    proc = run("check", out / "result.json", SCENARIOS / "paper_fig4.yaml")
    assert proc.returncode == 1
    assert "does not match the scenario" in proc.stderr


@pytest.mark.parametrize("what", ["not_a_result", "missing"])
def test_check_of_a_file_that_is_no_result_is_bad_input(solved, tmp_path, what):
    scenario, _, _ = solved
    path = tmp_path / "r.json"
    if what == "not_a_result":
        path.write_text('{"hello": 1}')
    proc = run("check", path, scenario)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: ")


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_validate_every_shipped_scenario(path):
    proc = run("validate", path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"ok: {path}: {pn.load_scenario(path).name}: ")


def test_validate_bad_scenario(tmp_path, capsys):
    scenario = write_scenario(tmp_path, _bad_scenario("typo"))
    assert main(["validate", str(scenario)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"error: {scenario}: pursuers.sensing.lamda: unknown key"
    )


# ---------------------------------------------------------------------------
# simulate


def test_cli_simulate_writes_metrics_csv_and_plots(tmp_path: Path) -> None:
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(small_dict(steps=4, grid={"cells": [12, 12]})))
    out = tmp_path / "out"
    code = main(["simulate", str(path), "--runs", "2", "--mode", "both", "-o", str(out), "--quiet"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mode"] == "both" and metrics["runs"] == 2
    assert metrics["open"]["mode"] == "open" and metrics["closed"]["runs"] == 2
    assert len(metrics["detected_fraction_ci95"]) == 2
    assert "detected_fraction_difference_ci95" in metrics
    assert sorted(p.name for p in (out / "episodes").iterdir()) == [
        "closed_0000.csv",
        "closed_0001.csv",
        "open_0000.csv",
        "open_0001.csv",
    ]
    for name in ("detected_fraction.png", "tracking_error.png", "first_detection.png"):
        assert (out / name).stat().st_size > 0
    header = (out / "episodes" / "closed_0000.csv").read_text().splitlines()[0]
    assert header.startswith("step,target,true_x,true_y,belief_x,belief_y")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_cli_simulate_bad_input_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(
        yaml.safe_dump(small_dict(tracking={"measurement_cov": [[1.0, 2.0], [2.0, 1.0]]}))
    )
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--runs", "2", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tracking.measurement_cov: not positive semidefinite" in err[0]
    assert not out.exists()
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(path), "--runs", "0"])
    assert exc.value.code == 2


def test_simulate_creates_its_folder_like_solve(tmp_path: Path) -> None:
    """Output folders get 0777 less the umask, for simulate as for solve."""
    scenario = write_scenario(tmp_path, small_dict(steps=3, grid={"cells": [8, 8]}))
    umask = os.umask(0o027)
    try:
        for argv in (
            ["simulate", str(scenario), "--runs", "1", "-o", str(tmp_path / "sim"), "--quiet"],
            ["solve", str(scenario), "-o", str(tmp_path / "sol"), "--quiet", "--no-plots"],
        ):
            assert main(argv) == 0
    finally:
        os.umask(umask)
    for name in ("sim", "sol"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o750, name


# ---------------------------------------------------------------------------
# the shipped scenarios by name


def test_examples_lists_and_copies_the_shipped_scenarios(tmp_path: Path) -> None:
    proc = run("examples")
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.stem for p in SCENARIOS.glob("*.yaml"))
    assert [line.split()[0] for line in proc.stdout.splitlines()] == names
    folder = tmp_path / "mine"
    proc = run("examples", folder)
    assert proc.returncode == 0, proc.stderr
    data = sorted(p.name for p in SCENARIOS.iterdir() if p.suffix in (".npy", ".csv", ".png"))
    assert data, "the heat-map scenario's raster is shipped"
    assert files_in(folder) == sorted([*(f"{n}.yaml" for n in names), *data])
    for name in [*(f"{n}.yaml" for n in names), *data]:
        assert (folder / name).read_bytes() == (SCENARIOS / name).read_bytes()
    copied = pn.load_scenario(folder / "heat_map.yaml")  # its map is found beside it
    assert copied.maps == pn.load_scenario(SCENARIOS / "heat_map.yaml").maps
    (folder / "paper_fig4.yaml").write_text("mine")
    proc = run("examples", folder)
    assert proc.returncode == 2 and proc.stderr.startswith("error: ")
    assert "nothing was copied" in proc.stderr
    assert (folder / "paper_fig4.yaml").read_text() == "mine"


def test_a_shipped_scenario_is_found_by_name(tmp_path: Path) -> None:
    """Where no file of that name is, ``paper_fig4`` means the shipped one; a file of that
    name where the command runs comes first."""
    proc = run("validate", "paper_fig4", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "paper-fig4: 2-D, 30 steps, 3 pursuers, 6 targets" in proc.stdout
    write_scenario(tmp_path, tiny(), name="paper_fig4")
    proc = run("validate", "paper_fig4", cwd=tmp_path)
    assert proc.returncode == 0 and "small: 2-D, 4 steps" in proc.stdout
    proc = run("validate", "no_such_example", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.strip() == "error: no_such_example: no such file"


# ---------------------------------------------------------------------------
# help, version, entry points


@pytest.mark.parametrize(
    "argv", [["--help"], ["solve", "--help"], ["validate", "--help"], ["check", "--help"]]
)
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "usage: pursuit-nlp" in text
    if argv == ["--help"]:
        assert "quick start" in text and "exit status" in text and "130" in text
    if argv[0] == "solve":
        for word in (
            "--strategy",
            "--horizon",
            "--solver",
            "--no-plots",
            "--animate",
            "--quiet",
            "result.json",
        ):
            assert word in text


def test_version(capsys):
    """The version, and those of what computes the answers (they are in every result)."""
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    text = capsys.readouterr().out.strip()
    assert text.startswith(f"pursuit-nlp {pn.__version__} (")
    for name in ("CasADi", "IPOPT", "OSQP", "NumPy", "Python"):
        assert f"{name} " in text, name


def test_console_script_is_the_same_command():
    exe = shutil.which("pursuit-nlp", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("the console script is not installed next to this Python")
    proc = subprocess.run(
        [exe, "--version"], check=False, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.startswith(f"pursuit-nlp {pn.__version__} (")


# ---------------------------------------------------------------------------
# the paper's scenario and experiments (slow)


@pytest.mark.slow
def test_paper_fig4_end_to_end(tmp_path):
    out = tmp_path / "fig4"
    proc = run("solve", SCENARIOS / "paper_fig4.yaml", "-o", out, timeout=600)
    assert proc.returncode == 0, proc.stderr
    d = json.loads((out / "result.json").read_text())
    assert np.shape(d["positions"]) == (31, 3, 2)
    assert run("check", out / "result.json", SCENARIOS / "paper_fig4.yaml").returncode == 0


@pytest.mark.slow
def test_experiments_write_their_figures(tmp_path):
    env = {**os.environ, "PURSUIT_NLP_FIGURES": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-m", "experiments"],
        check=False,
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    assert files_in(tmp_path) == [
        "fig2_sensing.png",
        "fig3_density.png",
        "fig4_snapshots.png",
        "fig7_lambda_sweep.png",
        "fig8_control_effort.png",
        "search_and_rescue.png",
    ]


# ---------------------------------------------------------------------------
# flags that cannot work together, paths that would lose data


def _one_error(done: subprocess.CompletedProcess[str], needle: str) -> None:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["solve", "SC", "--animate", "--no-plots"], "--animate: makes a figure"),
        (
            ["solve", "SC", "--strategy", "receding"],
            "--horizon: is required with --strategy receding",
        ),
        (
            ["solve", "SC", "--strategy", "greedy", "--horizon", "3"],
            "--horizon: is used by the receding",
        ),
        (
            ["simulate", "SC", "--dask", "notanaddress"],
            "--dask: 'notanaddress' is not a scheduler address",
        ),
        (
            ["simulate", "SC", "--dask", "tcp://localhost:8786", "--workers", "2"],
            "--workers: not used with --dask",
        ),
        (["simulate", "SC", "--workers", "4096"], "--workers: at most"),
        (["simulate", "SC", "--runs", "100000000"], "--runs: at most"),
        (["simulate", "SC", "--seed", "-1"], "--seed: must be at least 0"),
    ],
)
def test_flags_that_cannot_work_are_one_line_and_write_nothing(
    tmp_path: Path, argv: list[str], needle: str
) -> None:
    scenario = write_scenario(tmp_path, tiny())
    out = tmp_path / "out"
    done = run(*[str(scenario) if a == "SC" else a for a in argv], "-o", out)
    _one_error(done, needle)
    assert files_in(tmp_path) == ["tiny.yaml"]


def test_solve_refuses_to_overwrite_its_own_scenario(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, tiny(), name="result.json")
    before = scenario.read_bytes()
    _one_error(
        run("solve", scenario, "-o", tmp_path), "result.json there is the scenario file itself"
    )
    assert scenario.read_bytes() == before


def test_simulate_keeps_an_episodes_folder_it_did_not_write(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, tiny())
    mine = tmp_path / "out" / "episodes" / "notes.txt"
    mine.parent.mkdir(parents=True)
    mine.write_text("keep me")
    _one_error(
        run("simulate", scenario, "--runs", "1", "-o", tmp_path / "out"), "simulate did not write"
    )
    assert mine.read_text() == "keep me"


def _unprivileged() -> list[str]:
    """A command prefix that runs without root's power to ignore file modes (empty when not
    root); the test is skipped where root cannot drop it."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("root may write anywhere, and setpriv is not here to drop that")
    caps = "-dac_override,-dac_read_search"
    return ["setpriv", f"--inh-caps={caps}", f"--bounding-set={caps}"]


@pytest.mark.parametrize(
    "mode, where, needle",
    [
        (0o500, "output", "permission denied"),  # may be searched, not written
        (0o600, "output", "cannot reach it (Permission denied)"),  # may not be searched
        (0o600, "input", "cannot be read (Permission denied)"),
    ],
)
def test_a_folder_without_permission_is_one_line(
    tmp_path: Path, mode: int, where: str, needle: str
) -> None:
    """Folders the user may not write or search, on the way to the outputs or to the
    scenario: rc 2, one line that says why, nothing written."""
    locked = tmp_path / "locked"
    locked.mkdir()
    scenario = write_scenario(locked if where == "input" else tmp_path, tiny())
    out = tmp_path / "out" if where == "input" else locked / "out"
    locked.chmod(mode)
    try:
        done = subprocess.run(
            [*_unprivileged(), sys.executable, "-m", "pursuit_nlp", "solve", str(scenario)]
            + ["--no-plots", "-o", str(out)],
            check=False,
            capture_output=True,
            text=True,
            timeout=120,
        )
        _one_error(done, needle)
    finally:
        locked.chmod(0o700)
    assert not out.exists()


def test_an_output_name_too_long_for_the_file_system_is_one_line(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, tiny())
    done = run("solve", scenario, "--no-plots", "-o", tmp_path / ("x" * 250))
    _one_error(done, "cannot write the outputs")
    assert files_in(tmp_path) == ["tiny.yaml"]


def test_a_scenario_name_too_long_is_refused_by_validate(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, tiny(name="n" * 250))
    _one_error(run("validate", scenario), "name: has 250 characters; at most 100")


def test_a_file_name_that_is_not_utf8_is_printed_escaped(tmp_path: Path) -> None:
    name = os.fsdecode(b"sc\xff.yaml")
    (tmp_path / name).write_text(yaml.safe_dump(tiny(name="odd")))
    done = subprocess.run(
        [sys.executable, "-m", "pursuit_nlp", "validate", name],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        errors="backslashreplace",
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok: sc") and "odd" in done.stdout


def test_a_reader_that_stops_early_ends_the_command_quietly(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, tiny())
    proc = subprocess.Popen(
        [sys.executable, "-m", "pursuit_nlp", "examples"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None
    proc.stdout.close()  # `| head -0`
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 141 and b"Traceback" not in err, err
    done = subprocess.run(
        f"{sys.executable} -m pursuit_nlp validate {scenario} | head -c 0",
        shell=True,
        capture_output=True,
        text=True,
    )
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


def test_version_names_the_solvers(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for word in ("pursuit-nlp", "CasADi", "IPOPT", "OSQP", "NumPy", "Python"):
        assert word in out


def test_verbose_shows_the_solvers_own_log(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, tiny(planner={"solver": "ipopt"}))
    done = run("solve", scenario, "--no-plots", "-q", "--verbose", "-o", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    assert "This is Ipopt version" in done.stdout and "iter    objective" in done.stdout
    quiet = run("solve", scenario, "--no-plots", "-q", "-o", tmp_path / "out2")
    assert "Ipopt" not in quiet.stdout


# ---------------------------------------------------------------------------
# planner options: refused before any solver (or compiler) is built

#: Words of CasADi's plugin loader and of a compiler run (none may reach the user).
_LOADER_WORDS = ("WARNING", "plugin", "dlopen", "libcasadi", "libhsl", ".so", "jit_")


@pytest.mark.parametrize(
    ("solver", "options", "needle"),
    [
        ("ipopt", {"expand": True}, "planner.options.expand: not an option pursuit-nlp passes on"),
        (
            "ipopt",
            {"ipopt.linear_solver": "ma57"},
            "planner.options.ipopt.linear_solver: must be one of mumps, spral",
        ),
        ("ipopt", {"ipopt.tol": NAN}, "planner.options.ipopt.tol: must be a finite number"),
        ("sqpmethod", {"qpsol": "bogus"}, "planner.options.qpsol: must be one of qrqp, osqp"),
        ("ipopt", {"jit": True}, "planner.options.jit: not an option pursuit-nlp passes on"),
        (
            "ipopt",
            {"compiler": "shell", "jit_options": {"flags": ["-O0"]}},
            "planner.options.compiler: not an option pursuit-nlp passes on",
        ),
    ],
    ids=["expand", "ma57", "tol-nan", "qpsol-bogus", "jit", "compiler-shell"],
)
def test_a_refused_option_is_the_same_line_for_validate_and_solve_and_builds_nothing(
    tmp_path: Path, solver: str, options: dict[str, Any], needle: str
) -> None:
    """Run in the scenario's folder: ``validate`` and ``solve`` print the same single
    error line (rc 2) naming the option, no output folder appears and neither does
    anything CasADi's JIT or plugin loader would leave or say (``jit_*``, ``*.o``,
    ``*.so``, a loader warning)."""
    write_scenario(tmp_path, tiny(planner={"solver": solver, "options": options}))
    text = (tmp_path / "tiny.yaml").read_text()
    assert "ipopt.tol: .nan" in text or "ipopt.tol" not in options
    lines = []
    for argv in (["validate", "tiny.yaml"], ["solve", "tiny.yaml", "-o", "out", "--no-plots"]):
        done = run(*argv, cwd=tmp_path)
        _one_error(done, f"error: tiny.yaml: {needle}")
        assert done.stdout == ""
        assert not [w for w in _LOADER_WORDS if w in done.stderr], done.stderr
        lines.append(done.stderr)
    assert lines[0] == lines[1]
    assert files_in(tmp_path) == ["tiny.yaml"]


def test_sqpmethod_with_osqp_as_its_qp_solver_solves_soundly(tmp_path: Path) -> None:
    """``solver: sqpmethod, options: {qpsol: osqp}`` is accepted and runs: rc 0 (or 1 when
    some step did not converge), a finite, feasible result that ``verify`` passes."""
    d = tiny(planner={"solver": "sqpmethod", "options": {"qpsol": "osqp"}})
    write_scenario(tmp_path, d)
    done = run("solve", "tiny.yaml", "-o", "out", "--no-plots", "-q", cwd=tmp_path)
    assert done.returncode in (0, 1), done.stderr
    res = RunResult.from_npz(tmp_path / "out" / "result.npz")
    assert res.solver == "sqpmethod"
    assert_sound(pn.load_scenario(d), res, converged=done.returncode == 0)
    assert files_in(tmp_path) == ["out", "tiny.yaml"]


# ---------------------------------------------------------------------------
# limits, the paired summary, the package's metadata


def test_max_iter_past_a_million_is_one_line_naming_the_limit(tmp_path: Path) -> None:
    """The solvers count iterations in a C int: more than 1,000,000 is refused by
    ``validate`` and ``solve`` alike, in one line, before IPOPT could print its option
    help; nothing is written."""
    scenario = write_scenario(tmp_path, tiny(planner={"max_iter": 1_000_000_000_000}))
    for argv in (["validate", scenario], ["solve", scenario, "-o", tmp_path / "out"]):
        done = run(*argv)
        _one_error(done, "planner.max_iter: must be at most 1,000,000, not 1000000000000")
        assert done.stdout == ""
    assert files_in(tmp_path) == ["tiny.yaml"]


_PAIRED = re.compile(
    r"^closed - open: ([+-]\d+\.\d{3}) \[([+-]\d+\.\d{3}), ([+-]\d+\.\d{3})\] of target-steps",
    re.MULTILINE,
)


def test_simulate_both_prints_the_paired_difference_of_metrics_json(tmp_path: Path) -> None:
    """``--mode both`` prints ``closed - open: +x.xxx [lo, hi]``: the numbers of
    metrics.json's ``detected_fraction_difference_mean`` and ``_ci95`` to the printed
    precision, on a scenario where the loops differ (sharp sensors); the mean is the
    difference of the two loops' means."""
    d = small_dict(steps=5, grid={"cells": [10, 10]})
    d["pursuers"]["sensing"] = {"lambda": 2.0}
    scenario = write_scenario(tmp_path, d)
    out = tmp_path / "out"
    done = run("simulate", scenario, "--mode", "both", "--runs", "10", "--no-plots", "-o", out)
    assert done.returncode == 0, done.stderr
    (printed,) = _PAIRED.findall(done.stdout)
    metrics = json.loads((out / "metrics.json").read_text())
    mean = metrics["detected_fraction_difference_mean"]
    lo, hi = metrics["detected_fraction_difference_ci95"]
    assert abs(mean) > 0.005 and lo <= mean <= hi  # the loops differ: the test can tell
    assert printed == tuple(f"{x:+.3f}" for x in (mean, lo, hi))
    gap = metrics["closed"]["detected_fraction_mean"] - metrics["open"]["detected_fraction_mean"]
    assert mean == pytest.approx(gap, abs=1e-12)


def test_the_package_metadata_names_its_licence_and_ships_the_scenarios() -> None:
    """pyproject.toml: ``license = "MIT"`` as an SPDX string (PEP 639, setuptools >= 77),
    the LICENSE file listed and present; the package data covers every shipped
    ``scenarios/*.yaml``, and the installed package lists the same scenarios."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    meta = project["project"]
    assert meta["license"] == "MIT"  # a string, not a {file = ...} or {text = ...} table
    (setuptools,) = [r for r in project["build-system"]["requires"] if "setuptools" in r]
    floor = re.fullmatch(r"setuptools\s*>=\s*(\d+)(\.\d+)*", setuptools)
    assert floor and int(floor.group(1)) >= 77, setuptools  # the first to read an SPDX string
    listed = meta.get("license-files", ["LICEN[CS]E*"])  # setuptools' default patterns
    assert any(fnmatch.fnmatch("LICENSE", pattern) for pattern in listed), listed
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    shipped = sorted(p.name for p in SCENARIOS.glob("*.yaml"))
    assert shipped
    patterns = project["tool"]["setuptools"]["package-data"]["pursuit_nlp"]
    rasters = sorted(p.name for p in SCENARIOS.iterdir() if p.suffix in (".npy", ".csv", ".png"))
    for name in shipped + rasters:
        assert any(fnmatch.fnmatch(f"scenarios/{name}", p) for p in patterns), (name, patterns)
    installed = importlib.resources.files("pursuit_nlp").joinpath("scenarios")
    assert sorted(p.name for p in installed.iterdir() if p.name.endswith(".yaml")) == shipped

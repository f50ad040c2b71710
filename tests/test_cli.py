"""End-to-end tests of the ``pursuit-nlp`` command line (SPEC section 3), mostly through
``python -m pursuit_nlp`` in a subprocess, on a tiny scenario."""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from factories import ROOT, SCENARIOS, small_dict
from PIL import Image

import pursuit_nlp as pn
from pursuit_nlp import cli
from pursuit_nlp.results import RunResult

STEPS, N_PURSUERS, DIM = 4, 2, 2


def tiny(**changes: Any) -> dict[str, Any]:
    """2 pursuers, 2 targets, 4 steps, 10 x 10 cells."""
    d = small_dict(steps=STEPS, grid={"cells": [10, 10]})
    d.update(changes)
    return d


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


def files_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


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
    assert files_in(out) == sorted(cli.OUTPUT_FILES)
    assert files_in(out.parent) == sorted(["out", scenario.name])  # no temporary folder left
    assert proc.stderr == ""  # no bar off a terminal, no warnings


def test_result_json_has_the_spec_fields_and_shapes(solved):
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
    ):
        assert key in d, key
    assert (d["scenario"], d["strategy"], d["solver"], d["horizon"]) == (
        "small",
        "greedy",
        "ipopt",
        1,
    )
    assert np.shape(d["states"]) == (STEPS + 1, N_PURSUERS, 2)
    assert np.shape(d["positions"]) == (STEPS + 1, N_PURSUERS, DIM)
    assert np.shape(d["controls"]) == (STEPS, N_PURSUERS, 2)
    assert np.shape(d["objective"]) == (STEPS,)
    assert len(d["solver_status"]) == STEPS and d["success"] is True and d["failed_steps"] == []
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
    for name in cli.OUTPUT_FILES:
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
        assert img.n_frames == STEPS + 1


def test_summary_table_on_stdout(solved):
    _, out, proc = solved
    text = proc.stdout
    for word in (
        "objective",
        "total",
        "statuses",
        f"{STEPS} optimal",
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
    scenario = write_scenario(tmp_path, tiny(planner={"max_iter": 1}))
    out = tmp_path / "out"
    proc = run("solve", scenario, "-o", out, "--no-plots")
    assert proc.returncode == 1, proc.stderr
    d = json.loads((out / "result.json").read_text())
    assert d["success"] is False
    assert d["failed_steps"] == list(range(1, STEPS + 1))
    # one summarised warning, not a Python warning per step
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "did not converge" in lines[0]
    assert "not converged" in proc.stdout
    assert run("check", out / "result.json", scenario).returncode == 0  # feasible all the same


# ---------------------------------------------------------------------------
# bad input: exit 2, one line, nothing written


def _bad_scenario(kind: str) -> dict[str, Any]:
    d = tiny()
    if kind == "not_psd":
        d["targets"]["list"][1]["w_cov"] = [[4.0, 6.0], [6.0, 3.0]]
    elif kind == "typo":
        d["pursuers"]["sensing"] = {"lamda": 0.25}
    elif kind == "casadi_option":
        d["planner"] = {"options": {"ipopt.no_such_option": 1}}
    return d


@pytest.mark.parametrize(
    ("kind", "extra", "needle"),
    [
        ("not_psd", [], "targets.list[1].w_cov: not positive semidefinite"),
        ("typo", [], "pursuers.sensing.lamda: unknown key"),
        ("casadi_option", [], "planner.options.ipopt.no_such_option: rejected by CasADi ipopt: No such IPOPT option"),
        ("missing_file", [], "no_such.yaml: no such file"),
        ("good", ["--strategy", "bogus"], "argument --strategy: invalid choice"),
        ("good", ["--strategy", "receding", "--horizon", "99"], "--horizon: must not exceed steps"),
        ("good", ["--horizon", "0"], "argument --horizon: must be a positive integer"),
        ("good", ["--horizon", "2"], "--horizon: is used by the receding strategy only"),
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
    assert cli.main(["solve", str(scenario), "-o", str(tmp_path / "taken")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0] == f"error: {tmp_path / 'taken'}: exists and is not a folder"


def test_no_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([])
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: a command is required")


# ---------------------------------------------------------------------------
# interrupts: exit 130, nothing partial


def test_interrupt_during_planning_writes_nothing(tmp_path, monkeypatch, capsys):
    import pursuit_nlp.run

    def interrupted(scenario, progress=None, **kw):
        progress(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(pursuit_nlp.run, "solve", interrupted)
    scenario = write_scenario(tmp_path, tiny())
    out = tmp_path / "results" / "out"
    assert cli.main(["solve", str(scenario), "-o", str(out)]) == 130
    assert capsys.readouterr().err.splitlines() == ["error: interrupted; nothing was written"]
    assert files_in(tmp_path) == ["tiny.yaml"]


def test_interrupt_while_writing_leaves_old_outputs_and_no_partial_file(tmp_path, monkeypatch):
    import pursuit_nlp.plots

    def half_written(result, scenario, outdir, **kw):
        (Path(outdir) / "trajectories.png").write_bytes(b"\x89PNG half")
        raise KeyboardInterrupt

    monkeypatch.setattr(pursuit_nlp.plots, "save_figures", half_written)
    scenario = write_scenario(tmp_path, tiny())
    out = tmp_path / "new" / "deeper" / "out"
    assert cli.main(["solve", str(scenario), "-o", str(out), "--quiet"]) == 130
    assert files_in(tmp_path) == ["tiny.yaml"]  # not even the parent folders remain
    old = tmp_path / "old"
    old.mkdir()
    (old / "result.json").write_text("previous")
    assert cli.main(["solve", str(scenario), "-o", str(old), "--quiet"]) == 130
    assert files_in(old) == ["result.json"] and (old / "result.json").read_text() == "previous"
    assert files_in(tmp_path) == ["old", "tiny.yaml"]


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
        assert proc.wait(timeout=30) == 130
        with contextlib.suppress(OSError):  # EIO once the child has closed the terminal
            while select.select([master], [], [], 0.2)[0]:
                seen += os.read(master, 4096)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert b"error: interrupted; nothing was written" in seen
    assert b"Traceback" not in seen
    assert not out.exists() and files_in(tmp_path) == ["tiny.yaml"]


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
    assert cli.main(["validate", str(scenario)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"error: {scenario}: pursuers.sensing.lamda: unknown key"
    )


# ---------------------------------------------------------------------------
# help, version, entry points


@pytest.mark.parametrize(
    "argv", [["--help"], ["solve", "--help"], ["validate", "--help"], ["check", "--help"]]
)
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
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
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"pursuit-nlp {pn.__version__}"


def test_console_script_is_the_same_command():
    exe = shutil.which("pursuit-nlp", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("the console script is not installed next to this Python")
    proc = subprocess.run(
        [exe, "--version"], check=False, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.strip() == f"pursuit-nlp {pn.__version__}"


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
    ]

"""Bad input through the command line: ``validate`` and ``solve`` alike exit 2 with one
line ``error: <file>: <field path>: <what is wrong>``, no traceback, nothing written."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from factories import small_dict

from pursuit_nlp import cli

Mutation = Callable[[dict[str, Any]], None]


def _set(path: str, value: Any) -> Mutation:
    """A mutation that sets ``a.b[1].c`` to ``value``."""

    def apply(d: dict[str, Any]) -> None:
        node: Any = d
        parts = path.replace("[", ".").replace("]", "").split(".")
        for key in parts[:-1]:
            node = node[int(key)] if key.isdigit() else node[key]
        last = parts[-1]
        if last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value

    return apply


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
    ("u_upper length", _set("pursuers.dynamics.u_upper", [1.0, 1.0, 1.0]), "pursuers.dynamics.u_upper"),
    ("position shape", _set("pursuers.dynamics.position", [[1.0, 0.0]]), "pursuers.dynamics.position"),
    ("s0 length", _set("pursuers.list[0].s0", [0.0]), "pursuers.list[0].s0"),
    ("cells per axis", _set("grid.cells", [10, 10, 10]), "grid.cells"),
    # non-finite numbers
    ("nan x0", _set("targets.list[0].x0", [NAN, 0.0]), "targets.list[0].x0[0]"),
    ("inf w_cov", _set("targets.list[0].w_cov", [[INF, 0.0], [0.0, 1.0]]), "targets.list[0].w_cov[0][0]"),
    ("nan lambda", _set("pursuers.sensing", {"lambda": NAN}), "pursuers.sensing.lambda"),
    # matrices that are not symmetric / not PSD
    ("asymmetric w_cov", _set("targets.list[0].w_cov", [[1.0, 0.5], [0.2, 1.0]]), "targets.list[0].w_cov"),
    ("Table I Sigma_5", _set("targets.list[1].w_cov", [[4.0, 6.0], [6.0, 3.0]]), "targets.list[1].w_cov"),
    ("weight not PSD", _set("control", {"weight": [[1.0, 2.0], [2.0, 1.0]]}), "control.weight"),
    # inverted bounds, starts outside Q
    ("inverted region", _set("region.upper", [2.0, -3.0]), "region.upper[1]"),
    ("inverted input bounds", _set("pursuers.dynamics.u_upper", [1.0, -2.0]), "pursuers.dynamics.u_upper[1]"),
    ("start outside", _set("pursuers.list[1].s0", [0.0, -2.5]), "pursuers.list[1].s0"),
    ("same start", _set("pursuers.list[1].s0", [0.0, 1.0]), "pursuers.list[1].s0"),
    # counts
    ("steps zero", _set("steps", 0), "steps"),
    ("steps float", _set("steps", 2.5), "steps"),
    ("cells negative", _set("grid.cells", [16, -1]), "grid.cells[1]"),
    ("horizon zero", _set("planner", {"horizon": 0}), "planner.horizon"),
    ("horizon past end", _set("planner", {"strategy": "receding", "horizon": 99}), "planner.horizon"),
    ("max_iter zero", _set("planner", {"max_iter": 0}), "planner.max_iter"),
    ("grid too large", _set("grid.cells", [200_000, 200_000]), "grid.cells"),
    # unknown keys and choices
    ("typo lamda", _set("pursuers.sensing", {"lamda": 0.25}), "pursuers.sensing.lamda"),
    ("unknown top key", _set("horizon", 3), "horizon"),
    ("unknown strategy", _set("planner", {"strategy": "mpc"}), "planner.strategy"),
    ("unknown solver", _set("planner", {"solver": "snopt"}), "planner.solver"),
    ("unknown rule", _set("grid.rule", "simpson"), "grid.rule"),
    ("unknown aggregate", _set("aggregate", "max"), "aggregate"),
    ("casadi option", _set("planner", {"options": {"ipopt.no_such_option": 1}}), "planner.options.ipopt.no_such_option"),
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
        assert cli.main(argv) == 2, argv
        captured = capsys.readouterr()
        _one_error_line(captured.err, file, needle)
        assert not out.exists(), argv


@pytest.mark.parametrize(("label", "mutate", "field"), CASES, ids=[c[0] for c in CASES])
def test_bad_value_is_one_line_naming_the_field(tmp_path: Path, capsys, label: str, mutate: Mutation,
                                                field: str) -> None:
    d = copy.deepcopy(small_dict(steps=3, grid={"cells": [16, 16]}))
    mutate(d)
    file = tmp_path / "bad.yaml"
    file.write_text(yaml.safe_dump(d))
    _run_both(capsys, file, tmp_path / "out", f"{field}: ")


@pytest.mark.parametrize(("label", "content", "needle"), RAW, ids=[c[0] for c in RAW])
def test_unreadable_file_is_one_line(tmp_path: Path, capsys, label: str, content: bytes, needle: str) -> None:
    file = tmp_path / "bad.yaml"
    file.write_bytes(content)
    _run_both(capsys, file, tmp_path / "out", needle)
    assert not (tmp_path / "pwned").exists()


def test_missing_file_is_one_line(tmp_path: Path, capsys) -> None:
    _run_both(capsys, tmp_path / "nope.yaml", tmp_path / "out", "no such file")

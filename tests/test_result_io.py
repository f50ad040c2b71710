"""Result files read back trusting nothing (result_io.py): a damaged, truncated, hand-edited
or foreign file is ``not a result file: <what>`` (exit 2 from ``check``), and never makes
the reader allocate more than the file holds."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from factories import tiny

import pursuit_nlp as pn
from pursuit_nlp.exceptions import ResultError
from pursuit_nlp.results import read_result


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[pn.Scenario, Path, dict[str, Any]]:
    folder = tmp_path_factory.mktemp("written")
    sc = pn.load_scenario(tiny())
    res = pn.solve(sc)
    res.to_json(folder / "result.json")
    res.to_npz(folder / "result.npz")
    return sc, folder, json.loads((folder / "result.json").read_text())


def _json(folder: Path, name: str, data: Any) -> Path:
    path = folder / f"{name}.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _edited(doc: dict[str, Any], **changes: Any) -> dict[str, Any]:
    out = json.loads(json.dumps(doc))
    out.update(changes)
    return out


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"horizon": 0}, "horizon is not a positive integer"),
        ({"horizon": "5"}, "horizon is not a positive integer"),
        ({"horizon": True}, "horizon is not a positive integer"),
        ({"timings": [1, 2]}, "timings is not an object of numbers"),
        ({"timings": {"solve_s": "fast"}}, "timings is not an object of numbers"),
        ({"versions": "x"}, "versions is not an object of text"),
        ({"status": 5}, "status is not a list of text"),
        ({"solver_status": ["ok", 3]}, "solver_status is not a list of text"),
        ({"scenario": 7}, "scenario is not text"),
        ({"positions": "abc"}, "positions is not an array of numbers"),
        ({"positions": [[1, 2], [3]]}, "positions is not an array of numbers"),
        ({"control_found": "yes"}, "control_found is not true or false"),
        ({"control_residual": "small"}, "control_residual is not a number"),
    ],
)
def test_a_bad_field_is_named(
    written: tuple[Any, Path, dict[str, Any]], tmp_path: Path, change: dict[str, Any], needle: str
) -> None:
    _, _, doc = written
    with pytest.raises(ResultError, match=needle):
        read_result(_json(tmp_path, "bad", _edited(doc, **change)))


@pytest.mark.parametrize("field", ["strategy", "states", "status", "iterations"])
def test_a_missing_field_is_named(
    written: tuple[Any, Path, dict[str, Any]], tmp_path: Path, field: str
) -> None:
    doc = dict(written[2])
    del doc[field]
    with pytest.raises(ResultError, match=f"'{field}' is missing"):
        read_result(_json(tmp_path, "missing", doc))


@pytest.mark.parametrize(
    "text, needle",
    [
        ("", "the file is empty"),
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
        ("[1, 2, 3]", "not an object"),
        ("{not json", "not JSON"),
        ('{"horizon": 1e999}', "missing|horizon"),
    ],
)
def test_text_that_is_no_result_json(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(ResultError, match=needle):
        read_result(_json(tmp_path, "x", text))


def test_bytes_that_are_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    path.write_bytes(b'{"a": "\xff\xfe"}')
    with pytest.raises(ResultError, match="not UTF-8"):
        read_result(path)


def _npz(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(f"{name}.npy", data)
    return path


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def test_npz_that_is_not_an_archive_or_is_empty(tmp_path: Path) -> None:
    (tmp_path / "a.npz").write_bytes(b"hello")
    (tmp_path / "b.npz").write_bytes(b"")
    with pytest.raises(ResultError, match=r"not an \.npz archive"):
        read_result(tmp_path / "a.npz")
    with pytest.raises(ResultError, match="empty"):
        read_result(tmp_path / "b.npz")


def test_npz_declaring_a_huge_array_is_refused_before_reading_it(
    written: tuple[Any, Path, dict[str, Any]], tmp_path: Path
) -> None:
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**11,)}
    )
    meta = _npy(np.array(json.dumps(written[2])))
    path = _npz(tmp_path / "huge.npz", {"meta": meta, "states": header.getvalue() + b"\0" * 64})
    with pytest.raises(ResultError, match="declares 800,000,000,000 bytes"):
        read_result(path)


def test_npz_holding_objects_or_no_meta(
    written: tuple[Any, Path, dict[str, Any]], tmp_path: Path
) -> None:
    objects = io.BytesIO()
    np.save(objects, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    meta = _npy(np.array(json.dumps(written[2])))
    with pytest.raises(ResultError, match="Python objects"):
        read_result(_npz(tmp_path / "obj.npz", {"meta": meta, "states": objects.getvalue()}))
    with pytest.raises(ResultError, match="no 'meta'"):
        read_result(_npz(tmp_path / "nometa.npz", {"states": _npy(np.zeros(3))}))


def test_the_written_files_read_back_whole(
    written: tuple[pn.Scenario, Path, dict[str, Any]],
) -> None:
    sc, folder, _ = written
    a, b = read_result(folder / "result.json"), read_result(folder / "result.npz")
    np.testing.assert_array_equal(a.positions, b.positions)
    assert b.weights is not None and a.weights is None
    assert max(pn.verify(sc, b).values()) <= 1e-6


@pytest.mark.parametrize("content", ["", "[1]", '{"horizon": 1e999}'])
def test_check_says_not_a_result_file_in_one_line(
    written: tuple[Any, Path, dict[str, Any]], tmp_path: Path, content: str
) -> None:
    sc_path = tmp_path / "tiny.yaml"
    sc_path.write_text(yaml.safe_dump(tiny()))
    bad = _json(tmp_path, "damaged", content)
    done = subprocess.run(
        [sys.executable, "-m", "pursuit_nlp", "check", str(bad), str(sc_path)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a result file" in lines[0]

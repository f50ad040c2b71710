"""The one writer (files.py): a file written whole or not at all, output folders staged and
moved in at the end, one permission rule, and what killed runs left swept away."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from references import files_in, plain_mode

from pursuit_nlp.files import file_mode, folder_mode, staged_folder, write_file

#: What the result writers write: JSON text, and an NPZ archive (several kB each).
PAYLOAD = {"positions": np.linspace(0.0, 1.0, 600).tolist()}


def _json(f: Any) -> None:
    f.write(json.dumps(PAYLOAD).encode())


def _npz(f: Any) -> None:
    np.savez(f, positions=np.asarray(PAYLOAD["positions"]))


class _Interrupted(Exception):
    pass


class _FailingFile:
    """A file that lets ``limit`` bytes through, flushes them, then raises ``exc``."""

    def __init__(self, f: Any, limit: int, exc: BaseException) -> None:
        self._f, self._left, self._exc = f, limit, exc
        self.written = 0

    def write(self, data: bytes) -> int:
        if len(data) > self._left:
            self._f.write(data[: self._left])
            self._f.flush()
            self.written = os.fstat(self._f.fileno()).st_size
            raise self._exc
        self._left -= len(data)
        return self._f.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


@pytest.mark.parametrize(
    "exc", [_Interrupted("disk full"), KeyboardInterrupt()], ids=["error", "ctrl-c"]
)
@pytest.mark.parametrize("writer", [_json, _npz], ids=["json", "npz"])
@pytest.mark.parametrize("existing", [False, True], ids=["new", "replacing"])
def test_an_interrupted_write_leaves_no_partial_file(
    tmp_path: Path, exc: BaseException, writer: Any, existing: bool
) -> None:
    """The writer callback fails half-way: no target file (or the old one, intact), no
    temporary file."""
    target = tmp_path / "result"
    if existing:
        target.write_bytes(b"old result")
    files: list[_FailingFile] = []

    def half(f: Any) -> None:
        files.append(_FailingFile(f, 200, exc))
        writer(files[-1])

    with pytest.raises(type(exc)):
        write_file(target, half)
    assert files and files[0].written > 0  # it did fail mid-write, with bytes on disk
    if existing:
        assert files_in(tmp_path) == ["result"] and target.read_bytes() == b"old result"
    else:
        assert files_in(tmp_path) == []


def test_a_written_file_is_whole_and_has_a_normal_mode(tmp_path: Path) -> None:
    target = tmp_path / "result.json"
    assert write_file(target, _json) == target
    assert json.loads(target.read_text()) == PAYLOAD
    assert files_in(tmp_path) == ["result.json"]
    # the mode of a normally created file (mkstemp alone would give 0600)
    assert stat.S_IMODE(target.stat().st_mode) == plain_mode(tmp_path) == file_mode(tmp_path / "x")
    # a replaced file keeps its mode
    target.chmod(0o640)
    write_file(target, _npz)
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert np.load(target)["positions"].size == 600


def test_a_missing_folder_is_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError) as info:
        write_file(tmp_path / "nope" / "result.json", _json)
    assert info.value.filename == str(tmp_path / "nope" / "result.json")


def test_folders_are_created_with_0777_less_the_umask(tmp_path: Path) -> None:
    umask = os.umask(0o027)
    try:
        assert folder_mode() == 0o750
        with staged_folder(tmp_path / "out") as tmp:
            (tmp / "a.txt").write_text("a")
        assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o750
    finally:
        os.umask(umask)


def test_a_staged_folder_appears_whole_at_the_end(tmp_path: Path) -> None:
    out = tmp_path / "new" / "deeper" / "out"
    with staged_folder(out) as tmp:
        assert tmp.parent == out.parent and tmp.name.startswith(".out.")
        (tmp / "result.json").write_text("{}")
        assert not out.exists()  # nothing until the block ends
    assert files_in(out) == ["result.json"]
    assert files_in(out.parent) == ["out"]  # the staging folder is gone


def test_a_rerun_replaces_its_outputs_and_removes_stale_ones(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "figure.png").write_text("stale")
    (out / "result.json").write_text("old")
    (out / "episodes").mkdir()
    (out / "episodes" / "old.csv").write_text("old")
    managed = ("result.json", "figure.png", "episodes")
    with staged_folder(out, managed) as tmp:
        (tmp / "result.json").write_text("new")
        (tmp / "episodes").mkdir()
        (tmp / "episodes" / "new.csv").write_text("new")
    assert files_in(out) == ["episodes", "notes.txt", "result.json"]
    assert (out / "result.json").read_text() == "new" and (out / "notes.txt").read_text() == "mine"
    assert files_in(out / "episodes") == ["new.csv"]
    assert files_in(tmp_path) == ["out"]


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(28, "No space left on device")])
def test_an_interrupted_staged_folder_leaves_the_old_outputs_and_nothing_partial(
    tmp_path: Path, exc: BaseException
) -> None:
    """The block writes half a figure, then is interrupted (or fails): a new output folder
    does not appear, not even its parent folders; an old one keeps its files as they were."""
    out = tmp_path / "new" / "deeper" / "out"
    with pytest.raises(type(exc)), staged_folder(out, ("result.json", "figure.png")) as tmp:
        (tmp / "figure.png").write_bytes(b"\x89PNG half")
        raise exc
    assert files_in(tmp_path) == []
    old = tmp_path / "old"
    old.mkdir()
    (old / "result.json").write_text("previous")
    with pytest.raises(type(exc)), staged_folder(old, ("result.json", "figure.png")) as tmp:
        (tmp / "result.json").write_text("new")
        (tmp / "figure.png").write_bytes(b"\x89PNG half")
        raise exc
    assert files_in(old) == ["result.json"] and (old / "result.json").read_text() == "previous"
    assert files_in(tmp_path) == ["old"]


def _dead_pid() -> int:
    """The pid of a process that has ended."""
    out = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    return int(out.stdout)


def test_files_staged_by_a_killed_run_are_swept(tmp_path: Path) -> None:
    """A run killed outright (``kill -9``) leaves its staging folder and temporary files,
    named after its pid: the next run into the same folder removes them, not those of a
    process still alive."""
    dead, alive = _dead_pid(), os.getpid()
    (tmp_path / f".out.{dead}.abcd1234.tmp").mkdir()
    (tmp_path / f".out.{dead}.abcd1234.tmp" / "result.json").write_text("half")
    (tmp_path / f".out.{alive}.efgh5678.tmp").mkdir()
    (tmp_path / f".result.json.{dead}.ijkl9012.part").write_text("half")
    (tmp_path / f".result.json.{alive}.mnop3456.part").write_text("half")
    (tmp_path / ".hidden").write_text("mine")
    with staged_folder(tmp_path / "out") as tmp:
        (tmp / "a.txt").write_text("a")
    assert not (tmp_path / f".out.{dead}.abcd1234.tmp").exists()
    assert (tmp_path / f".out.{alive}.efgh5678.tmp").exists()
    write_file(tmp_path / "result.json", _json)
    assert files_in(tmp_path) == sorted(
        [
            ".hidden",
            f".out.{alive}.efgh5678.tmp",
            f".result.json.{alive}.mnop3456.part",
            "out",
            "result.json",
        ]
    )

"""Reading result files back, trusting nothing in them.

A result file may be damaged, truncated, hand-edited or not a result at all.  These
readers turn every such case into one :class:`~pursuit_nlp.exceptions.ResultError` that
says what is wrong ("not a result file: ..."), and never let a file make the reader
allocate more than the file holds: a JSON document is read to a bounded size and depth,
an ``.npz`` archive's arrays are checked against their stored sizes before they are read.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ResultError

__all__ = ["MAX_RESULT_BYTES", "check_fields", "load_json", "load_npz"]

#: Largest result file read (bytes).
MAX_RESULT_BYTES = 4 * 1024**3


def _not_a_result(what: str) -> ResultError:
    return ResultError(f"not a result file: {what}")


def _size(path: Path) -> int:
    try:
        info = path.stat()
    except OSError as exc:
        raise ResultError(exc.strerror or "cannot be read") from None
    if not path.is_file():
        raise ResultError("is not a file")
    if info.st_size > MAX_RESULT_BYTES:
        raise _not_a_result(f"{info.st_size:,} bytes, more than a result may have")
    if info.st_size == 0:
        raise _not_a_result("the file is empty")
    return info.st_size


def load_json(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON object of a ``result.json``."""
    file = Path(path)
    _size(file)
    try:
        data = json.loads(file.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise _not_a_result("not UTF-8 text") from None
    except RecursionError:
        raise _not_a_result("the JSON is nested too deeply") from None
    except ValueError as exc:
        raise _not_a_result(f"not JSON ({str(exc)[:80]})") from None
    if not isinstance(data, dict):
        raise _not_a_result(f"the JSON is a {type(data).__name__}, not an object")
    return data


def _member_array(archive: zipfile.ZipFile, name: str) -> np.ndarray:
    """Array ``name`` of an ``.npz`` archive, read only if its header fits its stored size."""
    info = archive.getinfo(f"{name}.npy")
    with archive.open(info) as f:
        version = np.lib.format.read_magic(f)
        readers = {
            (1, 0): np.lib.format.read_array_header_1_0,
            (2, 0): np.lib.format.read_array_header_2_0,
        }
        if version not in readers:
            raise _not_a_result(f"array {name} has an unknown format {version}")
        shape, _, dtype = readers[version](f)
        if dtype.hasobject:
            raise _not_a_result(f"array {name} holds Python objects")
        need = math.prod(shape) * dtype.itemsize
        if need > info.file_size:
            raise _not_a_result(
                f"array {name} declares {need:,} bytes but holds {info.file_size:,}"
            )
    with archive.open(info) as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def load_npz(
    path: str | os.PathLike[str], names: tuple[str, ...]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and the arrays (those of ``names`` the archive holds) of a ``result.npz``."""
    file = Path(path)
    _size(file)
    try:
        with zipfile.ZipFile(file) as archive:
            held = {n.removesuffix(".npy") for n in archive.namelist()}
            if "meta" not in held:
                raise _not_a_result("the archive has no 'meta'")
            meta = json.loads(str(_member_array(archive, "meta")))
            arrays = {n: _member_array(archive, n) for n in names if n in held}
    except ResultError:
        raise
    except zipfile.BadZipFile:
        raise _not_a_result("not an .npz archive") from None
    except (OSError, ValueError, EOFError, KeyError, RecursionError, MemoryError) as exc:
        raise _not_a_result(f"a damaged archive ({str(exc)[:80]})") from None
    if not isinstance(meta, dict):
        raise _not_a_result("its metadata is not a JSON object")
    return meta, arrays


_TEXT = ("scenario", "strategy", "solver")
_TEXT_LISTS = ("solver_status", "status", "fallback")


def check_fields(meta: dict[str, Any]) -> None:
    """Raise ResultError unless the metadata's fields have the types a result writes."""
    for key in (*_TEXT, "horizon", *_TEXT_LISTS):
        if key not in meta:
            raise _not_a_result(f"the field {key!r} is missing")
    for key in _TEXT:
        if not isinstance(meta[key], str):
            raise _not_a_result(f"{key} is not text")
    horizon = meta["horizon"]
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise _not_a_result("horizon is not a positive integer")
    for key in (*_TEXT_LISTS, "solved_by"):
        value = meta.get(key, [])  # solved_by: not in files of earlier versions
        if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
            raise _not_a_result(f"{key} is not a list of text")
    for key, kind in (("timings", (int, float)), ("versions", (str,))):
        value = meta.get(key, {})
        if not isinstance(value, dict) or not all(
            isinstance(v, kind) and not isinstance(v, bool) for v in value.values()
        ):
            raise _not_a_result(
                f"{key} is not an object of {'numbers' if key == 'timings' else 'text'}"
            )
    residual = meta.get("control_residual", 0.0)
    if residual is not None and (
        isinstance(residual, bool) or not isinstance(residual, int | float)
    ):
        raise _not_a_result("control_residual is not a number")
    if not isinstance(meta.get("control_found", True), bool):
        raise _not_a_result("control_found is not true or false")

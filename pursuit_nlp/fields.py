"""Readers of scenario values: each checks one raw YAML value and names its field on error.

Every reader takes the raw value and the field's dotted path (``targets.list[4].w_cov``)
and returns a checked value or raises :class:`~pursuit_nlp.exceptions.ScenarioError`
whose message starts with that path.
"""

from __future__ import annotations

import datetime
import difflib
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .exceptions import ScenarioError
from .values import frozen_array

__all__ = [
    "big",
    "choice",
    "digits",
    "integer",
    "join",
    "kind",
    "mapping",
    "matrix",
    "number",
    "one_line",
    "psd",
    "show",
    "vector",
]

#: Tolerance of the symmetry check (relative to the matrix's largest entry).
_SYM_TOL = 1e-9
#: Longest text quoted back in an error message.
_SHOW_MAX = 40


def one_line(text: str) -> str:
    """Text on one line, its runs of white space collapsed."""
    return " ".join(str(text).split())


def mapping(
    data: Any, path: str, required: tuple[str, ...], optional: tuple[str, ...]
) -> Mapping[str, Any]:
    """``data`` checked to be a mapping with string keys, all ``required`` ones and no key
    outside ``required + optional`` (an unknown key names the closest valid one)."""
    if not isinstance(data, Mapping):
        raise ScenarioError(path, f"must be a mapping, not {kind(data)}")
    valid = required + optional
    for key in data:
        if not isinstance(key, str):
            what = "keys" if path else "top-level keys"
            raise ScenarioError(path, f"{what} must be strings, not {show(key)}")
        if key not in valid:
            listed = ", ".join(sorted(valid)) if valid else "none"
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ScenarioError(
                join(path, one_line(key)[:_SHOW_MAX]), f"unknown key ({hint}valid keys: {listed})"
            )
    for key in required:
        if key not in data:
            raise ScenarioError(join(path, key), "is required")
    return data


def join(path: str, key: str | int) -> str:
    """The path of ``key`` inside ``path``: ``a.b``, or ``a[3]`` for a list index."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def kind(value: Any) -> str:
    """What a value is, in words (``"a string"``, ``"a list"``, ``"null"``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (bytes, bytearray)):
        return "binary data"
    if isinstance(value, (datetime.date, datetime.datetime)):
        return "a date"
    return type(value).__name__


def show(value: Any) -> str:
    """A value quoted back in a message: scalars as written (shortened), others by kind."""
    if isinstance(value, str):
        text = value if len(value) <= _SHOW_MAX else value[: _SHOW_MAX - 3] + "..."
        return repr(text)
    if isinstance(value, bool) or value is None:
        return kind(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        count = digits(value)
        return str(value) if count <= _SHOW_MAX else f"an integer of {count} digits"
    return kind(value)


def digits(n: int) -> int:
    """Decimal digits of ``n`` without ``str(n)``, which Python refuses past 4300 digits."""
    n = abs(n)
    if n < 10**_SHOW_MAX:
        return len(str(n))
    estimate = int(n.bit_length() * math.log10(2))  # the digit count is estimate or estimate + 1
    return estimate + 1 if n >= 10**estimate else estimate


def number(value: Any, path: str) -> float:
    """A finite number (a quoted number gets a hint)."""
    if isinstance(value, str) and _looks_numeric(value):
        raise ScenarioError(
            path, f"must be a number, not the string {show(value)} (remove the quotes)"
        )
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(path, f"must be a number, not {kind(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise ScenarioError(path, f"must be finite, not {show(value)}") from None
    if not math.isfinite(x):
        raise ScenarioError(path, f"must be finite, not {x}")
    return x


def _looks_numeric(text: str) -> bool:
    """Whether a string spells a finite number (the user quoted it, or YAML 1.1 read it as text)."""
    try:
        x = float(text)
    except ValueError:
        return False
    return math.isfinite(x)


def integer(value: Any, path: str, minimum: int, maximum: int | None = None) -> int:
    """An integer of at least ``minimum`` and, when given, at most ``maximum`` (not a
    boolean, not a float)."""
    if isinstance(value, bool) or not isinstance(value, int):
        shown = show(value) if isinstance(value, float) else kind(value)
        raise ScenarioError(path, f"must be an integer, not {shown}")
    if value < minimum:
        raise ScenarioError(path, f"must be at least {minimum}, not {show(value)}")
    if maximum is not None and value > maximum:
        raise ScenarioError(path, f"must be at most {maximum:,}, not {show(value)}")
    return int(value)


def choice(value: Any, path: str, choices: tuple[str, ...]) -> str:
    """One of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ScenarioError(path, f"must be one of {', '.join(choices)}, not {show(value)}")
    return value


def vector(value: Any, path: str, length: int | None = None, why: str = "") -> np.ndarray:
    """A non-empty list of numbers, of ``length`` entries when given (``why`` says why)."""
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(path, f"must be a list of numbers, not {kind(value)}")
    if not value:
        raise ScenarioError(path, "must not be empty")
    v = np.array([number(x, f"{path}[{i}]") for i, x in enumerate(value)])
    if length is not None and v.size != length:
        because = f" ({why})" if why else ""
        raise ScenarioError(path, f"must have length {length}{because}, not {v.size}")
    return frozen_array(v)


def matrix(
    value: Any, path: str, shape: tuple[int | None, int | None] = (None, None), why: str = ""
) -> np.ndarray:
    """A matrix given as a list of rows of one length, of ``shape`` where an entry is given."""
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(path, f"must be a matrix (a list of rows), not {kind(value)}")
    if not value:
        raise ScenarioError(path, "must not be empty")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, (list, tuple)):
            raise ScenarioError(
                f"{path}[{i}]", f"must be a row (a list of numbers), not {kind(row)}"
            )
        if not row:
            raise ScenarioError(f"{path}[{i}]", "must not be empty")
        rows.append([number(x, f"{path}[{i}][{j}]") for j, x in enumerate(row)])
        if len(rows[i]) != len(rows[0]):
            raise ScenarioError(
                f"{path}[{i}]",
                f"has {len(rows[i])} entries but row 0 has {len(rows[0])} (rows must be of one length)",
            )
    M = np.array(rows)
    because = f" ({why})" if why else ""
    n_rows, n_cols = shape
    if n_cols is None and n_rows is not None and M.shape[0] != n_rows:
        raise ScenarioError(path, f"must have {n_rows} rows{because}, not {M.shape[0]}")
    want = tuple(M.shape[k] if s is None else s for k, s in enumerate(shape))
    if M.shape != want:
        raise ScenarioError(
            path, f"must be {want[0]} x {want[1]}{because}, not {M.shape[0]} x {M.shape[1]}"
        )
    return frozen_array(M)


def psd(value: Any, path: str, size: int, why: str = "") -> np.ndarray:
    """A symmetric positive semidefinite ``size x size`` matrix (symmetrised)."""
    M = matrix(value, path, (size, size), why)
    # Work on M / scale: its entries lie in [-1, 1], so nothing overflows however large M is.
    scale = max(1.0, float(np.max(np.abs(M))))
    S = M / scale
    if not np.allclose(S, S.T, rtol=0.0, atol=_SYM_TOL):
        i, j = np.unravel_index(int(np.argmax(np.abs(S - S.T))), S.shape)
        raise ScenarioError(
            path, f"not symmetric (entry [{i}][{j}] is {M[i, j]:g} but [{j}][{i}] is {M[j, i]:g})"
        )
    S = 0.5 * (S + S.T)
    try:
        eig = np.linalg.eigvalsh(S)
    except np.linalg.LinAlgError:
        raise ScenarioError(path, "eigenvalues cannot be computed") from None
    if eig[0] < -1e-9:
        shown = ", ".join(f"{e * scale:.3g}" for e in eig)
        raise ScenarioError(path, f"not positive semidefinite (eigenvalues {shown})")
    return frozen_array(0.5 * M + 0.5 * M.T)


def big(n: int) -> str:
    """A count for a message: ``1,234,567``, or ``1e+42`` past fifteen digits."""
    return f"{n:,}" if n < 10**15 else f"1e+{digits(n) - 1}"

"""Immutable values: read-only arrays, frozen option mappings and stable fingerprints.

A validated scenario is a value: two scenarios with the same content are equal, hash
alike and share every cache (the compiled objective, the NLPs, the campaign workers'
state), whatever object or file they came from.  :func:`fingerprint` gives that content a
stable name (SHA-256 of a canonical encoding: the same on every machine and in every
process, unlike ``hash``), and :class:`Value` makes equality and hashing use it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Iterator, Mapping
from functools import cached_property
from typing import Any

import numpy as np

__all__ = ["FrozenDict", "Value", "fingerprint", "freeze", "frozen_array", "thaw"]


class FrozenDict(Mapping[str, Any]):
    """A read-only mapping that pickles (for worker processes) and compares by content."""

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, Any] | None = None) -> None:
        object.__setattr__(self, "_data", dict(data or {}))

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("a FrozenDict cannot be changed")

    def __reduce__(self) -> tuple[Any, ...]:
        return (FrozenDict, (self._data,))

    def __repr__(self) -> str:
        return f"FrozenDict({self._data!r})"

    def __hash__(self) -> int:
        return hash(fingerprint(self))


def frozen_array(a: Any) -> np.ndarray:
    """A read-only float64 copy of ``a``."""
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


def freeze(value: Any) -> Any:
    """``value`` with every mapping made read-only and every list a tuple, recursively."""
    if isinstance(value, Mapping):
        return FrozenDict({k: freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    return value


def thaw(value: Any) -> Any:
    """The inverse of :func:`freeze`: plain dicts and lists (what CasADi's options take)."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [thaw(v) for v in value]
    return value


def _encode(value: Any, out: list[bytes]) -> None:
    """Append a canonical, type-tagged encoding of ``value`` to ``out``."""
    if value is None or isinstance(value, bool):
        out.append(f"<{value}>".encode())
    elif isinstance(value, (int, np.integer)):
        out.append(f"i{int(value)};".encode())
    elif isinstance(value, (float, np.floating)):
        x = float(value)
        out.append(f"f{x.hex() if math.isfinite(x) else repr(x)};".encode())
    elif isinstance(value, str):
        data = value.encode()
        out.append(f"s{len(data)}:".encode() + data)
    elif isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        out.append(f"a{a.dtype.str}{a.shape}:".encode() + a.tobytes())
    elif isinstance(value, Mapping):
        out.append(f"m{len(value)}(".encode())
        for k in sorted(value, key=repr):
            _encode(k, out)
            _encode(value[k], out)
        out.append(b")")
    elif isinstance(value, (list, tuple)):
        out.append(f"l{len(value)}(".encode())
        for v in value:
            _encode(v, out)
        out.append(b")")
    elif isinstance(value, Value):
        # its own digest, kept with it: a scenario's parts are digested once, not per key
        out.append(f"v{type(value).__name__}:{value.fingerprint};".encode())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        _encode_fields(value, out)
    else:
        raise TypeError(f"cannot fingerprint a {type(value).__name__}")


def _encode_fields(value: Any, out: list[bytes]) -> None:
    """The encoding of a dataclass: its type's name and the fields it compares."""
    out.append(f"d{type(value).__name__}(".encode())
    for f in dataclasses.fields(value):
        if f.compare:
            _encode(f.name, out)
            _encode(getattr(value, f.name), out)
    out.append(b")")


def fingerprint(*parts: Any) -> str:
    """A stable hexadecimal digest of ``parts`` (numbers, strings, arrays, mappings,
    sequences and dataclasses, nested); equal content gives equal digests."""
    out: list[bytes] = []
    _encode(parts, out)
    return hashlib.sha256(b"".join(out)).hexdigest()


class Value:
    """Equality and hashing by content, for frozen dataclasses holding arrays.

    Subclasses are ``@dataclass(frozen=True, eq=False)``: the generated ``__eq__`` would
    compare arrays element-wise (and raise); fields declared with ``compare=False`` (such
    as where a scenario was read from) are left out of the content.
    """

    @cached_property
    def fingerprint(self) -> str:
        """Digest of the content (see :func:`fingerprint`)."""
        out: list[bytes] = []
        _encode_fields(self, out)
        return hashlib.sha256(b"".join(out)).hexdigest()

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self.fingerprint == other.fingerprint  # type: ignore[attr-defined, no-any-return]

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # unpickling (a worker process, Dask) makes arrays writeable again: freeze them
        for value in state.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        self.__dict__.update(state)

"""A CasADi solver called through its buffer interface: in-place arrays, no conversion.

The window NLPs are re-solved hundreds of times per run with a thousand or more
parameters; a call with NumPy arguments converts every entry each time, which costs more
than an SQP iteration of a one-step window.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["BufferedSolver", "CallStats"]


class BufferedSolver:
    """A CasADi solver called through its buffer interface.

    Its inputs and outputs are the arrays of ``io``, read and written in place: a call with
    NumPy arguments converts every entry, which for a thousand parameters costs more than
    an SQP iteration.
    """

    def __init__(self, solver: ca.Function) -> None:
        self.io = {name: np.zeros(solver.nnz_in(i)) for i, name in enumerate(solver.name_in())}
        self.io.update(
            {name: np.zeros(solver.nnz_out(i)) for i, name in enumerate(solver.name_out())}
        )
        self._buffer, self._trigger = solver.buffer()
        # (CasADi's stubs spell out the C signature (pointer, size); Python passes a memoryview)
        for i, name in enumerate(solver.name_in()):
            self._buffer.set_arg(i, memoryview(self.io[name]))  # type: ignore[call-arg, arg-type]
        for i, name in enumerate(solver.name_out()):
            self._buffer.set_res(i, memoryview(self.io[name]))  # type: ignore[call-arg, arg-type]
        self._raw: dict[str, Any] | None = None  # the buffer's statistics after the last call
        self._before: dict[str, Any] = {}  # and before it
        self._counters: frozenset[str] | None = None  # which of them add up over the calls
        self._stats: CallStats | None = None

    def evaluate(self) -> None:
        """Solve with the current ``io`` inputs; the outputs land in ``io``."""
        self._stats = None
        self._trigger()
        try:
            raw = self._buffer.stats()
        except RuntimeError:
            return
        if self._raw is not None:
            self._before = self._raw
        self._raw = raw
        if self._counters is None:
            self._counters = frozenset(
                key
                for key, value in raw.items()
                if key.startswith(("t_wall_", "t_proc_", "n_call_"))
                and isinstance(value, (int, float))
            )
        self._stats = CallStats(raw, self._before, self._counters)

    def stats(self) -> CallStats:
        """Statistics of the last :meth:`evaluate` (RuntimeError when the solver gave none)."""
        if self._stats is None:
            raise RuntimeError("no statistics for the last solve")
        return self._stats


class CallStats(Mapping[str, Any]):
    """One call's share of a buffer's statistics, read-only: its timers and call counters add
    up over the calls, so each is read as the difference to the call before (when asked
    for: most callers read the status and the iteration count, not the thirty timers).
    ``dict(stats)`` makes a plain copy.  It stays that call's after later calls."""

    def __init__(self, raw: dict[str, Any], before: dict[str, Any], counters: frozenset[str]):
        self._raw, self._before, self._counters = raw, before, counters

    def __getitem__(self, key: str) -> Any:
        value = self._raw[key]
        return value - self._before.get(key, 0) if key in self._counters else value

    def __iter__(self) -> Iterator[str]:
        return iter(self._raw)

    def __len__(self) -> int:
        return len(self._raw)

    def __repr__(self) -> str:
        return f"CallStats({dict(self)!r})"

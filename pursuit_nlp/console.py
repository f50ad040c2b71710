"""What the command line says and how it stops: exit statuses, one-line errors, signals.

Ctrl-C (SIGINT), SIGTERM (``kill``, ``timeout``, a CI cancel) and SIGHUP (a closed
terminal) all stop a command the same way: :func:`signals_stop` makes each raise
:class:`Interrupted` in the main thread, which unwinds the run (staged outputs are
removed on the way) to one line on stderr and exit status ``128 + signal``.  CasADi
checks for signals during a solve and stops it; if a solver swallows the interrupt and
returns a status instead, :func:`raise_pending` (called after every step) raises it.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import sys
from collections.abc import Iterator
from types import FrameType
from typing import TextIO

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_FAILED",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "SIGNALS",
    "Interrupted",
    "exit_status",
    "print_error",
    "raise_pending",
    "signals_stop",
]

#: Exit statuses: solved; not converged (or a check failed); bad input; an internal error
#: (a bug: please report it); interrupted (SIGINT).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: The signals that stop a command cleanly.
SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s)


class Interrupted(KeyboardInterrupt):
    """A stop asked for by a signal (a ``KeyboardInterrupt``, so that everything that
    cleans up after Ctrl-C cleans up after SIGTERM and SIGHUP too)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_pending: list[int] = []


def _handler(signum: int, frame: FrameType | None) -> None:
    _pending.append(signum)
    raise Interrupted(signum)


def raise_pending() -> None:
    """Raise the interrupt of a signal that arrived but did not stop the run by itself."""
    if _pending:
        raise Interrupted(_pending[0])


class _WithoutInterruptWarnings(io.TextIOBase):
    """A text stream that passes everything on except CasADi's warning that a solve was
    interrupted: the command says so itself, in its one line."""

    _WARNING = re.compile(r"CasADi - .*WARNING\(\"KeyboardInterruptException\"\)")

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self._line = ""

    def write(self, text: str) -> int:
        if self._line or text.startswith("CasADi - "):
            self._line += text
            if "\n" not in self._line:
                return len(text)
            text, self._line = self._line, ""
            if self._WARNING.search(text):
                return len(text)
        self.stream.write(text)
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return self.stream.isatty()

    def fileno(self) -> int:
        return self.stream.fileno()


@contextlib.contextmanager
def signals_stop() -> Iterator[None]:
    """For the block, SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (main thread
    only), and CasADi's own warning of an interrupted solve is not printed."""
    try:
        old = {s: signal.signal(s, _handler) for s in SIGNALS}
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    _pending.clear()
    stderr, sys.stderr = sys.stderr, _WithoutInterruptWarnings(sys.stderr)
    try:
        yield
    finally:
        sys.stderr = stderr
        for s, h in old.items():
            signal.signal(s, h)


def exit_status(exc: BaseException) -> int:
    """The exit status of an interrupt: ``128 + signal``."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def print_error(message: str, file: str | os.PathLike[str] | None = None, path: str = "") -> None:
    """One line on stderr: ``error: <file>: <path>: <message>`` (empty parts left out)."""
    parts = [os.fspath(file)] if file is not None else []
    parts += [path] if path else []
    line = ": ".join([*parts, message])
    print("error: " + " ".join(line.split()), file=sys.stderr)

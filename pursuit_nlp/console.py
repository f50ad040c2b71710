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
    "deferred",
    "exit_status",
    "pending",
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
_deferring: list[bool] = []


def _handler(signum: int, frame: FrameType | None) -> None:
    _pending.append(signum)
    if not _deferring:
        raise Interrupted(signum)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A stopping signal that arrives in the block is raised when the block ends, not
    inside it: for code that turns an exception raised in its midst into an error of its
    own (matplotlib's drawing does)."""
    _deferring.append(True)
    try:
        yield
    finally:
        _deferring.pop()
    if not _deferring:
        raise_pending()


def pending() -> Interrupted | None:
    """The interrupt of the first stopping signal that arrived, if any (for code that must
    tell which signal stopped a solve that CasADi ended with an error of its own)."""
    return Interrupted(_pending[0]) if _pending else None


def raise_pending() -> None:
    """Raise the interrupt of a signal that arrived but did not stop the run by itself."""
    interrupt = pending()
    if interrupt is not None:
        raise interrupt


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
def signals_stop(final: bool = False) -> Iterator[None]:
    """For the block, SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (main thread
    only), and CasADi's own warning of an interrupted solve is not printed.

    ``final``: the block is the whole process's work (the command line): after it the
    signals are ignored, not given back their default action, so that one arriving while
    the interpreter shuts down cannot kill a run that has finished.
    """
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
            signal.signal(s, signal.SIG_IGN if final else h)


def exit_status(exc: BaseException) -> int:
    """The exit status of an interrupt: ``128 + signal``."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def print_error(message: str, file: str | os.PathLike[str] | None = None, path: str = "") -> None:
    """One line on stderr: ``error: <file>: <path>: <message>`` (empty parts left out)."""
    parts = [os.fspath(file)] if file is not None else []
    parts += [path] if path else []
    line = ": ".join([*parts, message])
    print("error: " + " ".join(line.split()), file=sys.stderr)

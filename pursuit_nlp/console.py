"""What the command line says: its exit statuses and its one-line errors."""

from __future__ import annotations

import os
import sys

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "print_error"]

#: Exit statuses: solved; not converged (or a check failed); bad input; interrupted.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def print_error(message: str, file: str | os.PathLike[str] | None = None, path: str = "") -> None:
    """One line on stderr: ``error: <file>: <path>: <message>`` (empty parts left out)."""
    parts = [os.fspath(file)] if file is not None else []
    parts += [path] if path else []
    line = ": ".join([*parts, message])
    print("error: " + " ".join(line.split()), file=sys.stderr)

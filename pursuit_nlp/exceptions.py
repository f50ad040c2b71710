"""The exception family of pursuit-nlp.

Every error the package raises on purpose derives from :class:`PursuitError`, so
that a caller can catch the package's errors without catching everybody else's.

``PursuitError``
    ``ScenarioError`` (also a :class:`ValueError`) -- a scenario value is invalid;
    the message starts with the field's path, e.g.
    ``targets.list[4].w_cov: not positive semidefinite (eigenvalues -2.52, 9.52)``.
    ``ResultError`` -- a result file does not match what it claims to be.

``InvariantError`` (a :class:`RuntimeError`, not a ``PursuitError``) -- one of the package's
own promises failed (a belief that is not a distribution, say): a bug, never the user's
input; the command line reports it as an internal error and writes nothing.

A solver that does not converge is *not* an exception: it is a status on the
result (see :mod:`pursuit_nlp.status`) and a :class:`SolverWarning`.
"""

from __future__ import annotations

__all__ = ["InvariantError", "PursuitError", "ResultError", "ScenarioError", "SolverWarning"]


class PursuitError(Exception):
    """Base class of every error raised by pursuit-nlp."""


class ScenarioError(PursuitError, ValueError):
    """An invalid scenario value.

    Parameters
    ----------
    path
        Dotted path of the offending field, e.g. ``"pursuers.list[1].s0"``;
        empty for the document as a whole.
    message
        What is wrong, in a few words.
    """

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


class ResultError(PursuitError, ValueError):
    """A result file that cannot be read back, or that contradicts its scenario."""


class InvariantError(RuntimeError):
    """A promise of the package does not hold for what it computed; the message says which."""


class SolverWarning(UserWarning):
    """Issued when a solve did not converge; the result records the status."""

"""Range sensing (eq. 6) and joint detection by the fleet (eq. 8): the one home of both.

The formulas are written once, over an array module ``xp`` that is either :mod:`numpy`
(evaluation, beliefs, Monte Carlo) or :mod:`casadi` (the symbolic objective), so the
value the optimiser sees and the value the library reports are the same expression.
On a tensor grid the sensor factorises over the axes,
``f0 exp(-lambda |q - p|^2) = f0 prod_a exp(-lambda (q_a - p_a)^2)``;
:func:`sensing_on_grid` uses that to take one ``exp`` per pursuer and axis value.
The objective's hand-written derivatives (:mod:`pursuit_nlp.objective`) are checked
against these functions by the tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np

__all__ = [
    "footprint_radius",
    "joint_detection",
    "joint_detection_at",
    "miss_probability",
    "sensing_function",
    "sensing_on_grid",
]


def sensing_function(d2: Any, lam: Any, f0: Any = 1.0, xp: ModuleType = np) -> Any:
    """Detection probability of one sensor at squared distance ``d2`` (eq. 6).

    .. math:: f(d) = f_0 \\, e^{-\\lambda d^2}

    Parameters
    ----------
    d2
        Squared distance ``||q - p||^2`` (array or CasADi expression).
    lam
        Decay rate ``lambda > 0``.
    f0
        Peak probability, ``0 < f0 <= 1``.
    xp
        ``numpy`` or ``casadi``: the module whose ``exp`` is used.
    """
    return f0 * xp.exp(-lam * d2)


def miss_probability(probabilities: Sequence[Any]) -> Any:
    """Probability that no sensor detects, ``prod_i (1 - f_i)``, for independent sensors
    (the complement of eq. 8; the likelihood of a missed detection)."""
    miss: Any = 1.0
    for f in probabilities:
        miss = miss * (1.0 - f)
    return miss


def joint_detection(
    d2: Sequence[Any],
    lams: Sequence[Any] | np.ndarray,
    f0s: Sequence[Any] | np.ndarray,
    xp: ModuleType = np,
) -> Any:
    """Probability that at least one of ``n`` independent sensors detects (eq. 8).

    .. math:: \\mathcal{F}(q, p) = 1 - \\prod_{i=1}^n \\bigl(1 - f_i(\\|q - p_i\\|)\\bigr)

    Parameters
    ----------
    d2
        One squared distance (array or expression) per pursuer.
    lams, f0s
        The pursuers' sensing constants (numbers or expressions).
    xp
        ``numpy`` or ``casadi``.
    """
    probs = [sensing_function(d, lam, f0, xp) for d, lam, f0 in zip(d2, lams, f0s, strict=True)]
    return 1.0 - miss_probability(probs)


def joint_detection_at(
    points: np.ndarray, positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray
) -> np.ndarray:
    """Eq. 8 evaluated with NumPy at ``points`` (shape ``(..., m)``) for ``positions`` ``(n, m)``."""
    pts = np.asarray(points, dtype=float)
    pos = np.asarray(positions, dtype=float)
    d2 = [np.sum((pts - p) ** 2, axis=-1) for p in pos]
    return np.asarray(joint_detection(d2, lams, f0s, np))


def sensing_on_grid(
    axes: Sequence[np.ndarray], positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray
) -> np.ndarray:
    """Each pursuer's detection probability (eq. 6) at every node of a tensor grid.

    ``axes``: the node coordinates along each axis (nodes in C order over them);
    ``positions``: ``(c, n, m)``, ``c`` fleets of ``n`` pursuers.  Returns ``(c, n, K)``.
    The factor of each axis value is taken once and the nodes get their products.
    """
    pos = np.asarray(positions, dtype=float)
    c, n, m = pos.shape
    lam = np.asarray(lams, dtype=float)[None, :, None]
    f = np.asarray(f0s, dtype=float)[None, :, None] * np.ones((c, n, 1))
    for a in range(m):
        e = sensing_function((axes[a][None, None, :] - pos[:, :, a, None]) ** 2, lam)
        f = (f[:, :, :, None] * e[:, :, None, :]).reshape(c, n, -1)
    return f


def footprint_radius(lam: float, f0: float = 1.0, level: float = 0.5) -> float:
    """Distance at which eq. 6 falls to ``level``; NaN when ``f0 <= level``.

    .. math::

        f_0 e^{-\\lambda d^2} = \\text{level}
        \\iff d = \\sqrt{\\ln(f_0/\\text{level}) / \\lambda}
    """
    return math.sqrt(math.log(f0 / level) / lam) if f0 > level else float("nan")

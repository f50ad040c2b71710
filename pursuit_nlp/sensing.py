"""Range sensing (eq. 6) and joint detection by the fleet (eq. 8).

The formulas are written once, over an array module ``xp`` that is either
:mod:`numpy` (for evaluation) or :mod:`casadi` (for the symbolic objective), so the
value the optimiser sees and the value the library reports cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["joint_detection", "joint_detection_at", "sensing_function"]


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


def joint_detection(d2: Sequence[Any], lams: Sequence[float] | np.ndarray, f0s: Sequence[float] | np.ndarray,
                    xp: ModuleType = np) -> Any:
    """Probability that at least one of ``n`` independent sensors detects (eq. 8).

    .. math:: \\mathcal{F}(q, p) = 1 - \\prod_{i=1}^n \\bigl(1 - f_i(\\|q - p_i\\|)\\bigr)

    Parameters
    ----------
    d2
        One squared distance (array or expression) per pursuer.
    lams, f0s
        The pursuers' sensing constants.
    xp
        ``numpy`` or ``casadi``.
    """
    miss: Any = 1.0
    for d2_i, lam, f0 in zip(d2, lams, f0s, strict=True):
        miss = miss * (1.0 - sensing_function(d2_i, lam, f0, xp))
    return 1.0 - miss


def joint_detection_at(points: np.ndarray, positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray) -> np.ndarray:
    """Eq. 8 evaluated with NumPy at ``points`` (shape ``(..., m)``) for ``positions`` ``(n, m)``."""
    pts = np.asarray(points, dtype=float)
    pos = np.asarray(positions, dtype=float)
    d2 = [np.sum((pts - p) ** 2, axis=-1) for p in pos]
    return np.asarray(joint_detection(d2, lams, f0s, np))

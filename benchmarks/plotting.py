"""Plot helpers: medians with min-max error bars, a footer naming the machine, saving."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator
from numpy.typing import ArrayLike

__all__ = ["COLORS", "bars", "errorbar", "footer", "log_axis", "plt", "save"]

COLORS = {
    "auto": "tab:green",
    "ipopt": "tab:blue",
    "sqpmethod": "tab:orange",
    "slsqp": "tab:gray",
}


def _triple(
    rows: Sequence[dict[str, Any]], metric: str, scale: float = 1.0
) -> tuple[list[float], ...]:
    med = [scale * _f(r.get(f"{metric}_median")) for r in rows]
    lo = [scale * _f(r.get(f"{metric}_min")) for r in rows]
    hi = [scale * _f(r.get(f"{metric}_max")) for r in rows]
    return med, lo, hi


def _f(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def errorbar(
    ax: Axes,
    x: ArrayLike,
    rows: Sequence[dict[str, Any]],
    metric: str,
    scale: float = 1.0,
    **kw: Any,
) -> None:
    """Median of ``metric`` with error bars from its min to its max."""
    med, lo, hi = _triple(rows, metric, scale)
    yerr = [
        [max(m - a, 0.0) for m, a in zip(med, lo, strict=True)],
        [max(b - m, 0.0) for m, b in zip(med, hi, strict=True)],
    ]
    kw.setdefault("marker", "o")
    kw.setdefault("capsize", 3)
    kw.setdefault("markersize", 4)
    ax.errorbar(x, med, yerr=yerr, **kw)


def bars(
    ax: Axes,
    y: ArrayLike,
    rows: Sequence[dict[str, Any]],
    metric: str,
    scale: float = 1.0,
    horizontal: bool = True,
    **kw: Any,
) -> None:
    """Bars at the medians, with min-max whiskers."""
    med, lo, hi = _triple(rows, metric, scale)
    err = [
        [max(m - a, 0.0) for m, a in zip(med, lo, strict=True)],
        [max(b - m, 0.0) for m, b in zip(med, hi, strict=True)],
    ]
    if horizontal:
        ax.barh(y, med, xerr=err, capsize=3, **kw)
    else:
        ax.bar(y, med, yerr=err, capsize=3, **kw)


def log_axis(ax: Axes, which: str = "y") -> None:
    """A log scale labelled 0.1, 0.2, 0.5, 1, 2, 5, ... instead of powers of ten."""
    axis = ax.yaxis if which == "y" else ax.xaxis
    (ax.set_yscale if which == "y" else ax.set_xscale)("log")
    fmt = FuncFormatter(lambda v, _: f"{v:g}")
    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(fmt)
    axis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def footer(fig: Figure, machine: dict[str, Any], repeats: int, extra: str = "") -> None:
    """A line at the bottom: repeats, CPU, versions, date."""
    text = (
        f"median of {repeats} run{'s' if repeats != 1 else ''}, bars min-max | {machine.get('cpu')}, "
        f"{machine.get('cores')} cores, load {machine.get('load_average_1_5_15')} | "
        f"pursuit-nlp {machine.get('pursuit_nlp')}, CasADi {machine.get('casadi')}, "
        f"Python {machine.get('python')} | {str(machine.get('date', ''))[:16]}"
    )
    if extra:
        text = extra + "\n" + text
    fig.text(0.01, 0.005, text, fontsize=7, color="0.35", ha="left", va="bottom")


def save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=130)
    plt.close(fig)
    tmp.replace(path)
    return path

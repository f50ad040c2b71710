"""Figures across runs and sensors: the sensing function (Fig. 2), the final configurations
of a sweep (Fig. 7) and its control effort (Fig. 8).  Pure, like :mod:`pursuit_nlp.plots`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .plotting import (
    check_step,
    colour,
    draw_region,
    need_2d,
    new_axes,
    result_inputs,
    result_moments,
)
from .results import RunResult
from .scenario import Scenario
from .sensing import sensing_function

__all__ = ["plot_effort_comparison", "plot_final_configurations", "plot_sensing"]


def plot_sensing(
    lams: Sequence[float] = (0.25, 1.0, 2.0),
    f0: float = 1.0,
    d_max: float = 4.0,
    ax: Axes | None = None,
) -> Axes:
    """Fig. 2: the sensing function ``f(d) = f0 exp(-lambda d^2)`` (eq. 6), one line per lambda."""
    ax = new_axes(ax, (5.5, 3.6))
    d = np.linspace(0.0, d_max, 400)
    for k, lam in enumerate(lams):
        ax.plot(d, sensing_function(d**2, lam, f0), color=f"C{k}", label=rf"$\lambda = {lam:g}$")
    ax.axhline(0.5, color="0.6", linestyle=":", linewidth=0.8)
    ax.set(
        xlabel=r"distance $d = \|q - p\|$",
        ylabel=r"detection probability $f(d)$",
        title=rf"sensing function, $f_0 = {f0:g}$",
        xlim=(0, d_max),
        ylim=(0, 1.05),
    )
    ax.legend()
    ax.grid(alpha=0.3)
    return ax


_MARKERS = ("s", "o", "D", "^", "v", "P")
_STYLES: tuple[Any, ...] = ("-", "--", ":", "-.")


def _sweep_legend(n: int, labels: Sequence[str], t: int) -> list[Line2D]:
    """Legend entries: one colour per pursuer, one marker and line style per run, the stars."""
    handles = [
        Line2D([], [], color=colour(i), linewidth=2, label=f"pursuer {i + 1}") for i in range(n)
    ]
    handles += [
        Line2D(
            [],
            [],
            color="0.3",
            marker=_MARKERS[k % len(_MARKERS)],
            linestyle=_STYLES[k % len(_STYLES)],
            label=lab,
        )
        for k, lab in enumerate(labels)
    ]
    handles.append(
        Line2D(
            [],
            [],
            color="k",
            marker="*",
            markersize=11,
            linestyle="none",
            label=f"target means (t = {t})",
        )
    )
    return handles


def plot_final_configurations(
    results: Sequence[RunResult],
    scenarios: Sequence[Scenario],
    labels: Sequence[str],
    ax: Axes | None = None,
    t: int | None = None,
) -> Axes:
    """Fig. 7: several runs of one fleet overlaid, pursuer colours kept, one marker per run.

    Markers cycle through squares, circles and diamonds (the paper's order), and line styles
    through solid, dashed and dotted; the final positions are large markers, each run's
    smaller than the one before and drawn over it, so that runs ending in the same places
    show every marker.  Target means at ``t`` (default: the last step) are black ``*``,
    from the first result.
    """
    if not (len(results) == len(scenarios) == len(labels)) or not results:
        raise ValueError("results, scenarios and labels must be non-empty and of one length")
    ax = new_axes(ax, (7.0, 5.4))
    sc0 = scenarios[0]
    need_2d(sc0)
    t = sc0.steps if t is None else check_step(t, sc0.steps)
    draw_region(ax, sc0, np.concatenate([r.positions[: t + 1] for r in results]))
    # final markers from 14 pt down to 4 pt, each run's smaller than the one before
    sizes = np.linspace(14.0, 4.0, max(len(results), 2))
    for k, res in enumerate(results):
        pos = res.positions
        mk, ls = _MARKERS[k % len(_MARKERS)], _STYLES[k % len(_STYLES)]
        for i in range(pos.shape[1]):
            ax.plot(
                pos[: t + 1, i, 0],
                pos[: t + 1, i, 1],
                linestyle=ls,
                marker=mk,
                color=colour(i),
                markersize=4,
                markevery=max(1, t // 10),
                linewidth=1.0,
                alpha=0.85,
                label="_nolegend_",
            )
            # later runs' final markers smaller and on top: runs that end in the same
            # configuration show as nested markers, none hidden under another
            ax.plot(
                *pos[t, i],
                marker=mk,
                color=colour(i),
                markersize=sizes[k],
                markeredgecolor="k",
                linestyle="none",
                label="_nolegend_",
                zorder=5 + k,
            )
    means, _ = result_moments(results[0])
    ax.plot(means[t, :, 0], means[t, :, 1], "k*", markersize=11, label="_nolegend_", zorder=10)
    ax.legend(
        handles=_sweep_legend(results[0].positions.shape[1], labels, t),
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        fontsize="small",
        frameon=False,
    )
    ax.set_title(f"final configuration at t = {t}")
    return ax


def plot_effort_comparison(results: Sequence[RunResult], labels: Sequence[str]) -> Figure:
    """Fig. 8: one panel per run, one bar per pursuer (its inputs' 2-norm), one y range for all."""
    if len(results) != len(labels) or not results:
        raise ValueError("results and labels must be non-empty and of one length")
    fig = Figure(figsize=(3.0 * len(results) + 0.6, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(results), squeeze=False)[0]  # one y range, set below (no sharey)
    efforts = []
    for res in results:
        u, _ = result_inputs(res)
        efforts.append(np.linalg.norm(u.transpose(1, 0, 2).reshape(u.shape[1], -1), axis=1))
    top = 1.15 * max(float(np.max(e)) for e in efforts)
    for k, (ax, effort, lab) in enumerate(zip(axes, efforts, labels, strict=True)):
        n = effort.size
        bars = ax.bar(range(1, n + 1), effort, color=[colour(i) for i in range(n)])
        ax.bar_label(bars, fmt="%.2f", fontsize="small")
        ax.set_xticks(range(1, n + 1))
        ax.set(xlabel="pursuer", title=lab, ylim=(0, top))
        if k == 0:
            ax.set_ylabel(r"control effort $\|u^i\|_2$")
        else:
            ax.tick_params(labelleft=False)
    return fig

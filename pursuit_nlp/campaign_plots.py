"""Figures of a campaign: detections per step, tracking error, time to first detection.

Pure, like :mod:`pursuit_nlp.plots`: each function draws on the ``ax`` it is given (or a
new Agg figure) and returns it; nothing touches ``pyplot`` or matplotlib's global state.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes

from .campaign import Campaign, per_step_band
from .plotting import new_axes, save_figure

__all__ = [
    "plot_detected_fraction",
    "plot_first_detection",
    "plot_tracking_error",
    "save_campaign_figures",
]


def _band(ax: Axes, c: Campaign, values: np.ndarray) -> None:
    band = per_step_band(values)
    steps = np.arange(1, values.shape[1] + 1)
    (line,) = ax.plot(steps, band["mean"], label=f"{c.mode} loop ({c.runs} runs)")
    ax.fill_between(steps, band["low"], band["high"], color=line.get_color(), alpha=0.25, lw=0)


def plot_detected_fraction(campaigns: Sequence[Campaign], ax: Axes | None = None) -> Axes:
    """Share of targets detected per step, mean over episodes with a 95 % band."""
    ax = new_axes(ax, (6.4, 4.0))
    for c in campaigns:
        _band(ax, c, np.stack([e.detected.mean(axis=1) for e in c.episodes]))
    ax.set(
        xlabel="step",
        ylabel="share of targets detected",
        ylim=(0, 1.02),
        title="Targets detected per step (95 % band)",
    )
    ax.legend()
    return ax


def plot_tracking_error(campaigns: Sequence[Campaign], ax: Axes | None = None) -> Axes:
    """Distance from the belief mean to the true target, mean over targets and episodes."""
    ax = new_axes(ax, (6.4, 4.0))
    for c in campaigns:
        _band(ax, c, np.stack([e.tracking_error.mean(axis=1) for e in c.episodes]))
    ax.set(xlabel="step", ylabel="||belief mean - target||", title="Tracking error (95 % band)")
    ax.legend()
    return ax


def plot_first_detection(campaigns: Sequence[Campaign], ax: Axes | None = None) -> Axes:
    """Histogram of the step of each target's first detection ("never" in the last bin)."""
    ax = new_axes(ax, (6.4, 4.0))
    T = campaigns[0].episodes[0].detected.shape[0]
    bins = np.arange(0.5, T + 2.5)
    for c in campaigns:
        first = np.concatenate([e.first_detection for e in c.episodes])
        first = np.where(np.isnan(first), T + 1, first)
        ax.hist(first, bins=bins, alpha=0.5, label=f"{c.mode} loop")
    ax.set(
        xlabel=f"step of first detection ({T + 1} = never)",
        ylabel="targets",
        title="Time to first detection",
    )
    ax.legend()
    return ax


def save_campaign_figures(campaigns: Sequence[Campaign], outdir: Path) -> list[Path]:
    """Write ``detected_fraction.png``, ``tracking_error.png`` and ``first_detection.png``."""
    written = []
    for name, fn in (
        ("detected_fraction.png", plot_detected_fraction),
        ("tracking_error.png", plot_tracking_error),
        ("first_detection.png", plot_first_detection),
    ):
        ax = fn(campaigns)
        written.append(save_figure(ax.get_figure(), Path(outdir) / name, dpi=110))
    return written

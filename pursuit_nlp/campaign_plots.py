"""Figures of a campaign: detections per step (and the paired gain of the closed loop),
tracking error, time to first detection.

Pure, like :mod:`pursuit_nlp.plots`: each function draws on the ``ax`` it is given (or a
new Agg figure) and returns it; nothing touches ``pyplot`` or matplotlib's global state.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .campaign import Campaign
from .metrics import per_step_band, tracking_errors
from .plotting import new_axes, save_figure

__all__ = [
    "plot_detected_difference",
    "plot_detected_fraction",
    "plot_first_detection",
    "plot_tracking_error",
    "save_campaign_figures",
]


def _band(ax: Axes, label: str, values: np.ndarray, bounded: bool = False) -> None:
    band = per_step_band(values, bounded=bounded)
    steps = np.arange(1, values.shape[1] + 1)
    mean, low, high = (np.array(band[k], dtype=float) for k in ("mean", "low", "high"))
    (line,) = ax.plot(steps, mean, label=label)
    ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.25, lw=0)


def _detected(c: Campaign) -> np.ndarray:
    """Share of targets detected per step, per episode: ``(runs, T)``."""
    return np.stack([e.detected.mean(axis=1) for e in c.episodes])


def plot_detected_fraction(campaigns: Sequence[Campaign], ax: Axes | None = None) -> Axes:
    """Share of targets detected per step, mean over episodes with a 95 % band."""
    ax = new_axes(ax, (6.4, 4.0))
    for c in campaigns:
        _band(ax, f"{c.mode} loop ({c.runs} runs)", _detected(c), bounded=True)
    ax.set(
        xlabel="step",
        ylabel="share of targets detected",
        ylim=(0, 1.02),
        title="Targets detected per step (95 % band)",
    )
    ax.legend()
    return ax


def plot_detected_difference(closed: Campaign, open_: Campaign, ax: Axes | None = None) -> Axes:
    """Closed minus open loop, share of targets detected per step, paired by episode (the
    same targets and noise), with its 95 % band: a band above 0 is a real gain."""
    ax = new_axes(ax, (6.4, 4.0))
    ax.axhline(0.0, color="0.4", lw=0.8)
    _band(ax, f"closed - open ({closed.runs} paired runs)", _detected(closed) - _detected(open_))
    ax.set(
        xlabel="step",
        ylabel="difference in share detected",
        title="Closed minus open loop, paired (95 % band)",
    )
    ax.legend()
    return ax


def plot_tracking_error(campaigns: Sequence[Campaign], ax: Axes | None = None) -> Axes:
    """Distance from the belief mean to the true target, mean over targets and episodes,
    with a 95 % band that stays positive (the error's own support)."""
    ax = new_axes(ax, (6.4, 4.0))
    for c in campaigns:
        _band(ax, f"{c.mode} loop ({c.runs} runs)", tracking_errors(c), bounded=True)
    ax.set(xlabel="step", ylabel="||belief mean - target||", title="Tracking error (95 % band)")
    ax.set_ylim(bottom=0)
    ax.legend()
    return ax


def plot_first_detection(campaigns: Sequence[Campaign], ax: Axes | None = None) -> Axes:
    """Targets by the step of their first detection, one bar per campaign side by side, and
    the targets never detected in a last bar of their own."""
    ax = new_axes(ax, (6.4, 4.0))
    T = campaigns[0].episodes[0].detected.shape[0]
    firsts = []
    for c in campaigns:
        first = np.concatenate([e.first_detection for e in c.episodes])
        firsts.append(np.where(np.isnan(first), T + 1, first).astype(int))
    last = max((int(f[f <= T].max()) for f in firsts if np.any(f <= T)), default=1)
    steps = np.arange(1, last + 1)
    x = np.append(steps, last + 2).astype(float)  # the "never" bar, set one step apart
    width = 0.8 / len(campaigns)
    for k, (c, f) in enumerate(zip(campaigns, firsts, strict=True)):
        counts = [np.count_nonzero(f == s) for s in steps] + [np.count_nonzero(f == T + 1)]
        offset = (k - (len(campaigns) - 1) / 2) * width
        ax.bar(x + offset, counts, width=width, label=f"{c.mode} loop")
    ax.set_xticks(x, [*(str(s) for s in steps), "never"])
    ax.set(xlabel="step of first detection", ylabel="targets", title="Time to first detection")
    ax.legend()
    return ax


def save_campaign_figures(campaigns: Sequence[Campaign], outdir: Path) -> list[Path]:
    """Write ``detected_fraction.png`` (with the paired difference when both loops ran),
    ``tracking_error.png`` and ``first_detection.png``."""
    by_mode = {c.mode: c for c in campaigns}
    if len(by_mode) == 2:
        fig = Figure(figsize=(12.0, 4.0), layout="constrained")
        FigureCanvasAgg(fig)
        left, right = fig.subplots(1, 2)
        plot_detected_fraction(campaigns, ax=left)
        plot_detected_difference(by_mode["closed"], by_mode["open"], ax=right)
    else:
        fig = plot_detected_fraction(campaigns).get_figure()
    written = [save_figure(fig, Path(outdir) / "detected_fraction.png", dpi=110)]
    for name, fn in (
        ("tracking_error.png", plot_tracking_error),
        ("first_detection.png", plot_first_detection),
    ):
        written.append(save_figure(fn(campaigns).get_figure(), Path(outdir) / name, dpi=110))
    return written

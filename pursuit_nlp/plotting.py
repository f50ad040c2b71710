"""What every figure shares: axes on an Agg canvas, pursuer colours, the region, the
sensors' footprints, reading what a result holds, and saving a figure atomically.

The figure modules (:mod:`pursuit_nlp.plots`, :mod:`pursuit_nlp.sweep_plots`,
:mod:`pursuit_nlp.animation`, :mod:`pursuit_nlp.campaign_plots`) are pure: they draw on
the ``ax`` they are given (or on a new figure from :func:`new_axes`, never through
``pyplot``) and return what they drew on, so they work the same in a script, a notebook
or a test.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure, FigureBase
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon, Rectangle

from .files import write_file
from .quadrature import Quadrature
from .results import RunResult
from .scenario import Scenario
from .sensing import footprint_radius
from .zones import signed_distance

__all__ = [
    "PURSUER_COLOURS",
    "check_step",
    "colour",
    "density_image",
    "draw_footprints",
    "draw_homes",
    "draw_region",
    "draw_zones",
    "legend_below",
    "need_2d",
    "new_axes",
    "region_size",
    "result_inputs",
    "result_moments",
    "result_weights",
    "save_figure",
]

#: Pursuers 1, 2, 3 are green, blue and red as in the paper; then the rest of ``tab10``.
PURSUER_COLOURS = (
    "tab:green",
    "tab:blue",
    "tab:red",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)


def colour(i: int) -> str:
    """The colour of pursuer ``i`` (0-based)."""
    return PURSUER_COLOURS[i % len(PURSUER_COLOURS)]


#: Markers of a mixed fleet's models, in the order their first pursuers come.
MODEL_MARKERS = ("s", "^", "D", "o", "v", "P")


def pursuer_style(scenario: Scenario, i: int) -> tuple[str, str]:
    """Pursuer ``i``'s marker and label: a square and ``pursuer i`` in a fleet of one model;
    in a mixed fleet, one marker per model and the model's number in the label."""
    groups = scenario.dynamics.groups(scenario.n_pursuers)
    if len(groups) == 1:
        return "s", f"pursuer {i + 1}"
    k = next(k for k, (_, who) in enumerate(groups) if i in who)
    return MODEL_MARKERS[k % len(MODEL_MARKERS)], f"pursuer {i + 1} (model {k + 1})"


def new_axes(ax: Axes | None, size: tuple[float, float] = (5.0, 4.6)) -> Axes:
    """``ax``, or the axes of a new figure with an Agg canvas (never ``pyplot``)."""
    if ax is not None:
        return ax
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def legend_below(ax: Axes, ncol: int = 3) -> Any:
    """A legend under the axes and their x label, outside the region (it would hide the
    pursuers inside); placed in font units below the axes, so it clears the label whatever
    the axes' height."""
    return ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        borderaxespad=3.6,
        ncol=ncol,
        fontsize="small",
        frameon=False,
    )


def region_size(scenario: Scenario, width: float, extra: float = 1.4) -> tuple[float, float]:
    """A figure size (inches) ``width`` wide whose height follows the region's shape: the
    region's aspect ratio times the width, plus ``extra`` for titles, labels and a legend."""
    lo, hi = scenario.region.lower, scenario.region.upper
    aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0])) if scenario.dim == 2 else 1.0
    return width, min(max(width * aspect, 1.2), 3.0 * width) + extra


def need_2d(scenario: Scenario) -> None:
    """Raise ``ValueError`` unless the region is 2-D (the spatial figures' condition)."""
    if scenario.dim != 2:
        raise ValueError(f"spatial figures need a 2-D region, not {scenario.dim}-D")


def check_step(t: int, steps: int) -> int:
    """``t`` as an int, or ``ValueError`` unless it is a step in ``0..steps``."""
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 0 <= t <= steps:
        raise ValueError(f"t: must be an integer step in 0..{steps}, not {t!r}")
    return int(t)


def result_moments(result: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """The targets' means ``(T+1, N, m)`` and covariances the result holds."""
    if result.target_means is None or result.target_covs is None:
        raise ValueError("the result holds no target moments (a result file of an older version)")
    return result.target_means, result.target_covs


def result_weights(result: RunResult) -> np.ndarray:
    """The coverage weights ``(T+1, K)`` the result holds."""
    if result.weights is None:
        raise ValueError(
            "the result holds no coverage weights (result.json has none: read result.npz)"
        )
    return result.weights


def result_inputs(result: RunResult) -> tuple[np.ndarray, str]:
    """P2's inputs, or P1's when P2 was not solved, and which they are."""
    if result.control_found and np.all(np.isfinite(result.controls)):
        return np.asarray(result.controls), "P2"
    return np.asarray(result.plan_controls), "P1 (P2 not solved)"


def draw_region(ax: Axes, scenario: Scenario, points: np.ndarray | None = None) -> Rectangle:
    """Draw the region box, set equal aspect, limits and labels; return the box.

    The limits are Q's, widened to show any of ``points`` (positions, ``(..., m)``) that lie
    outside it: a trajectory that leaves Q is drawn where it went, not cropped.
    """
    lo, hi = scenario.region.lower, scenario.region.upper
    box = Rectangle(
        tuple(lo),
        *(hi - lo),
        fill=False,
        edgecolor="0.2",
        linewidth=1.0,
        label="region Q",
        zorder=1,
    )
    ax.add_patch(box)
    draw_zones(ax, scenario)
    shown_lo, shown_hi = lo, hi
    if points is not None:
        p = np.asarray(points, dtype=float).reshape(-1, lo.size)
        p = p[np.all(np.isfinite(p), axis=1)]
        if p.size:
            shown_lo, shown_hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    pad = 0.04 * float(np.max(shown_hi - shown_lo))
    ax.set_xlim(shown_lo[0] - pad, shown_hi[0] + pad)
    ax.set_ylim(shown_lo[1] - pad, shown_hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return box


def draw_zones(ax: Axes, scenario: Scenario) -> list[Patch]:
    """Draw the region's keep-out zones (2-D): hatched grey, solid grey where they block
    the view, with a dotted outline at their margin; return the zones' patches."""
    patches: list[Patch] = []
    labels = {False: "keep-out zone", True: "keep-out zone (blocks view)"}
    for zone in scenario.region.keep_out if scenario.dim == 2 else ():
        style: dict[str, Any] = {
            "facecolor": "0.55" if zone.blocks_view else "0.85",
            "edgecolor": "0.3",
            "hatch": None if zone.blocks_view else "///",
            "linewidth": 0.8,
            "zorder": 1.5,
            "label": labels.pop(zone.blocks_view, "_nolegend_"),
        }
        if zone.shape == "disc":
            patch: Patch = Circle(tuple(zone.points[0]), zone.radius, **style)
        elif zone.shape == "box":
            lo, hi = zone.points
            patch = Rectangle(tuple(lo), *(hi - lo), **style)
        else:
            patch = Polygon(zone.points, closed=True, **style)
        patches.append(ax.add_patch(patch))
        if zone.margin > 0:  # the grown zone: where the distance is the margin
            lo = zone.points.min(axis=0) - zone.radius - 2 * zone.margin
            hi = zone.points.max(axis=0) + zone.radius + 2 * zone.margin
            x, y = np.meshgrid(np.linspace(lo[0], hi[0], 200), np.linspace(lo[1], hi[1], 200))
            dist = signed_distance(zone, np.stack([x, y], axis=-1))
            ax.contour(
                x,
                y,
                dist,
                levels=[zone.margin],
                colors="0.3",
                linewidths=0.6,
                linestyles=":",
                zorder=1.5,
            )
    return patches


def draw_homes(ax: Axes, scenario: Scenario) -> Line2D | None:
    """Mark the pursuers' homes (2-D; ``pursuers.list[i].home``) with hollow pentagons, one line
    labelled ``home``; None when no pursuer has one."""
    homes = np.array([p.home for p in scenario.pursuers if p.home is not None])
    if scenario.dim != 2 or not homes.size:
        return None
    (line,) = ax.plot(
        homes[:, 0],
        homes[:, 1],
        linestyle="none",
        marker="p",
        markersize=16,
        markerfacecolor="none",  # hollow: the pursuer that is home shows inside it
        markeredgecolor="darkgoldenrod",
        markeredgewidth=2.0,
        label="home",
        zorder=7,
    )
    return line


def draw_footprints(ax: Axes, scenario: Scenario, positions: np.ndarray) -> list[Circle]:
    """The circle where each pursuer's sensing (eq. 6) falls to 0.5; returns the circles."""
    circles = []
    for i, (p, pur) in enumerate(zip(positions, scenario.pursuers, strict=True)):
        r = footprint_radius(pur.sensing.lam, pur.sensing.f0)
        if math.isfinite(r):
            circle = Circle(
                tuple(p),
                r,
                fill=False,
                edgecolor=colour(i),
                linestyle="--",
                linewidth=0.9,
                alpha=0.8,
                zorder=3,
                label="f = 0.5 footprint" if i == 0 else "_nolegend_",
            )
            ax.add_patch(circle)
            circles.append(circle)
    return circles


def draw_prior_maps(ax: Axes, scenario: Scenario, cmap: str = "Oranges") -> list[Any]:
    """The scenario's prior heat maps (``targets.maps``) as an underlay: each raster over its
    region as the file holds it, in expected targets per unit area on one colour scale;
    returns what was drawn (nothing when there are no maps)."""
    if not scenario.maps:
        return []
    top = max(float(p.density.max()) for p in scenario.maps)
    drawn = []
    for prior in scenario.maps:
        lo, hi = prior.region.lower, prior.region.upper
        xs, ys = (np.linspace(lo[a], hi[a], prior.masses.shape[a] + 1) for a in range(2))
        drawn.append(
            ax.pcolormesh(
                xs, ys, prior.density.T, cmap=cmap, vmin=0.0, vmax=top, alpha=0.75, zorder=0
            )
        )
    # a swatch for the legend (a mesh has none)
    drawn += ax.fill([], [], color=drawn[0].cmap(0.6), alpha=0.75, label="prior map (t = 0)")
    return drawn


def density_image(quad: Quadrature, weights: np.ndarray) -> np.ndarray:
    """One step's coverage weights ``(K,)`` as a density on the grid, shape ``(ny, nx)``
    (each weight divided by its node's share of the area; negative weights shown as 0)."""
    return np.clip(weights / quad.weights, 0.0, None).reshape(quad.shape).T


def save_figure(fig: FigureBase, path: str | os.PathLike[str], dpi: int = 130) -> Path:
    """Save a figure (or the figure an axes or subfigure belongs to) as PNG, atomically."""
    root = fig.get_figure(root=True)
    if not isinstance(root, Figure):
        raise TypeError("the figure to save has no root figure")
    return write_file(path, lambda f: root.savefig(f, format="png", dpi=dpi))

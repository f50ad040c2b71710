"""Figures of a run: trajectory snapshots (Fig. 4), aggregate density (Fig. 3), control
effort (Fig. 8), the objective per step, the sensing function (Fig. 2), the final
configurations of a parameter sweep (Fig. 7) and an animation.

Every function is pure: it draws on the ``ax`` it is given (or on a new
:class:`matplotlib.figure.Figure` with an Agg canvas, never through ``pyplot``) and
returns what it drew on.  Nothing is shown and no global state is touched, so the
functions work the same in a script, a notebook or a test.  Spatial figures are for
2-D regions.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, Rectangle
from PIL import Image

from .quadrature import Quadrature, coverage_weights, integration_grid, step_weights
from .results import RunResult, atomic_write
from .scenario import Scenario
from .sensing import sensing_function
from .targets import all_target_moments

__all__ = [
    "FIGURE_FILES",
    "PURSUER_COLOURS",
    "animate",
    "footprint_radius",
    "plot_aggregate_density",
    "plot_control_effort",
    "plot_density",
    "plot_effort_comparison",
    "plot_final_configurations",
    "plot_objective",
    "plot_sensing",
    "plot_snapshot",
    "plot_snapshots",
    "save_figure",
    "save_figures",
    "snapshot_times",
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
#: Files written by :func:`save_figures`, by figure.
FIGURE_FILES = {
    "trajectories": "trajectories.png",
    "density": "density.png",
    "control_effort": "control_effort.png",
    "objective": "objective.png",
    "animation": "animation.gif",
}
_PAPER_TIMES = (6, 14, 22, 30)


def _colour(i: int) -> str:
    return PURSUER_COLOURS[i % len(PURSUER_COLOURS)]


def _new_axes(ax: Axes | None, size: tuple[float, float] = (5.0, 4.6)) -> Axes:
    if ax is not None:
        return ax
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def _legend_below(ax: Axes, ncol: int = 3) -> Any:
    """A legend under the axes, outside the region (it would hide the pursuers inside)."""
    return ax.legend(
        loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=ncol, fontsize="small", frameon=False
    )


def _need_2d(scenario: Scenario) -> None:
    if scenario.dim != 2:
        raise ValueError(f"spatial figures need a 2-D region, not {scenario.dim}-D")


def _check_step(t: int, steps: int) -> int:
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 0 <= t <= steps:
        raise ValueError(f"t: must be an integer step in 0..{steps}, not {t!r}")
    return int(t)


def snapshot_times(steps: int) -> tuple[int, ...]:
    """The paper's snapshot times ``t = 6, 14, 22, 30`` scaled to ``steps`` (distinct, >= 1)."""
    times = sorted({max(1, round(steps * k / 30)) for k in _PAPER_TIMES})
    return tuple(min(t, steps) for t in times)


def footprint_radius(lam: float, f0: float = 1.0, level: float = 0.5) -> float:
    """Distance at which the sensing function (eq. 6) falls to ``level``; NaN if ``f0 <= level``.

    .. math::

        f_0 e^{-\\lambda d^2} = \\text{level}
        \\iff d = \\sqrt{\\ln(f_0/\\text{level}) / \\lambda}
    """
    return math.sqrt(math.log(f0 / level) / lam) if f0 > level else float("nan")


def _ellipse_axes(cov: np.ndarray) -> tuple[float, float, float]:
    """Semi-axes (major, minor) and angle in degrees of the 1-sigma ellipse of a 2x2 covariance."""
    s, V = np.linalg.eigh(cov)
    s = np.clip(s, 0.0, None)
    return (
        float(np.sqrt(s[1])),
        float(np.sqrt(s[0])),
        float(np.degrees(np.arctan2(V[1, 1], V[0, 1]))),
    )


def _frame(ax: Axes, scenario: Scenario) -> Rectangle:
    """Draw the region box, set equal aspect, limits and labels; return the box."""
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
    pad = 0.04 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return box


def _targets_at(
    ax: Axes, means: np.ndarray, covs: np.ndarray, sigmas: Sequence[float] = (1.0, 2.0)
) -> None:
    for k, (mu, cov) in enumerate(zip(means, covs, strict=True)):
        a, b, angle = _ellipse_axes(cov)
        if a > 1e-9:
            for s in sigmas:
                ax.add_patch(
                    Ellipse(
                        tuple(mu),
                        2 * s * a,
                        2 * s * b,
                        angle=angle,
                        fill=False,
                        edgecolor="0.35",
                        linewidth=0.8,
                        linestyle="-" if s == 1 else ":",
                        label=f"{s:g}-sigma" if k == 0 else "_nolegend_",
                        zorder=2,
                    )
                )
    ax.plot(means[:, 0], means[:, 1], "k*", markersize=9, label="target means", zorder=5)


def _footprints(ax: Axes, scenario: Scenario, positions: np.ndarray) -> list[Circle]:
    circles = []
    for i, (p, pur) in enumerate(zip(positions, scenario.pursuers, strict=True)):
        r = footprint_radius(pur.sensing.lam, pur.sensing.f0)
        if math.isfinite(r):
            circle = Circle(
                tuple(p),
                r,
                fill=False,
                edgecolor=_colour(i),
                linestyle="--",
                linewidth=0.9,
                alpha=0.8,
                zorder=3,
                label="f = 0.5 footprint" if i == 0 else "_nolegend_",
            )
            ax.add_patch(circle)
            circles.append(circle)
    return circles


def plot_snapshot(
    result: RunResult, scenario: Scenario, t: int, ax: Axes | None = None, legend: bool = True
) -> Axes:
    """The fleet and the targets at step ``t`` (one panel of Fig. 4).

    Draws the region box, the targets' means (black ``*``) with their 1- and 2-sigma
    covariance ellipses at ``t``, each pursuer's path up to ``t`` (squares, one line
    labelled ``pursuer i`` per pursuer) and the circle where its sensing falls to 0.5.
    """
    _need_2d(scenario)
    t = _check_step(t, scenario.steps)
    ax = _new_axes(ax)
    _frame(ax, scenario)
    means, covs = all_target_moments(scenario)
    _targets_at(ax, means[t], covs[t])
    pos = result.positions
    for i in range(pos.shape[1]):
        ax.plot(
            pos[: t + 1, i, 0],
            pos[: t + 1, i, 1],
            "-s",
            color=_colour(i),
            markersize=3.0,
            linewidth=1.2,
            label=f"pursuer {i + 1}",
            zorder=4,
        )
        ax.plot(
            pos[t, i, 0],
            pos[t, i, 1],
            "s",
            color=_colour(i),
            markersize=8,
            markeredgecolor="k",
            label="_nolegend_",
            zorder=6,
        )
    _footprints(ax, scenario, pos[t])
    ax.set_title(f"t = {t}")
    if legend:
        _legend_below(ax)
    return ax


def plot_snapshots(
    result: RunResult, scenario: Scenario, times: Sequence[int] | None = None
) -> Figure:
    """Fig. 4: snapshots side by side (default ``t = 6, 14, 22, 30`` scaled to the run's steps).

    The figure's last axes holds only the shared legend.
    """
    times = tuple(times) if times is not None else snapshot_times(scenario.steps)
    fig = Figure(figsize=(3.3 * len(times) + 0.4, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    # The legend gets an axes row of its own: a figure legend "outside" the panels, or
    # sharey, throws constrained layout off with equal-aspect panels (matplotlib 3.11).
    grid = fig.add_gridspec(2, len(times), height_ratios=(1.0, 0.1))
    axes = [fig.add_subplot(grid[0, k]) for k in range(len(times))]
    for k, (ax, t) in enumerate(zip(axes, times, strict=True)):
        plot_snapshot(result, scenario, t, ax=ax, legend=False)
        if k:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
    fig.suptitle(
        f"{result.scenario} ({result.strategy}, {result.solver}): pursuer paths and target means"
    )
    key = fig.add_subplot(grid[1, :])
    key.axis("off")
    handles, labels = axes[0].get_legend_handles_labels()
    key.legend(
        handles, labels, loc="center", ncol=min(len(labels), 8), fontsize="small", frameon=False
    )
    return fig


def _density_grid(scenario: Scenario, quad: Quadrature, weights: np.ndarray) -> np.ndarray:
    """Coverage weights of one step as a density on the grid, shape ``(ny, nx)``."""
    return np.clip(weights / quad.weights, 0.0, None).reshape(quad.shape).T


def plot_aggregate_density(
    scenario: Scenario,
    t: int,
    ax: Axes | None = None,
    positions: np.ndarray | None = None,
    weights: np.ndarray | None = None,
    colorbar: bool = True,
    means: bool = False,
) -> Axes:
    """Fig. 3: the aggregate likelihood ``Phi_bar_t`` over Q at step ``t``, as image and contours.

    The values are the coverage weights of :func:`pursuit_nlp.quadrature.coverage_weights`
    divided by each node's share of the area, so the picture is what the planner sees.
    ``positions`` ``(n, m)``, if given, are drawn as squares with their f = 0.5 circles,
    and with ``means`` the targets' means as stars; ``weights`` (one step's, shape ``(K,)``)
    may be passed to avoid recomputing them.  Negative weights (interpolation lobes of
    densities narrower than a cell) are shown as 0.
    """
    _need_2d(scenario)
    t = _check_step(t, scenario.steps)
    ax = _new_axes(ax)
    quad = integration_grid(scenario.region, scenario.grid)
    W = step_weights(scenario, quad, t) if weights is None else np.asarray(weights)
    Z = _density_grid(scenario, quad, W)
    x, y = quad.axes
    mesh = ax.pcolormesh(x, y, Z, shading="nearest", cmap="viridis", zorder=0)
    if np.ptp(Z) > 0:
        ax.contour(x, y, Z, levels=6, colors="white", linewidths=0.6, alpha=0.7, zorder=1)
    _frame(ax, scenario)
    if means:
        mu, _ = all_target_moments(scenario)
        ax.plot(
            mu[t, :, 0],
            mu[t, :, 1],
            "*",
            color="w",
            markeredgecolor="k",
            markersize=10,
            label="target means",
            zorder=5,
        )
    if positions is not None:
        pos = np.asarray(positions)
        for i, p in enumerate(pos):
            ax.plot(
                p[0],
                p[1],
                "s",
                color=_colour(i),
                markersize=9,
                markeredgecolor="white",
                label=f"pursuer {i + 1}",
                zorder=6,
            )
        _footprints(ax, scenario, pos)
    if means or positions is not None:
        _legend_below(ax)
    if colorbar:
        what = "aggregate likelihood" if scenario.aggregate == "sum" else "union likelihood"
        ax.figure.colorbar(mesh, ax=ax, shrink=0.8, label=f"{what} (per unit area)")
    ax.set_title(f"aggregate density at t = {t}")
    return ax


def plot_density(
    result: RunResult, scenario: Scenario, t: int | None = None, ax: Axes | None = None
) -> Axes:
    """The aggregate density at step ``t`` (default: the last) under the pursuers of ``result``."""
    t = scenario.steps if t is None else t
    ax = plot_aggregate_density(
        scenario, t, ax=ax, positions=_check_positions(result, t), means=True
    )
    ax.set_title(f"{result.scenario}: density and fleet, t = {t}")
    return ax


def _check_positions(result: RunResult, t: int) -> np.ndarray:
    if not 0 <= t < result.positions.shape[0]:
        raise ValueError(f"t: the result has steps 0..{result.positions.shape[0] - 1}, not {t}")
    return result.positions[t]


def _inputs(result: RunResult) -> tuple[np.ndarray, str]:
    """P2's inputs, or P1's when P2 was not solved."""
    if result.control_found and np.all(np.isfinite(result.controls)):
        return np.asarray(result.controls), "P2"
    return np.asarray(result.plan_controls), "P1 (P2 not solved)"


def plot_control_effort(result: RunResult) -> Figure:
    """Fig. 8 for one run: each pursuer's input sequence's 2-norm (bars) and ``|u_t|`` per step.

    The left axes holds one bar per pursuer, the right one line per pursuer.
    """
    u, source = _inputs(result)
    T, n = u.shape[0], u.shape[1]
    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax_bar, ax_line = fig.subplots(1, 2, width_ratios=(1, 2))
    effort = np.linalg.norm(u.reshape(T, n, -1).transpose(1, 0, 2).reshape(n, -1), axis=1)
    labels = [f"pursuer {i + 1}" for i in range(n)]
    bars = ax_bar.bar(range(1, n + 1), effort, color=[_colour(i) for i in range(n)])
    ax_bar.bar_label(bars, fmt="%.2f", fontsize="small")
    ax_bar.set_xticks(range(1, n + 1))
    ax_bar.set_xlabel("pursuer")
    ax_bar.set_ylabel(r"$\|u^i\|_2$ over all steps")
    ax_bar.set_title("control effort")
    ax_bar.margins(y=0.15)
    steps = np.arange(1, T + 1)
    for i in range(n):
        ax_line.plot(
            steps,
            np.linalg.norm(u[:, i], axis=-1),
            "-o",
            markersize=3,
            color=_colour(i),
            label=labels[i],
        )
    ax_line.set_xlabel("step t")
    ax_line.set_ylabel(r"$\|u^i_t\|_2$")
    ax_line.set_title(f"input magnitude per step ({source})")
    ax_line.legend(fontsize="small")
    ax_line.set_ylim(bottom=0)
    fig.suptitle(result.scenario)
    return fig


def plot_objective(
    result: RunResult, scenario: Scenario | None = None, ax: Axes | None = None
) -> Axes:
    """``H_bar_t(p_t)`` per step; steps that did not converge are marked with a red ``x``.

    With ``scenario``, also the mass of ``Phi_bar_t`` inside Q (the value ``H`` would take
    if every point were detected for sure), an upper bound.
    """
    ax = _new_axes(ax, (6.0, 3.6))
    H = np.asarray(result.objective)
    steps = np.arange(1, H.size + 1)
    ax.plot(steps, H, "-o", color="tab:blue", markersize=3.5, label=r"$\bar H_t(p_t)$")
    bad = np.array(result.failed_steps, dtype=int)
    if bad.size:
        ax.plot(
            bad, H[bad - 1], "x", color="tab:red", markersize=9, mew=2, label="did not converge"
        )
    if scenario is not None:
        mass = coverage_weights(scenario).sum(axis=1)[1:]
        ax.plot(steps, mass, "--", color="0.4", label=r"mass of $\bar\Phi_t$ in Q (bound)")
    ax.set_xlabel("step t")
    ax.set_ylabel("expected coverage")
    ax.set_title(f"{result.scenario}: objective per step (total {result.objective_total:.4g})")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    return ax


def plot_sensing(
    lams: Sequence[float] = (0.25, 1.0, 2.0),
    f0: float = 1.0,
    d_max: float = 4.0,
    ax: Axes | None = None,
) -> Axes:
    """Fig. 2: the sensing function ``f(d) = f0 exp(-lambda d^2)`` (eq. 6), one line per lambda."""
    ax = _new_axes(ax, (5.5, 3.6))
    d = np.linspace(0.0, d_max, 400)
    for k, lam in enumerate(lams):
        ax.plot(d, sensing_function(d**2, lam, f0), color=f"C{k}", label=rf"$\lambda = {lam:g}$")
    ax.axhline(0.5, color="0.6", linestyle=":", linewidth=0.8)
    ax.set_xlabel(r"distance $d = \|q - p\|$")
    ax.set_ylabel(r"detection probability $f(d)$")
    ax.set_title(rf"sensing function, $f_0 = {f0:g}$")
    ax.set_xlim(0, d_max)
    ax.set_ylim(0, 1.05)
    ax.legend()
    ax.grid(alpha=0.3)
    return ax


def plot_final_configurations(
    results: Sequence[RunResult],
    scenarios: Sequence[Scenario],
    labels: Sequence[str],
    ax: Axes | None = None,
    t: int | None = None,
) -> Axes:
    """Fig. 7: several runs of one fleet overlaid, pursuer colours kept, one marker per run.

    Markers cycle through squares, circles and diamonds (the paper's order), and line styles
    through solid, dashed and dotted; the final positions are large markers.  Target means
    at ``t`` (default: the last step) are black ``*``, from the first scenario.
    """
    if not (len(results) == len(scenarios) == len(labels)) or not results:
        raise ValueError("results, scenarios and labels must be non-empty and of one length")
    ax = _new_axes(ax, (7.0, 5.4))
    sc0 = scenarios[0]
    _need_2d(sc0)
    t = sc0.steps if t is None else _check_step(t, sc0.steps)
    _frame(ax, sc0)
    markers = ("s", "o", "D", "^", "v", "P")
    styles: tuple[Any, ...] = ("-", "--", ":", "-.")
    for k, res in enumerate(results):
        pos = res.positions
        mk, ls = markers[k % len(markers)], styles[k % len(styles)]
        for i in range(pos.shape[1]):
            ax.plot(
                pos[: t + 1, i, 0],
                pos[: t + 1, i, 1],
                linestyle=ls,
                marker=mk,
                color=_colour(i),
                markersize=4,
                markevery=max(1, t // 10),
                linewidth=1.0,
                alpha=0.85,
                label="_nolegend_",
            )
            ax.plot(
                *pos[t, i],
                marker=mk,
                color=_colour(i),
                markersize=10,
                markeredgecolor="k",
                linestyle="none",
                label="_nolegend_",
                zorder=5,
            )
    means, _ = all_target_moments(sc0)
    ax.plot(means[t, :, 0], means[t, :, 1], "k*", markersize=11, label="_nolegend_", zorder=6)
    handles = [
        Line2D([], [], color=_colour(i), linewidth=2, label=f"pursuer {i + 1}")
        for i in range(results[0].positions.shape[1])
    ]
    handles += [
        Line2D(
            [],
            [],
            color="0.3",
            marker=markers[k % len(markers)],
            linestyle=styles[k % len(styles)],
            label=lab,
        )
        for k, lab in enumerate(labels)
    ]
    handles += [
        Line2D(
            [],
            [],
            color="k",
            marker="*",
            markersize=11,
            linestyle="none",
            label=f"target means (t = {t})",
        )
    ]
    ax.legend(
        handles=handles,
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
        u, _ = _inputs(res)
        efforts.append(np.linalg.norm(u.transpose(1, 0, 2).reshape(u.shape[1], -1), axis=1))
    top = 1.15 * max(float(np.max(e)) for e in efforts)
    for k, (ax, effort, lab) in enumerate(zip(axes, efforts, labels, strict=True)):
        n = effort.size
        bars = ax.bar(range(1, n + 1), effort, color=[_colour(i) for i in range(n)])
        ax.bar_label(bars, fmt="%.2f", fontsize="small")
        ax.set_xticks(range(1, n + 1))
        ax.set_xlabel("pursuer")
        ax.set_title(lab)
        ax.set_ylim(0, top)
        if k == 0:
            ax.set_ylabel(r"control effort $\|u^i\|_2$")
        else:
            ax.tick_params(labelleft=False)
    return fig


def animate(
    result: RunResult, scenario: Scenario, path: str | os.PathLike[str], fps: int = 5, dpi: int = 80
) -> Path:
    """Write an animated GIF of the aggregate density under the moving fleet (one frame per step).

    The file is written through a temporary sibling, so it appears whole or not at all.
    """
    _need_2d(scenario)
    quad = integration_grid(scenario.region, scenario.grid)
    W = coverage_weights(scenario, quad)
    means, _ = all_target_moments(scenario)
    pos = result.positions
    # each frame scaled to its own peak: densities are sharp early and flat late, and one
    # colour scale for all would show nothing after the first steps
    frames = [_density_grid(scenario, quad, W[t]) for t in range(W.shape[0])]
    frames = [f / f.max() if f.max() > 0 else f for f in frames]
    fig = Figure(figsize=(5.2, 5.2), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x, y = quad.axes
    mesh = ax.pcolormesh(x, y, frames[0], shading="nearest", cmap="viridis", vmin=0.0, vmax=1.0)
    fig.colorbar(mesh, ax=ax, shrink=0.8, label="aggregate likelihood / its peak at t")
    box = _frame(ax, scenario)
    (stars,) = ax.plot(
        means[0, :, 0],
        means[0, :, 1],
        "*",
        color="w",
        markeredgecolor="k",
        markersize=10,
        label="target means",
    )
    trails = [ax.plot([], [], "-", color=_colour(i), linewidth=1.2)[0] for i in range(pos.shape[1])]
    heads = [
        ax.plot(
            [],
            [],
            "s",
            color=_colour(i),
            markersize=8,
            markeredgecolor="white",
            label=f"pursuer {i + 1}",
        )[0]
        for i in range(pos.shape[1])
    ]
    circles = _footprints(ax, scenario, pos[0])
    _legend_below(ax)
    ax.set_title(f"{result.scenario}: t = {pos.shape[0] - 1}")
    fig.draw_without_rendering()  # lay the figure out once, then keep that layout
    fig.set_layout_engine("none")
    # Blitting: what moves is drawn on a saved background, frame after frame (a full redraw
    # of every frame, as FuncAnimation.save does, costs ten times as much, mostly in text).
    moving: list[Any] = [mesh, box, stars, *trails, *circles, *heads, ax.title]
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for t in range(len(frames)):
        mesh.set_array(frames[t].ravel())
        stars.set_data(means[t, :, 0], means[t, :, 1])
        for i, (trail, head) in enumerate(zip(trails, heads, strict=True)):
            trail.set_data(pos[: t + 1, i, 0], pos[: t + 1, i, 1])
            head.set_data([pos[t, i, 0]], [pos[t, i, 1]])
        for circle, p in zip(circles, pos[t], strict=False):
            circle.center = tuple(p)
        ax.set_title(f"{result.scenario}: t = {t}")
        canvas.restore_region(background)
        for artist in moving:
            fig.draw_artist(artist)
        w, h = canvas.get_width_height()
        images.append(
            Image.frombuffer("RGBA", (w, h), bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1)
            .convert("RGB")
            .quantize(method=Image.Quantize.MEDIANCUT)
        )
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".gif", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            images[0].save(
                f,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=int(1000 / fps),
                loop=0,
            )
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _default_mode(target)
    return target


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 130) -> Path:
    """Save a figure as PNG atomically (through :func:`pursuit_nlp.results.atomic_write`)."""
    target = Path(path)
    atomic_write(target, lambda f: fig.savefig(f, format="png", dpi=dpi))
    _default_mode(target)
    return target


def _default_mode(path: Path) -> None:
    """Give a file the permissions of a normally created one (``mkstemp`` makes it 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def save_figures(
    result: RunResult,
    scenario: Scenario,
    outdir: str | os.PathLike[str],
    animation: bool = False,
    on_figure: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write the run's figures into ``outdir`` (names in :data:`FIGURE_FILES`).

    Spatial figures (trajectories, density, animation) are made only for 2-D regions.
    ``on_figure(name)`` is called after each file.  Returns the paths written.
    """
    out = Path(outdir)
    jobs: list[tuple[str, Callable[[], Any]]] = []
    if scenario.dim == 2:
        jobs.append(("trajectories", lambda: plot_snapshots(result, scenario)))
        jobs.append(("density", lambda: plot_density(result, scenario).figure))
    jobs.append(("control_effort", lambda: plot_control_effort(result)))
    jobs.append(("objective", lambda: plot_objective(result, scenario).figure))
    written = []
    for name, make in jobs:
        written.append(save_figure(make(), out / FIGURE_FILES[name]))
        if on_figure is not None:
            on_figure(name)
    if animation and scenario.dim == 2:
        written.append(animate(result, scenario, out / FIGURE_FILES["animation"]))
        if on_figure is not None:
            on_figure("animation")
    return written

"""Figures of a run: trajectory snapshots (Fig. 4), aggregate density (Fig. 3), control
effort (Fig. 8) and the objective per step.

Every function is pure (see :mod:`pursuit_nlp.plotting`) and draws what the result holds
(positions, controls, the targets' moments, the coverage weights), computing nothing of
the method again.  Spatial figures are for 2-D regions.  The sweeps of Figs. 2, 7 and 8
are in :mod:`pursuit_nlp.sweep_plots`, the animation in :mod:`pursuit_nlp.animation`, a
campaign's figures in :mod:`pursuit_nlp.campaign_plots`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure, FigureBase
from matplotlib.patches import Ellipse

from .plotting import (
    check_step,
    colour,
    density_image,
    draw_footprints,
    draw_homes,
    draw_prior_maps,
    draw_region,
    legend_below,
    need_2d,
    new_axes,
    pursuer_style,
    region_size,
    result_inputs,
    result_moments,
    result_weights,
    save_figure,
)
from .quadrature import integration_grid
from .results import RunResult
from .scenario import Scenario

__all__ = [
    "FIGURE_FILES",
    "plot_aggregate_density",
    "plot_control_effort",
    "plot_density",
    "plot_objective",
    "plot_snapshot",
    "plot_snapshots",
    "save_figures",
    "snapshot_times",
]

#: Files written by :func:`save_figures`, by figure.
FIGURE_FILES = {
    "trajectories": "trajectories.png",
    "density": "density.png",
    "control_effort": "control_effort.png",
    "objective": "objective.png",
    "animation": "animation.gif",
}
_PAPER_TIMES = (6, 14, 22, 30)


def snapshot_times(steps: int) -> tuple[int, ...]:
    """The paper's snapshot times ``t = 6, 14, 22, 30`` scaled to ``steps`` (distinct, >= 1)."""
    times = sorted({max(1, round(steps * k / 30)) for k in _PAPER_TIMES})
    return tuple(min(t, steps) for t in times)


def _ellipse_axes(cov: np.ndarray) -> tuple[float, float, float]:
    """Semi-axes (major, minor) and angle in degrees of the 1-sigma ellipse of a 2x2 covariance."""
    s, V = np.linalg.eigh(cov)
    s = np.clip(s, 0.0, None)
    return (
        float(np.sqrt(s[1])),
        float(np.sqrt(s[0])),
        float(np.degrees(np.arctan2(V[1, 1], V[0, 1]))),
    )


def _draw_targets(
    ax: Axes, means: np.ndarray, covs: np.ndarray, sigmas: Sequence[float] = (1.0, 2.0)
) -> None:
    for k, (mu, cov) in enumerate(zip(means, covs, strict=True)):
        a, b, angle = _ellipse_axes(cov)
        if a <= 1e-9:
            continue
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
    if len(means):
        ax.plot(means[:, 0], means[:, 1], "k*", markersize=9, label="target means", zorder=5)


def plot_snapshot(
    result: RunResult, scenario: Scenario, t: int, ax: Axes | None = None, legend: bool = True
) -> Axes:
    """The fleet and the targets at step ``t`` (one panel of Fig. 4).

    Draws the region box, the scenario's prior heat maps at ``t = 0`` as an underlay, the
    targets' means (black ``*``) with their 1- and 2-sigma covariance ellipses at ``t``,
    each pursuer's path up to ``t`` (squares, one line labelled ``pursuer i`` per pursuer),
    the circle where its sensing falls to 0.5 and the pursuers' homes (hollow pentagons).
    """
    need_2d(scenario)
    t = check_step(t, scenario.steps)
    ax = new_axes(ax, region_size(scenario, 5.0))
    draw_region(ax, scenario, result.positions)
    draw_prior_maps(ax, scenario)
    means, covs = result_moments(result)
    _draw_targets(ax, means[t], covs[t])
    pos = result.positions
    for i in range(pos.shape[1]):
        marker, label = pursuer_style(scenario, i)
        ax.plot(
            pos[: t + 1, i, 0],
            pos[: t + 1, i, 1],
            "-" + marker,
            color=colour(i),
            markersize=3.0,
            linewidth=1.2,
            label=label,
            zorder=4,
        )
        ax.plot(
            pos[t, i, 0],
            pos[t, i, 1],
            marker,
            color=colour(i),
            markersize=8,
            markeredgecolor="k",
            label="_nolegend_",
            zorder=6,
        )
    draw_footprints(ax, scenario, pos[t])
    draw_homes(ax, scenario)
    ax.set_title(f"t = {t}")
    if legend:
        legend_below(ax)
    return ax


def plot_snapshots(
    result: RunResult, scenario: Scenario, times: Sequence[int] | None = None
) -> Figure:
    """Fig. 4: snapshots side by side (default ``t = 6, 14, 22, 30`` scaled to the run's steps).

    The figure's last axes holds only the shared legend.
    """
    times = tuple(times) if times is not None else snapshot_times(scenario.steps)
    _, panel = region_size(scenario, 3.3, extra=1.2)
    fig = Figure(figsize=(3.3 * len(times) + 0.4, panel + 0.5), layout="constrained")
    FigureCanvasAgg(fig)
    # The legend gets an axes row of its own: a figure legend "outside" the panels, or
    # sharey, throws constrained layout off with equal-aspect panels.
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


def plot_aggregate_density(
    scenario: Scenario,
    t: int,
    weights: np.ndarray,
    ax: Axes | None = None,
    positions: np.ndarray | None = None,
    means: np.ndarray | None = None,
    colorbar: bool = True,
) -> Axes:
    """Fig. 3: the aggregate likelihood ``Phi_bar_t`` over Q at step ``t``, as image and contours.

    ``weights`` are the step's coverage weights ``(K,)`` (what the planner sees), shown per
    unit area.  ``positions`` ``(n, m)``, if given, are drawn as squares with their f = 0.5
    circles, and ``means`` ``(N, m)`` as stars.
    """
    need_2d(scenario)
    t = check_step(t, scenario.steps)
    # the region's axes take about 4.4 of the 6 inches; the colour bar and its label the rest
    ax = new_axes(ax, (6.0, region_size(scenario, 4.4, extra=2.0)[1]))
    quad = integration_grid(scenario.region, scenario.grid)
    Z = density_image(quad, np.asarray(weights))
    x, y = quad.axes
    mesh = ax.pcolormesh(x, y, Z, shading="nearest", cmap="viridis", zorder=0)
    if np.ptp(Z) > 0:
        ax.contour(x, y, Z, levels=6, colors="white", linewidths=0.6, alpha=0.7, zorder=1)
    draw_region(ax, scenario, positions)
    if means is not None and len(means):
        ax.plot(
            means[:, 0],
            means[:, 1],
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
            marker, label = pursuer_style(scenario, i)
            ax.plot(
                p[0],
                p[1],
                marker,
                color=colour(i),
                markersize=9,
                markeredgecolor="white",
                label=label,
                zorder=6,
            )
        draw_footprints(ax, scenario, pos)
    if means is not None or positions is not None:
        legend_below(ax)
    if colorbar:
        what = "aggregate likelihood" if scenario.aggregate == "sum" else "union likelihood"
        # the colour bar as tall as the region's axes (not as their share of the figure)
        cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
        ax.get_figure().colorbar(mesh, cax=cax, label=f"{what} (per unit area)")
    ax.set_title(f"aggregate density at t = {t}")
    return ax


def plot_density(
    result: RunResult, scenario: Scenario, t: int | None = None, ax: Axes | None = None
) -> Axes:
    """The aggregate density at step ``t`` (default: the last) under the pursuers of ``result``."""
    t = scenario.steps if t is None else check_step(t, scenario.steps)
    means, _ = result_moments(result)
    ax = plot_aggregate_density(
        scenario, t, result_weights(result)[t], ax=ax, positions=result.positions[t], means=means[t]
    )
    ax.set_title(f"{result.scenario}: density and fleet, t = {t}")
    return ax


def plot_control_effort(result: RunResult) -> Figure:
    """Fig. 8 for one run: each pursuer's input sequence's 2-norm (bars) and ``|u_t|`` per step.

    The left axes holds one bar per pursuer, the right one line per pursuer.
    """
    u, source = result_inputs(result)
    T, n = u.shape[0], u.shape[1]
    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax_bar, ax_line = fig.subplots(1, 2, width_ratios=(1, 2))
    effort = np.linalg.norm(u.reshape(T, n, -1).transpose(1, 0, 2).reshape(n, -1), axis=1)
    bars = ax_bar.bar(range(1, n + 1), effort, color=[colour(i) for i in range(n)])
    ax_bar.bar_label(bars, fmt="%.2f", fontsize="small")
    ax_bar.set_xticks(range(1, n + 1))
    ax_bar.set(xlabel="pursuer", ylabel=r"$\|u^i\|_2$ over all steps", title="control effort")
    ax_bar.margins(y=0.15)
    steps = np.arange(1, T + 1)
    for i in range(n):
        ax_line.plot(
            steps,
            np.linalg.norm(u[:, i], axis=-1),
            "-o",
            markersize=3,
            color=colour(i),
            label=f"pursuer {i + 1}",
        )
    ax_line.set(
        xlabel="step t", ylabel=r"$\|u^i_t\|_2$", title=f"input magnitude per step ({source})"
    )
    ax_line.legend(fontsize="small")
    ax_line.set_ylim(bottom=0)
    fig.suptitle(result.scenario)
    return fig


def plot_objective(result: RunResult, ax: Axes | None = None) -> Axes:
    """``H_bar_t(p_t)`` per step; steps that did not converge are marked with a red ``x``.

    When the result holds its weights, also the mass of ``Phi_bar_t`` inside Q (the value
    ``H`` would take if every point were detected for sure), an upper bound.
    """
    ax = new_axes(ax, (6.0, 3.6))
    H = np.asarray(result.objective)
    steps = np.arange(1, H.size + 1)
    ax.plot(steps, H, "-o", color="tab:blue", markersize=3.5, label=r"$\bar H_t(p_t)$")
    bad = np.array(result.failed_steps, dtype=int)
    if bad.size:
        ax.plot(
            bad, H[bad - 1], "x", color="tab:red", markersize=9, mew=2, label="did not converge"
        )
    if result.weights is not None:
        mass = result.weights.sum(axis=1)[1:]
        ax.plot(steps, mass, "--", color="0.4", label=r"mass of $\bar\Phi_t$ in Q (bound)")
    ax.set(
        xlabel="step t",
        ylabel="expected coverage",
        title=f"{result.scenario}: objective per step (total {result.objective_total:.4g})",
    )
    ax.set_ylim(bottom=0)
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    return ax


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
    jobs: list[tuple[str, Callable[[], FigureBase]]] = []
    if scenario.dim == 2:
        jobs.append(("trajectories", lambda: plot_snapshots(result, scenario)))
        jobs.append(("density", lambda: plot_density(result, scenario).get_figure()))
    jobs.append(("control_effort", lambda: plot_control_effort(result)))
    jobs.append(("objective", lambda: plot_objective(result).get_figure()))
    written = []
    for name, make in jobs:
        written.append(save_figure(make(), out / FIGURE_FILES[name]))
        if on_figure is not None:
            on_figure(name)
    if animation and scenario.dim == 2:
        from .animation import animate

        written.append(animate(result, scenario, out / FIGURE_FILES["animation"]))
        if on_figure is not None:
            on_figure("animation")
    return written

"""An animated GIF of a run: the aggregate density under the moving fleet, one frame per step."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from .files import write_file
from .plotting import (
    colour,
    density_image,
    draw_footprints,
    draw_region,
    legend_below,
    need_2d,
    pursuer_style,
    result_moments,
    result_weights,
)
from .quadrature import integration_grid
from .results import RunResult
from .scenario import Scenario

__all__ = ["animate"]


def _frames(result: RunResult, scenario: Scenario) -> list[Any]:
    """The density of every step, each scaled to its own peak: densities are sharp early
    and flat late, and one colour scale for all would show nothing after the first steps."""
    quad = integration_grid(scenario.region, scenario.grid)
    W = result_weights(result)
    frames = [density_image(quad, W[t]) for t in range(W.shape[0])]
    return [f / f.max() if f.max() > 0 else f for f in frames]


def _draw_first(fig: Figure, result: RunResult, scenario: Scenario, frame: Any) -> dict[str, Any]:
    """Draw the first frame; returns the artists that move from frame to frame."""
    quad = integration_grid(scenario.region, scenario.grid)
    means, _ = result_moments(result)
    pos = result.positions
    ax = fig.add_subplot()
    x, y = quad.axes
    mesh = ax.pcolormesh(x, y, frame, shading="nearest", cmap="viridis", vmin=0.0, vmax=1.0)
    fig.colorbar(mesh, ax=ax, shrink=0.8, label="aggregate likelihood / its peak at t")
    box = draw_region(ax, scenario, pos)
    (stars,) = ax.plot(
        means[0, :, 0],
        means[0, :, 1],
        "*",
        color="w",
        markeredgecolor="k",
        markersize=10,
        label="target means",
    )
    trails = [ax.plot([], [], "-", color=colour(i), linewidth=1.2)[0] for i in range(pos.shape[1])]
    styles = [pursuer_style(scenario, i) for i in range(pos.shape[1])]
    heads = [
        ax.plot(
            [],
            [],
            styles[i][0],
            color=colour(i),
            markersize=8,
            markeredgecolor="white",
            label=styles[i][1],
        )[0]
        for i in range(pos.shape[1])
    ]
    circles = draw_footprints(ax, scenario, pos[0])
    legend_below(ax)
    ax.set_title(f"{result.scenario}: t = {pos.shape[0] - 1}")
    return {
        "ax": ax,
        "mesh": mesh,
        "box": box,
        "stars": stars,
        "trails": trails,
        "heads": heads,
        "circles": circles,
    }


def _move(art: dict[str, Any], result: RunResult, t: int, frame: Any) -> None:
    """Set the moving artists to step ``t``."""
    means, _ = result_moments(result)
    pos = result.positions
    art["mesh"].set_array(frame.ravel())
    art["stars"].set_data(means[t, :, 0], means[t, :, 1])
    for i, (trail, head) in enumerate(zip(art["trails"], art["heads"], strict=True)):
        trail.set_data(pos[: t + 1, i, 0], pos[: t + 1, i, 1])
        head.set_data([pos[t, i, 0]], [pos[t, i, 1]])
    for circle, p in zip(art["circles"], pos[t], strict=False):
        circle.center = tuple(p)
    art["ax"].set_title(f"{result.scenario}: t = {t}")


def animate(
    result: RunResult, scenario: Scenario, path: str | os.PathLike[str], fps: int = 5, dpi: int = 80
) -> Path:
    """Write an animated GIF of the aggregate density under the moving fleet (one frame per step).

    The file appears whole or not at all (:func:`~pursuit_nlp.files.write_file`).
    """
    need_2d(scenario)
    frames = _frames(result, scenario)
    fig = Figure(figsize=(5.2, 5.2), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    art = _draw_first(fig, result, scenario, frames[0])
    fig.draw_without_rendering()  # lay the figure out once, then keep that layout
    fig.set_layout_engine("none")
    # Blitting: what moves is drawn on a saved background, frame after frame (a full redraw
    # of every frame, as FuncAnimation.save does, costs far more, mostly in text).
    moving: list[Any] = [
        art["mesh"],
        art["box"],
        art["stars"],
        *art["trails"],
        *art["circles"],
        *art["heads"],
        art["ax"].title,
    ]
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for t, frame in enumerate(frames):
        _move(art, result, t, frame)
        canvas.restore_region(background)
        for artist in moving:
            fig.draw_artist(artist)
        w, h = canvas.get_width_height()
        image = Image.frombuffer("RGBA", (w, h), bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1)
        images.append(image.convert("RGB").quantize(method=Image.Quantize.MEDIANCUT))
    return write_file(
        path,
        lambda f: images[0].save(
            f,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=int(1000 / fps),
            loop=0,
        ),
    )

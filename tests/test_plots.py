"""The figures (plots.py, sweep_plots.py, animation.py, campaign_plots.py): pure functions
that return what they drew, one artist per thing, drawing what the result holds."""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from pathlib import Path

import numpy as np
import pytest
from factories import TINY_STEPS, one_dimensional, small_dict, tiny
from matplotlib.axes import Axes
from matplotlib.collections import QuadMesh
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Rectangle
from PIL import Image

import pursuit_nlp as pn
from pursuit_nlp import campaign_plots, plots, sweep_plots
from pursuit_nlp.animation import animate
from pursuit_nlp.campaign import Campaign, run_campaign
from pursuit_nlp.episodes import Episode
from pursuit_nlp.metrics import per_step_band
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.sensing import footprint_radius
from pursuit_nlp.weights import step_weights


@pytest.fixture(scope="module")
def tiny_sc() -> pn.Scenario:
    return pn.load_scenario(tiny())


@pytest.fixture(scope="module")
def result(tiny_sc: pn.Scenario) -> pn.RunResult:
    return pn.solve(tiny_sc)


@pytest.fixture(scope="module")
def unconverged() -> tuple[pn.Scenario, pn.RunResult]:
    sc = pn.load_scenario(tiny(planner={"max_iter": 1}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        return sc, pn.solve(sc)


def pursuer_lines(ax: Axes) -> list:
    return [ln for ln in ax.lines if ln.get_label().startswith("pursuer ")]


def test_snapshot_times_scale_the_papers_times():
    assert plots.snapshot_times(30) == (6, 14, 22, 30)
    assert plots.snapshot_times(60) == (12, 28, 44, 60)
    assert plots.snapshot_times(4) == (1, 2, 3, 4)
    assert plots.snapshot_times(1) == (1,)


def test_snapshot_draws_one_path_two_ellipses_per_target_and_footprints(tiny_sc, result):
    ax = plots.plot_snapshot(result, tiny_sc, 2)
    assert isinstance(ax, Axes)
    paths = pursuer_lines(ax)
    assert len(paths) == tiny_sc.n_pursuers
    for i, line in enumerate(paths):  # the path up to t = 2, start included
        np.testing.assert_allclose(line.get_xydata(), result.positions[:3, i])
    assert sum(type(p) is Ellipse for p in ax.patches) == 2 * tiny_sc.n_targets
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == tiny_sc.n_pursuers
    assert circles[0].radius == pytest.approx(footprint_radius(0.25))
    assert sum(isinstance(p, Rectangle) for p in ax.patches) == 1
    (stars,) = [ln for ln in ax.lines if ln.get_marker() == "*"]
    means, _ = pn.target_moments(tiny_sc, 2)
    np.testing.assert_allclose(stars.get_xydata(), means)
    assert (
        ax.get_aspect() == 1.0 and ax.get_xlabel() and ax.get_ylabel() and ax.get_title() == "t = 2"
    )
    assert ax.get_legend() is not None


def test_snapshot_draws_on_the_given_axes(tiny_sc, result):
    ax = Figure().add_subplot()
    assert plots.plot_snapshot(result, tiny_sc, 1, ax=ax, legend=False) is ax
    assert ax.get_legend() is None


def test_snapshot_at_t0_has_no_ellipses(tiny_sc, result):
    ax = plots.plot_snapshot(result, tiny_sc, 0)
    assert not any(type(p) is Ellipse for p in ax.patches)  # zero covariance at t = 0


def test_no_footprint_when_f0_is_below_one_half(result):
    sc = pn.load_scenario(
        tiny(pursuers={**small_dict()["pursuers"], "sensing": {"lambda": 1.0, "f0": 0.4}})
    )
    ax = plots.plot_snapshot(result, sc, 1)
    assert not [p for p in ax.patches if type(p) is Circle]


@pytest.mark.parametrize("t", [-1, TINY_STEPS + 1, 1.5])
def test_bad_step_is_a_value_error(tiny_sc, result, t):
    with pytest.raises(ValueError, match="t: must be an integer step"):
        plots.plot_snapshot(result, tiny_sc, t)


def test_snapshots_figure_has_one_panel_per_time_and_a_legend_row(tiny_sc, result):
    fig = plots.plot_snapshots(result, tiny_sc)
    assert isinstance(fig, Figure)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["t = 1", "t = 2", "t = 3", "t = 4"]
    assert all(len(pursuer_lines(ax)) == tiny_sc.n_pursuers for ax in panels)
    (key,) = [ax for ax in fig.axes if not ax.get_title()]
    assert key.get_legend() is not None


def test_aggregate_density_is_the_coverage_weights_per_area(tiny_sc):
    quad = integration_grid(tiny_sc.region, tiny_sc.grid)
    W = step_weights(tiny_sc, quad, 3)
    ax = plots.plot_aggregate_density(tiny_sc, 3, W)
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    Z = np.asarray(mesh.get_array()).reshape(10, 10)
    np.testing.assert_allclose(Z, np.clip(W / quad.weights, 0, None).reshape(10, 10).T)
    assert mesh.colorbar is not None  # with its colour bar
    bare = plots.plot_aggregate_density(tiny_sc, 3, W, colorbar=False)
    (bare_mesh,) = [c for c in bare.collections if isinstance(c, QuadMesh)]
    assert bare_mesh.colorbar is None
    assert not pursuer_lines(ax)


def test_density_shows_the_fleet_at_t(tiny_sc, result):
    ax = plots.plot_density(result, tiny_sc)
    lines = pursuer_lines(ax)
    assert len(lines) == tiny_sc.n_pursuers
    np.testing.assert_allclose([ln.get_xydata()[0] for ln in lines], result.positions[TINY_STEPS])
    assert f"t = {TINY_STEPS}" in ax.get_title()


def test_control_effort_bars_are_the_2_norms(tiny_sc, result):
    fig = plots.plot_control_effort(result)
    ax_bar, ax_line = fig.axes
    heights = [b.get_height() for b in ax_bar.patches]
    expected = [np.linalg.norm(result.controls[:, i]) for i in range(tiny_sc.n_pursuers)]
    np.testing.assert_allclose(heights, expected)
    lines = pursuer_lines(ax_line)
    assert len(lines) == tiny_sc.n_pursuers
    np.testing.assert_allclose(lines[0].get_ydata(), np.linalg.norm(result.controls[:, 0], axis=1))


def test_objective_plot_marks_unconverged_steps(tiny_sc, result, unconverged):
    ax = plots.plot_objective(result)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), result.objective)
    assert len(ax.lines) == 2  # H_t and the bound
    assert np.all(ax.lines[1].get_ydata() >= ax.lines[0].get_ydata() - 1e-9)
    _, bad = unconverged
    ax = plots.plot_objective(bad)
    (marks,) = [ln for ln in ax.lines if ln.get_label() == "did not converge"]
    np.testing.assert_array_equal(marks.get_xdata(), bad.failed_steps)


def test_save_figures_writes_the_pngs(tiny_sc, result, tmp_path):
    written = plots.save_figures(result, tiny_sc, tmp_path)
    assert sorted(p.name for p in written) == sorted(
        ["trajectories.png", "density.png", "control_effort.png", "objective.png"]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written)


def test_one_dimensional_runs_get_the_figures_that_make_sense(tmp_path):
    sc = pn.load_scenario(one_dimensional(steps=3, cells=20, starts=(-1.0,)))
    res = pn.solve(sc)
    written = plots.save_figures(res, sc, tmp_path, animation=True)
    assert sorted(p.name for p in written) == ["control_effort.png", "objective.png"]
    with pytest.raises(ValueError, match="2-D region"):
        plots.plot_snapshot(res, sc, 1)


def test_nothing_goes_through_pyplot(tiny_sc, result):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plots.plot_snapshots(result, tiny_sc)
    plots.plot_density(result, tiny_sc)
    assert plt.get_fignums() == before


# ---------------------------------------------------------------------------
# Sweeps (sweep_plots.py) and the animation (animation.py)


def test_sensing_plot_has_one_line_per_lambda():
    ax = sweep_plots.plot_sensing((0.25, 1.0, 2.0))
    lines = [ln for ln in ax.lines if ln.get_label().startswith("$\\lambda")]
    assert len(lines) == 3
    for ln, lam in zip(lines, (0.25, 1.0, 2.0), strict=True):
        d, f = ln.get_xdata(), ln.get_ydata()
        np.testing.assert_allclose(f, np.exp(-lam * d**2))


def test_final_configurations_overlay_runs_with_markers(tiny_sc, result, unconverged):
    _, other = unconverged
    ax = sweep_plots.plot_final_configurations([result, other], [tiny_sc, tiny_sc], ["a", "b"])
    n = tiny_sc.n_pursuers
    paths = [ln for ln in ax.lines if len(ln.get_xdata()) == TINY_STEPS + 1]
    assert len(paths) == 2 * n
    assert {ln.get_marker() for ln in paths} == {"s", "o"}
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[:n] == [f"pursuer {i + 1}" for i in range(n)] and "a" in texts and "b" in texts
    with pytest.raises(ValueError, match="one length"):
        sweep_plots.plot_final_configurations([result], [tiny_sc, tiny_sc], ["a"])


def test_effort_comparison_has_one_panel_per_run(tiny_sc, result, unconverged):
    _, other = unconverged
    fig = sweep_plots.plot_effort_comparison([result, other], ["a", "b"])
    assert [ax.get_title() for ax in fig.axes] == ["a", "b"]
    assert all(len(ax.patches) == tiny_sc.n_pursuers for ax in fig.axes)
    assert fig.axes[0].get_ylim() == fig.axes[1].get_ylim()


def test_animation_is_a_gif_with_a_frame_per_step(tiny_sc, result, tmp_path):
    path = animate(result, tiny_sc, tmp_path / "a.gif")
    with Image.open(path) as img:
        assert img.n_frames == TINY_STEPS + 1
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


# ---------------------------------------------------------------------------
# What the figures read from the result


def test_the_figures_draw_the_moments_and_weights_the_result_holds(
    tiny_sc: pn.Scenario, result: pn.RunResult
) -> None:
    """Moved targets in the result move the stars of the snapshot; other weights in the
    result are the density drawn and the objective's bound: nothing is computed again."""
    moved = dataclasses.replace(
        result,
        target_means=result.target_means + 0.5,
        weights=2.0 * result.weights,
    )
    ax = plots.plot_snapshot(moved, tiny_sc, 2)
    (stars,) = [ln for ln in ax.lines if ln.get_marker() == "*"]
    np.testing.assert_allclose(stars.get_xydata(), result.target_means[2] + 0.5)
    quad = integration_grid(tiny_sc.region, tiny_sc.grid)
    ax = plots.plot_density(moved, tiny_sc, 3)
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    expected = np.clip(2.0 * result.weights[3] / quad.weights, 0, None).reshape(10, 10).T
    np.testing.assert_allclose(np.asarray(mesh.get_array()).reshape(10, 10), expected)
    ax = plots.plot_objective(moved)
    np.testing.assert_allclose(ax.lines[1].get_ydata(), 2.0 * result.weights.sum(axis=1)[1:])


def test_a_result_read_from_json_has_no_weights_to_draw(
    tiny_sc: pn.Scenario, result: pn.RunResult, tmp_path: Path
) -> None:
    """result.json holds no coverage weights: the figures that need them say so (read
    result.npz instead); those that do not are drawn as ever."""
    result.to_json(tmp_path / "result.json")
    back = pn.RunResult.from_json(tmp_path / "result.json")
    assert back.weights is None
    for draw in (
        lambda: plots.plot_density(back, tiny_sc),
        lambda: animate(back, tiny_sc, tmp_path / "a.gif"),
    ):
        with pytest.raises(ValueError, match=r"no coverage weights .*result\.npz"):
            draw()
    ax = plots.plot_objective(back)
    assert len(ax.lines) == 1  # H_t, without the bound
    assert plots.plot_snapshots(back, tiny_sc) is not None
    no_moments = dataclasses.replace(back, target_means=None, target_covs=None)
    with pytest.raises(ValueError, match="no target moments"):
        plots.plot_snapshot(no_moments, tiny_sc, 1)
    assert not (tmp_path / "a.gif").exists()


def test_campaign_figures_draw_each_campaign_s_band(tmp_path: Path) -> None:
    sc = pn.load_scenario(tiny(grid={"cells": [8, 8]}))
    campaigns = [run_campaign(sc, 3, mode, seed=1) for mode in ("open", "closed")]
    ax = campaign_plots.plot_detected_fraction(campaigns)
    assert isinstance(ax, Axes)
    labels = [ln.get_label() for ln in ax.lines]
    assert labels == ["open loop (3 runs)", "closed loop (3 runs)"]
    det = np.stack([e.detected.mean(axis=1) for e in campaigns[1].episodes])
    np.testing.assert_allclose(ax.lines[1].get_ydata(), per_step_band(det)["mean"])
    ax = campaign_plots.plot_tracking_error(campaigns)
    err = np.stack([e.tracking_error.mean(axis=1) for e in campaigns[0].episodes])
    np.testing.assert_allclose(ax.lines[0].get_ydata(), per_step_band(err)["mean"])
    ax = campaign_plots.plot_first_detection(campaigns)
    # per campaign, its bars count every target of every episode once ("never" the last)
    bars = len(ax.patches) // 2
    for k, c in enumerate(campaigns):
        heights = [p.get_height() for p in ax.patches[k * bars : (k + 1) * bars]]
        assert sum(heights) == c.runs * sc.n_targets
        never = sum(int(np.isnan(e.first_detection).sum()) for e in c.episodes)
        assert heights[-1] == never
    written = campaign_plots.save_campaign_figures(campaigns, tmp_path)
    assert sorted(p.name for p in written) == [
        "detected_fraction.png",
        "first_detection.png",
        "tracking_error.png",
    ]
    for path in written:
        with Image.open(path) as img:
            assert img.format == "PNG"


# ---------------------------------------------------------------------------
# Nothing hidden, nothing out of place


@pytest.mark.parametrize("runs", [2, 3, 7, 12])
def test_final_markers_of_runs_that_end_together_are_all_visible(tiny_sc, result, runs):
    """Fig. 7 with runs whose final positions coincide (the same run ``runs`` times): at
    each final position, every marker drawn over another is smaller than it, so each
    shows at least as a ring."""
    ax = sweep_plots.plot_final_configurations(
        [result] * runs, [tiny_sc] * runs, [f"run {k}" for k in range(runs)]
    )
    finals = [ln for ln in ax.lines if len(ln.get_xdata()) == 1 and ln.get_marker() != "*"]
    assert len(finals) == runs * tiny_sc.n_pursuers
    for i in range(tiny_sc.n_pursuers):
        here = [ln for ln in finals if np.allclose(ln.get_xydata()[0], result.positions[-1, i])]
        assert len(here) == runs
        here.sort(key=lambda ln: ln.get_zorder())
        zorders = [ln.get_zorder() for ln in here]
        sizes = [ln.get_markersize() for ln in here]
        assert len(set(zorders)) == runs, zorders  # a defined drawing order
        assert all(a > b for a, b in itertools.pairwise(sizes)), sizes


def _campaign(mode: str, detected: np.ndarray) -> Campaign:
    """A campaign whose episodes detected ``detected`` ``(runs, T, N)`` (the rest zeros)."""
    runs, T, N = detected.shape
    episodes = [
        Episode(
            mode=mode,
            episode=e,
            positions=np.zeros((T + 1, 1, 2)),
            truth=np.zeros((T + 1, N, 2)),
            detected=detected[e],
            detections=detected[e].astype(int),
            belief_mean=np.zeros((T, N, 2)),
            belief_inside=np.ones((T, N)),
            tracking_error=np.ones((T, N)),
        )
        for e in range(runs)
    ]
    return Campaign("synthetic", mode, 0, episodes, 1.0, 1, "local")


def _first_at(T: int, firsts: list[list[int | None]]) -> np.ndarray:
    """Detections ``(runs, T, N)``: target ``i`` of run ``e`` first seen at step
    ``firsts[e][i]`` (1-based; None: never) and every step after."""
    det = np.zeros((len(firsts), T, len(firsts[0])), dtype=bool)
    for e, row in enumerate(firsts):
        for i, s in enumerate(row):
            if s is not None:
                det[e, s - 1 :, i] = True
    return det


@pytest.fixture(scope="module")
def loops() -> tuple[Campaign, Campaign]:
    """Open and closed loop over 6 steps, 3 targets, 2 runs; no first detection after 3."""
    T = 6
    open_ = _campaign("open", _first_at(T, [[1, 3, None], [1, None, None]]))
    closed = _campaign("closed", _first_at(T, [[1, 2, 2], [1, 3, None]]))
    return open_, closed


def test_first_detection_bars_are_apart_coloured_and_end_with_the_data(loops):
    """One colour per loop, no two bars overlapping in x, and the x axis ending at the
    last step with a first detection (3 of 6) and the "never" bar, not at ``T + 1``."""
    open_, closed = loops
    ax = campaign_plots.plot_first_detection([open_, closed])
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2", "3", "never"]
    never_x = ax.get_xticks()[-1]
    assert never_x < 6  # set one step past the last step with data (3), not at T + 1 = 7
    bars = [list(c.patches) for c in ax.containers]
    assert len(bars) == 2 and all(len(b) == 4 for b in bars)
    assert [b.get_height() for b in bars[0]] == [2, 0, 1, 3]  # open: steps 1, 2, 3, never
    assert [b.get_height() for b in bars[1]] == [2, 2, 1, 1]
    colours = [{tuple(b.get_facecolor()) for b in side} for side in bars]
    assert all(len(c) == 1 for c in colours) and colours[0] != colours[1]
    spans = sorted((b.get_x(), b.get_x() + b.get_width()) for side in bars for b in side)
    assert all(end <= start + 1e-12 for (_, end), (start, _) in itertools.pairwise(spans)), spans
    right = max(end for _, end in spans)
    assert right <= ax.get_xlim()[1] < never_x + 1.0


def test_detected_fraction_with_both_loops_has_the_difference_panel(loops, tmp_path):
    """The difference panel's line is closed minus open per step (paired by episode) and
    its band is ``per_step_band`` of those differences; with both loops the saved figure
    is two panels wide."""
    open_, closed = loops
    ax = campaign_plots.plot_detected_difference(closed, open_)
    share = [np.stack([e.detected.mean(axis=1) for e in c.episodes]) for c in (closed, open_)]
    diff = share[0] - share[1]
    (line,) = [ln for ln in ax.lines if ln.get_label().startswith("closed - open")]
    np.testing.assert_array_equal(line.get_xdata(), np.arange(1, 7))
    np.testing.assert_allclose(line.get_ydata(), diff.mean(axis=0))
    assert np.ptp(line.get_ydata()) > 0  # the loops differ, and by step
    (band,) = ax.collections
    vertices = band.get_paths()[0].vertices
    expected = per_step_band(diff)
    for t in range(6):
        ys = vertices[np.isclose(vertices[:, 0], t + 1), 1]
        assert ys.min() == pytest.approx(expected["low"][t])
        assert ys.max() == pytest.approx(expected["high"][t])
    widths = {}
    for name, campaigns in (("one", [closed]), ("both", [open_, closed])):
        (tmp_path / name).mkdir()
        campaign_plots.save_campaign_figures(campaigns, tmp_path / name)
        with Image.open(tmp_path / name / "detected_fraction.png") as img:
            widths[name] = img.size[0]
    assert widths == {"one": round(6.4 * 110), "both": round(12.0 * 110)}


@pytest.fixture(scope="module", params=[(8.0, 2.0), (2.0, 8.0)], ids=["8x2", "2x8"])
def shaped(request) -> tuple[pn.Scenario, pn.RunResult]:
    """A tiny run on a ``w x h`` region centred on 0 (pursuers and targets set along its
    long side)."""
    w, h = request.param
    d = tiny(region={"lower": [-w / 2, -h / 2], "upper": [w / 2, h / 2]})
    along = np.array([1.0, 0.0] if w > h else [0.0, 1.0])
    across = 0.5 * along[::-1]
    d["pursuers"]["list"] = [{"s0": (-along + across).tolist()}, {"s0": (along - across).tolist()}]
    d["targets"]["list"][0]["x0"] = (-along).tolist()
    d["targets"]["list"][1]["x0"] = along.tolist()
    sc = pn.load_scenario(d)
    return sc, pn.solve(sc)


def test_a_non_square_region_gives_panels_of_its_shape_and_a_close_colour_bar(shaped):
    """Trajectory panels of an 8 x 2 (and a 2 x 8) region: one data unit is as long in x
    as in y, and each axes box has about the region's shape (height / width within a
    factor 1.5 of h / w); the density figure's colour bar sits within 5 % of the figure's
    width of its axes."""
    sc, res = shaped
    w, h = sc.region.upper - sc.region.lower
    fig = plots.plot_snapshots(res, sc)
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == 4
    for ax in panels:
        box = ax.get_window_extent()
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert ax.get_aspect() == 1.0
        assert box.width / (x1 - x0) == pytest.approx(box.height / (y1 - y0), rel=0.01)
        assert 1 / 1.5 < (box.height / box.width) / (h / w) < 1.5, box
    ax = plots.plot_density(res, sc)
    ax.get_figure().canvas.draw()
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    assert mesh.colorbar is not None
    gap = mesh.colorbar.ax.get_position().x0 - ax.get_position().x1
    assert 0 <= gap < 0.05, gap


def test_the_snapshots_draw_the_prior_map_under_the_fleet(tmp_path: Path) -> None:
    """The map as the file holds it: one mesh over the map's region with the raster's
    pixels (expected targets per unit area), behind everything else, and a legend entry;
    a scenario of maps only has no stars."""
    raster = np.arange(12.0).reshape(4, 3)
    np.save(tmp_path / "m.npy", raster)
    d = tiny()
    d["targets"] = {
        "maps": [
            {
                "file": str(tmp_path / "m.npy"),
                "region": {"lower": [-1.0, -2.0], "upper": [2.0, 1.0]},
                "expected": 2.0,
            }
        ]
    }
    sc = pn.load_scenario(d)
    res = pn.solve(sc)
    ax = plots.plot_snapshot(res, sc, TINY_STEPS)
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    density = 2.0 * raster / raster.sum() / (0.75 * 1.0)  # pixels of 0.75 x 1
    np.testing.assert_allclose(np.asarray(mesh.get_array()).reshape(3, 4), density.T)
    assert mesh.get_zorder() == 0
    labels = ax.get_legend_handles_labels()[1]
    assert "prior map (t = 0)" in labels and "target means" not in labels
    (tmp_path / "out").mkdir()
    path = plots.save_figures(res, sc, tmp_path / "out")[0]
    assert path.name == "trajectories.png" and Image.open(path).size[0] > 0

"""Tests of the figures: pure functions that return what they drew, one artist per thing."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from factories import one_dimensional, small_dict
from matplotlib.axes import Axes
from matplotlib.collections import QuadMesh
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Rectangle
from PIL import Image

import pursuit_nlp as pn
from pursuit_nlp import plots
from pursuit_nlp.quadrature import integration_grid, step_weights
from pursuit_nlp.run import solve

STEPS = 4


@pytest.fixture(scope="module")
def tiny() -> pn.Scenario:
    return pn.load_scenario(small_dict(steps=STEPS, grid={"cells": [10, 10]}))


@pytest.fixture(scope="module")
def result(tiny):
    return solve(tiny)


@pytest.fixture(scope="module")
def unconverged():
    sc = pn.load_scenario(
        small_dict(steps=STEPS, grid={"cells": [10, 10]}, planner={"max_iter": 1})
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pn.SolverWarning)
        return sc, solve(sc)


def pursuer_lines(ax: Axes) -> list:
    return [ln for ln in ax.lines if ln.get_label().startswith("pursuer ")]


def test_snapshot_times_scale_the_papers_times():
    assert plots.snapshot_times(30) == (6, 14, 22, 30)
    assert plots.snapshot_times(60) == (12, 28, 44, 60)
    assert plots.snapshot_times(4) == (1, 2, 3, 4)
    assert plots.snapshot_times(1) == (1,)


def test_footprint_radius_is_where_f_is_one_half():
    r = plots.footprint_radius(0.25)
    assert r == pytest.approx(math.sqrt(math.log(2) / 0.25))
    assert pn.sensing.sensing_function(r**2, 0.25) == pytest.approx(0.5)
    assert math.isnan(plots.footprint_radius(1.0, f0=0.5))


def test_snapshot_draws_one_path_two_ellipses_per_target_and_footprints(tiny, result):
    ax = plots.plot_snapshot(result, tiny, 2)
    assert isinstance(ax, Axes)
    paths = pursuer_lines(ax)
    assert len(paths) == tiny.n_pursuers
    for i, line in enumerate(paths):  # the path up to t = 2, start included
        np.testing.assert_allclose(line.get_xydata(), result.positions[:3, i])
    assert sum(type(p) is Ellipse for p in ax.patches) == 2 * tiny.n_targets
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == tiny.n_pursuers
    assert circles[0].radius == pytest.approx(plots.footprint_radius(0.25))
    assert sum(isinstance(p, Rectangle) for p in ax.patches) == 1
    (stars,) = [ln for ln in ax.lines if ln.get_marker() == "*"]
    means, _ = pn.target_moments(tiny, 2)
    np.testing.assert_allclose(stars.get_xydata(), means)
    assert (
        ax.get_aspect() == 1.0 and ax.get_xlabel() and ax.get_ylabel() and ax.get_title() == "t = 2"
    )
    assert ax.get_legend() is not None


def test_snapshot_draws_on_the_given_axes(tiny, result):
    ax = Figure().add_subplot()
    assert plots.plot_snapshot(result, tiny, 1, ax=ax, legend=False) is ax
    assert ax.get_legend() is None


def test_snapshot_at_t0_has_no_ellipses(tiny, result):
    ax = plots.plot_snapshot(result, tiny, 0)
    assert not any(type(p) is Ellipse for p in ax.patches)  # zero covariance at t = 0


def test_no_footprint_when_f0_is_below_one_half(result):
    sc = pn.load_scenario(
        small_dict(
            steps=STEPS,
            grid={"cells": [10, 10]},
            pursuers={**small_dict()["pursuers"], "sensing": {"lambda": 1.0, "f0": 0.4}},
        )
    )
    ax = plots.plot_snapshot(result, sc, 1)
    assert not [p for p in ax.patches if type(p) is Circle]


@pytest.mark.parametrize("t", [-1, STEPS + 1, 1.5])
def test_bad_step_is_a_value_error(tiny, result, t):
    with pytest.raises(ValueError, match="t: must be an integer step"):
        plots.plot_snapshot(result, tiny, t)


def test_snapshots_figure_has_one_panel_per_time_and_a_legend_row(tiny, result):
    fig = plots.plot_snapshots(result, tiny)
    assert isinstance(fig, Figure)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["t = 1", "t = 2", "t = 3", "t = 4"]
    assert all(len(pursuer_lines(ax)) == tiny.n_pursuers for ax in panels)
    (key,) = [ax for ax in fig.axes if not ax.get_title()]
    assert key.get_legend() is not None


def test_aggregate_density_is_the_coverage_weights_per_area(tiny):
    ax = plots.plot_aggregate_density(tiny, 3)
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    Z = np.asarray(mesh.get_array()).reshape(10, 10)
    quad = integration_grid(tiny.region, tiny.grid)
    W = step_weights(tiny, quad, 3)
    np.testing.assert_allclose(Z, np.clip(W / quad.weights, 0, None).reshape(10, 10).T)
    assert len(ax.figure.axes) == 2  # the axes and its colour bar
    assert not pursuer_lines(ax)


def test_density_shows_the_fleet_at_t(tiny, result):
    ax = plots.plot_density(result, tiny)
    lines = pursuer_lines(ax)
    assert len(lines) == tiny.n_pursuers
    np.testing.assert_allclose([ln.get_xydata()[0] for ln in lines], result.positions[STEPS])
    assert f"t = {STEPS}" in ax.get_title()


def test_control_effort_bars_are_the_2_norms(tiny, result):
    fig = plots.plot_control_effort(result)
    ax_bar, ax_line = fig.axes
    heights = [b.get_height() for b in ax_bar.patches]
    expected = [np.linalg.norm(result.controls[:, i]) for i in range(tiny.n_pursuers)]
    np.testing.assert_allclose(heights, expected)
    lines = pursuer_lines(ax_line)
    assert len(lines) == tiny.n_pursuers
    np.testing.assert_allclose(lines[0].get_ydata(), np.linalg.norm(result.controls[:, 0], axis=1))


def test_objective_plot_marks_unconverged_steps(tiny, result, unconverged):
    ax = plots.plot_objective(result, tiny)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), result.objective)
    assert len(ax.lines) == 2  # H_t and the bound
    assert np.all(ax.lines[1].get_ydata() >= ax.lines[0].get_ydata() - 1e-9)
    _, bad = unconverged
    ax = plots.plot_objective(bad)
    (marks,) = [ln for ln in ax.lines if ln.get_label() == "did not converge"]
    np.testing.assert_array_equal(marks.get_xdata(), bad.failed_steps)


def test_sensing_plot_has_one_line_per_lambda():
    ax = plots.plot_sensing((0.25, 1.0, 2.0))
    lines = [ln for ln in ax.lines if ln.get_label().startswith("$\\lambda")]
    assert len(lines) == 3
    for ln, lam in zip(lines, (0.25, 1.0, 2.0), strict=True):
        d, f = ln.get_xdata(), ln.get_ydata()
        np.testing.assert_allclose(f, np.exp(-lam * d**2))


def test_final_configurations_overlay_runs_with_markers(tiny, result, unconverged):
    _, other = unconverged
    ax = plots.plot_final_configurations([result, other], [tiny, tiny], ["a", "b"])
    n = tiny.n_pursuers
    paths = [ln for ln in ax.lines if len(ln.get_xdata()) == STEPS + 1]
    assert len(paths) == 2 * n
    assert {ln.get_marker() for ln in paths} == {"s", "o"}
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[:n] == [f"pursuer {i + 1}" for i in range(n)] and "a" in texts and "b" in texts
    with pytest.raises(ValueError, match="one length"):
        plots.plot_final_configurations([result], [tiny, tiny], ["a"])


def test_effort_comparison_has_one_panel_per_run(tiny, result, unconverged):
    _, other = unconverged
    fig = plots.plot_effort_comparison([result, other], ["a", "b"])
    assert [ax.get_title() for ax in fig.axes] == ["a", "b"]
    assert all(len(ax.patches) == tiny.n_pursuers for ax in fig.axes)
    assert fig.axes[0].get_ylim() == fig.axes[1].get_ylim()


def test_animation_is_a_gif_with_a_frame_per_step(tiny, result, tmp_path):
    path = plots.animate(result, tiny, tmp_path / "a.gif")
    with Image.open(path) as img:
        assert img.n_frames == STEPS + 1
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


def test_save_figures_writes_the_pngs(tiny, result, tmp_path):
    written = plots.save_figures(result, tiny, tmp_path)
    assert sorted(p.name for p in written) == sorted(
        ["trajectories.png", "density.png", "control_effort.png", "objective.png"]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written)


def test_one_dimensional_runs_get_the_figures_that_make_sense(tmp_path):
    sc = pn.load_scenario(one_dimensional(steps=3, cells=20, starts=(-1.0,)))
    res = solve(sc)
    written = plots.save_figures(res, sc, tmp_path, animation=True)
    assert sorted(p.name for p in written) == ["control_effort.png", "objective.png"]
    with pytest.raises(ValueError, match="2-D region"):
        plots.plot_snapshot(res, sc, 1)


def test_nothing_goes_through_pyplot(tiny, result):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plots.plot_snapshots(result, tiny)
    plots.plot_density(result, tiny)
    assert plt.get_fignums() == before

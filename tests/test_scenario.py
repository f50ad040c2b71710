"""The scenario as a value (scenario.py): frozen dataclasses, read-only arrays, the one
strategy -> window rule, and what a scenario derives from its fields."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from factories import double_integrator, small_dict
from references import scenario_arrays

import pursuit_nlp as pn
from pursuit_nlp.scenario import DEFAULT_MEASUREMENT_VAR, Grid, Planner, PursuerDynamics, Region


def test_dataclasses_are_frozen(small: pn.Scenario) -> None:
    for obj, attr, value in [
        (small, "steps", 3),
        (small, "name", "other"),
        (small.region, "lower", np.zeros(2)),
        (small.grid, "cells", (2, 2)),
        (small.targets[0], "x0", np.zeros(2)),
        (small.pursuers[0], "s0", np.zeros(2)),
        (small.pursuers[0].sensing, "lam", 1.0),
        (small.dynamics, "A", np.eye(2)),
        (small.planner, "strategy", "full"),
    ]:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, attr, value)


def test_arrays_are_read_only(small: pn.Scenario) -> None:
    arrays = scenario_arrays(small)
    assert len(arrays) == 8 + 5 * 2 + 2
    for a in arrays:
        assert not a.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            a[...] = 0.0
    assert isinstance(small.targets, tuple) and isinstance(small.pursuers, tuple)
    assert isinstance(small.grid.cells, tuple)


def test_planner_options_are_read_only(small: pn.Scenario) -> None:
    sc = pn.load_scenario(small_dict(planner={"options": {"ipopt.tol": 1e-7}}))
    with pytest.raises(TypeError):
        sc.planner.options["ipopt.tol"] = 1.0  # type: ignore[index]
    assert sc.planner.options == {"ipopt.tol": 1e-7}
    assert small.planner.options == {}


@pytest.mark.parametrize(
    ("planner", "steps", "window"),
    [
        (Planner("greedy"), 30, 1),
        (Planner("receding", 5), 30, 5),
        (Planner("receding", 5), 3, 3),  # the last windows of a run are cut at its end
        (Planner("full"), 30, 30),
        (Planner("full"), 1, 1),
    ],
)
def test_the_window_of_each_strategy(planner: Planner, steps: int, window: int) -> None:
    assert planner.window(steps) == window


def test_properties_derived_from_the_fields() -> None:
    sc = pn.load_scenario(double_integrator(n=2))
    assert (sc.dim, sc.n_pursuers, sc.n_targets) == (2, 2, 2)
    assert sc.initial_states.shape == (2, 4)
    np.testing.assert_array_equal(sc.initial_positions, sc.initial_states @ sc.dynamics.C.T)
    np.testing.assert_array_equal(sc.lambdas, [0.25, 0.25])
    np.testing.assert_array_equal(sc.f0s, [1.0, 1.0])
    assert (sc.dynamics.state_dim, sc.dynamics.input_dim) == (4, 2)


def test_the_coasting_input_is_zero_clipped_into_the_bounds() -> None:
    def dynamics(lo: list[float], hi: list[float]) -> PursuerDynamics:
        eye = np.eye(2)
        return PursuerDynamics(eye, eye, np.array(lo), np.array(hi), eye)

    np.testing.assert_array_equal(dynamics([-1, -1], [1, 1]).coast_input, [0, 0])
    np.testing.assert_array_equal(dynamics([0.5, -1], [1, -0.25]).coast_input, [0.5, -0.25])


def test_region_contains_points_up_to_a_tolerance() -> None:
    region = Region(np.array([-1.0, 0.0]), np.array([1.0, 2.0]))
    pts = np.array([[0.0, 1.0], [1.0, 2.0], [1.0 + 1e-9, 1.0], [-2.0, 1.0]])
    np.testing.assert_array_equal(region.contains(pts), [True, True, False, False])
    np.testing.assert_array_equal(region.contains(pts, tol=1e-8), [True, True, True, False])
    assert region.dim == 2


def test_grid_counts_its_nodes_exactly() -> None:
    assert Grid((16, 16)).n_nodes == 256 and Grid((16, 16)).nodes_per_cell == 1
    assert Grid((8, 8, 8), "gauss-legendre").n_nodes == 8**3 * 2**3
    # far past int64: exact (np.prod would wrap around)
    assert Grid((2**40, 2**40)).n_nodes == 2**80


def test_measurement_covariance_defaults_to_a_hundredth_of_the_identity() -> None:
    sc = pn.load_scenario(small_dict())
    assert sc.tracking is None
    np.testing.assert_array_equal(sc.measurement_cov, DEFAULT_MEASUREMENT_VAR * np.eye(2))
    R = [[0.04, 0.01], [0.01, 0.02]]
    np.testing.assert_array_equal(
        pn.load_scenario(small_dict(tracking={"measurement_cov": R})).measurement_cov, R
    )
    sc = pn.load_scenario(small_dict(tracking={}))  # the section without the key
    np.testing.assert_array_equal(sc.measurement_cov, 0.01 * np.eye(2))


def test_a_scenario_is_replaced_not_changed(small: pn.Scenario) -> None:
    other = dataclasses.replace(small, seed=5)
    assert small.seed == 0 and other.seed == 5
    assert other.targets is small.targets

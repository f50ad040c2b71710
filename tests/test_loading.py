"""Reading a scenario (loading.py): the sections of docs/scenario.md, their keys, defaults
and cross-field rules, and the checked copies (with_planner, with_targets, with_pursuers)."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from factories import (
    SCENARIOS,
    double_integrator,
    drop,
    one_dimensional,
    put,
    small_dict,
    three_dimensional,
    write_text,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from references import fails, scenario_arrays

import pursuit_nlp as pn
from pursuit_nlp.loading import with_planner, with_pursuers, with_targets
from pursuit_nlp.scenario import MAX_GRID_BYTES, Planner

TOP_KEYS = "aggregate, control, description, grid, name, planner, pursuers, region, seed, steps, targets, tracking"

# ---------------------------------------------------------------------------
# Valid scenarios


def test_small_dict_loads_with_its_values() -> None:
    sc = pn.load_scenario(small_dict())
    assert isinstance(sc, pn.Scenario)
    assert (sc.name, sc.dim, sc.steps, sc.n_pursuers, sc.n_targets) == ("small", 2, 6, 2, 2)
    assert sc.grid.cells == (16, 16) and sc.grid.rule == "midpoint"
    np.testing.assert_array_equal(sc.region.lower, [-2, -2])
    np.testing.assert_array_equal(sc.targets[1].w_cov, [[1.0, 1.5], [1.5, 3.0]])
    np.testing.assert_array_equal(sc.initial_positions, [[0, 1], [0, -1]])
    np.testing.assert_array_equal(sc.lambdas, [0.25, 0.25])
    assert sc.collision_radius == 0.2
    assert sc.source is None


def test_defaults_of_optional_keys() -> None:
    d = small_dict()
    del d["name"]
    del d["pursuers"]["collision_radius"]
    del d["targets"]["dynamics"]["A"]
    del d["pursuers"]["sensing"]["f0"]
    sc = pn.load_scenario(d)
    assert sc.name == "scenario"
    assert sc.description == "" and sc.aggregate == "sum" and sc.seed == 0
    assert sc.planner == Planner("greedy", 1, "auto", 200, {})
    np.testing.assert_array_equal(sc.control_weight, np.eye(2))
    assert sc.collision_radius == 0.0
    np.testing.assert_array_equal(sc.targets[0].A, np.eye(2))
    np.testing.assert_array_equal(sc.dynamics.C, np.eye(2))
    assert sc.f0s.tolist() == [1.0, 1.0]


def test_empty_optional_sections_mean_the_defaults() -> None:
    sc = pn.load_scenario(small_dict(planner=None, control=None))
    assert sc.planner == Planner()
    np.testing.assert_array_equal(sc.control_weight, np.eye(2))


def test_every_optional_key_given() -> None:
    d = small_dict(
        description="all the keys",
        aggregate="union",
        planner={
            "strategy": "receding",
            "horizon": 6,
            "solver": "sqpmethod",
            "max_iter": 5,
            "options": {"tol_pr": 1e-6, "print_iteration": False},
        },
        control={"weight": [[2.0, 0.5], [0.5, 1.0]]},
        seed=12345678901234567890,
    )
    d["grid"]["rule"] = "gauss-legendre"
    d["targets"]["list"][0]["A"] = [[0.9, 0.1], [0.0, 1.0]]
    d["targets"]["list"][0]["B"] = [[0.1, 0.0, 0.2], [0.0, 0.1, 0.0]]
    d["targets"]["list"][0]["w_mean"] = [1.0, 0.0, -1.0]
    d["targets"]["list"][0]["w_cov"] = np.eye(3).tolist()
    d["pursuers"]["list"][1]["sensing"] = {"lambda": 1.0}
    d["pursuers"]["dynamics"]["position"] = [[1.0, 0.0], [0.0, 1.0]]
    sc = pn.load_scenario(d)
    assert sc.aggregate == "union" and sc.grid.nodes_per_cell == 2
    assert sc.planner.strategy == "receding" and sc.planner.horizon == 6
    assert sc.planner.solver == "sqpmethod" and sc.planner.max_iter == 5
    assert sc.planner.options == {"tol_pr": 1e-6, "print_iteration": False}
    assert sc.targets[0].B.shape == (2, 3) and sc.targets[1].B.shape == (2, 2)
    np.testing.assert_array_equal(sc.targets[1].A, np.eye(2))
    assert sc.lambdas.tolist() == [0.25, 1.0]
    assert sc.f0s.tolist() == [1.0, 1.0]  # the override inherits f0 from pursuers.sensing
    np.testing.assert_array_equal(sc.control_weight, [[2.0, 0.5], [0.5, 1.0]])
    assert sc.seed == 12345678901234567890


def test_per_pursuer_sensing_without_a_default() -> None:
    d = small_dict()
    del d["pursuers"]["sensing"]
    d["pursuers"]["list"][0]["sensing"] = {"lambda": 0.5, "f0": 0.9}
    d["pursuers"]["list"][1]["sensing"] = {"lambda": 2.0}
    sc = pn.load_scenario(d)
    assert sc.lambdas.tolist() == [0.5, 2.0]
    assert sc.f0s.tolist() == [0.9, 1.0]


def test_one_and_three_dimensional_regions() -> None:
    line = pn.load_scenario(one_dimensional())
    assert line.dim == 1 and line.grid.cells == (32,)
    box = pn.load_scenario(three_dimensional())
    assert box.dim == 3 and box.grid.cells == (8, 8, 8)
    assert box.grid.n_nodes == 8**3 * 2**3


def test_state_larger_than_position_with_position_matrix() -> None:
    sc = pn.load_scenario(double_integrator())
    assert sc.dynamics.state_dim == 4 and sc.dynamics.input_dim == 2
    assert sc.initial_states.shape == (2, 4)
    np.testing.assert_array_equal(sc.initial_positions, [[0, 1], [0, -1]])


def test_null_position_means_identity() -> None:
    d = small_dict()
    d["pursuers"]["dynamics"]["position"] = None
    np.testing.assert_array_equal(pn.load_scenario(d).dynamics.C, np.eye(2))


def test_scalar_grid_cells_repeat_per_axis() -> None:
    sc = pn.load_scenario(put(small_dict(), "grid.cells", 8))
    assert sc.grid.cells == (8, 8)


def test_boundary_values_are_accepted() -> None:
    d = small_dict(steps=1, seed=0)
    put(d, "planner", {"horizon": 1, "max_iter": 1})
    put(d, "pursuers.sensing.f0", 1)  # f0 = 1 is inside (0, 1]
    put(d, "pursuers.collision_radius", 2.0)  # the two pursuers are exactly 2 apart
    put(d, "pursuers.list[0].s0", [2.0, 1.0])  # on the boundary of Q
    put(d, "pursuers.list[1].s0", [2.0, -1.0])
    put(d, "pursuers.dynamics.u_lower", [0.0, -1.0])  # u_lower == u_upper is allowed
    put(d, "pursuers.dynamics.u_upper", [0.0, 1.0])  # (a constant push could never stop)
    put(d, "control.weight", 0)
    put(d, "grid.cells", [1, 1])
    sc = pn.load_scenario(d)
    assert sc.collision_radius == 2.0
    np.testing.assert_array_equal(sc.control_weight, np.zeros((2, 2)))


def test_loading_does_not_alias_the_input() -> None:
    d = small_dict()
    original = copy.deepcopy(d)
    sc = pn.load_scenario(d)
    assert d == original
    d["targets"]["list"][0]["w_cov"][0][0] = 99.0
    d["planner"] = {"options": {"tol": 1}}
    assert sc.targets[0].w_cov[0, 0] == 2.5


def test_rank_deficient_B_is_accepted() -> None:
    d = put(small_dict(), "targets.list[1].B", [[0.1], [0.0]])
    put(d, "targets.list[1].w_mean", [1.0])
    put(d, "targets.list[1].w_cov", [[0.0]])
    assert pn.load_scenario(d).targets[1].B.shape == (2, 1)


@pytest.mark.parametrize(
    ("file", "name", "n_pursuers", "n_targets"),
    [("paper_fig4.yaml", "paper-fig4", 3, 6), ("paper_table1.yaml", "paper-table1", 5, 10)],
)
def test_shipped_scenarios(file: str, name: str, n_pursuers: int, n_targets: int) -> None:
    sc = pn.load_scenario(SCENARIOS / file)
    assert sc.name == name
    assert (sc.n_pursuers, sc.n_targets) == (n_pursuers, n_targets)
    assert (sc.dim, sc.steps, sc.grid.cells) == (2, 30, (40, 40))
    assert sc.collision_radius == 0.2
    np.testing.assert_array_equal(sc.lambdas, np.full(n_pursuers, 0.25))
    # Table I's Sigma_5 = [[4, 6], [6, 3]] is not PSD; the files use [[4, 6], [6, 12]].
    np.testing.assert_array_equal(sc.targets[4].w_cov, [[4.0, 6.0], [6.0, 12.0]])
    np.testing.assert_array_equal(sc.targets[0].x0, [-2.0, -1.0])
    np.testing.assert_array_equal(sc.initial_positions[0], [0.0, 2.0])
    assert sc.source == str(SCENARIOS / file)


def test_table1_literal_sigma5_in_the_shipped_file_is_rejected(tmp_path: Path) -> None:
    text = (SCENARIOS / "paper_fig4.yaml").read_text()
    bad = text.replace("w_cov: [[4.0, 6.0], [6.0, 12.0]]", "w_cov: [[4, 6], [6, 3]]")
    assert bad != text
    with pytest.raises(
        pn.ScenarioError, match=re.escape("targets.list[4].w_cov: not positive semidefinite")
    ):
        pn.load_scenario(write_text(tmp_path, bad))


def test_file_round_trip(tmp_path: Path) -> None:
    path = write_text(tmp_path, yaml.safe_dump(small_dict()))
    for source in (path, str(path)):
        sc = pn.load_scenario(source)
        assert sc.source == str(path)
        ref = pn.load_scenario(small_dict())
        assert sc.n_targets == ref.n_targets
        np.testing.assert_array_equal(sc.targets[0].w_cov, ref.targets[0].w_cov)


# ---------------------------------------------------------------------------
# Unknown, missing and wrongly kinded keys


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("stpes", f"stpes: unknown key (did you mean 'steps'? valid keys: {TOP_KEYS})"),
        ("colour", f"colour: unknown key (valid keys: {TOP_KEYS})"),
        (
            "pursuers.sensing.lamda",
            "pursuers.sensing.lamda: unknown key (did you mean 'lambda'? valid keys: f0, lambda)",
        ),
        (
            "pursuers.list[1].sensing.lamda",
            "pursuers.list[1].sensing.lamda: unknown key (did you mean 'lambda'? valid keys: f0, lambda)",
        ),
        (
            "region.lowr",
            "region.lowr: unknown key (did you mean 'lower'? valid keys: keep_out, lower, upper)",
        ),
        ("grid.rules", "grid.rules: unknown key (did you mean 'rule'? valid keys: cells, rule)"),
        ("targets.dynamics.C", "targets.dynamics.C: unknown key (valid keys: A, B)"),
        (
            "targets.list[1].x_0",
            "targets.list[1].x_0: unknown key (did you mean 'x0'? valid keys: A, B, w_cov, w_mean, x0)",
        ),
        ("targets.mean", "targets.mean: unknown key (valid keys: dynamics, list, maps)"),
        (
            "pursuers.radius",
            "pursuers.radius: unknown key (valid keys: collision_radius, dynamics, list, sensing)",
        ),
        (
            "pursuers.dynamics.C",
            "pursuers.dynamics.C: unknown key (valid keys: A, B, position, u_lower, u_upper)",
        ),
        (
            "pursuers.list[0].x0",
            "pursuers.list[0].x0: unknown key (valid keys: dynamics, home, home_tolerance, return_by, s0, sensing)",
        ),
        (
            "planner.stratgy",
            "planner.stratgy: unknown key (did you mean 'strategy'? valid keys: coverage, horizon, max_iter, options, solver, strategy)",
        ),
        (
            "control.weights",
            "control.weights: unknown key (did you mean 'weight'? valid keys: weight)",
        ),
    ],
)
def test_unknown_key(path: str, message: str) -> None:
    fails(put(small_dict(), path, 1.0), message)


def test_non_string_keys() -> None:
    d: dict[Any, Any] = small_dict()
    d[1] = 2
    fails(d, "top-level keys must be strings, not 1")
    d = small_dict()
    d["region"][True] = 2
    fails(d, "region: keys must be strings, not a boolean")


@pytest.mark.parametrize(
    "path",
    [
        "region",
        "steps",
        "grid",
        "targets",
        "pursuers",
        "region.lower",
        "region.upper",
        "grid.cells",
        "targets.list",
        "targets.list[0].x0",
        "targets.list[1].w_mean",
        "targets.list[1].w_cov",
        "pursuers.dynamics",
        "pursuers.list",
        "pursuers.dynamics.A",
        "pursuers.dynamics.B",
        "pursuers.dynamics.u_lower",
        "pursuers.dynamics.u_upper",
        "pursuers.list[1].s0",
    ],
)
def test_missing_required_key(path: str) -> None:
    fails(drop(small_dict(), path), f"{path}: is required")


def test_missing_B_without_a_default() -> None:
    fails(
        drop(small_dict(), "targets.dynamics.B"),
        "targets.list[0].B: is required when targets.dynamics.B is not given",
    )


def test_missing_sensing_without_a_default() -> None:
    d = drop(small_dict(), "pursuers.sensing")
    d["pursuers"]["list"][0]["sensing"] = {"lambda": 1.0}
    fails(d, "pursuers.list[1].sensing: is required when pursuers.sensing is not given")
    d["pursuers"]["list"][1]["sensing"] = {"f0": 0.5}
    fails(d, "pursuers.list[1].sensing.lambda: is required")
    fails(
        put(drop(small_dict(), "pursuers.sensing.lambda"), "pursuers.sensing.f0", 0.5),
        "pursuers.sensing.lambda: is required",
    )


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("region", [1, 2], "region: must be a mapping, not a list"),
        ("grid", None, "grid: must be a mapping, not null"),
        ("targets", "many", "targets: must be a mapping, not a string"),
        ("targets.dynamics", None, "targets.dynamics: must be a mapping, not null"),
        (
            "targets.list",
            [],
            "targets.list: must be a non-empty list of targets, not an empty list",
        ),
        (
            "targets.list",
            {"x0": [0, 0]},
            "targets.list: must be a non-empty list of targets, not a mapping",
        ),
        ("targets.list[1]", 5, "targets.list[1]: must be a mapping, not a number"),
        ("pursuers.dynamics", [], "pursuers.dynamics: must be a mapping, not a list"),
        ("pursuers.sensing", None, "pursuers.sensing: must be a mapping, not null"),
        (
            "pursuers.list",
            [],
            "pursuers.list: must be a non-empty list of pursuers, not an empty list",
        ),
        ("pursuers.list", None, "pursuers.list: must be a non-empty list of pursuers, not null"),
        ("pursuers.list[0]", [0.0, 1.0], "pursuers.list[0]: must be a mapping, not a list"),
        (
            "pursuers.list[0].sensing",
            0.5,
            "pursuers.list[0].sensing: must be a mapping, not a number",
        ),
        ("planner", "greedy", "planner: must be a mapping, not a string"),
        (
            "planner.options",
            ["tol"],
            "planner.options: must be a mapping of option names to values, not a list",
        ),
        ("planner.options", {3: 1}, "planner.options: option names must be strings, not 3"),
        ("control", 1.0, "control: must be a mapping, not a number"),
        ("description", 5, "description: must be a string, not a number"),
    ],
)
def test_wrong_kind_of_section(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


def test_null_planner_options_mean_none() -> None:
    assert pn.load_scenario(small_dict(planner={"options": None})).planner.options == {}


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", "---\n", "~\n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    fails(
        write_text(tmp_path, text),
        "the scenario must be a mapping of keys to values, not nothing (the file is empty)",
    )


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("- name: a\n- name: b\n", "a list"),
        ("42\n", "a number"),
        ("just words\n", "a string"),
        ("true\n", "a boolean"),
    ],
)
def test_top_level_not_a_mapping(tmp_path: Path, text: str, kind: str) -> None:
    fails(
        write_text(tmp_path, text), f"the scenario must be a mapping of keys to values, not {kind}"
    )


@pytest.mark.parametrize(
    ("source", "kind"), [([{"name": "x"}], "a list"), (None, "null"), (3, "a number")]
)
def test_source_neither_mapping_nor_path(source: Any, kind: str) -> None:
    fails(source, f"the scenario must be a mapping of keys to values (or a file path), not {kind}")


# ---------------------------------------------------------------------------
# Shapes that follow other fields


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (
            "targets.dynamics.A",
            np.eye(3).tolist(),
            "targets.dynamics.A: must be 2 x 2 (the region's dimension), not 3 x 3",
        ),
        (
            "targets.list[1].A",
            [[1.0]],
            "targets.list[1].A: must be 2 x 2 (the region's dimension), not 1 x 1",
        ),
        (
            "targets.dynamics.B",
            [[0.1, 0], [0, 0.1], [0, 0]],
            "targets.dynamics.B: must have 2 rows (the region's dimension), not 3",
        ),
        (
            "targets.list[0].B",
            [[0.1, 0.0]],
            "targets.list[0].B: must have 2 rows (the region's dimension), not 1",
        ),
        (
            "targets.list[0].x0",
            [0.0, 0.0, 0.0],
            "targets.list[0].x0: must have length 2 (the region's dimension), not 3",
        ),
        (
            "targets.list[1].w_mean",
            [1.0],
            "targets.list[1].w_mean: must have length 2 (the columns of B), not 1",
        ),
        (
            "targets.list[1].w_cov",
            np.eye(3).tolist(),
            "targets.list[1].w_cov: must be 2 x 2 (the columns of B), not 3 x 3",
        ),
        (
            "targets.list[1].w_cov",
            [[1.0, 0.0]],
            "targets.list[1].w_cov: must be 2 x 2 (the columns of B), not 1 x 2",
        ),
        (
            "pursuers.dynamics.A",
            [[1, 0, 0], [0, 1, 0]],
            "pursuers.dynamics.A: must be square, not 2 x 3",
        ),
        (
            "pursuers.dynamics.B",
            [[0.1, 0], [0, 0.1], [0, 0]],
            "pursuers.dynamics.B: must have 2 rows (the rows of A), not 3",
        ),
        (
            "pursuers.dynamics.u_lower",
            [-1.0, -1.0, -1.0],
            "pursuers.dynamics.u_lower: must have length 2 (the columns of B), not 3",
        ),
        (
            "pursuers.dynamics.u_upper",
            [1.0],
            "pursuers.dynamics.u_upper: must have length 2 (the columns of B), not 1",
        ),
        (
            "pursuers.dynamics.position",
            [[1.0, 0.0]],
            "pursuers.dynamics.position: must be 2 x 2 (region dimension x state dimension), not 1 x 2",
        ),
        (
            "pursuers.list[1].s0",
            [0.0, -1.0, 0.0],
            "pursuers.list[1].s0: must have length 2 (the state dimension), not 3",
        ),
        (
            "region.upper",
            [2.0, 2.0, 2.0],
            "region.upper: must have length 2 (the length of region.lower), not 3",
        ),
        ("grid.cells", [16, 16, 16], "grid.cells: must have one entry per dimension (2), not 3"),
        ("grid.cells", [16], "grid.cells: must have one entry per dimension (2), not 1"),
        ("grid.cells", "16x16", "grid.cells: must be a list of 2 integers, not a string"),
        (
            "control.weight",
            np.eye(3).tolist(),
            "control.weight: must be 2 x 2 (the input dimension), not 3 x 3",
        ),
    ],
)
def test_shape_mismatch(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


def test_w_mean_length_follows_the_columns_of_B() -> None:
    d = put(small_dict(), "targets.list[0].B", [[0.1, 0.0, 0.1], [0.0, 0.1, 0.1]])
    fails(d, "targets.list[0].w_mean: must have length 3 (the columns of B), not 2")
    put(d, "targets.list[0].w_mean", [0.0, 0.0, 0.0])
    fails(d, "targets.list[0].w_cov: must be 3 x 3 (the columns of B), not 2 x 2")


def test_input_bounds_follow_the_columns_of_B() -> None:
    d = put(small_dict(), "pursuers.dynamics.B", [[0.1], [0.1]])
    fails(d, "pursuers.dynamics.u_lower: must have length 1 (the columns of B), not 2")
    put(d, "pursuers.dynamics.u_lower", [-1.0])
    put(d, "pursuers.dynamics.u_upper", [1.0])
    fails(
        put(d, "control.weight", [[1.0, 0.0], [0.0, 1.0]]),
        "control.weight: must be 1 x 1 (the input dimension), not 2 x 2",
    )


def test_position_matrix_shape_with_a_larger_state() -> None:
    d = put(double_integrator(), "pursuers.dynamics.position", [[1, 0, 0], [0, 1, 0]])
    fails(
        d,
        "pursuers.dynamics.position: must be 2 x 4 (region dimension x state dimension), not 2 x 3",
    )
    d = put(double_integrator(), "pursuers.dynamics.position", [[1, 0, 0, 0]])
    fails(
        d,
        "pursuers.dynamics.position: must be 2 x 4 (region dimension x state dimension), not 1 x 4",
    )


def test_s0_length_is_the_state_dimension() -> None:
    d = put(double_integrator(), "pursuers.list[0].s0", [0.0, 1.0])
    fails(d, "pursuers.list[0].s0: must have length 4 (the state dimension), not 2")


@pytest.mark.parametrize("position", [None, "missing"])
def test_position_required_when_state_is_not_the_position(position: str | None) -> None:
    d = double_integrator()
    if position is None:
        d["pursuers"]["dynamics"]["position"] = None
    else:
        del d["pursuers"]["dynamics"]["position"]
    fails(
        d,
        "pursuers.dynamics.position: is required when the state dimension (4) differs from the region's (2)",
    )


# ---------------------------------------------------------------------------
# The control weight, the region, the input bounds and the start


@pytest.mark.parametrize(
    ("weight", "message"),
    [
        (-1, "control.weight: must be at least 0, not -1"),
        (-0.5, "control.weight: must be at least 0, not -0.5"),
        ([[1.0, 2.0], [2.0, 1.0]], "control.weight: not positive semidefinite (eigenvalues -1, 3)"),
        (
            [[1.0, 0.1], [0.0, 1.0]],
            "control.weight: not symmetric (entry [0][1] is 0.1 but [1][0] is 0)",
        ),
        ([[1.0]], "control.weight: must be 2 x 2 (the input dimension), not 1 x 1"),
        ("heavy", "control.weight: must be a number, not a string"),
        (True, "control.weight: must be a number, not a boolean"),
    ],
)
def test_bad_control_weight(weight: Any, message: str) -> None:
    fails(small_dict(control={"weight": weight}), message)


def test_control_weight_matrix_and_scalar() -> None:
    W = [[2.0, 0.0], [0.0, 0.0]]  # PSD, singular: allowed
    np.testing.assert_array_equal(
        pn.load_scenario(small_dict(control={"weight": W})).control_weight, W
    )
    np.testing.assert_array_equal(
        pn.load_scenario(small_dict(control={"weight": 2.5})).control_weight, 2.5 * np.eye(2)
    )


@pytest.mark.parametrize(
    ("lower", "upper", "message"),
    [
        ([-2.0, 2.0], [2.0, -3.0], "region.upper[1]: must exceed region.lower[1] (-3 <= 2)"),
        ([1.0, -2.0], [1.0, 2.0], "region.upper[0]: must exceed region.lower[0] (1 <= 1)"),
        (
            [-2.0, -2.0, -2.0, -2.0],
            [2.0, 2.0, 2.0, 2.0],
            "region.lower: the region has dimension 1, 2 or 3, not 4",
        ),
        ([], [2.0], "region.lower: must not be empty"),
    ],
)
def test_bad_region(lower: list[float], upper: list[float], message: str) -> None:
    fails(small_dict(region={"lower": lower, "upper": upper}), message)


def test_inverted_input_bounds() -> None:
    d = put(small_dict(), "pursuers.dynamics.u_lower", [-1.0, 0.5])
    put(d, "pursuers.dynamics.u_upper", [1.0, 0.25])
    fails(d, "pursuers.dynamics.u_upper[1]: must not be below u_lower[1] (0.25 < 0.5)")


def test_inverted_input_bounds_first_offender() -> None:
    d = put(small_dict(), "pursuers.dynamics.u_upper", [-2.0, -3.0])
    fails(d, "pursuers.dynamics.u_upper[0]: must not be below u_lower[0] (-2 < -1)")


@pytest.mark.parametrize(
    ("s0", "message"),
    [
        ([0.0, 3.0], "pursuers.list[1].s0: starts outside the region (position 0, 3)"),
        ([-2.5, 0.0], "pursuers.list[1].s0: starts outside the region (position -2.5, 0)"),
        ([2.0 + 1e-9, 0.0], "pursuers.list[1].s0: starts outside the region (position 2, 0)"),
    ],
)
def test_pursuer_starts_outside(s0: list[float], message: str) -> None:
    fails(put(small_dict(), "pursuers.list[1].s0", s0), message)


def test_pursuer_starts_outside_through_position_matrix() -> None:
    d = put(double_integrator(), "pursuers.list[0].s0", [0.0, 2.5, 0.0, 0.0])
    fails(d, "pursuers.list[0].s0: starts outside the region (position 0, 2.5)")
    # a velocity the pursuer can brake from inside Q is accepted, one it cannot is refused
    assert pn.load_scenario(put(double_integrator(), "pursuers.list[0].s0", [0.0, 1.0, 1.0, -1.0]))
    fails(
        put(double_integrator(), "pursuers.list[0].s0", [0.0, 1.0, 50.0, -50.0]),
        "pursuers.list[0].s0: cannot be kept inside the region: braking as hard as "
        "[u_lower, u_upper] allows, it still leaves the region by 623 before it can stop "
        "(within 160 steps)",
    )


def test_pursuer_with_huge_position_is_outside_not_a_crash() -> None:
    d = put(double_integrator(), "pursuers.dynamics.position", [[1e308, 1e308, 0, 0], [0, 1, 0, 0]])
    put(d, "pursuers.list[0].s0", [1.0, 1.0, 0, 0])
    fails(d, "pursuers.list[0].s0: starts outside the region (position inf, 1)")


def test_pursuer_states_that_would_overflow_are_refused() -> None:
    """States beyond 1e308 after a step would turn into infinities half-way through a run."""
    d = put(double_integrator(), "pursuers.dynamics.position", [[1e308, 1e308, 0, 0], [0, 1, 0, 0]])
    put(d, "pursuers.list[0].s0", [1e308, 1e308, 0, 0])
    fails(
        d,
        "pursuers.dynamics.A: the states the pursuers can reach overflow by step 1"
        " (values beyond 1e308)",
    )


def test_pursuers_closer_than_collision_radius() -> None:
    d = put(small_dict(), "pursuers.list[1].s0", [0.1, 1.0])
    fails(d, "pursuers.list[1].s0: starts 0.1 from pursuer 0, closer than collision_radius 0.2")
    d["pursuers"]["list"] = [{"s0": [0.0, 0.0]}, {"s0": [1.0, 0.0]}, {"s0": [0.05, 0.0]}]
    fails(d, "pursuers.list[2].s0: starts 0.05 from pursuer 0, closer than collision_radius 0.2")
    d["pursuers"]["collision_radius"] = 0.0  # coincident starts are fine without a radius
    d["pursuers"]["list"][2]["s0"] = [0.0, 0.0]
    assert pn.load_scenario(d).n_pursuers == 3


def test_negative_collision_radius() -> None:
    fails(
        put(small_dict(), "pursuers.collision_radius", -0.1),
        "pursuers.collision_radius: must be at least 0, not -0.1",
    )


@pytest.mark.parametrize(
    "starts, field",
    [
        ([[0.0, 1.0], [0.0, 1.0]], "pursuers.list[1].s0"),
        ([[0.0, 1.0], [0.0, -1.0], [0.0, 1.0]], "pursuers.list[2].s0"),
        ([[0.0, 1.0], [0.0, 1.1]], "pursuers.list[1].s0"),
    ],
)
def test_starts_closer_than_the_collision_radius_are_rejected(
    starts: list[list[float]], field: str
) -> None:
    """The project's decision: starts must respect collision_radius (0.2 here)."""
    d = small_dict()
    d["pursuers"]["list"] = [{"s0": s} for s in starts]
    with pytest.raises(
        pn.ScenarioError,
        match=re.escape(field) + r": starts .* closer than "
        r"collision_radius 0\.2",
    ) as info:
        pn.load_scenario(d)
    assert info.value.path == field


def test_starts_at_the_same_position_with_other_velocities_are_rejected() -> None:
    """Double integrators: the position C s0 is what counts, not the state."""
    d = double_integrator(n=2)
    d["pursuers"]["list"] = [{"s0": [0.0, 1.0, 0.0, 0.0]}, {"s0": [0.0, 1.0, 0.5, 0.0]}]
    with pytest.raises(pn.ScenarioError, match=r"pursuers\.list\[1\]\.s0: starts 0 from pursuer 0"):
        pn.load_scenario(d)


# ---------------------------------------------------------------------------
# The grid's size, the name, the sensors


def test_grid_too_large_is_refused_before_allocating() -> None:
    t0 = time.perf_counter()
    err = fails(
        put(small_dict(), "grid.cells", [100_000, 100_000]),
        "grid.cells: 10,000,000,000 nodes over 6 steps need about 894.1 GiB (limit 2 GiB); use fewer cells or steps",
    )
    assert err.path == "grid.cells"
    # absurd sizes: nothing could be allocated, and nothing overflows (np.prod would wrap 2**64 to 0)
    for cells in ([2**32, 2**32], [10**30, 10**30], 10**200):
        with pytest.raises(pn.ScenarioError, match=r"^grid\.cells: .* GiB \(limit 2 GiB\)"):
            pn.load_scenario(put(small_dict(), "grid.cells", cells))
    assert time.perf_counter() - t0 < 1.0


def test_grid_limit_counts_nodes_and_steps() -> None:
    # 96 bytes per node at 6 steps in 2-D: 4000 x 4000 midpoint cells fit (1.4 GiB) ...
    assert MAX_GRID_BYTES > 8 * 4000**2 * (6 + 2 + 4)
    assert (
        pn.load_scenario(put(small_dict(), "grid.cells", [4000, 4000])).grid.n_nodes == 16_000_000
    )
    # ... but not with 2 x 2 Gauss-Legendre nodes per cell, nor over many more steps
    d = put(small_dict(), "grid", {"cells": [4000, 4000], "rule": "gauss-legendre"})
    with pytest.raises(
        pn.ScenarioError, match=r"^grid\.cells: 64,000,000 nodes over 6 steps need about 5\.7 GiB"
    ):
        pn.load_scenario(d)
    d = put(small_dict(steps=100), "grid.cells", [4000, 4000])
    with pytest.raises(
        pn.ScenarioError,
        match=r"^grid\.cells: 16,000,000 nodes over 100 steps need about 12\.6 GiB",
    ):
        pn.load_scenario(d)
    # steps past their own limit are named as such, not as the grid they would not fit
    with pytest.raises(
        pn.ScenarioError, match=r"^steps: must be at most 100,000, not an integer of 100 digits"
    ):
        pn.load_scenario(small_dict(steps=10**99))


RULE = "a word of letters, digits, '.', '_' or '-' (it names the output folder)"


@pytest.mark.parametrize(
    ("name", "shown"),
    [
        ("my folder", "'my folder'"),
        ("", "''"),
        ("../etc", "'../etc'"),
        ("a/b", "'a/b'"),
        ("-flag", "'-flag'"),
        ("fig4\n", "'fig4\\n'"),
        (5, "5"),
        (None, "null"),
        (["a"], "a list"),
    ],
)
def test_bad_name(name: Any, shown: str) -> None:
    fails(small_dict(name=name), f"name: must be {RULE}, not {shown}")


@pytest.mark.parametrize("name", ["paper-fig4", "run_2.v3", "A", "0"])
def test_good_name(name: str) -> None:
    assert pn.load_scenario(small_dict(name=name)).name == name


def test_name_defaults_to_the_file_stem(tmp_path: Path) -> None:
    d = small_dict()
    del d["name"]
    assert (
        pn.load_scenario(write_text(tmp_path, yaml.safe_dump(d), "my_case.yaml")).name == "my_case"
    )
    fails(
        write_text(tmp_path, yaml.safe_dump(d), "my case.yaml"),
        f"name: is not given, and the file name 'my case' cannot stand in for it: set name to {RULE}",
    )


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("pursuers.sensing.lambda", 0, "pursuers.sensing.lambda: must be positive, not 0"),
        ("pursuers.sensing.lambda", -0.25, "pursuers.sensing.lambda: must be positive, not -0.25"),
        ("pursuers.sensing.f0", 0, "pursuers.sensing.f0: must lie in (0, 1], not 0"),
        ("pursuers.sensing.f0", -0.5, "pursuers.sensing.f0: must lie in (0, 1], not -0.5"),
        ("pursuers.sensing.f0", 1.5, "pursuers.sensing.f0: must lie in (0, 1], not 1.5"),
        (
            "pursuers.list[1].sensing",
            {"lambda": 0.0},
            "pursuers.list[1].sensing.lambda: must be positive, not 0",
        ),
        (
            "pursuers.list[0].sensing",
            {"f0": 1.0000001},
            "pursuers.list[0].sensing.f0: must lie in (0, 1], not 1",
        ),
    ],
)
def test_bad_sensing(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


# ---------------------------------------------------------------------------
# The planner section: the horizon is for the receding strategy


HORIZON_ONLY_RECEDING = (
    "planner.horizon: is used by the receding strategy only ({what}); "
    "remove it or use strategy receding"
)


def test_a_receding_horizon_up_to_the_steps_is_accepted() -> None:
    for h in (1, 3, 6):
        sc = pn.load_scenario(small_dict(planner={"strategy": "receding", "horizon": h}))
        assert (sc.planner.strategy, sc.planner.horizon) == ("receding", h)
        assert sc.planner.window(sc.steps) == h


@pytest.mark.parametrize(
    ("strategy", "horizon", "what"),
    [
        ("greedy", 2, "greedy plans 1 step at a time"),
        ("greedy", 6, "greedy plans 1 step at a time"),
        ("full", 3, "full plans 6 steps at a time"),
        ("full", 1, "full plans 6 steps at a time"),
    ],
)
def test_a_horizon_with_another_strategy_is_an_error(
    strategy: str, horizon: int, what: str
) -> None:
    """A horizon is only for ``receding``: with ``greedy`` or ``full`` it is an error unless
    it is that strategy's own window (the horizon the run would report)."""
    fails(
        small_dict(planner={"strategy": strategy, "horizon": horizon}),
        HORIZON_ONLY_RECEDING.format(what=what),
    )
    fails(
        small_dict(planner={"horizon": 2}),
        HORIZON_ONLY_RECEDING.format(what="greedy plans 1 step at a time"),
    )


@pytest.mark.parametrize(("strategy", "window"), [("greedy", 1), ("full", 6)])
def test_a_horizon_equal_to_the_strategy_s_window_is_accepted(strategy: str, window: int) -> None:
    sc = pn.load_scenario(small_dict(planner={"strategy": strategy, "horizon": window}))
    assert sc.planner == Planner(strategy)  # the horizon is not kept: the window is the rule
    assert sc.planner.window(sc.steps) == window


def test_the_horizon_rule_holds_for_with_planner_and_solve(small: pn.Scenario) -> None:
    """The rule of the file, through with_planner and solve (before any planning)."""
    message = "^" + re.escape(HORIZON_ONLY_RECEDING.format(what="greedy plans 1 step at a time"))
    with pytest.raises(pn.ScenarioError, match=message) as info:
        with_planner(small, strategy="greedy", horizon=5)
    assert info.value.path == "planner.horizon"
    with pytest.raises(pn.ScenarioError, match=message) as info:
        pn.solve(small, strategy="greedy", horizon=5)
    assert info.value.path == "planner.horizon"
    with pytest.raises(pn.ScenarioError, match=r"^planner\.horizon: .*\(full plans 6 steps"):
        with_planner(small, strategy="full", horizon=2)
    # a strategy without a horizon drops the horizon of a receding planner
    receding = with_planner(small, strategy="receding", horizon=3)
    assert with_planner(receding, strategy="greedy").planner == Planner("greedy")
    assert with_planner(receding, strategy="full").planner == Planner("full")
    assert with_planner(receding, solver="sqpmethod").planner.horizon == 3


@pytest.mark.parametrize("strategy", ["greedy", "receding", "full"])
def test_with_planner_keeps_a_planner_it_does_not_change(small: pn.Scenario, strategy: str) -> None:
    """A copy that changes nothing, or only the solver, keeps the strategy and its window,
    whatever the strategy (``solve`` makes such a copy of every scenario it is given)."""
    horizon = 3 if strategy == "receding" else None
    sc = with_planner(small, strategy=strategy, horizon=horizon)
    assert with_planner(sc) == sc
    # the very object, with what it keeps (its digest), when nothing changes
    assert with_planner(sc) is sc and with_planner(sc, strategy=strategy) is sc
    assert with_planner(sc, max_iter=sc.planner.max_iter + 1) is not sc
    other = with_planner(sc, solver="sqpmethod").planner
    assert (other.strategy, other.window(6), other.solver) == (
        strategy,
        sc.planner.window(6),
        "sqpmethod",
    )


def test_horizon_longer_than_steps() -> None:
    fails(small_dict(planner={"horizon": 7}), "planner.horizon: must not exceed steps (6), not 7")
    fails(
        small_dict(planner={"horizon": 10**50}),
        "planner.horizon: must not exceed steps (6), not an integer of 51 digits",
    )


# ---------------------------------------------------------------------------
# The tracking section


def test_tracking_section_is_validated() -> None:
    with pytest.raises(
        pn.ScenarioError, match=r"tracking\.measurement_cov: not positive semidefinite"
    ):
        pn.load_scenario(small_dict(tracking={"measurement_cov": [[1.0, 2.0], [2.0, 1.0]]}))
    with pytest.raises(pn.ScenarioError, match=r"tracking\.measurement_cov: must be 2 x 2"):
        pn.load_scenario(small_dict(tracking={"measurement_cov": [[1.0]]}))
    with pytest.raises(pn.ScenarioError, match=r"tracking\.filter: must be one of point-mass"):
        pn.load_scenario(small_dict(tracking={"filter": "particles"}))
    with pytest.raises(pn.ScenarioError, match=r"tracking\.noise: unknown key"):
        pn.load_scenario(small_dict(tracking={"noise": 1}))
    sc = pn.load_scenario(small_dict(tracking={"measurement_cov": [[0.04, 0.0], [0.0, 0.01]]}))
    assert sc.tracking is not None and sc.tracking.filter == "point-mass"
    assert pn.load_scenario(small_dict()).tracking is None


# ---------------------------------------------------------------------------
# Checked copies


def test_with_planner_validates(small: pn.Scenario) -> None:
    with pytest.raises(
        pn.ScenarioError,
        match=r"^planner\.strategy: must be one of greedy, receding, full, not 'bogus'$",
    ):
        with_planner(small, strategy="bogus")
    with pytest.raises(
        pn.ScenarioError,
        match=r"^planner\.solver: must be one of auto, ipopt, sqpmethod, not 'knitro'$",
    ):
        with_planner(small, solver="knitro")
    with pytest.raises(
        pn.ScenarioError, match=r"^planner\.horizon: must not exceed steps \(6\), not 7$"
    ):
        with_planner(small, strategy="receding", horizon=7)
    with pytest.raises(pn.ScenarioError, match=r"^planner\.horizon: must be at least 1, not 0$"):
        with_planner(small, horizon=0)
    with pytest.raises(
        pn.ScenarioError, match=r"^planner\.strategie: unknown key \(did you mean 'strategy'\?"
    ):
        with_planner(small, strategie="full")


def test_with_planner_changes_only_what_is_given(small: pn.Scenario) -> None:
    sc = with_planner(small, strategy="receding", horizon=3, solver=None)
    assert (sc.planner.strategy, sc.planner.horizon, sc.planner.solver) == ("receding", 3, "auto")
    assert small.planner.strategy == "greedy"  # the original is untouched
    assert sc.targets is small.targets


def test_with_targets_and_with_pursuers(small: pn.Scenario) -> None:
    with pytest.raises(pn.ScenarioError, match=r"^targets\.list: must hold at least one target$"):
        with_targets(small, ())
    assert with_targets(small, small.targets[:1]).n_targets == 1
    with pytest.raises(pn.ScenarioError, match=r"^pursuers\.list: must hold at least one pursuer$"):
        with_pursuers(small, ())
    p = small.pursuers[0]
    with pytest.raises(
        pn.ScenarioError, match=re.escape("pursuers.list[1].s0: starts 0 from pursuer 0")
    ):
        with_pursuers(small, (p, p))
    far = dataclasses.replace(p, s0=np.array([5.0, 0.0]))
    with pytest.raises(
        pn.ScenarioError, match=re.escape("pursuers.list[1].s0: starts outside the region")
    ):
        with_pursuers(small, (p, far))
    assert with_pursuers(small, (p,)).n_pursuers == 1


def test_scenario_error_is_a_value_error() -> None:
    err = fails(
        put(small_dict(), "pursuers.sensing.lamda", 1.0),
        "pursuers.sensing.lamda: unknown key (did you mean 'lambda'? valid keys: f0, lambda)",
    )
    assert isinstance(err, ValueError) and isinstance(err, pn.PursuitError)
    assert err.path == "pursuers.sensing.lamda"
    assert err.message.startswith("unknown key")


# ---------------------------------------------------------------------------
# Property: whatever the input, a Scenario or a ScenarioError, never anything else.


KNOWN_KEYS = [
    "name",
    "description",
    "region",
    "lower",
    "upper",
    "steps",
    "grid",
    "cells",
    "rule",
    "aggregate",
    "targets",
    "dynamics",
    "A",
    "B",
    "list",
    "x0",
    "w_mean",
    "w_cov",
    "pursuers",
    "u_lower",
    "u_upper",
    "position",
    "sensing",
    "lambda",
    "f0",
    "collision_radius",
    "s0",
    "planner",
    "strategy",
    "horizon",
    "solver",
    "max_iter",
    "options",
    "control",
    "weight",
    "seed",
]


#: Values that have broken validators before: huge integers (float() overflows), the largest
#: floats (matrix arithmetic overflows), non-finite floats, booleans, numeric strings, empties.
EDGE_VALUES: list[Any] = [
    None,
    True,
    False,
    0,
    -1,
    1,
    2,
    3,
    2**31,
    2**63,
    2**64,
    10**30,
    10**400,
    -(10**400),
    float("nan"),
    float("inf"),
    float("-inf"),
    1e308,
    -1e308,
    5e-324,
    -0.0,
    0.5,
    1e-12,
    "",
    "1e-3",
    "0.5",
    "greedy",
    "sum",
    [],
    {},
    [[]],
    [1e308],
    [[1e308, -1e308], [-1e308, 1e308]],
]


#: Drawn as fresh copies: the mutations edit drawn lists and dicts in place.
_edges = st.sampled_from(EDGE_VALUES).map(copy.deepcopy)


_scalars = st.one_of(
    _edges,
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)


_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.lists(
            st.lists(
                st.floats(allow_nan=True, allow_infinity=True) | st.integers(-3, 3), max_size=4
            ),
            max_size=4,
        ),
        st.dictionaries(
            st.sampled_from(KNOWN_KEYS) | st.text(max_size=5) | st.integers(), inner, max_size=4
        ),
    ),
    max_leaves=12,
)


def _nodes(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths to every node below ``obj`` (not ``obj`` itself)."""
    out: list[tuple[Any, ...]] = []
    items = (
        obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    )
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_nodes(v, prefix + (k,)))
    return out


def _get(obj: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def _scaled(obj: Any, factor: float) -> Any:
    """``obj`` with every float and every integer below 2**53 multiplied by ``factor``."""
    if isinstance(obj, dict):
        return {k: _scaled(v, factor) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_scaled(v, factor) for v in obj]
    if isinstance(obj, float) or (
        isinstance(obj, int) and not isinstance(obj, bool) and abs(obj) < 2**53
    ):
        return obj * factor
    return obj


def _mutate(d: dict[str, Any], data: st.DataObject) -> None:
    """One random edit of ``d``: a leaf set to an edge value, a subtree replaced or scaled by
    a huge (or tiny) factor, a key (or list item) deleted, or a key added."""
    op = data.draw(st.sampled_from(["edge", "replace", "scale", "delete", "add"]))
    paths = _nodes(d)
    if op == "add" or not paths:
        containers = [()] + [p for p in paths if isinstance(_get(d, p), dict)]
        where = _get(d, data.draw(st.sampled_from(containers)))
        key = data.draw(st.sampled_from(KNOWN_KEYS) | st.text(max_size=6))
        where[key] = data.draw(_values)
        return
    if op == "edge":
        leaves = [p for p in paths if not isinstance(_get(d, p), (dict, list))] or paths
        path = data.draw(st.sampled_from(leaves))
        _get(d, path[:-1])[path[-1]] = data.draw(_edges)
        return
    path = data.draw(st.sampled_from(paths))
    parent = _get(d, path[:-1])
    if op == "scale":
        parent[path[-1]] = _scaled(
            parent[path[-1]], data.draw(st.sampled_from([1e308, -1e308, 1e200, 1e-320]))
        )
    elif op == "delete":
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(_values)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_property_mutated_scenarios_load_or_raise_scenario_error(data: st.DataObject) -> None:
    base = data.draw(
        st.sampled_from([small_dict, double_integrator, one_dimensional, three_dimensional])
    )()
    for _ in range(data.draw(st.sampled_from([1, 1, 1, 2, 3]))):
        _mutate(base, data)
    try:
        sc = pn.load_scenario(base)
    except pn.ScenarioError as exc:
        text = str(exc)
        assert text and "\n" not in text and len(text) < 400
        assert exc.path == "" or text.startswith(exc.path + ": ")
    else:
        assert isinstance(sc, pn.Scenario)
        for a in scenario_arrays(sc):
            assert np.all(np.isfinite(a)) and not a.flags.writeable
        assert sc.region.contains(sc.initial_positions, tol=1e-9).all()
        assert (
            8 * math.prod(sc.grid.cells) * sc.grid.nodes_per_cell**sc.dim * (sc.steps + sc.dim + 4)
            <= MAX_GRID_BYTES
        )


SMALL_YAML: str = yaml.safe_dump(small_dict(), default_flow_style=None)


@st.composite
def _edited_yaml(draw: st.DrawFn) -> str:
    """The YAML text of ``small_dict`` with a few characters deleted, replaced or inserted."""
    text = SMALL_YAML
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text) - 1))
        piece: str = draw(
            st.sampled_from(
                ["", " ", "\n", "-", ":", "[", "]", "{", "'", "!", "&a", "*a", "\t", "e"]
            )
            | st.text(max_size=3)
        )
        cut = draw(st.integers(0, 3))
        text = text[:i] + piece + text[i + cut :]
    return text


@settings(max_examples=150, deadline=None)
@given(content=st.one_of(_edited_yaml(), st.text(max_size=60), st.binary(max_size=60)))
def test_property_arbitrary_file_content(
    tmp_path_factory: pytest.TempPathFactory, content: str | bytes
) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzz.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", errors="surrogatepass")
    try:
        sc = pn.load_scenario(path)
    except pn.ScenarioError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert isinstance(sc, pn.Scenario) and sc.source == str(path)

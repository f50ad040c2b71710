"""Value readers (fields.py): numbers, integers, choices, vectors, matrices and covariances,
each bad value named by its field's path."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
from factories import put, small_dict
from references import fails

import pursuit_nlp as pn
from pursuit_nlp import fields

# ---------------------------------------------------------------------------
# Numbers and integers


def test_integers_are_accepted_where_floats_are_expected() -> None:
    d = small_dict(region={"lower": [-2, -2], "upper": [2, 2]})
    put(d, "pursuers.sensing.lambda", 1)
    put(d, "control.weight", 3)
    sc = pn.load_scenario(d)
    assert sc.region.lower.dtype == float and sc.lambdas.tolist() == [1.0, 1.0]
    np.testing.assert_array_equal(sc.control_weight, 3 * np.eye(2))


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("region.lower[0]", float("nan"), "region.lower[0]: must be finite, not nan"),
        ("region.upper[1]", float("inf"), "region.upper[1]: must be finite, not inf"),
        ("targets.list[0].x0[1]", float("-inf"), "targets.list[0].x0[1]: must be finite, not -inf"),
        (
            "targets.list[1].w_cov[0][1]",
            float("nan"),
            "targets.list[1].w_cov[0][1]: must be finite, not nan",
        ),
        (
            "pursuers.dynamics.B[1][1]",
            float("inf"),
            "pursuers.dynamics.B[1][1]: must be finite, not inf",
        ),
        (
            "pursuers.sensing.lambda",
            float("inf"),
            "pursuers.sensing.lambda: must be finite, not inf",
        ),
        (
            "pursuers.collision_radius",
            float("nan"),
            "pursuers.collision_radius: must be finite, not nan",
        ),
        ("control.weight", float("inf"), "control.weight: must be finite, not inf"),
        (
            "region.lower[1]",
            10**400,
            "region.lower[1]: must be finite, not an integer of 401 digits",
        ),
        (
            "region.lower[1]",
            -(10**400),
            "region.lower[1]: must be finite, not an integer of 401 digits",
        ),
    ],
)
def test_non_finite_numbers(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("region.lower[1]", True, "region.lower[1]: must be a number, not a boolean"),
        (
            "pursuers.sensing.lambda",
            False,
            "pursuers.sensing.lambda: must be a number, not a boolean",
        ),
        (
            "pursuers.collision_radius",
            None,
            "pursuers.collision_radius: must be a number, not null",
        ),
        ("pursuers.sensing.f0", "high", "pursuers.sensing.f0: must be a number, not a string"),
        (
            "pursuers.sensing.f0",
            "0.5",
            "pursuers.sensing.f0: must be a number, not the string '0.5' (remove the quotes)",
        ),
        (
            "pursuers.sensing.lambda",
            "1e-3",
            "pursuers.sensing.lambda: must be a number, not the string '1e-3' (remove the quotes)",
        ),
        (
            "pursuers.sensing.lambda",
            "nan",
            "pursuers.sensing.lambda: must be a number, not a string",
        ),
        (
            "control.weight",
            "1",
            "control.weight: must be a number, not the string '1' (remove the quotes)",
        ),
        ("control.weight", None, "control.weight: must be a number, not null"),
        (
            "targets.list[0].w_cov[0][0]",
            True,
            "targets.list[0].w_cov[0][0]: must be a number, not a boolean",
        ),
        ("steps", True, "steps: must be an integer, not a boolean"),
        ("steps", "6", "steps: must be an integer, not a string"),
        ("seed", False, "seed: must be an integer, not a boolean"),
        ("grid.cells", True, "grid.cells: must be a list of 2 integers, not a boolean"),
        ("grid.cells[0]", True, "grid.cells[0]: must be an integer, not a boolean"),
        ("planner.horizon", "2", "planner.horizon: must be an integer, not a string"),
        ("planner.max_iter", None, "planner.max_iter: must be an integer, not null"),
    ],
)
def test_wrong_type_of_number(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("steps", 0, "steps: must be at least 1, not 0"),
        ("steps", -3, "steps: must be at least 1, not -3"),
        ("steps", 6.0, "steps: must be an integer, not 6.0"),
        ("steps", 2.5, "steps: must be an integer, not 2.5"),
        ("steps", float("nan"), "steps: must be an integer, not nan"),
        ("grid.cells", 0, "grid.cells: must be at least 1, not 0"),
        ("grid.cells", [16, 0], "grid.cells[1]: must be at least 1, not 0"),
        ("grid.cells", [-4, 16], "grid.cells[0]: must be at least 1, not -4"),
        ("grid.cells", [16, 2.5], "grid.cells[1]: must be an integer, not 2.5"),
        ("grid.cells", 16.0, "grid.cells: must be a list of 2 integers, not a number"),
        ("planner.horizon", 0, "planner.horizon: must be at least 1, not 0"),
        ("planner.horizon", -1, "planner.horizon: must be at least 1, not -1"),
        ("planner.horizon", 1.5, "planner.horizon: must be an integer, not 1.5"),
        ("planner.max_iter", 0, "planner.max_iter: must be at least 1, not 0"),
        ("planner.max_iter", 10.0, "planner.max_iter: must be an integer, not 10.0"),
        ("seed", -1, "seed: must be at least 0, not -1"),
        ("seed", 0.5, "seed: must be an integer, not 0.5"),
    ],
)
def test_bad_integer(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


def test_integers_too_long_for_str() -> None:
    # Python refuses str() of an integer past 4300 digits: the messages must not need it.
    fails(small_dict(seed=-(10**5000)), "seed: must be at least 0, not an integer of 5001 digits")
    fails(
        put(small_dict(), "region.lower[0]", 10**5000),
        "region.lower[0]: must be finite, not an integer of 5001 digits",
    )
    fails(
        small_dict(steps=10**5000), "steps: must be at most 100,000, not an integer of 5001 digits"
    )
    with pytest.raises(pn.ScenarioError, match=r"^grid\.cells: 1e\+5001 nodes over 6 steps"):
        pn.load_scenario(put(small_dict(), "grid.cells", [10**5000, 16]))


# ---------------------------------------------------------------------------
# Choices


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (
            "planner.strategy",
            "bogus",
            "planner.strategy: must be one of greedy, receding, full, not 'bogus'",
        ),
        ("planner.strategy", 5, "planner.strategy: must be one of greedy, receding, full, not 5"),
        (
            "planner.strategy",
            ["greedy"],
            "planner.strategy: must be one of greedy, receding, full, not a list",
        ),
        (
            "planner.strategy",
            None,
            "planner.strategy: must be one of greedy, receding, full, not null",
        ),
        (
            "planner.solver",
            "IPOPT",
            "planner.solver: must be one of auto, ipopt, sqpmethod, not 'IPOPT'",
        ),
        (
            "planner.solver",
            "snopt",
            "planner.solver: must be one of auto, ipopt, sqpmethod, not 'snopt'",
        ),
        (
            "grid.rule",
            "simpson",
            "grid.rule: must be one of midpoint, gauss-legendre, not 'simpson'",
        ),
        (
            "grid.rule",
            "gauss_legendre",
            "grid.rule: must be one of midpoint, gauss-legendre, not 'gauss_legendre'",
        ),
        ("aggregate", "max", "aggregate: must be one of sum, union, not 'max'"),
        ("aggregate", "x" * 100, "aggregate: must be one of sum, union, not '" + "x" * 37 + "...'"),
        ("aggregate", "a\nb", "aggregate: must be one of sum, union, not 'a\\nb'"),
    ],
)
def test_unknown_choice(path: str, value: Any, message: str) -> None:
    fails(put(small_dict(), path, value), message)


# ---------------------------------------------------------------------------
# Vectors, matrices and covariances


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ([], "pursuers.dynamics.A: must not be empty"),
        ([[]], "pursuers.dynamics.A[0]: must not be empty"),
        ([[1.0, 0.0], []], "pursuers.dynamics.A[1]: must not be empty"),
        (
            [[1.0, 0.0], [1.0]],
            "pursuers.dynamics.A[1]: has 1 entries but row 0 has 2 (rows must be of one length)",
        ),
        ([1.0, 0.0], "pursuers.dynamics.A[0]: must be a row (a list of numbers), not a number"),
        (1.0, "pursuers.dynamics.A: must be a matrix (a list of rows), not a number"),
        ({"a": 1}, "pursuers.dynamics.A: must be a matrix (a list of rows), not a mapping"),
        ([[1.0, "x"], [0.0, 1.0]], "pursuers.dynamics.A[0][1]: must be a number, not a string"),
        ([[1.0, [0.0]], [0.0, 1.0]], "pursuers.dynamics.A[0][1]: must be a number, not a list"),
    ],
)
def test_malformed_matrix(value: Any, message: str) -> None:
    fails(put(small_dict(), "pursuers.dynamics.A", value), message)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ([], "targets.list[0].x0: must not be empty"),
        (0.0, "targets.list[0].x0: must be a list of numbers, not a number"),
        (None, "targets.list[0].x0: must be a list of numbers, not null"),
        ("0, 0", "targets.list[0].x0: must be a list of numbers, not a string"),
        ([[0.0, 0.0]], "targets.list[0].x0[0]: must be a number, not a list"),
        ([0.0, None], "targets.list[0].x0[1]: must be a number, not null"),
    ],
)
def test_malformed_vector(value: Any, message: str) -> None:
    fails(put(small_dict(), "targets.list[0].x0", value), message)


@pytest.mark.parametrize(
    "cov",
    [
        [[0.0, 0.0], [0.0, 0.0]],  # no noise at all
        [[1.0, 2.0], [2.0, 4.0]],  # rank 1
        [[0.0, 0.0], [0.0, 3.0]],  # noise along one axis only
    ],
)
def test_singular_psd_covariance_is_accepted(cov: list[list[float]]) -> None:
    sc = pn.load_scenario(put(small_dict(), "targets.list[0].w_cov", cov))
    np.testing.assert_array_equal(sc.targets[0].w_cov, cov)


def test_covariance_within_symmetry_tolerance_is_symmetrised() -> None:
    d = put(small_dict(), "targets.list[0].w_cov", [[2.5, 0.3 + 1e-12], [0.3, 1.0]])
    cov = pn.load_scenario(d).targets[0].w_cov
    np.testing.assert_array_equal(cov, cov.T)
    assert cov[0, 1] == pytest.approx(0.3)


def test_huge_but_finite_covariance_does_not_overflow() -> None:
    big = 1e308
    d = put(small_dict(), "targets.list[0].w_cov", [[big, -big], [-big, big]])  # PSD, rank 1
    cov = pn.load_scenario(d).targets[0].w_cov
    assert np.all(np.isfinite(cov))
    np.testing.assert_array_equal(cov, [[big, -big], [-big, big]])
    fails(
        put(small_dict(), "targets.list[0].w_cov", [[big, big], [big, -big]]),
        "targets.list[0].w_cov: not positive semidefinite (eigenvalues -1.41e+308, 1.41e+308)",
    )


@pytest.mark.parametrize(
    ("cov", "message"),
    [
        ([[1.0, 0.5], [0.2, 1.0]], "not symmetric (entry [0][1] is 0.5 but [1][0] is 0.2)"),
        ([[1.0, 0.0], [1e-3, 1.0]], "not symmetric (entry [0][1] is 0 but [1][0] is 0.001)"),
        ([[4, 6], [6, 3]], "not positive semidefinite (eigenvalues -2.52, 9.52)"),
        ([[-1.0, 0.0], [0.0, 1.0]], "not positive semidefinite (eigenvalues -1, 1)"),
        ([[0.0, 0.0], [0.0, -1e-3]], "not positive semidefinite (eigenvalues -0.001, 0)"),
        ([[1.0, 2.0], [2.0, 1.0]], "not positive semidefinite (eigenvalues -1, 3)"),
    ],
)
def test_bad_covariance(cov: list[list[float]], message: str) -> None:
    fails(put(small_dict(), "targets.list[1].w_cov", cov), f"targets.list[1].w_cov: {message}")


def test_non_psd_3x3_covariance() -> None:
    d = put(small_dict(), "targets.list[0].B", [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    put(d, "targets.list[0].w_mean", [0.0, 0.0, 0.0])
    put(d, "targets.list[0].w_cov", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -2.0]])
    fails(d, "targets.list[0].w_cov: not positive semidefinite (eigenvalues -2, 1, 1)")


def test_table1_literal_sigma5_is_rejected_as_fifth_target() -> None:
    d = small_dict()
    base = d["targets"]["list"][0]
    d["targets"]["list"] = [copy.deepcopy(base) for _ in range(6)]
    d["targets"]["list"][4]["w_cov"] = [[4, 6], [6, 3]]
    # [[4, 6], [6, 3]] has trace 7 and determinant -24: eigenvalues (7 -+ sqrt(145)) / 2.
    fails(d, "targets.list[4].w_cov: not positive semidefinite (eigenvalues -2.52, 9.52)")


# ---------------------------------------------------------------------------
# The readers themselves


def test_every_reader_names_its_path() -> None:
    """Each reader called directly: its error starts with the path it was given."""
    cases = [
        (lambda: fields.number("x", "a.b"), "a.b: must be a number, not a string"),
        (lambda: fields.integer(0, "a[2]", 1), "a[2]: must be at least 1, not 0"),
        (lambda: fields.choice("c", "k", ("a", "b")), "k: must be one of a, b, not 'c'"),
        (lambda: fields.vector([1.0], "v", 2, "why"), "v: must have length 2 (why), not 1"),
        (lambda: fields.matrix([[1.0, 2.0]], "M", (2, 2)), "M: must be 2 x 2, not 1 x 2"),
        (lambda: fields.psd([[1.0, 2.0], [2.0, 1.0]], "S", 2), "S: not positive semidefinite"),
        (lambda: fields.mapping([], "sec", (), ()), "sec: must be a mapping, not a list"),
        (lambda: fields.mapping({}, "sec", ("key",), ()), "sec.key: is required"),
    ]
    for call, message in cases:
        with pytest.raises(pn.ScenarioError) as info:
            call()
        assert str(info.value).startswith(message), str(info.value)


def test_readers_return_read_only_float_arrays() -> None:
    v = fields.vector([1, 2], "v")
    M = fields.matrix([[1, 0], [0, 1]], "M")
    S = fields.psd([[2.0, 0.5], [0.5 + 1e-12, 1.0]], "S", 2)
    for a in (v, M, S):
        assert a.dtype == float and not a.flags.writeable
    np.testing.assert_array_equal(S, S.T)
    assert fields.number(3, "x") == 3.0 and isinstance(fields.number(3, "x"), float)


def test_show_and_kind_describe_values_in_words() -> None:
    assert fields.kind(None) == "null" and fields.kind(True) == "a boolean"
    assert fields.kind([1]) == "a list" and fields.kind({}) == "a mapping"
    assert fields.kind(b"x") == "binary data"
    assert fields.show("x" * 100) == repr("x" * 37 + "...")
    assert fields.show(10**400) == "an integer of 401 digits"
    assert fields.digits(10**5000) == 5001 and fields.digits(10**5000 - 1) == 5000
    assert fields.big(1_234_567) == "1,234,567" and fields.big(10**20) == "1e+20"
    assert fields.join("", "a") == "a" and fields.join("a", "b") == "a.b"
    assert fields.join("a", 3) == "a[3]"
    assert fields.one_line(" a \n\t b ") == "a b"

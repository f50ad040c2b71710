"""Eqs. 6 and 8 (sensing.py): the sensing function, joint detection and the sensor's
footprint, in NumPy and in CasADi."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Grid, Region
from pursuit_nlp.sensing import (
    footprint_radius,
    joint_detection,
    joint_detection_at,
    miss_probability,
    sensing_function,
    sensing_on_grid,
)


def test_sensing_function_closed_form() -> None:
    d = np.linspace(0.0, 4.0, 9)
    for lam in (0.25, 1.0, 2.0):
        np.testing.assert_allclose(sensing_function(d**2, lam, 0.8), 0.8 * np.exp(-lam * d**2))
    assert sensing_function(0.0, 2.0, 0.7) == 0.7


def test_joint_detection_single_pursuer_is_its_sensor() -> None:
    q = np.array([[0.3, 0.4], [1.0, -1.0]])
    F = joint_detection_at(q, np.array([[0.0, 0.0]]), np.array([1.0]), np.array([0.9]))
    np.testing.assert_allclose(F, 0.9 * np.exp(-np.sum(q**2, axis=1)))


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 5), st.integers(0, 10_000))
def test_joint_detection_equals_union_of_independent_events(n: int, seed: int) -> None:
    """Inclusion-exclusion over all subsets equals 1 - prod(1 - f_i) (eq. 7)."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-2, 2, (n, 2))
    lams, f0s = rng.uniform(0.1, 3, n), rng.uniform(0.05, 1, n)
    q = rng.uniform(-2, 2, (1, 2))
    f = f0s * np.exp(-lams * np.sum((q - pos) ** 2, axis=1))
    incl_excl = 0.0
    for mask in range(1, 2**n):
        idx = [i for i in range(n) if mask >> i & 1]
        incl_excl += (-1) ** (len(idx) + 1) * np.prod(f[idx])
    F = joint_detection_at(q, pos, lams, f0s)[0]
    assert abs(F - incl_excl) < 1e-12
    assert max(f) - 1e-12 <= F <= min(1.0, f.sum()) + 1e-12


def test_miss_probability_is_the_product_of_the_misses() -> None:
    assert miss_probability([]) == 1.0
    assert miss_probability([0.5, 0.2, 1.0]) == 0.0
    np.testing.assert_allclose(
        miss_probability([np.array([0.1, 0.5]), np.array([0.5, 0.5])]), [0.45, 0.25]
    )


def test_casadi_and_numpy_give_the_same_joint_detection() -> None:
    """One formula over two array modules: the symbolic value is the numeric one."""
    d2 = [0.3, 1.7, 0.05]
    lams, f0s = [0.25, 1.0, 2.0], [1.0, 0.8, 0.6]
    x = ca.SX.sym("x", 3)
    symbolic = ca.Function("F", [x], [joint_detection([x[i] for i in range(3)], lams, f0s, ca)])
    numeric = joint_detection(np.array(d2), lams, f0s)
    assert float(symbolic(d2)) == pytest.approx(float(numeric), rel=1e-15)


def test_sensing_on_grid_is_eq6_at_every_node() -> None:
    quad = integration_grid(Region(np.full(2, -1.0), np.full(2, 1.0)), Grid((5, 4), "midpoint"))
    rng = np.random.default_rng(2)
    positions = rng.uniform(-1.5, 1.5, (3, 2, 2))  # 3 fleets of 2
    lams, f0s = np.array([0.5, 3.0]), np.array([0.9, 0.4])
    f = sensing_on_grid(quad.axes, positions, lams, f0s)
    assert f.shape == (3, 2, quad.size)
    for c in range(3):
        for j in range(2):
            d2 = np.sum((quad.nodes - positions[c, j]) ** 2, axis=1)
            np.testing.assert_allclose(f[c, j], sensing_function(d2, lams[j], f0s[j]), rtol=1e-14)


def test_footprint_radius_is_where_f_is_one_half() -> None:
    r = footprint_radius(0.25)
    assert r == pytest.approx(math.sqrt(math.log(2) / 0.25))
    assert sensing_function(r**2, 0.25) == pytest.approx(0.5)
    assert footprint_radius(1.0, 0.8, level=0.4) == pytest.approx(math.sqrt(math.log(2.0)))
    assert math.isnan(footprint_radius(1.0, f0=0.5))

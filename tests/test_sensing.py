"""Eqs. 6 and 8: the sensing function and joint detection."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pursuit_nlp.sensing import joint_detection_at, sensing_function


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

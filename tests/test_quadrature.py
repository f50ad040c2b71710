"""The fixed integration grid (quadrature.py): nodes, rule weights, end corrections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from references import REGION

from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Grid, Region


@pytest.mark.parametrize("rule", ["midpoint", "gauss-legendre"])
def test_rule_weights_sum_to_volume(rule: str) -> None:
    quad = integration_grid(REGION, Grid((10, 7), rule))
    assert quad.nodes.shape == (quad.size, 2)
    assert quad.weights.sum() == pytest.approx(16.0, rel=1e-12)
    assert quad.size == (70 if rule == "midpoint" else 280)


@pytest.mark.parametrize("rule, rel", [("midpoint", 5e-5), ("gauss-legendre", 1e-7)])
def test_rule_integrates_smooth_function(rule: str, rel: float) -> None:
    """End-corrected midpoint is O(h^3) at the faces; 2-point Gauss-Legendre is O(h^4)."""
    quad = integration_grid(REGION, Grid((40, 40), rule))
    x, y = quad.nodes.T
    approx = quad.weights @ (np.cos(x) * np.exp(y / 2))
    exact = (2 * math.sin(2)) * (2 * (math.exp(1) - math.exp(-1)))
    assert approx == pytest.approx(exact, rel=rel)


def test_nodes_are_the_tensor_grid_in_c_order() -> None:
    quad = integration_grid(REGION, Grid((4, 3), "midpoint"))
    assert quad.shape == (4, 3) and quad.size == 12 and quad.dim == 2
    np.testing.assert_allclose(quad.axes[0], [-1.5, -0.5, 0.5, 1.5])
    np.testing.assert_allclose(
        quad.nodes[:3], [[-1.5, -4 / 3], [-1.5, 0.0], [-1.5, 4 / 3]], atol=1e-15
    )
    np.testing.assert_allclose(quad.cell_width, [1.0, 4 / 3])
    np.testing.assert_allclose(quad.weights, np.multiply.outer(*quad.axis_weights).ravel())


def test_midpoint_end_corrections() -> None:
    """From four cells an axis on, the two outermost nodes at each end carry +-1/24 of a
    cell (Euler-Maclaurin); below four, the plain midpoint rule."""
    line = Region(np.array([0.0]), np.array([1.0]))
    w = integration_grid(line, Grid((8,), "midpoint")).axis_weights[0]
    h = 1 / 8
    np.testing.assert_allclose(w, h * np.array([25, 23, 24, 24, 24, 24, 23, 25]) / 24)
    np.testing.assert_allclose(
        integration_grid(line, Grid((3,), "midpoint")).axis_weights[0], 1 / 3
    )
    # the correction cancels the midpoint rule's h^2 / 12 on x^2, leaving h^3 / 6
    quad = integration_grid(line, Grid((8,), "midpoint"))
    assert quad.weights @ quad.nodes[:, 0] ** 2 == pytest.approx(1 / 3 - h**3 / 6, rel=1e-13)


def test_only_the_midpoint_rule_is_a_lattice() -> None:
    assert integration_grid(REGION, Grid((5, 7), "midpoint")).lattice
    gl = integration_grid(REGION, Grid((5, 7), "gauss-legendre"))
    assert not gl.lattice and gl.shape == (10, 14)
    # two Gauss-Legendre points per cell at (1 -+ 1/sqrt(3)) / 2 of it
    h = 4 / 5
    left = -2.0 + h * (0.5 - 0.5 / math.sqrt(3))
    assert gl.axes[0][0] == pytest.approx(left)

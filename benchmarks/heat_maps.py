"""``python -m benchmarks.heat_maps``: prior heat maps against their references, and their cost.

Prints, for the node masses of ``targets.maps`` (:mod:`pursuit_nlp.heat_maps`):

* the worst mass error after resampling random rasters onto random grids (exact element
  integrals: rounding only);
* a map sampled from a Gaussian against the Gaussian target of eq. 1 it samples: the
  objective's difference over ``h^2`` at 16 to 128 cells (second order: the constant stays);
* a diffused map that leaves Q and comes back: its mass in Q against the Gaussian's
  exact box probability;
* the time of the shipped ``heat_map.yaml``'s weights (a 120 x 60 raster, 48 x 24 cells,
  30 steps of diffusion).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.stats import multivariate_normal

import pursuit_nlp as pn
from pursuit_nlp.box_probability import box_probability
from pursuit_nlp.heat_maps import map_node_masses
from pursuit_nlp.objective import coverage_value
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Grid, PriorMap, Region
from pursuit_nlp.values import frozen_array
from pursuit_nlp.weights import coverage_weights

ROOT = Path(__file__).resolve().parents[1]
Q = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))


def mass_error(cases: int = 2000, seed: int = 0) -> float:
    """Worst ``|sum of node masses - 1|`` over random rasters, map regions and grids."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(cases):
        shape = tuple(rng.integers(1, 40, size=2))
        lo = -2.0 + 3.5 * rng.random(2)
        hi = np.minimum(lo + 0.05 + (2.0 - lo) * rng.random(2), 2.0)
        values = rng.random(shape) * (rng.random(shape) > 0.3) + 1e-300
        p = PriorMap(
            "r.npy", frozen_array(values / values.sum()), Region(lo, hi), 1.0, np.zeros((2, 2))
        )
        grid = Grid(
            tuple(int(c) for c in rng.integers(1, 80, size=2)),
            str(rng.choice(["midpoint", "gauss-legendre"])),
        )
        m = map_node_masses(p, integration_grid(Q, grid), Q, grid)
        worst = max(worst, abs(m.sum() - 1.0))
    return worst


def _scenario(
    folder: Path, mean: np.ndarray, cov: np.ndarray, D: np.ndarray, cells: int, steps: int
) -> tuple[pn.Scenario, pn.Scenario]:
    """A Gaussian target (``B = 0.1 I``, ``B w_cov B^T = D``) and the map of ``N(mean, cov)``
    sampled at the centres of a 512 x 512 raster over Q, for its probability of Q."""
    x = -2.0 + (np.arange(512) + 0.5) * 4.0 / 512
    X, Y = np.meshgrid(x, x, indexing="ij")
    np.save(folder / "g.npy", multivariate_normal(mean, cov).pdf(np.stack([X, Y], axis=-1)))
    d = {
        "name": "map-check",
        "region": {"lower": [-2, -2], "upper": [2, 2]},
        "steps": steps,
        "grid": {"cells": [cells, cells]},
        "pursuers": {
            "dynamics": {
                "A": np.eye(2).tolist(),
                "B": (0.1 * np.eye(2)).tolist(),
                "u_lower": [-1, -1],
                "u_upper": [1, 1],
            },
            "sensing": {"lambda": 1.0},
            "collision_radius": 0.2,
            "list": [{"s0": [0.0, 0.0]}, {"s0": [1.0, -0.5]}],
        },
    }
    gauss = pn.load_scenario(
        d
        | {
            "targets": {
                "list": [
                    {
                        "x0": list(mean),
                        "w_mean": [0, 0],
                        "w_cov": (D / 0.01).tolist(),
                        "B": (0.1 * np.eye(2)).tolist(),
                    }
                ]
            }
        }
    )
    mass = float(box_probability(Q, mean[None], cov[None])[0])
    entry = {
        "file": str(folder / "g.npy"),
        "region": {"lower": [-2, -2], "upper": [2, 2]},
        "expected": mass,
        "diffusion_cov": D.tolist(),
    }
    return gauss, pn.load_scenario(d | {"targets": {"maps": [entry]}})


def gaussian_agreement(folder: Path) -> list[tuple[int, float, float]]:
    """``(cells, dH / h^2, L1 of the weights / h^2)`` of a map of ``N(x0, D)`` against the
    target of eq. 1 at step 1 (which is that Gaussian)."""
    mean, D = np.array([0.3, -0.2]), np.array([[0.3, 0.1], [0.1, 0.2]])
    out = []
    for cells in (16, 32, 64, 128):
        gauss, heat = _scenario(folder, mean, D, D, cells, 1)
        quad = integration_grid(Q, gauss.grid)
        Wg, Wm = coverage_weights(gauss, quad)[1], coverage_weights(heat, quad)[0]
        H = [
            coverage_value(quad.nodes, W, gauss.initial_positions, gauss.lambdas, gauss.f0s)
            for W in (Wg, Wm)
        ]
        h2 = (4.0 / cells) ** 2
        out.append((cells, (H[0] - H[1]) / h2, float(np.abs(Wg - Wm).sum()) / h2))
    return out


def diffusion_mass(folder: Path) -> list[tuple[int, int, float, float]]:
    """``(cells, t, mass outside Q, mass error)`` of a map of the target at step 2, diffused."""
    D, mean = np.array([[0.04, 0.01], [0.01, 0.03]]), np.array([1.0, 0.0])
    out = []
    for cells in (32, 64):
        _, heat = _scenario(folder, mean, 2 * D, D, cells, 12)
        W = coverage_weights(heat)
        for t in (4, 10):
            exact = float(box_probability(Q, mean[None], ((t + 2) * D)[None])[0])
            out.append((cells, t, 1.0 - exact, float(W[t].sum() - exact)))
    return out


def weights_time(reps: int = 5) -> float:
    """Median time (ms) of the shipped heat-map scenario's coverage weights."""
    sc = pn.load_scenario(ROOT / "scenarios" / "heat_map.yaml")
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        coverage_weights(sc)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    print(
        f"mass kept after resampling (2000 random rasters, regions, grids): worst {mass_error():.1e}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        print("sampled Gaussian map vs its target (objective, weights' L1), over h^2:")
        for cells, dH, l1 in gaussian_agreement(Path(tmp)):
            print(f"  {cells:4d} cells: dH / h^2 = {dH:+.3f}, L1 / h^2 = {l1:.3f}")
        print("diffused map leaving Q: mass in Q against the Gaussian's box probability:")
        for cells, t, outside, err in diffusion_mass(Path(tmp)):
            print(f"  {cells:4d} cells, t = {t:2d}: {outside:.3f} outside Q, error {err:+.1e}")
    print(f"heat_map.yaml coverage weights: {weights_time():.1f} ms (median of 5)")


if __name__ == "__main__":
    main()

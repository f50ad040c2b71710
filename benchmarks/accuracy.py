"""How accurate the coverage weights are, and what more accuracy would cost.

``python -m benchmarks.accuracy`` (about a minute) prints two tables:

1. one density standing on the face x = -2 of Q (40 x 40 cells), integrated against a
   smooth function by the two treatments of :mod:`pursuit_nlp.quadrature`: the node values
   (what a resolved density gets) and the exact pieces (what a narrow one gets), each
   against a 6000 x 6000 midpoint reference;
2. the coverage of random fleets on fig4 and on Table I (10 targets) at several steps,
   against a 1500 x 1500 midpoint reference of scipy's densities, with the weights as
   shipped and with every face-cut density narrower than ``S`` cells sent through the
   pieces too, and the time the weights then take.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy.stats import multivariate_normal

import pursuit_nlp as pn
from pursuit_nlp import quadrature as qd
from pursuit_nlp.scenario import Grid, Region
from pursuit_nlp.sensing import joint_detection_at

from .studies import fig4, table1

__all__ = ["coverage_errors", "face_errors"]


def _midpoint(region: Region, cells: int) -> tuple[np.ndarray, float]:
    lo, hi = region.lower, region.upper
    centres = [lo[a] + (np.arange(cells) + 0.5) * (hi[a] - lo[a]) / cells for a in range(2)]
    X, Y = np.meshgrid(*centres, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel()]), float(np.prod((hi - lo) / cells))


def face_errors(ref_cells: int = 6000) -> list[tuple[str, float, float, float]]:
    """(density, depth of its mean in sd, relative error of the node values, of the pieces)."""
    region = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    quad = qd.integration_grid(region, Grid((40, 40), "midpoint"))
    h = float(quad.cell_width[0])
    centre, prec = np.array([-1.5, -0.3]), np.array([[3.0, 0.5], [0.5, 2.0]])

    def smooth(q: np.ndarray) -> np.ndarray:
        return np.exp(-0.5 * np.einsum("ki,ij,kj->k", q - centre, prec, q - centre))

    pts, cell = _midpoint(region, ref_cells)
    g_ref, g = smooth(pts), smooth(quad.nodes)
    rows = []
    for label, cov in (
        ("sd 1 cell", np.eye(2)),
        ("sd 2 cells", 4.0 * np.eye(2)),
        ("sd 4 cells", 16.0 * np.eye(2)),
        ("Table I shape, a = 5", 5.0 * np.array([[1.0, 1.5], [1.5, 3.0]])),
    ):
        cov = cov * h * h
        for depth in (0.0, 1.0, 3.0, 5.0):
            mean = np.array([-2.0 + depth * np.sqrt(cov[0, 0]), -0.3])
            ref = float(multivariate_normal(mean, cov).pdf(pts) @ g_ref) * cell
            s, V = np.linalg.eigh(cov[None])
            nodes = qd._node_masses(quad, mean[None], s, V)[0] @ g
            pieces = qd._narrow_masses(quad, region, mean[None], cov[None])[0] @ g
            rows.append((label, depth, (nodes - ref) / ref, (pieces - ref) / ref))
    return rows


def _piecing(limit_cells: float) -> Callable[..., np.ndarray]:
    """:func:`pursuit_nlp.quadrature._resolved`, with face-cut densities narrower than
    ``limit_cells`` sent through the pieces as well."""
    shipped = qd._resolved

    def resolved(
        quad: qd.Quadrature,
        region: Region,
        means: np.ndarray,
        covs: np.ndarray,
        eigvals: np.ndarray,
    ) -> np.ndarray:
        wide = shipped(quad, region, means, covs, eigvals)
        cut = ~np.all(qd._uncut(region, means, covs), axis=1)
        narrow = np.sqrt(np.clip(eigvals.min(axis=1), 0.0, None)) < limit_cells * float(
            np.max(quad.cell_width)
        )
        return wide & ~(cut & narrow)

    return resolved


def coverage_errors(
    limits: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0),
    ref_cells: int = 1500,
    steps: tuple[int, ...] = (1, 2, 3, 5, 8, 12, 20, 30),
) -> list[dict[str, object]]:
    """Worst relative coverage error per step (3 random fleets) and weights time, per limit."""
    out = []
    for sc in (fig4(), table1(n_targets=10)):
        quad = qd.integration_grid(sc.region, sc.grid)
        pts, cell = _midpoint(sc.region, ref_cells)
        rng = np.random.default_rng(3)
        fleets = {
            t: [rng.uniform(sc.region.lower, sc.region.upper, (sc.n_pursuers, 2)) for _ in range(3)]
            for t in steps
        }
        ref = {}
        for t in steps:
            mu, cov = pn.target_moments(sc, t)
            dens = sum(
                multivariate_normal(mu[i], cov[i], allow_singular=True).pdf(pts)
                for i in range(sc.n_targets)
            )
            ref[t] = [
                float(dens @ joint_detection_at(pts, P, sc.lambdas, sc.f0s)) * cell
                for P in fleets[t]
            ]
        shipped = qd._resolved
        try:
            for limit in limits:
                qd._resolved = shipped if limit <= 1.0 else _piecing(limit)
                W = qd.coverage_weights(sc, quad)
                times = []
                for _ in range(7):
                    t0 = time.perf_counter()
                    qd.coverage_weights(sc, quad)
                    times.append(time.perf_counter() - t0)
                worst = {
                    t: max(
                        abs(W[t] @ joint_detection_at(quad.nodes, P, sc.lambdas, sc.f0s) - r) / r
                        for P, r in zip(fleets[t], ref[t], strict=True)
                    )
                    for t in steps
                }
                out.append(
                    {
                        "scenario": sc.name,
                        "limit_cells": limit,
                        "weights_ms": 1e3 * float(np.median(times)),
                        "worst": max(worst.values()),
                        "by_step": worst,
                    }
                )
        finally:
            qd._resolved = shipped
    return out


def main() -> None:
    print("One density standing on the face x = -2 (40 x 40 cells), against a smooth function:")
    print(f"{'density':24s} {'depth [sd]':>10s} {'node values':>12s} {'pieces':>10s}")
    for label, depth, nodes, pieces in face_errors():
        print(f"{label:24s} {depth:10.1f} {nodes:12.1e} {pieces:10.1e}")
    print("\nCoverage of random fleets against a 1500 x 1500 reference (worst relative error);")
    print(
        "limit: face-cut densities narrower than this many cells go through the pieces (1 = as shipped)"
    )
    for row in coverage_errors():
        steps = " ".join(f"{t}:{e:.0e}" for t, e in row["by_step"].items())  # type: ignore[attr-defined]
        print(
            f"{row['scenario']:24s} limit {row['limit_cells']:3.0f}  weights {row['weights_ms']:6.1f} ms  "
            f"worst {row['worst']:.1e}  by step {steps}"
        )


if __name__ == "__main__":
    main()

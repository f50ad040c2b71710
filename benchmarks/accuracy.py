"""How accurate the node masses are, that they are probabilities, and what they cost.

``python -m benchmarks.accuracy`` (a few minutes of one core) prints, for ``paper_fig4.yaml``
and Table I (10 targets):

1. the worst relative error of the coverage objective ``sum_k W_{t,k} F(q_k, p)`` over four
   random fleets per step (uniform in Q), at every step, against a fine reference: the exact
   Gaussian densities times ``F`` under a composite 3-point Gauss-Legendre rule on
   ``ref_cells`` x ``ref_cells`` cells (exact to O(h^6) at the faces, where a midpoint
   reference would itself err by O(h^2)), at the scenarios' lambda = 0.25 and, to show where
   the grid stops resolving the sensor, at 2 and 25;
2. each target's worst mass error over all steps, against scipy's probability of Q (its
   bivariate normal CDF; an indicator for a point mass), and the count of negative masses;
3. the time of the whole scenario's masses (all steps and targets, one call; median of
   repeated runs) and their growth per target (Table I with 1 and with 10 targets).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.stats import multivariate_normal

from pursuit_nlp.masses import gaussian_masses
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.scenario import Region, Scenario
from pursuit_nlp.targets import all_target_moments

from .studies import fig4, table1

__all__ = ["coverage_errors", "mass_errors", "masses_time", "node_masses", "reference"]

LAMBDAS = (0.25, 2.0, 25.0)


def node_masses(sc: Scenario) -> np.ndarray:
    """``(T + 1, N, K)``: every target's masses at every step, in one call."""
    quad = integration_grid(sc.region, sc.grid)
    M, C = all_target_moments(sc)
    T1, N, m = M.shape
    return gaussian_masses(quad, sc.region, M.reshape(-1, m), C.reshape(-1, m, m)).reshape(
        T1, N, quad.size
    )


def _fine_rule(region: Region, cells: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Points and weights, per axis, of the composite 3-point Gauss-Legendre rule."""
    x, w = np.polynomial.legendre.leggauss(3)
    axes, weights = [], []
    for lo, hi in zip(region.lower, region.upper, strict=True):
        h = (hi - lo) / cells
        left = lo + h * np.arange(cells)
        axes.append((left[:, None] + 0.5 * h * (x + 1.0)[None]).ravel())
        weights.append(np.tile(0.5 * h * w, cells))
    return axes, weights


def _detection(axes: list[np.ndarray], fleet: np.ndarray, lam: float) -> np.ndarray:
    """Eq. 8 on the tensor grid of ``axes`` (each pursuer's factor is separable)."""
    miss = np.ones((axes[0].size, axes[1].size))
    for p in fleet:
        miss *= 1.0 - np.multiply.outer(
            np.exp(-lam * (axes[0] - p[0]) ** 2), np.exp(-lam * (axes[1] - p[1]) ** 2)
        )
    return 1.0 - miss


def _density(axes: list[np.ndarray], mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    P = np.linalg.inv(cov)
    dx, dy = axes[0][:, None] - mean[0], axes[1][None, :] - mean[1]
    q = P[0, 0] * dx**2 + 2.0 * P[0, 1] * dx * dy + P[1, 1] * dy**2
    return np.exp(-0.5 * q) / (2.0 * np.pi * np.sqrt(np.linalg.det(cov)))


def reference(
    sc: Scenario,
    steps: tuple[int, ...],
    ref_cells: int = 500,
    fleets: int = 4,
    lambdas: tuple[float, ...] = LAMBDAS,
    seed: int = 3,
) -> dict[str, Any]:
    """The fine coverage of ``fleets`` random fleets per step: ``{"fleets": {t: [(n, 2)]},
    "coverage": {(t, lam): [float]}}`` (every target summed, each fleet)."""
    rng = np.random.default_rng(seed)
    drawn = {
        t: [
            rng.uniform(sc.region.lower, sc.region.upper, (sc.n_pursuers, 2)) for _ in range(fleets)
        ]
        for t in steps
    }
    axes, weights = _fine_rule(sc.region, ref_cells)
    cell = np.multiply.outer(*weights)
    M, C = all_target_moments(sc)
    coverage: dict[tuple[int, float], list[float]] = {}
    for t in steps:
        dens = cell * sum(_density(axes, M[t, i], C[t, i]) for i in range(sc.n_targets))
        for lam in lambdas:
            coverage[t, lam] = [float(np.sum(dens * _detection(axes, P, lam))) for P in drawn[t]]
    return {"fleets": drawn, "coverage": coverage}


def coverage_errors(sc: Scenario, ref: dict[str, Any]) -> dict[float, dict[int, float]]:
    """``{lam: {t: worst relative error over the fleets}}`` of the shipped masses."""
    quad = integration_grid(sc.region, sc.grid)
    W = node_masses(sc).sum(axis=1)
    nodes = [np.asarray(a, dtype=float) for a in quad.axes]
    out: dict[float, dict[int, float]] = {}
    for (t, lam), refs in ref["coverage"].items():
        got = [float(W[t] @ _detection(nodes, P, lam).ravel()) for P in ref["fleets"][t]]
        worst = max(abs(g - r) / r for g, r in zip(got, refs, strict=True))
        out.setdefault(lam, {})[t] = worst
    return out


def mass_errors(sc: Scenario, masses: np.ndarray | None = None) -> np.ndarray:
    """``(N,)``: each target's worst ``|sum_k W - P(X in Q)|`` over the steps."""
    W = node_masses(sc) if masses is None else masses
    M, C = all_target_moments(sc)
    lo, hi = sc.region.lower, sc.region.upper
    exact = np.zeros(M.shape[:2])
    for t in range(M.shape[0]):
        for i in range(M.shape[1]):
            if np.allclose(C[t, i], 0.0):
                exact[t, i] = float(np.all((M[t, i] >= lo) & (M[t, i] <= hi)))
                continue
            mv = multivariate_normal(M[t, i], C[t, i], abseps=1e-12, releps=1e-12)
            corners = mv.cdf(hi) - mv.cdf([lo[0], hi[1]]) - mv.cdf([hi[0], lo[1]]) + mv.cdf(lo)
            exact[t, i] = float(corners)
    return np.abs(W.sum(axis=2) - exact).max(axis=0)


def masses_time(sc: Scenario, reps: int = 9) -> float:
    """Median time (ms) of the whole scenario's masses, one call each."""
    node_masses(sc)
    runs = []
    for _ in range(reps):
        t0 = time.perf_counter()
        node_masses(sc)
        runs.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(runs))


def _print_errors(sc: Scenario, ref_cells: int) -> None:
    steps = tuple(range(1, sc.steps + 1))
    errors = coverage_errors(sc, reference(sc, steps, ref_cells))
    shown = [t for t in (1, 2, 3, 5, 8, 12, 20, 30) if t in steps]
    print("worst relative coverage error (4 random fleets per step; 'all t': every step)")
    print(f"  {'lambda':>7s}" + "".join(f"{'t=' + str(t):>9s}" for t in shown) + f"{'all t':>9s}")
    for lam, by_step in errors.items():
        row = "".join(f"{by_step[t]:9.1e}" for t in shown)
        print(f"  {lam:7g}{row}{max(by_step.values()):9.1e}")


def main(ref_cells: int = 500) -> None:
    for sc in (fig4(), table1(n_targets=10)):
        print(f"\n== {sc.name}: {sc.n_targets} targets, {sc.steps} steps, {sc.grid.cells} cells ==")
        _print_errors(sc, ref_cells)
        W = node_masses(sc)
        err = mass_errors(sc, W)
        print("mass error per target, worst over the steps, against scipy's P(X in Q)")
        print("  " + " ".join(f"#{i + 1}: {e:.1e}" for i, e in enumerate(err)))
        print(f"negative node masses: {int((W < 0).sum())} of {W.size} (min {W.min():.2e})")
    print("\n== time of the masses (whole scenario, one call; median of 9) ==")
    times = {"fig4": fig4(), "table1-10": table1(n_targets=10), "table1-1": table1(n_targets=1)}
    ms = {name: masses_time(sc) for name, sc in times.items()}
    for name, v in ms.items():
        print(f"  {name:10s} {v:7.2f} ms")
    print(f"  growth per target: {(ms['table1-10'] - ms['table1-1']) / 9:.3f} ms")


if __name__ == "__main__":
    main()

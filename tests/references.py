"""Assertion helpers and independent references shared by the tests.

The references share no code with the package's numerics unless they say so: closed
forms of normal probabilities, a fine midpoint grid of scipy's densities, central finite
differences.  Eq. 8 itself is taken from :mod:`pursuit_nlp.sensing` (it is checked there
against inclusion-exclusion), and eq. 17 from
:func:`pursuit_nlp.objective.coverage_gradient_eq17` (checked against finite differences).
"""

from __future__ import annotations

import itertools
import math
import re
import stat
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import multivariate_normal, norm

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL, trajectory_violations
from pursuit_nlp.masses import gaussian_masses
from pursuit_nlp.quadrature import Quadrature
from pursuit_nlp.scenario import Region
from pursuit_nlp.sensing import joint_detection_at
from pursuit_nlp.targets import all_target_moments
from pursuit_nlp.weights import aggregate_weights

#: The strategies with the horizon each is solved with (None: the strategy's own window).
STRATEGIES = [("greedy", None), ("receding", 3), ("full", None)]
SOLVERS = ["ipopt", "sqpmethod"]
EVERY_PLANNER = [
    pytest.param(strategy, horizon, solver, id=f"{strategy}-{solver}")
    for strategy, horizon in STRATEGIES
    for solver in SOLVERS
]
#: The arrays of a result that must be finite and survive its files.
ARRAYS = ("states", "positions", "controls", "plan_controls", "objective")
#: What ``verify`` checks of the plan (P1), as opposed to P2's controls.
PLAN_CHECKS = ("initial", "dynamics", "input", "region", "collision", "positions")
#: Mass and first-moment tolerance of the lattice regime of the node masses: it integrates
#: each axis to 5 standard deviations (about 6e-7 of the mass lies beyond).
LATTICE_TOL = 2e-6
#: The region of most grid tests, [-2, 2]^2.
REGION = Region(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))


# ---------------------------------------------------------------------------
# Scenarios and runs


def fails(source: Any, message: str) -> pn.ScenarioError:
    """Loading ``source`` raises a ScenarioError whose whole message is ``message``."""
    with pytest.raises(pn.ScenarioError, match="^" + re.escape(message) + "$") as info:
        pn.load_scenario(source)
    assert "\n" not in str(info.value)
    return info.value


def scenario_arrays(sc: pn.Scenario) -> list[np.ndarray]:
    """Every array a scenario holds."""
    out = [sc.region.lower, sc.region.upper, sc.control_weight]
    d = sc.dynamics
    out += [d.A, d.B, d.u_lower, d.u_upper, d.C]
    for t in sc.targets:
        out += [t.x0, t.w_mean, t.w_cov, t.A, t.B]
    out += [p.s0 for p in sc.pursuers]
    return out


def solve_strict(
    sc: pn.Scenario,
    strategy: str | None = None,
    horizon: int | None = None,
    solver: str | None = None,
) -> pn.RunResult:
    """``pn.solve`` where a :class:`SolverWarning` is an error (these runs must converge);
    a receding horizon is cut to the scenario's steps."""
    if horizon is not None:
        horizon = min(horizon, sc.steps)
    with warnings.catch_warnings():
        warnings.simplefilter("error", pn.SolverWarning)
        return pn.solve(sc, strategy=strategy, horizon=horizon, solver=solver)


def assert_sound(sc: pn.Scenario, res: pn.RunResult, converged: bool = True) -> dict[str, float]:
    """Feasible by ``verify``, finite everywhere, of the right shapes (and converged)."""
    T, n = sc.steps, sc.n_pursuers
    d, r = sc.dynamics.state_dim, sc.dynamics.input_dim
    assert res.states.shape == (T + 1, n, d)
    assert res.positions.shape == (T + 1, n, sc.dim)
    assert res.controls.shape == (T, n, r) and res.plan_controls.shape == (T, n, r)
    assert res.objective.shape == (T,)
    assert len(res.status) == len(res.solver_status) == len(res.fallback) == T
    for name in ARRAYS:
        assert np.all(np.isfinite(getattr(res, name))), name
    assert math.isfinite(res.objective_total) and math.isfinite(res.control_residual)
    violations = pn.verify(sc, res)
    assert all(v <= TOL for v in violations.values()), violations
    assert "none_feasible" not in res.fallback
    if converged:
        assert res.success, (res.solver_status, res.fallback)
        assert res.failed_steps == []
    return violations


def assert_feasible(sc: pn.Scenario, res: pn.RunResult) -> None:
    """Dynamics, input bounds, region and collision distance, recomputed from scratch."""
    dyn = sc.dynamics
    S, U, P = res.states, res.plan_controls, res.positions
    np.testing.assert_allclose(S[0], sc.initial_states)
    np.testing.assert_allclose(S[1:], S[:-1] @ dyn.A.T + U @ dyn.B.T, atol=TOL)
    np.testing.assert_allclose(P, S @ dyn.C.T, atol=1e-12)
    assert np.all(dyn.u_lower - TOL <= U) and np.all(dyn.u_upper + TOL >= U)
    assert np.all(sc.region.lower - TOL <= P) and np.all(sc.region.upper + TOL >= P)
    n = sc.n_pursuers
    for i in range(n):
        for j in range(i + 1, n):
            assert np.all(np.linalg.norm(P[:, i] - P[:, j], axis=1) >= sc.collision_radius - TOL)
    # P2's controls reproduce the trajectory as well
    np.testing.assert_allclose(S[1:], S[:-1] @ dyn.A.T + res.controls @ dyn.B.T, atol=TOL)
    assert max(trajectory_violations(sc, S, res.controls).values()) <= TOL


def standing_still(sc: pn.Scenario) -> float:
    """The objective of a fleet that stays at its start for every step."""
    return sum(pn.expected_coverage(sc, t, sc.initial_positions) for t in range(1, sc.steps + 1))


# ---------------------------------------------------------------------------
# Fleets with inertia, checked from A, B and the controls alone


def resimulated(sc: pn.Scenario, controls: np.ndarray) -> np.ndarray:
    """The states ``(T+1, n, d)`` from the scenario's starts under ``controls`` ``(T, n, r)``,
    one pursuer, one step and one matrix row at a time (no vectorised shortcut; a mixed
    fleet's padded ``A`` and ``B`` are per pursuer)."""
    A, B = np.asarray(sc.dynamics.A), np.asarray(sc.dynamics.B)
    T, n = controls.shape[:2]
    A, B = (np.broadcast_to(M, (n, *M.shape[-2:])) for M in (A, B))
    out = np.empty((T + 1, n, A.shape[-1]))
    out[0] = sc.initial_states
    for t in range(T):
        for i in range(n):
            for row in range(A.shape[-1]):
                out[t + 1, i, row] = A[i, row] @ out[t, i] + B[i, row] @ controls[t, i]
    return out


def assert_safe(sc: pn.Scenario, res: pn.RunResult, controls: str = "plan_controls") -> np.ndarray:
    """The result's states are those its inputs give (re-simulated), its inputs lie in U,
    its positions in Q and every two pursuers are ``collision_radius`` apart at every step,
    all to the package's tolerance and without ``pn.verify``; returns the positions."""
    U = np.asarray(getattr(res, controls))
    S = resimulated(sc, U)
    np.testing.assert_allclose(res.states, S, rtol=0, atol=1e-9)
    dyn = sc.dynamics
    assert np.all(dyn.u_lower - TOL <= U) and np.all(dyn.u_upper + TOL >= U)
    C = np.broadcast_to(np.asarray(dyn.C), (sc.n_pursuers, *np.shape(dyn.C)[-2:]))
    P = np.einsum("imd,tid->tim", C, S)
    outside = np.maximum(sc.region.lower - P, P - sc.region.upper).max()
    assert outside <= TOL, f"a pursuer is {outside:.3g} outside Q"
    for i, j in itertools.combinations(range(sc.n_pursuers), 2):
        gap = np.sqrt(((P[:, i] - P[:, j]) ** 2).sum(axis=-1)).min()
        assert gap >= sc.collision_radius - TOL, f"pursuers {i}, {j} come {gap:.3g} close"
    return P


def braking_reach(x: float, v: float, a: float, dt: float) -> float:
    """How far a 1-D double integrator at ``x`` with velocity ``v`` goes before it turns back,
    braking as hard as ``|u| <= a`` allows (``x+ = x + dt v + dt^2 u / 2``, ``v+ = v + dt u``).
    No inputs keep it nearer: full braking keeps it the least far at every step."""
    step = 0.5 * a * dt
    while v + step < 0 or v - step > 0:
        u = a if v < 0 else -a
        x, v = x + dt * v + 0.5 * dt * dt * u, v + dt * u
    return x


def assert_every_state_can_stop(
    sc: pn.Scenario, states: np.ndarray, dt: float, a: float, tol: float = TOL
) -> None:
    """Every state of a double-integrator fleet (``[p, v]`` per axis) can still brake before
    leaving Q, axis by axis (:func:`braking_reach`): the steps after the last one of a run
    can stay in Q too."""
    m = sc.dim
    lo, hi = sc.region.lower, sc.region.upper
    for s in states.reshape(-1, 2 * m):
        for k in range(m):
            stop = braking_reach(s[k], s[m + k], a, dt)
            assert lo[k] - tol <= stop <= hi[k] + tol, f"state {s} stops at {stop} on axis {k}"


# ---------------------------------------------------------------------------
# Solvers that fail on purpose


class FinishedSolver:
    """A solver whose solve ends with ``x`` as its iterate and no statistics (as sqpmethod's
    does when its convexification fails after some iterations), or raises ``error``."""

    def __init__(self, x: np.ndarray, error: BaseException | None = None) -> None:
        # the outputs of a BufferedSolver's io: the iterate, and multipliers (none here)
        self.io = {"x": np.array(x, dtype=float), "lam_x": np.zeros(0), "lam_g": np.zeros(0)}
        self.error = error
        self.calls = 0

    def evaluate(self) -> None:
        self.calls += 1
        if self.error is not None:
            raise self.error

    def stats(self) -> dict[str, Any]:
        raise RuntimeError("no statistics for the last solve")


# ---------------------------------------------------------------------------
# Normal probabilities in closed form


def normal_cdf(x: float) -> float:
    """The standard normal CDF, from ``math.erfc``."""
    return 0.5 * math.erfc(-x / math.sqrt(2))


def box_probability(mean: np.ndarray, cov: np.ndarray, region: Region) -> float:
    """Mass of ``N(mean, cov)`` inside the box (a diagonal ``cov``: a product of 1-D ones)."""
    assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    sd = np.sqrt(np.diag(cov))
    return float(
        np.prod(
            [
                normal_cdf((region.upper[a] - mean[a]) / sd[a])
                - normal_cdf((region.lower[a] - mean[a]) / sd[a])
                for a in range(mean.size)
            ]
        )
    )


def line_moments(region: Region, mean: np.ndarray, cov: np.ndarray) -> tuple[float, np.ndarray]:
    """Mass inside Q and first moment over Q of a Gaussian supported on a line (rank 1)."""
    s, V = np.linalg.eigh(cov)
    assert np.all(s[:-1] <= 1e-14 * s[-1])
    v, sd = V[:, -1], math.sqrt(s[-1])
    lo, hi = -np.inf, np.inf  # mean + sd z v inside Q for z in [lo, hi]
    for a in range(region.dim):
        if abs(v[a]) > 1e-15:
            ends = sorted(
                [
                    (region.lower[a] - mean[a]) / (sd * v[a]),
                    (region.upper[a] - mean[a]) / (sd * v[a]),
                ]
            )
            lo, hi = max(lo, ends[0]), min(hi, ends[1])
    mass = normal_cdf(hi) - normal_cdf(lo)
    pdf = (math.exp(-0.5 * lo * lo) - math.exp(-0.5 * hi * hi)) / math.sqrt(2 * math.pi)
    return mass, mean * mass + sd * v * pdf


def rectangle_probability(mean: np.ndarray, cov: np.ndarray, region: Region) -> float:
    """Mass of a correlated 2-D normal inside the box, from scipy's bivariate CDF."""
    mv = multivariate_normal(mean, cov, maxpts=10**7, abseps=1e-12, releps=1e-12)
    lo, hi = region.lower, region.upper
    return float(mv.cdf(hi) - mv.cdf([lo[0], hi[1]]) - mv.cdf([hi[0], lo[1]]) + mv.cdf(lo))


def gaussian_product_integral(
    mean: np.ndarray, cov: np.ndarray, centre: np.ndarray, prec: np.ndarray
) -> float:
    """Closed form of the integral over R^m of N(q; mean, cov) exp(-(q - c)^T prec (q - c) / 2)."""
    m = mean.size
    S = cov + np.linalg.inv(prec)
    d = mean - centre
    return float(
        np.exp(-0.5 * d @ np.linalg.solve(S, d)) / np.sqrt(np.linalg.det(np.eye(m) + cov @ prec))
    )


# ---------------------------------------------------------------------------
# The coverage (eq. 13) by other means


def fine_coverage(
    sc: pn.Scenario, t: int, position_sets: list[np.ndarray], cells: int = 1200
) -> list[float]:
    """The midpoint rule on ``cells x cells`` cells (h = 1/300 for fig4: at least 9 points per
    standard deviation at t = 1) of the scipy Gaussian densities summed over targets, times
    eq. 8 -- no code shared with the package's quadrature (2-D only)."""
    lo, hi = sc.region.lower, sc.region.upper
    axes = [np.linspace(lo[a], hi[a], cells + 1) for a in range(2)]
    centres = [0.5 * (x[1:] + x[:-1]) for x in axes]
    X, Y = np.meshgrid(*centres, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], axis=-1)
    cell = np.prod((hi - lo) / cells)
    mu, cov = pn.target_moments(sc, t)
    dens = sum(multivariate_normal(mu[i], cov[i]).pdf(pts) for i in range(sc.n_targets))
    return [
        float(dens @ joint_detection_at(pts, P, sc.lambdas, sc.f0s) * cell) for P in position_sets
    ]


def coverage_at_nodes(
    nodes: np.ndarray, weights: np.ndarray, positions: np.ndarray, lams: np.ndarray, f0s: np.ndarray
) -> np.ndarray:
    """``H`` of many steps, eq. 8 evaluated at every node of a node list: weights ``(T, K)``,
    positions ``(T, n, m)`` -> ``(T,)``."""
    return np.array(
        [
            w @ joint_detection_at(nodes, p, lams, f0s)
            for w, p in zip(weights, positions, strict=True)
        ]
    )


def outputs(f: Any, *args: Any) -> list[np.ndarray]:
    """The outputs of CasADi function ``f`` at ``args`` as a list of arrays (CasADi returns a
    lone output as itself and several as a tuple)."""
    out = f(*args)
    return [np.asarray(v) for v in (out if isinstance(out, (list, tuple)) else (out,))]


def central_differences(f: Callable[[np.ndarray], Any], x: np.ndarray, eps: float) -> np.ndarray:
    """Central differences of ``f`` at ``x``: shape ``f(x).shape + x.shape``."""
    x = np.asarray(x, dtype=float)
    out = []
    for k in range(x.size):
        e = np.zeros(x.size)
        e[k] = eps
        hi = np.asarray(f(x + e.reshape(x.shape)), dtype=float)
        lo = np.asarray(f(x - e.reshape(x.shape)), dtype=float)
        out.append((hi - lo) / (2 * eps))
    return np.moveaxis(np.array(out), 0, -1).reshape(np.shape(f(x)) + x.shape)


def weights_with(sc: pn.Scenario, quad: Quadrature, **options: Any) -> np.ndarray:
    """The coverage weights of every step, their node masses made with ``options`` of
    :func:`~pursuit_nlp.masses.gaussian_masses`."""
    means, covs = all_target_moments(sc)
    T1, N, m = means.shape
    masses = gaussian_masses(
        quad, sc.region, means.reshape(T1 * N, m), covs.reshape(T1 * N, m, m), **options
    )
    return aggregate_weights(masses.reshape(T1, N, quad.size), sc.aggregate)


# ---------------------------------------------------------------------------
# Files


def plain_mode(folder: Path) -> int:
    """The permission bits of a file created normally in ``folder``."""
    probe = folder / "probe"
    probe.write_bytes(b"")
    mode = stat.S_IMODE(probe.stat().st_mode)
    probe.unlink()
    return mode


def files_in(folder: Path) -> list[str]:
    """The names in ``folder`` (none when it does not exist), sorted."""
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


# ---------------------------------------------------------------------------
# exact probabilities of a Gaussian in a box, for any PSD covariance in 1-3 D


def _factor(cov: np.ndarray, tol: float = 1e-13) -> np.ndarray:
    s, V = np.linalg.eigh(cov)
    keep = s > tol * max(float(s.max(initial=0.0)), 1e-300)
    return V[:, keep] * np.sqrt(s[keep])


def _z_interval(
    c0: np.ndarray, a: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[float, float]:
    """``{z : lo <= c0 + a z <= hi}`` for a scalar ``z``."""
    zl, zh = -np.inf, np.inf
    for c, s, low, high in zip(c0, a, lo, hi, strict=True):
        if abs(s) < 1e-300:
            if c < low or c > high:
                return 1.0, 0.0
            continue
        e1, e2 = (low - c) / s, (high - c) / s
        zl, zh = max(zl, min(e1, e2)), min(zh, max(e1, e2))
    return zl, zh


def _standard_mass(zl: float, zh: float) -> float:
    if zh <= zl:
        return 0.0
    return float(norm.cdf(zh) - norm.cdf(zl)) if zl < 0 else float(norm.sf(zl) - norm.sf(zh))


def exact_box_probability(
    mean: np.ndarray, cov: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> float:
    """``P(X in [lo, hi])`` for ``X ~ N(mean, cov)``, any PSD ``cov`` in 1-3 D, independently
    of the package: the box as a polytope in the covariance's own coordinates ``mean + L z``;
    rank 0 an indicator, rank 1 an interval of ``z`` (normal CDFs), rank 2 adaptive
    quadrature over ``z_1`` of the interval of ``z_2`` (break points where its ends change
    face), full rank 3 scipy's trivariate CDF over the box (its lower limit given)."""
    mean, lo, hi = (np.asarray(x, dtype=float) for x in (mean, lo, hi))
    L = _factor(np.asarray(cov, dtype=float))
    r = L.shape[1]
    if r == 0:
        return float(np.all((mean >= lo) & (mean <= hi)))
    if r == 1:
        return _standard_mass(*_z_interval(mean, L[:, 0], lo, hi))
    if r == 3:
        # the box in one integral: the sum over its 8 corners of CDFs near 1 cancels their
        # errors into the difference (1 % of a 3e-3 mass for a nearly flat covariance,
        # against 1e8 Monte Carlo samples)
        mv = multivariate_normal(mean, L @ L.T, maxpts=10**7, abseps=1e-9, releps=1e-9)
        return float(mv.cdf(hi, lower_limit=lo))
    a, b = L[:, 0], L[:, 1]

    def inner(u: float) -> float:
        return float(norm.pdf(u)) * _standard_mass(*_z_interval(mean + a * u, b, lo, hi))

    breaks = set()
    for i in range(mean.size):  # u where the inner interval's end moves to another face
        for fi in (lo[i], hi[i]):
            if abs(b[i]) < 1e-300 and abs(a[i]) > 1e-300:
                breaks.add((fi - mean[i]) / a[i])
            for j in range(i + 1, mean.size):
                for fj in (lo[j], hi[j]):
                    if abs(b[i]) > 1e-300 and abs(b[j]) > 1e-300:
                        den = a[i] / b[i] - a[j] / b[j]
                        if abs(den) > 1e-300:
                            breaks.add(((fi - mean[i]) / b[i] - (fj - mean[j]) / b[j]) / den)
    edges = [-9.0, *sorted(u for u in breaks if -9.0 < u < 9.0), 9.0]
    return float(
        sum(
            integrate.quad(inner, e0, e1, epsabs=1e-14, epsrel=1e-12, limit=400)[0]
            for e0, e1 in itertools.pairwise(edges)
        )
    )

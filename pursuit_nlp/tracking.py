"""Closed-loop search and tracking: measurement model, Bayes filter of beliefs, episodes.

Measurement model (the ``tracking:`` section of a scenario)
------------------------------------------------------------
At every step ``t >= 1``, after the pursuers have moved, pursuer ``j`` detects target
``i`` with probability ``f_j(||x_i - p_j||)`` (the sensing function of eq. 6 read as a
detection probability), independently over pursuers and targets.  A detection yields
a position measurement ``z = x_i + v``, ``v ~ N(0, R)``.  Simplifications, stated
plainly: no false alarms, target identities are known (no data association), every
detecting pursuer gets its own independent measurement, nothing is measured at
``t = 0`` (the initial target states are known anyway).

Belief: a point-mass filter on the planner's integration grid
-------------------------------------------------------------
Each target's belief is a vector of probability masses on the nodes of the planner's
own grid plus one *outside* bin (mass that has left Q).  Why this representation:

* the planner's weights are node masses already (eq. 13 on the grid), so a belief
  predicted forward *is* the coverage weight of that target; summed over targets
  (``aggregate``) it is the weight vector of the NLP, whose size does not depend on the
  number of targets -- closed loop re-uses the same NLP as open loop;
* missed detections multiply the belief by ``prod_j (1 - f_j(||q - p_j||))`` node by
  node -- the negative information that a Gaussian (Kalman) belief cannot hold, and
  that makes beliefs non-Gaussian and multi-modal;
* it is deterministic given the measurements (a particle filter is not), so campaigns
  are reproducible and cheap: one prediction is a small convolution.

Prediction uses the Gaussian transition kernel of eq. 1: the mass of node ``q`` moves
to the node masses of ``N(A q + B mu_w, B Sigma_w B^T)``, computed with
:func:`~pursuit_nlp.quadrature.gaussian_masses` (so singular noise is handled the same
way the planner's weights handle it).  With ``A = I`` on a midpoint grid the kernel is
the same stencil for every node and prediction is a convolution; otherwise a sparse
``K x K`` matrix is built once per distinct target dynamics.  The node masses of narrow
kernels carry small negative lobes (cubic deposit, as in :mod:`~pursuit_nlp.quadrature`);
they are kept, because they keep mass, mean and covariance exact, so with no
measurement the belief's moments follow Lemma 2.

Mass outside Q: mass the kernel carries out of Q goes to the outside bin and stays
there (absorbing: a target that leaves Q is not followed back in).  The outside bin is
not observed: a missed detection leaves it unchanged (likelihood 1) and a detection
gives it likelihood 0 (the measurement is explained by the mass in Q).  The belief's
mean and covariance are those of the mass in Q, renormalised.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal, sparse

from . import status as st
from .exceptions import SolverWarning
from .objective import CoverageObjective
from .planner import WindowProblem, _coast, _Repair, _shift, plan
from .quadrature import Quadrature, aggregate_weights, gaussian_masses, integration_grid
from .scenario import DEFAULT_MEASUREMENT_VAR, Grid, Region, Scenario, Target
from .sensing import sensing_function
from .targets import psd_sqrt, sample_target_trajectories

__all__ = [
    "Belief",
    "BeliefFilter",
    "Episode",
    "EpisodeRunner",
    "Measurements",
    "TransitionKernel",
    "episode_rng",
    "measurement_cov",
    "missed_detection_factor",
    "simulate_measurements",
]

#: Node masses below this (in absolute value) are dropped from a sparse kernel.
_SPARSE_TOL = 1e-15


def measurement_cov(scenario: Scenario) -> np.ndarray:
    """``R`` of the scenario's ``tracking`` section (default ``0.01 I``)."""
    if scenario.tracking is None:
        return DEFAULT_MEASUREMENT_VAR * np.eye(scenario.dim)
    return np.asarray(scenario.tracking.measurement_cov, dtype=float)


def missed_detection_factor(nodes: np.ndarray, positions: np.ndarray, lams: np.ndarray,
                            f0s: np.ndarray, pursuers: np.ndarray | None = None) -> np.ndarray:
    """``prod_j (1 - f_j(||q - p_j||))`` at every node: the likelihood of no detection.

    ``pursuers`` (optional, boolean ``(n,)``) restricts the product to some pursuers.
    """
    out = np.ones(nodes.shape[0])
    for j, p in enumerate(np.asarray(positions, dtype=float)):
        if pursuers is None or pursuers[j]:
            out *= 1.0 - sensing_function(np.sum((nodes - p) ** 2, axis=1), lams[j], f0s[j])
    return out


@dataclass
class Belief:
    """Beliefs of all targets: node masses ``(N, K)`` and the outside bins ``(N,)``."""

    masses: np.ndarray
    outside: np.ndarray

    def copy(self) -> Belief:
        return Belief(self.masses.copy(), self.outside.copy())


class TransitionKernel:
    """The one-step transition of one target's belief (eq. 1) on a grid.

    Parameters
    ----------
    target
        The target (its ``A``, ``B``, ``w_mean``, ``w_cov``).
    quad, region, grid
        The integration grid, the box Q and the grid's settings.
    """

    def __init__(self, target: Target, quad: Quadrature, region: Region, grid: Grid) -> None:
        A, B = np.asarray(target.A, dtype=float), np.asarray(target.B, dtype=float)
        self.quad = quad
        drift = B @ target.w_mean
        noise = B @ target.w_cov @ B.T
        noise = 0.5 * (noise + noise.T)
        m = quad.dim
        self.stencil: np.ndarray | None = None
        self.matrix: sparse.csr_matrix | None = None
        if np.array_equal(A, np.eye(m)) and grid.rule == "midpoint":
            h = quad.cell_width
            sd = np.sqrt(np.clip(np.diag(noise), 0.0, None))
            r = np.ceil((6.5 * sd + np.abs(drift)) / h).astype(int) + 2
            local = Region(-(r + 0.5) * h, (r + 0.5) * h)
            lgrid = Grid(tuple(int(k) for k in 2 * r + 1), "midpoint")
            lquad = integration_grid(local, lgrid)
            S = gaussian_masses(lquad, local, drift[None], noise[None])[0]
            self.stencil = S.reshape(lquad.shape)
            self.radius = r
        else:
            K = quad.size
            means = quad.nodes @ A.T + drift
            rows = []
            chunk = 256
            for k in range(0, K, chunk):
                blk = gaussian_masses(quad, region, means[k : k + chunk],
                                      np.broadcast_to(noise, (min(chunk, K - k), m, m)).copy())
                blk[np.abs(blk) < _SPARSE_TOL] = 0.0
                rows.append(sparse.csr_matrix(blk))
            self.matrix = sparse.vstack(rows).tocsr()   # (source, destination)

    def predict(self, masses: np.ndarray) -> np.ndarray:
        """Node masses one step on (mass leaving Q is dropped: the caller books it outside)."""
        if self.stencil is not None:
            grid = masses.reshape(self.quad.shape)
            full = signal.convolve(grid, self.stencil, mode="full")
            crop = tuple(slice(int(r), int(r) + n) for r, n in zip(self.radius, self.quad.shape, strict=True))
            return np.asarray(full[crop]).ravel()
        assert self.matrix is not None
        return np.asarray(self.matrix.T @ masses).ravel()


@dataclass
class Measurements:
    """What the fleet saw at one step: ``detected (N, n)`` bool, ``z (N, n, m)`` (NaN if none)."""

    detected: np.ndarray
    z: np.ndarray


class BeliefFilter:
    """Point-mass Bayes filter of every target's belief on the planner's grid.

    Parameters
    ----------
    scenario
        The scenario (targets, sensing, ``tracking.measurement_cov``).
    quad
        The integration grid (default: the scenario's).
    """

    def __init__(self, scenario: Scenario, quad: Quadrature | None = None) -> None:
        self.scenario = scenario
        self.quad = quad or integration_grid(scenario.region, scenario.grid)
        self.R = measurement_cov(scenario)
        self.R_inv = np.linalg.pinv(self.R)
        cache: dict[bytes, TransitionKernel] = {}
        self.kernels: list[TransitionKernel] = []
        for tg in scenario.targets:
            key = b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (tg.A, tg.B, tg.w_mean, tg.w_cov))
            if key not in cache:
                cache[key] = TransitionKernel(tg, self.quad, scenario.region, scenario.grid)
            self.kernels.append(cache[key])

    def initial(self) -> Belief:
        """The beliefs at ``t = 0``: each target's known ``x_0`` (a point mass, deposited on nodes)."""
        sc = self.scenario
        x0 = np.array([tg.x0 for tg in sc.targets], dtype=float)
        masses = gaussian_masses(self.quad, sc.region, x0, np.zeros((sc.n_targets, sc.dim, sc.dim)))
        return Belief(masses, 1.0 - masses.sum(axis=1))

    def _batch(self) -> None:
        """Spectra of the stencils, padded to one common size, for a batched FFT convolution."""
        conv = [i for i, k in enumerate(self.kernels) if k.stencil is not None]
        self._conv = np.array(conv, dtype=np.intp)
        if not conv:
            return
        shape = np.array(self.quad.shape)
        R = np.max([self.kernels[i].radius for i in conv], axis=0)
        self._R = R
        self._fshape = tuple(int(v) for v in shape + 2 * R)
        spectra = []
        for i in conv:
            k = self.kernels[i]
            assert k.stencil is not None
            box = np.zeros(tuple(int(v) for v in 2 * R + 1))
            box[tuple(slice(int(a - b), int(a + b) + 1) for a, b in zip(R, k.radius, strict=True))] = k.stencil
            spectra.append(np.fft.rfftn(box, self._fshape, axes=tuple(range(box.ndim))))
        self._spectra = np.stack(spectra)

    def predict(self, belief: Belief) -> Belief:
        """Chapman-Kolmogorov step with the targets' dynamics (eq. 1)."""
        if not hasattr(self, "_conv"):
            self._batch()
        new = np.empty_like(belief.masses)
        conv = self._conv
        if conv.size:
            axes = tuple(range(1, self.quad.dim + 1))
            grids = belief.masses[conv].reshape((conv.size, *self.quad.shape))
            full = np.fft.irfftn(np.fft.rfftn(grids, self._fshape, axes=axes) * self._spectra,
                                 self._fshape, axes=axes)
            crop = (slice(None), *(slice(int(r), int(r) + n) for r, n in zip(self._R, self.quad.shape, strict=True)))
            new[conv] = full[crop].reshape(conv.size, -1)
        for i, (k, b) in enumerate(zip(self.kernels, belief.masses, strict=True)):
            if k.stencil is None:
                new[i] = k.predict(b)
        lost = belief.masses.sum(axis=1) - new.sum(axis=1)
        return Belief(new, belief.outside + lost)

    def update(self, belief: Belief, positions: np.ndarray, meas: Measurements) -> Belief:
        """Bayes' rule with the detections *and* the missed detections of one step.

        The likelihood of target ``i`` at node ``q`` is
        ``prod_{j detects} f_j(q) N(z_ij; q, R) * prod_{j misses} (1 - f_j(q))``.
        """
        sc = self.scenario
        nodes = self.quad.nodes
        out = belief.copy()
        pos = np.asarray(positions, dtype=float)
        f = sensing_function(np.sum((nodes[None] - pos[:, None]) ** 2, axis=-1),
                             sc.lambdas[:, None], sc.f0s[:, None])                  # (n, K)
        for i in range(sc.n_targets):
            det = np.asarray(meas.detected[i], dtype=bool)
            miss = np.prod(1.0 - f[~det], axis=0)
            if not det.any():
                b = belief.masses[i] * miss
                Z = b.sum() + belief.outside[i]
                if Z > 0:
                    out.masses[i], out.outside[i] = b / Z, belief.outside[i] / Z
                continue
            logl = np.log(np.maximum(miss, 1e-300))
            for j in np.flatnonzero(det):
                logl += np.log(np.maximum(f[j], 1e-300))
                diff = nodes - meas.z[i, j]
                logl -= 0.5 * np.sum((diff @ self.R_inv) * diff, axis=1)
            b = belief.masses[i] * np.exp(logl - logl.max())
            Z = b.sum()
            if Z > 1e-300:
                out.masses[i], out.outside[i] = b / Z, 0.0
            else:  # the belief had no mass where the target was seen: restart from the measurements
                zs = meas.z[i, det]
                init = gaussian_masses(self.quad, sc.region, zs.mean(axis=0)[None], (self.R / det.sum())[None])[0]
                out.masses[i], out.outside[i] = init / max(init.sum(), 1e-300), 0.0
        return out

    def moments(self, belief: Belief) -> tuple[np.ndarray, np.ndarray]:
        """Means ``(N, m)`` and covariances ``(N, m, m)`` of the mass in Q (renormalised)."""
        nodes = self.quad.nodes
        tot = belief.masses.sum(axis=1)
        safe = np.where(np.abs(tot) > 1e-300, tot, 1.0)
        mean = belief.masses @ nodes / safe[:, None]
        diff = nodes[None] - mean[:, None]                                  # (N, K, m)
        cov = np.einsum("nk,nka,nkb->nab", belief.masses, diff, diff) / safe[:, None, None]
        return mean, cov

    def weights(self, belief: Belief) -> np.ndarray:
        """Coverage weights ``(K,)`` of one step from the beliefs (the scenario's ``aggregate``)."""
        return aggregate_weights(belief.masses, self.scenario.aggregate)


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of episode ``episode`` of a campaign seeded ``seed`` (independent streams)."""
    return np.random.default_rng([int(seed), int(episode)])


@dataclass
class _Noise:
    truth: np.ndarray     # (T+1, N, m)
    uniform: np.ndarray   # (T, N, n)
    normal: np.ndarray    # (T, N, n, m)


def _draw(scenario: Scenario, seed: int, episode: int) -> _Noise:
    """All the randomness of one episode, drawn up front: open and closed loop of the same
    episode see the same targets and the same sensor noise (common random numbers)."""
    rng = episode_rng(seed, episode)
    truth = sample_target_trajectories(scenario, 1, rng)[0]
    T, N, n, m = scenario.steps, scenario.n_targets, scenario.n_pursuers, scenario.dim
    return _Noise(truth, rng.random((T, N, n)), rng.standard_normal((T, N, n, m)))


def simulate_measurements(scenario: Scenario, truth: np.ndarray, positions: np.ndarray,
                          uniform: np.ndarray, normal: np.ndarray) -> Measurements:
    """Detections and measurements of one step from true positions ``(N, m)``.

    ``uniform (N, n)`` and ``normal (N, n, m)`` are the step's random draws: pursuer ``j``
    detects target ``i`` when ``uniform[i, j] < f_j(||x_i - p_j||)``.
    """
    d2 = np.sum((truth[:, None, :] - positions[None, :, :]) ** 2, axis=-1)       # (N, n)
    prob = sensing_function(d2, scenario.lambdas[None, :], scenario.f0s[None, :])
    detected = uniform < prob
    L = psd_sqrt(measurement_cov(scenario))
    z = truth[:, None, :] + normal[..., : L.shape[1]] @ L.T
    z[~detected] = np.nan
    return Measurements(detected, z)


@dataclass
class Episode:
    """One seeded episode (``t = 0..T``; per-step arrays cover ``t = 1..T``).

    Attributes
    ----------
    positions : (T+1, n, m) pursuer positions
    truth : (T+1, N, m) true target positions
    detected : (T, N) bool, at least one pursuer detected target ``i`` at step ``t``
    detections : (T, N) number of pursuers that detected it
    belief_mean : (T, N, m) posterior mean of each belief (mass in Q)
    belief_inside : (T, N) posterior mass in Q
    tracking_error : (T, N) ``||belief mean - true position||``
    """

    mode: str
    episode: int
    positions: np.ndarray
    truth: np.ndarray
    detected: np.ndarray
    detections: np.ndarray
    belief_mean: np.ndarray
    belief_inside: np.ndarray
    tracking_error: np.ndarray
    status: list[str] = field(default_factory=list)
    fallbacks: int = 0
    solve_s: float = 0.0
    wall_s: float = 0.0

    @property
    def detected_fraction(self) -> float:
        """Share of target-steps with at least one detection."""
        return float(self.detected.mean())

    @property
    def first_detection(self) -> np.ndarray:
        """Step of each target's first detection, ``(N,)`` (NaN when never detected)."""
        hit = self.detected.any(axis=0)
        first = np.argmax(self.detected, axis=0).astype(float) + 1.0
        return np.where(hit, first, np.nan)


class EpisodeRunner:
    """Runs episodes of one scenario; builds the filter and the NLP once, re-used across episodes.

    Parameters
    ----------
    scenario
        The scenario; its ``planner`` settings choose the closed loop's window
        (``greedy``: 1 step, ``receding``: ``horizon`` steps, ``full``: the remaining steps;
        the first step is applied, then the beliefs are updated and the window re-solved).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.objective = CoverageObjective(scenario)
        self.filter = BeliefFilter(scenario, self.objective.quad)
        self._problem: WindowProblem | None = None
        self._open_states: np.ndarray | None = None
        self._repair = _Repair(scenario)
        pl = scenario.planner
        self.window = {"greedy": 1, "receding": pl.horizon, "full": scenario.steps}[pl.strategy]

    @property
    def problem(self) -> WindowProblem:
        if self._problem is None:
            self._problem = WindowProblem(self.scenario, self.objective, self.window)
        return self._problem

    def open_loop_states(self) -> np.ndarray:
        """The open-loop plan from the prior densities (Lemma 2), as ``solve`` makes it."""
        if self._open_states is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SolverWarning)
                self._open_states = plan(self.scenario, self.objective, self.objective.weights()).states
        return self._open_states

    def run(self, episode: int, mode: str = "closed", seed: int | None = None) -> Episode:
        """Run episode ``episode`` in ``mode`` ``open`` or ``closed`` (seeded by ``seed``,
        default the scenario's)."""
        if mode not in ("open", "closed"):
            raise ValueError(f"mode: must be open or closed, not {mode!r}")
        t_start = time.perf_counter()
        sc = self.scenario
        seed = sc.seed if seed is None else seed
        noise = _draw(sc, seed, episode)
        T, N, n, m = sc.steps, sc.n_targets, sc.n_pursuers, sc.dim
        dyn = sc.dynamics
        C = dyn.C
        flt = self.filter
        belief = flt.initial()
        states = np.empty((T + 1, n, dyn.state_dim))
        states[0] = sc.initial_states
        open_states = self.open_loop_states() if mode == "open" else None
        detected = np.zeros((T, N), dtype=bool)
        count = np.zeros((T, N), dtype=int)
        means = np.empty((T, N, m))
        inside = np.empty((T, N))
        statuses: list[str] = []
        fallbacks = 0
        solve_s = 0.0
        L = self.window
        s_guess: np.ndarray | None = None
        u_guess: np.ndarray | None = None
        for t in range(T):
            prior = flt.predict(belief)
            if open_states is not None:
                states[t + 1] = open_states[t + 1]
            else:
                active = min(L, T - t)
                W = np.zeros((L, flt.quad.size))
                b = prior
                for k in range(active):
                    W[k] = flt.weights(b)
                    if k + 1 < active:
                        b = flt.predict(b)
                s_new, rec_status, name, dt, sol = self._step(states[t], W, active, s_guess, u_guess)
                solve_s += dt
                statuses.append(rec_status)
                fallbacks += name is not None
                states[t + 1] = s_new
                s_guess, u_guess = _shift(sol.states, sol.inputs, dyn.A, dyn.B)
            pos = states[t + 1] @ C.T
            meas = simulate_measurements(sc, noise.truth[t + 1], pos, noise.uniform[t], noise.normal[t])
            belief = flt.update(prior, pos, meas)
            detected[t] = meas.detected.any(axis=1)
            count[t] = meas.detected.sum(axis=1)
            mu, _ = flt.moments(belief)
            means[t] = mu
            inside[t] = belief.masses.sum(axis=1)
        positions = states @ C.T
        err = np.linalg.norm(means - noise.truth[1:], axis=-1)
        return Episode(mode, episode, positions, noise.truth, detected, count, means, inside, err,
                       statuses, fallbacks, solve_s, time.perf_counter() - t_start)

    def _step(self, s_prev: np.ndarray, W: np.ndarray, active: int,
              s_guess: np.ndarray | None, u_guess: np.ndarray | None) -> tuple[Any, ...]:
        """One window solve with the planner's fallbacks; returns the applied state and records."""
        sc = self.scenario
        dyn = sc.dynamics
        prob = self.problem
        if s_guess is None or u_guess is None:
            s_guess, u_guess = _coast(sc, s_prev, self.window)
        sol = prob.solve(s_prev, W, active, prob.pack(s_guess, u_guess))
        dt = sol.record.solve_s
        if sol.record.status not in st.CONVERGED:
            retry = prob.solve(s_prev, W, active, prob.pack(*_coast(sc, s_prev, self.window)))
            dt += retry.record.solve_s
            if retry.record.status in st.CONVERGED:
                sol = retry
        good = sol.record.status in st.CONVERGED
        if good and self._repair.feasible(s_prev, sol.states[0], sol.inputs[0]):
            name, u_new = None, sol.inputs[0]
        else:
            cands = [("iterate", sol.states[0], sol.inputs[0])]
            if s_guess is not None:
                cands.append(("previous_plan", s_guess[0], u_guess[0]))
            name, _, u_new = self._repair.step(s_prev, cands, sol.states[0] @ dyn.C.T)
        u_new = np.clip(u_new, dyn.u_lower, dyn.u_upper)
        s_new = s_prev @ dyn.A.T + u_new @ dyn.B.T
        return s_new, sol.record.status, name, dt, sol

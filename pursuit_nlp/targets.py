"""Target motion: the forward stochastic reach density (Lemma 2) and realised trajectories.

Each target follows eq. 1, ``x_{t+1} = A x_t + B w_t`` with ``w_t ~ N(mu_w, Sigma_w)``
i.i.d. and a known ``x_0``.  Its position at step ``t`` is Gaussian (eqs. 14-16):

.. math::

    \\mu_t = A^t x_0 + \\mathcal{C}_t (\\mathbf{1}_t \\otimes \\mu_w), \\qquad
    \\Sigma_t = \\mathcal{C}_t (I_t \\otimes \\Sigma_w) \\mathcal{C}_t^\\top,
    \\qquad \\mathcal{C}_t = [B, AB, \\dots, A^{t-1}B].

:func:`reach_moments` evaluates the equivalent recursion
``mu_{t+1} = A mu_t + B mu_w``, ``Sigma_{t+1} = A Sigma_t A^T + B Sigma_w B^T``;
:func:`lemma2_moments` writes the closed form out, as a reference.
``Sigma_t`` may be singular; that is valid.

A prior heat map's targets (``targets.maps``) are realised here too
(:func:`sample_map_trajectories`); their densities on the grid are
:mod:`pursuit_nlp.heat_maps`'.
"""

from __future__ import annotations

import numpy as np

from .exceptions import ScenarioError
from .scenario import PriorMap, Scenario, Target

__all__ = [
    "all_target_moments",
    "lemma2_moments",
    "map_target_counts",
    "psd_sqrt",
    "reach_moments",
    "sample_map_trajectories",
    "sample_target_trajectories",
    "target_moments",
]


def _recursion(
    A: np.ndarray, drift: np.ndarray, noise: np.ndarray, x0: np.ndarray, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """``mu_{t+1} = A mu_t + drift``, ``Sigma_{t+1} = A Sigma_t A^T + noise`` for a batch of
    targets: ``A``, ``noise`` ``(N, m, m)``, ``drift``, ``x0`` ``(N, m)`` -> ``(steps + 1, N, m)``
    and ``(steps + 1, N, m, m)``."""
    N, m = drift.shape
    means = np.empty((steps + 1, N, m))
    covs = np.empty((steps + 1, N, m, m))
    means[0] = x0
    covs[0] = 0.0
    At = A.transpose(0, 2, 1)
    for t in range(steps):
        means[t + 1] = np.einsum("nij,nj->ni", A, means[t]) + drift
        c = A @ covs[t] @ At + noise
        covs[t + 1] = 0.5 * (c + c.transpose(0, 2, 1))
    return means, covs


def reach_moments(target: Target, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Means and covariances of one target at ``t = 0 .. steps`` (Lemma 2, by recursion).

    Returns
    -------
    means : ndarray, shape (steps + 1, m)
    covs : ndarray, shape (steps + 1, m, m)
    """
    means, covs = _recursion(
        target.A[None],
        (target.B @ target.w_mean)[None],
        (target.B @ target.w_cov @ target.B.T)[None],
        target.x0[None],
        steps,
    )
    return means[:, 0], covs[:, 0]


def lemma2_moments(target: Target, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance at step ``t`` by the closed form of eqs. 15-16 (the reference)."""
    A, B = target.A, target.B
    if t == 0:
        return target.x0.copy(), np.zeros((A.shape[0], A.shape[0]))
    Ct = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(t)])
    mean = np.linalg.matrix_power(A, t) @ target.x0 + Ct @ np.kron(np.ones(t), target.w_mean)
    cov = Ct @ np.kron(np.eye(t), target.w_cov) @ Ct.T
    return mean, cov


def all_target_moments(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Moments of every target at every step: shapes ``(T+1, N, m)`` and ``(T+1, N, m, m)``
    (``N`` may be 0: a scenario of prior maps only)."""
    tgts = scenario.targets
    if not tgts:
        T1, m = scenario.steps + 1, scenario.dim
        return np.zeros((T1, 0, m)), np.zeros((T1, 0, m, m))
    return _recursion(
        np.stack([tg.A for tg in tgts]),
        np.stack([tg.B @ tg.w_mean for tg in tgts]),
        np.stack([tg.B @ tg.w_cov @ tg.B.T for tg in tgts]),
        np.stack([tg.x0 for tg in tgts]),
        scenario.steps,
    )


def target_moments(scenario: Scenario, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Means ``(N, m)`` and covariances ``(N, m, m)`` of the targets at step ``t >= 0``.

    Raises
    ------
    ValueError
        If ``t`` is negative or not an integer.
    """
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 0:
        raise ValueError(f"t: must be an integer >= 0, not {t!r}")
    pairs = [reach_moments(tg, int(t)) for tg in scenario.targets]
    if not pairs:
        return np.zeros((0, scenario.dim)), np.zeros((0, scenario.dim, scenario.dim))
    return np.stack([mu[-1] for mu, _ in pairs]), np.stack([cv[-1] for _, cv in pairs])


def psd_sqrt(cov: np.ndarray) -> np.ndarray:
    """A square root ``L`` with ``L L^T = cov`` for a symmetric PSD matrix (singular allowed)."""
    s, V = np.linalg.eigh(cov)
    return V * np.sqrt(np.clip(s, 0.0, None))


def sample_target_trajectories(
    scenario: Scenario, runs: int, rng: np.random.Generator | int | None = None
) -> np.ndarray:
    """Realised target trajectories, simulated from eq. 1.

    Parameters
    ----------
    scenario
        The scenario whose targets move.
    runs
        Number of independent realisations.
    rng
        A generator or a seed (default: the scenario's seed).

    Returns
    -------
    ndarray, shape (runs, T + 1, N, m)
        ``N`` is :attr:`~pursuit_nlp.scenario.Scenario.n_tracked`: the Gaussian targets,
        then each map's ``expected`` targets (:func:`sample_map_trajectories`), whose draws
        come after the Gaussian targets' (a scenario without maps draws as it always has).

    Raises
    ------
    ScenarioError
        If a map's ``expected`` is not a whole number (:func:`map_target_counts`).
    """
    gen = (
        rng
        if isinstance(rng, np.random.Generator)
        else np.random.default_rng(scenario.seed if rng is None else rng)
    )
    T, m = scenario.steps, scenario.dim
    counts = map_target_counts(scenario)
    out = np.empty((runs, T + 1, scenario.n_targets + sum(counts), m))
    for i, tg in enumerate(scenario.targets):
        L = psd_sqrt(tg.w_cov)
        z = gen.standard_normal((runs, T, L.shape[1]))
        w = tg.w_mean + z @ L.T  # (runs, T, p)
        bw = w @ tg.B.T  # (runs, T, m)
        x = np.broadcast_to(tg.x0, (runs, m)).copy()
        out[:, 0, i] = x
        for t in range(T):
            x = x @ tg.A.T + bw[:, t]
            out[:, t + 1, i] = x
    first = scenario.n_targets
    for prior, count in zip(scenario.maps, counts, strict=True):
        out[:, :, first : first + count] = sample_map_trajectories(prior, runs, count, T, gen)
        first += count
    return out


def map_target_counts(scenario: Scenario) -> tuple[int, ...]:
    """How many targets each map stands for in a simulated episode: its ``expected``.

    Raises
    ------
    ScenarioError
        For ``targets.maps[j].expected`` when it is not a whole number (a planning run
        takes any positive number; an episode draws that many targets).
    """
    counts = []
    for j, prior in enumerate(scenario.maps):
        n = round(prior.expected)
        if abs(prior.expected - n) > 1e-9 * max(1.0, prior.expected):
            raise ScenarioError(
                f"targets.maps[{j}].expected",
                f"a simulated episode draws this many targets from the map, so it must be a "
                f"whole number, not {prior.expected:g}",
            )
        counts.append(int(n))
    return tuple(counts)


def sample_map_trajectories(
    prior: PriorMap, runs: int, count: int, steps: int, rng: np.random.Generator
) -> np.ndarray:
    """Trajectories of ``count`` targets of one map, ``(runs, steps + 1, count, m)``: starts
    drawn from the map (a pixel by its mass, a point uniformly within it), then eq. 1 with
    ``A = I``, ``B = I``, ``w ~ N(0, diffusion_cov)``."""
    m = prior.region.dim
    pixel = rng.choice(prior.masses.size, size=runs * count, p=prior.masses.ravel())
    # unravelled flat: NumPy 2.4 unravels a 2-D array of more than 8192 indices wrongly
    index = np.stack(np.unravel_index(pixel, prior.masses.shape), axis=-1).reshape(runs, count, m)
    start = prior.region.lower + (index + rng.random((runs, count, m))) * prior.pixel_width
    L = psd_sqrt(prior.diffusion_cov)
    steps_w = rng.standard_normal((runs, steps, count, m)) @ L.T
    out = np.empty((runs, steps + 1, count, m))
    out[:, 0] = start
    out[:, 1:] = start[:, None] + np.cumsum(steps_w, axis=1)
    return out

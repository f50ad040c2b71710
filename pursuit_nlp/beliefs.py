"""Beliefs of closed-loop tracking: the measurement model and a point-mass Bayes filter.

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
:func:`~pursuit_nlp.masses.gaussian_masses` (so singular noise is handled the same way
the planner's weights handle it).  With ``A = I`` on a midpoint grid the kernel is the
same stencil for every node and prediction is a convolution (by FFT); otherwise a sparse
``K x K`` matrix is built once per distinct target dynamics
(:class:`~pursuit_nlp.transition.TransitionKernel`).

Mass outside Q: mass the kernel carries out of Q goes to the outside bin and stays
there (absorbing: a target that leaves Q is not followed back in), with the predicted
masses below :data:`NOISE_FLOOR` of the belief (the FFT's round-off is about 1e-17 of
it).  The outside bin is not observed: a missed detection leaves it unchanged
(likelihood 1) and a detection gives it likelihood 0 (the measurement is explained by
the mass in Q).  The belief's mean and covariance are those of the mass in Q,
renormalised; a belief with no mass left in Q has neither (NaN), and its tracking error
is not counted.

Beliefs are distributions at every step (:meth:`BeliefFilter.check`): masses >= 0 (the
node masses are nonnegative by construction, and products, sums and normalisations keep
them so), the mass in Q plus the outside bin equal to 1, and the mean of the mass in Q
inside Q (a convex combination of nodes).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .exceptions import InvariantError
from .heat_maps import diffusion_target, map_node_masses
from .masses import gaussian_masses
from .quadrature import Quadrature, integration_grid
from .scenario import Scenario
from .sensing import miss_probability, sensing_function, sensing_on_grid
from .targets import map_target_counts, psd_sqrt
from .transition import TransitionKernel, convolve_stencils, stencil_spectra
from .values import fingerprint
from .weights import aggregate_weights
from .zones import blind_nodes

__all__ = [
    "NOISE_FLOOR",
    "Belief",
    "BeliefFilter",
    "Measurements",
    "TransitionKernel",
    "missed_detection_factor",
    "simulate_measurements",
]


def missed_detection_factor(
    nodes: np.ndarray,
    positions: np.ndarray,
    lams: np.ndarray,
    f0s: np.ndarray,
    pursuers: np.ndarray | None = None,
) -> np.ndarray:
    """``prod_j (1 - f_j(||q - p_j||))`` at every node: the likelihood of no detection.

    ``pursuers`` (optional, boolean ``(n,)``) restricts the product to some pursuers.
    """
    pos = np.asarray(positions, dtype=float)
    probs = [
        sensing_function(np.sum((nodes - p) ** 2, axis=1), lams[j], f0s[j])
        for j, p in enumerate(pos)
        if pursuers is None or pursuers[j]
    ]
    return np.ones(nodes.shape[0]) * miss_probability(probs)


@dataclass
class Belief:
    """Beliefs of all targets: node masses ``(N, K)`` and the outside bins ``(N,)``."""

    masses: np.ndarray
    outside: np.ndarray

    def copy(self) -> Belief:
        return Belief(self.masses.copy(), self.outside.copy())


@dataclass
class Measurements:
    """What the fleet saw at one step: ``detected (N, n)`` bool, ``z (N, n, m)`` (NaN if none)."""

    detected: np.ndarray
    z: np.ndarray


#: Predicted node masses below this share of their belief's mass are set to 0: the FFT's
#: round-off is about 1e-17 of it (see :meth:`BeliefFilter.predict`).
NOISE_FLOOR = 1e-14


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
        self.R = scenario.measurement_cov
        self.R_inv = np.linalg.pinv(self.R)
        self._hidden = blind_nodes(scenario.region, self.quad.nodes)
        nodes = self.quad.nodes  # their (q q^T, q), the detections' quadratics' features
        squares = np.einsum("ka,kb->kab", nodes, nodes).reshape(nodes.shape[0], -1)
        self._features = np.concatenate([squares, nodes], axis=1).T
        self._initial: Belief | None = None
        cache: dict[str, TransitionKernel] = {}
        self.kernels: list[TransitionKernel] = []
        # the Gaussian targets, then each map's targets (sample_target_trajectories' order)
        moving = list(scenario.targets)
        for prior, count in zip(scenario.maps, map_target_counts(scenario), strict=True):
            moving += [diffusion_target(prior)] * count
        for tg in moving:
            key = fingerprint(tg.A, tg.B, tg.w_mean, tg.w_cov)  # the kernel does not depend on x0
            if key not in cache:
                cache[key] = TransitionKernel(tg, self.quad, scenario.region, scenario.grid)
            self.kernels.append(cache[key])

    def initial(self) -> Belief:
        """The beliefs at ``t = 0``: each target's known ``x_0`` (a point mass, deposited on
        nodes), and for each target of a prior map, the map's node masses.  The same for
        every episode: made once, a copy returned each time."""
        if self._initial is None:
            self._initial = self._first_beliefs()
        return self._initial.copy()

    def _first_beliefs(self) -> Belief:
        sc = self.scenario
        x0 = np.array([tg.x0 for tg in sc.targets], dtype=float).reshape(-1, sc.dim)
        masses = gaussian_masses(self.quad, sc.region, x0, np.zeros((sc.n_targets, sc.dim, sc.dim)))
        rows = [masses]
        for prior, count in zip(sc.maps, map_target_counts(sc), strict=True):
            m = map_node_masses(prior, self.quad, sc.region, sc.grid)
            rows.append(np.broadcast_to(m, (count, m.size)))
        masses = np.concatenate(rows) if sc.maps else masses
        return Belief(masses, np.maximum(1.0 - masses.sum(axis=1), 0.0))

    def _batch(self) -> None:
        """Spectra of the stencils, padded to one common size, for a batched FFT convolution."""
        conv = [i for i, k in enumerate(self.kernels) if k.stencil is not None]
        self._conv = np.array(conv, dtype=np.intp)
        if conv:
            self._R = np.max([self.kernels[i].radius for i in conv], axis=0)
            self._spectra, self._fshape = stencil_spectra([self.kernels[i] for i in conv], self._R)

    def predict(self, belief: Belief) -> Belief:
        """Chapman-Kolmogorov step with the targets' dynamics (eq. 1)."""
        if not hasattr(self, "_conv"):
            self._batch()
        conv = self._conv
        if conv.size and conv.size == len(self.kernels):  # (all stencils: no gather, no scatter)
            new = convolve_stencils(
                belief.masses, self.quad.shape, self._spectra, self._fshape, self._R
            )
        else:
            new = np.empty_like(belief.masses)
            if conv.size:
                new[conv] = convolve_stencils(
                    belief.masses[conv], self.quad.shape, self._spectra, self._fshape, self._R
                )
        for i, (k, b) in enumerate(zip(self.kernels, belief.masses, strict=True)):
            if k.stencil is None:
                new[i] = k.predict(b)
        # The FFT leaves round-off of about 1e-17 of a belief's mass at every node, of
        # either sign, where the true masses are far smaller: a detection that no real mass
        # of the prior explains would then be explained by that noise (a posterior decided
        # by round-off, where the matrix kernel, exact there, restarts the track).  So
        # masses below NOISE_FLOOR of the belief's mass are not kept (booked outside with
        # what the kernel carries out of Q; at most NOISE_FLOOR of it per node).
        before = belief.masses.sum(axis=1)
        new[new < NOISE_FLOOR * before[:, None]] = 0.0
        lost = before - new.sum(axis=1)
        return Belief(new, np.maximum(belief.outside + lost, 0.0))

    def update(self, belief: Belief, positions: np.ndarray, meas: Measurements) -> Belief:
        """Bayes' rule with the detections *and* the missed detections of one step.

        The likelihood of target ``i`` at node ``q`` is
        ``prod_{j detects} f_j(q) N(z_ij; q, R) * prod_{j misses} (1 - f_j(q))``; of its
        outside bin, 1 when nobody saw it and 0 when somebody did.

        In logs, the misses add ``log(1 - f_j(q))`` and each detection
        ``log f0_j - lambda_j |q - p_j|^2`` and its measurement's Gaussian: the detections
        of a target sum to one quadratic ``-(q^T M q - 2 q^T v)`` (the constants drop in
        the normalisation, as its outside bin has likelihood 0), so the log-likelihoods of
        all targets are two matrix products: of their misses with the nodes'
        ``log(1 - f_j)``, and of their quadratics with the nodes' ``(q q^T, q)``.
        """
        sc = self.scenario
        pos = np.asarray(positions, dtype=float)
        D = np.asarray(meas.detected, dtype=bool)  # (N, n)
        seen = D.any(axis=1)
        f = sensing_on_grid(self.quad.axes, pos[None], sc.lambdas, sc.f0s)[0]  # (n, K)
        k, lams = D.sum(axis=1), D @ sc.lambdas
        M = 0.5 * k[:, None, None] * self.R_inv + lams[:, None, None] * np.eye(sc.dim)
        v = 0.5 * np.where(D[..., None], meas.z, 0.0).sum(axis=1) @ self.R_inv + D @ (
            sc.lambdas[:, None] * pos
        )
        quadratic = np.concatenate([-M.reshape(M.shape[0], sc.dim**2), 2.0 * v], axis=1)
        logl = (~D) @ np.log(np.maximum(1.0 - f, 1e-300)) + quadratic @ self._features
        # relative to the largest likelihood: a node's, or the outside bin's for a target
        # nobody saw that has mass there (1: log 0, no node's is larger)
        top = logl.max(axis=1)
        logl -= np.where(~seen & (belief.outside > 0.0), 0.0, top)[:, None]
        # NumPy's exp takes a slow path below about -708 (results under 1e-307, nothing
        # beside the maximum's 1): those nodes get 0 instead, at a tenth of the time
        far = logl < -700.0
        np.maximum(logl, -700.0, out=logl)
        b = np.exp(logl, out=logl)
        b[far] = 0.0
        b *= belief.masses
        outside = np.where(seen, 0.0, belief.outside)
        total = b.sum(axis=1) + outside
        kept = total > np.where(seen, 1e-300, 0.0)
        total[~kept] = 1.0  # (those rows are replaced below)
        b /= total[:, None]
        out = Belief(b, outside / total)
        # nobody saw it and nothing is left where they did not look: as it was
        lost = ~kept & ~seen
        out.masses[lost], out.outside[lost] = belief.masses[lost], belief.outside[lost]
        for i in np.flatnonzero(~kept & seen):  # no mass where it was seen: restart from there
            z = meas.z[i, D[i]]
            init = gaussian_masses(
                self.quad, sc.region, z.mean(axis=0)[None], (self.R / k[i])[None]
            )
            # N(mean z, R / detections), its mass beyond Q (z may lie outside) booked there
            out.masses[i], out.outside[i] = init[0], max(1.0 - init[0].sum(), 0.0)
        return out

    def means(self, belief: Belief) -> np.ndarray:
        """Means ``(N, m)`` of the mass in Q (renormalised; NaN for a belief with none)."""
        tot = belief.masses.sum(axis=1)
        return belief.masses @ self.quad.nodes / np.where(tot > 0.0, tot, np.nan)[:, None]

    def moments(self, belief: Belief) -> tuple[np.ndarray, np.ndarray]:
        """Means ``(N, m)`` and covariances ``(N, m, m)`` of the mass in Q (renormalised;
        NaN for a belief with no mass in Q)."""
        nodes = self.quad.nodes
        tot = belief.masses.sum(axis=1)
        mean = self.means(belief)
        diff = nodes[None] - np.nan_to_num(mean)[:, None]  # (N, K, m)
        cov = np.einsum("nk,nka,nkb->nab", belief.masses, diff, diff)
        return mean, cov / np.where(tot > 0.0, tot, np.nan)[:, None, None]

    def check(self, belief: Belief, mean: np.ndarray, tol: float = 1e-12) -> None:
        """Raise :class:`~pursuit_nlp.exceptions.InvariantError` unless every belief is a
        distribution: masses >= 0, mass in Q plus outside equal to 1 (to ``tol``), and the
        ``mean`` of the mass in Q (from :meth:`means`) inside Q, or NaN when there is none."""
        region = self.scenario.region
        if belief.masses.min(initial=0.0) < 0.0 or belief.outside.min(initial=0.0) < 0.0:
            negative = (np.min(belief.masses, axis=1) < 0.0) | (belief.outside < 0.0)
            i = int(np.argmax(negative))
            low = min(belief.masses[i].min(), belief.outside[i])
            raise InvariantError(f"target {i}: a negative belief mass ({low:.3g})")
        mass = belief.masses.sum(axis=1)
        total = mass + belief.outside
        off = ~(np.abs(total - 1.0) <= tol)  # (a NaN mass is off too)
        if off.any():
            i = int(np.argmax(off))
            raise InvariantError(f"target {i}: the belief sums to {total[i]!r}, not 1")
        within = np.all((mean >= region.lower) & (mean <= region.upper), axis=1)
        astray = np.where(mass > 0.0, ~within, ~np.all(np.isnan(mean), axis=1))
        if astray.any():
            i = int(np.argmax(astray))
            raise InvariantError(f"target {i}: the belief mean {mean[i]} is not inside Q")

    def weights(self, belief: Belief) -> np.ndarray:
        """Coverage weights ``(K,)`` of one step from the beliefs (the scenario's ``aggregate``;
        zero inside the keep-out zones that block the view, as in
        :func:`~pursuit_nlp.weights.coverage_weights`)."""
        weights = aggregate_weights(belief.masses, self.scenario.aggregate)
        if self._hidden is not None:
            weights[self._hidden] = 0.0
        return weights


@functools.lru_cache(maxsize=8)
def _measurement_sqrt(cov: bytes, m: int) -> np.ndarray:
    """``R^(1/2)`` of a measurement covariance (by its bytes: one per scenario, not per step)."""
    return psd_sqrt(np.frombuffer(cov).reshape(m, m))


def simulate_measurements(
    scenario: Scenario,
    truth: np.ndarray,
    positions: np.ndarray,
    uniform: np.ndarray,
    normal: np.ndarray,
) -> Measurements:
    """Detections and measurements of one step from true positions ``(N, m)``.

    ``uniform (N, n)`` and ``normal (N, n, m)`` are the step's random draws: pursuer ``j``
    detects target ``i`` when ``uniform[i, j] < f_j(||x_i - p_j||)``.
    """
    d2 = np.sum((truth[:, None, :] - positions[None, :, :]) ** 2, axis=-1)  # (N, n)
    prob = sensing_function(d2, scenario.lambdas[None, :], scenario.f0s[None, :])
    detected = uniform < prob
    L = _measurement_sqrt(scenario.measurement_cov.tobytes(), scenario.dim)
    z = truth[:, None, :] + normal[..., : L.shape[1]] @ L.T
    z[~detected] = np.nan
    return Measurements(detected, z)

"""Seeded tracking episodes: the fleet in the open loop (the paper's plan) or the closed loop.

Closed loop: plan -> move -> detect -> update beliefs -> plan again.  Each step's window
is solved on the weights of the beliefs predicted over it (:mod:`pursuit_nlp.beliefs`)
and advanced by the same :class:`~pursuit_nlp.stepping.Stepper` as the open loop, so the
two loops differ only in where their weights come from.  Open loop: the plan of
:func:`~pursuit_nlp.planner.plan` from the priors (Lemma 2), flown as it is, with the
same beliefs kept alongside for the metrics.

Episode ``e`` of a campaign seeded ``s`` draws all its randomness from
:func:`episode_rng` ``(s, e)``, up front: the open and the closed loop of one episode see
the same targets and the same sensor noise (common random numbers).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .beliefs import Belief, BeliefFilter, simulate_measurements
from .exceptions import SolverWarning
from .objective import CoverageObjective
from .planner import greedy_guess, plan, stepper
from .scenario import Scenario
from .stepping import Stepper
from .targets import sample_target_trajectories

__all__ = ["Episode", "EpisodeRunner", "episode_rng"]


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of episode ``episode`` of a campaign seeded ``seed`` (independent streams)."""
    return np.random.default_rng([int(seed), int(episode)])


@dataclass
class _Noise:
    truth: np.ndarray  # (T+1, N, m)
    uniform: np.ndarray  # (T, N, n)
    normal: np.ndarray  # (T, N, n, m)


def _draw(scenario: Scenario, seed: int, episode: int) -> _Noise:
    """All the randomness of one episode, drawn up front."""
    rng = episode_rng(seed, episode)
    truth = sample_target_trajectories(scenario, 1, rng)[0]
    T, N, n, m = scenario.steps, scenario.n_tracked, scenario.n_pursuers, scenario.dim
    return _Noise(truth, rng.random((T, N, n)), rng.standard_normal((T, N, n, m)))


@dataclass
class Episode:
    """One seeded episode (``t = 0..T``; per-step arrays cover ``t = 1..T``).

    Attributes
    ----------
    positions : (T+1, n, m) pursuer positions
    truth : (T+1, N, m) true target positions
    detected : (T, N) bool, at least one pursuer detected target ``i`` at step ``t``
    detections : (T, N) number of pursuers that detected it
    belief_mean : (T, N, m) posterior mean of each belief (mass in Q; NaN when it has none)
    belief_inside : (T, N) posterior mass in Q
    tracking_error : (T, N) ``||belief mean - true position||`` (NaN with the mean)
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
        (:meth:`~pursuit_nlp.scenario.Planner.window`: ``greedy`` 1 step, ``receding``
        ``horizon`` steps, ``full`` every step), of which the first step is applied, the
        beliefs updated and the window solved again.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.objective = CoverageObjective(scenario)
        self.filter = BeliefFilter(scenario, self.objective.quad)
        self.window = scenario.planner.window(scenario.steps)
        self._stepper: Stepper | None = None
        self._open_states: np.ndarray | None = None

    @property
    def stepper(self) -> Stepper:
        """The closed loop's step-advance (its NLP built on first use)."""
        if self._stepper is None:
            sc = self.scenario
            self._stepper = stepper(sc, sc.planner, self.objective, self.window)
        return self._stepper

    def open_loop_states(self) -> np.ndarray:
        """The open-loop plan from the prior densities (Lemma 2), as ``solve`` makes it."""
        if self._open_states is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SolverWarning)
                self._open_states = plan(
                    self.scenario, self.objective, self.objective.weights()
                ).states
        return self._open_states

    def prepare(self, mode: str) -> None:
        """Make now what episodes of ``mode`` make on first use: the closed loop's NLP, or
        the open loop's plan (so that processes forked from this one start with it)."""
        if mode == "closed":
            self.stepper  # noqa: B018 - the property builds the NLP
        else:
            self.open_loop_states()

    def _window_weights(self, prior: Belief, active: int) -> np.ndarray:
        """Weights ``(L, K)`` of the window: the beliefs predicted over its live steps."""
        W = np.zeros((self.window, self.filter.quad.size))
        b = prior
        for k in range(active):
            W[k] = self.filter.weights(b)
            if k + 1 < active:
                b = self.filter.predict(b)
        return W

    def run(self, episode: int, mode: str = "closed", seed: int | None = None) -> Episode:
        """Run episode ``episode`` in ``mode`` ``open`` or ``closed`` (seeded by ``seed``,
        default the scenario's)."""
        if mode not in ("open", "closed"):
            raise ValueError(f"mode: must be open or closed, not {mode!r}")
        t_start = time.perf_counter()
        sc = self.scenario
        noise = _draw(sc, sc.seed if seed is None else seed, episode)
        T, N, m = sc.steps, sc.n_tracked, sc.dim
        flt = self.filter
        belief = flt.initial()
        states = np.empty((T + 1, sc.n_pursuers, sc.dynamics.state_dim))
        states[0] = sc.initial_states
        open_states = self.open_loop_states() if mode == "open" else None
        detected, count = np.zeros((T, N), dtype=bool), np.zeros((T, N), dtype=int)
        means, inside = np.empty((T, N, m)), np.empty((T, N))
        statuses: list[str] = []
        fallbacks = 0
        solve_s = 0.0 if open_states is not None else -self.stepper.solve_s
        for t in range(T):
            prior = flt.predict(belief)
            if open_states is not None:
                states[t + 1] = open_states[t + 1]
            else:
                active = min(self.window, T - t)
                W = self._window_weights(prior, active)
                if t == 0:
                    self._start(states[0], W)
                (step,) = self.stepper.advance(states[t], W, active, step=t)
                statuses.append(step.record.status)
                fallbacks += step.record.fallback is not None
                states[t + 1] = step.state
            pos = sc.dynamics.position(states[t + 1])
            meas = simulate_measurements(
                sc, noise.truth[t + 1], pos, noise.uniform[t], noise.normal[t]
            )
            belief = flt.update(prior, pos, meas)
            detected[t] = meas.detected.any(axis=1)
            count[t] = meas.detected.sum(axis=1)
            means[t] = flt.means(belief)
            flt.check(belief, means[t])  # a broken belief is a bug, never an episode to keep
            inside[t] = belief.masses.sum(axis=1)
        if open_states is None:
            solve_s += self.stepper.solve_s
        err = np.linalg.norm(means - noise.truth[1:], axis=-1)
        return Episode(
            mode,
            episode,
            sc.dynamics.position(states),
            noise.truth,
            detected,
            count,
            means,
            inside,
            err,
            statuses,
            fallbacks,
            solve_s,
            time.perf_counter() - t_start,
        )

    def _start(self, s0: np.ndarray, W: np.ndarray) -> None:
        """Begin the closed loop: a window of several steps starts from the greedy plan over
        its steps, as in the open loop."""
        guess = None
        if self.window > 1:
            weights = np.concatenate([np.zeros((1, W.shape[1])), W])
            warm = greedy_guess(
                self.scenario,
                self.objective,
                s0,
                weights,
                self.window,
                self.scenario.planner.max_iter,
            )
            guess = (warm.states[1:].copy(), warm.inputs.copy())
        self.stepper.start(guess)

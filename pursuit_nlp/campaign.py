"""Monte Carlo campaigns of seeded tracking episodes: local processes or a Dask cluster.

Episode ``e`` of a campaign seeded ``s`` draws all its randomness (target motion, the
detection draws, the measurement noise) from :func:`~pursuit_nlp.episodes.episode_rng`
``(s, e)``, so an episode's outcome depends on ``(scenario, mode, s, e)`` only: the same
seeds give the same metrics on one worker, on many, or on a cluster; and the open and
closed loop of one episode see the same targets (a paired comparison).

Episodes run in-process (``workers=1``), on a pool of local worker processes (each
builds its own filter and NLP once: CasADi objects do not pickle), or with ``dask=``
on an existing ``dask.distributed`` cluster (a scheduler address, or a ``Client``).
The figures of a campaign are drawn by :mod:`pursuit_nlp.campaign_plots`.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import status as st
from .console import deferred
from .episodes import Episode, EpisodeRunner
from .files import staged_folder
from .scenario import Scenario

__all__ = [
    "CAMPAIGN_FILES",
    "MODES",
    "Campaign",
    "campaign_metrics",
    "max_runs",
    "paired_difference",
    "per_step_band",
    "run_campaign",
    "write_campaign",
]

#: Episode modes: open loop (the paper's plan from the priors) and closed loop (replanned
#: from the beliefs).
MODES = ("open", "closed")

_Z95 = 1.959963984540054

#: Memory the episodes of one campaign may take (they are kept until the metrics are written).
MAX_CAMPAIGN_BYTES = 2 * 1024**3


def max_runs(scenario: Scenario) -> int:
    """The most episodes one campaign of ``scenario`` may run (:data:`MAX_CAMPAIGN_BYTES`)."""
    T1, N, n, m = scenario.steps + 1, scenario.n_targets, scenario.n_pursuers, scenario.dim
    per_episode = 8 * T1 * (n * m + N * (2 * m + 4)) + 1024  # arrays of an Episode, and its object
    return max(1, MAX_CAMPAIGN_BYTES // per_episode)


#: What a campaign writes at the top of OUTDIR.
CAMPAIGN_FILES = (
    "metrics.json",
    "episodes",
    "detected_fraction.png",
    "tracking_error.png",
    "first_detection.png",
)


@dataclass
class Campaign:
    """The episodes of one campaign, in episode order, and how long they took."""

    scenario: str
    mode: str
    seed: int
    episodes: list[Episode]
    wall_s: float
    workers: int
    backend: str

    @property
    def runs(self) -> int:
        return len(self.episodes)

    @property
    def detected_fractions(self) -> np.ndarray:
        """Share of target-steps detected, one per episode."""
        return np.array([e.detected_fraction for e in self.episodes])


# ---------------------------------------------------------------------------
# Workers: one EpisodeRunner per process and scenario, built on first use.

_RUNNERS: dict[str, EpisodeRunner] = {}


def _runner(scenario: Scenario, key: str) -> EpisodeRunner:
    if key not in _RUNNERS:
        _RUNNERS.clear()  # one scenario at a time per worker
        _RUNNERS[key] = EpisodeRunner(scenario)
    return _RUNNERS[key]


def _task(scenario: Scenario, key: str, episode: int, mode: str, seed: int) -> Episode:
    return _runner(scenario, key).run(episode, mode, seed)


_POOL_SCENARIO: tuple[Scenario, str] | None = None


def _pool_init(scenario: Scenario, key: str) -> None:
    global _POOL_SCENARIO
    _POOL_SCENARIO = (scenario, key)
    # Ctrl-C reaches the whole process group: the parent stops the campaign (and the
    # workers with it), the workers do not each print an interrupt of their own
    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: Thread pools of the numerical libraries, one thread each in a worker process (the
#: workers are the parallelism; more threads would oversubscribe the cores).
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _pool_task(job: tuple[int, str, int]) -> Episode:
    assert _POOL_SCENARIO is not None
    return _task(_POOL_SCENARIO[0], _POOL_SCENARIO[1], *job)


@contextlib.contextmanager
def _single_threaded_workers() -> Iterator[None]:
    """The numerical libraries' thread pools set to one thread in the environment that
    spawned workers inherit (the workers are the parallelism)."""
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def _run_pool(
    scenario: Scenario,
    key: str,
    jobs: list[tuple[int, str, int]],
    workers: int,
    done: Callable[[Episode], None],
) -> None:
    """The jobs on ``workers`` spawned processes, each building its runner once; episodes
    are handed out in chunks.  However the loop ends (an error, Ctrl-C, SIGTERM), the
    workers are stopped with it."""
    ctx = multiprocessing.get_context("spawn")
    with _single_threaded_workers():
        pool = ctx.Pool(workers, initializer=_pool_init, initargs=(scenario, key))
    chunk = max(1, len(jobs) // (4 * workers))
    try:
        for episode in pool.imap_unordered(_pool_task, jobs, chunksize=chunk):
            done(episode)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


def run_campaign(
    scenario: Scenario,
    runs: int,
    mode: str = "closed",
    *,
    seed: int | None = None,
    workers: int = 1,
    dask: Any = None,
    progress: Callable[[int], None] | None = None,
) -> Campaign:
    """Run ``runs`` seeded episodes of ``scenario`` in ``mode`` (``open`` or ``closed``).

    Parameters
    ----------
    scenario
        The scenario.
    runs
        Number of episodes (``>= 1``); episode ``e`` is seeded by ``(seed, e)``.
    mode
        ``open``: the open-loop plan of ``solve`` (from the priors); ``closed``: replanned
        every step from the beliefs.
    seed
        Campaign seed (default: the scenario's ``seed``).
    workers
        Local worker processes (1: in this process).  Ignored with ``dask``.
    dask
        A ``dask.distributed`` scheduler address (``tcp://host:8786``) or a ``Client``.
    progress
        Called with the number of finished episodes.

    Raises
    ------
    ValueError
        For a bad ``runs``, ``mode`` or ``workers``.
    ImportError
        With ``dask`` when ``dask.distributed`` is not installed.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs: must be a positive integer, not {runs!r}")
    if runs > max_runs(scenario):
        raise ValueError(f"runs: at most {max_runs(scenario):,} for this scenario, not {runs:,}")
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, not {mode!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: must be a positive integer, not {workers!r}")
    seed = scenario.seed if seed is None else int(seed)
    key = scenario.fingerprint
    results: dict[int, Episode] = {}
    t0 = time.perf_counter()

    def done(e: Episode) -> None:
        results[e.episode] = e
        if progress is not None:
            progress(len(results))

    if dask is not None:
        backend, used = "dask", _run_dask(scenario, key, runs, mode, seed, dask, done)
    elif workers == 1:
        backend, used = "process", 1
        for e in range(runs):
            done(_task(scenario, key, e, mode, seed))
    else:
        backend, used = "pool", workers
        _run_pool(scenario, key, [(e, mode, seed) for e in range(runs)], workers, done)
    episodes = [results[e] for e in range(runs)]
    return Campaign(scenario.name, mode, seed, episodes, time.perf_counter() - t0, used, backend)


def _run_dask(
    scenario: Scenario,
    key: str,
    runs: int,
    mode: str,
    seed: int,
    target: Any,
    done: Callable[[Episode], None],
) -> int:
    from distributed import Client, as_completed

    client = target if isinstance(target, Client) else Client(target, timeout="10s")
    try:
        sc_future = client.scatter(scenario, broadcast=True)
        futures = client.map(
            _task,
            [sc_future] * runs,
            [key] * runs,
            list(range(runs)),
            [mode] * runs,
            [seed] * runs,
            pure=False,
        )
        for fut in as_completed(futures):
            done(fut.result())
        return len(client.scheduler_info().get("workers", {}))
    finally:
        if client is not target:
            client.close()


# ---------------------------------------------------------------------------
# Metrics


def _mean_ci(x: np.ndarray) -> tuple[float, list[float]]:
    """Mean and the normal 95 % confidence interval of the mean over episodes."""
    x = np.asarray(x, dtype=float)
    mean = float(np.mean(x))
    if x.size < 2:
        return mean, [mean, mean]
    half = _Z95 * float(np.std(x, ddof=1)) / math.sqrt(x.size)
    return mean, [mean - half, mean + half]


#: Resamples of the bootstrap band of a nonnegative quantity (seeded: the band is reproducible).
_BOOTSTRAP = 1000


def per_step_band(values: np.ndarray, positive: bool = False) -> dict[str, list[float]]:
    """Mean and 95 % band per step of ``values`` ``(runs, T)``.

    The band is the normal interval of the mean; for a nonnegative quantity
    (``positive``, such as a distance) it is the bootstrap percentile interval of the mean
    over episodes, which stays within the quantity's support where the normal one can
    reach below zero on skewed values.
    """
    mean = values.mean(axis=0)
    runs = values.shape[0]
    if runs < 2:
        return {"mean": mean.tolist(), "low": mean.tolist(), "high": mean.tolist()}
    if positive:
        picks = np.random.default_rng(0).integers(0, runs, size=(_BOOTSTRAP, runs))
        means = values[picks].mean(axis=1)  # (resamples, T)
        low, high = np.percentile(means, [2.5, 97.5], axis=0)
        return {"mean": mean.tolist(), "low": low.tolist(), "high": high.tolist()}
    half = _Z95 * values.std(axis=0, ddof=1) / math.sqrt(runs)
    return {"mean": mean.tolist(), "low": (mean - half).tolist(), "high": (mean + half).tolist()}


def campaign_metrics(c: Campaign) -> dict[str, Any]:
    """The figures of ``metrics.json`` for one campaign."""
    frac = c.detected_fractions
    mean, ci = _mean_ci(frac)
    det = np.stack([e.detected.mean(axis=1) for e in c.episodes])  # (runs, T)
    err = np.stack([e.tracking_error.mean(axis=1) for e in c.episodes])  # (runs, T)
    first = np.concatenate([e.first_detection for e in c.episodes])
    err_mean, err_ci = _mean_ci(err.mean(axis=1))
    seen = first[~np.isnan(first)]
    statuses = [s for e in c.episodes for s in e.status]
    return {
        "scenario": c.scenario,
        "mode": c.mode,
        "runs": c.runs,
        "seed": c.seed,
        "detected_fraction_mean": mean,
        "detected_fraction_ci95": ci,
        "detected_fraction_per_step": per_step_band(det),
        "tracking_error_mean": err_mean,
        "tracking_error_ci95": err_ci,
        "tracking_error_per_step": per_step_band(err, positive=True),
        "first_detection_mean": float(seen.mean()) if seen.size else None,
        "never_detected_share": float(np.mean(np.isnan(first))),
        "solves_not_converged": int(sum(s not in st.CONVERGED for s in statuses)),
        "fallback_steps": int(sum(e.fallbacks for e in c.episodes)),
        "episode_solve_s_mean": float(np.mean([e.solve_s for e in c.episodes])),
        "episode_wall_s_mean": float(np.mean([e.wall_s for e in c.episodes])),
        "wall_s": c.wall_s,
        "episodes_per_second": c.runs / c.wall_s if c.wall_s > 0 else None,
        "workers": c.workers,
        "backend": c.backend,
    }


def paired_difference(closed: Campaign, open_: Campaign) -> dict[str, Any]:
    """Closed minus open detected fraction, paired by episode (same seeds), with its 95 % CI."""
    if closed.seed != open_.seed or closed.runs != open_.runs:
        raise ValueError("the campaigns must share their seed and number of runs")
    mean, ci = _mean_ci(closed.detected_fractions - open_.detected_fractions)
    return {
        "detected_fraction_difference_mean": mean,
        "detected_fraction_difference_ci95": ci,
        "closed_better_share": float(np.mean(closed.detected_fractions > open_.detected_fractions)),
    }


# ---------------------------------------------------------------------------
# Output


def _episode_csv(path: Path, e: Episode) -> None:
    m = e.truth.shape[-1]
    axes = "xyz"[:m]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "step",
                "target",
                *[f"true_{a}" for a in axes],
                *[f"belief_{a}" for a in axes],
                "belief_mass_in_region",
                "detections",
                "detected",
                "tracking_error",
            ]
        )
        T, N = e.detected.shape
        for t in range(T):
            for i in range(N):
                w.writerow(
                    [
                        t + 1,
                        i,
                        *(f"{v:.6g}" for v in e.truth[t + 1, i]),
                        *(f"{v:.6g}" for v in e.belief_mean[t, i]),
                        f"{e.belief_inside[t, i]:.6g}",
                        int(e.detections[t, i]),
                        int(e.detected[t, i]),
                        f"{e.tracking_error[t, i]:.6g}",
                    ]
                )


def write_campaign(outdir: Path, campaigns: Sequence[Campaign], plots: bool = True) -> list[str]:
    """Write ``metrics.json``, ``episodes/<mode>_<episode>.csv`` and the plots, atomically.

    Everything is staged next to ``outdir`` and moved in at the end
    (:func:`~pursuit_nlp.files.staged_folder`), so a failed run leaves no half-written file.
    With two campaigns (open and closed on the same seeds) ``metrics.json`` also holds
    their paired difference.  Returns the names written at the top of ``outdir``.
    """
    with staged_folder(outdir, CAMPAIGN_FILES) as tmp:
        per = {c.mode: campaign_metrics(c) for c in campaigns}
        if len(campaigns) == 1:
            metrics: dict[str, Any] = per[campaigns[0].mode]
        else:
            by = {c.mode: c for c in campaigns}
            metrics = {
                "mode": "both",
                "runs": campaigns[0].runs,
                "seed": campaigns[0].seed,
                "scenario": campaigns[0].scenario,
                **per,
                **paired_difference(by["closed"], by["open"]),
            }
            # the required top-level keys refer to the closed loop
            for k in ("detected_fraction_mean", "detected_fraction_ci95", "episodes_per_second"):
                metrics[k] = per["closed"][k]
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        (tmp / "episodes").mkdir()
        for c in campaigns:
            for e in c.episodes:
                _episode_csv(tmp / "episodes" / f"{c.mode}_{e.episode:04d}.csv", e)
        if plots:
            from .campaign_plots import save_campaign_figures

            with deferred():  # a signal stops the run after the figure being drawn
                save_campaign_figures(campaigns, tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return names

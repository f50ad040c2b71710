"""Monte Carlo campaigns of seeded tracking episodes: local processes or a Dask cluster.

Episode ``e`` of a campaign seeded ``s`` draws all its randomness (target motion, the
detection draws, the measurement noise) from :func:`~pursuit_nlp.episodes.episode_rng`
``(s, e)``, so an episode's outcome depends on ``(scenario, mode, s, e)`` only: the same
seeds give the same metrics on one worker, on many, or on a cluster; and the open and
closed loop of one episode see the same targets (a paired comparison).

Episodes run in-process (``workers=1``), on a pool of local worker processes (each
builds its own filter and NLP once: CasADi objects do not pickle), or with ``dask=``
on an existing ``dask.distributed`` cluster (a scheduler address, or a ``Client``).
What a campaign measured is :mod:`pursuit_nlp.metrics`; its files are
:mod:`pursuit_nlp.campaign_files`; its figures :mod:`pursuit_nlp.campaign_plots`.
"""

from __future__ import annotations

import collections
import contextlib
import multiprocessing
import multiprocessing.pool
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .episodes import Episode, EpisodeRunner
from .scenario import Region, Scenario

__all__ = ["MAX_CAMPAIGN_BYTES", "MODES", "Campaign", "max_runs", "run_campaign"]

#: Episode modes: open loop (the paper's plan from the priors) and closed loop (replanned
#: from the beliefs).
MODES = ("open", "closed")

#: Memory the episodes of one campaign may take (they are kept until the metrics are written).
MAX_CAMPAIGN_BYTES = 2 * 1024**3


def max_runs(scenario: Scenario) -> int:
    """The most episodes one campaign of ``scenario`` may run (:data:`MAX_CAMPAIGN_BYTES`)."""
    T1, N, n, m = scenario.steps + 1, scenario.n_tracked, scenario.n_pursuers, scenario.dim
    per_episode = 8 * T1 * (n * m + N * (2 * m + 4)) + 1024  # arrays of an Episode, and its object
    return max(1, MAX_CAMPAIGN_BYTES // per_episode)


@dataclass
class Campaign:
    """The episodes of one campaign, in episode order, and how long they took; ``region``
    is the scenario's Q (the writer checks every belief mean against it)."""

    scenario: str
    mode: str
    seed: int
    episodes: list[Episode]
    wall_s: float
    workers: int
    backend: str
    region: Region | None = None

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
    # a forked worker has the command line's handlers, which would make the parent's
    # terminate() a clean stop with a message of its own: a worker just ends
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, signal.SIG_DFL)


def _context() -> multiprocessing.context.BaseContext:
    """How workers start: forked where that is safe (Linux, no other Python thread that
    could hold a lock the child would inherit), so that each starts with this process's
    imports and built runner; else spawned (a fresh interpreter: imports and the NLP
    build, about half a second, and scripts need the ``__main__`` guard)."""
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


#: Thread pools of the numerical libraries, one thread each in a worker process (the
#: workers are the parallelism; more threads would oversubscribe the cores).
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _pool_task(job: tuple[int, str, int]) -> Episode:
    assert _POOL_SCENARIO is not None
    return _task(_POOL_SCENARIO[0], _POOL_SCENARIO[1], *job)


@contextlib.contextmanager
def _single_threaded_workers() -> Iterator[None]:
    """The numerical libraries' thread pools set to one thread in the environment that
    spawned workers inherit (the workers are the parallelism; a forked worker keeps this
    process's libraries, already loaded)."""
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


def _pool_chunk(jobs: list[tuple[int, str, int]]) -> list[Episode]:
    return [_pool_task(job) for job in jobs]


def _chunks(jobs: list[tuple[int, str, int]], workers: int) -> Iterator[list[tuple[int, str, int]]]:
    """The jobs in chunks that shrink as they run out (at most 8, about a quarter of each
    worker's share of what is left): few hand-overs at first, and at the end no worker
    waits long for another's last chunks."""
    i = 0
    while i < len(jobs):
        size = max(1, min(8, (len(jobs) - i) // (4 * workers)))
        yield jobs[i : i + size]
        i += size


def _run_pool(
    scenario: Scenario,
    key: str,
    jobs: list[tuple[int, str, int]],
    workers: int,
    done: Callable[[Episode], None],
) -> None:
    """The jobs on ``workers`` processes: this one and ``workers - 1`` started ones
    (:func:`_context`), each with its runner built once (a forked worker has this
    process's).  Episodes are handed out in chunks, a few ahead of what each worker is
    doing; this process runs chunks of its own while the others start up and work, so
    their start-up is not time it waits.  However the loop ends (an error, Ctrl-C,
    SIGTERM), the workers are stopped with it."""
    ctx = _context()
    helpers = workers - 1
    if ctx.get_start_method() == "fork":  # made before the fork: every worker starts with it
        runner = _runner(scenario, key)
        for mode in {job[1] for job in jobs}:
            runner.prepare(mode)
    with _single_threaded_workers(), warnings.catch_warnings():
        # Python >= 3.12 warns of forking with threads of any kind; those of the BLAS
        # libraries re-create their pools after a fork (Python's own are excluded above)
        warnings.filterwarnings("ignore", "This process .* is multi-threaded", DeprecationWarning)
        pool = ctx.Pool(helpers, initializer=_pool_init, initargs=(scenario, key))
    queue = collections.deque(_chunks(jobs, workers))
    sent: collections.deque[multiprocessing.pool.AsyncResult] = collections.deque()
    try:
        while queue or sent:
            # what is done first, so that each worker has two chunks in hand while this
            # process works on one of its own (with one, a worker can sit idle until then)
            while sent and sent[0].ready():
                for episode in sent.popleft().get():
                    done(episode)
            while queue and len(sent) < 2 * helpers:
                sent.append(pool.apply_async(_pool_chunk, (queue.popleft(),)))
            if queue:  # this process works too
                for job in queue.popleft():
                    done(_task(scenario, key, *job))
            elif sent:
                for episode in sent.popleft().get():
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
    wall = time.perf_counter() - t0
    return Campaign(scenario.name, mode, seed, episodes, wall, used, backend, scenario.region)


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

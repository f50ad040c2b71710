"""Where a closed-loop episode's time goes, against an open-loop ``solve`` of the same scenario.

``python -m benchmarks.episode_parts`` runs ``--episodes`` closed-loop episodes of
``paper_fig4_tracking.yaml`` (after one untimed), alternating with greedy ``solve()`` calls,
and prints the medians per episode of its parts: the belief filter's prediction and Bayes
update, the solver calls (and the iterations they took), the stepper around them, the
measurements, the beliefs' check and means, and the rest; then the median episode, the
median ``solve()`` and their ratio (the ``campaign`` study's target is 1.2); last, what that
target leaves for the filter beside the episode's solves, against the prediction's FFTs
timed alone (their floor: four transforms of every belief per step).  Another
checkout is timed by running the file with it first on the path, from outside it:
``cd /tmp && PYTHONPATH=<checkout> python <this repository>/benchmarks/episode_parts.py``.
"""

from __future__ import annotations

import argparse
import collections
import time
import timeit
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import pursuit_nlp as pn
from pursuit_nlp import buffered, episodes
from pursuit_nlp.beliefs import BeliefFilter
from pursuit_nlp.episodes import EpisodeRunner
from pursuit_nlp.transition import convolve_stencils

__all__ = ["episode_parts"]

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_fig4_tracking.yaml"


def _timed(fn: Callable[..., Any], spent: list[float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t0

    return wrapper


def episode_parts(n_episodes: int) -> dict[str, Any]:
    """Medians per episode (seconds) of the parts, the episode and the open solve."""
    warnings.simplefilter("ignore")
    sc = pn.load_scenario(SCENARIO)
    runner = EpisodeRunner(sc)
    runner.run(0, "closed")
    pn.solve(sc)
    spent: dict[str, list[float]] = collections.defaultdict(lambda: [0.0])
    flt = runner.filter
    for label, owner, name in (
        ("prediction", flt, "predict"),
        ("Bayes update", flt, "update"),
        ("check and means", flt, "check"),
        ("check and means", flt, "means"),
        ("stepper", runner.stepper, "advance"),
        ("measurements", episodes, "simulate_measurements"),  # (as the episode calls it)
    ):
        setattr(owner, name, _timed(getattr(owner, name), spent[label]))
    solver_s, iterations = [0.0], [0]
    evaluate = buffered.BufferedSolver.evaluate

    def counted(self: buffered.BufferedSolver) -> None:
        t0 = time.perf_counter()
        evaluate(self)
        solver_s[0] += time.perf_counter() - t0
        iterations[0] += int(self.stats().get("iter_count", 0))

    rows: dict[str, list[float]] = collections.defaultdict(list)
    buffered.BufferedSolver.evaluate = counted  # type: ignore[method-assign]
    try:
        for e in range(n_episodes):
            for v in spent.values():
                v[0] = 0.0
            solver_s[0], iterations[0] = 0.0, 0
            t0 = time.perf_counter()
            runner.run(e + 1, "closed")
            rows["episode"].append(time.perf_counter() - t0)
            for label, v in spent.items():
                rows[label].append(v[0])
            rows["solver calls"].append(solver_s[0])
            rows["iterations"].append(iterations[0])
            t0 = time.perf_counter()
            pn.solve(sc)
            rows["open solve"].append(time.perf_counter() - t0)
    finally:
        buffered.BufferedSolver.evaluate = evaluate  # type: ignore[method-assign]
    # the stepper's time includes the solver calls: what is around them
    rows["stepper"] = list(np.subtract(rows["stepper"], rows["solver calls"]))
    parts = (
        "prediction",
        "Bayes update",
        "solver calls",
        "stepper",
        "measurements",
        "check and means",
    )
    rows["rest"] = list(np.subtract(rows["episode"], np.sum([rows[p] for p in parts], axis=0)))
    rows["ratio"] = list(np.divide(rows["episode"], rows["open solve"]))
    med = {k: float(np.median(v)) for k, v in rows.items()}
    med["transforms"] = sc.steps * _transforms_s(flt)
    # what the 1.2 target leaves for the filter and the rest: the solver calls and the
    # stepper around them are the episode's solves, which the open solve has too
    med["budget"] = 1.2 * med["open solve"] - med["solver calls"] - med["stepper"]
    return med


def _transforms_s(flt: BeliefFilter, calls: int = 500, rounds: int = 7) -> float:
    """Median seconds of one step's FFT convolution of every belief, alone: the prediction's
    four batched transforms (and the product of spectra between them), what no change
    around them can remove."""
    belief = flt.predict(flt.initial())  # (the filter's batch of spectra made on first use)
    shape = flt.quad.shape
    args = (belief.masses, shape, flt._spectra, flt._fshape, flt._R)
    times = [timeit.timeit(lambda: convolve_stencils(*args), number=calls) for _ in range(rounds)]
    return float(np.median(times)) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="timed closed episodes")
    args = parser.parse_args()
    med = episode_parts(args.episodes)
    print(f"pursuit_nlp from {Path(pn.__file__).parent}")
    for label in (
        "prediction", "Bayes update", "solver calls", "stepper", "measurements",
        "check and means", "rest", "episode", "open solve",
    ):  # fmt: skip
        extra = f"  ({med['iterations']:.0f} iterations)" if label == "solver calls" else ""
        print(f"{label:16s} {1e3 * med[label]:7.2f} ms{extra}")
    print(f"{'episode / solve':16s} {med['ratio']:7.2f}  (medians of per-pair ratios)")
    print(
        f"at 1.2, {1e3 * med['budget']:.2f} ms are left for the filter, the measurements and"
        f" the rest (1.2 x open solve - solver calls - stepper); the prediction's FFTs alone"
        f" take {1e3 * med['transforms']:.2f} ms of an episode"
    )


if __name__ == "__main__":
    main()

"""The files of a campaign: ``metrics.json``, one CSV per episode, the figures; staged and
moved in whole (:func:`~pursuit_nlp.files.staged_folder`).  Their columns and keys are
described in ``docs/result.md``."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import Campaign
from .console import deferred
from .episodes import Episode
from .exceptions import InvariantError
from .files import staged_folder
from .metrics import campaign_metrics, paired_difference
from .scenario import Region

__all__ = ["CAMPAIGN_FILES", "episode_problems", "write_campaign"]

#: What a campaign writes at the top of OUTDIR.
CAMPAIGN_FILES = (
    "metrics.json",
    "episodes",
    "detected_fraction.png",
    "tracking_error.png",
    "first_detection.png",
)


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


def _at(bad: np.ndarray) -> str:
    """Where the first ``True`` of a ``(T, N)`` mask is, as a reader of the CSV counts."""
    t, i = np.argwhere(bad)[0]
    return f"step {t + 1}, target {i}"


def episode_problems(e: Episode, region: Region | None) -> list[str]:
    """What in an episode's rows a distribution cannot give (empty when nothing): the mass
    in Q outside [0, 1], a mean outside Q (``region``, when known) or a mean without mass,
    a tracking error that is not the mean's distance to the truth.  The filter checks its
    beliefs as it goes; this is the writer's own check of what it is about to write."""
    out = []
    mass, mean = e.belief_inside, e.belief_mean
    bad = ~((mass >= 0.0) & (mass <= 1.0 + 1e-12))
    if bad.any():
        out.append(f"belief mass in Q of {mass[bad][0]!r} at {_at(bad)}")
    has = mass > 0.0
    known = np.all(np.isfinite(mean), axis=-1)
    if np.any(has != known):
        out.append(f"a belief mean without mass in Q, or none with it, at {_at(has != known)}")
    if region is not None:
        inside = np.all((mean >= region.lower) & (mean <= region.upper), axis=-1)
        if np.any(known & ~inside):
            out.append(f"a belief mean outside Q at {_at(known & ~inside)}")
    err = np.linalg.norm(mean - e.truth[1:], axis=-1)
    if not np.allclose(e.tracking_error, err, rtol=1e-12, atol=0.0, equal_nan=True):
        out.append("a tracking error that is not the belief mean's distance to the target")
    return out


def write_campaign(outdir: Path, campaigns: Sequence[Campaign], plots: bool = True) -> list[str]:
    """Write ``metrics.json``, ``episodes/<mode>_<episode>.csv`` and the plots, atomically.

    Everything is staged next to ``outdir`` and moved in at the end
    (:func:`~pursuit_nlp.files.staged_folder`), so a failed run leaves no half-written file.
    With two campaigns (open and closed on the same seeds) ``metrics.json`` also holds
    their paired difference.  Returns the names written at the top of ``outdir``.

    Raises :class:`~pursuit_nlp.exceptions.InvariantError`, before anything is written, for
    an episode whose beliefs are not distributions (:func:`episode_problems`).
    """
    for c in campaigns:
        for e in c.episodes:
            problems = episode_problems(e, c.region)
            if problems:
                raise InvariantError(f"{c.mode} episode {e.episode}: {problems[0]}")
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

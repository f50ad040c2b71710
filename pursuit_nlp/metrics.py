"""What a campaign measured: detection shares, tracking errors, first detections, and
their intervals; the paired difference of the closed and the open loop.

Intervals are 95 % intervals of the mean over episodes: normal ones, and for a quantity
that cannot be negative (a distance) a bootstrap percentile interval, which stays within
its support.  Everything is a function of the episodes alone, so the metrics are the
same wherever the episodes ran.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import status as st
from .campaign import Campaign

__all__ = ["campaign_metrics", "paired_difference", "per_step_band", "tracking_errors"]

_Z95 = 1.959963984540054


def _mean_ci(x: np.ndarray, bounded: bool = False) -> tuple[float, list[float]]:
    """Mean and 95 % confidence interval of the mean over episodes (see :func:`per_step_band`)."""
    band = per_step_band(np.asarray(x, dtype=float)[:, None], bounded)
    return float(band["mean"][0]), [float(band["low"][0]), float(band["high"][0])]


#: Resamples of the bootstrap band of a bounded quantity (seeded: the band is reproducible).
_BOOTSTRAP = 1000


def _nanmean(x: np.ndarray, axis: int) -> np.ndarray:
    """The mean of what is known (NaN where nothing is), without numpy's empty-slice warning."""
    known = ~np.isnan(x)
    count = known.sum(axis=axis)
    total = np.where(known, x, 0.0).sum(axis=axis)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _listed(x: np.ndarray) -> list[float | None]:
    """For JSON: NaN (nothing known) as null."""
    return [None if math.isnan(v) else float(v) for v in x]


def tracking_errors(c: Campaign) -> np.ndarray:
    """``(runs, T)``: each episode's tracking error per step, the mean over the targets whose
    belief has mass in Q (NaN at a step where none has)."""
    return np.stack([_nanmean(e.tracking_error, axis=1) for e in c.episodes])


def per_step_band(values: np.ndarray, bounded: bool = False) -> dict[str, list[float]]:
    """Mean and 95 % band per step of ``values`` ``(runs, T)``.

    The band is the normal interval of the mean; for a quantity with bounds to respect
    (``bounded``: a share in [0, 1], a distance >= 0) it is the bootstrap percentile
    interval of the mean over episodes, which stays within the values' range where the
    normal one can cross the bounds on skewed values.  A bounded quantity may be unknown
    (NaN) in some episodes: its means are over the episodes where it is known.
    """
    runs = values.shape[0]
    if bounded:
        mean = _nanmean(values, axis=0)
        if runs < 2:
            return {"mean": _listed(mean), "low": _listed(mean), "high": _listed(mean)}
        picks = np.random.default_rng(0).integers(0, runs, size=(_BOOTSTRAP, runs))
        means = _nanmean(values[picks], axis=1)  # (resamples, T)
        known = ~np.isnan(mean)
        low, high = np.full_like(mean, np.nan), np.full_like(mean, np.nan)
        low[known], high[known] = np.nanpercentile(means[:, known], [2.5, 97.5], axis=0)
        return {"mean": _listed(mean), "low": _listed(low), "high": _listed(high)}
    mean = values.mean(axis=0)
    if runs < 2:
        return {"mean": mean.tolist(), "low": mean.tolist(), "high": mean.tolist()}
    half = _Z95 * values.std(axis=0, ddof=1) / math.sqrt(runs)
    return {"mean": mean.tolist(), "low": (mean - half).tolist(), "high": (mean + half).tolist()}


def campaign_metrics(c: Campaign) -> dict[str, Any]:
    """The figures of ``metrics.json`` for one campaign."""
    frac = c.detected_fractions
    mean, ci = _mean_ci(frac, bounded=True)
    det = np.stack([e.detected.mean(axis=1) for e in c.episodes])  # (runs, T)
    err = tracking_errors(c)  # (runs, T)
    first = np.concatenate([e.first_detection for e in c.episodes])
    per_run = _nanmean(err, axis=1)
    known = per_run[~np.isnan(per_run)]
    err_mean, err_ci = _mean_ci(known, bounded=True) if known.size else (None, None)
    seen = first[~np.isnan(first)]
    statuses = [s for e in c.episodes for s in e.status]
    return {
        "scenario": c.scenario,
        "mode": c.mode,
        "runs": c.runs,
        "seed": c.seed,
        "detected_fraction_mean": mean,
        "detected_fraction_ci95": ci,
        "detected_fraction_per_step": per_step_band(det, bounded=True),
        "tracking_error_mean": err_mean,
        "tracking_error_ci95": err_ci,
        "tracking_error_per_step": per_step_band(err, bounded=True),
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

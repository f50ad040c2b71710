"""What a scenario may ask for: sizes a run can finish, numbers that stay finite.

Checked once, when a scenario is read or changed, so that no run starts that would
overflow into infinities and NaNs half-way (a mean beyond ``1e308`` after a few steps, a
region whose width is not a number, a radius whose square is not) or that could not
finish in memory.  Every refusal is a :class:`~pursuit_nlp.exceptions.ScenarioError`
naming the field and the limit.
"""

from __future__ import annotations

import math

import numpy as np

from .exceptions import ScenarioError
from .scenario import MAX_GRID_BYTES, PursuerDynamics, Scenario

__all__ = ["MAX_PURSUERS", "MAX_STEPS", "MAX_TARGETS", "check_limits"]

#: Most planning steps of a scenario.
MAX_STEPS = 100_000
#: Most targets of a scenario.
MAX_TARGETS = 100_000
#: Most pursuers of a scenario (the collision constraints grow with their square).
MAX_PURSUERS = 1_000


def _check_counts(sc: Scenario) -> None:
    for path, count, limit in (
        ("steps", sc.steps, MAX_STEPS),
        ("targets.list", sc.n_targets, MAX_TARGETS),
        ("pursuers.list", sc.n_pursuers, MAX_PURSUERS),
    ):
        if count > limit:
            raise ScenarioError(path, f"{count:,} is more than the {limit:,} a run may have")
    m, T1, N = sc.dim, sc.steps + 1, sc.n_targets
    need = 8 * T1 * (sc.grid.n_nodes + N * (m + m * m))  # the weights and the targets' moments
    if need > MAX_GRID_BYTES:
        raise ScenarioError(
            "targets.list",
            f"{N:,} targets over {sc.steps:,} steps need about {need / 1024**3:.1f} GiB "
            f"(limit {MAX_GRID_BYTES / 1024**3:.0f} GiB); use fewer targets, steps or cells",
        )


def _check_region(sc: Scenario) -> None:
    with np.errstate(over="ignore"):
        width = sc.region.upper - sc.region.lower
        cell = width / np.asarray(sc.grid.cells, dtype=float)
    for a in range(sc.dim):
        if not math.isfinite(width[a]):
            raise ScenarioError(
                f"region.upper[{a}]", "the region's width along this axis overflows"
            )
        if not cell[a] >= np.finfo(float).tiny:
            raise ScenarioError(
                f"grid.cells[{a}]", "the cells are too small to represent (below 1e-308)"
            )
    if not math.isfinite(sc.collision_radius**2 if sc.collision_radius < 1e154 else math.inf):
        raise ScenarioError("pursuers.collision_radius", "is too large (its square overflows)")


def _culprit(values: dict[str, np.ndarray]) -> str:
    """The field with the largest magnitude among those that overflowed together."""
    return max(values, key=lambda k: float(np.max(np.abs(values[k]), initial=0.0)))


def _check_targets(sc: Scenario) -> None:
    """Each target's mean and covariance stay finite over the run (Lemma 2's recursion).

    A first step that already overflows names the input that is too large (``B`` or
    ``w_mean``/``w_cov``, else ``x0``); an overflow that takes steps to build up is ``A``'s.
    """
    for i, tg in enumerate(sc.targets):
        mean, cov, t = tg.x0.copy(), np.zeros((sc.dim, sc.dim)), 0
        with np.errstate(over="ignore", invalid="ignore"):
            drift, noise = tg.B @ tg.w_mean, tg.B @ tg.w_cov @ tg.B.T
            finite = bool(np.isfinite(drift).all() and np.isfinite(noise).all())
            while finite and t < sc.steps:
                t += 1
                mean = tg.A @ mean + drift
                cov = tg.A @ cov @ tg.A.T + noise
                finite = bool(np.isfinite(mean).all() and np.isfinite(cov).all())
        if finite:
            continue
        path = f"targets.list[{i}]"
        if not np.isfinite(drift).all():
            what, field = "mean", _culprit({"B": tg.B, "w_mean": tg.w_mean})
        elif not np.isfinite(noise).all():
            what, field = "covariance", _culprit({"B": tg.B, "w_cov": tg.w_cov})
        else:
            what = "mean" if not np.isfinite(mean).all() else "covariance"
            with np.errstate(over="ignore", invalid="ignore"):
                grows = float(np.max(np.abs(np.linalg.eigvals(tg.A)))) > 1.0
            field = "A" if grows or what == "covariance" else "x0"
        raise ScenarioError(
            f"{path}.{field}",
            f"is too large: the target's {what} overflows by step {t} (beyond 1e308)",
        )


def _check_pursuers(sc: Scenario) -> None:
    """The states the pursuers can reach under U stay finite over the run (a bound by norms):
    an input bound so large that ``B u`` overflows is named, else ``A``, whose growth it is
    (per model of a mixed fleet, named where its first pursuer's model is given)."""
    for dyn, who in sc.dynamics.groups(sc.n_pursuers):
        own = sc.pursuers[who[0]].dynamics is not None and sc.dynamics.mixed
        path = f"pursuers.list[{who[0]}].dynamics" if own else "pursuers.dynamics"
        starts = np.array([sc.pursuers[i].s0 for i in who])
        _check_model(dyn, starts, sc.steps, path)


def _check_model(dyn: PursuerDynamics, starts: np.ndarray, steps: int, path: str) -> None:
    with np.errstate(over="ignore", invalid="ignore"):
        bound = np.maximum(np.abs(dyn.u_lower), np.abs(dyn.u_upper))
        push = float(np.linalg.norm(dyn.B, 2)) * float(np.linalg.norm(bound))
        if not math.isfinite(push):
            side = (
                "u_lower"
                if np.max(np.abs(dyn.u_lower)) >= np.max(np.abs(dyn.u_upper))
                else "u_upper"
            )
            raise ScenarioError(
                f"{path}.{side}",
                "is too large: B u overflows at the input bounds (values beyond 1e308)",
            )
        a = float(np.linalg.norm(dyn.A, 2))
        reach = float(np.max(np.linalg.norm(starts, axis=1)))
        for step in range(1, steps + 1):
            reach = a * reach + push
            if not math.isfinite(reach):
                raise ScenarioError(
                    f"{path}.A",
                    f"the states the pursuers can reach overflow by step {step} (values beyond 1e308)",
                )


def check_limits(sc: Scenario) -> None:
    """Raise :class:`ScenarioError` for a scenario no run can finish or keep finite."""
    _check_counts(sc)
    _check_region(sc)
    _check_targets(sc)
    _check_pursuers(sc)

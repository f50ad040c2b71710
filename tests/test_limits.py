"""What a scenario may ask for (limits.py): sizes a run can finish, numbers that stay finite.

Each refusal is a ScenarioError naming the field; every value just inside a limit loads,
and a scenario that loads never puts a non-finite number into the NLP."""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from typing import Any

import numpy as np
import pytest
from factories import small_dict

import pursuit_nlp as pn
from pursuit_nlp.limits import MAX_PURSUERS, MAX_STEPS, MAX_TARGETS
from pursuit_nlp.loading import with_targets
from pursuit_nlp.weights import coverage_weights


def _with(change: Any) -> dict[str, Any]:
    d = copy.deepcopy(small_dict())
    change(d)
    return d


@pytest.mark.parametrize(
    "change, path, needle",
    [
        (
            lambda d: d["region"].update(lower=[-1e308, -1.0], upper=[1e308, 1.0]),
            "region.upper[0]",
            "overflows",
        ),
        (
            lambda d: (
                d["grid"].update(cells=[2, 2])
                or d["region"].update(lower=[0.0, 0.0], upper=[1e-308, 1.0])
            ),
            "grid.cells[0]",
            "too small",
        ),
        (
            lambda d: d["pursuers"].update(collision_radius=1e200),
            "pursuers.collision_radius",
            "square overflows",
        ),
        (
            lambda d: d["targets"]["list"][0].update(A=[[1e200, 0.0], [0.0, 1.0]]),
            "targets.list[0].A",
            "mean",
        ),
        (
            lambda d: d["targets"]["list"][0].update(B=[[1e200, 0.0], [0.0, 1.0]]),
            "targets.list[0].B",
            "covariance",
        ),
        (
            lambda d: d["targets"]["list"][1].update(
                w_cov=[[1e300, 0.0], [0.0, 1.0]], B=[[1e10, 0], [0, 1]]
            ),
            "targets.list[1].w_cov",
            "covariance",
        ),
        (
            lambda d: d["pursuers"]["dynamics"].update(A=[[1e200, 0.0], [0.0, 1.0]]),
            "pursuers.dynamics.A",
            "overflow",
        ),
        (
            lambda d: d["targets"]["list"][0].update(w_mean=[1e300, 0.0], B=[[1e10, 0], [0, 1]]),
            "targets.list[0].w_mean",
            "mean",
        ),
        (
            lambda d: d["targets"]["list"][0].update(x0=[1.75e308, 0.0], w_mean=[1e308, 0.0]),
            "targets.list[0].x0",
            "mean",
        ),
        (
            lambda d: d["pursuers"]["dynamics"].update(u_upper=[1e300, 1.0]),
            "pursuers.dynamics.u_upper",
            "B u overflows",
        ),
        (
            lambda d: d["pursuers"]["dynamics"].update(u_lower=[-1e300] * 2, u_upper=[1e299] * 2),
            "pursuers.dynamics.u_lower",
            "B u overflows",
        ),
        (lambda d: d.update(steps=MAX_STEPS + 1), "steps", "at most 100,000"),
        (lambda d: d.update(steps=10**8), "steps", "at most 100,000"),
        (
            lambda d: d["pursuers"]["sensing"].update({"lambda": 1e300}),
            "pursuers.sensing.lambda",
            r"at most 1e\+150",
        ),
        (
            lambda d: d["pursuers"]["list"][1].update(sensing={"lambda": 1e8}),
            "pursuers.list[1].sensing.lambda",
            "footprint .* under a hundredth of the smallest cell \\(0.25\\)",
        ),
        (
            lambda d: d["pursuers"].update(
                list=[{"s0": [0.0, 0.0]}] * (MAX_PURSUERS + 1), collision_radius=0.0
            ),
            "pursuers.list",
            "more than",
        ),
    ],
    ids=[
        "region-width",
        "tiny-cells",
        "radius",
        "target-A",
        "target-B",
        "target-w_cov",
        "pursuer-A",
        "target-w_mean",
        "target-x0",
        "u_upper",
        "u_lower",
        "steps",
        "steps-with-a-grid",
        "lambda-squared",
        "lambda-footprint",
        "pursuers",
    ],
)
def test_what_cannot_finish_or_stay_finite_is_refused_naming_the_field(
    change: Any, path: str, needle: str
) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refused in one line, no overflow warning on the way
        with pytest.raises(pn.ScenarioError, match=needle) as exc:
            pn.load_scenario(_with(change))
    assert exc.value.path == path


def test_too_many_targets_are_refused() -> None:
    d = small_dict()
    d["targets"]["list"] = d["targets"]["list"][:1] * (MAX_TARGETS + 1)
    with pytest.raises(pn.ScenarioError, match="more than") as exc:
        pn.load_scenario(d)
    assert exc.value.path == "targets.list"


def test_memory_of_the_weights_and_moments_is_bounded() -> None:
    d = small_dict(
        steps=2000, grid={"cells": [400, 400]}
    )  # 8 B x 160,000 nodes x 2,001 steps: 2.4 GiB
    with pytest.raises(pn.ScenarioError, match="GiB"):
        pn.load_scenario(d)


@pytest.mark.parametrize("x0", [1e308, 1e300, 1e10, -1e200])
def test_a_target_far_outside_carries_no_weight_and_nothing_turns_nan(x0: float) -> None:
    """x0 of 1e308 made every weight NaN and 29 of 30 steps fail; now it simply counts for nothing."""
    far = _with(lambda d: d["targets"]["list"][0].update(x0=[x0, x0]))
    near_only = _with(lambda d: d["targets"].update(list=d["targets"]["list"][1:]))
    sc, ref = pn.load_scenario(far), pn.load_scenario(near_only)
    W = coverage_weights(sc)
    assert np.all(np.isfinite(W))
    np.testing.assert_allclose(W, coverage_weights(ref), rtol=0, atol=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning, no SolverWarning
        res = pn.solve(sc, solver="sqpmethod")
    assert res.success and math.isfinite(res.objective_total)


def test_limits_hold_for_changed_copies_too() -> None:
    sc = pn.load_scenario(small_dict())
    exploding = dataclasses.replace(sc.targets[0], A=np.array([[1e200, 0.0], [0.0, 1.0]]))
    with pytest.raises(pn.ScenarioError, match="mean") as exc:
        with_targets(sc, (exploding,))
    assert exc.value.path == "targets.list[0].A"

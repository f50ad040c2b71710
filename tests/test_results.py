"""The result (results.py): its files (JSON and NPZ, the arrays and the target moments
they hold), and ``verify``, the re-check of a result against its scenario independently
of the planner."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from factories import small_dict, zoned
from hypothesis import given, settings
from hypothesis import strategies as st
from references import ARRAYS, EVERY_PLANNER, PLAN_CHECKS, assert_sound, plain_mode, solve_strict

import pursuit_nlp as pn
from pursuit_nlp.constraints import TOL, step_violation, trajectory_violations
from pursuit_nlp.results import check_result, objective_error, read_result, shape_problems
from pursuit_nlp.targets import all_target_moments


@pytest.fixture(scope="module")
def small_solved() -> tuple[pn.Scenario, pn.RunResult]:
    sc = pn.load_scenario(small_dict(steps=4))
    return sc, solve_strict(sc)


@pytest.mark.parametrize("strategy, horizon, solver", EVERY_PLANNER)
def test_verify_accepts_every_strategy_and_solver(
    strategy: str, horizon: int | None, solver: str
) -> None:
    sc = pn.load_scenario(small_dict(steps=4))
    res = solve_strict(sc, strategy, horizon, solver)
    v = assert_sound(sc, res)
    assert set(v) == {
        "initial",
        "dynamics",
        "input",
        "region",
        "collision",
        "control_dynamics",
        "control_input",
        "positions",
    }


def _tampered(res: pn.RunResult) -> pn.RunResult:
    return copy.deepcopy(res)


def _move_position(r: pn.RunResult) -> None:
    r.positions[2, 1, 0] += 0.01


def _move_state(r: pn.RunResult) -> None:
    r.states[2, 1, 0] += 0.01
    r.positions[2, 1, 0] += 0.01


def _plan_control_beyond_bound(r: pn.RunResult) -> None:
    r.plan_controls[1, 0, 0] = 1.5


def _control_beyond_bound(r: pn.RunResult) -> None:
    r.controls[1, 0, 1] = -1.5


def _outside_region(r: pn.RunResult) -> None:
    r.states[1:, 0, 1] += 5.0
    r.positions[1:, 0, 1] += 5.0


def _collide(r: pn.RunResult) -> None:
    r.states[3, 1] = r.states[3, 0]
    r.positions[3, 1] = r.positions[3, 0]


def _other_start(r: pn.RunResult) -> None:
    r.states[0, 0, 0] += 0.01
    r.positions[0, 0, 0] += 0.01


def _nan_position(r: pn.RunResult) -> None:
    r.positions[4, 0, 0] = np.nan


def _nan_state(r: pn.RunResult) -> None:
    r.states[0, 1, 1] = np.nan


def _beyond_region(sc: pn.Scenario, r: pn.RunResult) -> float:
    """How far pursuer 0's worst moved position is above Q (what ``_outside_region`` did)."""
    return float(np.max(r.positions[1:, 0, 1]) + 5.0 - sc.region.upper[1])


# each tamper, the check that must flag it, and by how much: what the tamper did, read off
# the scenario (the dynamics' A is I, so a moved state spoils its own step and the next by
# the same 0.01; a collision is the whole collision radius, as the two share a position)
@pytest.mark.parametrize(
    "tamper, flagged, size",
    [
        (_move_position, "positions", lambda sc, r: 0.01),
        (_move_state, "dynamics", lambda sc, r: 0.01),
        (_plan_control_beyond_bound, "input", lambda sc, r: 1.5 - sc.dynamics.u_upper[0]),
        (_control_beyond_bound, "control_input", lambda sc, r: sc.dynamics.u_lower[1] + 1.5),
        (_outside_region, "region", _beyond_region),
        (_collide, "collision", lambda sc, r: sc.collision_radius),
        (_other_start, "initial", lambda sc, r: 0.01),
        (_nan_position, "positions", lambda sc, r: math.inf),
        (_nan_state, "initial", lambda sc, r: math.inf),
    ],
)
def test_verify_detects_a_tampered_result(
    small_solved: tuple[pn.Scenario, pn.RunResult], tamper: Any, flagged: str, size: Any
) -> None:
    sc, res = small_solved
    assert max(pn.verify(sc, res).values()) <= TOL
    bad = _tampered(res)
    tamper(bad)
    v = pn.verify(sc, bad)
    assert v[flagged] == pytest.approx(size(sc, res), rel=1e-9), v
    assert max(v.values()) > TOL  # also when the violation is a NaN
    assert max(pn.verify(sc, res).values()) <= TOL  # the original is untouched


@pytest.mark.parametrize("cut", ["last step", "a pursuer"])
def test_verify_refuses_a_result_of_another_shape(
    small_solved: tuple[pn.Scenario, pn.RunResult], cut: str
) -> None:
    """A result that lost its last step (or a pursuer) is not silently 'feasible'."""
    sc, res = small_solved
    bad = _tampered(res)
    for name in ("states", "positions", "controls", "plan_controls"):
        a = getattr(bad, name)
        setattr(bad, name, a[:-1] if cut == "last step" else a[:, :1])
    with pytest.raises(pn.ResultError, match=r"^states has shape .* the scenario needs"):
        pn.verify(sc, bad)
    problems = shape_problems(sc, bad)
    assert [p.split()[0] for p in problems] == ["states", "positions", "controls", "plan_controls"]
    assert shape_problems(sc, res) == []


def test_written_results_leave_no_temporary_file(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult]
) -> None:
    sc, res = small_solved
    res.to_json(tmp_path / "result.json")
    res.to_npz(tmp_path / "result.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "result.npz"]
    # the files get the permissions of normally created ones (mkstemp would give 0600)
    mode = plain_mode(tmp_path)
    for name in ("result.json", "result.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode, name
    for back in (
        pn.RunResult.from_json(tmp_path / "result.json"),
        pn.RunResult.from_npz(tmp_path / "result.npz"),
    ):
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
        assert max(pn.verify(sc, back).values()) <= TOL


def test_rewriting_a_result_keeps_its_permissions(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult]
) -> None:
    _, res = small_solved
    target = tmp_path / "result.json"
    res.to_json(target)
    target.chmod(0o640)
    res.to_json(target)
    assert stat.S_IMODE(target.stat().st_mode) == 0o640


def test_result_round_trips_through_npz_and_json(tmp_path, small: pn.Scenario) -> None:
    res = pn.solve(small)
    res.to_npz(tmp_path / "r.npz")
    res.to_json(tmp_path / "r.json")
    for back in (
        pn.RunResult.from_npz(tmp_path / "r.npz"),
        pn.RunResult.from_json(tmp_path / "r.json"),
    ):
        np.testing.assert_array_equal(back.positions, res.positions)
        np.testing.assert_array_equal(back.controls, res.controls)
        np.testing.assert_array_equal(back.objective, res.objective)
        assert back.solver_status == res.solver_status and back.success == res.success
    assert not list(tmp_path.glob("*.part"))


def test_result_files_hold_the_target_moments_and_the_npz_the_weights(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult]
) -> None:
    """What the figures draw travels with the result: the targets' moments in both files,
    the coverage weights in result.npz only (result.json has none)."""
    sc, res = small_solved
    means, covs = all_target_moments(sc)
    np.testing.assert_allclose(res.target_means, means)
    np.testing.assert_allclose(res.target_covs, covs)
    assert res.weights is not None and res.weights.shape == (sc.steps + 1, 16 * 16)
    np.testing.assert_allclose(res.weights, pn.coverage_weights(sc))
    res.to_json(tmp_path / "result.json")
    res.to_npz(tmp_path / "result.npz")
    from_json = read_result(tmp_path / "result.json")
    from_npz = read_result(tmp_path / "result.npz")
    for back in (from_json, from_npz):
        np.testing.assert_array_equal(back.target_means, res.target_means)
        np.testing.assert_array_equal(back.target_covs, res.target_covs)
        assert back.timings == res.timings and back.versions == res.versions
    assert from_json.weights is None and "weights" not in json.loads(
        (tmp_path / "result.json").read_text()
    )
    np.testing.assert_array_equal(from_npz.weights, res.weights)


def test_a_result_file_of_an_earlier_version_reads_without_moments(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult]
) -> None:
    _, res = small_solved
    d = json.loads(json.dumps(res.to_dict()))
    del d["target_means"], d["target_covs"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    back = pn.RunResult.from_json(tmp_path / "old.json")
    assert back.target_means is None and back.target_covs is None and back.weights is None
    np.testing.assert_array_equal(back.positions, res.positions)


@pytest.mark.parametrize(
    ("content", "name"),
    [('{"hello": 1}', "r.json"), ("not json", "r.json"), ("not npz", "r.npz"), (None, "r.json")],
)
def test_a_file_that_is_no_result_is_a_result_error(
    tmp_path: Path, content: str | None, name: str
) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    with pytest.raises(pn.ResultError):
        read_result(path)
    with pytest.raises(pn.ResultError, match="is not a file"):
        read_result(tmp_path)


def test_non_finite_numbers_are_null_in_json(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult]
) -> None:
    """JSON has no NaN: P2's NaN controls (and an infinite residual) are written as null,
    which is standard JSON, and read back as NaN."""
    _, res = small_solved
    bad = dataclasses.replace(
        res,
        controls=np.full_like(res.controls, np.nan),
        control_found=False,
        control_residual=math.inf,
    )
    bad.to_json(tmp_path / "r.json")
    text = (tmp_path / "r.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    d = json.loads(text)
    assert d["control_residual"] is None and d["controls"][0][0][0] is None
    assert d["success"] is False and d["control_found"] is False
    back = pn.RunResult.from_json(tmp_path / "r.json")
    assert np.all(np.isnan(back.controls))


def test_nan_controls_are_an_infinite_violation_and_the_plan_is_kept(
    small_solved: tuple[pn.Scenario, pn.RunResult],
) -> None:
    """P2 not small_solved, its controls NaN: ``verify`` reports the controls' dynamics as
    infinite (so that the largest violation is meaningful), the plan's checks as they are,
    and the result is not a success though every step converged."""
    sc, res = small_solved
    bad = dataclasses.replace(res, controls=np.full_like(res.controls, np.nan), control_found=False)
    assert not bad.success and bad.failed_steps == []
    v = pn.verify(sc, bad)
    assert all(v[k] <= TOL for k in PLAN_CHECKS), v
    assert v["control_dynamics"] == math.inf and max(v.values()) == math.inf


def test_the_objective_is_recomputed_node_by_node(
    small_solved: tuple[pn.Scenario, pn.RunResult],
) -> None:
    sc, res = small_solved
    assert objective_error(sc, res) <= 1e-12
    off = dataclasses.replace(res, objective=res.objective + 0.01)
    # each step's error relative to its own value (at least 1): the largest is the smallest
    # step's
    smallest = max(1.0, float(np.abs(res.objective).min()))
    assert objective_error(sc, off) == pytest.approx(0.01 / smallest, rel=1e-8)
    nan = dataclasses.replace(res, objective=np.full_like(res.objective, np.nan))
    assert objective_error(sc, nan) == math.inf


# ---------------------------------------------------------------------------
# A violated constraint is never silent


def test_a_solved_result_keeps_its_violations_and_succeeds(
    small_solved: tuple[pn.Scenario, pn.RunResult],
) -> None:
    sc, res = small_solved
    assert set(res.violations) == set(pn.verify(sc, res)) and res.feasible and res.success


def test_a_result_that_leaves_the_region_warns_fails_and_says_so_in_its_files(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult]
) -> None:
    sc, res = small_solved
    bad = _tampered(res)
    _outside_region(bad)
    with pytest.warns(
        pn.SolverWarning, match=r"violates its constraints by more than 1e-06: .*region"
    ):
        check_result(sc, bad)
    assert bad.violations["region"] > TOL and not bad.feasible and not bad.success
    bad.to_json(tmp_path / "r.json")
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["success"] is False and data["violations"]["region"] > TOL
    back = read_result(tmp_path / "r.json")
    assert back.violations == pytest.approx(bad.violations) and not back.success
    bad.to_npz(tmp_path / "r.npz")
    assert not read_result(tmp_path / "r.npz").success


@pytest.mark.parametrize("value", [[1.0], {"region": "far"}, {"region": True}, "none"])
def test_a_result_file_with_bad_violations_is_a_result_error(
    tmp_path: Path, small_solved: tuple[pn.Scenario, pn.RunResult], value: Any
) -> None:
    _, res = small_solved
    res.to_json(tmp_path / "r.json")
    data = json.loads((tmp_path / "r.json").read_text())
    data["violations"] = value
    (tmp_path / "r.json").write_text(json.dumps(data))
    with pytest.raises(pn.ResultError, match=r"^not a result file: violations is not an object"):
        read_result(tmp_path / "r.json")


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["small", "zoned"]), st.floats(0.0, 3.0))
def test_a_trajectory_is_checked_as_its_worst_step(seed: int, which: str, spread: float) -> None:
    """The whole-trajectory check (all steps at once) equals the worst of the step-by-step
    checks, constraint by constraint, on random trajectories that break some of them."""
    sc = pn.load_scenario(zoned() if which == "zoned" else small_dict())
    rng = np.random.default_rng(seed)
    T, n, d = sc.steps, sc.n_pursuers, sc.dynamics.state_dim
    r = sc.dynamics.input_dim
    S = sc.initial_states + spread * rng.standard_normal((T + 1, n, d))
    S[0] = sc.initial_states
    U = 2.0 * rng.standard_normal((T, n, r))
    if seed % 7 == 0:
        S[1 + seed % T, 0, 0] = np.nan  # a step that is not a number
    steps = [step_violation(sc, S[t], S[t + 1], U[t], t + 1) for t in range(T)]
    whole = trajectory_violations(sc, S, U)
    assert whole.pop("initial") == 0.0
    assert set(whole) == set(steps[0])
    for k, v in whole.items():
        assert v == max(s[k] for s in steps), k
    assert ("keep_out" in whole) == (which == "zoned")

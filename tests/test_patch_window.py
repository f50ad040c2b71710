"""The patch window NLP (pursuit_nlp.patch_window) against the dense one, and the rule that
picks between them (pursuit_nlp.planner.coverage_form)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pursuit_nlp as pn
from pursuit_nlp import status as st
from pursuit_nlp.loading import with_planner
from pursuit_nlp.objective import CoverageObjective
from pursuit_nlp.patch_coverage import kernel_available
from pursuit_nlp.patch_window import PatchWindowProblem
from pursuit_nlp.planner import coverage_form, plan, window_problem
from tests.factories import SCENARIOS, double_integrator, swarm

pytestmark = pytest.mark.skipif(
    not kernel_available(), reason="the patch kernel needs a C compiler"
)


def _plan(sc):
    obj = CoverageObjective(sc)
    W = obj.weights()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(sc, obj, W)
    H = obj.values(W[1:], result.states[1:] @ sc.dynamics.C.T)
    return result, H


@pytest.mark.parametrize("solver", ["sqpmethod", "ipopt"])
def test_patches_plan_as_the_dense_objective_does(solver):
    """Same converged steps and, within the solvers' tolerance, the same plan and value."""
    base = pn.load_scenario(swarm(n=6, cells=100, steps=4, solver=solver))
    dense, H_dense = _plan(with_planner(base, coverage="dense"))
    patches, H_patch = _plan(with_planner(base, coverage="patches"))
    # both converge at every step (the warnings are silenced, so say it here): the plans
    # compared below are both solvers' answers, not a fallback's
    assert not dense.failed_steps and not patches.failed_steps
    np.testing.assert_allclose(H_patch, H_dense, rtol=1e-6)
    np.testing.assert_allclose(patches.states, dense.states, atol=1e-4)


def test_the_nlp_is_rebuilt_when_the_fleet_needs_new_pairs():
    sc = pn.load_scenario(swarm(n=6, cells=100, steps=2, coverage="patches"))
    obj = CoverageObjective(sc)
    problem = window_problem(sc, sc.planner, obj, 1)
    assert isinstance(problem, PatchWindowProblem)
    W = obj.weights()
    x0 = problem.pack(sc.initial_states[None], np.zeros((1, sc.n_pursuers, 2)))
    problem.solve(sc.initial_states, W[1:2], 1, x0, (sc.lambdas, sc.f0s))
    assert problem.rebuilds == 0
    # the fleet gathered in one corner: every pair now needs its collision row
    gathered = 0.3 + 0.6 * np.array([[i % 3, i // 3] for i in range(sc.n_pursuers)], float)
    assert len(problem.pairs) < sc.n_pursuers * (sc.n_pursuers - 1) // 2
    sol = problem.solve(
        gathered, W[1:2], 1, problem.pack(gathered[None], x0[None, 12:]), (sc.lambdas, sc.f0s)
    )
    assert problem.rebuilds == 1
    assert len(problem.pairs) == sc.n_pursuers * (sc.n_pursuers - 1) // 2
    assert sol.record.status in st.CONVERGED
    p = sol.states[0]
    gaps = [np.linalg.norm(p[i] - p[j]) for i, j in problem.pairs]
    assert min(gaps) >= sc.collision_radius - 1e-6


def test_the_rule():
    """The paper's fleets keep the dense objective; a fleet of narrow sensors gets patches."""
    for name in ("paper_fig4.yaml", "paper_table1.yaml"):
        sc = pn.load_scenario(SCENARIOS / name)
        assert coverage_form(sc, sc.planner, CoverageObjective(sc), 1) == "dense"
    sc = pn.load_scenario(swarm(n=12, cells=200))
    assert coverage_form(sc, sc.planner, CoverageObjective(sc), 1) == "patches"
    dense = with_planner(sc, coverage="dense")
    assert coverage_form(dense, dense.planner, CoverageObjective(dense), 1) == "dense"


def test_patches_refused_with_inertia():
    sc = pn.load_scenario(double_integrator())
    assert coverage_form(sc, sc.planner, CoverageObjective(sc), 1, inertia=True) == "dense"
    sc = with_planner(sc, coverage="patches")
    with pytest.raises(pn.ScenarioError, match=r"^planner.coverage: patches are not offered"):
        coverage_form(sc, sc.planner, CoverageObjective(sc), 1, inertia=True)


def test_the_coverage_key_is_validated():
    with pytest.raises(
        pn.ScenarioError, match=r"^planner.coverage: must be one of auto, dense, patches"
    ):
        pn.load_scenario(swarm(coverage="sparse"))


def test_patches_keep_out_of_zones_as_the_dense_window_does():
    """The keep-out rows are the dense window's: the same plan around a disc the targets
    pull the fleet into, no position inside it."""
    d = swarm(n=6, cells=100, steps=4, solver="sqpmethod")
    d["region"]["keep_out"] = [{"disc": {"center": [3.3, 5.0], "radius": 0.8}}]
    base = pn.load_scenario(d)
    dense, _ = _plan(with_planner(base, coverage="dense"))
    patches, _ = _plan(with_planner(base, coverage="patches"))
    np.testing.assert_allclose(patches.states, dense.states, atol=1e-4)
    gap = np.linalg.norm(patches.states[..., :2] - [3.3, 5.0], axis=-1).min() - 0.8
    assert gap >= -1e-6


def test_an_episode_plans_the_same_whatever_ran_before_it():
    """A patch NLP grows its pairs during a run; the next run starts from the first ones
    again, so an episode's answer does not depend on what the process ran before (nor, on
    a campaign's workers, on where it ran)."""
    from pursuit_nlp import planner as planner_module
    from pursuit_nlp.episodes import EpisodeRunner

    sc = pn.load_scenario(swarm(n=6, cells=60, steps=6, coverage="patches", solver="sqpmethod"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner_module._PROBLEMS.__dict__.clear()  # no NLP from an earlier test
        alone = EpisodeRunner(sc).run(1, "closed")
        runner = EpisodeRunner(sc)
        for e in (0, 2, 3):
            runner.run(e, "closed")
        problem = runner.stepper.problem
        assert isinstance(problem, PatchWindowProblem) and problem.rebuilds >= 1
        after = runner.run(1, "closed")
    np.testing.assert_array_equal(after.positions, alone.positions)
    np.testing.assert_array_equal(after.detected, alone.detected)

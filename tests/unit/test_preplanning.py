"""The law's pre-planning (``preplanning.law_preplan``) equals ``law_step`` update by update.

``law_preplan`` replaced, in ``simulate.run``, ``preplan_iterations`` calls of
``planners.law_step`` at s_t = 0 with nothing spent; both call the same compiled cost kernels
and law, so the control points, costs and matrices must agree after any number of updates, for
every planner and both CRE prediction modes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.initial_paths import straight_path
from sensectl.planners import PlanningProblem, law_step, make_planner
from sensectl.preplanning import law_preplan as preplan

RTOL = 1e-12  # the same compiled arithmetic; only the call boundary differs
ITERATIONS = 40


def setup(prediction: str) -> tuple[PlanningProblem, np.ndarray, np.ndarray, np.ndarray]:
    config = RunConfig()
    config = replace(config, planner=replace(config.planner, prediction=prediction))
    problem = PlanningProblem.from_config(config)
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    ctrl = straight_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M)
    ctrl = ctrl + np.random.default_rng(3).normal(0.0, 0.3, ctrl.shape)
    info = np.linalg.inv(np.diag(np.asarray(config.initial.covariance, dtype=float)))
    return problem, ctrl, q_hat, info


@pytest.mark.parametrize(
    ("name", "prediction"),
    [("cre", "propagated"), ("cre", "sum"), ("og", "propagated"), ("random", "propagated")],
)
def test_preplan_equals_law_step_loop(name: str, prediction: str) -> None:
    problem, ctrl, q_hat, info = setup(prediction)
    planner = make_planner(name)
    pre = preplan(problem, planner, ctrl, q_hat, info, ITERATIONS)
    assert pre.done == ITERATIONS and not pre.diverged
    assert pre.ctrls.shape == (ITERATIONS + 1, problem.n_ctrl, 2)
    current = ctrl
    for k in range(ITERATIONS):
        np.testing.assert_allclose(pre.ctrls[k], current, rtol=RTOL, atol=RTOL)
        step = law_step(problem, planner, current, 0.0, q_hat, info, 0.0)
        if step.objective is None:
            assert np.isnan(pre.values[k]) and np.isnan(pre.matrices[k]).all()
        else:
            assert pre.values[k] == pytest.approx(step.objective.value, rel=RTOL)
            np.testing.assert_allclose(pre.matrices[k], step.objective.matrix, rtol=RTOL)
        current = step.ctrl
    np.testing.assert_allclose(pre.ctrls[-1], current, rtol=RTOL, atol=RTOL)
    np.testing.assert_allclose(pre.coherency_error, step.coherency_error, rtol=RTOL, atol=RTOL)
    # the law moved the points: the comparison is not between two copies of the input
    assert np.abs(pre.ctrls[-1] - ctrl).max() > 1e-3


def test_zero_iterations() -> None:
    problem, ctrl, q_hat, info = setup("propagated")
    pre = preplan(problem, make_planner("cre"), ctrl, q_hat, info, 0)
    assert pre.done == 0 and not pre.diverged
    np.testing.assert_array_equal(pre.ctrls[0], ctrl)
    np.testing.assert_array_equal(pre.coherency_error, np.zeros(3))


def test_non_finite_update_stops_the_loop() -> None:
    problem, ctrl, q_hat, info = setup("propagated")
    bad = ctrl.copy()
    bad[2] = np.nan
    pre = preplan(problem, make_planner("random"), bad, q_hat, info, 5)
    assert pre.diverged and pre.done == 0
    assert pre.ctrls.shape == (1, problem.n_ctrl, 2)

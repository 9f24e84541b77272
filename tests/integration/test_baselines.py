"""The baselines that separate the effects behind CRE's advantage: the constructibility-Gramian
planner ``cg`` and open-loop execution (``[planner] replan = false``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sensectl import simulate
from sensectl.config import RunConfig
from sensectl.core import ekf
from sensectl.initial_paths import straight_path
from sensectl.planners import PlanningProblem, from_params, make_planner, to_params
from sensectl.runresult import TIMING_COLUMNS
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
RTOL_FD = 1e-6  # central differences of the compiled cost (exact discrete gradient)
FD_STEP = 1e-6  # [m]


@pytest.fixture(scope="module")
def quick() -> RunConfig:
    return load_scenario(ROOT / "scenarios" / "quick.toml").to_config()


def _with(config: RunConfig, **planner: Any) -> RunConfig:
    return dataclasses.replace(config, planner=dataclasses.replace(config.planner, **planner))


def _same(a: dict[str, Any], b: dict[str, Any], skip: tuple[str, ...] = ()) -> bool:
    keys = [k for k in a if k not in TIMING_COLUMNS and k not in skip]
    return all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in keys)


def test_cg_is_cre_when_there_is_no_actuation_noise(quick: RunConfig) -> None:
    """With V = 0 the two predictions are one equation: the runs are identical."""
    noiseless = dataclasses.replace(
        quick, sensing=dataclasses.replace(quick.sensing, actuation_noise=(0.0, 0.0))
    )
    cre = simulate.run(noiseless, "cre", 1)
    cg = simulate.run(noiseless, "cg", 1)
    assert _same(cre.summary, cg.summary, skip=("planner",))
    for name in cre.timeseries:
        np.testing.assert_array_equal(cre.timeseries[name], cg.timeseries[name])


def test_cg_differs_from_cre_with_actuation_noise(quick: RunConfig) -> None:
    cre = simulate.run(quick, "cre", 1).summary
    cg = simulate.run(quick, "cg", 1).summary
    assert cre["preplan_value"] != cg["preplan_value"]


def test_cg_objective_is_the_noiseless_riccati_prediction_with_an_exact_gradient() -> None:
    config = RunConfig()
    problem = PlanningProblem.from_config(config)
    q_hat = np.asarray(config.initial.estimate)
    ctrl = straight_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M)
    ctrl = ctrl + np.random.default_rng(4).normal(0.0, 0.3, ctrl.shape)
    info = ekf.information(np.diag(np.asarray(config.initial.covariance)))
    cg, cre = make_planner("cg"), make_planner("cre")
    obj = cg.objective(problem, ctrl, 0.2, info)
    assert obj.value > cre.objective(problem, ctrl, 0.2, info).value  # noise loses information
    # the same as CRE on a problem whose V is 0
    noiseless = PlanningProblem.assemble(
        dataclasses.replace(problem.data(), V=np.zeros((2, 2))),
        n_ctrl=problem.n_ctrl, degree=problem.degree, cfg=problem.cfg,
    )
    ref = cre.objective(noiseless, ctrl, 0.2, info)
    assert obj.value == ref.value
    np.testing.assert_array_equal(obj.gradient, ref.gradient)
    p = to_params(ctrl)
    fd = np.empty_like(p)
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = FD_STEP
        hi = cg.objective(problem, from_params(p + e), 0.2, info).value
        lo = cg.objective(problem, from_params(p - e), 0.2, info).value
        fd[i] = (hi - lo) / (2.0 * FD_STEP)
    assert np.abs(obj.gradient - fd).max() <= RTOL_FD * np.abs(fd).max()


@pytest.mark.parametrize("planner", ["cre", "cg", "og", "random"])
def test_without_replanning_the_preplanned_path_is_executed(quick: RunConfig, planner: str) -> None:
    r = simulate.run(_with(quick, replan=False), planner, 1)
    assert r.summary["status"] == "ok", r.summary["reason"]
    np.testing.assert_array_equal(r.final_ctrl, r.preplanned_ctrl)
    assert (r.plan["t"] == 0.0).all()  # only pre-planning rows
    assert r.summary["iterations"] == len(r.plan["t"])
    assert np.isfinite(r.timeseries["coherency_pos"]).all()  # the coherency is still logged
    assert r.timeseries["coherency_pos"][-1] > 0.0
    if planner == "random":  # the seed's random path as drawn and scaled, without the law
        np.testing.assert_array_equal(r.final_ctrl, r.initial_ctrl)
        assert len(r.plan["t"]) == 0 and r.summary["preplan"] == "none"


def test_random_with_and_without_replanning_share_path_and_noise(quick: RunConfig) -> None:
    """The paired design: the same initial random path, the same noise streams; only the law
    differs, so the runs agree until the first update and then part."""
    on = simulate.run(quick, "random", 2)
    off = simulate.run(_with(quick, replan=False), "random", 2)
    np.testing.assert_array_equal(on.initial_ctrl, off.initial_ctrl)
    assert on.timeseries["x"][0] == off.timeseries["x"][0]
    assert on.summary["info_lambda_min"] != off.summary["info_lambda_min"]


@pytest.mark.parametrize("planner", ["cre", "cg", "random"])
def test_og_filter_choice_leaves_the_other_planners_alone(quick: RunConfig, planner: str) -> None:
    """``og_models_actuation_noise`` changes OG's filter only: every other planner's run is
    bit-identical across it (the ablation's grid relies on it)."""
    a = simulate.run(quick, planner, 0).summary
    b = simulate.run(_with(quick, og_models_actuation_noise=True), planner, 0).summary
    assert _same(a, b)

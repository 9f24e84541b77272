"""The pre-planning NLP: its gradients, the constraints its result keeps, how it compares with
the law's pre-plan, its fallback, and the offline optimum that bounds it."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sensectl import seeds, simulate
from sensectl.config import RunConfig
from sensectl.core import bspline, ekf
from sensectl.initial_paths import InfeasibleBudget, random_path, straight_path
from sensectl.planners import PlanningProblem, make_planner
from sensectl.preplanning import law_preplan, nlp_preplan, preplan
from sensectl.preplanning.nlp import (
    BETWEEN_SAMPLES_RTOL,
    ENERGY_RTOL,
    PreplanningNLP,
    solve,
)
from sensectl.preplanning.optimum import (
    SAME_PATH_DISTANCE,
    endpoint_optimum,
    offline_optimum,
    seed_starts,
    starts,
)
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
RTOL_FD = 1e-6  # central differences of the NLP's functions (exact gradients, smooth functions)
FD_STEP = 1e-6  # [m] on one variable
ATOL_COHERENCY = 1e-12  # the first control point and the heading are fixed by construction
REGULARITY_TOL = 1e-6  # |gamma'|^2 / delta_max^2 - 1 at the constraint's samples

Array = np.ndarray[Any, np.dtype[np.float64]]


def _setup(scenario: str, planner: str) -> tuple[RunConfig, PlanningProblem, PreplanningNLP]:
    config = load_scenario(ROOT / "scenarios" / f"{scenario}.toml").to_config()
    problem = PlanningProblem.from_config(config)
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    info = ekf.information(np.diag(np.asarray(config.initial.covariance, dtype=float)))
    nlp = PreplanningNLP(problem, make_planner(planner), q_hat, info,
                         config.planner.nlp_regularity_samples)
    return config, problem, nlp


def _straight(config: RunConfig, problem: PlanningProblem) -> Array:
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    return straight_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M)


def _random(config: RunConfig, problem: PlanningProblem, seed: int) -> Array:
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    rng = simulate.streams(config.seed, seed)[0]
    return random_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M, rng)


def _central(fun: Any, z: Array) -> Array:
    rows = []
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = FD_STEP
        rows.append((np.asarray(fun(z + e)) - np.asarray(fun(z - e))) / (2.0 * FD_STEP))
    return np.array(rows).T


@pytest.mark.parametrize("planner", ["cre", "og"])
def test_nlp_gradients_match_central_differences(planner: str) -> None:
    config, problem, nlp = _setup("table1", planner)
    z = nlp.z_of(_random(config, problem, 3))
    for fun, jac in (
        (lambda v: nlp.cost(v)[0], lambda v: nlp.cost(v)[1]),
        (nlp.energy_residual, nlp.energy_jacobian),
        (nlp.regularity, nlp.regularity_jacobian),
    ):
        exact, fd = np.asarray(jac(z)), _central(fun, z)
        scale = float(np.abs(fd).max())
        assert scale > 0.0
        assert float(np.abs(exact - fd).max()) <= RTOL_FD * max(scale, 1.0)


def test_variables_fix_the_start_and_its_heading() -> None:
    config, problem, nlp = _setup("table1", "cre")
    ctrl = nlp.ctrl_of(nlp.z_of(_random(config, problem, 1)))
    q_hat = np.asarray(config.initial.estimate)
    np.testing.assert_allclose(ctrl[0], q_hat[:2], atol=ATOL_COHERENCY)
    tangent = ctrl[1] - ctrl[0]
    assert math.atan2(tangent[1], tangent[0]) == pytest.approx(q_hat[2], abs=ATOL_COHERENCY)


@pytest.mark.parametrize("scenario", ["table1", "quick"])
@pytest.mark.parametrize("planner", ["cre", "og"])
def test_nlp_result_keeps_the_constraints_and_beats_the_law(scenario: str, planner: str) -> None:
    config, problem, nlp = _setup(scenario, planner)
    start = _straight(config, problem)
    result = solve(nlp, start, config.planner.nlp_max_iterations, config.planner.nlp_tolerance)
    assert result.success, result.message
    ctrl = result.ctrl
    q_hat = np.asarray(config.initial.estimate)
    # coherency at s = 0: position and heading
    np.testing.assert_allclose(ctrl[0], q_hat[:2], atol=ATOL_COHERENCY)
    d0 = bspline.evaluate(ctrl, problem.knots, problem.degree, np.array([0.0]), 1)[0]
    assert math.atan2(d0[1], d0[0]) == pytest.approx(q_hat[2], abs=1e-9)
    # energy, to the budget
    assert abs(nlp.energy_residual(nlp.z_of(ctrl))) <= ENERGY_RTOL
    # regularity: at the samples, and between them within the check's tolerance
    assert nlp.regularity(nlp.z_of(ctrl)).min() >= -REGULARITY_TOL
    assert nlp.slowest(ctrl) >= (1.0 - BETWEEN_SAMPLES_RTOL) * config.planner.delta_max
    # at least as good as the law's pre-plan from the same start
    law = law_preplan(problem, nlp.planner, start, q_hat, nlp.info,
                      config.planner.preplan_iterations)
    law_value = nlp.planner.objective(problem, law.result, 0.0, nlp.info)
    assert law_value is not None
    assert result.value >= law_value.value


def test_the_solver_failing_falls_back_to_the_law() -> None:
    """One SLSQP iteration cannot converge: the law's pre-plan is used, and the note says why."""
    config, problem, nlp = _setup("quick", "cre")
    problem = dataclasses.replace(
        problem, cfg=dataclasses.replace(problem.cfg, nlp_max_iterations=1)
    )
    start = _straight(config, problem)
    pre = nlp_preplan(problem, nlp.planner, [start], nlp.q_hat, nlp.info)
    law = law_preplan(problem, nlp.planner, start, nlp.q_hat, nlp.info,
                      problem.cfg.preplan_iterations)
    assert pre.method == "law"
    assert pre.note.startswith("NLP failed (SLSQP: Iteration limit reached")
    np.testing.assert_array_equal(pre.result, law.result)
    # ... and a run reports it in its summary
    cfg = load_scenario(ROOT / "scenarios" / "quick.toml").to_config()
    cfg = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, nlp_max_iterations=1))
    summary = simulate.run(cfg, "cre", 0).summary
    assert summary["status"] == "ok"
    assert summary["preplan"] == "law" and summary["preplan_note"].startswith("NLP failed")


def test_the_random_planner_is_preplanned_by_the_law() -> None:
    config, problem, _ = _setup("quick", "cre")
    random_planner = make_planner("random")
    info = ekf.information(np.diag(np.asarray(config.initial.covariance, dtype=float)))
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    pre = preplan(problem, random_planner, _straight(config, problem), q_hat, info)
    assert pre.method == "law" and pre.done == config.planner.preplan_iterations


def test_the_best_of_two_starts_is_kept() -> None:
    config, problem, nlp = _setup("table1", "cre")
    starts = [_random(config, problem, 0), _straight(config, problem)]
    values = [solve(nlp, s, 300, 1e-9).value for s in starts]
    pre = nlp_preplan(problem, nlp.planner, starts, nlp.q_hat, nlp.info)
    obj = nlp.planner.objective(problem, pre.result, 0.0, nlp.info)
    assert obj is not None and obj.value == pytest.approx(max(values), rel=1e-12)
    best_start = starts[int(np.argmax(values))]
    np.testing.assert_array_equal(pre.ctrls[0], nlp.ctrl_of(nlp.z_of(best_start)))


def test_offline_optimum_bounds_the_preplan_and_counts_distinct_optima() -> None:
    config, problem, nlp = _setup("table1", "cre")
    straight = _straight(config, problem)
    pre = solve(nlp, straight, 300, 1e-9)
    starts = [straight, straight + 1e-4, _random(config, problem, 0), _random(config, problem, 5)]
    opt = offline_optimum(problem, nlp.planner, nlp.q_hat, nlp.info, starts, pre.ctrl, pre.value)
    assert opt.value >= pre.value
    groups = opt.table["group"]
    assert groups[0] == groups[1]  # two starts 0.1 mm apart reach the same optimum
    assert opt.distinct == len(set(groups[np.isfinite(groups)].tolist()))
    best = np.nanmax(opt.table["value"])
    assert opt.value == max(best, pre.value)
    # optima of different groups are more than SAME_PATH_DISTANCE apart
    grid = np.linspace(0.0, 1.0, 200)
    n = problem.n_ctrl
    ctrls = {
        int(g): np.array([[opt.table[f"ctrl_{a}_{j + 1}"][i] for a in "xy"] for j in range(n)])
        for i, g in enumerate(groups) if np.isfinite(g)
    }
    curves = [bspline.evaluate(c, problem.knots, problem.degree, grid) for c in ctrls.values()]
    for i in range(len(curves)):
        for j in range(i):
            assert np.hypot(*(curves[i] - curves[j]).T).max() > SAME_PATH_DISTANCE


def test_the_optimum_moves_no_other_stream() -> None:
    """With the offline optimum on, a run's every other number is the same (its random starts
    come from their own stream, purpose 3), and two runs give the same optimum."""
    base = load_scenario(ROOT / "scenarios" / "quick.toml").to_config()
    on = dataclasses.replace(base, planner=dataclasses.replace(base.planner, optimum_starts=4))
    off = simulate.run(base, "cre", 2).summary
    a = simulate.run(on, "cre", 2)
    b = simulate.run(on, "cre", 2)
    extra = {"optimum_value", "preplan_gap", "optimum_distinct", "wall_s", "ms_per_iteration"}
    for key, value in off.items():
        if key not in extra:
            assert a.summary[key] == value or (value != value and a.summary[key] != a.summary[key])
    assert math.isnan(off["optimum_value"])
    assert a.summary["optimum_value"] >= a.summary["preplan_value"]
    assert a.summary["optimum_value"] == b.summary["optimum_value"]
    assert a.optimum is not None and len(a.optimum["value"]) == 4
    assert a.optimum_ctrl is not None
    # seed_starts draws the run's starts: the optimum from them is the run's, start by start
    problem = PlanningProblem.from_config(on)
    q_hat = np.asarray(on.initial.estimate, dtype=float)
    info = ekf.information(np.diag(np.asarray(on.initial.covariance, dtype=float)))
    drawn = seed_starts(on, problem, 2, 4)
    assert drawn.skipped == "" and len(drawn.paths) == 4
    again = offline_optimum(problem, make_planner("cre"), q_hat, info, drawn.paths,
                            a.preplanned_ctrl, a.summary["preplan_value"])
    for column in ("value", "evaluations", "ctrl_x_3", "ctrl_y_5"):
        np.testing.assert_array_equal(again.table[column], a.optimum[column])


def test_a_random_path_the_budget_cannot_pay_for_ends_only_the_runs_that_use_it() -> None:
    """With M = I at r = 0.05 the budget buys 0.55 m of path, less than a random path's turns
    cost: the straight-start planners run (the optimum starts skip the infeasible draws), the
    random planner fails with the reason."""
    base = load_scenario(ROOT / "scenarios" / "table1.toml").to_config()
    config = dataclasses.replace(
        base, robot=dataclasses.replace(base.robot, wheel_radius=0.05),
        path=dataclasses.replace(base.path, energy_units="wheel"),
        planner=dataclasses.replace(base.planner, optimum_starts=3))
    problem = PlanningProblem.from_config(config)
    with pytest.raises(InfeasibleBudget):
        _random(config, problem, 0)
    straight = _straight(config, problem)
    paths = starts(config, problem, straight, None, np.random.default_rng(0), 3)
    assert len(paths) == 3 and paths[0] is not None
    np.testing.assert_array_equal(paths[0], straight)
    # when no draw is feasible, the straight guess alone
    broke = dataclasses.replace(config, path=dataclasses.replace(config.path, energy=0.2))
    assert len(starts(broke, problem, straight, None, np.random.default_rng(0), 3)) == 1
    cre = simulate.run(config, "cre", 0)
    assert cre.summary["status"] == "ok", cre.summary["reason"]
    assert cre.summary["optimum_value"] >= cre.summary["preplan_value"]
    with pytest.raises(InfeasibleBudget):
        simulate.run(config, "random", 0)
    # a caller without a run draws the same starts, and is told why the seed's path is not one
    drawn = seed_starts(config, problem, 0, 3)
    assert "seed 0's random path is not a start" in drawn.skipped
    assert "cannot pay for the random path's turns" in drawn.skipped
    as_run = starts(config, problem, straight, None,
                    seeds.stream(config.seed, 0, seeds.PURPOSE_OPTIMUM), 3)
    assert len(drawn.paths) == len(as_run) == 3
    for mine, theirs in zip(drawn.paths, as_run, strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_the_endpoint_study_skips_a_random_path_the_budget_cannot_pay_for() -> None:
    """The report's endpoint study under the infeasible budget above (it raised
    InfeasibleBudget): rows for every pair, from the starts that could be drawn, and the reason
    the seed's path is missing."""
    from sensectl.report.paper_fit import endpoint_study

    scenario = load_scenario(ROOT / "scenarios" / "table1.toml").with_overrides(
        {"robot.wheel_radius": 0.05, "path.energy_units": "wheel"})
    study = endpoint_study(scenario.resolved(), starts=2)
    assert len(study) == 4
    assert (study["starts"] == 2).all()
    assert study["note"].str.contains("cannot pay for the random path's turns").all()
    # (SLSQP does not converge on this tight budget: best_J is NaN there, not a crash)
    assert {"best_J", "best_J_ending_there", "ratio"} <= set(study.columns)


def test_the_solve_does_not_depend_on_the_process_blas_threads() -> None:
    """SLSQP's iterates depend on BLAS's thread count at the rounding level; the solve runs on
    one thread whatever the process set, so every process gets the same pre-plan."""
    from threadpoolctl import threadpool_limits

    config, problem, nlp = _setup("table1", "cre")
    start = _random(config, problem, 2)
    results = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            fresh = PreplanningNLP(problem, nlp.planner, nlp.q_hat, nlp.info,
                                   config.planner.nlp_regularity_samples)
            results.append(solve(fresh, start, 300, 1e-9))
    np.testing.assert_array_equal(results[0].ctrl, results[1].ctrl)
    assert results[0].value == results[1].value


def test_an_endpoint_constrained_optimum_ends_there_and_is_bounded_by_the_free_one() -> None:
    from sensectl.preplanning.optimum import END_TOLERANCE

    config, problem, nlp = _setup("table1", "cre")
    straight = _straight(config, problem)
    starts = [straight, _random(config, problem, 0), _random(config, problem, 1)]
    target = np.array([-2.875, -4.727])  # where the paper's CRE path ends
    value, ctrl = endpoint_optimum(problem, nlp.planner, nlp.q_hat, nlp.info, target, starts)
    assert ctrl is not None and np.isfinite(value)
    end = bspline.evaluate(ctrl, problem.knots, problem.degree, np.array([1.0]))[0]
    assert float(np.abs(end - target).max()) <= END_TOLERANCE
    assert not nlp.violation(ctrl)
    free = max(solve(nlp, s, 300, 1e-9).value for s in starts)
    assert value < free


#: The endpoint path keeps at least this fraction of keep_out from the markers on a fine grid
#: (the constraint holds at the NLP's samples; seen: 0.9998 between them).
ENDPOINT_KEEP_OUT_FRACTION = 0.98


def _closest_approach(problem: PlanningProblem, ctrl: Array) -> float:
    path = bspline.evaluate(ctrl, problem.knots, problem.degree, np.linspace(0.0, 1.0, 2000))
    m = problem.markers
    return float(np.hypot(path[:, None, 0] - m[None, :, 0], path[:, None, 1] - m[None, :, 1]).min())


def test_an_endpoint_constrained_optimum_keeps_out_of_singular_markers() -> None:
    """Bearings (singular at the markers, keep_out 0.5 m) and an end 0.8 m beside a marker: the
    endpoint optimum keeps the radius, as the pre-plan does; without keep_out the same optimum
    cuts inside it (seen: 0.33 m), so the radius is what holds the path off."""
    scenario = load_scenario(ROOT / "scenarios" / "sensors.toml")
    config = {s.markers.model: s for _, _, s in scenario.grid_points()}["bearing"].to_config()
    target = np.array([0.0, -1.8])
    approach = {}
    for keep_out in (config.sensing.keep_out, 0.0):
        cfg = dataclasses.replace(config, sensing=dataclasses.replace(config.sensing,
                                                                      keep_out=keep_out))
        problem = PlanningProblem.from_config(cfg)
        q_hat = np.asarray(cfg.initial.estimate, dtype=float)
        info = ekf.information(np.diag(np.asarray(cfg.initial.covariance, dtype=float)))
        paths = seed_starts(cfg, problem, 0, 4).paths
        value, ctrl = endpoint_optimum(problem, make_planner("cre"), q_hat, info, target, paths)
        assert ctrl is not None and np.isfinite(value)
        approach[keep_out] = _closest_approach(problem, ctrl)
    keep_out = config.sensing.keep_out
    assert approach[keep_out] >= ENDPOINT_KEEP_OUT_FRACTION * keep_out
    assert approach[0.0] < ENDPOINT_KEEP_OUT_FRACTION * keep_out


def test_every_solve_of_the_endpoint_optimum_is_the_preplans(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The endpoint optimum solves through :func:`solve` (its BLAS thread, keep-out, bound and
    options), the end being its one extra constraint; and its result does not depend on the
    process's BLAS threads."""
    from threadpoolctl import threadpool_limits

    from sensectl.preplanning import nlp as nlp_module
    from sensectl.preplanning import optimum

    config, problem, nlp = _setup("table1", "cre")
    starts = [_straight(config, problem), _random(config, problem, 0)]
    target = np.array([-2.875, -4.727])
    calls: list[int] = []
    guarded: list[bool] = []
    real_solve, real_guard = optimum.solve, nlp_module._one_blas_thread

    def counting(*args: Any, **kwargs: Any) -> Any:
        calls.append(len(kwargs.get("extra", ())))
        return real_solve(*args, **kwargs)

    def guard() -> Any:
        guarded.append(True)
        return real_guard()

    monkeypatch.setattr(optimum, "solve", counting)
    monkeypatch.setattr(nlp_module, "_one_blas_thread", guard)
    results = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            results.append(endpoint_optimum(problem, nlp.planner, nlp.q_hat, nlp.info, target,
                                            starts))
    assert calls == [1] * (2 * len(starts)) and len(guarded) == len(calls)
    assert results[0][1] is not None and results[1][1] is not None
    assert results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])

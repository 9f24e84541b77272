"""The closed loop on the quick scenario: determinism, shared random streams, the budget, the
coherency task, the results contract, and failures that stay local."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from sensectl import simulate
from sensectl.config import PLANNER_NAMES, RunConfig
from sensectl.core.ekf import Belief
from sensectl.runresult import SUMMARY_COLUMNS, TIMING_COLUMNS, plan_columns, timeseries_columns
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
RTOL_BUDGET = 0.005  # issue: every planner spends the budget within 0.5 %
COHERENCY_MAX = 0.25  # [m] the spline at s_t stays near the estimate after the first second
RTOL_ENERGY_CLOSE = 1e-8  # J moves this little when the NLP's energy residual is closed
COHERENCY_THETA_MAX = 0.5  # [rad] ... and its heading near the estimated heading


@pytest.fixture(scope="module")
def quick() -> RunConfig:
    return load_scenario(ROOT / "scenarios" / "quick.toml").to_config()


@pytest.fixture(scope="module")
def runs(quick: RunConfig) -> dict[str, simulate.RunResult]:
    return {p: simulate.run(quick, p, 1) for p in PLANNER_NAMES}


def _comparable(summary: dict[str, object]) -> dict[str, object]:
    return {k: v for k, v in summary.items() if k not in TIMING_COLUMNS}


@pytest.mark.parametrize("planner", PLANNER_NAMES)
def test_every_planner_conforms(
    runs: dict[str, simulate.RunResult], quick: RunConfig, planner: str
) -> None:
    """One shared conformance check per registered planner: contract, finiteness, budget."""
    r = runs[planner]
    s = r.summary
    assert tuple(s) == SUMMARY_COLUMNS
    assert s["status"] == "ok", s["reason"]
    assert s["planner"] == planner and s["seed"] == 1
    assert tuple(r.timeseries) == timeseries_columns(2)
    assert tuple(r.plan) == plan_columns(quick.path.control_points)
    n = len(r.timeseries["t"])
    assert all(len(v) == n for v in r.timeseries.values())
    assert np.all(np.diff(r.timeseries["t"]) > 0)
    assert r.timeseries["s"][-1] == pytest.approx(1.0)
    assert abs(s["energy"] - quick.path.energy) <= RTOL_BUDGET * quick.path.energy
    for key in ("info_lambda_min", "info_lambda_max", "cov_trace", "nees", "actual_cov_trace"):
        assert math.isfinite(s[key]) and s[key] > 0
    assert s["coherency_max"] < COHERENCY_MAX
    assert s["min_speed_ratio"] > 1.0  # |gamma'(s)| never reached the regularity threshold
    assert s["iterations"] == len(r.plan["t"])
    pre = int((r.plan["t"] == 0.0).sum())  # pre-planning rows: all at t0, then one per update
    assert 1 <= pre < s["iterations"]
    expected = "law" if planner == "random" else quick.planner.preplan
    assert s["preplan"] == expected and s["preplan_note"] == ""


def test_same_inputs_same_numbers(quick: RunConfig, runs: dict[str, simulate.RunResult]) -> None:
    again = simulate.run(quick, "cre", 1)
    assert _comparable(again.summary) == _comparable(runs["cre"].summary)
    for key, values in runs["cre"].timeseries.items():
        np.testing.assert_array_equal(again.timeseries[key], values)


def test_planners_of_a_seed_share_the_initial_random_path_and_noise(quick: RunConfig) -> None:
    cfg = dataclasses.replace(quick, path=dataclasses.replace(quick.path, initial="random"))
    a = simulate.run(cfg, "cre", 2)
    b = simulate.run(cfg, "random", 2)
    np.testing.assert_array_equal(a.initial_ctrl, b.initial_ctrl)
    other_seed = simulate.run(cfg, "random", 0)
    assert not np.allclose(other_seed.initial_ctrl, b.initial_ctrl)
    # the same standard-normal streams: the first measurement noise is identical
    za = a.timeseries["z_1"][1] - np.sum(
        (np.array([a.timeseries["x"][1], a.timeseries["y"][1]]) - np.array(cfg.sensing.markers[0]))
        ** 2
    )
    zb = b.timeseries["z_1"][1] - np.sum(
        (np.array([b.timeseries["x"][1], b.timeseries["y"][1]]) - np.array(cfg.sensing.markers[0]))
        ** 2
    )
    assert za == pytest.approx(zb, rel=1e-9)


def test_streams_derive_from_seed_sequence_only() -> None:
    a = [g.standard_normal(3) for g in simulate.streams(7, 3)]
    b = [g.standard_normal(3) for g in simulate.streams(7, 3)]
    c = [g.standard_normal(3) for g in simulate.streams(7, 4)]
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        assert not np.allclose(x, z)
    assert not np.allclose(a[1], a[2])  # purposes are independent streams


def test_optimisers_improve_their_own_prediction(
    runs: dict[str, simulate.RunResult], quick: RunConfig
) -> None:
    for planner in ("cre", "og"):
        plan = runs[planner].plan
        cost = plan["cost"][plan["t"] == 0.0]
        assert cost[-1] > cost[0]  # pre-planning ascends the planner's own measure
        # ... to the path it starts on (the NLP's last iterate, closed onto the budget)
        assert runs[planner].summary["preplan_value"] >= cost[-1] * (1.0 - RTOL_ENERGY_CLOSE)
    assert np.isnan(runs["random"].plan["cost"]).all()


def test_time_cap_gives_timeout(quick: RunConfig) -> None:
    cfg = dataclasses.replace(quick, simulation=dataclasses.replace(quick.simulation, time_cap=0.5))
    r = simulate.run(cfg, "random", 0)
    assert r.summary["status"] == "timeout"
    assert "time cap" in r.summary["reason"]
    assert r.timeseries["t"][-1] == pytest.approx(0.5, abs=quick.simulation.dt)


def test_non_finite_numbers_end_the_run_as_diverged(
    quick: RunConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sensectl import planners

    real = planners.CREPlanner.objective

    def poisoned(self, problem, ctrl, s_t, info):  # type: ignore[no-untyped-def]
        out = real(self, problem, ctrl, s_t, info)
        if s_t > 0.3:
            return planners.Objective(1.0, np.full_like(out.gradient, np.nan), out.matrix)
        return out

    monkeypatch.setattr(planners.CREPlanner, "objective", poisoned)
    r = simulate.run(quick, "cre", 0)
    assert r.summary["status"] == "diverged"
    assert "non-finite" in r.summary["reason"]
    assert r.timeseries["s"][-1] < 1.0


def test_warm_up_runs_every_planner(monkeypatch: pytest.MonkeyPatch) -> None:
    """The fork server's warm-up (``sensectl.warmup``) swallows errors so that the server
    always starts; this is where one would show."""
    seen: list[str] = []
    real_run = simulate.run

    def run(config: RunConfig, planner: str, seed: int) -> simulate.RunResult:
        result = real_run(config, planner, seed)
        seen.append(planner)
        assert result.summary["status"] == "timeout"  # the tiny run stops at its time cap
        assert len(result.timeseries["t"]) >= 2  # ... after a few steps of the loop
        return result

    monkeypatch.setattr(simulate, "run", run)
    simulate.warm_up()
    assert sorted(seen) == sorted(PLANNER_NAMES)


def test_coherency_theta_max_is_the_heading_error_over_the_scored_rows(
    runs: dict[str, simulate.RunResult], quick: RunConfig
) -> None:
    """``coherency_theta_max`` = max |q_gamma,theta - theta_hat| over the rows that score the
    coherency task (after the first second, while re-planning), like ``coherency_max``."""
    budget = quick.path.energy
    for r in runs.values():
        ts = r.timeseries
        scored = (ts["t"] > simulate.COHERENCY_SCORED_AFTER) & (
            ts["energy"] < (1.0 - simulate.FINAL_PLAN_FRACTION) * budget
        )
        assert scored.any()
        heading = np.abs(ts["coherency_theta"][scored])
        assert r.summary["coherency_theta_max"] == float(heading.max())
        assert r.summary["coherency_max"] == float(ts["coherency_pos"][scored].max())
        assert 0.0 < r.summary["coherency_theta_max"] < COHERENCY_THETA_MAX


def test_a_programming_error_is_not_called_diverged(
    quick: RunConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Only numerical trouble is ``diverged``: any other exception propagates from the run, and
    the sweep's worker writes it as ``failed`` with the exception's type and message."""
    from sensectl import planners
    from sensectl.sweep import plan_tasks, run_task

    def broken(self, problem, ctrl, s_t, info):  # type: ignore[no-untyped-def]
        raise ValueError("a bug in a planner")

    monkeypatch.setattr(planners.CREPlanner, "objective", broken)
    with pytest.raises(ValueError, match="a bug in a planner"):
        simulate.run(quick, "cre", 0)
    task = next(t for t in plan_tasks(load_scenario(ROOT / "scenarios" / "quick.toml"), ["cre"],
                                      [0]))
    row = run_task(task)
    assert isinstance(row, dict)
    assert row["status"] == "failed"
    assert row["reason"] == "ValueError: a bug in a planner"


def test_a_singular_matrix_is_diverged(quick: RunConfig, monkeypatch: pytest.MonkeyPatch) -> None:
    from sensectl.core import ekf

    def singular(P: np.ndarray) -> np.ndarray:
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(ekf, "information", singular)
    r = simulate.run(quick, "cre", 0)
    assert r.summary["status"] == "diverged"
    assert r.summary["reason"].startswith("LinAlgError at t = 0.000 s (Singular matrix)")


def _state(ctrl: np.ndarray, **fields: float) -> simulate.LoopState:
    eye = np.eye(3)
    return simulate.LoopState(
        t=1.0, s=0.0, k=100, q=np.zeros(3), belief=Belief(np.zeros(3), eye), P_cons=eye,
        P_act=eye, ctrl=ctrl, energy_spent=0.0, u=np.zeros(2), z=np.zeros(2),
        coherency=np.zeros(3), min_speed=1.0, **fields)


def test_a_non_finite_prediction_names_its_likely_cause(quick: RunConfig) -> None:
    """The reason of a diverged run says which singularity the plan met: a marker whose
    bearing is singular on the path, a vanishing path speed, or a jump of the last update."""
    bearing = dataclasses.replace(
        quick, sensing=dataclasses.replace(quick.sensing, models=("bearing", "bearing")))
    problem = simulate.Loop.of(bearing, "cre").problem
    marker = problem.markers[0]
    n = problem.n_ctrl
    through = np.column_stack([np.linspace(marker[0] - 5.0, marker[0] + 5.0, n),
                               np.full(n, marker[1])])
    reason = simulate._singularity(problem, _state(through))
    assert re.match(r"the plan passes 0\.0\d\d m from marker 1, whose", reason), reason
    # away from the markers, every control point at one place: gamma'(s) = 0 everywhere
    still = np.repeat(through[:1] + [0.0, 30.0], n, axis=0)
    reason = simulate._singularity(problem, _state(still))
    assert reason.startswith("the plan's speed |gamma'(s)| falls to 0")
    reason = simulate._singularity(problem, _state(through + [0.0, 30.0], last_move=22.0,
                                                   last_regularity=900.0))
    assert "moved a control point by 22 m" in reason and "U = 900" in reason
    assert simulate._singularity(problem, _state(through + [0.0, 30.0])).startswith(
        "no marker within reach")


def test_the_papers_wheel_radius_runs_to_the_end() -> None:
    """r = 1 m makes the heading noise ~7 rad^2/s: the estimate jumps, coherency bends the plan
    and |gamma'| nears delta_min, where an unsaturated regularity step -K2 U (U ~ 4e3) once
    moved a control point by 6 km. With the saturated rate the run ends ok on budget."""
    table1 = load_scenario(ROOT / "scenarios" / "table1.toml").to_config()
    config = dataclasses.replace(
        table1,
        robot=dataclasses.replace(table1.robot, wheel_radius=1.0),
        path=dataclasses.replace(table1.path, energy_weight=(1.0, 1.0)),  # M = r^2 I
        planner=dataclasses.replace(table1.planner, horizon_steps=800, optimum_starts=0),
    )
    r = simulate.run(config, "cre", 0)
    assert r.summary["status"] == "ok", r.summary["reason"]
    assert abs(r.summary["energy"] - config.path.energy) / config.path.energy < 1e-2

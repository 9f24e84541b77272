"""The closed loop over the augmented state (active SLAM): estimated markers in the state, their
truth from the seed's stream 4, the measures of each objective block, the results contract in
n dimensions, and the paper's problem untouched.

A small version of ``scenarios/active-slam.toml`` (coarser horizon, law pre-planning): the
numbers are not the study's, the invariants are.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sensectl import seeds, simulate
from sensectl.config import RunConfig
from sensectl.core import bspline
from sensectl.core.ekf import Belief
from sensectl.planners import PlanningProblem
from sensectl.runlog import RunLog
from sensectl.runresult import SUMMARY_COLUMNS, timeseries_columns
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PLANNERS = ("cre", "og", "cg", "random")
LANDMARKS = (2, 3, 4)  # the scenario's estimated markers (0-based)
N = 3 + 2 * len(LANDMARKS)
RTOL_BUDGET = 0.005  # every planner spends the budget within 0.5 % (as in test_closed_loop)
SEEDS_TRUTH = 200  # draws of the truth stream whose spread is checked against the prior
SPREAD_RTOL = 0.25  # the sample variance of 400 N(0, 1) draws is within 25 % of 1 (~3.5 sigma)


@pytest.fixture(scope="module")
def config() -> RunConfig:
    base = load_scenario(ROOT / "scenarios" / "active-slam.toml").to_config()
    planner = dataclasses.replace(base.planner, horizon_steps=40, quadrature_nodes=60,
                                  preplan="law", preplan_iterations=50, period=0.05)
    return dataclasses.replace(base, planner=planner,
                               simulation=dataclasses.replace(base.simulation, dt=0.05))


@pytest.fixture(scope="module")
def runs(config: RunConfig) -> dict[str, simulate.RunResult]:
    return {p: simulate.run(config, p, 0) for p in PLANNERS}


@pytest.mark.parametrize("planner", PLANNERS)
def test_every_planner_runs_over_the_augmented_state(
    runs: dict[str, simulate.RunResult], config: RunConfig, planner: str
) -> None:
    r = runs[planner]
    s = r.summary
    assert tuple(s) == SUMMARY_COLUMNS
    assert s["status"] == "ok", s["reason"]
    assert s["state_dim"] == N
    assert tuple(r.timeseries) == timeseries_columns(10, LANDMARKS)  # 5 range-bearing markers
    assert abs(s["energy"] - config.path.energy) <= RTOL_BUDGET * config.path.energy
    prior = config.sensing.prior[LANDMARKS[0]]
    for key in ("landmark_err_rms", "landmark_cov_lambda_max", "landmark_area_3sigma",
                "filter_landmark_cov_lambda_max", "actual_landmark_cov_lambda_max", "nees"):
        assert math.isfinite(s[key]) and s[key] > 0, key
    # the measurements made the map more certain than its prior, and the filter says so too
    assert s["landmark_cov_lambda_max"] < prior
    assert s["filter_landmark_cov_lambda_max"] < prior
    assert s["landmark_area_3sigma"] < 9.0 * math.pi * prior
    ts = r.timeseries
    for i in LANDMARKS:
        j = i + 1
        assert ts[f"marker_{j}_x_hat"][0] == config.sensing.markers[i][0]  # starts at nominal
        assert ts[f"marker_{j}_P_xx"][0] == prior
        assert ts[f"marker_{j}_P_xx"][-1] < prior
        assert np.ptp(ts[f"marker_{j}_x"]) == 0.0  # the truth is static


def test_the_map_is_the_seeds_not_the_planners(
    runs: dict[str, simulate.RunResult], config: RunConfig
) -> None:
    """Every planner of a seed meets the same true map (drawn from stream 4), around the
    nominal positions with the prior's spread."""
    truth = simulate.true_landmarks(config, 0)
    for r in runs.values():
        for j, i in enumerate(LANDMARKS):
            assert r.timeseries[f"marker_{i + 1}_x"][0] == truth[j, 0]
            assert r.timeseries[f"marker_{i + 1}_y"][0] == truth[j, 1]
    nominal = np.asarray(config.sensing.markers)[list(LANDMARKS)]
    draws = np.stack([simulate.true_landmarks(config, k) for k in range(SEEDS_TRUTH)])
    z = (draws - nominal) / math.sqrt(config.sensing.prior[LANDMARKS[0]])
    assert abs(np.var(z[:, 0, :]) - 1.0) < SPREAD_RTOL
    assert not np.array_equal(draws[0], draws[1])
    xi = seeds.stream(config.seed, 0, seeds.PURPOSE_TRUTH).standard_normal(nominal.shape)
    std = math.sqrt(config.sensing.prior[LANDMARKS[0]])
    np.testing.assert_array_equal(draws[0], nominal + std * xi)


def test_estimating_markers_moves_no_other_stream(config: RunConfig) -> None:
    """The truth's stream is its own: the seed's initial random path and noise draws are those
    of the same scenario with every marker known."""
    known = dataclasses.replace(config, sensing=dataclasses.replace(config.sensing,
                                                                    estimated=()))
    for purpose in (seeds.PURPOSE_PATH, seeds.PURPOSE_ACTUATION, seeds.PURPOSE_MEASUREMENT):
        a = seeds.stream(config.seed, 3, purpose).standard_normal(5)
        b = seeds.stream(known.seed, 3, purpose).standard_normal(5)
        np.testing.assert_array_equal(a, b)
    loop_a = simulate.Loop.of(config, "random")
    loop_b = simulate.Loop.of(known, "random")
    rng_a = seeds.stream(config.seed, 3, seeds.PURPOSE_PATH)
    rng_b = seeds.stream(known.seed, 3, seeds.PURPOSE_PATH)
    np.testing.assert_array_equal(simulate._initial_guesses(loop_a, rng_a)[2],
                                  simulate._initial_guesses(loop_b, rng_b)[2])


def test_the_objective_chooses_the_block(config: RunConfig) -> None:
    """The three objectives measure three different blocks of the same prediction: at the same
    path, J differs; 'robot' at n = 9 is the Schur complement's criterion, not the 3 x 3
    corner's."""
    values = {}
    for objective in ("robot", "landmarks", "full"):
        cfg = dataclasses.replace(config, planner=dataclasses.replace(config.planner,
                                                                      objective=objective))
        loop = simulate.Loop.of(cfg, "cre")
        state = simulate._initial_state(cfg, simulate._initial_guesses(
            loop, seeds.stream(cfg.seed, 0, seeds.PURPOSE_PATH))[2], 10, loop.landmarks)
        info = np.linalg.inv(state.belief.cov)
        obj = loop.planner.objective(loop.problem, state.ctrl, 0.0, info)
        assert obj is not None and obj.matrix.shape == (N, N)
        values[objective] = obj.value
        assert np.all(np.isfinite(obj.gradient))
    assert len(set(values.values())) == 3


def test_an_estimate_moves_the_markers_the_measures_see(config: RunConfig) -> None:
    """``PlanningProblem.at``: the rows of an estimated marker at its estimate, the known ones
    where they are; the problem without estimated markers is returned as it is."""
    problem = PlanningProblem.from_config(config)
    mean = np.arange(N, dtype=float)
    placed = problem.at(mean)
    rows = problem.state.slots if problem.state is not None else None
    assert rows is not None
    for row, slot in enumerate(rows.tolist()):
        expected = problem.markers[row] if slot < 0 else mean[3 + 2 * slot : 5 + 2 * slot]
        np.testing.assert_array_equal(placed.markers[row], expected)
    np.testing.assert_array_equal(problem.markers, PlanningProblem.from_config(config).markers)
    plain = PlanningProblem.from_config(RunConfig())
    assert plain.at(np.zeros(3)) is plain and plain.state is None


def test_an_estimate_on_the_plan_suspends_the_ascent(config: RunConfig) -> None:
    """An estimated marker whose estimate lands on the plan (its prior is 1 m; no planner can
    foresee where the first measurements put it) makes the prediction singular there: the
    update runs without the information task, and the keep-out barrier moves the path off it.
    A *known* marker on the plan still ends the run, with the reason."""
    loop = simulate.Loop.of(config, "cre")
    problem = loop.problem
    ctrl = simulate._initial_guesses(loop, seeds.stream(config.seed, 0, seeds.PURPOSE_PATH))[2]
    start = simulate._initial_state(config, ctrl, 10, loop.landmarks)
    on_plan = bspline.evaluate(ctrl, problem.knots, problem.degree, np.array([0.5]))[0]
    mean = start.belief.mean.copy()
    mean[5:7] = on_plan  # slot 1: marker 4
    state = start._replace(belief=Belief(mean, start.belief.cov))
    log = RunLog(10, problem.n_ctrl, LANDMARKS, loop.landmarks)
    moved, reason = simulate._replan(loop, state, log)
    assert reason == "" and log.ascent_suspended == 1
    assert not np.array_equal(moved.ctrl, ctrl)  # the law still ran (coherency, barrier, energy)
    known = dataclasses.replace(config.sensing, markers=(*config.sensing.markers[:4],
                                                         tuple(on_plan)),
                                estimated=(False, False, True, True, False))
    loop_known = simulate.Loop.of(dataclasses.replace(config, sensing=known), "cre")
    start = simulate._initial_state(loop_known.config, ctrl, 10, loop_known.landmarks)
    _, reason = simulate._replan(loop_known, start, RunLog(10, problem.n_ctrl))
    assert reason.startswith("the planner's predicted information is not finite"), reason
    assert "from marker 5" in reason

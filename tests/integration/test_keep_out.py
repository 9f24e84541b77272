"""The keep-out barrier in the closed loop: a bearing run of CRE that, without the barrier,
steered its path into a marker and diverged there (``sensors.toml``, bearing, seed 1: "the plan
passes 0.000 m from marker 2") keeps its executed trajectory and its final plan away from the
markers with it, and ends ok on budget."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sensectl import simulate
from sensectl.config import RunConfig
from sensectl.core import bspline
from sensectl.planners import PlanningProblem
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SEED = 1  # a seed whose CRE bearing run diverged at a marker before the barrier
RTOL_BUDGET = 0.005  # every planner spends the budget within 0.5 %
#: The final plan stays at least this fraction of keep_out from every marker (the barrier is a
#: soft potential under the coherency task, so the path may graze the radius, not cross it far).
KEEP_OUT_FRACTION = 0.9
PLAN_SAMPLES = 2000  # points of [0, 1] where the final plan's distance is measured


@pytest.fixture(scope="module")
def bearing() -> RunConfig:
    scenario = load_scenario(ROOT / "scenarios" / "sensors.toml")
    points = {s.markers.model: s for _, _, s in scenario.grid_points()}
    return points["bearing"].to_config()


def _distances(r: simulate.RunResult) -> tuple[float, float]:
    """The smallest distance to a marker of the executed trajectory and of the final plan.

    The executed trajectory as the robot knows it, its estimate: the plan is drawn in estimated
    coordinates (the coherency task ties gamma(s_t) to q_hat), and the bearings' EKF is
    singular where the estimate meets a marker (the true pose is metres off with bearings).
    """
    m = r.markers
    ts = r.timeseries
    executed = np.hypot(ts["x_hat"][:, None] - m[None, :, 0],
                        ts["y_hat"][:, None] - m[None, :, 1])
    plan = bspline.evaluate(r.final_ctrl, r.knots, r.degree, np.linspace(0.0, 1.0, PLAN_SAMPLES))
    planned = np.hypot(plan[:, None, 0] - m[None, :, 0], plan[:, None, 1] - m[None, :, 1])
    return float(executed.min()), float(planned.min())


def test_cre_keeps_its_bearing_path_out_of_the_markers(
    bearing: RunConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    with_barrier = simulate.run(bearing, "cre", SEED)
    s = with_barrier.summary
    assert s["status"] == "ok", s["reason"]
    assert abs(s["energy"] - bearing.path.energy) <= RTOL_BUDGET * bearing.path.energy
    executed, planned = _distances(with_barrier)
    assert executed >= KEEP_OUT_FRACTION * bearing.sensing.keep_out
    assert planned >= KEEP_OUT_FRACTION * bearing.sensing.keep_out

    # the same run with the law's barrier removed (the pre-planning NLP still keeps out)
    original = PlanningProblem.from_config

    def without_barrier(config: RunConfig) -> PlanningProblem:
        problem = original(config)
        law = problem.law._replace(avoid=np.zeros((0, 2)))
        packed = dataclasses.replace(problem.packed, law=tuple(law))
        return dataclasses.replace(problem, law=law, packed=packed)

    monkeypatch.setattr(PlanningProblem, "from_config", staticmethod(without_barrier))
    before = simulate.run(bearing, "cre", SEED)
    assert before.summary["status"] == "diverged"
    assert "from marker" in before.summary["reason"], before.summary["reason"]
    # the plan ran through the marker (the run stopped there, before the robot got close)
    _, planned_before = _distances(before)
    assert planned_before < 0.01 < KEEP_OUT_FRACTION * bearing.sensing.keep_out <= planned

"""The keep-out barrier in the closed loop: a bearing run of CRE whose plan, without the
barrier, runs into a marker within its first updates (``sensors.toml``, bearing, seed 1; the
run then diverged on one machine and ended ok on another: the closed loop amplifies rounding)
keeps its executed trajectory and every plan away from the markers with it, and ends ok on
budget.

Every verdict has margin: the distances, not the status of the run without the barrier (which
hangs on the last digits of a chaotic loop), and the early updates, where rounding has not grown.
"""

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
PLAN_SAMPLES = 2000  # points of [0, 1] where a plan's distance is measured
#: Online updates after which the plan without the barrier has run into a marker (seen: the
#: plan is 0.008-0.013 m from it after 50 updates, under 0.25 m from the 10th, seeds 0-2).
EARLY_UPDATES = 50
#: "Runs through a marker": closer than this fraction of keep_out (4x the distance seen).
THROUGH_FRACTION = 0.1


@pytest.fixture(scope="module")
def bearing() -> RunConfig:
    scenario = load_scenario(ROOT / "scenarios" / "sensors.toml")
    points = {s.markers.model: s for _, _, s in scenario.grid_points()}
    return points["bearing"].to_config()


def _distances(r: simulate.RunResult) -> tuple[float, np.ndarray, np.ndarray]:
    """The smallest distance to a marker of the executed trajectory, and of each plan.

    The executed trajectory as the robot knows it, its estimate: the plan is drawn in estimated
    coordinates (the coherency task ties gamma(s_t) to q_hat), and the bearings' EKF is
    singular where the estimate meets a marker (the true pose is metres off with bearings).
    Returns the executed minimum, the plan rows' times ``t`` and each plan's minimum.
    """
    m = r.markers
    ts = r.timeseries
    executed = np.hypot(ts["x_hat"][:, None] - m[None, :, 0],
                        ts["y_hat"][:, None] - m[None, :, 1])
    n_ctrl = r.final_ctrl.shape[0]
    s = np.linspace(0.0, 1.0, PLAN_SAMPLES)
    planned = np.empty(len(r.plan["t"]))
    for i in range(len(planned)):
        ctrl = np.column_stack([
            [r.plan[f"ctrl_{axis}_{j + 1}"][i] for j in range(n_ctrl)] for axis in "xy"
        ])
        plan = bspline.evaluate(ctrl, r.knots, r.degree, s)
        planned[i] = np.hypot(plan[:, None, 0] - m[None, :, 0],
                              plan[:, None, 1] - m[None, :, 1]).min()
    return float(executed.min()), np.asarray(r.plan["t"]), planned


def test_cre_keeps_its_bearing_path_out_of_the_markers(
    bearing: RunConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    with_barrier = simulate.run(bearing, "cre", SEED)
    s = with_barrier.summary
    assert s["status"] == "ok", s["reason"]
    assert abs(s["energy"] - bearing.path.energy) <= RTOL_BUDGET * bearing.path.energy
    keep_out = bearing.sensing.keep_out
    executed, t, planned = _distances(with_barrier)
    assert executed >= KEEP_OUT_FRACTION * keep_out
    assert planned.min() >= KEEP_OUT_FRACTION * keep_out  # every plan, pre-planning included

    # the same run with the law's barrier removed (the pre-planning NLP still keeps out)
    original = PlanningProblem.from_config

    def without_barrier(config: RunConfig) -> PlanningProblem:
        problem = original(config)
        law = problem.law._replace(avoid=np.zeros((0, 2)))
        packed = dataclasses.replace(problem.packed, law=tuple(law))
        return dataclasses.replace(problem, law=law, packed=packed)

    monkeypatch.setattr(PlanningProblem, "from_config", staticmethod(without_barrier))
    before = simulate.run(bearing, "cre", SEED)
    _, t_before, planned_before = _distances(before)
    # The same pre-plan (the NLP keeps out in both) ...
    assert planned_before[t_before == 0][-1] == pytest.approx(planned[t == 0][-1], rel=1e-9)
    # ... then, within the first updates (before the loop's rounding grows: the law pulls the
    # path into the marker at once, 0.01 m after 50 updates, every seed tried), the plan runs
    # through a marker: far inside the radius, where the barrier's plans never go.
    early = planned_before[t_before > 0][:EARLY_UPDATES]
    assert early.min() < THROUGH_FRACTION * keep_out < KEEP_OUT_FRACTION * keep_out

"""Pre-planning: the path the robot starts on, planned from q_hat(t0) before it moves.

Two pre-planners, chosen by ``[planner] preplan``:

* ``"nlp"`` (:mod:`.nlp`): the planner's own measure maximised by SLSQP under the constraints
  the law keeps at s = 0 (coherency, energy, regularity), with the law as the fallback;
* ``"law"`` (:mod:`.law`): ``preplan_iterations`` updates of the online task law at s = 0.

A planner without an information measure (random) is always pre-planned by the law, which then
only keeps its path coherent, regular and on budget. :mod:`.optimum` solves the same NLP from
several starts, for the bound that the report compares every pre-plan with.
"""

from __future__ import annotations

import numpy as np

from sensectl.core.types import FloatArray
from sensectl.planners import Planner, PlanningProblem
from sensectl.preplanning.law import law_preplan
from sensectl.preplanning.nlp import nlp_preplan
from sensectl.preplanning.result import Preplan

__all__ = ["Preplan", "law_preplan", "nlp_preplan", "preplan"]


def preplan(
    problem: PlanningProblem,
    planner: Planner,
    ctrl: FloatArray,
    q_hat: FloatArray,
    info: FloatArray,
    straight: FloatArray | None = None,
) -> Preplan:
    """The run's pre-plan from the initial guess ``ctrl`` (N, 2), belief (q_hat (3,),
    info = P0^{-1} (n, n)), by the pre-planner the configuration names. ``straight`` (N, 2) is
    the straight guess, the NLP's second start when it differs from ``ctrl`` (see :mod:`.nlp`)."""
    cfg = problem.cfg
    if cfg.preplan == "nlp" and planner.has_measure:
        starts = [ctrl]
        if (cfg.preplan_straight_start and straight is not None
                and not np.array_equal(straight, ctrl)):
            starts.append(straight)
        return nlp_preplan(problem, planner, starts, q_hat, info)
    return law_preplan(problem, planner, ctrl, q_hat, info, cfg.preplan_iterations)

"""Pre-planning by the task law: its updates at s = 0, from q_hat(t0), before the robot moves.

The paper plans "the optimal path" from the initial estimate before moving; this pre-planner
iterates the online law itself (tasks 1-4, :func:`sensectl.planners.law_step`) with s_t = 0 and
nothing spent, ``iterations`` times. It converges slowly (3,000 updates for Table I) and to the
law's equilibrium, not to the optimum; :mod:`.nlp` solves the same problem directly.
"""

from __future__ import annotations

import numpy as np

from sensectl.core import kernels, loop_step
from sensectl.core.types import FloatArray
from sensectl.planners import Planner, PlanningProblem, ascent
from sensectl.preplanning.result import Preplan


def law_preplan(
    problem: PlanningProblem,
    planner: Planner,
    ctrl: FloatArray,
    q_hat: FloatArray,
    info: FloatArray,
    iterations: int,
) -> Preplan:
    """``iterations`` updates of the law at s_t = 0 with nothing spent (pre-planning).

    Exactly ``iterations`` calls of :func:`law_step` with ``s_t = 0`` and ``energy_spent = 0``
    (``tests/unit/test_preplanning.py``), with the per-update Python work cut to the two
    compiled calls. Stops at the first update whose control points are not finite.
    """
    q_hat = np.ascontiguousarray(q_hat, dtype=np.float64)
    energy_left = float(problem.energy_budget)  # nothing spent before t0
    n_ctrl = problem.n_ctrl
    ctrls = np.empty((iterations + 1, n_ctrl, 2))
    values = np.full(iterations, np.nan)
    matrices = np.full((iterations, *info.shape), np.nan)
    o1 = np.zeros(3)
    current = np.ascontiguousarray(ctrl, dtype=np.float64)
    ctrls[0] = current
    law, spline, settings = kernels.law, problem.packed.spline, problem.packed.law
    for k in range(iterations):
        objective = planner.objective(problem, current, 0.0, info)
        if objective is not None:
            values[k] = objective.value
            matrices[k] = objective.matrix
        new, o1, *_ = law(
            current, spline, 0.0, q_hat, energy_left, settings, *ascent(objective, 2 * n_ctrl)
        )
        if not loop_step.finite(new):
            return Preplan(k, True, ctrls[: k + 1], values[:k], matrices[:k], o1)
        ctrls[k + 1] = new
        current = new
    return Preplan(iterations, False, ctrls, values, matrices, o1)

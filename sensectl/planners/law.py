"""One update of the prioritised task law, shared by every planner (Sec. IV)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensectl.core import kernels
from sensectl.core.types import FloatArray
from sensectl.planners.base import Objective, Planner
from sensectl.planners.problem import PlanningProblem


@dataclass(frozen=True)
class LawStep:
    """One update of the task law: the new control points and what it saw."""

    ctrl: FloatArray  # (N, 2) after the update
    coherency_error: FloatArray  # (3,) q_gamma(s_t) - q_hat before the update (angle wrapped)
    regularity: float  # task 2's o_2 before the update: U, plus the keep-out barrier B if any
    energy_error: float  # o_3 before the update
    objective: Objective | None  # task 4's measure at the control points before the update
    kept: tuple[bool, ...]  # which constraint tasks entered the stack


def to_params(ctrl: FloatArray) -> FloatArray:
    """(N, 2) control points -> p = (x_1 .. x_N, y_1 .. y_N)."""
    return np.ascontiguousarray(ctrl.T).ravel()


def from_params(p: FloatArray) -> FloatArray:
    """p = (x_1 .. x_N, y_1 .. y_N) -> (N, 2) control points."""
    return np.ascontiguousarray(p.reshape(2, -1).T)


def law_step(
    problem: PlanningProblem,
    planner: Planner,
    ctrl: FloatArray,
    s_t: float,
    q_hat: FloatArray,
    info: FloatArray,
    energy_spent: float,
    measure: bool = True,
) -> LawStep:
    """Advance the control points by one planner period under the prioritised law.

    ``q_hat`` is the filter's estimate: the pose (3,), or the augmented state's (n,), whose
    estimated markers the measure sees at their estimates (:meth:`PlanningProblem.at`); ``info``
    its information (n, n). Task 4's measure comes from ``planner.objective``; everything else
    is one compiled call,
    :func:`sensectl.core.kernels.law`: tasks 1-3 (coherency, regularity while U > 0 -- with the
    keep-out barrier around range/bearing markers added to U --, energy) composed by strict
    priority, plus the ascent of log J in their null space, capped at
    ``step_cap`` times the fraction of the energy budget left; with ``measure`` false, without
    task 4 (the update the loop makes when an estimated marker's estimate moved onto the plan).
    Equal up to rounding to composing
    ``tasks.coherency``/``regularity``/``keep_out``/``energy`` with ``tasks.prioritized_velocity``
    (``tests/unit/test_kernels.py`` checks it).
    """
    problem = problem.at(q_hat)
    objective = planner.objective(problem, ctrl, s_t, info) if measure else None
    new_ctrl, o1, U, o3, kept_coherency, kept_regularity, kept_energy = kernels.law(
        np.ascontiguousarray(ctrl, dtype=np.float64),
        problem.packed.spline,
        float(s_t),
        np.ascontiguousarray(q_hat[:3], dtype=np.float64),
        float(problem.energy_budget - energy_spent),
        problem.packed.law,
        *ascent(objective, 2 * problem.n_ctrl),
    )
    kept = (kept_coherency, kept_regularity, kept_energy)
    return LawStep(new_ctrl, o1, float(U), float(o3), objective, kept)


def ascent(objective: Objective | None, n: int) -> tuple[FloatArray, float, bool]:
    """Task 4's arguments of ``kernels.law``: (dJ/dp (n,), J, ascend); ascend only while J > 0."""
    if objective is not None and objective.value > 0.0:
        return np.ascontiguousarray(objective.gradient, dtype=np.float64), objective.value, True
    return np.zeros(n), 1.0, False

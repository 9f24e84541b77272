"""OG (ICRA 2017, the paper's baseline): the Schatten norm of the filter's information plus
the observability Gramian of the future measurements (eqs. 3-4)."""

from __future__ import annotations

import numpy as np

from sensectl.config import PlannerConfig
from sensectl.core import kernels
from sensectl.core.kernels.gramian_n import og_cost_grad_n
from sensectl.core.types import FloatArray
from sensectl.planners.base import Measuring, Objective
from sensectl.planners.problem import PlanningProblem


class OGPlanner(Measuring):
    """Schatten norm of the filter information plus the observability Gramian (eqs. 3-4, 9)."""

    name = "og"

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool:
        return cfg.og_models_actuation_noise

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> Objective:
        if problem.packed.state is None:
            value, grad, matrix = kernels.og_cost_grad(
                np.ascontiguousarray(ctrl), problem.packed.spline, float(s_t), info,
                problem.packed.information,
            )
        else:  # the augmented state: the criterion of the objective's block
            value, grad, matrix = og_cost_grad_n(
                np.ascontiguousarray(ctrl), problem.packed.spline, float(s_t),
                np.ascontiguousarray(info), problem.packed.information, problem.packed.state,
            )
        return Objective(float(value), grad, matrix)

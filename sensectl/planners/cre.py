"""CRE (this paper): the Schatten norm of P^{-1}(t_f) predicted by eq. (7) with the
process noise."""

from __future__ import annotations

from typing import Any

import numpy as np

from sensectl.config import PlannerConfig
from sensectl.core import kernels
from sensectl.core.kernels.riccati_n import cre_cost_grad_n
from sensectl.core.types import FloatArray
from sensectl.planners.base import Measuring, Objective
from sensectl.planners.problem import PlanningProblem


class CREPlanner(Measuring):
    """Schatten norm of the CRE-predicted information P^{-1}(1) (eqs. 7, 9, 11, 19)."""

    name = "cre"

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool:
        return True

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> Objective:
        zero = np.zeros(info.shape)
        start, add = (info, zero) if problem.cfg.prediction == "propagated" else (zero, info)
        if problem.packed.state is None:
            value, grad, matrix = kernels.cre_cost_grad(
                np.ascontiguousarray(ctrl), problem.packed.spline, float(s_t), start, add,
                self.prediction_spec(problem),
            )
        else:  # the augmented state: the criterion of the objective's block
            value, grad, matrix = cre_cost_grad_n(
                np.ascontiguousarray(ctrl), problem.packed.spline, float(s_t),
                np.ascontiguousarray(start), np.ascontiguousarray(add),
                self.prediction_spec(problem), problem.packed.state,
            )
        return Objective(float(value), grad, matrix)

    def prediction_spec(self, problem: PlanningProblem) -> tuple[Any, ...]:
        """The information spec of the prediction: with the actuation noise V (W = T V T^T)."""
        return problem.packed.information

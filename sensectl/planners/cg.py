"""CG: the Schatten norm of P^{-1}(t_f) predicted without process noise (the constructibility
Gramian).

The authors' follow-up (Salaris, Cognetti, Spica, Robuffo Giordano, "Online Optimal
Perception-Aware Trajectory Generation", IEEE T-RO 2019) maximises the smallest eigenvalue of
the constructibility Gramian: the information about the *final* state gathered by the future
measurements, without process noise. Here J = ||Y(1) + Y_add||_mu with Y from eq. (7) with
V = 0 in the prediction, started from the filter's current information (which the transition
carries to t_f), so it is CRE's kernel with W = 0 (:class:`~sensectl.planners.cre.CREPlanner`
and the same ``prediction`` modes). Its filter models V like CRE's: only the objective differs
from CRE, which separates the effect of modelling the process noise in the objective.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sensectl.planners.cre import CREPlanner
from sensectl.planners.problem import PlanningProblem


class CGPlanner(CREPlanner):
    """CRE's measure with V = 0 in the prediction; CRE's filter (with V)."""

    name = "cg"

    def __init__(self) -> None:
        self._noiseless: tuple[PlanningProblem, tuple[Any, ...]] | None = None

    def prediction_spec(self, problem: PlanningProblem) -> tuple[Any, ...]:
        """The information spec of the prediction: the problem's with W = 0 (no process
        noise), built once per problem (a planner serves one run)."""
        if self._noiseless is None or self._noiseless[0] is not problem:
            spec = tuple(problem.information._replace(W=np.zeros((2, 2))))
            self._noiseless = (problem, spec)
        return self._noiseless[1]

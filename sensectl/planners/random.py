"""The random planner: no information task (the seed's random path kept coherent, regular
and on budget by the same law)."""

from __future__ import annotations

from typing import Literal

from sensectl.config import PathConfig, PlannerConfig
from sensectl.core.types import FloatArray
from sensectl.planners.problem import PlanningProblem


class RandomPlanner:
    """No information task: the seed's random path kept coherent, regular and on budget."""

    name = "random"
    has_measure = False

    def initial_path(self, path: PathConfig) -> Literal["straight", "random"]:
        """Always the seed's random path (the planner that does not plan)."""
        return "random"

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool:
        return True

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> None:
        return None

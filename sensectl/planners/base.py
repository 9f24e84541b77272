"""What every planner is: an information measure for task 4 and a choice of filter."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from sensectl.config import PlannerConfig
from sensectl.core.types import FloatArray
from sensectl.planners.problem import PlanningProblem


@dataclass(frozen=True)
class Objective:
    """An information measure at the current control points: value, gradient (2N,), matrix."""

    value: float
    gradient: FloatArray
    matrix: FloatArray


class Planner(Protocol):
    """What distinguishes the planners: the measure of task 4 and the filter they run."""

    name: str

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool: ...

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> Objective | None: ...

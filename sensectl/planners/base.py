"""What every planner is: an information measure for task 4 and a choice of filter."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

from sensectl.config import PathConfig, PlannerConfig
from sensectl.core.types import FloatArray
from sensectl.planners.problem import PlanningProblem


@dataclass(frozen=True)
class Objective:
    """An information measure at the current control points: value, gradient (2N,), matrix."""

    value: float
    gradient: FloatArray
    matrix: FloatArray


class Planner(Protocol):
    """What distinguishes the planners, everything the loop and the pre-planner ask of one:

    - ``name``: its registry name (:mod:`sensectl.planner_registry`);
    - ``has_measure``: whether it has an information measure (task 4). Without one the
      pre-planner is the law (which keeps the path coherent, regular and on budget), there is
      no optimum to compare with, and without re-planning the path is followed as drawn;
    - :meth:`initial_path`: the initial guess it starts from, ``"straight"`` or ``"random"``
      (the seed's random path, drawn for every planner so the streams stay aligned);
    - :meth:`filter_models_actuation_noise`: whether its EKF models the process noise V;
    - :meth:`objective`: the measure J, its gradient and its information matrix (``None``
      exactly when ``has_measure`` is false).
    """

    name: str
    has_measure: bool

    def initial_path(self, path: PathConfig) -> Literal["straight", "random"]: ...

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool: ...

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> Objective | None: ...


class Measuring:
    """What the planners with an information measure share: they start from the scenario's
    ``[path] initial`` guess."""

    has_measure = True

    def initial_path(self, path: PathConfig) -> Literal["straight", "random"]:
        return path.initial

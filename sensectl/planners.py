"""Planners: CRE, OG and random behind one protocol, and the prioritised task law they share.

Every planner moves the control points x_c with the same law (Sec. IV), strict priorities:

1. state coherency   o_1 = q_gamma(x_c, s_t) - q_hat(t)            (eq. 13-14, rate K_1)
2. flatness regularity o_2 = U(x_c, s_t), active only while U > 0  (eqs. 15-18, rate K_2)
3. energy budget     o_3 = E(x_c, s_t, 1) - (E_bar - E(s_0, s_t)) (Sec. IV-C, rate K_3)
4. information       ascend grad log J(x_c) in the null space N_3 of the three  (Sec. IV-D)

and differ only in the information measure J of task 4:

- ``cre``: J = ||P^{-1}(1)||_mu, P^{-1} propagated by eq. (7) *with* the actuation noise V from the
  planner's current filter information (or, with ``prediction = "sum"``, the literal Problem 2
  sum P^{-1}(s_t) + P^{-1}(x_c, s_t, 1) with the future term started from zero);
- ``og``: J = ||P^{-1}(s_t) + G_o(s_t, 1)||_mu, the observability Gramian of eqs. (3)-(4) with
  W = R^{-1} about the current state, plus the (V-blind) filter's current information: for a
  linear system without process noise this is exactly the information about q(t) after the
  future measurements (the ICRA 2017 measure, with the prior it had accumulated);
- ``random``: no task 4 (the same law keeps the seed's random path coherent, regular and on
  budget).

Task 4 ascends the gradient of log J so that one gain suits both measures (their scales differ by
about 10x), and its displacement per update is capped at ``step_cap``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from sensectl.config import PlannerConfig, RunConfig
from sensectl.core import bspline, kernels, unicycle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlanningProblem:
    """The fixed data of one run's planning problem (built once from a :class:`RunConfig`).

    ``spline``, ``information`` and ``law`` are what the compiled kernels read
    (:mod:`sensectl.core.kernels.specs`); ``packed`` holds them as the plain tuples the kernels
    are called with (cheaper to dispatch than NamedTuples).
    """

    spline: kernels.SplineSpec
    information: kernels.InformationSpec
    law: kernels.LawSettings
    n_ctrl: int
    R: FloatArray  # (m, m) measurement-noise intensity
    V: FloatArray  # (2, 2) actuation-noise intensity
    T: FloatArray  # (2, 2) wheel matrix
    nodes_per_span: int
    cfg: PlannerConfig
    packed: PackedSpecs

    @property
    def knots(self) -> FloatArray:
        return self.spline.knots

    @property
    def degree(self) -> int:
        return self.spline.degree

    @property
    def markers(self) -> FloatArray:  # (m, 2)
        return self.information.markers

    @property
    def R_inv(self) -> FloatArray:
        return self.information.R_inv

    @property
    def W(self) -> FloatArray:  # T V T^T
        return self.information.W

    @property
    def speed(self) -> float:
        return self.information.speed

    @property
    def T_inv(self) -> FloatArray:
        return self.law.T_inv

    @property
    def M(self) -> FloatArray:  # (2, 2) energy weight
        return self.law.M

    @property
    def energy_budget(self) -> float:
        return self.law.energy_budget

    @staticmethod
    def from_config(config: RunConfig) -> PlanningProblem:
        """The problem of a run configuration: R = diag, V = diag, M = diag, T from r and b."""
        path = config.path
        return PlanningProblem.assemble(
            n_ctrl=path.control_points,
            degree=path.degree,
            markers=np.asarray(config.sensing.markers, dtype=float).reshape(-1, 2),
            R=np.diag(np.asarray(config.sensing.measurement_noise, dtype=float)),
            V=np.diag(np.asarray(config.sensing.actuation_noise, dtype=float)),
            T=unicycle.wheel_matrix(config.robot.wheel_radius, config.robot.wheel_base),
            M=np.diag(np.asarray(path.energy_weight, dtype=float)),
            speed=float(config.robot.speed),
            energy_budget=float(path.energy),
            cfg=config.planner,
        )

    @staticmethod
    def assemble(
        *,
        n_ctrl: int,
        degree: int,
        markers: FloatArray,
        R: FloatArray,
        V: FloatArray,
        T: FloatArray,
        M: FloatArray,
        speed: float,
        energy_budget: float,
        cfg: PlannerConfig,
    ) -> PlanningProblem:
        """The problem from its matrices (any symmetric positive-definite R, V and M).

        markers (m, 2); R (m, m); V (2, 2); T (2, 2) the wheel matrix; M (2, 2) the energy
        weight; the clamped uniform knots of ``n_ctrl`` control points of ``degree``.
        """
        knots = bspline.clamped_uniform_knots(n_ctrl, degree)
        nodes_per_span = max(4, -(-cfg.quadrature_nodes // (n_ctrl - degree)))
        gl_x, gl_w = kernels.gauss_legendre(nodes_per_span)
        spline = kernels.SplineSpec(knots, degree)
        information = kernels.InformationSpec(
            markers=markers,
            R_inv=np.asarray(np.linalg.solve(R, np.eye(R.shape[0])), dtype=np.float64),
            W=T @ V @ T.T,
            speed=float(speed),
            n_steps=cfg.horizon_steps,
            mu=float(cfg.schatten_mu),
        )
        law = kernels.LawSettings(
            T_inv=np.asarray(np.linalg.solve(T, np.eye(2)), dtype=np.float64),
            M=M,
            gl_x=gl_x,
            gl_w=gl_w,
            energy_budget=float(energy_budget),
            **{name: float(getattr(cfg, name)) for name in _LAW_PLANNER_FIELDS},
        )
        return PlanningProblem(
            spline=spline,
            information=information,
            law=law,
            n_ctrl=n_ctrl,
            R=R,
            V=V,
            T=T,
            nodes_per_span=nodes_per_span,
            cfg=cfg,
            packed=PackedSpecs(tuple(spline), tuple(information), tuple(law)),
        )


@dataclass(frozen=True)
class PackedSpecs:
    """The specs of a :class:`PlanningProblem` as plain tuples, as the kernels are called."""

    spline: tuple[Any, ...]
    information: tuple[Any, ...]
    law: tuple[Any, ...]


#: Fields of :class:`~sensectl.core.kernels.LawSettings` taken by name from PlannerConfig.
_LAW_PLANNER_FIELDS = tuple(
    name for name in kernels.LawSettings._fields if name in PlannerConfig.__dataclass_fields__
)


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


class CREPlanner:
    """Schatten norm of the CRE-predicted information P^{-1}(1) (eqs. 7, 9, 11, 19)."""

    name = "cre"

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool:
        return True

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> Objective:
        zero = np.zeros((3, 3))
        start, add = (info, zero) if problem.cfg.prediction == "propagated" else (zero, info)
        value, grad, matrix = kernels.cre_cost_grad(
            np.ascontiguousarray(ctrl), problem.packed.spline, float(s_t), start, add,
            problem.packed.information,
        )
        return Objective(float(value), grad, matrix)


class OGPlanner:
    """Schatten norm of the filter information plus the observability Gramian (eqs. 3-4, 9)."""

    name = "og"

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool:
        return cfg.og_models_actuation_noise

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> Objective:
        value, grad, matrix = kernels.og_cost_grad(
            np.ascontiguousarray(ctrl), problem.packed.spline, float(s_t), info,
            problem.packed.information,
        )
        return Objective(float(value), grad, matrix)


class RandomPlanner:
    """No information task: the seed's random path kept coherent, regular and on budget."""

    name = "random"

    def filter_models_actuation_noise(self, cfg: PlannerConfig) -> bool:
        return True

    def objective(
        self, problem: PlanningProblem, ctrl: FloatArray, s_t: float, info: FloatArray
    ) -> None:
        return None


#: Planner registry: scenario files name planners, never import paths.
PLANNERS: dict[str, Callable[[], Planner]] = {
    "cre": CREPlanner,
    "og": OGPlanner,
    "random": RandomPlanner,
}


def make_planner(name: str) -> Planner:
    try:
        return PLANNERS[name]()
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}") from None


@dataclass(frozen=True)
class LawStep:
    """One update of the task law: the new control points and what it saw."""

    ctrl: FloatArray  # (N, 2) after the update
    coherency_error: FloatArray  # (3,) q_gamma(s_t) - q_hat before the update (angle wrapped)
    regularity: float  # U before the update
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
) -> LawStep:
    """Advance the control points by one planner period under the prioritised law.

    Task 4's measure comes from ``planner.objective``; everything else is one compiled call,
    :func:`sensectl.core.kernels.law`: tasks 1-3 (coherency, regularity while U > 0, energy)
    composed by strict priority, plus the ascent of log J in their null space, capped at
    ``step_cap`` times the fraction of the energy budget left. Equal up to rounding to composing
    ``tasks.coherency``/``regularity``/``energy`` with ``tasks.prioritized_velocity``
    (``tests/unit/test_kernels.py`` checks it).
    """
    objective = planner.objective(problem, ctrl, s_t, info)
    new_ctrl, o1, U, o3, kept_coherency, kept_regularity, kept_energy = kernels.law(
        np.ascontiguousarray(ctrl, dtype=np.float64),
        problem.packed.spline,
        float(s_t),
        np.ascontiguousarray(q_hat, dtype=np.float64),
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

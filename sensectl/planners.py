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
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from sensectl.config import PlannerConfig, RunConfig
from sensectl.core import bspline, kernels, loop_step, unicycle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlanningProblem:
    """The fixed data of one run's planning problem (built once from a :class:`RunConfig`)."""

    knots: FloatArray
    degree: int
    n_ctrl: int
    markers: FloatArray  # (m, 2)
    R: FloatArray  # (m, m) measurement-noise intensity
    R_inv: FloatArray
    V: FloatArray  # (2, 2) actuation-noise intensity
    T: FloatArray  # (2, 2) wheel matrix
    T_inv: FloatArray
    W: FloatArray  # T V T^T
    M: FloatArray  # (2, 2) energy weight
    speed: float
    energy_budget: float
    nodes_per_span: int
    cfg: PlannerConfig

    @staticmethod
    def from_config(config: RunConfig) -> PlanningProblem:
        path = config.path
        knots = bspline.clamped_uniform_knots(path.control_points, path.degree)
        markers = np.asarray(config.sensing.markers, dtype=float).reshape(-1, 2)
        R = np.diag(np.asarray(config.sensing.measurement_noise, dtype=float))
        V = np.diag(np.asarray(config.sensing.actuation_noise, dtype=float))
        T = unicycle.wheel_matrix(config.robot.wheel_radius, config.robot.wheel_base)
        n_spans = path.control_points - path.degree
        return PlanningProblem(
            knots=knots,
            degree=path.degree,
            n_ctrl=path.control_points,
            markers=markers,
            R=R,
            R_inv=np.asarray(np.linalg.solve(R, np.eye(R.shape[0])), dtype=np.float64),
            V=V,
            T=T,
            T_inv=np.asarray(np.linalg.solve(T, np.eye(2)), dtype=np.float64),
            W=T @ V @ T.T,
            M=np.diag(np.asarray(path.energy_weight, dtype=float)),
            speed=config.robot.speed,
            energy_budget=path.energy,
            nodes_per_span=max(4, -(-config.planner.quadrature_nodes // n_spans)),
            cfg=config.planner,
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
            np.ascontiguousarray(ctrl),
            problem.knots,
            problem.degree,
            float(s_t),
            start,
            add,
            problem.markers,
            problem.R_inv,
            problem.W,
            problem.speed,
            problem.cfg.horizon_steps,
            problem.cfg.schatten_mu,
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
            np.ascontiguousarray(ctrl),
            problem.knots,
            problem.degree,
            float(s_t),
            info,
            problem.markers,
            problem.R_inv,
            problem.speed,
            problem.cfg.horizon_steps,
            problem.cfg.schatten_mu,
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
    ``step_cap`` times the fraction of the energy budget left. Equal up
    to rounding to composing ``information.coherency``/``regularity``/``energy`` with
    ``tasks.prioritized_velocity`` (``tests/unit/test_kernels.py`` checks it).
    """
    objective = planner.objective(problem, ctrl, s_t, info)
    new_ctrl, o1, U, o3, kept_coherency, kept_regularity, kept_energy = kernels.law(
        np.ascontiguousarray(ctrl, dtype=np.float64),
        problem.knots,
        int(problem.degree),
        float(s_t),
        np.ascontiguousarray(q_hat, dtype=np.float64),
        *_law_settings(problem, problem.energy_budget - energy_spent),
        *_ascent(objective, 2 * problem.n_ctrl),
    )
    kept = (kept_coherency, kept_regularity, kept_energy)
    return LawStep(new_ctrl, o1, float(U), float(o3), objective, kept)


#: ``kernels.law``'s arguments between ``q_hat`` and task 4's (see :func:`_law_settings`).
LawSettings = tuple[
    float, FloatArray, FloatArray, float, float, FloatArray, FloatArray,
    float, float, float, float, float, float,
]  # fmt: skip


def _law_settings(problem: PlanningProblem, energy_left: float) -> LawSettings:
    """The arguments of ``kernels.law`` after ``q_hat`` and before task 4's: the energy left,
    T^{-1}, M, the regularity band, the quadrature rule, the gains, the period and the cap."""
    cfg = problem.cfg
    # The ascent's cap shrinks with the budget left: near the end of the path a fixed-size move
    # of the last control points kinks the short remaining path and overspends the budget.
    step_cap = cfg.step_cap * min(1.0, max(0.0, energy_left / problem.energy_budget))
    gl_x, gl_w = kernels.gauss_legendre(problem.nodes_per_span)
    return (
        float(energy_left), problem.T_inv, problem.M, float(cfg.delta_min),
        float(cfg.delta_max), gl_x, gl_w, float(cfg.gain_coherency), float(cfg.gain_regularity),
        float(cfg.gain_energy), float(cfg.period), float(cfg.gain_information), float(step_cap),
    )  # fmt: skip


def _ascent(objective: Objective | None, n: int) -> tuple[FloatArray, float, bool]:
    """Task 4's arguments of ``kernels.law``: (dJ/dp (n,), J, ascend); ascend only while J > 0."""
    if objective is not None and objective.value > 0.0:
        return np.ascontiguousarray(objective.gradient, dtype=np.float64), objective.value, True
    return np.zeros(n), 1.0, False


@dataclass(frozen=True)
class Preplan:
    """What :func:`preplan` did: the control points and measures of every update."""

    done: int  # updates with finite results (all of them unless ``diverged``)
    diverged: bool  # update ``done + 1`` produced non-finite control points
    ctrls: FloatArray  # (done + 1, N, 2): before each update, then after the last one
    values: FloatArray  # (done,) task 4's J before each update (NaN for the random planner)
    matrices: FloatArray  # (done, 3, 3) task 4's information matrix (NaN for random)
    coherency_error: FloatArray  # (3,) what the last update saw (zeros if none ran)


def preplan(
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
    compiled calls: the law's settings are prepared once. Stops at the first update
    whose control points are not finite.
    """
    q_hat = np.ascontiguousarray(q_hat, dtype=np.float64)
    settings = _law_settings(problem, problem.energy_budget)  # nothing spent before t0
    n_ctrl = problem.n_ctrl
    ctrls = np.empty((iterations + 1, n_ctrl, 2))
    values = np.full(iterations, np.nan)
    matrices = np.full((iterations, 3, 3), np.nan)
    o1 = np.zeros(3)
    current = np.ascontiguousarray(ctrl, dtype=np.float64)
    ctrls[0] = current
    law, degree, knots = kernels.law, int(problem.degree), problem.knots
    for k in range(iterations):
        objective = planner.objective(problem, current, 0.0, info)
        if objective is not None:
            values[k] = objective.value
            matrices[k] = objective.matrix
        new, o1, *_ = law(
            current, knots, degree, 0.0, q_hat, *settings, *_ascent(objective, 2 * n_ctrl)
        )
        if not loop_step.finite(new):
            return Preplan(k, True, ctrls[: k + 1], values[:k], matrices[:k], o1)
        ctrls[k + 1] = new
        current = new
    return Preplan(iterations, False, ctrls, values, matrices, o1)

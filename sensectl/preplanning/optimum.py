"""The offline optimum: the pre-planning NLP solved from several starts, as a bound.

The pre-planning problem (:mod:`.nlp`) has several local optima. Solving it from K starts — the
straight guess, the seed's random path, and K - 2 further random paths drawn from the seed's own
stream of purpose 3 (``simulate.PURPOSE_OPTIMUM``; no other stream moves) — gives the best path
known at t0. ``value`` is the best J over those local optima and the pre-plan itself (so
``preplan_gap = 1 - preplan_value / value`` is >= 0, and 0 when the pre-plan is the best known
path); ``distinct`` counts the distinct local optima the successful starts reached (paths within
:data:`SAME_PATH_DISTANCE` of each other counted once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sensectl.config import RunConfig
from sensectl.core import bspline
from sensectl.core.types import FloatArray
from sensectl.initial_paths import InfeasibleBudget, random_path
from sensectl.planners import Planner, PlanningProblem
from sensectl.preplanning.nlp import PreplanningNLP, solve

#: Two local optima whose paths stay within this distance [m] of each other are one optimum.
SAME_PATH_DISTANCE = 0.01
#: Points of s in [0, 1] at which two paths are compared.
PATH_SAMPLES = 200
#: An endpoint-constrained path ends within this distance [m] of its target.
END_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Optimum:
    """The multi-start NLP of one run."""

    value: float  # the best J over the local optima and the pre-plan
    ctrl: FloatArray  # (N, 2) the path of that J
    distinct: int  # distinct local optima among the successful starts
    table: dict[str, FloatArray]  # optimum.parquet: one row per start


#: Random draws per start the offline optimum may make before it gives up on infeasible ones.
DRAWS_PER_START = 4

def starts(
    config: RunConfig,
    problem: PlanningProblem,
    straight: FloatArray,
    seed_random_path: FloatArray | None,
    rng: np.random.Generator,
    count: int,
) -> list[FloatArray]:
    """The ``count`` starts: the straight guess, the seed's random path, then random paths
    drawn from ``rng`` (the seed's purpose-3 stream).

    A random path the budget cannot pay for (:class:`InfeasibleBudget`; ``seed_random_path``
    is then None) is skipped; after :data:`DRAWS_PER_START` ``* count`` draws the starts found
    so far are returned (at least the straight guess)."""
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    out = [np.asarray(straight, dtype=float)]
    if seed_random_path is not None:
        out.append(np.asarray(seed_random_path, dtype=float))
    for _ in range(DRAWS_PER_START * count):
        if len(out) >= count:
            break
        try:
            out.append(random_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M,
                                   rng))
        except InfeasibleBudget:
            continue
    return out[:count]


def offline_optimum(
    problem: PlanningProblem,
    planner: Planner,
    q_hat: FloatArray,
    info: FloatArray,
    start_paths: list[FloatArray],
    preplan_ctrl: FloatArray,
    preplan_value: float,
) -> Optimum:
    """Solve the pre-planning NLP from each start; the best path known at t0 (module docstring)."""
    cfg = problem.cfg
    nlp = PreplanningNLP(problem, planner, np.asarray(q_hat, dtype=float), info,
                         cfg.nlp_regularity_samples, problem.keep_out)
    solves = [solve(nlp, s, cfg.nlp_max_iterations, cfg.nlp_tolerance) for s in start_paths]
    grid = np.linspace(0.0, 1.0, PATH_SAMPLES)
    basis = bspline.dense_basis(problem.knots, problem.degree, grid, 0)[0]
    groups: list[int] = []
    representatives: list[FloatArray] = []
    for result in solves:
        if not result.success:
            groups.append(-1)
            continue
        curve = basis @ result.ctrl
        for g, other in enumerate(representatives):
            if float(np.max(np.hypot(*(curve - other).T))) <= SAME_PATH_DISTANCE:
                groups.append(g)
                break
        else:
            groups.append(len(representatives))
            representatives.append(curve)
    best_value, best_ctrl = preplan_value, np.asarray(preplan_ctrl, dtype=float)
    for result in solves:
        if result.success and result.value > best_value:
            best_value, best_ctrl = result.value, result.ctrl
    n = problem.n_ctrl
    ctrls = np.array([r.ctrl for r in solves]).reshape(len(solves), n, 2)
    table = {
        "start": np.arange(len(solves), dtype=float),
        "value": np.array([r.value if r.success else math.nan for r in solves]),
        "success": np.array([float(r.success) for r in solves]),
        "group": np.array([float(g) if g >= 0 else math.nan for g in groups]),
        "evaluations": np.array([float(r.evaluations) for r in solves]),
        **{f"ctrl_x_{j + 1}": ctrls[:, j, 0] for j in range(n)},
        **{f"ctrl_y_{j + 1}": ctrls[:, j, 1] for j in range(n)},
    }
    return Optimum(best_value, best_ctrl, len(representatives), table)


def endpoint_optimum(
    problem: PlanningProblem,
    planner: Planner,
    q_hat: FloatArray,
    info: FloatArray,
    target: FloatArray,
    start_paths: list[FloatArray],
) -> tuple[float, FloatArray | None]:
    """The best J at t0 over paths that end at ``target`` (2,): the pre-planning NLP with the
    last control point (the clamped spline's end) fixed there, solved from each start.

    Returns (J, control points (N, 2)), (NaN, None) when no start converges to a feasible path.
    What it answers: how much information a path that ends where the paper's do gives up
    against the unconstrained optimum (``README``, "Path shapes").
    """
    from scipy.optimize import minimize

    cfg = problem.cfg
    nlp = PreplanningNLP(problem, planner, np.asarray(q_hat, dtype=float), info,
                         cfg.nlp_regularity_samples, problem.keep_out)
    n = problem.n_ctrl
    dp = nlp.dp_dz
    end_rows = np.vstack([dp[n - 1], dp[2 * n - 1]])  # d(x_N, y_N)/dz
    goal = np.asarray(target, dtype=float)
    constraints = [
        {"type": "eq", "fun": nlp.energy_residual, "jac": nlp.energy_jacobian},
        {"type": "ineq", "fun": nlp.regularity, "jac": nlp.regularity_jacobian},
        {"type": "eq", "fun": lambda z: nlp.ctrl_of(z)[-1] - goal, "jac": lambda z: end_rows},
    ]
    best_value, best_ctrl = math.nan, None
    for start in start_paths:
        z0 = nlp.z_of(np.asarray(start, dtype=float))
        bounds = [(0.0, None)] + [(None, None)] * (z0.size - 1)
        res: Any = minimize(nlp.cost, z0, jac=True, method="SLSQP", bounds=bounds,
                            constraints=constraints,
                            options={"maxiter": cfg.nlp_max_iterations, "ftol": cfg.nlp_tolerance})
        ctrl = nlp.ctrl_of(np.asarray(res.x, dtype=float))
        obj = nlp.objective_at(ctrl)
        feasible = (res.success and obj is not None and not nlp.violation(ctrl)
                    and float(np.abs(ctrl[-1] - goal).max()) <= END_TOLERANCE)
        if feasible and obj is not None and not obj.value <= best_value:
            best_value, best_ctrl = obj.value, ctrl
    return best_value, best_ctrl

"""The offline optimum: the pre-planning NLP solved from several starts, as a bound.

The pre-planning problem (:mod:`.nlp`) has several local optima. Solving it from K starts — the
straight guess, the seed's random path, and K - 2 further random paths drawn from the seed's own
stream of purpose 3 (``seeds.PURPOSE_OPTIMUM``; no other stream moves) — gives the best path
known at t0. ``value`` is the best J over those local optima and the pre-plan itself (so
``preplan_gap = 1 - preplan_value / value`` is >= 0, and 0 when the pre-plan is the best known
path); ``distinct`` counts the distinct local optima the successful starts reached (paths within
:data:`SAME_PATH_DISTANCE` of each other counted once). :func:`seed_starts` draws a seed's
starts as a run of that seed does, for a caller that has no run (the report's endpoint study).

:func:`endpoint_optimum` asks what a path that must end at a given point gives up: the same
NLP, through the same solve (:func:`.nlp.solve`: keep-out, one BLAS thread), with the end fixed
as an extra constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sensectl.config import RunConfig
from sensectl.core import bspline
from sensectl.core.types import FloatArray
from sensectl.initial_paths import InfeasibleBudget, random_path, straight_path
from sensectl.planners import Planner, PlanningProblem
from sensectl.preplanning.nlp import Constraint, PreplanningNLP, solve
from sensectl.seeds import PURPOSE_OPTIMUM, PURPOSE_PATH, stream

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


@dataclass(frozen=True)
class SeedStarts:
    """The offline optimum's starts of one seed, and why the seed's random path is not among
    them ("" when it is)."""

    paths: list[FloatArray]
    skipped: str


def seed_starts(
    config: RunConfig, problem: PlanningProblem, seed: int, count: int
) -> SeedStarts:
    """The ``count`` starts of seed index ``seed``, drawn as :func:`sensectl.simulate.run`
    draws them: the straight guess, the seed's random path (its purpose-0 stream), then the
    purpose-3 draws (:func:`starts`).

    A random path the budget cannot pay for is skipped, as a run whose planner does not start
    on it skips it, and ``skipped`` says why (:class:`InfeasibleBudget`'s message)."""
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    straight = straight_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M)
    seed_path: FloatArray | None
    try:
        seed_path = random_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M,
                                stream(config.seed, seed, PURPOSE_PATH))
        skipped = ""
    except InfeasibleBudget as exc:
        seed_path, skipped = None, f"seed {seed}'s random path is not a start: {exc}"
    rng = stream(config.seed, seed, PURPOSE_OPTIMUM)
    return SeedStarts(starts(config, problem, straight, seed_path, rng, count), skipped)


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
    nlp = PreplanningNLP.of(problem, planner, q_hat, info)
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
    last control point (the clamped spline's end) fixed there, solved from each start by the
    same solve as the pre-plan's (:func:`.nlp.solve`, the end an extra constraint), so the
    path keeps the same constraints, keep-out included.

    Returns (J, control points (N, 2)), (NaN, None) when no start converges to a feasible path
    that ends within :data:`END_TOLERANCE` of ``target``. What it answers: how much information
    a path that ends where the paper's do gives up against the unconstrained optimum
    (``README``, "Path shapes").
    """
    cfg = problem.cfg
    nlp = PreplanningNLP.of(problem, planner, q_hat, info)
    goal = np.asarray(target, dtype=float)
    ends = _ends_at(nlp, goal)
    best_value, best_ctrl = math.nan, None
    for start in start_paths:
        result = solve(nlp, start, cfg.nlp_max_iterations, cfg.nlp_tolerance, extra=(ends,))
        there = float(np.abs(result.ctrl[-1] - goal).max()) <= END_TOLERANCE
        if result.success and there and not result.value <= best_value:
            best_value, best_ctrl = result.value, result.ctrl
    return best_value, best_ctrl


def _ends_at(nlp: PreplanningNLP, goal: FloatArray) -> Constraint:
    """The equality (x_N, y_N) = ``goal`` (2,) on the NLP's variables: the clamped spline's
    last control point is its end."""
    n = nlp.problem.n_ctrl
    rows = np.vstack([nlp.dp_dz[n - 1], nlp.dp_dz[2 * n - 1]])  # d(x_N, y_N)/dz, constant
    return {"type": "eq", "fun": lambda z: nlp.ctrl_of(z)[-1] - goal, "jac": lambda z: rows}

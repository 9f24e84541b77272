"""Compiled kernels against the numpy references they replace, and against central differences.

``sensectl.core.information`` and ``sensectl.core.tasks`` are the trusted references: the kernels
use the same discretisation (RK4 grid, quadrature, priorities), so they must agree up to rounding;
``planners.law_step`` (compiled) must equal the composition of the references it replaced.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.core import bspline, information, kernels, tasks
from sensectl.core.angles import wrap
from sensectl.initial_paths import straight_path
from sensectl.planners import (
    LawStep,
    Objective,
    PlanningProblem,
    ProblemData,
    from_params,
    law_step,
    make_planner,
    to_params,
)

RTOL_REF = 1e-10  # kernel vs reference: same discrete scheme, they differ only by rounding
RTOL_FD = 1e-6  # central differences of the compiled costs (FD_STEP, cubic paths)
FD_STEP = 1e-6  # [m] central-difference step on one control-point coordinate
# The OG matrix has lambda_max / lambda_min ~ 1e3, so rounding in its cost (~eps lambda_max)
# swamps a 1e-6 step; 1e-4 balances rounding against the O(h^2) truncation error.
FD_STEP_OG = 1e-4
ATOL_LAW = 1e-9  # law_step vs the reference composition, on O(1..10) control points
N_STEPS = 200  # the production horizon (the agreement holds for any step count)
MU = -10.0
S_T = [0.0, 0.37, 0.93]
SEEDS = [0, 1]

Array = np.ndarray[Any, np.dtype[np.float64]]


@pytest.fixture(scope="module")
def problem() -> PlanningProblem:
    return PlanningProblem.from_config(RunConfig())


def table1_path(problem: PlanningProblem, seed: int, spread: float = 0.4) -> Array:
    """Table I's straight initial path from q_hat(t0), plus N(0, spread^2) per coordinate."""
    config = RunConfig()
    q0 = np.asarray(config.initial.estimate)
    line = straight_path(q0, config.path, problem.knots, problem.T_inv, problem.M)
    return np.asarray(line + np.random.default_rng(seed).normal(0.0, spread, line.shape))


def short_path(problem: PlanningProblem, seed: int) -> Array:
    """A ~1.3 m path, so |gamma'| lies in (delta_min, delta_max) and the potential is active."""
    config = RunConfig()
    q0 = np.asarray(config.initial.estimate)
    line = straight_path(q0, config.path, problem.knots, problem.T_inv, problem.M)
    shrunk = q0[:2] + (line - q0[:2]) * (1.3 / 10.9)
    return np.asarray(shrunk + np.random.default_rng(seed).normal(0.0, 0.05, line.shape))


def information_matrix(seed: int) -> Array:
    """A random symmetric positive-definite P^{-1}(s_t) of Table I magnitude (diagonal ~6)."""
    A = np.random.default_rng(100 + seed).normal(0.0, 1.0, (3, 3))
    return np.asarray(A @ A.T + 6.0 * np.eye(3))


def cre(
    problem: PlanningProblem, ctrl: Array, s_t: float, start: Array, add: Array
) -> tuple[float, Array, Array]:
    """The compiled CRE cost, gradient and matrix of ``problem`` (N_STEPS, MU)."""
    spec = problem.information._replace(n_steps=N_STEPS, mu=MU)
    return kernels.cre_cost_grad(np.ascontiguousarray(ctrl), problem.spline, s_t, start, add, spec)


def og(
    problem: PlanningProblem, ctrl: Array, s_t: float, info: Array
) -> tuple[float, Array, Array]:
    """The compiled OG cost, gradient and matrix of ``problem`` (N_STEPS, MU)."""
    spec = problem.information._replace(n_steps=N_STEPS, mu=MU)
    return kernels.og_cost_grad(np.ascontiguousarray(ctrl), problem.spline, s_t, info, spec)


def model_of(problem: PlanningProblem) -> information.PathModel:
    return information.PathModel(problem.markers, problem.R_inv, problem.W, problem.speed,
                                 tuple(int(c) for c in problem.information.models))


def assert_rel(actual: Any, expected: Any, rtol: float = RTOL_REF) -> None:
    """max |actual - expected| <= rtol * max(|expected|) (scale-aware, for vectors and matrices)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = float(np.abs(expected).max())
    assert scale > 0.0, "an identically zero reference checks nothing"
    assert float(np.abs(actual - expected).max()) <= rtol * scale


def central_difference(fun: Any, ctrl: Array, step: float = FD_STEP) -> Array:
    """d fun / dp for p = (x_1..x_N, y_1..y_N); fun returns a scalar or an array."""
    p = to_params(ctrl)
    rows = []
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = step
        hi = np.asarray(fun(from_params(p + e)), dtype=float)
        lo = np.asarray(fun(from_params(p - e)), dtype=float)
        rows.append((hi - lo) / (2.0 * step))
    return np.array(rows)


# --------------------------------------------------------------------------------------------
# information measures
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("prediction", ["propagated", "sum"])
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("s_t", S_T)
def test_cre_matches_reference(
    problem: PlanningProblem, prediction: str, seed: int, s_t: float
) -> None:
    ctrl = table1_path(problem, seed)
    info = information_matrix(seed)
    zero = np.zeros((3, 3))
    start, add = (info, zero) if prediction == "propagated" else (zero, info)
    value, grad, matrix = cre(problem, ctrl, s_t, start, add)
    Y, dY = information.cre_information(
        ctrl, problem.knots, problem.degree, s_t, start, model_of(problem), N_STEPS
    )
    ref_value, ref_grad = information.schatten_gradient(Y + add, dY, MU)
    assert value == pytest.approx(ref_value, rel=RTOL_REF)
    assert_rel(grad, ref_grad)
    assert_rel(matrix, Y + add)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("s_t", S_T)
def test_og_matches_reference(problem: PlanningProblem, seed: int, s_t: float) -> None:
    ctrl = table1_path(problem, seed)
    info = information_matrix(seed)
    value, grad, matrix = og(problem, ctrl, s_t, info)
    G, dG = information.observability_gramian(
        ctrl, problem.knots, problem.degree, s_t, model_of(problem), N_STEPS
    )
    ref_value, ref_grad = information.schatten_gradient(G + info, dG, MU)
    assert value == pytest.approx(ref_value, rel=RTOL_REF)
    assert_rel(grad, ref_grad)
    assert_rel(matrix, G + info)


@pytest.mark.parametrize("s_t", S_T)
def test_cre_gradient_matches_central_differences(problem: PlanningProblem, s_t: float) -> None:
    ctrl = table1_path(problem, 2)
    info = information_matrix(2)
    zero = np.zeros((3, 3))

    def cost(c: Array) -> float:
        return float(cre(problem, c, s_t, info, zero)[0])

    grad = cre(problem, ctrl, s_t, info, zero)[1]
    assert_rel(grad, central_difference(cost, ctrl), RTOL_FD)


@pytest.mark.parametrize("s_t", S_T)
def test_og_gradient_matches_central_differences(problem: PlanningProblem, s_t: float) -> None:
    ctrl = table1_path(problem, 3)
    info = information_matrix(3)

    def run(c: Array) -> tuple[float, Array, Array]:
        return og(problem, c, s_t, info)

    fd = central_difference(lambda c: run(c)[0], ctrl, FD_STEP_OG)
    assert_rel(run(ctrl)[1], fd, RTOL_FD)


def general_problem(problem: PlanningProblem, n_ctrl: int, degree: int) -> PlanningProblem:
    """Everything the Table I model leaves at special values made generic: another degree
    (the kernels compile the cubic case separately), three markers with a full R, a V with
    off-diagonal terms (so W12 != 0), a non-diagonal M, and v != 1."""
    data = ProblemData(
        markers=np.array([[0.0, 1.0], [0.0, -1.0], [-4.0, 2.5]]),
        R=np.array([[0.9, 0.2, 0.1], [0.2, 0.7, 0.0], [0.1, 0.0, 1.1]]),
        V=np.array([[0.9, 0.3], [0.3, 0.5]]), T=problem.T,
        M=np.array([[0.01, 0.004], [0.004, 0.02]]), speed=0.8, energy_budget=15.46,
    )
    return PlanningProblem.assemble(data, n_ctrl=n_ctrl, degree=degree, cfg=problem.cfg)


def general_path(problem: PlanningProblem, seed: int, length: float) -> Array:
    """A bent path of about ``length`` metres from (-10.4, -0.5) on the problem's knots."""
    xi = bspline.greville(problem.knots, problem.degree)
    heading = -0.3 + 0.8 * np.sin(np.pi * xi)
    line = np.stack(
        [-10.4 + length * xi * np.cos(heading), -0.5 + length * xi * np.sin(heading)], axis=1
    )
    return np.asarray(line + np.random.default_rng(seed).normal(0.0, 0.02 * length, line.shape))


@pytest.mark.parametrize(("n_ctrl", "degree"), [(6, 3), (7, 4), (5, 2)])
def test_kernels_match_reference_on_a_general_model(
    problem: PlanningProblem, n_ctrl: int, degree: int
) -> None:
    prob = general_problem(problem, n_ctrl, degree)
    model = model_of(prob)
    ctrl = general_path(prob, n_ctrl, 10.9)
    info = information_matrix(n_ctrl)
    s_t = 0.37
    for start, add in ((info, np.zeros((3, 3))), (np.zeros((3, 3)), info)):
        value, grad, matrix = cre(prob, ctrl, s_t, start, add)
        Y, dY = information.cre_information(ctrl, prob.knots, degree, s_t, start, model, N_STEPS)
        ref_value, ref_grad = information.schatten_gradient(Y + add, dY, MU)
        assert value == pytest.approx(ref_value, rel=RTOL_REF)
        assert_rel(grad, ref_grad)
        assert_rel(matrix, Y + add)
    value, grad, matrix = og(prob, ctrl, s_t, info)
    G, dG = information.observability_gramian(ctrl, prob.knots, degree, s_t, model, N_STEPS)
    ref_value, ref_grad = information.schatten_gradient(G + info, dG, MU)
    assert value == pytest.approx(ref_value, rel=RTOL_REF)
    assert_rel(grad, ref_grad)
    quad = (prob.T_inv, prob.M, prob.nodes_per_span)
    E, dE = kernels.energy(ctrl, prob.knots, degree, s_t, *quad)
    ref_E, ref_dE = tasks.energy(ctrl, prob.knots, degree, s_t, *quad)
    assert E == pytest.approx(ref_E, rel=RTOL_REF)
    assert_rel(dE, ref_dE)
    short = general_path(prob, n_ctrl, 1.3)
    reg = (prob.cfg.delta_min, prob.cfg.delta_max, prob.nodes_per_span)
    U, dU = kernels.regularity(short, prob.knots, degree, s_t, *reg)
    ref_U, ref_dU = tasks.regularity(short, prob.knots, degree, s_t, *reg)
    assert ref_U > 0.0
    assert U == pytest.approx(ref_U, rel=RTOL_REF)
    assert_rel(dU, ref_dU)
    q, J = kernels.coherency(ctrl, prob.knots, degree, s_t)
    ref_q, ref_J = tasks.coherency(ctrl, prob.knots, degree, s_t)
    assert_rel(q, ref_q)
    assert_rel(J, ref_J)


def test_cre_gradient_matches_central_differences_on_a_general_model(
    problem: PlanningProblem,
) -> None:
    prob = general_problem(problem, 7, 4)
    ctrl = general_path(prob, 1, 10.9)
    info = information_matrix(1)
    zero = np.zeros((3, 3))

    def run(c: Array) -> tuple[float, Array, Array]:
        return cre(prob, c, 0.2, info, zero)

    assert_rel(run(ctrl)[1], central_difference(lambda c: run(c)[0], ctrl), RTOL_FD)


# --------------------------------------------------------------------------------------------
# energy, regularity, coherency
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("s_t", S_T)
def test_energy_matches_reference(problem: PlanningProblem, seed: int, s_t: float) -> None:
    ctrl = table1_path(problem, seed)
    args = (problem.T_inv, problem.M, problem.nodes_per_span)
    E, dE = kernels.energy(ctrl, problem.knots, problem.degree, s_t, *args)
    ref_E, ref_dE = tasks.energy(ctrl, problem.knots, problem.degree, s_t, *args)
    assert E == pytest.approx(ref_E, rel=RTOL_REF)
    assert_rel(dE, ref_dE)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("s_t", S_T)
def test_regularity_matches_reference_while_active(
    problem: PlanningProblem, seed: int, s_t: float
) -> None:
    ctrl = short_path(problem, seed)
    args = (problem.cfg.delta_min, problem.cfg.delta_max, problem.nodes_per_span)
    U, dU = kernels.regularity(ctrl, problem.knots, problem.degree, s_t, *args)
    ref_U, ref_dU = tasks.regularity(ctrl, problem.knots, problem.degree, s_t, *args)
    assert ref_U > 0.0, "the potential must be active for this test to mean something"
    assert U == pytest.approx(ref_U, rel=RTOL_REF)
    assert_rel(dU, ref_dU)


def test_regularity_vanishes_on_the_table1_path(problem: PlanningProblem) -> None:
    ctrl = table1_path(problem, 0)
    args = (problem.cfg.delta_min, problem.cfg.delta_max, problem.nodes_per_span)
    U, dU = kernels.regularity(ctrl, problem.knots, problem.degree, 0.0, *args)
    assert U == 0.0
    assert not dU.any()


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("s_t", S_T)
def test_coherency_matches_reference(problem: PlanningProblem, seed: int, s_t: float) -> None:
    ctrl = table1_path(problem, seed)
    q, J = kernels.coherency(ctrl, problem.knots, problem.degree, s_t)
    ref_q, ref_J = tasks.coherency(ctrl, problem.knots, problem.degree, s_t)
    assert_rel(q, ref_q)
    assert_rel(J, ref_J)


@pytest.mark.parametrize("s_t", S_T)
def test_quadrature_terms_match_central_differences(problem: PlanningProblem, s_t: float) -> None:
    long, short = table1_path(problem, 4), short_path(problem, 4)
    cfg = problem.cfg
    n = problem.nodes_per_span

    def E(c: Array) -> float:
        return kernels.energy(c, problem.knots, problem.degree, s_t, problem.T_inv, problem.M, n)[0]

    def U(c: Array) -> float:
        return kernels.regularity(
            c, problem.knots, problem.degree, s_t, cfg.delta_min, cfg.delta_max, n
        )[0]

    def q(c: Array) -> Array:
        return kernels.coherency(c, problem.knots, problem.degree, s_t)[0]

    dE = kernels.energy(long, problem.knots, problem.degree, s_t, problem.T_inv, problem.M, n)[1]
    assert_rel(dE, central_difference(E, long), RTOL_FD)
    dU = kernels.regularity(
        short, problem.knots, problem.degree, s_t, cfg.delta_min, cfg.delta_max, n
    )[1]
    assert_rel(dU, central_difference(U, short), RTOL_FD)
    J = kernels.coherency(long, problem.knots, problem.degree, s_t)[1]
    assert_rel(J.T, central_difference(q, long), RTOL_FD)


# --------------------------------------------------------------------------------------------
# prioritised composition
# --------------------------------------------------------------------------------------------


def _compare_prioritized(stack: list[tuple[Array, Array]], gradient: Array | None, n: int) -> None:
    u, N, kept = kernels.prioritized_velocity(stack, gradient, n)
    ref_u, ref_N, ref_kept = tasks.prioritized_velocity(stack, gradient, n)
    assert kept == ref_kept
    np.testing.assert_allclose(u, ref_u, rtol=0.0, atol=RTOL_REF * max(1.0, np.abs(ref_u).max()))
    np.testing.assert_allclose(N, ref_N, rtol=0.0, atol=RTOL_REF)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_prioritized_velocity_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 12
    J1 = rng.normal(size=(3, n))
    J2 = rng.normal(size=(1, n))
    J3 = rng.normal(size=(2, n))
    stack = [(J1, rng.normal(size=3)), (J2, rng.normal(size=1)), (J3, rng.normal(size=2))]
    _compare_prioritized(stack, rng.normal(size=n), n)
    _compare_prioritized(stack, None, n)


def test_prioritized_velocity_drops_inactive_and_dependent_tasks() -> None:
    rng = np.random.default_rng(7)
    n = 12
    J1 = rng.normal(size=(3, n))
    dependent = (2.0 * J1[0] - J1[2])[None, :]  # in the row space of task 1: J N_1 = 0
    inactive = np.zeros((1, n))  # an inactive potential
    J4 = rng.normal(size=(1, n))
    stack = [(J1, rng.normal(size=3)), (dependent, np.ones(1)), (inactive, np.ones(1)),
             (J4, rng.normal(size=1))]
    u, N, kept = kernels.prioritized_velocity(stack, None, n)
    assert kept == [True, False, False, True]
    _compare_prioritized(stack, rng.normal(size=n), n)


def test_prioritized_velocity_truncates_like_numpy_pinv() -> None:
    rng = np.random.default_rng(11)
    n = 12
    J1 = rng.normal(size=(1, n))
    rank2 = rng.normal(size=(2, n))
    J2 = np.vstack([rank2, rank2[0] + rank2[1]])  # 3 rows of rank 2: one singular value ~ 0
    stack = [(J1, rng.normal(size=1)), (J2, rng.normal(size=3))]
    _compare_prioritized(stack, rng.normal(size=n), n)


# --------------------------------------------------------------------------------------------
# the whole task law
# --------------------------------------------------------------------------------------------


def reference_objective(
    problem: PlanningProblem, planner: str, ctrl: Array, s_t: float, info: Array
) -> Objective | None:
    """Task 4's measure from the numpy references (information.py)."""
    model = model_of(problem)
    cfg = problem.cfg
    if planner == "cre":
        zero = np.zeros((3, 3))
        start, add = (info, zero) if cfg.prediction == "propagated" else (zero, info)
        Y, dY = information.cre_information(
            ctrl, problem.knots, problem.degree, s_t, start, model, cfg.horizon_steps
        )
        M = Y + add
    elif planner == "og":
        G, dY = information.observability_gramian(
            ctrl, problem.knots, problem.degree, s_t, model, cfg.horizon_steps
        )
        M = info + G
    else:
        return None
    value, grad = information.schatten_gradient(M, dY, cfg.schatten_mu)
    return Objective(value, grad, M)


def reference_law_step(
    problem: PlanningProblem, planner: str, ctrl: Array, s_t: float, q_hat: Array,
    info: Array, energy_spent: float,
) -> LawStep:
    """The task law composed from information.* and tasks.prioritized_velocity (numpy)."""
    cfg = problem.cfg
    dt = cfg.period
    q_gamma, J1 = tasks.coherency(ctrl, problem.knots, problem.degree, s_t)
    o1 = q_gamma - q_hat
    o1[2] = float(wrap(o1[2]))
    U, J2 = tasks.regularity(
        ctrl, problem.knots, problem.degree, s_t, cfg.delta_min, cfg.delta_max,
        problem.nodes_per_span,
    )
    # the keep-out barrier joins the regularity potential (zero without singular markers)
    B, dB = tasks.keep_out(ctrl, problem.knots, problem.degree, s_t, problem.law.avoid,
                           problem.law.keep_out, problem.nodes_per_span)
    U, J2 = U + B, J2 + dB
    E, J3 = tasks.energy(
        ctrl, problem.knots, problem.degree, s_t, problem.T_inv, problem.M, problem.nodes_per_span
    )
    o3 = E - (problem.energy_budget - energy_spent)
    stack: list[tuple[Array, Array]] = [(J1, -cfg.gain_coherency * o1)]
    if U > 0.0:
        rate = min(cfg.gain_regularity * U, cfg.regularity_speed_cap * float(np.linalg.norm(J2)))
        stack.append((J2[None, :], np.array([-rate])))
    stack.append((J3[None, :], np.array([-cfg.gain_energy * o3])))
    u, N, kept = tasks.prioritized_velocity(stack, None, 2 * problem.n_ctrl)
    if B > 0.0 and kept[1]:
        # while the barrier acts, what task 2 adds to u is capped at c in norm
        u_wo, _, _ = tasks.prioritized_velocity([stack[0], stack[2]], None, 2 * problem.n_ctrl)
        norm = float(np.linalg.norm(u - u_wo))
        if norm > cfg.regularity_speed_cap:
            u = u_wo + (u - u_wo) * (cfg.regularity_speed_cap / norm)
    if U <= 0.0:
        kept.insert(1, False)
    objective = reference_objective(problem, planner, ctrl, s_t, info)
    step = dt * u
    # the cap shrinks with the fraction of the budget left (planners.law_step)
    cap = cfg.step_cap * min(1.0, max(0.0, 1.0 - energy_spent / problem.energy_budget))
    if objective is not None and objective.value > 0.0:
        ascent = dt * cfg.gain_information * (N @ (objective.gradient / objective.value))
        norm = float(np.linalg.norm(ascent))
        if norm > cap:
            ascent *= cap / norm
        step = step + ascent
    new_ctrl = from_params(to_params(ctrl) + step)
    return LawStep(new_ctrl, o1, float(U), float(o3), objective, tuple(kept))


LAW_CASES = [
    # (planner, prediction, path, s_t, energy_spent)
    ("cre", "propagated", "table1", 0.0, 0.0),
    ("cre", "propagated", "table1", 0.37, 5.1),
    ("cre", "sum", "table1", 0.93, 14.0),
    ("og", "propagated", "table1", 0.37, 5.1),
    ("random", "propagated", "table1", 0.5, 7.0),
    ("cre", "propagated", "short", 0.2, 1.0),  # regularity active: four tasks in the stack
]


@pytest.mark.parametrize(
    ("planner", "prediction", "path", "s_t", "energy_spent"), LAW_CASES,
    ids=[f"{c[0]}-{c[1]}-{c[2]}-s{c[3]}" for c in LAW_CASES],
)
def test_law_step_equals_reference_composition(
    problem: PlanningProblem, planner: str, prediction: str, path: str, s_t: float,
    energy_spent: float,
) -> None:
    prob = replace(problem, cfg=replace(problem.cfg, prediction=prediction))
    ctrl = table1_path(prob, 5, 0.3) if path == "table1" else short_path(prob, 5)
    q_gamma = tasks.coherency(ctrl, prob.knots, prob.degree, s_t)[0]
    q_hat = q_gamma + np.array([0.05, -0.03, 0.02])
    info = information_matrix(5)
    got = law_step(prob, make_planner(planner), ctrl, s_t, q_hat, info, energy_spent)
    ref = reference_law_step(prob, planner, ctrl, s_t, q_hat, info, energy_spent)
    assert got.kept == ref.kept
    if path == "short":
        assert ref.regularity > 0.0 and ref.kept[1], "the regularity task must be in the stack"
    np.testing.assert_allclose(got.ctrl, ref.ctrl, rtol=0.0, atol=ATOL_LAW)
    np.testing.assert_allclose(got.coherency_error, ref.coherency_error, rtol=0.0, atol=ATOL_LAW)
    assert got.regularity == pytest.approx(ref.regularity, rel=ATOL_LAW, abs=ATOL_LAW)
    assert got.energy_error == pytest.approx(ref.energy_error, rel=0.0, abs=ATOL_LAW)
    if ref.objective is None:
        assert got.objective is None
    else:
        assert got.objective is not None
        assert got.objective.value == pytest.approx(ref.objective.value, rel=ATOL_LAW)
        assert_rel(got.objective.gradient, ref.objective.gradient, ATOL_LAW)
        assert_rel(got.objective.matrix, ref.objective.matrix, ATOL_LAW)
    assert got.ctrl.shape == ctrl.shape and got.ctrl.flags["C_CONTIGUOUS"]
    assert all(isinstance(k, bool) for k in got.kept)


# --------------------------------------------------------------------------------------------
# the keep-out barrier (task 2, markers whose measurement is singular there)
# --------------------------------------------------------------------------------------------


def bearing_problem(cap: float | None = None) -> PlanningProblem:
    """The default problem with both markers (0, +-1) measured by bearings (keep_out 0.5 m)."""
    config = RunConfig()
    config = replace(config, sensing=replace(config.sensing, models=("bearing", "bearing")))
    if cap is not None:
        config = replace(config, planner=replace(config.planner, regularity_speed_cap=cap))
    return PlanningProblem.from_config(config)


def near_marker_path(seed: int) -> Array:
    """A ~5 m path along y = -1.3, 0.3 m under the marker (0, -1): |gamma'| ~ 5 > delta_max,
    so U = 0 and only the keep-out barrier is active."""
    base = np.column_stack([np.linspace(-2.0, 3.0, 6), np.full(6, -1.3)])
    return np.asarray(base + np.random.default_rng(seed).normal(0.0, 0.03, base.shape))


def test_only_singular_markers_are_kept_out(problem: PlanningProblem) -> None:
    assert problem.law.avoid.shape == (0, 2)  # squared ranges: the barrier is off
    np.testing.assert_array_equal(bearing_problem().law.avoid, bearing_problem().markers)
    assert bearing_problem().law.keep_out == RunConfig().sensing.keep_out


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("s_t", S_T[:2])
def test_keep_out_matches_reference(seed: int, s_t: float) -> None:
    prob = bearing_problem()
    ctrl = near_marker_path(seed)
    args = (prob.law.avoid, prob.law.keep_out, prob.nodes_per_span)
    B, dB = kernels.keep_out(ctrl, prob.knots, prob.degree, s_t, *args)
    ref_B, ref_dB = tasks.keep_out(ctrl, prob.knots, prob.degree, s_t, *args)
    assert ref_B > 0.0, "the barrier must be active for this test to mean something"
    assert B == pytest.approx(ref_B, rel=RTOL_REF)
    assert_rel(dB, ref_dB)
    fd = central_difference(
        lambda c: kernels.keep_out(c, prob.knots, prob.degree, s_t, *args)[0], ctrl
    )
    assert_rel(dB, fd, RTOL_FD)


def test_keep_out_is_exactly_zero_out_of_reach(problem: PlanningProblem) -> None:
    prob = bearing_problem()
    args = (prob.law.keep_out, prob.nodes_per_span)
    for avoid, ctrl in [
        (problem.law.avoid, near_marker_path(0)),  # squared ranges: no singular marker
        (prob.law.avoid, table1_path(prob, 0)),  # every node farther than keep_out
    ]:
        B, dB = kernels.keep_out(ctrl, prob.knots, prob.degree, 0.0, avoid, *args)
        assert B == 0.0 and not dB.any()
        ref_B, ref_dB = tasks.keep_out(ctrl, prob.knots, prob.degree, 0.0, avoid, *args)
        assert ref_B == 0.0 and not ref_dB.any()


@pytest.mark.parametrize("cap", [5.0, 1e-3])
@pytest.mark.parametrize("planner", ["cre", "og", "random"])
def test_law_step_with_the_barrier_equals_reference(planner: str, cap: float) -> None:
    """The barrier in task 2 (U = 0 here, so task 2 is the barrier alone), with the cap on what
    task 2 adds to u inactive (c = 5 m/s) and active (c = 1e-3 m/s)."""
    prob = bearing_problem(cap)
    ctrl = near_marker_path(5)
    s_t = 0.05
    q_hat = tasks.coherency(ctrl, prob.knots, prob.degree, s_t)[0] + np.array([0.02, 0.01, 0.01])
    info = information_matrix(5)
    got = law_step(prob, make_planner(planner), ctrl, s_t, q_hat, info, 1.0)
    ref = reference_law_step(prob, planner, ctrl, s_t, q_hat, info, 1.0)
    assert ref.regularity > 0.0 and ref.kept[1], "the barrier must be in the stack"
    assert got.kept == ref.kept
    np.testing.assert_allclose(got.ctrl, ref.ctrl, rtol=0.0, atol=ATOL_LAW)
    assert got.regularity == pytest.approx(ref.regularity, rel=ATOL_LAW, abs=ATOL_LAW)
    # the barrier pushes the path's middle down, away from the marker (0, -1)
    if planner == "random" and cap == 5.0:
        assert got.ctrl[2, 1] < ctrl[2, 1]


def test_the_regularity_rate_saturates(problem: PlanningProblem) -> None:
    """xdot_2 = -min(K2 U, c |grad U|): with c small the regularity request is capped (the
    kernel still equals the reference composition), with c large it is K2 U as in the paper."""
    ctrl = short_path(problem, 5)
    s_t = 0.2
    q_hat = tasks.coherency(ctrl, problem.knots, problem.degree, s_t)[0]
    info = information_matrix(5)
    steps = {}
    for cap in (1e-3, 1e6):
        config = RunConfig(planner=replace(RunConfig().planner, regularity_speed_cap=cap))
        prob = PlanningProblem.from_config(config)
        got = law_step(prob, make_planner("random"), ctrl, s_t, q_hat, info, 1.0)
        ref = reference_law_step(prob, "random", ctrl, s_t, q_hat, info, 1.0)
        assert ref.kept[1], "the regularity task must be in the stack"
        np.testing.assert_allclose(got.ctrl, ref.ctrl, rtol=0.0, atol=ATOL_LAW)
        steps[cap] = got.ctrl - ctrl
    U, dU = tasks.regularity(ctrl, problem.knots, problem.degree, s_t, problem.cfg.delta_min,
                             problem.cfg.delta_max, problem.nodes_per_span)
    assert problem.cfg.gain_regularity * U > 1e-3 * float(np.linalg.norm(dU)), "cap inactive"
    assert not np.allclose(steps[1e-3], steps[1e6], rtol=0.0, atol=1e-6)

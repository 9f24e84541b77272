"""The augmented state q = (x, y, theta, l_1 .. l_k): the general-n kernels against their numpy
references (1e-10), against central differences, and at n = 3 against the paper's kernels.

Every sensor model x planner measure (CRE, CG = CRE with W = 0, OG) x criterion block (the whole
state, the robot's pose, the landmarks). The references are ``information.cre_information``,
``observability_gramian`` and ``marginal_gradient`` with ``PathModel.slots``; the
landmark columns of a row (minus its position columns) are checked against each model's h.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.core import bspline, information, kernels, sensors
from sensectl.core.kernels.gramian_n import og_cost_grad_n
from sensectl.core.kernels.riccati_n import cre_cost_grad_n
from sensectl.core.kernels.state import StateSpec, row_slots, state_size
from sensectl.planners import PlanningProblem, ProblemData, from_params, to_params

RTOL_REF = 1e-10  # kernel vs reference: the same discrete scheme, they differ by rounding only
RTOL_FD = 1e-6  # the kernels' gradients vs central differences of their costs
FD_STEP = 1e-6  # [m] on one control-point coordinate
FD_STEP_OG = 1e-4  # OG's matrix spans ~1e3 in eigenvalues (see test_kernels)
RTOL_IVP = 1e-6  # the RK4 reference vs an adaptive integrator (discretisation error)
FD_STEP_ROW = 1e-6  # [m] on a marker's position, for the landmark columns of a row
RTOL_ROW = 1e-7
N_STEPS = 40
MU = -10.0
S_T = 0.37
MARKERS = np.array([[0.0, 1.0], [0.0, -1.0], [-4.0, 2.5], [-7.0, -2.0]])
LANDMARKS = np.array([1, 3], dtype=np.int64)  # markers 1 and 3 estimated: n = 7
SLOTS = row_slots(np.arange(4), LANDMARKS)  # one row per marker: (-1, 0, -1, 1)
N = state_size(SLOTS)
BLOCKS = {"full": tuple(range(N)), "robot": (0, 1, 2), "landmarks": tuple(range(3, N))}
MODELS = [*sensors.NAMES, "mixed"]
MEASURES = ("cre", "cg", "og")

Array = np.ndarray[Any, np.dtype[np.float64]]


def codes(model: str) -> Array:
    if model == "mixed":
        return np.array([0, 1, 2, 3], dtype=np.int64)
    return np.full(MARKERS.shape[0], sensors.NAMES.index(model), dtype=np.int64)


FULL_R = np.array([[0.9, 0.2, 0.1, 0.0], [0.2, 0.7, 0.0, 0.1], [0.1, 0.0, 1.1, 0.0],
                   [0.0, 0.1, 0.0, 0.8]])


def make_problem(model: str, R: Array = FULL_R) -> PlanningProblem:
    """Four markers of ``model`` with a full R (couplings between landmarks and with known
    markers), a V with off-diagonal terms, v != 1, degree 4."""
    base = PlanningProblem.from_config(RunConfig())
    data = ProblemData(markers=MARKERS, models=codes(model), R=R,
                       V=np.array([[0.9, 0.3], [0.3, 0.5]]), T=base.T, M=base.M, speed=0.8,
                       energy_budget=base.energy_budget)
    return PlanningProblem.assemble(data, n_ctrl=7, degree=4, cfg=base.cfg)


def path(problem: PlanningProblem) -> Array:
    """A bent 10.9 m path from (-10.4, -0.5), clear of every marker."""
    xi = bspline.greville(problem.knots, problem.degree)
    heading = -0.3 + 0.8 * np.sin(np.pi * xi)
    line = np.stack([-10.4 + 10.9 * xi * np.cos(heading), -0.5 + 10.9 * xi * np.sin(heading)],
                    axis=1)
    return np.ascontiguousarray(line + np.random.default_rng(5).normal(0.0, 0.2, line.shape))


def prior(n: int, seed: int = 3) -> Array:
    A = np.random.default_rng(seed).normal(0.0, 1.0, (n, n))
    return np.asarray(A @ A.T + 6.0 * np.eye(n))


def spec(problem: PlanningProblem, measure: str) -> tuple[Any, ...]:
    info = problem.information._replace(n_steps=N_STEPS, mu=MU)
    if measure == "cg":
        info = info._replace(W=np.zeros((2, 2)))
    return tuple(info)


def kernel(problem: PlanningProblem, measure: str, ctrl: Array, block: tuple[int, ...],
           slots: Array = SLOTS) -> tuple[float, Array, Array]:
    n = state_size(slots)
    state = tuple(StateSpec(slots, np.array(block, dtype=np.int64)))
    Y0 = prior(n)
    if measure == "og":
        return og_cost_grad_n(ctrl, tuple(problem.spline), S_T, Y0, spec(problem, measure), state)
    return cre_cost_grad_n(ctrl, tuple(problem.spline), S_T, Y0, np.zeros((n, n)),
                           spec(problem, measure), state)


def model_of(problem: PlanningProblem, measure: str) -> information.PathModel:
    W = np.zeros((2, 2)) if measure == "cg" else problem.W
    return information.PathModel(problem.markers, problem.R_inv, W, problem.speed,
                                 tuple(int(c) for c in problem.information.models),
                                 tuple(int(i) for i in SLOTS))


def reference_matrix(problem: PlanningProblem, measure: str, ctrl: Array) -> tuple[Array, Array]:
    """M (n, n) and dM/dp (2N, n, n) by forward sensitivities."""
    model = model_of(problem, measure)
    if measure == "og":
        G, dG = information.observability_gramian(ctrl, problem.knots, problem.degree, S_T,
                                                  model, N_STEPS)
        return G + prior(N), dG
    return information.cre_information(ctrl, problem.knots, problem.degree, S_T, prior(N),
                                       model, N_STEPS)


def assert_rel(actual: Any, expected: Any, rtol: float) -> None:
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = float(np.abs(expected).max())
    assert scale > 0.0, "an identically zero reference checks nothing"
    assert float(np.abs(actual - expected).max()) <= rtol * scale


@pytest.mark.parametrize("measure", MEASURES)
@pytest.mark.parametrize("model", MODELS)
def test_general_kernels_match_the_reference(model: str, measure: str) -> None:
    problem = make_problem(model)
    ctrl = path(problem)
    M, dM = reference_matrix(problem, measure, ctrl)
    for name, block in BLOCKS.items():
        value, grad, matrix = kernel(problem, measure, ctrl, block)
        S, dS = information.marginal_gradient(M, dM, block)
        ref_value, ref_grad = information.schatten_gradient(S, dS, MU)
        assert value == pytest.approx(ref_value, rel=RTOL_REF), name
        assert_rel(grad, ref_grad, RTOL_REF)
        assert_rel(matrix, M, RTOL_REF)


@pytest.mark.parametrize("measure", MEASURES)
def test_with_a_diagonal_r_the_general_kernels_match_the_reference(measure: str) -> None:
    """The common case: R^-1 couples no markers, so the landmark block of c I is 2 x 2 blocks
    and the landmark rows read the landmark's own marker only."""
    problem = make_problem("mixed", np.diag(np.diag(FULL_R)))
    ctrl = path(problem)
    M, dM = reference_matrix(problem, measure, ctrl)
    for name, block in BLOCKS.items():
        value, grad, matrix = kernel(problem, measure, ctrl, block)
        ref_value, ref_grad = information.schatten_gradient(
            *information.marginal_gradient(M, dM, block), MU)
        assert value == pytest.approx(ref_value, rel=RTOL_REF), name
        assert_rel(grad, ref_grad, RTOL_REF)
        assert_rel(matrix, M, RTOL_REF)


RB_MARKERS = MARKERS[:3]
RB_ESTIMATED = np.array([2, 0], dtype=np.int64)  # markers 2 and 0 (slots 0, 1): n = 7


def range_bearing_problem(sensor: str) -> tuple[PlanningProblem, Array]:
    """Three markers of the compound ``sensor`` (six rows), markers 2 and 0 estimated."""
    base = PlanningProblem.from_config(RunConfig())
    row_codes, owner = sensors.expand([sensor] * RB_MARKERS.shape[0])
    data = ProblemData(markers=RB_MARKERS[owner], models=row_codes,
                       R=np.diag(np.tile([0.05, 0.01], RB_MARKERS.shape[0])),
                       V=np.array([[0.9, 0.3], [0.3, 0.5]]), T=base.T, M=base.M, speed=0.8,
                       energy_budget=base.energy_budget)
    problem = PlanningProblem.assemble(data, n_ctrl=7, degree=4, cfg=base.cfg)
    return problem, row_slots(owner, RB_ESTIMATED)


@pytest.mark.parametrize("measure", MEASURES)
@pytest.mark.parametrize("sensor", list(sensors.COMPOUND))
def test_range_bearing_landmarks_share_their_columns(sensor: str, measure: str) -> None:
    """Two rows of one marker read the same landmark columns: kernels against the reference
    for every block, and against central differences for the landmarks' block."""
    problem, slots = range_bearing_problem(sensor)
    assert slots.tolist() == [1, 1, -1, -1, 0, 0]
    ctrl = path(problem)
    model = information.PathModel(problem.markers, problem.R_inv,
                                  np.zeros((2, 2)) if measure == "cg" else problem.W,
                                  problem.speed, tuple(int(c) for c in problem.information.models),
                                  tuple(int(i) for i in slots))
    if measure == "og":
        G, dM = information.observability_gramian(ctrl, problem.knots, problem.degree, S_T,
                                                  model, N_STEPS)
        M = G + prior(N)
    else:
        M, dM = information.cre_information(ctrl, problem.knots, problem.degree, S_T, prior(N),
                                            model, N_STEPS)
    for name, block in BLOCKS.items():
        value, grad, matrix = kernel(problem, measure, ctrl, block, slots)
        ref_value, ref_grad = information.schatten_gradient(
            *information.marginal_gradient(M, dM, block), MU)
        assert value == pytest.approx(ref_value, rel=RTOL_REF), name
        assert_rel(grad, ref_grad, RTOL_REF)
        assert_rel(matrix, M, RTOL_REF)
    step = FD_STEP_OG if measure == "og" else FD_STEP
    _, grad, _ = kernel(problem, measure, ctrl, BLOCKS["landmarks"], slots)
    p = to_params(ctrl)
    for i in (0, p.size // 2 + 3):  # one x and one y coordinate
        e = np.zeros_like(p)
        e[i] = step
        hi, lo = (kernel(problem, measure, np.ascontiguousarray(from_params(p + d)),
                         BLOCKS["landmarks"], slots)[0] for d in (e, -e))
        assert grad[i] == pytest.approx((hi - lo) / (2.0 * step), rel=RTOL_FD, abs=1e-9)


@pytest.mark.parametrize("measure", MEASURES)
@pytest.mark.parametrize("block", list(BLOCKS))
def test_general_gradients_match_central_differences(measure: str, block: str) -> None:
    problem = make_problem("mixed")
    ctrl = path(problem)
    step = FD_STEP_OG if measure == "og" else FD_STEP
    _, grad, _ = kernel(problem, measure, ctrl, BLOCKS[block])
    p = to_params(ctrl)
    fd = np.empty_like(p)
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = step
        hi = kernel(problem, measure, np.ascontiguousarray(from_params(p + e)), BLOCKS[block])[0]
        lo = kernel(problem, measure, np.ascontiguousarray(from_params(p - e)), BLOCKS[block])[0]
        fd[i] = (hi - lo) / (2.0 * step)
    assert_rel(grad, fd, RTOL_FD)


@pytest.mark.parametrize("model", MODELS)
def test_at_n_3_the_general_kernels_are_the_papers(model: str) -> None:
    problem = make_problem(model)
    ctrl = path(problem)
    none = np.full(4, -1, dtype=np.int64)
    Y0 = prior(3)
    for measure in MEASURES:
        general = kernel(problem, measure, ctrl, (0, 1, 2), none)
        if measure == "og":
            paper = kernels.og_cost_grad(ctrl, problem.spline, S_T, Y0, spec(problem, measure))
        else:
            paper = kernels.cre_cost_grad(ctrl, problem.spline, S_T, Y0, np.zeros((3, 3)),
                                          spec(problem, measure))
        assert general[0] == pytest.approx(paper[0], rel=RTOL_REF), measure
        assert_rel(general[1], paper[1], RTOL_REF)
        assert_rel(general[2], paper[2], RTOL_REF)


def test_the_rk4_reference_converges_to_the_riccati_solution() -> None:
    problem = make_problem("mixed")
    ctrl = path(problem)
    model = model_of(problem, "cre")
    Y, _ = information.cre_information(ctrl, problem.knots, problem.degree, S_T, prior(N), model,
                                       200)
    exact = information.cre_information_ivp(ctrl, problem.knots, problem.degree, S_T, prior(N),
                                            model)
    assert_rel(Y, exact, RTOL_IVP)


@pytest.mark.parametrize("model", sensors.NAMES)
def test_a_landmarks_columns_are_the_derivative_of_h_by_its_position(model: str) -> None:
    q = np.array([-3.0, 0.4, 0.7])
    path_model = information.PathModel(MARKERS, np.eye(4), np.eye(2), 1.0,
                                       tuple(int(c) for c in codes(model)),
                                       tuple(int(i) for i in SLOTS))
    _, H, dH = information.state_rows(q, path_model)
    for slot, marker in enumerate(LANDMARKS):
        for axis in range(2):
            moved = [MARKERS.copy(), MARKERS.copy()]
            moved[0][marker, axis] += FD_STEP_ROW
            moved[1][marker, axis] -= FD_STEP_ROW
            hi, lo = (sensors.reference_rows(q, m, path_model.codes)[0] for m in moved)
            fd = (hi - lo) / (2.0 * FD_STEP_ROW)
            if sensors.ANGLES[int(codes(model)[marker])]:
                fd = np.angle(np.exp(1j * (hi - lo))) / (2.0 * FD_STEP_ROW)
            col = 3 + 2 * slot + axis
            assert H[:, col] == pytest.approx(fd, rel=RTOL_ROW, abs=RTOL_ROW)
            assert np.all(H[np.arange(4) != marker, col] == 0.0)
    # the landmark columns' derivatives along the pose are minus the position columns'
    for slot, marker in enumerate(LANDMARKS):
        col = 3 + 2 * slot
        np.testing.assert_array_equal(dH[marker, col : col + 2], -dH[marker, :2])


def test_the_marginal_information_is_the_schur_complement() -> None:
    M = prior(N, seed=8)
    b = np.array(BLOCKS["landmarks"])
    o = np.array(BLOCKS["robot"])
    schur = M[np.ix_(b, b)] - M[np.ix_(b, o)] @ np.linalg.solve(M[np.ix_(o, o)], M[np.ix_(o, b)])
    assert_rel(information.marginal(M, BLOCKS["landmarks"]), schur, 1e-12)
    np.testing.assert_array_equal(information.marginal(M, BLOCKS["full"]), M)
    # and its derivative along a symmetric direction against central differences
    D = prior(N, seed=9)
    _, dS = information.marginal_gradient(M, D[None], BLOCKS["landmarks"])
    eps = 1e-6
    fd = (information.marginal(M + eps * D, BLOCKS["landmarks"])
          - information.marginal(M - eps * D, BLOCKS["landmarks"])) / (2.0 * eps)
    assert_rel(dS[0], fd, RTOL_FD)

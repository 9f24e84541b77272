"""Information measures (eqs. 3-4, 7, 9) and the tasks of the law (eqs. 6, 13, 15-16): gradients
against central differences, invariants, and RK4 against an adaptive integrator."""

from __future__ import annotations

import numpy as np
import pytest

from sensectl.core import information as inf
from sensectl.core import tasks
from sensectl.planners import from_params, to_params

RTOL_GRAD = 1e-6  # issue target for every analytic gradient vs central differences
FD_STEP = 1e-6  # [m] central-difference step on control points
RTOL_IVP = 1e-6  # 200-step RK4 against Radau at 1e-10 tolerance
N_STEPS = 50  # the discrete derivative is exact for any step count; 50 keeps the FD loops fast
MU = -10.0
S_T = [0.0, 0.37, 0.93]


def central_difference(fun, ctrl: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """d fun / dp for p = (x_1..x_N, y_1..y_N); fun may return a scalar or an array."""
    p = to_params(ctrl)
    rows = []
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = FD_STEP
        rows.append(
            (np.asarray(fun(from_params(p + e))) - np.asarray(fun(from_params(p - e))))
            / (2 * FD_STEP)
        )
    return np.array(rows)


def assert_gradient(exact: np.ndarray, fd: np.ndarray) -> None:
    scale = np.abs(fd).max()
    assert scale > 0, "a gradient that is identically zero checks nothing"
    assert np.abs(exact - fd).max() / scale < RTOL_GRAD


def test_schatten_norm_brackets_lambda_min() -> None:
    M = np.diag([2.0, 5.0, 40.0])
    value = inf.schatten(M, MU)
    assert 3 ** (1 / MU) * 2.0 <= value <= 2.0
    assert abs(inf.schatten(M, -200.0) - 2.0) < 1e-2


def test_schatten_gradient_on_a_matrix_path() -> None:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    M0 = A @ A.T + np.eye(3)
    dM = rng.normal(size=(4, 3, 3))
    dM = dM + np.transpose(dM, (0, 2, 1))
    _, grad = inf.schatten_gradient(M0, dM, MU)
    for p in range(4):
        h = 1e-6
        fd = (inf.schatten(M0 + h * dM[p], MU) - inf.schatten(M0 - h * dM[p], MU)) / (2 * h)
        assert abs(grad[p] - fd) <= RTOL_GRAD * max(1.0, abs(fd))


@pytest.mark.parametrize("s_t", S_T)
def test_cre_gradient_matches_central_differences(setup, s_t: float) -> None:  # type: ignore[no-untyped-def]
    knots, ctrl, model, Y0 = setup["knots"], setup["ctrl"], setup["model"], setup["Y0"]
    Y, dY = inf.cre_information(ctrl, knots, 3, s_t, Y0, model, N_STEPS)
    _, grad = inf.schatten_gradient(Y, dY, MU)

    def cost(c: np.ndarray) -> float:
        return inf.schatten(inf.cre_information(c, knots, 3, s_t, Y0, model, N_STEPS)[0], MU)

    assert_gradient(grad, central_difference(cost, ctrl))


@pytest.mark.parametrize("s_t", S_T)
def test_gramian_gradient_matches_central_differences(setup, s_t: float) -> None:  # type: ignore[no-untyped-def]
    """dG/dp entry by entry (the Gramian's entries reach 1e5, so differencing the Schatten norm
    itself would drown in the eigen-solver's rounding); then the chain rule through eq. (9)."""
    knots, ctrl, model, Y0 = setup["knots"], setup["ctrl"], setup["model"], setup["Y0"]
    G, dG = inf.observability_gramian(ctrl, knots, 3, s_t, model, N_STEPS)
    fd = central_difference(
        lambda c: inf.observability_gramian(c, knots, 3, s_t, model, N_STEPS)[0], ctrl
    )
    for a, b in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]:
        assert_gradient(dG[:, a, b], fd[:, a, b])
    _, grad = inf.schatten_gradient(G + Y0, dG, MU)
    lam, vec = np.linalg.eigh(G + Y0)
    chain = np.einsum("ik,pij,jk->pk", vec, dG, vec) @ (
        np.sum(lam**MU) ** (1 / MU - 1) * lam ** (MU - 1)
    )
    np.testing.assert_allclose(grad, chain, rtol=1e-10)


@pytest.mark.parametrize("s_t", S_T)
def test_energy_gradient_matches_central_differences(setup, s_t: float) -> None:  # type: ignore[no-untyped-def]
    knots, ctrl, T, M = setup["knots"], setup["ctrl"], setup["T"], setup["M"]
    T_inv = np.linalg.inv(T)
    _, grad = tasks.energy(ctrl, knots, 3, s_t, T_inv, M, 8)
    fd = central_difference(lambda c: tasks.energy(c, knots, 3, s_t, T_inv, M, 8)[0], ctrl)
    assert_gradient(grad, fd)


def test_straight_line_energy_is_length_times_rim_speed_norm(setup) -> None:  # type: ignore[no-untyped-def]
    from sensectl.core import bspline

    knots, T, M = setup["knots"], setup["T"], setup["M"]
    ctrl = np.array([[0.0, 0.0], [1.0, 0.0]])[0] + 10.0 * bspline.greville(knots, 3)[
        :, None
    ] * np.array([1.0, 0.0])
    E, _ = tasks.energy(ctrl, knots, 3, 0.0, np.linalg.inv(T), M, 8)
    assert abs(E - 10.0 * np.sqrt(2.0)) < 1e-9  # rim speeds (1, 1) m/s with M = r^2 I


def test_regularity_potential_and_gradient(setup) -> None:  # type: ignore[no-untyped-def]
    knots = setup["knots"]
    # a path that slows down (|gamma'| below delta_max) near its end
    ctrl = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.5], [2.6, 0.7], [2.8, 0.75], [2.85, 0.76]])
    U, grad = tasks.regularity(ctrl, knots, 3, 0.1, 0.5, 2.0, 8)
    assert U > 0
    fd = central_difference(lambda c: tasks.regularity(c, knots, 3, 0.1, 0.5, 2.0, 8)[0], ctrl)
    assert_gradient(grad, fd)
    # far from the singularity the potential and its slope vanish
    U_far, grad_far = tasks.regularity(10 * ctrl, knots, 3, 0.1, 0.05, 0.1, 8)
    assert U_far == 0.0 and not grad_far.any()


def test_regularity_density_shape() -> None:
    delta = np.array([0.5 + 1e-9, 1.0, 1.999, 2.0, 3.0])
    U, dU = tasks.regularity_density(delta, 0.5, 2.0)
    assert U[0] > 1e5 and U[-1] == 0 and U[-2] == 0
    assert np.all(np.diff(U) <= 0) and np.all(dU <= 0)
    assert abs(U[2]) < 1e-8  # vanishing with vanishing slope at delta_max


#: A path along y = -1.3 under the marker (0, -1) (0.3 m from it, inside the 0.5 m keep-out
#: radius) and far from the marker (0, 3); |gamma'| ~ 5 > delta_max, so only the barrier acts.
KEEP_OUT_CTRL = np.array([[-2.0, -1.3], [-1.0, -1.25], [0.0, -1.35], [1.0, -1.2], [2.0, -1.3],
                          [3.0, -1.3]])
KEEP_OUT_MARKERS = np.array([[0.0, -1.0], [0.0, 3.0]])
KEEP_OUT_RADIUS = 0.5


@pytest.mark.parametrize("s_t", S_T[:2])
def test_keep_out_barrier_and_gradient(setup, s_t: float) -> None:  # type: ignore[no-untyped-def]
    knots = setup["knots"]
    args = (KEEP_OUT_MARKERS, KEEP_OUT_RADIUS, 8)
    B, grad = tasks.keep_out(KEEP_OUT_CTRL, knots, 3, s_t, *args)
    assert B > 0
    fd = central_difference(lambda c: tasks.keep_out(c, knots, 3, s_t, *args)[0], KEEP_OUT_CTRL)
    assert_gradient(grad, fd)
    # the path's part near the marker is pushed away from it (down, y < -1)
    assert grad[KEEP_OUT_CTRL.shape[0] + 2] > 0.0


def test_keep_out_barrier_is_exactly_zero_without_a_marker_in_reach(setup) -> None:  # type: ignore[no-untyped-def]
    knots = setup["knots"]
    for avoid, radius, ctrl in [
        (np.zeros((0, 2)), KEEP_OUT_RADIUS, KEEP_OUT_CTRL),  # no singular marker
        (KEEP_OUT_MARKERS, 0.0, KEEP_OUT_CTRL),  # keep_out = 0
        (KEEP_OUT_MARKERS, KEEP_OUT_RADIUS, KEEP_OUT_CTRL + [0.0, -0.25]),  # every node >= r
    ]:
        B, grad = tasks.keep_out(ctrl, knots, 3, 0.1, avoid, radius, 8)
        assert B == 0.0 and not grad.any()


def test_keep_out_density_shape() -> None:
    d = np.array([0.0, 1e-7, 0.1, 0.3, 0.4999999, 0.5, 0.7])
    B, dB = tasks.keep_out_density(d, 0.5)
    assert B[0] == B[1] > 1e11 and dB[0] == dB[1] == 0.0  # floored, finite, flat
    assert np.all(np.diff(B) <= 0) and np.all(dB <= 0)
    assert B[-1] == B[-2] == 0.0 and dB[-1] == dB[-2] == 0.0
    assert B[-3] < 1e-12 and abs(dB[-3]) < 1e-5  # vanishing with its slope at d = r (C1)


@pytest.mark.parametrize("s_t", S_T)
def test_coherency_jacobian_matches_central_differences(setup, s_t: float) -> None:  # type: ignore[no-untyped-def]
    knots, ctrl = setup["knots"], setup["ctrl"]
    _, J = tasks.coherency(ctrl, knots, 3, s_t)
    fd = central_difference(lambda c: tasks.coherency(c, knots, 3, s_t)[0], ctrl)
    for row in range(3):
        assert_gradient(J[row], fd[:, row])


def test_rk4_converges_to_adaptive_reference(setup) -> None:  # type: ignore[no-untyped-def]
    knots, ctrl, model, Y0 = setup["knots"], setup["ctrl"], setup["model"], setup["Y0"]
    ref = inf.cre_information_ivp(ctrl, knots, 3, 0.0, Y0, model)
    errors = []
    for n in (25, 50, 100, 200):  # 200 steps: the planner's default horizon
        Y, _ = inf.cre_information(ctrl, knots, 3, 0.0, Y0, model, n)
        errors.append(np.abs(Y - ref).max() / np.abs(ref).max())
    assert errors[-1] < RTOL_IVP
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False))  # monotone convergence

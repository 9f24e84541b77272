"""B-spline invariants: partition of unity, derivatives, linear precision, agreement with scipy."""

import numpy as np
import pytest

from sensectl.core import bspline

ATOL_ALGEBRA = 1e-12  # exact algebra up to rounding
RTOL_FD = 1e-6  # central differences with h = 1e-6 on cubic polynomials

CASES = [(6, 3), (8, 3), (7, 4), (5, 2)]


@pytest.mark.parametrize(("n_ctrl", "degree"), CASES)
def test_partition_of_unity_and_nonnegativity(n_ctrl: int, degree: int) -> None:
    knots = bspline.clamped_uniform_knots(n_ctrl, degree)
    s = np.linspace(0.0, 1.0, 257)
    B = bspline.dense_basis(knots, degree, s, degree)
    np.testing.assert_allclose(B[0].sum(axis=1), 1.0, atol=ATOL_ALGEBRA)
    assert (B[0] >= -ATOL_ALGEBRA).all()
    for k in range(1, degree + 1):  # derivatives of a constant vanish
        np.testing.assert_allclose(B[k].sum(axis=1), 0.0, atol=1e-9)


@pytest.mark.parametrize(("n_ctrl", "degree"), CASES)
def test_matches_scipy_reference(n_ctrl: int, degree: int) -> None:
    knots = bspline.clamped_uniform_knots(n_ctrl, degree)
    s = np.linspace(0.0, 1.0, 101)
    B = bspline.dense_basis(knots, degree, s, degree)
    for nu in range(degree + 1):
        np.testing.assert_allclose(B[nu], bspline.basis_matrix(knots, degree, s, nu), atol=1e-9)


@pytest.mark.parametrize(("n_ctrl", "degree"), CASES)
def test_derivatives_match_central_differences(n_ctrl: int, degree: int) -> None:
    knots = bspline.clamped_uniform_knots(n_ctrl, degree)
    ctrl = np.random.default_rng(1).normal(size=(n_ctrl, 2))
    s = np.array([0.013, 0.21, 0.5, 0.77, 0.991])
    h = 1e-6
    for nu in range(1, min(degree, 2) + 1):
        fd = (
            bspline.evaluate(ctrl, knots, degree, s + h, nu - 1)
            - bspline.evaluate(ctrl, knots, degree, s - h, nu - 1)
        ) / (2 * h)
        exact = bspline.evaluate(ctrl, knots, degree, s, nu)
        np.testing.assert_allclose(exact, fd, rtol=RTOL_FD, atol=RTOL_FD * np.abs(exact).max())


def test_greville_control_points_reproduce_a_line() -> None:
    knots = bspline.clamped_uniform_knots(6, 3)
    a, b = np.array([-10.0, 1.0]), np.array([2.0, -3.0])
    ctrl = a + (b - a) * bspline.greville(knots, 3)[:, None]
    s = np.linspace(0, 1, 33)
    np.testing.assert_allclose(
        bspline.evaluate(ctrl, knots, 3, s), a + (b - a) * s[:, None], atol=ATOL_ALGEBRA
    )
    np.testing.assert_allclose(
        bspline.evaluate(ctrl, knots, 3, s, 1), np.tile(b - a, (33, 1)), atol=1e-9
    )


def test_clamped_ends_interpolate_first_and_last_control_points() -> None:
    knots = bspline.clamped_uniform_knots(6, 3)
    ctrl = np.random.default_rng(2).normal(size=(6, 2))
    ends = bspline.evaluate(ctrl, knots, 3, np.array([0.0, 1.0]))
    np.testing.assert_allclose(ends, ctrl[[0, -1]], atol=ATOL_ALGEBRA)
    # the start tangent points from the first to the second control point
    d0 = bspline.evaluate(ctrl, knots, 3, np.array([0.0]), 1)[0]
    np.testing.assert_allclose(d0, 3 * (ctrl[1] - ctrl[0]) / knots[4], atol=1e-9)


def test_too_few_control_points_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least"):
        bspline.clamped_uniform_knots(3, 3)

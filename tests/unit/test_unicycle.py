"""Unicycle and flatness: Jacobians, exact arcs, and the flatness round trip."""

import numpy as np
from scipy.integrate import solve_ivp

from sensectl.core import bspline, unicycle
from sensectl.core.angles import wrap

RTOL_FD = 1e-6  # central differences, h = 1e-6
ATOL_ROUNDTRIP = 2e-5  # integrated trajectory (rtol 1e-10 ODE solve) against the spline [m]

T = unicycle.wheel_matrix(0.1, 0.5)


def test_wheel_matrix_maps_wheel_speeds_to_body_velocities() -> None:
    v, w = T @ np.array([12.0, 8.0])
    assert np.isclose(v, 0.1 * (12 + 8) / 2) and np.isclose(w, 0.1 * (12 - 8) / 0.5)


def test_jacobians_match_central_differences() -> None:
    q, u, h = np.array([0.3, -1.0, 0.7]), np.array([11.0, 9.0]), 1e-6
    A = unicycle.jacobian_A(q, u, T)
    B = unicycle.jacobian_B(q, T)
    for i in range(3):
        e = np.eye(3)[i] * h
        fd = (unicycle.dynamics(q + e, u, T) - unicycle.dynamics(q - e, u, T)) / (2 * h)
        np.testing.assert_allclose(A[:, i], fd, atol=RTOL_FD)
    for j in range(2):
        e = np.eye(2)[j] * h
        fd = (unicycle.dynamics(q, u + e, T) - unicycle.dynamics(q, u - e, T)) / (2 * h)
        np.testing.assert_allclose(B[:, j], fd, atol=RTOL_FD)


def test_exact_arc_and_its_jacobian() -> None:
    q, u, dt = np.array([1.0, 2.0, 0.4]), np.array([12.0, 7.0]), 0.3
    qn, F = unicycle.step(q, u, dt, T)
    ref = solve_ivp(lambda t, x: unicycle.dynamics(x, u, T), (0, dt), q, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(qn, ref.y[:, -1], atol=1e-9)
    h = 1e-6
    for i in range(3):
        e = np.eye(3)[i] * h
        fd = (unicycle.step(q + e, u, dt, T)[0] - unicycle.step(q - e, u, dt, T)[0]) / (2 * h)
        np.testing.assert_allclose(F[:, i], fd, atol=RTOL_FD)
    # a straight step (omega = 0) uses the series branch
    qs, _ = unicycle.step(q, np.array([10.0, 10.0]), dt, T)
    np.testing.assert_allclose(qs[:2], q[:2] + dt * 1.0 * np.array([np.cos(0.4), np.sin(0.4)]))


def test_flatness_round_trip() -> None:
    """spline -> wheel speeds -> integrated unicycle -> the same path."""
    knots = bspline.clamped_uniform_knots(6, 3)
    ctrl = np.array([[0.0, 0.0], [1.5, 0.2], [3.0, 2.0], [4.0, 4.5], [6.0, 5.0], [8.0, 4.0]])
    speed = 1.0

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        s = min(max(x[3], 0.0), 1.0)
        g1 = bspline.evaluate(ctrl, knots, 3, np.array([s]), 1)[0]
        g2 = bspline.evaluate(ctrl, knots, 3, np.array([s]), 2)[0]
        u = unicycle.flat_inputs(g1, g2, speed, T)
        return np.concatenate([unicycle.dynamics(x[:3], u, T), [speed / np.hypot(*g1)]])

    g0 = bspline.evaluate(ctrl, knots, 3, np.array([0.0]), 0)[0]
    q0 = unicycle.flat_state(g0, bspline.evaluate(ctrl, knots, 3, np.array([0.0]), 1)[0])
    sol = solve_ivp(
        rhs, (0, 8.0), np.concatenate([q0, [0.0]]), rtol=1e-10, atol=1e-10, dense_output=True
    )
    for t in np.linspace(0, 8.0, 17):
        x = sol.sol(t)
        if x[3] > 1.0:
            break
        g = bspline.evaluate(ctrl, knots, 3, np.array([x[3]]), 0)[0]
        gd = bspline.evaluate(ctrl, knots, 3, np.array([x[3]]), 1)[0]
        expected = unicycle.flat_state(g, gd)
        np.testing.assert_allclose(x[:2], expected[:2], atol=ATOL_ROUNDTRIP)
        assert abs(wrap(x[2] - expected[2])) < ATOL_ROUNDTRIP


def test_wrap_angle_range() -> None:
    a = np.array([-7.0, -np.pi, -1.0, 0.0, np.pi, 4.0, 10.0])
    w = wrap(a)
    assert ((w > -np.pi) & (w <= np.pi)).all()
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)

"""EKF: equals the Kalman filter on a linear model; matches the Riccati equation (7) along a
fixed noise-free path as dt -> 0 (the continuous-intensity noise convention)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.core import bspline, ekf, information, unicycle
from sensectl.core import markers as mk
from sensectl.core.ekf import Belief
from sensectl.planners import PlanningProblem

ATOL_ALGEBRA = 1e-12  # identical algebra up to rounding
RTOL_RICCATI = 0.01  # issue target at dt = 0.01


def test_generic_ekf_equals_linear_kalman_filter() -> None:
    rng = np.random.default_rng(4)
    F = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]])
    Bu = np.array([0.0, 0.05, 0.01])
    Q = 0.01 * np.eye(3)
    H = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    R = np.diag([0.2, 0.3])
    kf = Belief(np.zeros(3), np.eye(3))
    ek = Belief(np.zeros(3), np.eye(3))
    for _ in range(50):
        z = rng.normal(size=2)
        kf = ekf.linear_kf_step(kf, F, Bu, Q, H, z, R)
        ek = ekf.propagate(ek, F @ ek.mean + Bu, F, Q)
        ek, _ = ekf.correct(ek, z - H @ ek.mean, H, R)
        np.testing.assert_allclose(ek.mean, kf.mean, atol=ATOL_ALGEBRA)
        np.testing.assert_allclose(ek.cov, kf.cov, atol=ATOL_ALGEBRA)


def test_joseph_form_with_optimal_gain_equals_standard_form() -> None:
    P = np.array([[2.0, 0.3, 0.1], [0.3, 1.0, 0.2], [0.1, 0.2, 0.5]])
    H = np.array([[1.0, 2.0, 0.0], [0.5, -1.0, 0.0]])
    R = np.diag([0.4, 0.7])
    K = ekf.kalman_gain(P, H, R)
    np.testing.assert_allclose(ekf.joseph_update(P, H, R, K), (np.eye(3) - K @ H) @ P, atol=1e-12)


def test_update_wraps_heading() -> None:
    markers = np.array([[0.0, 1.0], [0.0, -1.0]])
    b = Belief(np.array([-3.0, 0.2, np.pi - 1e-3]), np.diag([0.1, 0.1, 1.0]))
    z = mk.measure(np.array([-3.1, 0.1, 0.0]), markers)
    new, _, _ = ekf.update(b, z, markers, 0.01 * np.eye(2))
    assert -np.pi < new.mean[2] <= np.pi


def _ekf_information_along_path(
    dt: float, reading: str = "intensity"
) -> tuple[np.ndarray, np.ndarray]:
    """Run the EKF covariance along a fixed spline at v = 1 with noise-free measurements.

    ``reading``: how R = V = 0.9 I are read (``[simulation] noise``). The EKF gets, as the
    closed loop does, the per-step covariances of the planning problem's intensities
    (``PlanningProblem.from_config``: R, V as given, or R dt, V dt per step); eq. (7) is
    integrated with those intensities.
    """
    knots = bspline.clamped_uniform_knots(6, 3)
    ctrl = np.array(
        [[-10.0, 0.0], [-8.0, 0.5], [-6.0, -1.0], [-4.0, -2.5], [-3.0, -4.0], [-2.5, -5.0]]
    )
    config = RunConfig()
    config = replace(config, simulation=replace(config.simulation, dt=dt, noise=reading))
    problem = PlanningProblem.from_config(config)
    T, V, R = problem.T, problem.V, problem.R  # the intensities
    markers = problem.markers
    P0 = 0.16 * np.eye(3)

    def point(s: float) -> np.ndarray:
        return np.vstack([bspline.evaluate(ctrl, knots, 3, np.array([s]), k)[0] for k in range(3)])

    g = point(0.0)
    belief = Belief(unicycle.flat_state(g[0], g[1]), P0)
    s = 0.0
    while True:
        g = point(s)
        speed = float(np.hypot(*g[1]))
        g_mid = point(min(1.0, s + 0.5 * dt / speed))
        ds = dt / float(np.hypot(*g_mid[1]))
        h = dt
        if s + ds >= 1.0:
            h, ds = (1.0 - s) * float(np.hypot(*g_mid[1])), 1.0 - s
        u = unicycle.flat_inputs(g[1], g[2], 1.0, T)
        belief, _, _ = ekf.predict(belief, u, h, T, V)
        # the mean is reset onto the path: a noise-free, perfectly tracked trajectory
        s += ds
        g = point(s)
        belief = Belief(unicycle.flat_state(g[0], g[1]), belief.cov)
        belief, _, _ = ekf.update(belief, mk.measure(belief.mean, markers), markers, R / h)
        if s >= 1.0:
            break
    model = information.PathModel(markers=markers, R_inv=np.linalg.inv(R), W=T @ V @ T.T, speed=1.0)
    ref = information.cre_information_ivp(ctrl, knots, 3, 0.0, np.linalg.inv(P0), model)
    return np.linalg.inv(belief.cov), ref


def test_per_step_reading_draws_the_given_covariances_per_step() -> None:
    """With ``noise = "per_step"`` a step of dt draws R and V themselves: the intensities the
    planner uses are R dt and V dt, and the loop divides them by the step again."""
    config = RunConfig()
    for dt in (0.02, 0.01):
        per_step = replace(config, simulation=replace(config.simulation, dt=dt,
                                                      noise="per_step"))
        problem = PlanningProblem.from_config(per_step)
        np.testing.assert_allclose(problem.R / dt, np.diag(config.sensing.measurement_noise))
        np.testing.assert_allclose(problem.V / dt, np.diag(config.sensing.actuation_noise))


def test_ekf_information_matches_riccati_equation_in_the_per_step_reading() -> None:
    Y, ref = _ekf_information_along_path(0.01, "per_step")
    lam, lam_ref = np.linalg.eigvalsh(Y), np.linalg.eigvalsh(ref)
    assert float(np.max(np.abs(lam - lam_ref) / lam_ref)) < RTOL_RICCATI


def test_ekf_information_matches_riccati_equation_and_converges() -> None:
    errors = []
    for dt in (0.02, 0.01, 0.005):
        Y, ref = _ekf_information_along_path(dt)
        lam, lam_ref = np.linalg.eigvalsh(Y), np.linalg.eigvalsh(ref)
        errors.append(float(np.max(np.abs(lam - lam_ref) / lam_ref)))
    assert errors[1] < RTOL_RICCATI, errors
    assert errors[2] < errors[1] < errors[0], errors  # first-order convergence in dt
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.35)

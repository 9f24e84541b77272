"""Differential-drive unicycle (Sec. V): kinematics, Jacobians and flatness maps.

State q = (x, y, theta), input u = (omega_R, omega_L) (wheel angular speeds). With
``T = [[r/2, r/2], [r/b, -r/b]]`` the body velocities are ``(v, omega) = T u`` and

    q_dot = f(q, u) = G(theta) T u,   G(theta) = [[cos theta, 0], [sin theta, 0], [0, 1]].

The flat outputs are the position (x, y) = gamma(s). Along the path at constant forward speed v
(the timing law ds/dt = v / |gamma'(s)|):

    theta = atan2(y', x'),   kappa = (x' y'' - y' x'') / |gamma'|^3,   omega = v kappa,
    u = T^{-1} (v, v kappa).

|gamma'(s)| -> 0 is the intrinsic singularity of this parametrisation (the heading is undefined).
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit
from sensectl.core.types import FloatArray


def wheel_matrix(wheel_radius: float, wheel_base: float) -> FloatArray:
    """T with (v, omega) = T (omega_R, omega_L), shape (2, 2)."""
    r, b = wheel_radius, wheel_base
    return np.array([[r / 2.0, r / 2.0], [r / b, -r / b]])


def dynamics(q: FloatArray, u: FloatArray, T: FloatArray) -> FloatArray:
    """q_dot = G(theta) T u, shape (3,)."""
    v, w = T @ u
    return np.array([v * np.cos(q[2]), v * np.sin(q[2]), w])


def jacobian_A(q: FloatArray, u: FloatArray, T: FloatArray) -> FloatArray:
    """A = df/dq = [[0, 0, -v sin theta], [0, 0, v cos theta], [0, 0, 0]], shape (3, 3)."""
    v = (T @ u)[0]
    A = np.zeros((3, 3))
    A[0, 2] = -v * np.sin(q[2])
    A[1, 2] = v * np.cos(q[2])
    return A


def jacobian_B(q: FloatArray, T: FloatArray) -> FloatArray:
    """B = df/du = G(theta) T, shape (3, 2)."""
    G = np.array([[np.cos(q[2]), 0.0], [np.sin(q[2]), 0.0], [0.0, 1.0]])
    return np.asarray(G @ T, dtype=np.float64)


@jit
def _arc(q: FloatArray, v: float, w: float, dt: float) -> tuple[FloatArray, FloatArray]:
    x, y, th = q[0], q[1], q[2]
    dth = w * dt
    if abs(dth) > 1e-6:
        s0, c0 = np.sin(th), np.cos(th)
        s1, c1 = np.sin(th + dth), np.cos(th + dth)
        dx = v / w * (s1 - s0)
        dy = -v / w * (c1 - c0)
        ddx = v / w * (c1 - c0)  # d(dx)/dtheta
        ddy = v / w * (s1 - s0)
    else:
        # second-order expansion about the straight segment
        thm = th + 0.5 * dth
        dx = v * dt * np.cos(thm)
        dy = v * dt * np.sin(thm)
        ddx = -v * dt * np.sin(thm)
        ddy = v * dt * np.cos(thm)
    qn = np.array([x + dx, y + dy, th + dth])
    F = np.eye(3)
    F[0, 2] = ddx
    F[1, 2] = ddy
    return qn, F


def step(q: FloatArray, u: FloatArray, dt: float, T: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Exact motion over ``dt`` with the input held constant (an arc), and its Jacobian.

    Returns
    -------
    q_next : ndarray, shape (3,)
    F : ndarray, shape (3, 3)
        d q_next / d q (the discrete-time A).
    """
    v, w = T @ np.asarray(u, dtype=float)
    return _arc(np.asarray(q, dtype=float), float(v), float(w), float(dt))


def flat_state(g: FloatArray, gd: FloatArray) -> FloatArray:
    """State from the flat outputs: q = (x, y, atan2(y', x')), shapes (..., 2) -> (..., 3)."""
    theta = np.arctan2(gd[..., 1], gd[..., 0])
    return np.concatenate([g, theta[..., None]], axis=-1)


def curvature(gd: FloatArray, gdd: FloatArray) -> FloatArray:
    """kappa = (x' y'' - y' x'') / |gamma'|^3, shape (...,)."""
    cross = gd[..., 0] * gdd[..., 1] - gd[..., 1] * gdd[..., 0]
    return np.asarray(cross / np.linalg.norm(gd, axis=-1) ** 3)


def flat_inputs(gd: FloatArray, gdd: FloatArray, speed: float, T: FloatArray) -> FloatArray:
    """Wheel speeds u = T^{-1} (v, v kappa) along the path at constant speed, shape (..., 2)."""
    kappa = curvature(gd, gdd)
    vw = np.stack([np.full_like(kappa, speed), speed * kappa], axis=-1)
    return np.asarray(np.linalg.solve(T, vw[..., None])[..., 0])

"""Prioritised task composition in the null space of higher-priority tasks (Sec. IV, [25]).

For tasks i = 1..r with Jacobians J_i (k_i, n) and desired task velocities xdot_i (k_i,),

    u_i = u_{i-1} + (J_i N_{i-1})^+ (xdot_i - J_i u_{i-1}),      u_0 = 0,
    N_i = N_{i-1} - (J_i N_{i-1})^+ (J_i N_{i-1}),                N_0 = I,

and the lowest-priority gradient g is added as ``u = u_r + N_r g``. With xdot_i = -K_i o_i this is
the paper's eq. (14), eq. (18) and their continuation. A task whose projected Jacobian J_i N_{i-1}
vanishes (an inactive potential, or a task fully determined by higher priorities) is dropped
rather than pseudo-inverted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def damped_pinv(J: FloatArray, rcond: float) -> FloatArray:
    """Moore-Penrose pseudo-inverse with singular values below ``rcond * s_max`` truncated."""
    return np.asarray(np.linalg.pinv(J, rcond=rcond))


def prioritized_velocity(
    tasks: Sequence[tuple[FloatArray, FloatArray]],
    gradient: FloatArray | None,
    n: int,
    rcond: float = 1e-8,
    drop_tol: float = 1e-10,
) -> tuple[FloatArray, FloatArray, list[bool]]:
    """Compose task velocities by strict priority.

    Parameters
    ----------
    tasks : sequence of (J, xdot) with J of shape (k, n) and xdot of shape (k,), highest first.
    gradient : (n,) or None, the lowest-priority ascent direction.
    n : number of optimisation variables.

    Returns
    -------
    u : ndarray, shape (n,)
    N : ndarray, shape (n, n), the projector into the null space of every kept task.
    kept : list of bool, which tasks entered the stack.
    """
    u = np.zeros(n)
    N = np.eye(n)
    kept: list[bool] = []
    for J, xdot in tasks:
        J = np.atleast_2d(J)
        JN = J @ N
        scale = max(float(np.abs(J).max(initial=0.0)), 1.0)
        if float(np.abs(JN).max(initial=0.0)) <= drop_tol * scale:
            kept.append(False)
            continue
        JN_pinv = damped_pinv(JN, rcond)
        u = u + JN_pinv @ (np.atleast_1d(xdot) - J @ u)
        N = N - JN_pinv @ JN
        N = 0.5 * (N + N.T)
        kept.append(True)
    if gradient is not None:
        u = u + N @ gradient
    return u, N, kept

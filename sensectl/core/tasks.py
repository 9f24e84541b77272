"""The tasks of the law (Sec. IV) and their prioritised composition: the readable reference.

Tasks 1-3 are state coherency (eq. 13), flatness regularity (eqs. 15-16, plus the keep-out
barrier around markers whose measurement is singular there, :func:`keep_out`) and the energy
budget (eq. 6 with dt/ds), each with its Jacobian with respect to the control points; their
compiled twins are in :mod:`sensectl.core.kernels.quadrature`. The composition below is the
reference of :mod:`sensectl.core.kernels.composition`.

Prioritised task composition in the null space of higher-priority tasks (Sec. IV, [25]).

For tasks i = 1..r with Jacobians J_i (k_i, n) and desired task velocities xdot_i (k_i,),

    u_i = u_{i-1} + (J_i N_{i-1})^+ (xdot_i - J_i u_{i-1}),      u_0 = 0,
    N_i = N_{i-1} - (J_i N_{i-1})^+ (J_i N_{i-1}),                N_0 = I,

and the lowest-priority gradient g is added as ``u = u_r + N_r g``. With xdot_i = -K_i o_i this is
the paper's eq. (14) without its feed-forward terms (-q_hat_dot + J_s s_dot: sensectl's
coherency task is pure feedback, ``docs/method.md``, section 5), eq. (18) and their
continuation. A task whose projected Jacobian J_i N_{i-1}
vanishes (an inactive potential, or a task fully determined by higher priorities) is dropped
rather than pseudo-inverted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sensectl.core import information
from sensectl.core.types import FloatArray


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


# --------------------------------------------------------------------------------------------
# Energy (eq. 6), regularity potential (eqs. 15-16), state coherency (Sec. IV-A)
# --------------------------------------------------------------------------------------------


def quadrature(knots: FloatArray, s_t: float, nodes_per_span: int) -> tuple[FloatArray, FloatArray]:
    """Composite Gauss-Legendre nodes and weights on [s_t, 1], one rule per knot span."""
    x, w = np.polynomial.legendre.leggauss(nodes_per_span)
    breaks = np.unique(np.concatenate([[s_t], knots[(knots > s_t) & (knots <= 1.0)]]))
    nodes, weights = [], []
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        nodes.append(0.5 * (b - a) * x + 0.5 * (a + b))
        weights.append(0.5 * (b - a) * w)
    if not nodes:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(nodes), np.concatenate(weights)


def energy(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    T_inv: FloatArray,
    M: FloatArray,
    nodes_per_span: int,
) -> tuple[float, FloatArray]:
    """Future control effort E(x_c, s_t, 1) (eq. 6 with dt/ds) and its gradient, shape (2N,).

    The integrand is e(s) = sqrt(u^T M u) dt/ds at constant speed: with n = |gamma'| and
    chi = (x'y'' - y'x'')/n^2 (so that curvature = chi / n), the wheel speeds per unit speed are
    T^{-1}(1, kappa) and e = |T^{-1}(n, chi)|_M, independent of v.
    """
    s, w = quadrature(knots, s_t, nodes_per_span)
    if len(s) == 0:
        return 0.0, np.zeros(2 * ctrl.shape[0])
    (_, gd, gdd), (_, gdt, gddt) = information.path_samples(ctrl, knots, degree, s, 2)
    n = np.hypot(gd[:, 0], gd[:, 1])
    cross = gd[:, 0] * gdd[:, 1] - gd[:, 1] * gdd[:, 0]
    chi = cross / n**2
    u = np.stack([n, chi], axis=1) @ T_inv.T  # (n_pts, 2)
    e = np.sqrt(np.einsum("pi,ij,pj->p", u, M, u))
    ndot = np.einsum("pqi,pi->pq", gdt, gd) / n[:, None]  # (n_pts, P)
    crossdot = (
        gdt[:, :, 0] * gdd[:, None, 1]
        + gd[:, None, 0] * gddt[:, :, 1]
        - gdt[:, :, 1] * gdd[:, None, 0]
        - gd[:, None, 1] * gddt[:, :, 0]
    )
    chidot = crossdot / n[:, None] ** 2 - 2.0 * cross[:, None] * ndot / n[:, None] ** 3
    udot = np.einsum("pq,i->pqi", ndot, T_inv[:, 0]) + np.einsum("pq,i->pqi", chidot, T_inv[:, 1])
    edot = np.einsum("pqi,ij,pj->pq", udot, M, u) / e[:, None]
    return float(w @ e), w @ edot


def regularity_density(
    delta: FloatArray, delta_min: float, delta_max: float
) -> tuple[FloatArray, FloatArray]:
    """The repulsive potential of Sec. IV-B and its derivative in delta.

    U(delta) = cot d + d - pi/2, d = (pi/2)(delta - delta_min)/(delta_max - delta_min), for
    delta < delta_max, and 0 above (U and dU/d delta vanish there). d is floored at 1e-6 so that
    a path that already crossed delta_min gives a large finite value rather than infinity.
    """
    scale = 0.5 * np.pi / (delta_max - delta_min)
    d = np.clip(scale * (delta - delta_min), 1e-6, 0.5 * np.pi)
    U = 1.0 / np.tan(d) + d - 0.5 * np.pi
    dU = -scale / np.tan(d) ** 2
    active = delta < delta_max
    return np.where(active, U, 0.0), np.where(active & (d > 1e-6), dU, 0.0)


def regularity(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    delta_min: float,
    delta_max: float,
    nodes_per_span: int,
) -> tuple[float, FloatArray]:
    """Total potential U(x_c, s_t) = int_{s_t}^1 U(|gamma'(s)|) ds (eqs. 15-16) and its gradient."""
    s, w = quadrature(knots, s_t, nodes_per_span)
    if len(s) == 0:
        return 0.0, np.zeros(2 * ctrl.shape[0])
    (_, gd), (_, gdt) = information.path_samples(ctrl, knots, degree, s, 1)
    delta = np.hypot(gd[:, 0], gd[:, 1])
    U, dU = regularity_density(delta, delta_min, delta_max)
    ddelta = np.einsum("pqi,pi->pq", gdt, gd) / delta[:, None]
    return float(w @ U), (w * dU) @ ddelta


#: [m] Distance floor of the keep-out barrier (B finite, slope zero below), as the kernel's.
KEEP_OUT_FLOOR = 1e-6


def keep_out_density(distance: FloatArray, radius: float) -> tuple[FloatArray, FloatArray]:
    """The keep-out barrier of one node and marker and its derivative in the distance d.

    B(d) = (1/d - 1/r)^2 for d < r, and 0 above (B and dB/dd = -2 (1/d - 1/r) / d^2 vanish at
    d = r: C1 there), unbounded as d -> 0. d is floored at :data:`KEEP_OUT_FLOOR`, with zero
    slope below, as the regularity potential's clip.
    """
    d = np.maximum(distance, KEEP_OUT_FLOOR)
    a = 1.0 / d - 1.0 / radius
    inside = distance < radius
    B = np.where(inside, a * a, 0.0)
    dB = np.where(inside & (distance > KEEP_OUT_FLOOR), -2.0 * a / d**2, 0.0)
    return B, dB


def keep_out(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    avoid: FloatArray,
    radius: float,
    nodes_per_span: int,
) -> tuple[float, FloatArray]:
    """The keep-out barrier B(x_c, s_t) = int_{s_t}^1 sum_m B(|gamma(s) - m|) ds and its gradient.

    Added to the regularity potential (task 2): the remaining path kept ``radius`` away from the
    markers ``avoid`` (k, 2), those whose measurement is singular at the marker. Same quadrature
    as the energy and U. Exactly 0 with a zero gradient when ``avoid`` is empty, ``radius`` is
    not positive or every node is at least ``radius`` from every marker.
    """
    avoid = np.asarray(avoid, dtype=float).reshape(-1, 2)
    s, w = quadrature(knots, s_t, nodes_per_span)
    if len(s) == 0 or avoid.shape[0] == 0 or not radius > 0.0:
        return 0.0, np.zeros(2 * ctrl.shape[0])
    (g,), (gt,) = information.path_samples(ctrl, knots, degree, s, 0)
    diff = g[:, None, :] - avoid[None, :, :]  # (n_pts, k, 2)
    distance = np.hypot(diff[..., 0], diff[..., 1])  # (n_pts, k)
    B, dB = keep_out_density(distance, radius)
    # d d / d gamma = (gamma - m) / d; d gamma / d p = gt (n_pts, P, 2)
    unit = diff / np.maximum(distance, KEEP_OUT_FLOOR)[..., None]
    dgamma = np.einsum("p,pk,pki->pi", w, dB, unit)  # (n_pts, 2)
    return float(w @ B.sum(axis=1)), np.einsum("pqi,pi->q", gt, dgamma)


def coherency(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float
) -> tuple[FloatArray, FloatArray]:
    """q_gamma(x_c, s_t) = (gamma(s_t), atan2(gamma'(s_t))) and J_1 = d q_gamma / d x_c (3, 2N)."""
    (g, gd), (gt, gdt) = information.path_samples(ctrl, knots, degree, np.array([s_t]), 1)
    g, gd, gt, gdt = g[0], gd[0], gt[0], gdt[0]
    q = np.array([g[0], g[1], np.arctan2(gd[1], gd[0])])
    n2 = gd @ gd
    J = np.zeros((3, 2 * ctrl.shape[0]))
    J[0] = gt[:, 0]
    J[1] = gt[:, 1]
    J[2] = (gd[0] * gdt[:, 1] - gd[1] * gdt[:, 0]) / n2
    return q, J

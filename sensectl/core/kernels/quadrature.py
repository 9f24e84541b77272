"""Tasks 1-3 of the law, compiled: state coherency, flatness regularity and energy.

Reference: ``tasks.coherency`` (eq. 13), ``tasks.regularity`` (eqs. 15-16), ``tasks.keep_out``
(the keep-out barrier added to the regularity potential) and ``tasks.energy`` (eq. 6 with
dt/ds); the tests compare. The integrals over [s_t, 1] use composite Gauss-Legendre, one rule
per knot span cut at s_t, exactly the nodes of ``tasks.quadrature``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from sensectl.core._jit import jit, jit_inline
from sensectl.core.bspline import basis_derivatives, find_span
from sensectl.core.kernels.spline import horner, project, sample_basis, span_taylor
from sensectl.core.types import FloatArray


@functools.lru_cache(maxsize=32)
def gauss_legendre(nodes_per_span: int) -> tuple[FloatArray, FloatArray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (numpy's ``leggauss``), cached; read only."""
    x, w = np.polynomial.legendre.leggauss(nodes_per_span)
    return np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64)


@jit
def quadrature_terms(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float,
    T_inv: FloatArray, M: FloatArray, delta_min: float, delta_max: float,
    gl_x: FloatArray, gl_w: FloatArray, want_energy: bool, want_regularity: bool,
) -> tuple[float, FloatArray, float, FloatArray]:
    """E (eq. 6 with dt/ds) and U (eqs. 15-16) over [s_t, 1] with their gradients (2N,) each.

    Composite Gauss-Legendre, one rule (gl_x, gl_w) per knot span cut at s_t, exactly the nodes
    of ``tasks.quadrature``. Per node, with n = |gamma'|, chi = (x'y'' - y'x'')/n^2 and
    u = T^{-1} (n, chi): e = sqrt(u^T M u); U(n) = cot d + d - pi/2, d = (pi/2)(n - delta_min)
    / (delta_max - delta_min) clipped to [1e-6, pi/2], zero for n >= delta_max.

    The cubic case is compiled with a constant degree (the package docstring, "Degree").
    """
    dE = np.zeros(2 * ctrl.shape[0])
    dU = np.zeros(2 * ctrl.shape[0])
    if degree == 3:
        E, U = _quadrature_p(ctrl, knots, 3, s_t, T_inv, M, delta_min, delta_max, gl_x, gl_w,
                             want_energy, want_regularity, dE, dU)
    else:
        E, U = _quadrature_p(ctrl, knots, degree, s_t, T_inv, M, delta_min, delta_max, gl_x,
                             gl_w, want_energy, want_regularity, dE, dU)
    return E, dE, U, dU


@jit_inline
def _quadrature_p(
    ctrl: FloatArray, knots: FloatArray, p: int, s_t: float,
    T_inv: FloatArray, M: FloatArray, delta_min: float, delta_max: float,
    gl_x: FloatArray, gl_w: FloatArray, want_energy: bool, want_regularity: bool,
    dE: FloatArray, dU: FloatArray,
) -> tuple[float, float]:
    n_ctrl = ctrl.shape[0]
    E = 0.0
    U = 0.0
    coef = np.empty((p + 1, p + 1))
    b1 = np.empty(p + 1)
    b2 = np.empty(p + 1)
    ta0 = T_inv[0, 0]
    ta1 = T_inv[1, 0]
    tc0 = T_inv[0, 1]
    tc1 = T_inv[1, 1]
    m00 = M[0, 0]
    m01 = M[0, 1]
    m10 = M[1, 0]
    m11 = M[1, 1]
    scale = 0.5 * np.pi / (delta_max - delta_min)
    half_pi = 0.5 * np.pi
    lo = s_t
    for kk in range(knots.shape[0]):
        # the segments [lo, hi] run between consecutive breaks {s_t} U (knots in (s_t, 1])
        hi = knots[kk]
        if not (hi > lo and hi <= 1.0):
            continue
        sp = find_span(knots, p, 0.5 * (lo + hi))
        c = span_taylor(knots, p, sp, coef)
        half = 0.5 * (hi - lo)
        mid = 0.5 * (lo + hi)
        base = sp - p
        for q in range(gl_x.shape[0]):
            s = half * gl_x[q] + mid
            wq = half * gl_w[q]
            t = s - c
            dx = 0.0
            dy = 0.0
            ddx = 0.0
            ddy = 0.0
            for j in range(p + 1):
                _, v1, v2 = horner(coef, j, p, t)
                b1[j] = v1
                b2[j] = v2
                dx += v1 * ctrl[base + j, 0]
                dy += v1 * ctrl[base + j, 1]
                ddx += v2 * ctrl[base + j, 0]
                ddy += v2 * ctrl[base + j, 1]
            n2 = dx * dx + dy * dy
            n = math.sqrt(n2)
            inv_n = 1.0 / n
            inv_n2 = inv_n * inv_n
            if want_energy:
                cross = dx * ddy - dy * ddx
                chi = cross * inv_n2
                u0 = ta0 * n + tc0 * chi
                u1 = ta1 * n + tc1 * chi
                mu0 = m00 * u0 + m01 * u1
                mu1 = m10 * u0 + m11 * u1
                e = math.sqrt(u0 * mu0 + u1 * mu1)
                E += wq * e
                # de/dn and de/dchi (times wq), then the chain through (x', y', x'', y'')
                we = wq / e
                en = we * (ta0 * mu0 + ta1 * mu1)
                ec = we * (tc0 * mu0 + tc1 * mu1)
                ec2 = ec * inv_n2
                k2 = 2.0 * chi * ec2
                e_dx = en * dx * inv_n + ec2 * ddy - k2 * dx
                e_dy = en * dy * inv_n - ec2 * ddx - k2 * dy
                e_ddx = -ec2 * dy
                e_ddy = ec2 * dx
                for j in range(p + 1):
                    dE[base + j] += b1[j] * e_dx + b2[j] * e_ddx
                    dE[n_ctrl + base + j] += b1[j] * e_dy + b2[j] * e_ddy
            if want_regularity and n < delta_max:
                d = scale * (n - delta_min)
                d = min(max(d, 1e-6), half_pi)
                tn = math.tan(d)
                U += wq * (1.0 / tn + d - half_pi)
                if d > 1e-6:
                    du = wq * (-scale / (tn * tn)) * inv_n
                    for j in range(p + 1):
                        dU[base + j] += du * b1[j] * dx
                        dU[n_ctrl + base + j] += du * b1[j] * dy
        lo = hi
    return E, U


#: [m] The keep-out barrier's distance floor: closer than this (where the measurement ends the
#: run anyway, ``simulate``) B is finite and its slope zero, as U's at its clip.
KEEP_OUT_FLOOR = 1e-6


@jit
def keep_out_terms(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float, avoid: FloatArray,
    radius: float, gl_x: FloatArray, gl_w: FloatArray, dB: FloatArray,
) -> float:
    """The keep-out barrier B(x_c, s_t) over [s_t, 1]; adds its gradient into ``dB`` (2N,).

    Per node s_i of the energy / regularity quadrature (weights w_i, :func:`quadrature_nodes`)
    and per marker m of ``avoid`` (k, 2), with d = |gamma(s_i) - m| and r = ``radius``:
    w_i (1/d - 1/r)^2 for d < r, else 0 (C1 at d = r, unbounded as d -> 0; d floored at
    :data:`KEEP_OUT_FLOOR`, with zero slope below). The gradient goes through the basis
    (:func:`.spline.sample_basis`, :func:`.spline.project`). Nothing is evaluated, and ``dB``
    is left alone, when ``avoid`` is empty or ``radius`` is not positive.
    """
    if avoid.shape[0] == 0 or not radius > 0.0:
        return 0.0
    s, w = quadrature_nodes(knots, s_t, gl_x, gl_w)
    n_pts = s.shape[0]
    span = np.empty(n_pts, dtype=np.int64)
    basis = np.empty((n_pts, 2, degree + 1))
    sample_basis(knots, degree, s, span, basis)
    bar = np.zeros((n_pts, 4))  # dB/d(x, y, x', y') per node; the barrier has no x', y' part
    inv_r = 1.0 / radius
    total = 0.0
    for i in range(n_pts):
        base = span[i] - degree
        gx = 0.0
        gy = 0.0
        for j in range(degree + 1):
            gx += basis[i, 0, j] * ctrl[base + j, 0]
            gy += basis[i, 0, j] * ctrl[base + j, 1]
        for m in range(avoid.shape[0]):
            ex = gx - avoid[m, 0]
            ey = gy - avoid[m, 1]
            d = math.sqrt(ex * ex + ey * ey)
            if d >= radius:
                continue
            a = 1.0 / max(d, KEEP_OUT_FLOOR) - inv_r
            total += w[i] * a * a
            if d > KEEP_OUT_FLOOR:
                # dB/dd = -2 a / d^2 and dd/dgamma = (gamma - m) / d
                g = w[i] * (-2.0 * a / (d * d * d))
                bar[i, 0] += g * ex
                bar[i, 1] += g * ey
    grad = project(span, basis, bar, ctrl.shape[0])
    for b in range(grad.shape[0]):
        dB[b] += grad[b]
    return total


@jit
def quadrature_nodes(
    knots: FloatArray, s_t: float, gl_x: FloatArray, gl_w: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The nodes (n,) and weights (n,) of the composite rule over [s_t, 1] (``tasks.quadrature``:
    one Gauss-Legendre rule (gl_x, gl_w) per piece between the breaks {s_t} U knots in (s_t, 1])."""
    inner = knots[(knots > s_t) & (knots <= 1.0)]
    breaks = np.unique(np.concatenate((np.array([s_t]), inner)))
    n_q = gl_x.shape[0]
    n_seg = breaks.shape[0] - 1
    s = np.empty(n_seg * n_q)
    w = np.empty(n_seg * n_q)
    for a in range(n_seg):
        width = 0.5 * (breaks[a + 1] - breaks[a])
        s[a * n_q:(a + 1) * n_q] = width * gl_x + 0.5 * (breaks[a + 1] + breaks[a])
        w[a * n_q:(a + 1) * n_q] = width * gl_w
    return s, w


def keep_out(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    avoid: FloatArray,
    radius: float,
    nodes_per_span: int,
) -> tuple[float, FloatArray]:
    """The keep-out barrier B(x_c, s_t) and its gradient, shape (2N,).

    Compiled equivalent of ``tasks.keep_out`` (same arguments and quadrature).
    """
    x, w = gauss_legendre(int(nodes_per_span))
    ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
    dB = np.zeros(2 * ctrl.shape[0])
    B = keep_out_terms(
        ctrl, knots, int(degree), float(s_t),
        np.ascontiguousarray(np.asarray(avoid, dtype=np.float64).reshape(-1, 2)), float(radius),
        x, w, dB,
    )
    return float(B), dB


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

    Compiled equivalent of ``tasks.energy`` (same arguments and quadrature).
    """
    x, w = gauss_legendre(int(nodes_per_span))
    E, dE, _, _ = quadrature_terms(
        np.ascontiguousarray(ctrl, dtype=np.float64), knots, int(degree), float(s_t),
        np.ascontiguousarray(T_inv, dtype=np.float64), np.ascontiguousarray(M, dtype=np.float64),
        0.0, 1.0, x, w, True, False,
    )
    return float(E), dE


def regularity(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    delta_min: float,
    delta_max: float,
    nodes_per_span: int,
) -> tuple[float, FloatArray]:
    """U(x_c, s_t) = int_{s_t}^1 U(|gamma'(s)|) ds (eqs. 15-16) and its gradient, shape (2N,).

    Compiled equivalent of ``tasks.regularity`` (same arguments and quadrature).
    """
    x, w = gauss_legendre(int(nodes_per_span))
    eye = np.eye(2)
    _, _, U, dU = quadrature_terms(
        np.ascontiguousarray(ctrl, dtype=np.float64), knots, int(degree), float(s_t), eye, eye,
        float(delta_min), float(delta_max), x, w, False, True,
    )
    return float(U), dU


@jit
def coherency_jacobian(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float
) -> tuple[FloatArray, FloatArray]:
    """q_gamma = (gamma(s_t), atan2(y', x')) (3,) and J_1 = d q_gamma / dp (3, 2N) (eq. 13)."""
    n_ctrl = ctrl.shape[0]
    span, ders = basis_derivatives(knots, degree, s_t, 1)
    base = span - degree
    gx = 0.0
    gy = 0.0
    dx = 0.0
    dy = 0.0
    for j in range(degree + 1):
        gx += ders[0, j] * ctrl[base + j, 0]
        gy += ders[0, j] * ctrl[base + j, 1]
        dx += ders[1, j] * ctrl[base + j, 0]
        dy += ders[1, j] * ctrl[base + j, 1]
    q = np.empty(3)
    q[0] = gx
    q[1] = gy
    q[2] = math.atan2(dy, dx)
    n2 = dx * dx + dy * dy
    J = np.zeros((3, 2 * n_ctrl))
    for j in range(degree + 1):
        J[0, base + j] = ders[0, j]
        J[1, n_ctrl + base + j] = ders[0, j]
        J[2, base + j] = -dy * ders[1, j] / n2
        J[2, n_ctrl + base + j] = dx * ders[1, j] / n2
    return q, J


def coherency(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float
) -> tuple[FloatArray, FloatArray]:
    """q_gamma(x_c, s_t) (3,) and J_1 = d q_gamma / d x_c (3, 2N); see ``tasks.coherency``."""
    return coherency_jacobian(
        np.ascontiguousarray(ctrl, dtype=np.float64), knots, int(degree), float(s_t)
    )

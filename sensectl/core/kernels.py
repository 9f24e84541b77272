"""Compiled (numba) production versions of everything one planner update evaluates.

Same discretisation and, up to rounding, the same numbers as :mod:`sensectl.core.information`
and :mod:`sensectl.core.tasks` (the references the tests compare against):

* :func:`cre_cost_grad` -- ||P^{-1}(1) + Y_add||_mu (eqs. 7 in s, 9) and its exact gradient;
* :func:`og_cost_grad` -- ||Y_add + G_o(s_t, 1)||_mu (eqs. 3-4, 9) and its exact gradient;
* :func:`energy`, :func:`regularity`, :func:`coherency` -- tasks 3, 2, 1 of the law (eq. 6,
  eqs. 15-16, eqs. 13-14) with their Jacobians;
* :func:`prioritized_velocity` -- the strict-priority composition (eqs. 14, 18 and onwards);
* :func:`law` -- one whole update of the task law (what ``planners.law_step`` computes).

How the information gradients are obtained
------------------------------------------
The reference pushes forward sensitivities dY/dp (2N of them) through classical RK4 on
``n_steps`` uniform steps over [s_t, 1] (eq. 19). Here the same fixed-step scheme is
differentiated in *reverse* (a discrete adjoint): one forward RK4 sweep stores the four stage
states of every step (and the products it reuses), the Schatten norm gives the terminal cotangent
Lambda = dJ/dY(1) = sum_i w_i v_i v_i^T, and one backward sweep through the stages carries Lambda
back, accumulating at every RK4 node the derivative of J with respect to the path sample
(gamma, gamma') there; these 4 numbers per node are finally projected on the ``degree + 1`` control
points the node touches. The result is the exact derivative of the discrete solution, like the
reference's, at the cost of two sweeps instead of 2N + 1.

Structure used: Y, Lambda and the stage slopes are symmetric (six unique entries, kept in
scalars); A_s has two non-zeros; Q_s = (dt/ds) B V B^T = alpha g g^T + beta (g e3^T + e3 g^T)
+ gamma e3 e3^T has rank 2 (g = (x', y', 0)); H^T R^{-1} H lives in the 2 x 2 position block; the
Gramian's sensitivity matrix is S = [[1, 0, a], [0, 1, b], [0, 0, 1]] (only a and b move); the
B-spline basis is evaluated per knot span from its Taylor polynomial by Horner's rule.

Everything is compiled with ``cache=True`` (compiled once, loaded from ``__pycache__`` after) and
``error_model="numpy"``: a division by zero (a singular path, |gamma'| = 0) yields inf/nan, which
the closed loop catches as non-finite control points, instead of raising ZeroDivisionError.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sensectl.core.bspline import basis_derivatives, find_span

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(fn: _F) -> _F:
    """``numba.njit``: cached on disk, numpy error model, FMA contraction only (no reassociation,
    so results stay within rounding of the references)."""
    return cast(_F, nb.njit(cache=True, error_model="numpy", fastmath={"contract"})(fn))


def _jit_inline(fn: _F) -> _F:
    """:func:`_jit` inlined at numba IR level: the small hot helpers, and the degree-generic
    bodies, whose loops unroll when the call site passes the constant degree 3."""
    return cast(
        _F, nb.njit(cache=True, error_model="numpy", fastmath={"contract"}, inline="always")(fn)
    )


# columns of the per-node parameter table (see _rk4_nodes)
_DX, _DY, _CI00, _CI01, _CI11, _ALPHA, _BETA, _GAMMA, _CW0, _CW1, _INV_N2 = range(11)
_N_PAR = 11


# --------------------------------------------------------------------------------------------
# B-spline samples on a grid: per-span Taylor polynomials evaluated by Horner's rule
# --------------------------------------------------------------------------------------------


@_jit
def _span_taylor(knots: FloatArray, degree: int, span: int, coef: FloatArray) -> float:
    """Taylor coefficients of the basis on one knot span about its midpoint c.

    Writes ``coef[j, k] = B_{span-degree+j}^{(k)}(c) / k!`` (shape (degree+1, degree+1)) and
    returns c. On the span every basis function is that polynomial exactly.
    """
    c: float = 0.5 * (knots[span] + knots[span + 1])
    _, ders = basis_derivatives(knots, degree, c, degree)
    fact = 1.0
    for k in range(degree + 1):
        if k > 0:
            fact *= k
        for j in range(degree + 1):
            coef[j, k] = ders[k, j] / fact
    return c


@_jit_inline
def _horner(coef: FloatArray, j: int, degree: int, t: float) -> tuple[float, float, float]:
    """(B_j, B_j', B_j'') at offset t from the span midpoint, from ``coef`` of _span_taylor."""
    p0 = coef[j, degree]
    p1 = 0.0
    p2 = 0.0
    for k in range(degree - 1, -1, -1):
        p2 = p2 * t + p1
        p1 = p1 * t + p0
        p0 = p0 * t + coef[j, k]
    return p0, p1, 2.0 * p2


@_jit
def _rk4_nodes(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float, half_h: float,
    markers: FloatArray, R_inv: FloatArray, W: FloatArray, speed: float,
    span: IntArray, B: FloatArray, par: FloatArray,
) -> None:
    """Path samples and right-hand-side coefficients at the RK4 nodes s_i = s_t + (h/2) i.

    Writes span (n_nodes,), B (n_nodes, 2, degree+1) = local (B_j, B_j'), and par
    (n_nodes, 11), everything the right-hand sides need at a node independently of Y (or S):
    with n = |gamma'|, c = n / v, D = 1 g^T - markers and w = D^T R^{-1} 1 (R^{-1} symmetric),
    c H^T R^{-1} H = 4 c D^T R^{-1} D (2 x 2 block: ci00, ci01, ci11), 8 c w (cw0, cw1), the
    rank-2 noise term Q_s = alpha g g^T + beta (g e3^T + e3 g^T) + gamma e3 e3^T with
    alpha = W11/(n v), beta = W12/v, gamma = W22 n/v (g = (x', y', 0)), x', y' and 1/n^2.
    The cubic case is compiled with a constant degree.
    """
    if degree == 3:
        _rk4_nodes_p(ctrl, knots, 3, s_t, half_h, markers, R_inv, W, speed, span, B, par)
    else:
        _rk4_nodes_p(ctrl, knots, degree, s_t, half_h, markers, R_inv, W, speed, span, B, par)


@_jit_inline
def _rk4_nodes_p(
    ctrl: FloatArray, knots: FloatArray, p: int, s_t: float, half_h: float,
    markers: FloatArray, R_inv: FloatArray, W: FloatArray, speed: float,
    span: IntArray, B: FloatArray, par: FloatArray,
) -> None:
    n_last = knots.shape[0] - p - 2
    m = markers.shape[0]
    inv_v = 1.0 / speed
    w00 = W[0, 0] * inv_v
    w01 = W[0, 1] * inv_v
    w11 = W[1, 1] * inv_v
    coef = np.empty((p + 1, p + 1))
    sp = find_span(knots, p, s_t)
    c = _span_taylor(knots, p, sp, coef)
    for i in range(span.shape[0]):
        s = s_t + half_h * i
        # the nodes increase: advance the span as find_span would place s
        if sp < n_last and s >= knots[sp + 1]:
            while sp < n_last and s >= knots[sp + 1]:
                sp += 1
            c = _span_taylor(knots, p, sp, coef)
        t = s - c
        gx = 0.0
        gy = 0.0
        dx = 0.0
        dy = 0.0
        for j in range(p + 1):
            b0, b1, _ = _horner(coef, j, p, t)
            B[i, 0, j] = b0
            B[i, 1, j] = b1
            idx = sp - p + j
            gx += b0 * ctrl[idx, 0]
            gy += b0 * ctrl[idx, 1]
            dx += b1 * ctrl[idx, 0]
            dy += b1 * ctrl[idx, 1]
        span[i] = sp
        n2 = dx * dx + dy * dy
        n = math.sqrt(n2)
        inv_n = 1.0 / n
        cv = n * inv_v
        i00 = 0.0
        i01 = 0.0
        i11 = 0.0
        v0 = 0.0
        v1 = 0.0
        for a in range(m):
            da0 = gx - markers[a, 0]
            da1 = gy - markers[a, 1]
            for bb in range(m):
                r = R_inv[a, bb]
                db0 = gx - markers[bb, 0]
                db1 = gy - markers[bb, 1]
                i00 += da0 * r * db0
                i01 += da0 * r * db1
                i11 += da1 * r * db1
                v0 += r * db0
                v1 += r * db1
        par[i, _DX] = dx
        par[i, _DY] = dy
        par[i, _CI00] = 4.0 * cv * i00
        par[i, _CI01] = 4.0 * cv * i01
        par[i, _CI11] = 4.0 * cv * i11
        par[i, _ALPHA] = w00 * inv_n
        par[i, _BETA] = w01
        par[i, _GAMMA] = w11 * n
        par[i, _CW0] = 8.0 * cv * v0
        par[i, _CW1] = 8.0 * cv * v1
        par[i, _INV_N2] = inv_n * inv_n


@_jit
def _project(
    span: IntArray, B: FloatArray, bar: FloatArray, n_ctrl: int, degree: int
) -> FloatArray:
    """grad_p = sum_i B_s(s_i)^T dJ/dgamma_i + B_s'(s_i)^T dJ/dgamma'_i, shape (2N,).

    ``bar`` (n_nodes, 4) holds dJ/d(x, y, x', y') at each node; p = (x_1..x_N, y_1..y_N).
    """
    grad = np.zeros(2 * n_ctrl)
    if degree == 3:
        _project_p(span, B, bar, n_ctrl, 3, grad)
    else:
        _project_p(span, B, bar, n_ctrl, degree, grad)
    return grad


@_jit_inline
def _project_p(
    span: IntArray, B: FloatArray, bar: FloatArray, n_ctrl: int, degree: int, grad: FloatArray
) -> None:
    for i in range(span.shape[0]):
        base = span[i] - degree
        for j in range(degree + 1):
            b0 = B[i, 0, j]
            b1 = B[i, 1, j]
            grad[base + j] += b0 * bar[i, 0] + b1 * bar[i, 2]
            grad[n_ctrl + base + j] += b0 * bar[i, 1] + b1 * bar[i, 3]


# --------------------------------------------------------------------------------------------
# Schatten norm (eq. 9) and its cotangent
# --------------------------------------------------------------------------------------------


@_jit_inline
def _plus_symmetric(
    m00: float, m01: float, m02: float, m11: float, m12: float, m22: float, Y_add: FloatArray
) -> FloatArray:
    """The symmetric matrix of the six unique entries m plus the symmetric part of Y_add, (3, 3)."""
    M = np.empty((3, 3))
    M[0, 0] = m00 + Y_add[0, 0]
    M[0, 1] = m01 + 0.5 * (Y_add[0, 1] + Y_add[1, 0])
    M[0, 2] = m02 + 0.5 * (Y_add[0, 2] + Y_add[2, 0])
    M[1, 1] = m11 + Y_add[1, 1]
    M[1, 2] = m12 + 0.5 * (Y_add[1, 2] + Y_add[2, 1])
    M[2, 2] = m22 + Y_add[2, 2]
    M[1, 0] = M[0, 1]
    M[2, 0] = M[0, 2]
    M[2, 1] = M[1, 2]
    return M


@_jit
def _schatten_cotangent(M: FloatArray, mu: float) -> tuple[float, FloatArray]:
    """||M||_mu (eq. 9) and Lambda = d||M||_mu / dM = sum_i w_i v_i v_i^T, shape (3, 3).

    w_i = (sum_k lambda_k^mu)^(1/mu - 1) lambda_i^(mu - 1), evaluated with lambda_min factored
    out (no overflow), exactly as ``information.schatten_gradient``.
    """
    lam, vec = np.linalg.eigh(M)
    lmin = lam[0]
    total = 0.0
    for i in range(3):
        total += (lam[i] / lmin) ** mu
    value = lmin * total ** (1.0 / mu)
    L = np.zeros((3, 3))
    for i in range(3):
        w = total ** (1.0 / mu - 1.0) * (lam[i] / lmin) ** (mu - 1.0)
        for a in range(3):
            for b in range(3):
                L[a, b] += w * vec[a, i] * vec[b, i]
    return value, L


# --------------------------------------------------------------------------------------------
# CRE: eq. (7) in s, its RK4 solution and the discrete adjoint
# --------------------------------------------------------------------------------------------


@_jit_inline
def _riccati_f(
    y00: float, y01: float, y02: float, y11: float, y12: float, y22: float,
    par: FloatArray, i: int, Zs: FloatArray, k: int, st: int,
) -> tuple[float, float, float, float, float, float]:
    """dY/ds = -Y A_s - A_s^T Y + c H^T R^-1 H - Y Q_s Y (eq. 7 in s), six unique entries.

    A_s = [[0, 0, -y'], [0, 0, x'], [0, 0, 0]] so (Y A_s)[:, 2] = r = -y' Y[:, 0] + x' Y[:, 1];
    Y Q_s Y = alpha z z^T + beta (z y2^T + y2 z^T) + gamma y2 y2^T = p z^T + q y2^T with
    z = Y g, y2 = Y e3, p = alpha z + beta y2, q = beta z + gamma y2. Evaluated at node i;
    stores (z, p, q) in Zs[k, st] for the backward sweep.
    """
    dx = par[i, _DX]
    dy = par[i, _DY]
    al = par[i, _ALPHA]
    be = par[i, _BETA]
    ga = par[i, _GAMMA]
    z0 = y00 * dx + y01 * dy
    z1 = y01 * dx + y11 * dy
    z2 = y02 * dx + y12 * dy
    # Y Q_s Y = p z^T + q y2^T with p = alpha z + beta y2, q = beta z + gamma y2
    p0 = al * z0 + be * y02
    p1 = al * z1 + be * y12
    p2 = al * z2 + be * y22
    q0 = be * z0 + ga * y02
    q1 = be * z1 + ga * y12
    q2 = be * z2 + ga * y22
    r0 = -y00 * dy + y01 * dx
    r1 = -y01 * dy + y11 * dx
    r2 = -y02 * dy + y12 * dx
    Zs[k, st, 0] = z0
    Zs[k, st, 1] = z1
    Zs[k, st, 2] = z2
    Zs[k, st, 3] = p0
    Zs[k, st, 4] = p1
    Zs[k, st, 5] = p2
    Zs[k, st, 6] = q0
    Zs[k, st, 7] = q1
    Zs[k, st, 8] = q2
    f00 = par[i, _CI00] - (p0 * z0 + q0 * y02)
    f01 = par[i, _CI01] - (p0 * z1 + q0 * y12)
    f02 = -r0 - (p0 * z2 + q0 * y22)
    f11 = par[i, _CI11] - (p1 * z1 + q1 * y12)
    f12 = -r1 - (p1 * z2 + q1 * y22)
    f22 = -2.0 * r2 - (p2 * z2 + q2 * y22)
    return f00, f01, f02, f11, f12, f22


@_jit_inline
def _riccati_vjp(
    Ys: FloatArray, Zs: FloatArray, k: int, st: int,
    l00: float, l01: float, l02: float, l11: float, l12: float, l22: float,
    par: FloatArray, i: int,
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """Reverse-mode derivative of one RK4 stage slope f(Y, gamma_i, gamma'_i) of eq. (7).

    For the symmetric cotangent Lambda (6 entries) of the slope at stage state Y = Ys[k, st],
    returns the 6 unique entries of a = (df/dY)^T Lambda = -(A Lambda + Lambda A^T)
    - (Z Q + Q Z^T) with Z = Lambda Y, followed by d<Lambda, f>/d(x, y, x', y') at node i
    (4 numbers). Uses Z Q_s = (Lambda p) g^T + (Lambda q) e3^T with z, p, q = Zs[k, st].
    """
    y00 = Ys[k, st, 0]
    y01 = Ys[k, st, 1]
    y02 = Ys[k, st, 2]
    y11 = Ys[k, st, 3]
    y12 = Ys[k, st, 4]
    y22 = Ys[k, st, 5]
    dx = par[i, _DX]
    dy = par[i, _DY]
    inv_n2 = par[i, _INV_N2]
    z0 = Zs[k, st, 0]
    z1 = Zs[k, st, 1]
    z2 = Zs[k, st, 2]
    p0 = Zs[k, st, 3]
    p1 = Zs[k, st, 4]
    p2 = Zs[k, st, 5]
    q0 = Zs[k, st, 6]
    q1 = Zs[k, st, 7]
    q2 = Zs[k, st, 8]
    # Z Q_s = (Lambda p) g^T + (Lambda q) e3^T =: P g^T + R e3^T
    P0 = l00 * p0 + l01 * p1 + l02 * p2
    P1 = l01 * p0 + l11 * p1 + l12 * p2
    P2 = l02 * p0 + l12 * p1 + l22 * p2
    R0 = l00 * q0 + l01 * q1 + l02 * q2
    R1 = l01 * q0 + l11 * q1 + l12 * q2
    R2 = l02 * q0 + l12 * q1 + l22 * q2
    # a = -(A Lambda + Lambda A^T) - (Z Q + Q Z^T)
    a0 = 2.0 * (dy * l02 - P0 * dx)
    a1 = (dy * l12 - dx * l02) - (P0 * dy + dx * P1)
    a2 = dy * l22 - (dx * P2 + R0)
    a3 = -2.0 * (dx * l12 + P1 * dy)
    a4 = -dx * l22 - (dy * P2 + R1)
    a5 = -2.0 * R2
    # parameter derivatives of <Lambda, f>:
    # -2 tr(Lambda Y A_s) = 2 (kappa_0 y' - kappa_1 x') with kappa = Y Lambda e3
    ka0 = y00 * l02 + y01 * l12 + y02 * l22
    ka1 = y01 * l02 + y11 * l12 + y12 * l22
    # <Lambda, c HRH>: g-derivative 8 c Lambda_2 w, g'-derivative via c = n / v
    t2 = l00 * par[i, _CI00] + 2.0 * l01 * par[i, _CI01] + l11 * par[i, _CI11]
    cw0 = par[i, _CW0]
    cw1 = par[i, _CW1]
    # -<Y Lambda Y, Q_s>, Q_s = alpha g g^T + beta (g e3^T + e3 g^T) + gamma e3 e3^T with
    # alpha ~ 1/n, gamma ~ n: d/dg' = 2 (Y P)[:2] + (gamma y2.Lambda y2 - alpha z.Lambda z) g'/n^2
    # and gamma y2.Lambda y2 - alpha z.Lambda z = y2.R - z.P
    yp0 = y00 * P0 + y01 * P1 + y02 * P2
    yp1 = y01 * P0 + y11 * P1 + y12 * P2
    diff = (y02 * R0 + y12 * R1 + y22 * R2 - (z0 * P0 + z1 * P1 + z2 * P2)) * inv_n2
    q_dx = 2.0 * yp0 + diff * dx
    q_dy = 2.0 * yp1 + diff * dy
    return (
        a0, a1, a2, a3, a4, a5,
        l00 * cw0 + l01 * cw1,
        l01 * cw0 + l11 * cw1,
        -2.0 * ka1 + t2 * dx * inv_n2 - q_dx,
        2.0 * ka0 + t2 * dy * inv_n2 - q_dy,
    )


@_jit
def cre_cost_grad(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    Y_start: FloatArray,
    Y_add: FloatArray,
    markers: FloatArray,
    R_inv: FloatArray,
    W: FloatArray,
    speed: float,
    n_steps: int,
    mu: float,
) -> tuple[float, FloatArray, FloatArray]:
    """CRE cost J = ||Y(1) + Y_add||_mu (eqs. 7, 9, 11) and its exact gradient (eq. 19).

    Y(s) solves eq. (7) in s from Y(s_t) = ``Y_start`` by classical RK4 on ``n_steps`` uniform
    steps over [s_t, 1]; the gradient is the exact derivative of that discrete solution (discrete
    adjoint, module docstring). ``Y_start = P^{-1}(s_t), Y_add = 0`` is the propagated
    prediction (default); ``Y_start = 0, Y_add = P^{-1}(s_t)`` the literal sum of Problem 2.

    Parameters
    ----------
    ctrl : (N, 2) control points. knots : (N + degree + 1,). Y_start, Y_add : (3, 3) symmetric.
    markers : (m, 2). R_inv : (m, m) symmetric. W : (2, 2) T V T^T. speed : v.

    Returns
    -------
    value : float
    grad : ndarray, shape (2N,), dJ/dp for p = (x_1 .. x_N, y_1 .. y_N)
    matrix : ndarray, shape (3, 3), Y(1) + Y_add
    """
    n_ctrl = ctrl.shape[0]
    h = (1.0 - s_t) / n_steps
    n_nodes = 2 * n_steps + 1
    span = np.empty(n_nodes, np.int64)
    B = np.empty((n_nodes, 2, degree + 1))
    par = np.empty((n_nodes, _N_PAR))
    _rk4_nodes(ctrl, knots, degree, s_t, 0.5 * h, markers, R_inv, W, speed, span, B, par)

    # forward sweep, storing the four stage states of every step: stage st is evaluated at
    # node 2k + (st + 1) // 2 and at Y + c_st K_{st-1}, c = (0, h/2, h/2, h)
    Ys = np.empty((n_steps, 4, 6))
    Zs = np.empty((n_steps, 4, 9))
    y00 = Y_start[0, 0]
    y01 = Y_start[0, 1]
    y02 = Y_start[0, 2]
    y11 = Y_start[1, 1]
    y12 = Y_start[1, 2]
    y22 = Y_start[2, 2]
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(n_steps):
        k0 = k1 = k2 = k3 = k4 = k5 = 0.0
        s0 = s1 = s2 = s3 = s4 = s5 = 0.0
        for st in range(4):
            c = 0.0 if st == 0 else (h if st == 3 else hh)
            u0 = y00 + c * k0
            u1 = y01 + c * k1
            u2 = y02 + c * k2
            u3 = y11 + c * k3
            u4 = y12 + c * k4
            u5 = y22 + c * k5
            Ys[k, st, 0] = u0
            Ys[k, st, 1] = u1
            Ys[k, st, 2] = u2
            Ys[k, st, 3] = u3
            Ys[k, st, 4] = u4
            Ys[k, st, 5] = u5
            k0, k1, k2, k3, k4, k5 = _riccati_f(
                u0, u1, u2, u3, u4, u5, par, 2 * k + (st + 1) // 2, Zs, k, st
            )
            wk = 1.0 if st == 0 or st == 3 else 2.0
            s0 += wk * k0
            s1 += wk * k1
            s2 += wk * k2
            s3 += wk * k3
            s4 += wk * k4
            s5 += wk * k5
        y00 = y00 + h6 * s0
        y01 = y01 + h6 * s1
        y02 = y02 + h6 * s2
        y11 = y11 + h6 * s3
        y12 = y12 + h6 * s4
        y22 = y22 + h6 * s5

    M = _plus_symmetric(y00, y01, y02, y11, y12, y22, Y_add)
    value, Lm = _schatten_cotangent(M, mu)

    # backward sweep: L = dJ/dY_k (six scalars) through the stages in reverse; the cotangent
    # of stage st's slope is w_st L + c_{st+1} a_{st+1} (w = h/6, h/3, h/3, h/6; c as above)
    L0 = Lm[0, 0]
    L1 = Lm[0, 1]
    L2 = Lm[0, 2]
    L3 = Lm[1, 1]
    L4 = Lm[1, 2]
    L5 = Lm[2, 2]
    bar = np.zeros((n_nodes, 4))
    h3 = h / 3.0
    for k in range(n_steps - 1, -1, -1):
        a0 = a1 = a2 = a3 = a4 = a5 = 0.0
        t0 = t1 = t2 = t3 = t4 = t5 = 0.0
        for st in range(3, -1, -1):
            w = h6 if st == 0 or st == 3 else h3
            c = 0.0 if st == 3 else (h if st == 2 else hh)
            i = 2 * k + (st + 1) // 2
            a0, a1, a2, a3, a4, a5, g0, g1, g2, g3 = _riccati_vjp(
                Ys, Zs, k, st, w * L0 + c * a0, w * L1 + c * a1, w * L2 + c * a2,
                w * L3 + c * a3, w * L4 + c * a4, w * L5 + c * a5, par, i,
            )
            bar[i, 0] += g0
            bar[i, 1] += g1
            bar[i, 2] += g2
            bar[i, 3] += g3
            t0 += a0
            t1 += a1
            t2 += a2
            t3 += a3
            t4 += a4
            t5 += a5
        L0 += t0
        L1 += t1
        L2 += t2
        L3 += t3
        L4 += t4
        L5 += t5
    return value, _project(span, B, bar, n_ctrl, degree), M


# --------------------------------------------------------------------------------------------
# OG: eqs. (3)-(4) in s, RK4 and the discrete adjoint
# --------------------------------------------------------------------------------------------


@_jit_inline
def _gramian_f(
    sa: float, sb: float, par: FloatArray, i: int
) -> tuple[float, float, float, float, float, float]:
    """dG/ds = c S^T H^T R^-1 H S at S = [[1, 0, a], [0, 1, b], [0, 0, 1]] (eq. 3), 6 entries.

    With E = S[:2] and the 2 x 2 block c I2 of c H^T R^-1 H: c S^T HRH S = E^T (c I2) E.
    """
    c00 = par[i, _CI00]
    c01 = par[i, _CI01]
    c11 = par[i, _CI11]
    v0 = c00 * sa + c01 * sb
    v1 = c01 * sa + c11 * sb
    return c00, c01, v0, c11, v1, sa * v0 + sb * v1


@_jit_inline
def _gramian_vjp(
    sa: float, sb: float, wt: float, L: FloatArray, par: FloatArray, i: int, bar: FloatArray
) -> tuple[float, float]:
    """Reverse mode of one stage term wt <Lambda, c S^T HRH S> (eq. 3).

    Adds its derivative w.r.t. (x, y, x', y') to bar[i] and returns d/d(a, b). With
    Omega = E Lambda E^T (2 x 2): <Lambda, E^T (c I2) E> = <Omega, c I2>, whose g-derivative is
    8 c Omega w and whose g'-derivative is <Omega, c I2> g' / n^2 (through c = n / v).
    """
    l00 = L[0, 0]
    l01 = L[0, 1]
    l02 = L[0, 2]
    l11 = L[1, 1]
    l12 = L[1, 2]
    l22 = L[2, 2]
    o00 = l00 + 2.0 * sa * l02 + sa * sa * l22
    o01 = l01 + sa * l12 + sb * l02 + sa * sb * l22
    o11 = l11 + 2.0 * sb * l12 + sb * sb * l22
    c00 = par[i, _CI00]
    c01 = par[i, _CI01]
    c11 = par[i, _CI11]
    t = o00 * c00 + 2.0 * o01 * c01 + o11 * c11
    cw0 = par[i, _CW0]
    cw1 = par[i, _CW1]
    inv_n2 = par[i, _INV_N2]
    bar[i, 0] += wt * (o00 * cw0 + o01 * cw1)
    bar[i, 1] += wt * (o01 * cw0 + o11 * cw1)
    bar[i, 2] += wt * t * par[i, _DX] * inv_n2
    bar[i, 3] += wt * t * par[i, _DY] * inv_n2
    # d/de <Omega, c I2> = 2 c I2 (l + Lambda22 e), l = Lambda[:2, 2], e = (a, b)
    m0 = l02 + l22 * sa
    m1 = l12 + l22 * sb
    return wt * 2.0 * (c00 * m0 + c01 * m1), wt * 2.0 * (c01 * m0 + c11 * m1)


@_jit
def og_cost_grad(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    Y_add: FloatArray,
    markers: FloatArray,
    R_inv: FloatArray,
    speed: float,
    n_steps: int,
    mu: float,
) -> tuple[float, FloatArray, FloatArray]:
    """OG cost J = ||Y_add + G_o(s_t, 1)||_mu (eqs. 3, 4, 9, W = R^-1) and its exact gradient.

    dS/ds = A_s S, S(s_t) = I and dG/ds = c S^T H^T R^-1 H S by classical RK4 on ``n_steps``
    uniform steps over [s_t, 1]; the gradient is the exact derivative of that discrete solution
    (discrete adjoint). Only S[0, 2] = a and S[1, 2] = b move (a' = -y', b' = x').

    Parameters
    ----------
    ctrl : (N, 2) control points. knots : (N + degree + 1,). Y_add : (3, 3) symmetric.
    markers : (m, 2). R_inv : (m, m) symmetric. speed : v.

    Returns
    -------
    value : float
    grad : ndarray, shape (2N,), dJ/dp for p = (x_1 .. x_N, y_1 .. y_N)
    matrix : ndarray, shape (3, 3), Y_add + G_o(s_t, 1)
    """
    n_ctrl = ctrl.shape[0]
    h = (1.0 - s_t) / n_steps
    hh = 0.5 * h
    h6 = h / 6.0
    h3 = h / 3.0
    n_nodes = 2 * n_steps + 1
    span = np.empty(n_nodes, np.int64)
    B = np.empty((n_nodes, 2, degree + 1))
    par = np.empty((n_nodes, _N_PAR))
    _rk4_nodes(ctrl, knots, degree, s_t, hh, markers, R_inv, np.zeros((2, 2)), speed, span, B,
               par)

    # forward sweep: (a, b) at the start of every step
    ab = np.empty((n_steps, 2))
    sa = 0.0
    sb = 0.0
    g00 = 0.0
    g01 = 0.0
    g02 = 0.0
    g11 = 0.0
    g12 = 0.0
    g22 = 0.0
    for k in range(n_steps):
        i0 = 2 * k
        ab[k, 0] = sa
        ab[k, 1] = sb
        dx0 = par[i0, _DX]
        dy0 = par[i0, _DY]
        dxm = par[i0 + 1, _DX]
        dym = par[i0 + 1, _DY]
        dx1 = par[i0 + 2, _DX]
        dy1 = par[i0 + 2, _DY]
        p0, p1, p2, p3, p4, p5 = _gramian_f(sa, sb, par, i0)
        q0, q1, q2, q3, q4, q5 = _gramian_f(sa - hh * dy0, sb + hh * dx0, par, i0 + 1)
        r0, r1, r2, r3, r4, r5 = _gramian_f(sa - hh * dym, sb + hh * dxm, par, i0 + 1)
        t0, t1, t2, t3, t4, t5 = _gramian_f(sa - h * dym, sb + h * dxm, par, i0 + 2)
        g00 = g00 + h6 * (p0 + 2.0 * q0 + 2.0 * r0 + t0)
        g01 = g01 + h6 * (p1 + 2.0 * q1 + 2.0 * r1 + t1)
        g02 = g02 + h6 * (p2 + 2.0 * q2 + 2.0 * r2 + t2)
        g11 = g11 + h6 * (p3 + 2.0 * q3 + 2.0 * r3 + t3)
        g12 = g12 + h6 * (p4 + 2.0 * q4 + 2.0 * r4 + t4)
        g22 = g22 + h6 * (p5 + 2.0 * q5 + 2.0 * r5 + t5)
        sa = sa + h6 * (-dy0 - 2.0 * dym - 2.0 * dym - dy1)
        sb = sb + h6 * (dx0 + 2.0 * dxm + 2.0 * dxm + dx1)

    M = _plus_symmetric(g00, g01, g02, g11, g12, g22, Y_add)
    value, Lm = _schatten_cotangent(M, mu)

    # backward sweep: (abar, bbar) = dJ/d(a_{k+1}, b_{k+1})
    bar = np.zeros((n_nodes, 4))
    abar = 0.0
    bbar = 0.0
    for k in range(n_steps - 1, -1, -1):
        i0 = 2 * k
        sa = ab[k, 0]
        sb = ab[k, 1]
        dx0 = par[i0, _DX]
        dy0 = par[i0, _DY]
        dxm = par[i0 + 1, _DX]
        dym = par[i0 + 1, _DY]
        ga1, gb1 = _gramian_vjp(sa, sb, h6, Lm, par, i0, bar)
        ga2, gb2 = _gramian_vjp(sa - hh * dy0, sb + hh * dx0, h3, Lm, par, i0 + 1, bar)
        ga3, gb3 = _gramian_vjp(sa - hh * dym, sb + hh * dxm, h3, Lm, par, i0 + 1, bar)
        ga4, gb4 = _gramian_vjp(sa - h * dym, sb + h * dxm, h6, Lm, par, i0 + 2, bar)
        # a2 = a - h/2 y'_0, a3 = a - h/2 y'_m, a4 = a - h y'_m,
        # a_{k+1} = a - h/6 (y'_0 + 4 y'_m + y'_1); b likewise with +x'
        bar[i0, 2] += hh * gb2 + h6 * bbar
        bar[i0, 3] -= hh * ga2 + h6 * abar
        bar[i0 + 1, 2] += hh * gb3 + h * gb4 + 4.0 * h6 * bbar
        bar[i0 + 1, 3] -= hh * ga3 + h * ga4 + 4.0 * h6 * abar
        bar[i0 + 2, 2] += h6 * bbar
        bar[i0 + 2, 3] -= h6 * abar
        abar += ga1 + ga2 + ga3 + ga4
        bbar += gb1 + gb2 + gb3 + gb4
    return value, _project(span, B, bar, n_ctrl, degree), M


# --------------------------------------------------------------------------------------------
# Energy (eq. 6), regularity potential (eqs. 15-16), state coherency (Sec. IV-A)
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=32)
def gauss_legendre(nodes_per_span: int) -> tuple[FloatArray, FloatArray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (numpy's ``leggauss``), cached; read only."""
    x, w = np.polynomial.legendre.leggauss(nodes_per_span)
    return np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64)


@_jit
def _quadrature_terms(
    ctrl: FloatArray, knots: FloatArray, degree: int, s_t: float,
    T_inv: FloatArray, M: FloatArray, delta_min: float, delta_max: float,
    gl_x: FloatArray, gl_w: FloatArray, want_energy: bool, want_regularity: bool,
) -> tuple[float, FloatArray, float, FloatArray]:
    """E (eq. 6 with dt/ds) and U (eqs. 15-16) over [s_t, 1] with their gradients (2N,) each.

    Composite Gauss-Legendre, one rule (gl_x, gl_w) per knot span cut at s_t, exactly the nodes
    of ``information.quadrature``. Per node, with n = |gamma'|, chi = (x'y'' - y'x'')/n^2 and
    u = T^{-1} (n, chi): e = sqrt(u^T M u); U(n) = cot d + d - pi/2, d = (pi/2)(n - delta_min)
    / (delta_max - delta_min) clipped to [1e-6, pi/2], zero for n >= delta_max.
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


@_jit_inline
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
        c = _span_taylor(knots, p, sp, coef)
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
                _, v1, v2 = _horner(coef, j, p, t)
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

    Compiled equivalent of ``information.energy`` (same arguments and quadrature).
    """
    x, w = gauss_legendre(int(nodes_per_span))
    E, dE, _, _ = _quadrature_terms(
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

    Compiled equivalent of ``information.regularity`` (same arguments and quadrature).
    """
    x, w = gauss_legendre(int(nodes_per_span))
    eye = np.eye(2)
    _, _, U, dU = _quadrature_terms(
        np.ascontiguousarray(ctrl, dtype=np.float64), knots, int(degree), float(s_t), eye, eye,
        float(delta_min), float(delta_max), x, w, False, True,
    )
    return float(U), dU


@_jit
def _coherency(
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
    """q_gamma(x_c, s_t) (3,) and J_1 = d q_gamma / d x_c (3, 2N); see ``information.coherency``."""
    return _coherency(np.ascontiguousarray(ctrl, dtype=np.float64), knots, int(degree), float(s_t))


# --------------------------------------------------------------------------------------------
# Prioritised composition (Sec. IV, eqs. 14, 18 and onwards) and the whole task law
# --------------------------------------------------------------------------------------------


@_jit
def _small_pinv(A: FloatArray, k: int, rcond: float, out: FloatArray) -> None:
    """Moore-Penrose pseudo-inverse of the first k rows of A (k x n, k small) into out[:, :k].

    One-sided (Hestenes) Jacobi: plane rotations U^T A = W until the rows of W are orthogonal,
    so that A = U diag(sigma) V^T with sigma_a = |w_a| and v_a = w_a / sigma_a (accurate to
    rounding, like LAPACK's SVD). Singular values <= rcond * sigma_max are truncated, numpy's
    ``pinv`` rule: A^+ = sum_{sigma_a > cut} w_a u_a^T / sigma_a^2.
    """
    n = A.shape[1]
    Wm = np.empty((k, n))
    U = np.zeros((k, k))
    for a in range(k):
        U[a, a] = 1.0
        for b in range(n):
            Wm[a, b] = A[a, b]
    for _ in range(60):
        rotated = False
        for a in range(k - 1):
            for b in range(a + 1, k):
                al = 0.0
                be = 0.0
                ga = 0.0
                for e in range(n):
                    al += Wm[a, e] * Wm[a, e]
                    be += Wm[b, e] * Wm[b, e]
                    ga += Wm[a, e] * Wm[b, e]
                if abs(ga) <= 1e-15 * math.sqrt(al * be) or ga == 0.0:
                    continue
                rotated = True
                zeta = (be - al) / (2.0 * ga)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for e in range(n):
                    wa = Wm[a, e]
                    wb = Wm[b, e]
                    Wm[a, e] = cs * wa - sn * wb
                    Wm[b, e] = sn * wa + cs * wb
                for e in range(k):
                    ua = U[e, a]
                    ub = U[e, b]
                    U[e, a] = cs * ua - sn * ub
                    U[e, b] = sn * ua + cs * ub
        if not rotated:
            break
    sig2 = np.empty(k)
    smax = 0.0
    for a in range(k):
        acc = 0.0
        for e in range(n):
            acc += Wm[a, e] * Wm[a, e]
        sig2[a] = acc
        smax = max(smax, math.sqrt(acc))
    cut = rcond * smax
    for e in range(n):
        for c in range(k):
            out[e, c] = 0.0
    for a in range(k):
        if math.sqrt(sig2[a]) > cut:
            for e in range(n):
                w = Wm[a, e] / sig2[a]
                for c in range(k):
                    out[e, c] += w * U[c, a]


@_jit
def _prioritized(
    J_all: FloatArray, xdot_all: FloatArray, rows: IntArray, rcond: float, drop_tol: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """u_r and N_r of the strict-priority recursion (see ``tasks.prioritized_velocity``).

    Task i occupies rows rows[i] .. rows[i+1]-1 of J_all (K, n) and xdot_all (K,). A task whose
    projected Jacobian J_i N_{i-1} has max |.| <= drop_tol max(max |J_i|, 1) is dropped; the
    pseudo-inverse truncates singular values <= rcond s_max (numpy's rule; closed form for one
    row, one-sided Jacobi SVD otherwise: :func:`_small_pinv`).

    Returns u (n,), N (n, n) and kept (r,).
    """
    n = J_all.shape[1]
    n_tasks = rows.shape[0] - 1
    u = np.zeros(n)
    N = np.eye(n)
    kept = np.zeros(n_tasks, dtype=np.bool_)
    k_max = 0
    for ti in range(n_tasks):
        k_max = max(k_max, rows[ti + 1] - rows[ti])
    JN = np.empty((k_max, n))
    pinv = np.empty((n, k_max))
    resid = np.empty(k_max)
    for ti in range(n_tasks):
        r0 = rows[ti]
        k = rows[ti + 1] - r0
        # JN = J_i N_{i-1}, and the drop test on max |J N| against max(max |J|, 1)
        jmax = 0.0
        jnmax = 0.0
        for a in range(k):
            for b in range(n):
                acc = 0.0
                for e in range(n):
                    acc += J_all[r0 + a, e] * N[e, b]
                JN[a, b] = acc
                jmax = max(jmax, abs(J_all[r0 + a, b]))
                jnmax = max(jnmax, abs(acc))
        if jnmax <= drop_tol * max(jmax, 1.0):
            continue
        if k == 1:
            sig2 = 0.0
            for b in range(n):
                sig2 += JN[0, b] * JN[0, b]
            keep = math.sqrt(sig2) > rcond * math.sqrt(sig2)
            for b in range(n):
                pinv[b, 0] = JN[0, b] / sig2 if keep else 0.0
        else:
            _small_pinv(JN, k, rcond, pinv)
        # u += pinv (xdot - J u);  N -= pinv JN, symmetrised
        for a in range(k):
            acc = xdot_all[r0 + a]
            for e in range(n):
                acc -= J_all[r0 + a, e] * u[e]
            resid[a] = acc
        for b in range(n):
            acc = 0.0
            for a in range(k):
                acc += pinv[b, a] * resid[a]
            u[b] += acc
        for b in range(n):
            for e in range(n):
                acc = 0.0
                for a in range(k):
                    acc += pinv[b, a] * JN[a, e]
                N[b, e] -= acc
        for b in range(n):
            for e in range(b + 1, n):
                v = 0.5 * (N[b, e] + N[e, b])
                N[b, e] = v
                N[e, b] = v
        kept[ti] = True
    return u, N, kept


def prioritized_velocity(
    tasks: Sequence[tuple[FloatArray, FloatArray]],
    gradient: FloatArray | None,
    n: int,
    rcond: float = 1e-8,
    drop_tol: float = 1e-10,
) -> tuple[FloatArray, FloatArray, list[bool]]:
    """Compiled equivalent of ``tasks.prioritized_velocity`` (same arguments, same returns).

    Parameters
    ----------
    tasks : sequence of (J, xdot) with J of shape (k, n) and xdot of shape (k,), highest first.
    gradient : (n,) or None, the lowest-priority ascent direction.
    n : number of optimisation variables.

    Returns
    -------
    u : ndarray, shape (n,); N : ndarray, shape (n, n); kept : list of bool.
    """
    Js = [np.atleast_2d(np.asarray(J, dtype=np.float64)) for J, _ in tasks]
    xs = [np.atleast_1d(np.asarray(x, dtype=np.float64)) for _, x in tasks]
    rows = np.zeros(len(Js) + 1, dtype=np.int64)
    rows[1:] = np.cumsum([J.shape[0] for J in Js])
    J_all = np.ascontiguousarray(np.vstack(Js)) if Js else np.zeros((0, n))
    x_all = np.ascontiguousarray(np.concatenate(xs)) if xs else np.zeros(0)
    u, N, kept = _prioritized(J_all, x_all, rows, float(rcond), float(drop_tol))
    if gradient is not None:
        u = u + N @ gradient
    return u, N, [bool(k) for k in kept]


@_jit
def law(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    q_hat: FloatArray,
    energy_left: float,
    T_inv: FloatArray,
    M: FloatArray,
    delta_min: float,
    delta_max: float,
    gl_x: FloatArray,
    gl_w: FloatArray,
    gain_coherency: float,
    gain_regularity: float,
    gain_energy: float,
    period: float,
    gain_information: float,
    step_cap: float,
    info_gradient: FloatArray,
    info_value: float,
    use_information: bool,
) -> tuple[FloatArray, FloatArray, float, float, bool, bool, bool]:
    """One update of the prioritised task law (Sec. IV), what ``planners.law_step`` computes.

    Tasks, highest first: coherency o_1 = q_gamma - q_hat (heading wrapped, eqs. 13-14),
    regularity U while U > 0 (eqs. 15-18), energy o_3 = E - energy_left (Sec. IV-C), each with
    xdot_i = -K_i o_i; then the information ascent
    period K_4 N_3 grad J / J, capped at ``step_cap`` in norm (Sec. IV-D), if ``use_information``.

    Parameters
    ----------
    ctrl : (N, 2). q_hat : (3,). gl_x, gl_w : the Gauss-Legendre rule of one knot span.
    info_gradient : (2N,) dJ/dp (ignored unless ``use_information``).

    Returns
    -------
    new_ctrl : (N, 2); o1 : (3,); U; o3; kept flags of (coherency, regularity, energy).
    """
    n_ctrl = ctrl.shape[0]
    n = 2 * n_ctrl
    q, J1 = _coherency(ctrl, knots, degree, s_t)
    o1 = np.empty(3)
    for a in range(3):
        o1[a] = q[a] - q_hat[a]
    o1[2] = np.pi - ((np.pi - o1[2]) % (2.0 * np.pi))
    E, dE, U, dU = _quadrature_terms(
        ctrl, knots, degree, s_t, T_inv, M, delta_min, delta_max, gl_x, gl_w, True, True
    )
    o3 = E - energy_left
    active = U > 0.0
    n_rows = 5 if active else 4
    J_all = np.empty((n_rows, n))
    xdot = np.empty(n_rows)
    rows = np.empty(4 if active else 3, dtype=np.int64)
    for a in range(3):
        for b in range(n):
            J_all[a, b] = J1[a, b]
        xdot[a] = -gain_coherency * o1[a]
    rows[0] = 0
    rows[1] = 3
    r = 3
    if active:
        for b in range(n):
            J_all[r, b] = dU[b]
        xdot[r] = -gain_regularity * U
        r += 1
        rows[2] = r
    for b in range(n):
        J_all[r, b] = dE[b]
    xdot[r] = -gain_energy * o3
    rows[rows.shape[0] - 1] = r + 1
    u, N, kept = _prioritized(J_all, xdot, rows, 1e-8, 1e-10)
    # step = period u (+ the capped ascent period K_4 N_3 grad J / J)
    step = np.empty(n)
    for b in range(n):
        step[b] = period * u[b]
    if use_information:
        scale = period * gain_information
        ascent = np.empty(n)
        norm2 = 0.0
        for b in range(n):
            acc = 0.0
            for e in range(n):
                acc += N[b, e] * (info_gradient[e] / info_value)
            ascent[b] = scale * acc
            norm2 += ascent[b] * ascent[b]
        norm = math.sqrt(norm2)
        shrink = step_cap / norm if norm > step_cap else 1.0
        for b in range(n):
            step[b] += ascent[b] * shrink
    new_ctrl = np.empty((n_ctrl, 2))
    for j in range(n_ctrl):
        new_ctrl[j, 0] = ctrl[j, 0] + step[j]
        new_ctrl[j, 1] = ctrl[j, 1] + step[n_ctrl + j]
    k_reg = kept[1] if active else False
    return new_ctrl, o1, U, o3, kept[0], k_reg, kept[kept.shape[0] - 1]

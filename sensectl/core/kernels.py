"""Compiled (numba) production versions of the information costs and their exact gradients.

Same discretisation and same numbers as :mod:`sensectl.core.information` (the reference the
tests compare against): classical RK4 on ``n_steps`` uniform steps over [s_t, 1] in the path
parameter, forward sensitivities through the same stages (eq. 19), then the Schatten norm
(eq. 9) and its gradient. Structure used: A_s has two non-zeros, each evaluation point touches
only ``degree + 1`` control points, and Y Q_s Ydot is the transpose of Ydot Q_s Y.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sensectl.core.bspline import basis_derivatives

FloatArray = NDArray[np.float64]


@nb.njit(cache=True)
def _schatten_grad(M: FloatArray, dM: FloatArray, mu: float) -> tuple[float, FloatArray]:
    lam, vec = np.linalg.eigh(M)
    lmin = lam[0]
    n = lam.shape[0]
    total = 0.0
    for i in range(n):
        total += (lam[i] / lmin) ** mu
    value = lmin * total ** (1.0 / mu)
    P = dM.shape[0]
    grad = np.zeros(P)
    for i in range(n):
        w = total ** (1.0 / mu - 1.0) * (lam[i] / lmin) ** (mu - 1.0)
        for p in range(P):
            acc = 0.0
            for a in range(n):
                for b in range(n):
                    acc += vec[a, i] * dM[p, a, b] * vec[b, i]
            grad[p] += w * acc
    return value, grad


@nb.njit(cache=True)
def _point(
    ctrl: FloatArray, knots: FloatArray, degree: int, s: float
) -> tuple[int, FloatArray, FloatArray, FloatArray]:
    """span, local basis values (p+1,), local first derivatives (p+1,), and (g, g') as (2, 2)."""
    span, ders = basis_derivatives(knots, degree, s, 1)
    gg = np.zeros((2, 2))
    for j in range(degree + 1):
        idx = span - degree + j
        for a in range(2):
            gg[0, a] += ders[0, j] * ctrl[idx, a]
            gg[1, a] += ders[1, j] * ctrl[idx, a]
    return span, ders[0].copy(), ders[1].copy(), gg


@nb.njit(cache=True)
def _riccati_stage(
    Y: FloatArray,
    dY: FloatArray,
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s: float,
    markers: FloatArray,
    R_inv: FloatArray,
    W: FloatArray,
    speed: float,
    k: FloatArray,
    dk: FloatArray,
) -> None:
    """k = dY/ds and dk = d(dY/ds)/dp at (Y, dY); eq. (7) in s and eq. (19). Writes k, dk."""
    N = ctrl.shape[0]
    m = markers.shape[0]
    span, b0, b1, gg = _point(ctrl, knots, degree, s)
    gx, gy = gg[0, 0], gg[0, 1]
    dx, dy = gg[1, 0], gg[1, 1]
    n = np.sqrt(dx * dx + dy * dy)
    c = n / speed
    # measurement information HRH (only the 2x2 position block) and w = 1^T R^-1 D
    Dm = np.zeros((m, 2))
    for i in range(m):
        Dm[i, 0] = gx - markers[i, 0]
        Dm[i, 1] = gy - markers[i, 1]
    RD = R_inv @ Dm  # (m, 2)
    I2 = 4.0 * (Dm.T @ RD)
    wv = np.zeros(2)
    for i in range(m):
        wv[0] += RD[i, 0]
        wv[1] += RD[i, 1]
    # noise term Q_s
    Q = np.zeros((3, 3))
    Q[0, 0] = W[0, 0] * dx * dx / n / speed
    Q[0, 1] = W[0, 0] * dx * dy / n / speed
    Q[1, 0] = Q[0, 1]
    Q[1, 1] = W[0, 0] * dy * dy / n / speed
    Q[0, 2] = W[0, 1] * dx / speed
    Q[2, 0] = Q[0, 2]
    Q[1, 2] = W[0, 1] * dy / speed
    Q[2, 1] = Q[1, 2]
    Q[2, 2] = W[1, 1] * n / speed
    QY = Q @ Y
    YQY = Y @ QY
    # k = -Y A - A^T Y + c HRH - Y Q Y, with A[0,2] = -dy, A[1,2] = dx
    for a in range(3):
        for b in range(3):
            k[a, b] = -YQY[a, b]
    for a in range(3):
        # (Y A)[a, 2] = Y[a,0] A[0,2] + Y[a,1] A[1,2]
        ya = -Y[a, 0] * dy + Y[a, 1] * dx
        k[a, 2] -= ya
        k[2, a] -= ya
    for a in range(2):
        for b in range(2):
            k[a, b] += c * I2[a, b]
    # tangents: every parameter carries -dY A - A^T dY - dY QY - (dY QY)^T
    P = 2 * N
    for p in range(P):
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for e in range(3):
                    acc += dY[p, a, e] * QY[e, b]
                dk[p, a, b] = -acc
        for a in range(3):
            for b in range(a + 1):
                t = dk[p, a, b] + dk[p, b, a]
                dk[p, a, b] = t
                dk[p, b, a] = t
        for a in range(3):
            ya = -dY[p, a, 0] * dy + dY[p, a, 1] * dx
            dk[p, a, 2] -= ya
            dk[p, 2, a] -= ya
    # local parameters: the terms through g and g'
    Yq = np.zeros((3, 3))
    for j in range(degree + 1):
        idx = span - degree + j
        for axis in range(2):
            p = idx + axis * N
            gdx = b0[j] if axis == 0 else 0.0
            gdy = b0[j] if axis == 1 else 0.0
            gddx = b1[j] if axis == 0 else 0.0
            gddy = b1[j] if axis == 1 else 0.0
            ndot = (gddx * dx + gddy * dy) / n
            cdot = ndot / speed
            # -Y Adot - Adot^T Y, Adot[0,2] = -gddy, Adot[1,2] = gddx
            for a in range(3):
                ya = -Y[a, 0] * gddy + Y[a, 1] * gddx
                dk[p, a, 2] -= ya
                dk[p, 2, a] -= ya
            # cdot HRH + c HRHdot, HRHdot = 4 (gdot w^T + w gdot^T)
            dk[p, 0, 0] += cdot * I2[0, 0] + c * 4.0 * (2.0 * gdx * wv[0])
            dk[p, 0, 1] += cdot * I2[0, 1] + c * 4.0 * (gdx * wv[1] + wv[0] * gdy)
            dk[p, 1, 0] += cdot * I2[1, 0] + c * 4.0 * (gdy * wv[0] + wv[1] * gdx)
            dk[p, 1, 1] += cdot * I2[1, 1] + c * 4.0 * (2.0 * gdy * wv[1])
            # - Y Qdot Y
            w00 = W[0, 0] / speed
            Yq[0, 0] = w00 * (2.0 * gddx * dx / n - dx * dx * ndot / (n * n))
            Yq[0, 1] = w00 * ((gddx * dy + dx * gddy) / n - dx * dy * ndot / (n * n))
            Yq[1, 0] = Yq[0, 1]
            Yq[1, 1] = w00 * (2.0 * gddy * dy / n - dy * dy * ndot / (n * n))
            Yq[0, 2] = W[0, 1] * gddx / speed
            Yq[2, 0] = Yq[0, 2]
            Yq[1, 2] = W[0, 1] * gddy / speed
            Yq[2, 1] = Yq[1, 2]
            Yq[2, 2] = W[1, 1] * ndot / speed
            YqY = Y @ Yq @ Y
            for a in range(3):
                for b in range(3):
                    dk[p, a, b] -= YqY[a, b]


@nb.njit(cache=True)
def cre_information(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    Y_t: FloatArray,
    markers: FloatArray,
    R_inv: FloatArray,
    W: FloatArray,
    speed: float,
    n_steps: int,
) -> tuple[FloatArray, FloatArray]:
    """P^{-1}(1) from ``Y_t`` at s_t by RK4 on eq. (7) in s, and dP^{-1}(1)/dp (2N, 3, 3)."""
    N = ctrl.shape[0]
    P = 2 * N
    h = (1.0 - s_t) / n_steps
    Y = Y_t.copy()
    dY = np.zeros((P, 3, 3))
    k1 = np.zeros((3, 3))
    k2 = np.zeros((3, 3))
    k3 = np.zeros((3, 3))
    k4 = np.zeros((3, 3))
    d1 = np.zeros((P, 3, 3))
    d2 = np.zeros((P, 3, 3))
    d3 = np.zeros((P, 3, 3))
    d4 = np.zeros((P, 3, 3))
    for i in range(n_steps):
        s0 = s_t + i * h
        _riccati_stage(Y, dY, ctrl, knots, degree, s0, markers, R_inv, W, speed, k1, d1)
        _riccati_stage(Y + 0.5 * h * k1, dY + 0.5 * h * d1, ctrl, knots, degree, s0 + 0.5 * h,
                       markers, R_inv, W, speed, k2, d2)
        _riccati_stage(Y + 0.5 * h * k2, dY + 0.5 * h * d2, ctrl, knots, degree, s0 + 0.5 * h,
                       markers, R_inv, W, speed, k3, d3)
        _riccati_stage(Y + h * k3, dY + h * d3, ctrl, knots, degree, s0 + h,
                       markers, R_inv, W, speed, k4, d4)
        Y += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        dY += h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    Y = 0.5 * (Y + Y.T)
    for p in range(P):
        dY[p] = 0.5 * (dY[p] + dY[p].T)
    return Y, dY


@nb.njit(cache=True)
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
    """CRE cost ||Y(1) + Y_add||_mu with Y(s_t) = Y_start, its gradient (2N,), and the matrix.

    ``Y_start = P^{-1}(s_t), Y_add = 0`` is the propagated prediction (default);
    ``Y_start = 0, Y_add = P^{-1}(s_t)`` the literal sum of Problem 2.
    """
    Y, dY = cre_information(ctrl, knots, degree, s_t, Y_start, markers, R_inv, W, speed, n_steps)
    M = Y + Y_add
    value, grad = _schatten_grad(M, dY, mu)
    return value, grad, M


@nb.njit(cache=True)
def _gramian_stage(
    S: FloatArray,
    dS: FloatArray,
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s: float,
    markers: FloatArray,
    R_inv: FloatArray,
    speed: float,
    fS: FloatArray,
    fdS: FloatArray,
    fG: FloatArray,
    fdG: FloatArray,
) -> None:
    """Right-hand sides of dS/ds = A_s S, dG/ds = c S^T HRH S and their p-derivatives."""
    N = ctrl.shape[0]
    m = markers.shape[0]
    span, b0, b1, gg = _point(ctrl, knots, degree, s)
    gx, gy = gg[0, 0], gg[0, 1]
    dx, dy = gg[1, 0], gg[1, 1]
    n = np.sqrt(dx * dx + dy * dy)
    c = n / speed
    Dm = np.zeros((m, 2))
    for i in range(m):
        Dm[i, 0] = gx - markers[i, 0]
        Dm[i, 1] = gy - markers[i, 1]
    RD = R_inv @ Dm
    HRH = np.zeros((3, 3))
    I2 = 4.0 * (Dm.T @ RD)
    for a in range(2):
        for b in range(2):
            HRH[a, b] = I2[a, b]
    wv = np.zeros(2)
    for i in range(m):
        wv[0] += RD[i, 0]
        wv[1] += RD[i, 1]
    # fS = A S: rows 0, 1 get -dy S[2], dx S[2]
    for b in range(3):
        fS[0, b] = -dy * S[2, b]
        fS[1, b] = dx * S[2, b]
        fS[2, b] = 0.0
    HS = HRH @ S
    SHS = S.T @ HS
    for a in range(3):
        for b in range(3):
            fG[a, b] = c * SHS[a, b]
    P = 2 * N
    for p in range(P):
        for b in range(3):
            fdS[p, 0, b] = -dy * dS[p, 2, b]
            fdS[p, 1, b] = dx * dS[p, 2, b]
            fdS[p, 2, b] = 0.0
        # c (dS^T HS + (dS^T HS)^T)
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for e in range(3):
                    acc += dS[p, e, a] * HS[e, b]
                fdG[p, a, b] = acc
        for a in range(3):
            for b in range(a + 1):
                t = c * (fdG[p, a, b] + fdG[p, b, a])
                fdG[p, a, b] = t
                fdG[p, b, a] = t
    Hd = np.zeros((3, 3))
    for j in range(degree + 1):
        idx = span - degree + j
        for axis in range(2):
            p = idx + axis * N
            gdx = b0[j] if axis == 0 else 0.0
            gdy = b0[j] if axis == 1 else 0.0
            gddx = b1[j] if axis == 0 else 0.0
            gddy = b1[j] if axis == 1 else 0.0
            cdot = (gddx * dx + gddy * dy) / n / speed
            for b in range(3):
                fdS[p, 0, b] += -gddy * S[2, b]
                fdS[p, 1, b] += gddx * S[2, b]
            Hd[0, 0] = 4.0 * 2.0 * gdx * wv[0]
            Hd[0, 1] = 4.0 * (gdx * wv[1] + wv[0] * gdy)
            Hd[1, 0] = Hd[0, 1]
            Hd[1, 1] = 4.0 * 2.0 * gdy * wv[1]
            SHdS = S.T @ Hd @ S
            for a in range(3):
                for b in range(3):
                    fdG[p, a, b] += cdot * SHS[a, b] + c * SHdS[a, b]


@nb.njit(cache=True)
def observability_gramian(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    markers: FloatArray,
    R_inv: FloatArray,
    speed: float,
    n_steps: int,
) -> tuple[FloatArray, FloatArray]:
    """G_o(s_t, 1) (eqs. 3-4, W = R^-1) by RK4 in s, and dG_o/dp (2N, 3, 3)."""
    N = ctrl.shape[0]
    P = 2 * N
    h = (1.0 - s_t) / n_steps
    S = np.eye(3)
    G = np.zeros((3, 3))
    dS = np.zeros((P, 3, 3))
    dG = np.zeros((P, 3, 3))
    a = [np.zeros((3, 3)) for _ in range(4)]
    b = [np.zeros((P, 3, 3)) for _ in range(4)]
    cc = [np.zeros((3, 3)) for _ in range(4)]
    e = [np.zeros((P, 3, 3)) for _ in range(4)]
    for i in range(n_steps):
        s0 = s_t + i * h
        _gramian_stage(S, dS, ctrl, knots, degree, s0, markers, R_inv, speed, a[0], b[0], cc[0], e[0])
        _gramian_stage(S + 0.5 * h * a[0], dS + 0.5 * h * b[0], ctrl, knots, degree, s0 + 0.5 * h,
                       markers, R_inv, speed, a[1], b[1], cc[1], e[1])
        _gramian_stage(S + 0.5 * h * a[1], dS + 0.5 * h * b[1], ctrl, knots, degree, s0 + 0.5 * h,
                       markers, R_inv, speed, a[2], b[2], cc[2], e[2])
        _gramian_stage(S + h * a[2], dS + h * b[2], ctrl, knots, degree, s0 + h,
                       markers, R_inv, speed, a[3], b[3], cc[3], e[3])
        S += h / 6.0 * (a[0] + 2.0 * a[1] + 2.0 * a[2] + a[3])
        dS += h / 6.0 * (b[0] + 2.0 * b[1] + 2.0 * b[2] + b[3])
        G += h / 6.0 * (cc[0] + 2.0 * cc[1] + 2.0 * cc[2] + cc[3])
        dG += h / 6.0 * (e[0] + 2.0 * e[1] + 2.0 * e[2] + e[3])
    G = 0.5 * (G + G.T)
    for p in range(P):
        dG[p] = 0.5 * (dG[p] + dG[p].T)
    return G, dG


@nb.njit(cache=True)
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
    """OG cost ||Y_add + G_o(s_t, 1)||_mu, its gradient (2N,), and the matrix."""
    G, dG = observability_gramian(ctrl, knots, degree, s_t, markers, R_inv, speed, n_steps)
    M = G + Y_add
    value, grad = _schatten_grad(M, dG, mu)
    return value, grad, M

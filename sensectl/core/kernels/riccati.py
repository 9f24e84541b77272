"""CRE: eq. (7) in s by fixed-step RK4 and its discrete adjoint, compiled.

Reference: ``information.cre_information`` (forward sensitivities dY/dp, 2N of them, pushed
through the same RK4 scheme, eq. 19) and ``information.schatten_gradient``; the tests compare.

Here the scheme is differentiated in *reverse*: one forward RK4 sweep stores the four stage
states of every step (and the products it reuses), the Schatten norm gives the terminal cotangent
Lambda = dJ/dY(1) = sum_i w_i v_i v_i^T, and one backward sweep through the stages carries Lambda
back, accumulating at every RK4 node the derivative of J with respect to the path sample
(gamma, gamma') there; these 4 numbers per node are finally projected on the ``degree + 1``
control points the node touches (:func:`.spline.project`). The result is the exact derivative of
the discrete solution, like the reference's, at the cost of two sweeps instead of 2N + 1.

Structure used: Y, Lambda and the stage slopes are symmetric (six unique entries, kept in
scalars); A_s has two non-zeros; Q_s = (dt/ds) B V B^T has rank 2; the measurement information
c H^T R^{-1} H and its derivatives come per node from :mod:`.horizon` (whatever the sensor
models).
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit, jit_inline
from sensectl.core.kernels.horizon import (
    ALPHA,
    BETA,
    CI,
    DX,
    DY,
    GAMMA,
    INV_N2,
    horizon_nodes,
    information_cotangents,
)
from sensectl.core.kernels.schatten import plus_symmetric, schatten_cotangent
from sensectl.core.kernels.specs import InformationArg, InformationSpec, SplineArg, SplineSpec
from sensectl.core.kernels.spline import project
from sensectl.core.types import FloatArray


@jit_inline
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
    dx = par[i, DX]
    dy = par[i, DY]
    al = par[i, ALPHA]
    be = par[i, BETA]
    ga = par[i, GAMMA]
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
    f00 = par[i, CI] - (p0 * z0 + q0 * y02)
    f01 = par[i, CI + 1] - (p0 * z1 + q0 * y12)
    f02 = par[i, CI + 2] - r0 - (p0 * z2 + q0 * y22)
    f11 = par[i, CI + 3] - (p1 * z1 + q1 * y12)
    f12 = par[i, CI + 4] - r1 - (p1 * z2 + q1 * y22)
    f22 = par[i, CI + 5] - 2.0 * r2 - (p2 * z2 + q2 * y22)
    return f00, f01, f02, f11, f12, f22


@jit_inline
def _riccati_vjp(
    Ys: FloatArray, Zs: FloatArray, k: int, st: int,
    l00: float, l01: float, l02: float, l11: float, l12: float, l22: float,
    par: FloatArray, i: int,
) -> tuple[float, float, float, float, float, float, float, float]:
    """Reverse-mode derivative of one RK4 stage slope f(Y, gamma_i, gamma'_i) of eq. (7).

    For the symmetric cotangent Lambda (6 entries) of the slope at stage state Y = Ys[k, st],
    returns the 6 unique entries of a = (df/dY)^T Lambda = -(A Lambda + Lambda A^T)
    - (Z Q + Q Z^T) with Z = Lambda Y, followed by the derivative of the A_s and Q_s terms of
    <Lambda, f> along (x', y') at node i (2 numbers; the measurement term's is linear in Lambda
    and taken per node after the sweep). Uses Z Q_s = (Lambda p) g^T + (Lambda q) e3^T with
    z, p, q = Zs[k, st].
    """
    y00 = Ys[k, st, 0]
    y01 = Ys[k, st, 1]
    y02 = Ys[k, st, 2]
    y11 = Ys[k, st, 3]
    y12 = Ys[k, st, 4]
    y22 = Ys[k, st, 5]
    dx = par[i, DX]
    dy = par[i, DY]
    inv_n2 = par[i, INV_N2]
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
    # (<Lambda, c I>'s derivatives are linear in Lambda: the caller sums Lambda per node and
    # :func:`.horizon.information_cotangents` takes them once per node)
    # -<Y Lambda Y, Q_s>, Q_s = alpha g g^T + beta (g e3^T + e3 g^T) + gamma e3 e3^T with
    # alpha ~ 1/n, gamma ~ n: d/dg' = 2 (Y P)[:2] + (gamma y2.Lambda y2 - alpha z.Lambda z) g'/n^2
    # and gamma y2.Lambda y2 - alpha z.Lambda z = y2.R - z.P
    yp0 = y00 * P0 + y01 * P1 + y02 * P2
    yp1 = y01 * P0 + y11 * P1 + y12 * P2
    diff = (y02 * R0 + y12 * R1 + y22 * R2 - (z0 * P0 + z1 * P1 + z2 * P2)) * inv_n2
    q_dx = 2.0 * yp0 + diff * dx
    q_dy = 2.0 * yp1 + diff * dy
    return a0, a1, a2, a3, a4, a5, -2.0 * ka1 - q_dx, 2.0 * ka0 - q_dy


@jit
def cre_cost_grad(
    ctrl: FloatArray,
    spline: SplineArg,
    s_t: float,
    Y_start: FloatArray,
    Y_add: FloatArray,
    info: InformationArg,
) -> tuple[float, FloatArray, FloatArray]:
    """CRE cost J = ||Y(1) + Y_add||_mu (eqs. 7, 9, 11) and its exact gradient (eq. 19).

    Y(s) solves eq. (7) in s from Y(s_t) = ``Y_start`` by classical RK4 on ``info.n_steps``
    uniform steps over [s_t, 1]; the gradient is the exact derivative of that discrete solution
    (discrete adjoint, module docstring). ``Y_start = P^{-1}(s_t), Y_add = 0`` is the propagated
    prediction (default); ``Y_start = 0, Y_add = P^{-1}(s_t)`` the literal sum of Problem 2.
    Reference: ``information.cre_information`` + ``information.schatten_gradient``.

    Parameters
    ----------
    ctrl : (N, 2) control points. spline, info : the specs (or their plain tuples, see
    :mod:`.specs`). Y_start, Y_add : (3, 3) symmetric.

    Returns
    -------
    value : float
    grad : ndarray, shape (2N,), dJ/dp for p = (x_1 .. x_N, y_1 .. y_N)
    matrix : ndarray, shape (3, 3), Y(1) + Y_add
    """
    spline = SplineSpec(*spline)
    info = InformationSpec(*info)
    n_ctrl = ctrl.shape[0]
    n_steps = info.n_steps
    h = (1.0 - s_t) / n_steps
    n_nodes = 2 * n_steps + 1
    span, B, par, dpar = horizon_nodes(ctrl, spline, s_t, n_steps, info)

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

    M = plus_symmetric(y00, y01, y02, y11, y12, y22, Y_add)
    value, Lm = schatten_cotangent(M, info.mu)

    # backward sweep: L = dJ/dY_k (six scalars) through the stages in reverse; the cotangent
    # of stage st's slope is w_st L + c_{st+1} a_{st+1} (w = h/6, h/3, h/3, h/6; c as above)
    L0 = Lm[0, 0]
    L1 = Lm[0, 1]
    L2 = Lm[0, 2]
    L3 = Lm[1, 1]
    L4 = Lm[1, 2]
    L5 = Lm[2, 2]
    bar = np.zeros((n_nodes, 4))
    Lsum = np.zeros((n_nodes, 6))
    h3 = h / 3.0
    for k in range(n_steps - 1, -1, -1):
        a0 = a1 = a2 = a3 = a4 = a5 = 0.0
        t0 = t1 = t2 = t3 = t4 = t5 = 0.0
        for st in range(3, -1, -1):
            w = h6 if st == 0 or st == 3 else h3
            c = 0.0 if st == 3 else (h if st == 2 else hh)
            i = 2 * k + (st + 1) // 2
            m0 = w * L0 + c * a0
            m1 = w * L1 + c * a1
            m2 = w * L2 + c * a2
            m3 = w * L3 + c * a3
            m4 = w * L4 + c * a4
            m5 = w * L5 + c * a5
            a0, a1, a2, a3, a4, a5, g2, g3 = _riccati_vjp(
                Ys, Zs, k, st, m0, m1, m2, m3, m4, m5, par, i
            )
            bar[i, 2] += g2
            bar[i, 3] += g3
            Lsum[i, 0] += m0  # the stage's <Lambda, c I> term, taken per node below
            Lsum[i, 1] += m1
            Lsum[i, 2] += m2
            Lsum[i, 3] += m3
            Lsum[i, 4] += m4
            Lsum[i, 5] += m5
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
    information_cotangents(Lsum, par, dpar, bar)
    return value, project(span, B, bar, n_ctrl), M

"""CRE over the augmented state (any n): eq. (7) in s by fixed-step RK4 and its discrete
adjoint, compiled; the criterion on a block's marginal information.

The scheme is :mod:`.riccati`'s (one forward RK4 sweep storing the stage states, one backward
sweep carrying Lambda = dJ/dY through the stages, node cotangents projected on the control
points) over n x n matrices. Reference: ``information.cre_information`` with
``PathModel.slots``, ``information.marginal_gradient`` and ``information.schatten_gradient``;
the tests compare (and, at n = 3, with :mod:`.riccati`).

Structure used (storage of :mod:`.state`: pose columns (n, 3) and landmark block (2k, 2k)).
A_s = a e_3^T with a = (-y', x', 0, ..), so -Y A_s - A_s^T Y touches row and column 3 only
(by r = Y a); Q_s is zero off the pose block and of rank 2 there, Q_s = alpha g g^T +
beta (g e_3^T + e_3 g^T) + gamma e_3 e_3^T with g = (x', y', 0, ..), so Y Q_s Y = p z^T +
q y_3^T with z = Y g, y_3 = Y e_3, p = alpha z + beta y_3, q = beta z + gamma y_3. Hence:

* a stage's slope needs only the stage state's pose columns, and the landmark block of Y is
  their rank-two updates summed (plus the measurement information's weighted sum, taken once);
* the cotangent a stage gives its state, a = -(a m^T + m a^T) - (P g^T + g P^T + R e_3^T +
  e_3 R^T) with m = Lambda e_3, P = Lambda p, R = Lambda q, is zero in the landmark block, so
  Lambda's landmark block stays dJ/dM's through the backward sweep; only P and R (two products
  with that block per stage) cost O(k^2).
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit, jit_inline
from sensectl.core.kernels.horizon import ALPHA, BETA, DX, DY, GAMMA, INV_N2
from sensectl.core.kernels.marginal import marginal_cotangent
from sensectl.core.kernels.specs import InformationArg, InformationSpec, SplineArg, SplineSpec
from sensectl.core.kernels.spline import project
from sensectl.core.kernels.state import (
    StateArg,
    StateSpec,
    assemble,
    landmark_sum,
    state_cotangents,
    state_tables,
)
from sensectl.core.types import FloatArray


@jit_inline
def _stage_z(U: FloatArray, par: FloatArray, i: int, Z: FloatArray) -> None:
    """Z (3, n) = (z, p, q) of the module docstring for the stage state's pose columns U
    (n, 3) at node i."""
    dx = par[i, DX]
    dy = par[i, DY]
    al = par[i, ALPHA]
    be = par[i, BETA]
    ga = par[i, GAMMA]
    for a in range(U.shape[0]):
        z = U[a, 0] * dx + U[a, 1] * dy
        y2 = U[a, 2]
        Z[0, a] = z
        Z[1, a] = al * z + be * y2
        Z[2, a] = be * z + ga * y2


@jit_inline
def _slope(U: FloatArray, par: FloatArray, CP: FloatArray, i: int, Z: FloatArray,
           K: FloatArray) -> None:
    """The pose columns K (n, 3) of dY/ds = -U A_s - A_s^T U + c I - U Q_s U (eq. 7 in s) at
    node i, for the stage state's pose columns U (n, 3); stores z, p, q (module docstring) in
    Z (3, n) for the landmark block."""
    n = U.shape[0]
    dx = par[i, DX]
    dy = par[i, DY]
    _stage_z(U, par, i, Z)
    z0 = Z[0, 0]
    z1 = Z[0, 1]
    z2 = Z[0, 2]
    r0 = -U[0, 0] * dy + U[0, 1] * dx
    r1 = -U[1, 0] * dy + U[1, 1] * dx
    r2 = -U[2, 0] * dy + U[2, 1] * dx
    for a in range(n):
        pa = Z[1, a]
        qa = Z[2, a]
        r = -U[a, 0] * dy + U[a, 1] * dx  # (U a_s)_a
        K[a, 0] = CP[i, a, 0] - (pa * z0 + qa * U[0, 2])
        K[a, 1] = CP[i, a, 1] - (pa * z1 + qa * U[1, 2])
        K[a, 2] = CP[i, a, 2] - (pa * z2 + qa * U[2, 2]) - r
    K[2, 0] -= r0
    K[2, 1] -= r1
    K[2, 2] -= r2


@jit_inline
def _vjp(U: FloatArray, Z: FloatArray, Lm: FloatArray, w: float, LL: FloatArray,
         par: FloatArray, i: int, A: FloatArray, Pv: FloatArray, Rv: FloatArray,
         ) -> tuple[float, float]:
    """Reverse mode of one stage slope for the cotangent of the slope given by its pose columns
    Lm (n, 3) and its landmark block w LL, at the stage state of pose columns U: writes the pose
    columns A (n, 3) of (df/dY)^T Lambda (its landmark block is zero) and returns the
    derivatives of <Lambda, f> along (x', y') through A_s and Q_s (the measurement term's are
    linear in Lambda, taken per node by :func:`.state.state_cotangents`)."""
    n = U.shape[0]
    dx = par[i, DX]
    dy = par[i, DY]
    inv_n2 = par[i, INV_N2]
    # P = Lambda p, R = Lambda q: pose columns, their transposes, and the landmark block
    for a in range(n):
        pa = Lm[a, 0] * Z[1, 0] + Lm[a, 1] * Z[1, 1] + Lm[a, 2] * Z[1, 2]
        ra = Lm[a, 0] * Z[2, 0] + Lm[a, 1] * Z[2, 1] + Lm[a, 2] * Z[2, 2]
        if a < 3:
            for b in range(3, n):
                pa += Lm[b, a] * Z[1, b]
                ra += Lm[b, a] * Z[2, b]
        else:
            sp = 0.0
            sr = 0.0
            for b in range(3, n):
                lab = LL[a - 3, b - 3]
                sp += lab * Z[1, b]
                sr += lab * Z[2, b]
            pa += w * sp
            ra += w * sr
        Pv[a] = pa
        Rv[a] = ra
    # A = -(av m^T + m av^T) - (P g^T + g P^T + R e3^T + e3 R^T), av = (-y', x'), g = (x', y')
    m0 = Lm[0, 2]
    m1 = Lm[1, 2]
    m2 = Lm[2, 2]
    for a in range(n):
        ma = Lm[a, 2]
        A[a, 0] = dy * ma - Pv[a] * dx
        A[a, 1] = -dx * ma - Pv[a] * dy
        A[a, 2] = -Rv[a]
    A[0, 0] += dy * m0 - Pv[0] * dx
    A[0, 1] += dy * m1 - Pv[1] * dx
    A[0, 2] += dy * m2 - Pv[2] * dx
    A[1, 0] += -dx * m0 - Pv[0] * dy
    A[1, 1] += -dx * m1 - Pv[1] * dy
    A[1, 2] += -dx * m2 - Pv[2] * dy
    A[2, 0] -= Rv[0]
    A[2, 1] -= Rv[1]
    A[2, 2] -= Rv[2]
    # -2 tr(Lambda Y A_s) = 2 (kappa_0 y' - kappa_1 x'), kappa = Y Lambda e3; -<Y Lambda Y, Q_s>
    ka0 = 0.0
    ka1 = 0.0
    yp0 = 0.0
    yp1 = 0.0
    diff = 0.0
    for j in range(n):
        ka0 += U[j, 0] * Lm[j, 2]
        ka1 += U[j, 1] * Lm[j, 2]
        yp0 += U[j, 0] * Pv[j]
        yp1 += U[j, 1] * Pv[j]
        diff += U[j, 2] * Rv[j] - Z[0, j] * Pv[j]
    diff *= inv_n2
    return -2.0 * ka1 - (2.0 * yp0 + diff * dx), 2.0 * ka0 - (2.0 * yp1 + diff * dy)


@jit
def cre_cost_grad_n(
    ctrl: FloatArray,
    spline: SplineArg,
    s_t: float,
    Y_start: FloatArray,
    Y_add: FloatArray,
    info: InformationArg,
    state: StateArg,
) -> tuple[float, FloatArray, FloatArray]:
    """CRE cost J = ||S||_mu of the marginal information S of ``state.block`` in
    M = Y(1) + Y_add (eqs. 7, 9, 11 over the augmented state) and its exact gradient (eq. 19).

    As :func:`.riccati.cre_cost_grad` with Y_start, Y_add (n, n) symmetric, n = 3 + 2k for
    the k landmark slots of ``state.slots``; CG's prediction is this kernel with W = 0. Returns
    the value, the gradient (2N,) with respect to p = (x_1 .. x_N, y_1 .. y_N) and M (n, n).
    """
    spline = SplineSpec(*spline)
    info = InformationSpec(*info)
    state = StateSpec(*state)
    n_ctrl = ctrl.shape[0]
    n_steps = info.n_steps
    n = Y_start.shape[0]
    h = (1.0 - s_t) / n_steps
    hh = 0.5 * h
    h6 = h / 6.0
    h3 = h / 3.0
    n_nodes = 2 * n_steps + 1
    # the stage states share the tables' block; their Z are recomputed in the backward sweep
    span, B, par, dpar, CP, CL, pairs, LP, stages = state_tables(
        ctrl, spline, s_t, info, state, n, 4 * n_steps * n * 3)
    Us = stages.reshape((n_steps, 4, n, 3))

    # forward sweep over the pose columns; the landmark block gathers the rank-two updates
    Z = np.empty((3, n))
    Y = np.empty((n, 3))
    YL = np.empty((n - 3, n - 3))
    for a in range(n):
        for j in range(3):
            Y[a, j] = 0.5 * (Y_start[a, j] + Y_start[j, a])
    for a in range(3, n):
        for b in range(3, n):
            YL[a - 3, b - 3] = 0.5 * (Y_start[a, b] + Y_start[b, a])
    node_weight = np.zeros(n_nodes)  # the RK4 weight of each node's c I in Y(1)
    K = np.zeros((n, 3))
    acc = np.empty((n, 3))
    for k in range(n_steps):
        acc[:, :] = 0.0
        for st in range(4):
            c = 0.0 if st == 0 else (h if st == 3 else hh)
            U = Us[k, st]
            for a in range(n):
                for j in range(3):
                    U[a, j] = Y[a, j] + c * K[a, j]
            i = 2 * k + (st + 1) // 2
            _slope(U, par, CP, i, Z, K)
            wk = 1.0 if st == 0 or st == 3 else 2.0
            node_weight[i] += h6 * wk
            for a in range(n):
                for j in range(3):
                    acc[a, j] += wk * K[a, j]
            f = h6 * wk
            for a in range(3, n):  # landmark block: -(p z^T + q y3^T), upper triangle
                pa = f * Z[1, a]
                qa = f * Z[2, a]
                for b in range(a, n):
                    YL[a - 3, b - 3] -= pa * Z[0, b] + qa * U[b, 2]
        for a in range(n):
            for j in range(3):
                Y[a, j] = Y[a, j] + h6 * acc[a, j]
        K[:, :] = 0.0
    for a in range(n - 3):
        for b in range(a + 1, n - 3):
            YL[b, a] = YL[a, b]
    landmark_sum(YL, node_weight, CL, pairs)  # + sum_i w_i c I_i

    M = assemble(Y, YL) + 0.5 * (Y_add + Y_add.T)
    value, Lfull = marginal_cotangent(M, state.block, info.mu)

    # backward sweep: Lambda's pose columns L move, its landmark block LL does not
    L = np.ascontiguousarray(Lfull[:, :3])
    LL = np.ascontiguousarray(Lfull[3:, 3:])
    bar = np.zeros((n_nodes, 4))
    weight = np.zeros(n_nodes)
    A = np.zeros((n, 3))
    Lm = np.empty((n, 3))
    tot = np.empty((n, 3))
    Pv = np.empty(n)
    Rv = np.empty(n)
    for k in range(n_steps - 1, -1, -1):
        tot[:, :] = 0.0
        A[:, :] = 0.0
        for st in range(3, -1, -1):
            w = h6 if st == 0 or st == 3 else h3
            c = 0.0 if st == 3 else (h if st == 2 else hh)
            i = 2 * k + (st + 1) // 2
            for a in range(n):
                for j in range(3):
                    v = w * L[a, j] + c * A[a, j]
                    Lm[a, j] = v
                    LP[i, a, j] += v
            weight[i] += w
            U = Us[k, st]
            _stage_z(U, par, i, Z)
            g2, g3 = _vjp(U, Z, Lm, w, LL, par, i, A, Pv, Rv)
            bar[i, 2] += g2
            bar[i, 3] += g3
            for a in range(n):
                for j in range(3):
                    tot[a, j] += A[a, j]
        for a in range(n):
            for j in range(3):
                L[a, j] += tot[a, j]
    state_cotangents(LP, weight, LL, pairs, ctrl, span, B, par, dpar, CP, CL, info,
                     state.slots, bar)
    return value, project(span, B, bar, n_ctrl), M

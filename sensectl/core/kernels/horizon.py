"""The planning horizon [s_t, 1] as the RK4 schemes see it: samples and per-node coefficients.

Both information kernels (:mod:`.riccati`, :mod:`.gramian`) integrate in s on ``n_steps``
uniform RK4 steps; their right-hand sides are evaluated at the nodes s_i = s_t + (h/2) i,
i = 0 .. 2 n_steps (step starts, midpoints, ends). Everything there that does not depend on the
integrated matrix is computed once per cost evaluation by :func:`horizon_nodes`: the path sample,
the measurement information and the actuation-noise term. Reference:
``information.path_samples``, ``information.measurement_information`` and
``information.noise_term``.

Per-node table ``par`` (n_nodes, N_PAR): with n = |gamma'|, c = n / v, D = 1 g^T - markers and
w = D^T R^{-1} 1 (R^{-1} symmetric), the 2 x 2 block of c H^T R^{-1} H = 4 c D^T R^{-1} D
(CI00, CI01, CI11), 8 c w (CW0, CW1: the derivative of that block along g), the rank-2 noise term
Q_s = alpha g' g'^T + beta (g' e3^T + e3 g'^T) + gamma e3 e3^T with alpha = W11 / (n v),
beta = W12 / v, gamma = W22 n / v (ALPHA, BETA, GAMMA), x', y' (DX, DY) and 1/n^2 (INV_N2).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit
from sensectl.core.kernels.specs import InformationSpec, SplineSpec
from sensectl.core.kernels.spline import sample_basis

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# columns of the per-node table
DX, DY, CI00, CI01, CI11, ALPHA, BETA, GAMMA, CW0, CW1, INV_N2 = range(11)
N_PAR = 11


@jit
def horizon_nodes(
    ctrl: FloatArray, spline: SplineSpec, s_t: float, n_steps: int, info: InformationSpec
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Samples and right-hand-side coefficients at the 2 n_steps + 1 RK4 nodes over [s_t, 1].

    Returns span (n_nodes,) and B (n_nodes, 2, degree+1) of :func:`.spline.sample_basis` (for
    the projection of the gradient on the control points) and the table ``par`` (n_nodes,
    N_PAR) of the module docstring.
    """
    half_h = 0.5 * ((1.0 - s_t) / n_steps)
    n_nodes = 2 * n_steps + 1
    s = np.empty(n_nodes)
    for i in range(n_nodes):
        s[i] = s_t + half_h * i
    span = np.empty(n_nodes, np.int64)
    B = np.empty((n_nodes, 2, spline.degree + 1))
    sample_basis(spline.knots, spline.degree, s, span, B)
    par = np.empty((n_nodes, N_PAR))
    markers = info.markers
    R_inv = info.R_inv
    m = markers.shape[0]
    n_basis = B.shape[2]
    inv_v = 1.0 / info.speed
    w00 = info.W[0, 0] * inv_v
    w01 = info.W[0, 1] * inv_v
    w11 = info.W[1, 1] * inv_v
    for i in range(n_nodes):
        gx = 0.0
        gy = 0.0
        dx = 0.0
        dy = 0.0
        base = span[i] - (n_basis - 1)
        for j in range(n_basis):
            b0 = B[i, 0, j]
            b1 = B[i, 1, j]
            idx = base + j
            gx += b0 * ctrl[idx, 0]
            gy += b0 * ctrl[idx, 1]
            dx += b1 * ctrl[idx, 0]
            dy += b1 * ctrl[idx, 1]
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
        par[i, DX] = dx
        par[i, DY] = dy
        par[i, CI00] = 4.0 * cv * i00
        par[i, CI01] = 4.0 * cv * i01
        par[i, CI11] = 4.0 * cv * i11
        par[i, ALPHA] = w00 * inv_n
        par[i, BETA] = w01
        par[i, GAMMA] = w11 * n
        par[i, CW0] = 8.0 * cv * v0
        par[i, CW1] = 8.0 * cv * v1
        par[i, INV_N2] = inv_n * inv_n
    return span, B, par

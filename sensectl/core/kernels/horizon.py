"""The planning horizon [s_t, 1] as the RK4 schemes see it: samples and per-node coefficients.

Both information kernels (:mod:`.riccati`, :mod:`.gramian`) integrate in s on ``n_steps``
uniform RK4 steps; their right-hand sides are evaluated at the nodes s_i = s_t + (h/2) i,
i = 0 .. 2 n_steps (step starts, midpoints, ends). Everything there that does not depend on the
integrated matrix is computed once per cost evaluation by :func:`horizon_nodes`: the path sample,
the measurement information and the actuation-noise term. Reference:
``information.path_samples``, ``information.measurement_information`` and
``information.noise_term``.

Per-node table ``par`` (n_nodes, N_PAR): with n = |gamma'| and c = n / v, x' and y' (DX, DY),
the rank-2 noise term Q_s = alpha g' g'^T + beta (g' e3^T + e3 g'^T) + gamma e3 e3^T with
alpha = W11 / (n v), beta = W12 / v, gamma = W22 n / v (ALPHA, BETA, GAMMA), 1/n^2 (INV_N2),
then the six unique entries (00, 01, 02, 11, 12, 22) of c I, I = H^T R^-1 H the measurement
information of the markers' models at the pose (gamma, atan2(y', x')) (CI), and of c dI/dx,
c dI/dy and c dI/dtheta (CDX, CDY, CDT; :func:`sensectl.core.sensors.information`). Where a
marker's measurement is singular (a path through a marker it ranges) the node's I is NaN.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit
from sensectl.core.kernels.specs import InformationSpec, SplineSpec
from sensectl.core.kernels.spline import sample_basis
from sensectl.core.sensors import information

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# columns of the per-node table: scalars, then blocks of six unique symmetric entries
DX, DY, ALPHA, BETA, GAMMA, INV_N2 = range(6)
CI, CDX, CDY, CDT = 6, 12, 18, 24
N_PAR = 30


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
    m = markers.shape[0]
    n_basis = B.shape[2]
    inv_v = 1.0 / info.speed
    w00 = info.W[0, 0] * inv_v
    w01 = info.W[0, 1] * inv_v
    w11 = info.W[1, 1] * inv_v
    Hs = np.empty((m, 3))
    dHs = np.empty((m, 3, 3))
    block = np.empty((4, 6))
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
        if not information(gx, gy, math.atan2(dy, dx), markers, info.models, info.R_inv, Hs,
                           dHs, block):
            for k in range(4):
                for e in range(6):
                    block[k, e] = np.nan
        par[i, DX] = dx
        par[i, DY] = dy
        par[i, ALPHA] = w00 * inv_n
        par[i, BETA] = w01
        par[i, GAMMA] = w11 * n
        par[i, INV_N2] = inv_n * inv_n
        for e in range(6):
            par[i, CI + e] = cv * block[0, e]
            par[i, CDX + e] = cv * block[1, e]
            par[i, CDY + e] = cv * block[2, e]
            par[i, CDT + e] = cv * block[3, e]
    return span, B, par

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
information of the markers' models at the pose (gamma, atan2(y', x')) (CI); and a second
table ``dpar`` with those of c dI/dx, c dI/dy and c dI/dtheta (CDX, CDY, CDT;
:func:`sensectl.core.sensors.information`), which the adjoints read once per node (their
terms are linear in the cotangent, summed per node during the backward sweep), so that the
sweeps stream a table of 12 columns instead of 30 (measured: 2x faster). Where a
marker's measurement is singular (a path through a marker it ranges) the node's I is NaN.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit, jit_inline
from sensectl.core.kernels.specs import InformationSpec, SplineSpec
from sensectl.core.kernels.spline import sample_basis
from sensectl.core.sensors import (
    DIAGONAL,
    DIAGONAL_POSITION,
    PAIRS,
    depends_on_heading,
    information,
)
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]

# columns of the per-node tables: ``par`` (what the sweeps read) holds scalars and c I, ``dpar``
# (read once per node after the backward sweep) c dI/dx, c dI/dy, c dI/dtheta; each block the
# six unique entries (00, 01, 02, 11, 12, 22) of a symmetric matrix
DX, DY, ALPHA, BETA, GAMMA, INV_N2 = range(6)
CI = 6
N_PAR = 12
CDX, CDY, CDT = 0, 6, 12
N_DPAR = 18


@jit
def horizon_nodes(
    ctrl: FloatArray, spline: SplineSpec, s_t: float, n_steps: int, info: InformationSpec
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """Samples and right-hand-side coefficients at the 2 n_steps + 1 RK4 nodes over [s_t, 1].

    Returns span (n_nodes,) and B (n_nodes, 2, degree+1) of :func:`.spline.sample_basis` (for
    the projection of the gradient on the control points) and the tables ``par`` (n_nodes,
    N_PAR) and ``dpar`` (n_nodes, N_DPAR) of the module docstring.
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
    dpar = np.empty((n_nodes, N_DPAR))
    m = info.markers.shape[0]
    heading = False  # whether any marker's measurement depends on theta (atan2 only then)
    diagonal = True
    for a in range(m):
        if depends_on_heading(info.models[a]):
            heading = True
        if info.growth[a, 1] != 0.0:
            diagonal = False  # noise that grows: the rows are whitened, in the pairs' assembly
        for b in range(m):
            if a != b and info.R_inv[a, b] != 0.0:
                diagonal = False
    # the assembly of I chosen once, each variant compiled with a constant (see information)
    if not diagonal:
        _table(ctrl, span, B, info, PAIRS, heading, par, dpar)
    elif heading:
        _table(ctrl, span, B, info, DIAGONAL, heading, par, dpar)
    else:
        _table(ctrl, span, B, info, DIAGONAL_POSITION, heading, par, dpar)
    return span, B, par, dpar


@jit_inline
def sym_inner(
    l00: float, l01: float, l02: float, l11: float, l12: float, l22: float,
    table: FloatArray, i: int, col: int,
) -> float:
    """<L, S> for symmetric L (six unique entries) and the S stored at table[i, col : col + 6]."""
    value: float = (l00 * table[i, col] + l11 * table[i, col + 3] + l22 * table[i, col + 5]
                    + 2.0 * (l01 * table[i, col + 1] + l02 * table[i, col + 2]
                             + l12 * table[i, col + 4]))
    return value


@jit
def information_cotangents(
    Lsum: FloatArray, par: FloatArray, dpar: FloatArray, bar: FloatArray
) -> None:
    """Add to bar (n_nodes, 4) = dJ/d(x, y, x', y') the measurement information's part.

    ``Lsum`` (n_nodes, 6) holds per node the sum of the weighted cotangents of every stage term
    <Lambda, c I> evaluated there; the derivative of <Lambda, c I(x, y, theta)> is
    <Lambda, c dI/dx>, <Lambda, c dI/dy> along the position, <Lambda, c dI/dtheta> along
    theta = atan2(y', x') and <Lambda, c I> g' / n^2 along g' through c = n / v.
    """
    for i in range(Lsum.shape[0]):
        l00 = Lsum[i, 0]
        l01 = Lsum[i, 1]
        l02 = Lsum[i, 2]
        l11 = Lsum[i, 3]
        l12 = Lsum[i, 4]
        l22 = Lsum[i, 5]
        t = sym_inner(l00, l01, l02, l11, l12, l22, par, i, CI)
        gt = sym_inner(l00, l01, l02, l11, l12, l22, dpar, i, CDT)
        dx = par[i, DX]
        dy = par[i, DY]
        inv_n2 = par[i, INV_N2]
        bar[i, 0] += sym_inner(l00, l01, l02, l11, l12, l22, dpar, i, CDX)
        bar[i, 1] += sym_inner(l00, l01, l02, l11, l12, l22, dpar, i, CDY)
        bar[i, 2] += (t * dx - gt * dy) * inv_n2
        bar[i, 3] += (t * dy + gt * dx) * inv_n2


@jit_inline
def _table(
    ctrl: FloatArray, span: IntArray, B: FloatArray, info: InformationSpec, variant: int,
    heading: bool, par: FloatArray, dpar: FloatArray,
) -> None:
    """Fill ``par`` and ``dpar`` (module docstring) at every node with the assembly
    ``variant``."""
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
    for i in range(span.shape[0]):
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
        theta = math.atan2(dy, dx) if heading else 0.0
        ok = information(gx, gy, theta, markers, info.models, info.R_inv, variant, Hs, dHs,
                         block, info.growth)
        scale = cv if ok else np.nan  # a singular measurement: the node's I is NaN
        par[i, DX] = dx
        par[i, DY] = dy
        par[i, ALPHA] = w00 * inv_n
        par[i, BETA] = w01
        par[i, GAMMA] = w11 * n
        par[i, INV_N2] = inv_n * inv_n
        for e in range(6):
            par[i, CI + e] = scale * block[0, e]
            dpar[i, CDX + e] = scale * block[1, e]
            dpar[i, CDY + e] = scale * block[2, e]
            dpar[i, CDT + e] = scale * block[3, e]

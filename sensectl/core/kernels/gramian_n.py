"""OG over the augmented state (any n): the observability Gramian (eqs. 3-4) in s by fixed-step
RK4 and its discrete adjoint, compiled; the criterion on a block's marginal information.

As in :mod:`.gramian`, the sensitivity matrix is S = I + e e_3^T with e = (a, b, 0, ..): the
landmarks are static, so their rows of A_s are zero and only S[0, 2] = a, S[1, 2] = b move
(a' = -y', b' = x'). With u = c I e, the Gramian's slope c S^T I S = c I + u e_3^T + e_3 u^T +
(e . u) e_3 e_3^T differs from c I in the pose row and column only: the landmark block of G is
the RK4-weighted sum of the nodes' c I. In the backward sweep <Lambda, c S^T I S> =
<Omega, c I> with Omega = S Lambda S^T (whose landmark block is Lambda's) and d/d(a, b) =
2 (c I e_k) . (S Lambda e_3). Storage as in :mod:`.state`. Reference:
``information.observability_gramian`` with ``PathModel.slots``,
``information.marginal_gradient``, ``information.schatten_gradient``.
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit, jit_inline
from sensectl.core.kernels.horizon import DX, DY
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
def _add_slope(G: FloatArray, wt: float, sa: float, sb: float, CP: FloatArray, i: int,
               node_weight: FloatArray) -> None:
    """G += wt c S^T I S at S = I + (a, b, 0, ..) e_3^T (module docstring), node i, over the
    pose columns G (n, 3); the landmark block's share is wt, added to node_weight[i]."""
    n = G.shape[0]
    u0 = sa * CP[i, 0, 0] + sb * CP[i, 0, 1]
    u1 = sa * CP[i, 1, 0] + sb * CP[i, 1, 1]
    for a in range(n):
        u = sa * CP[i, a, 0] + sb * CP[i, a, 1]
        G[a, 0] += wt * CP[i, a, 0]
        G[a, 1] += wt * CP[i, a, 1]
        G[a, 2] += wt * (CP[i, a, 2] + u)
        if a < 3:
            G[2, a] += wt * u
    G[2, 2] += wt * (sa * u0 + sb * u1)
    node_weight[i] += wt


@jit_inline
def _vjp(sa: float, sb: float, wt: float, L: FloatArray, CP: FloatArray, i: int,
         OP: FloatArray, weight: FloatArray) -> tuple[float, float]:
    """Reverse mode of the stage term wt <Lambda, c S^T I S>, Lambda given by its pose columns L
    (n, 3): adds wt Omega's pose columns to OP[i] (its landmark block is Lambda's: wt goes to
    weight[i]) and returns d/d(a, b) (module docstring)."""
    n = L.shape[0]
    l22 = L[2, 2]
    ga = 0.0
    gb = 0.0
    l20 = L[2, 0]
    l21 = L[2, 1]
    for a in range(n):
        o = L[a, 2] + (sa * l22 if a == 0 else (sb * l22 if a == 1 else 0.0))  # S Lambda e3
        ga += CP[i, a, 0] * o
        gb += CP[i, a, 1] * o
        ea = sa if a == 0 else (sb if a == 1 else 0.0)
        # Omega = L + e L[2, :] + L[:, 2] e^T + l22 e e^T, columns 0..2
        OP[i, a, 0] += wt * (L[a, 0] + ea * l20 + L[a, 2] * sa + l22 * ea * sa)
        OP[i, a, 1] += wt * (L[a, 1] + ea * l21 + L[a, 2] * sb + l22 * ea * sb)
        OP[i, a, 2] += wt * (L[a, 2] + ea * l22)
    weight[i] += wt
    return wt * 2.0 * ga, wt * 2.0 * gb


@jit
def og_cost_grad_n(
    ctrl: FloatArray,
    spline: SplineArg,
    s_t: float,
    Y_add: FloatArray,
    info: InformationArg,
    state: StateArg,
) -> tuple[float, FloatArray, FloatArray]:
    """OG cost J = ||S||_mu of the marginal information S of ``state.block`` in
    M = Y_add + G_o(s_t, 1) (eqs. 3, 4, 9, W = R^-1, over the augmented state) and its exact
    gradient. As :func:`.gramian.og_cost_grad` with Y_add (n, n); returns the value, the
    gradient (2N,) and M (n, n)."""
    spline = SplineSpec(*spline)
    info = InformationSpec(*info)
    state = StateSpec(*state)
    n_ctrl = ctrl.shape[0]
    n = Y_add.shape[0]
    n_steps = info.n_steps
    h = (1.0 - s_t) / n_steps
    hh = 0.5 * h
    h6 = h / 6.0
    h3 = h / 3.0
    n_nodes = 2 * n_steps + 1
    span, B, par, dpar, CP, CL, pairs, OP, _ = state_tables(ctrl, spline, s_t, info, state, n,
                                                           0)

    ab = np.empty((n_steps, 2))
    sa = 0.0
    sb = 0.0
    G = np.zeros((n, 3))
    node_weight = np.zeros(n_nodes)
    for k in range(n_steps):
        i0 = 2 * k
        ab[k, 0] = sa
        ab[k, 1] = sb
        dx0 = par[i0, DX]
        dy0 = par[i0, DY]
        dxm = par[i0 + 1, DX]
        dym = par[i0 + 1, DY]
        dx1 = par[i0 + 2, DX]
        dy1 = par[i0 + 2, DY]
        _add_slope(G, h6, sa, sb, CP, i0, node_weight)
        _add_slope(G, h3, sa - hh * dy0, sb + hh * dx0, CP, i0 + 1, node_weight)
        _add_slope(G, h3, sa - hh * dym, sb + hh * dxm, CP, i0 + 1, node_weight)
        _add_slope(G, h6, sa - h * dym, sb + h * dxm, CP, i0 + 2, node_weight)
        sa = sa + h6 * (-dy0 - 2.0 * dym - 2.0 * dym - dy1)
        sb = sb + h6 * (dx0 + 2.0 * dxm + 2.0 * dxm + dx1)
    GL = np.zeros((n - 3, n - 3))
    landmark_sum(GL, node_weight, CL, pairs)

    M = assemble(G, GL) + 0.5 * (Y_add + Y_add.T)
    value, Lfull = marginal_cotangent(M, state.block, info.mu)
    L = np.ascontiguousarray(Lfull[:, :3])
    LL = np.ascontiguousarray(Lfull[3:, 3:])

    bar = np.zeros((n_nodes, 4))
    weight = np.zeros(n_nodes)
    abar = 0.0
    bbar = 0.0
    for k in range(n_steps - 1, -1, -1):
        i0 = 2 * k
        sa = ab[k, 0]
        sb = ab[k, 1]
        dx0 = par[i0, DX]
        dy0 = par[i0, DY]
        dxm = par[i0 + 1, DX]
        dym = par[i0 + 1, DY]
        ga1, gb1 = _vjp(sa, sb, h6, L, CP, i0, OP, weight)
        ga2, gb2 = _vjp(sa - hh * dy0, sb + hh * dx0, h3, L, CP, i0 + 1, OP, weight)
        ga3, gb3 = _vjp(sa - hh * dym, sb + hh * dxm, h3, L, CP, i0 + 1, OP, weight)
        ga4, gb4 = _vjp(sa - h * dym, sb + h * dxm, h6, L, CP, i0 + 2, OP, weight)
        bar[i0, 2] += hh * gb2 + h6 * bbar
        bar[i0, 3] -= hh * ga2 + h6 * abar
        bar[i0 + 1, 2] += hh * gb3 + h * gb4 + 4.0 * h6 * bbar
        bar[i0 + 1, 3] -= hh * ga3 + h * ga4 + 4.0 * h6 * abar
        bar[i0 + 2, 2] += h6 * bbar
        bar[i0 + 2, 3] -= h6 * abar
        abar += ga1 + ga2 + ga3 + ga4
        bbar += gb1 + gb2 + gb3 + gb4
    state_cotangents(OP, weight, LL, pairs, ctrl, span, B, par, dpar, CP, CL, info,
                     state.slots, bar)
    return value, project(span, B, bar, n_ctrl), M

"""OG: the observability Gramian (eqs. 3-4) in s by fixed-step RK4 and its discrete adjoint.

Reference: ``information.observability_gramian`` (forward sensitivities) and
``information.schatten_gradient``; the tests compare. The Gramian's sensitivity matrix is
S = [[1, 0, a], [0, 1, b], [0, 0, 1]] (only a and b move), so the forward sweep keeps two numbers
of S and six of G per step, and the backward sweep carries dJ/d(a, b) (see :mod:`.riccati` for
the scheme).
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit, jit_inline
from sensectl.core.kernels.horizon import CI, DX, DY, horizon_nodes, information_cotangents
from sensectl.core.kernels.schatten import plus_symmetric, schatten_cotangent
from sensectl.core.kernels.specs import InformationArg, InformationSpec, SplineArg, SplineSpec
from sensectl.core.kernels.spline import project
from sensectl.core.types import FloatArray


@jit_inline
def _sym(par: FloatArray, i: int, col: int) -> tuple[float, float, float, float, float, float]:
    """The six unique entries (00, 01, 02, 11, 12, 22) stored at par[i, col : col + 6]."""
    return (par[i, col], par[i, col + 1], par[i, col + 2], par[i, col + 3], par[i, col + 4],
            par[i, col + 5])


@jit_inline
def _gramian_f(
    sa: float, sb: float, par: FloatArray, i: int
) -> tuple[float, float, float, float, float, float]:
    """dG/ds = c S^T I S at S = [[1, 0, a], [0, 1, b], [0, 0, 1]] (eq. 3), six unique entries.

    With e = (a, b) and the blocks of c I (I = H^T R^-1 H): S^T I S = [[I_pp, I_pp e + I_pt],
    [., e^T I_pp e + 2 e^T I_pt + I_tt]].
    """
    c00, c01, c02, c11, c12, c22 = _sym(par, i, CI)
    v0 = c00 * sa + c01 * sb + c02
    v1 = c01 * sa + c11 * sb + c12
    return c00, c01, v0, c11, v1, sa * v0 + sb * v1 + (sa * c02 + sb * c12) + c22


@jit_inline
def _gramian_vjp(
    sa: float, sb: float, wt: float, L: FloatArray, par: FloatArray, i: int, Osum: FloatArray
) -> tuple[float, float]:
    """Reverse mode of one stage term wt <Lambda, c S^T I S> (eq. 3).

    With Omega = S Lambda S^T: <Lambda, S^T (c I) S> = <Omega, c I>. Adds wt Omega to
    Osum[i] (its derivatives along the path sample are linear in Omega, taken once per node by
    :func:`.horizon.information_cotangents`) and returns d/d(a, b).
    """
    l00 = L[0, 0]
    l01 = L[0, 1]
    l02 = L[0, 2]
    l11 = L[1, 1]
    l12 = L[1, 2]
    l22 = L[2, 2]
    o02 = l02 + sa * l22
    o12 = l12 + sb * l22
    Osum[i, 0] += wt * (l00 + 2.0 * sa * l02 + sa * sa * l22)
    Osum[i, 1] += wt * (l01 + sa * l12 + sb * l02 + sa * sb * l22)
    Osum[i, 2] += wt * o02
    Osum[i, 3] += wt * (l11 + 2.0 * sb * l12 + sb * sb * l22)
    Osum[i, 4] += wt * o12
    Osum[i, 5] += wt * l22
    # d<Omega, c I>/d(a, b) = 2 (c I e_k)^T S Lambda e3 with S Lambda e3 = (o02, o12, l22)
    c00, c01, c02, c11, c12, _ = _sym(par, i, CI)
    return (wt * 2.0 * (c00 * o02 + c01 * o12 + c02 * l22),
            wt * 2.0 * (c01 * o02 + c11 * o12 + c12 * l22))


@jit
def og_cost_grad(
    ctrl: FloatArray,
    spline: SplineArg,
    s_t: float,
    Y_add: FloatArray,
    info: InformationArg,
) -> tuple[float, FloatArray, FloatArray]:
    """OG cost J = ||Y_add + G_o(s_t, 1)||_mu (eqs. 3, 4, 9, W = R^-1) and its exact gradient.

    dS/ds = A_s S, S(s_t) = I and dG/ds = c S^T H^T R^-1 H S by classical RK4 on
    ``info.n_steps`` uniform steps over [s_t, 1]; the gradient is the exact derivative of that
    discrete solution (discrete adjoint). Only S[0, 2] = a and S[1, 2] = b move (a' = -y',
    b' = x'). ``info.W`` is not used (the Gramian has no process noise). Reference:
    ``information.observability_gramian`` + ``information.schatten_gradient``.

    Parameters
    ----------
    ctrl : (N, 2) control points. spline, info : the specs (or their plain tuples, see
    :mod:`.specs`). Y_add : (3, 3) symmetric.

    Returns
    -------
    value : float
    grad : ndarray, shape (2N,), dJ/dp for p = (x_1 .. x_N, y_1 .. y_N)
    matrix : ndarray, shape (3, 3), Y_add + G_o(s_t, 1)
    """
    spline = SplineSpec(*spline)
    info = InformationSpec(*info)
    n_ctrl = ctrl.shape[0]
    n_steps = info.n_steps
    h = (1.0 - s_t) / n_steps
    hh = 0.5 * h
    h6 = h / 6.0
    h3 = h / 3.0
    n_nodes = 2 * n_steps + 1
    span, B, par, dpar = horizon_nodes(ctrl, spline, s_t, n_steps, info)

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
        dx0 = par[i0, DX]
        dy0 = par[i0, DY]
        dxm = par[i0 + 1, DX]
        dym = par[i0 + 1, DY]
        dx1 = par[i0 + 2, DX]
        dy1 = par[i0 + 2, DY]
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

    M = plus_symmetric(g00, g01, g02, g11, g12, g22, Y_add)
    value, Lm = schatten_cotangent(M, info.mu)

    # backward sweep: (abar, bbar) = dJ/d(a_{k+1}, b_{k+1})
    bar = np.zeros((n_nodes, 4))
    Osum = np.zeros((n_nodes, 6))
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
        ga1, gb1 = _gramian_vjp(sa, sb, h6, Lm, par, i0, Osum)
        ga2, gb2 = _gramian_vjp(sa - hh * dy0, sb + hh * dx0, h3, Lm, par, i0 + 1, Osum)
        ga3, gb3 = _gramian_vjp(sa - hh * dym, sb + hh * dxm, h3, Lm, par, i0 + 1, Osum)
        ga4, gb4 = _gramian_vjp(sa - h * dym, sb + h * dxm, h6, Lm, par, i0 + 2, Osum)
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
    information_cotangents(Osum, par, dpar, bar)
    return value, project(span, B, bar, n_ctrl), M

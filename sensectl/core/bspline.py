"""Clamped uniform B-splines on s in [0, 1]: the flat-output path gamma(x_c, s) of eq. (10).

The path is linear in its control points, gamma(s) = B_s(s) x_c, so every Jacobian with respect
to the control points is a row of basis values. Two evaluators are provided: :func:`basis_matrix`
(scipy, the reference the tests trust) and :func:`basis_derivatives` (Cox-de Boor with
derivatives, "The NURBS Book" A2.2/A2.3, compiled with numba for the planner's hot path).
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit
from sensectl.core.types import FloatArray


def clamped_uniform_knots(n_ctrl: int, degree: int) -> FloatArray:
    """Knot vector with ``degree + 1`` repeated end knots and uniform interior knots.

    Returns
    -------
    ndarray, shape (n_ctrl + degree + 1,)
    """
    if n_ctrl < degree + 1:
        raise ValueError(f"need at least degree + 1 = {degree + 1} control points, got {n_ctrl}")
    interior = np.linspace(0.0, 1.0, n_ctrl - degree + 1)[1:-1]
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def greville(knots: FloatArray, degree: int) -> FloatArray:
    """Greville abscissae xi_j = mean(t_{j+1} .. t_{j+degree}), shape (N,).

    Control points placed at ``a + (b - a) * xi`` reproduce the straight line
    ``gamma(s) = a + (b - a) s`` exactly (linear precision).
    """
    n_ctrl = len(knots) - degree - 1
    return np.array([knots[j + 1 : j + degree + 1].mean() for j in range(n_ctrl)], dtype=np.float64)


def basis_matrix(knots: FloatArray, degree: int, s: FloatArray, nu: int = 0) -> FloatArray:
    """Reference basis: ``d^nu B_j / ds^nu`` at every ``s`` (scipy), shape (len(s), N)."""
    from scipy.interpolate import BSpline  # imported here: 0.4 s that a run never needs

    n_ctrl = len(knots) - degree - 1
    spline = BSpline(knots, np.eye(n_ctrl), degree, extrapolate=False)
    s = np.clip(np.asarray(s, dtype=float), knots[0], knots[-1])
    out = spline(s, nu=nu)
    return np.asarray(np.nan_to_num(np.asarray(out, dtype=np.float64)), dtype=np.float64)


@jit
def find_span(knots: FloatArray, degree: int, s: float) -> int:
    """Index i with knots[i] <= s < knots[i+1] (the last non-empty span at s = end)."""
    n = len(knots) - degree - 2  # index of the last control point
    if s >= knots[n + 1]:
        return n
    if s <= knots[degree]:
        return degree
    lo = degree
    hi = n + 1
    mid = (lo + hi) // 2
    while s < knots[mid] or s >= knots[mid + 1]:
        if s < knots[mid]:
            hi = mid
        else:
            lo = mid
        mid = (lo + hi) // 2
    return mid


@jit
def basis_derivatives(
    knots: FloatArray, degree: int, s: float, n_der: int
) -> tuple[int, FloatArray]:
    """Non-zero basis functions and their s-derivatives at ``s`` (NURBS Book A2.3).

    Returns
    -------
    span : int
        The non-zero functions are B_{span-degree} .. B_{span}.
    ders : ndarray, shape (n_der + 1, degree + 1)
        ``ders[k, j]`` = d^k B_{span-degree+j} / ds^k at ``s``.
    """
    p = degree
    span = find_span(knots, p, s)
    ndu = np.zeros((p + 1, p + 1))
    left = np.zeros(p + 1)
    right = np.zeros(p + 1)
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = s - knots[span + 1 - j]
        right[j] = knots[span + j] - s
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    ders = np.zeros((n_der + 1, p + 1))
    for j in range(p + 1):
        ders[0, j] = ndu[j, p]
    a = np.zeros((2, p + 1))
    for r in range(p + 1):
        s1 = 0
        s2 = 1
        a[0, 0] = 1.0
        for k in range(1, n_der + 1):
            d = 0.0
            rk = r - k
            pk = p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    fac = float(p)
    for k in range(1, n_der + 1):
        for j in range(p + 1):
            ders[k, j] *= fac
        fac *= p - k
    return span, ders


@jit
def dense_basis(knots: FloatArray, degree: int, s: FloatArray, n_der: int) -> FloatArray:
    """Dense basis and derivatives at many points, shape (n_der + 1, len(s), N).

    Derivatives above the degree are zero.
    """
    n_ctrl = len(knots) - degree - 1
    out = np.zeros((n_der + 1, len(s), n_ctrl))
    nd = min(n_der, degree)
    for i in range(len(s)):
        span, ders = basis_derivatives(knots, degree, s[i], nd)
        for k in range(nd + 1):
            for j in range(degree + 1):
                out[k, i, span - degree + j] = ders[k, j]
    return out


def evaluate(
    ctrl: FloatArray, knots: FloatArray, degree: int, s: FloatArray, nu: int = 0
) -> FloatArray:
    """Path points (or s-derivatives) gamma^(nu)(s) = B_s^(nu)(s) x_c, shape (len(s), 2).

    ``ctrl`` has shape (N, 2): rows are control points (x_j, y_j).
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    return np.asarray(dense_basis(knots, degree, s, nu)[nu] @ ctrl, dtype=np.float64)

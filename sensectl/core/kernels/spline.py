"""B-spline samples on grids of s, compiled, and the projection of node gradients on the control
points.

Reference: :mod:`sensectl.core.bspline` (``basis_derivatives``, ``dense_basis``); the tests
compare. On each knot span every basis function is one polynomial, so the basis is evaluated
from its Taylor coefficients about the span's midpoint by Horner's rule (cheaper and as accurate
as Cox-de Boor at every sample). :func:`sample_basis` fills a table that its consumers
(:mod:`.horizon`, :func:`project`) loop over (``B.shape[2]`` = degree + 1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit, jit_inline
from sensectl.core.bspline import basis_derivatives, find_span
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]


@jit
def span_taylor(knots: FloatArray, degree: int, span: int, coef: FloatArray) -> float:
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


@jit_inline
def horner(coef: FloatArray, j: int, degree: int, t: float) -> tuple[float, float, float]:
    """(B_j, B_j', B_j'') at offset t from the span midpoint, from ``coef`` of span_taylor."""
    p0 = coef[j, degree]
    p1 = 0.0
    p2 = 0.0
    for k in range(degree - 1, -1, -1):
        p2 = p2 * t + p1
        p1 = p1 * t + p0
        p0 = p0 * t + coef[j, k]
    return p0, p1, 2.0 * p2


@jit
def sample_basis(
    knots: FloatArray, degree: int, s: FloatArray, span: IntArray, B: FloatArray
) -> None:
    """The non-zero basis functions and two derivatives at non-decreasing samples s (n,).

    Writes span (n,), as ``bspline.find_span`` places each sample, and B (n, K, degree+1) with
    ``B[i, k, j]`` = d^k B_{span[i]-degree+j} / ds^k at s[i] for k < K (K = 2 or 3). The cubic
    case is compiled with a constant degree (see :mod:`sensectl.core.kernels`, "Degree").
    """
    if degree == 3:
        _sample_basis(knots, 3, s, span, B)
    else:
        _sample_basis(knots, degree, s, span, B)


@jit_inline
def _sample_basis(
    knots: FloatArray, p: int, s: FloatArray, span: IntArray, B: FloatArray
) -> None:
    if s.shape[0] == 0:
        return
    second = B.shape[1] > 2
    n_last = knots.shape[0] - p - 2
    coef = np.empty((p + 1, p + 1))
    sp = find_span(knots, p, s[0])
    c = span_taylor(knots, p, sp, coef)
    for i in range(s.shape[0]):
        si = s[i]
        # the samples do not decrease: advance the span as find_span would place s
        if sp < n_last and si >= knots[sp + 1]:
            while sp < n_last and si >= knots[sp + 1]:
                sp += 1
            c = span_taylor(knots, p, sp, coef)
        t = si - c
        for j in range(p + 1):
            b0, b1, b2 = horner(coef, j, p, t)
            B[i, 0, j] = b0
            B[i, 1, j] = b1
            if second:
                B[i, 2, j] = b2
        span[i] = sp


@jit
def project(span: IntArray, B: FloatArray, bar: FloatArray, n_ctrl: int) -> FloatArray:
    """grad_p = sum_i B_s(s_i)^T dJ/dgamma_i + B_s'(s_i)^T dJ/dgamma'_i, shape (2N,).

    ``bar`` (n, 4) holds dJ/d(x, y, x', y') at each sample of :func:`sample_basis`;
    p = (x_1..x_N, y_1..y_N).
    """
    grad = np.zeros(2 * n_ctrl)
    degree = B.shape[2] - 1
    for i in range(span.shape[0]):
        base = span[i] - degree
        for j in range(degree + 1):
            b0 = B[i, 0, j]
            b1 = B[i, 1, j]
            grad[base + j] += b0 * bar[i, 0] + b1 * bar[i, 2]
            grad[n_ctrl + base + j] += b0 * bar[i, 1] + b1 * bar[i, 3]
    return grad

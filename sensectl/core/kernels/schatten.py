"""The information criterion of the predicted information and its cotangent, compiled.

Kiefer's phi_p family through the Schatten exponent mu of eq. (9): mu -> -inf is E-optimal
(lambda_min), mu = -1 A-optimal (||M||_-1 = 1 / tr M^-1 = 1 / tr P), mu = 0 D-optimal
(det(M)^(1/3), taken as its own case: no mu -> 0 numerics).

Reference: ``information.schatten`` and ``information.schatten_gradient``.
"""

from __future__ import annotations

import math

import numpy as np

from sensectl.core._jit import jit, jit_inline
from sensectl.core.types import FloatArray


@jit_inline
def plus_symmetric(
    m00: float, m01: float, m02: float, m11: float, m12: float, m22: float, Y_add: FloatArray
) -> FloatArray:
    """The symmetric matrix of the six unique entries m plus the symmetric part of Y_add, (3, 3)."""
    M = np.empty((3, 3))
    M[0, 0] = m00 + Y_add[0, 0]
    M[0, 1] = m01 + 0.5 * (Y_add[0, 1] + Y_add[1, 0])
    M[0, 2] = m02 + 0.5 * (Y_add[0, 2] + Y_add[2, 0])
    M[1, 1] = m11 + Y_add[1, 1]
    M[1, 2] = m12 + 0.5 * (Y_add[1, 2] + Y_add[2, 1])
    M[2, 2] = m22 + Y_add[2, 2]
    M[1, 0] = M[0, 1]
    M[2, 0] = M[0, 2]
    M[2, 1] = M[1, 2]
    return M


@jit
def schatten_cotangent(M: FloatArray, mu: float) -> tuple[float, FloatArray]:
    """The criterion ||M||_mu (eq. 9) and Lambda = d||M||_mu / dM = sum_i w_i v_i v_i^T, (3, 3).

    mu < 0: w_i = (sum_k lambda_k^mu)^(1/mu - 1) lambda_i^(mu - 1), evaluated with lambda_min
    factored out (no overflow), exactly as ``information.schatten_gradient``. mu = 0: the
    D-optimal limit det(M)^(1/3) (the geometric mean of the eigenvalues), w_i = J / (3 lambda_i).
    """
    lam, vec = np.linalg.eigh(M)
    L = np.zeros((3, 3))
    if mu == 0.0:
        value = math.exp((math.log(lam[0]) + math.log(lam[1]) + math.log(lam[2])) / 3.0)
        for i in range(3):
            w = value / (3.0 * lam[i])
            for a in range(3):
                for b in range(3):
                    L[a, b] += w * vec[a, i] * vec[b, i]
        return value, L
    lmin = lam[0]
    total = 0.0
    for i in range(3):
        total += (lam[i] / lmin) ** mu
    value = lmin * total ** (1.0 / mu)
    for i in range(3):
        w = total ** (1.0 / mu - 1.0) * (lam[i] / lmin) ** (mu - 1.0)
        for a in range(3):
            for b in range(3):
                L[a, b] += w * vec[a, i] * vec[b, i]
    return value, L

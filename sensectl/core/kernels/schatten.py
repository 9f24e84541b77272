"""The Schatten norm (eq. 9) of the predicted information and its cotangent, compiled.

Reference: ``information.schatten`` and ``information.schatten_gradient``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit, jit_inline

FloatArray = NDArray[np.float64]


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
    """||M||_mu (eq. 9) and Lambda = d||M||_mu / dM = sum_i w_i v_i v_i^T, shape (3, 3).

    w_i = (sum_k lambda_k^mu)^(1/mu - 1) lambda_i^(mu - 1), evaluated with lambda_min factored
    out (no overflow), exactly as ``information.schatten_gradient``.
    """
    lam, vec = np.linalg.eigh(M)
    lmin = lam[0]
    total = 0.0
    for i in range(3):
        total += (lam[i] / lmin) ** mu
    value = lmin * total ** (1.0 / mu)
    L = np.zeros((3, 3))
    for i in range(3):
        w = total ** (1.0 / mu - 1.0) * (lam[i] / lmin) ** (mu - 1.0)
        for a in range(3):
            for b in range(3):
                L[a, b] += w * vec[a, i] * vec[b, i]
    return value, L

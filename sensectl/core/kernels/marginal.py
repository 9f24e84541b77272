"""The criterion of a block of the state: ||S||_mu of its marginal information S and the
cotangent dJ/dM it gives the information matrix M (n, n), compiled, for any n.

S = (P_bb)^{-1} with P = M^{-1} (the Schur complement of M's other block); M itself when the
block is the whole state. With J = ||S||_mu (eq. 9) and Lambda_S = dJ/dS (:func:`schatten_n`),
dS = S E^T P dM P E S gives dJ/dM = G Lambda_S G^T with G = P E S (n, n_b), E the block's
columns of the identity. Reference: ``information.marginal_gradient`` and
``information.schatten_gradient``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]


@jit
def schatten_n(M: FloatArray, mu: float) -> tuple[float, FloatArray]:
    """||M||_mu (eq. 9) of a symmetric positive-definite M (n, n) and Lambda = d||M||_mu/dM =
    sum_i w_i v_i v_i^T (n, n): as :func:`.schatten.schatten_cotangent` for any n (mu = 0:
    det(M)^(1/n), w_i = J / (n lambda_i))."""
    n = M.shape[0]
    lam, vec = np.linalg.eigh(M)
    L = np.zeros((n, n))
    w = np.empty(n)
    if mu == 0.0:
        total = 0.0
        for i in range(n):
            total += math.log(lam[i])
        value = math.exp(total / n)
        for i in range(n):
            w[i] = value / (n * lam[i])
    else:
        lmin = lam[0]
        total = 0.0
        for i in range(n):
            total += (lam[i] / lmin) ** mu
        value = lmin * total ** (1.0 / mu)
        for i in range(n):
            w[i] = total ** (1.0 / mu - 1.0) * (lam[i] / lmin) ** (mu - 1.0)
    for i in range(n):
        for a in range(n):
            for b in range(n):
                L[a, b] += w[i] * vec[a, i] * vec[b, i]
    return value, L


@jit
def marginal_cotangent(M: FloatArray, block: IntArray, mu: float) -> tuple[float, FloatArray]:
    """J = ||S||_mu of the block's marginal information S = (P_bb)^{-1} (module docstring) and
    dJ/dM (n, n). ``block`` (n_b,) sorted and distinct; n_b = n: the whole M."""
    n = M.shape[0]
    nb = block.shape[0]
    if nb == n:
        return schatten_n(M, mu)
    P = np.linalg.inv(M)
    Pb = np.empty((nb, nb))
    for a in range(nb):
        for b in range(nb):
            Pb[a, b] = 0.5 * (P[block[a], block[b]] + P[block[b], block[a]])
    S = np.linalg.inv(Pb)
    S = 0.5 * (S + S.T)
    value, Ls = schatten_n(S, mu)
    PE = np.empty((n, nb))
    for i in range(n):
        for b in range(nb):
            PE[i, b] = P[i, block[b]]
    G = PE @ S
    return value, G @ Ls @ G.T

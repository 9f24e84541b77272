"""Squared-distance sensor to fixed markers (eq. 20, generalised to m markers).

h_i(q) = (x - m_i,x)^2 + (y - m_i,y)^2,   H_i = dh_i/dq = [2 (x - m_i,x), 2 (y - m_i,y), 0].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def measure(q: FloatArray, markers: FloatArray) -> FloatArray:
    """h(q), shape (m,) for ``markers`` of shape (m, 2)."""
    d = q[:2][None, :] - markers
    return np.asarray(np.sum(d * d, axis=1))


def jacobian_H(q: FloatArray, markers: FloatArray) -> FloatArray:
    """H(q) = dh/dq, shape (m, 3)."""
    H = np.zeros((markers.shape[0], 3))
    H[:, :2] = 2.0 * (q[:2][None, :] - markers)
    return H

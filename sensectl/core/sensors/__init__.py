"""Sensor models: how a marker is measured (h, H), one module each, registered by name.

=====================  ======================================  ==================  ===========
name                   h                                       R units             depends on
=====================  ======================================  ==================  ===========
``squared_range``      (x - m_x)^2 + (y - m_y)^2 (eq. 20)      m^4 s               position
``range``              |p - m|                                 m^2 s               position
``bearing``            atan2(m_y - y, m_x - x)                 rad^2 s             position
``relative_bearing``   atan2(m_y - y, m_x - x) - theta         rad^2 s             pose
=====================  ======================================  ==================  ===========

(:mod:`.row` says what a model module provides.) A run gives every marker a model (the codes
of :data:`NAMES`, an int array beside the marker positions). The compiled EKF step and the
information kernels call :func:`measurement_row` with a marker's code; :func:`information`
assembles, at one point of a path, the measurement information I = H^T R^-1 H (3 x 3, eq. 7)
and its derivatives dI/dq_j, whatever the models, so the kernels need no change for a new one.

The next step of the paper's future work -- markers whose positions are estimated, the state
growing to 3 + 2m -- fits the same interface with a row that also returns dh/dm_k (= -dh/dp for
every model here) and kernels over n(n+1)/2 unique entries (today six).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit_inline
from sensectl.core.sensors import bearing, range_, relative_bearing, squared_range
from sensectl.core.sensors.row import Row

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The registered models; a model's code is its index.
MODELS = (squared_range, range_, bearing, relative_bearing)
NAMES: tuple[str, ...] = tuple(m.NAME for m in MODELS)
#: Whether each code's measurement is an angle (its innovation is wrapped).
ANGLES: tuple[bool, ...] = tuple(m.ANGLE for m in MODELS)
NOISE_UNITS: dict[str, str] = {m.NAME: m.NOISE_UNITS for m in MODELS}
SQUARED_RANGE, RANGE, BEARING, RELATIVE_BEARING = range(4)


def codes(names: Sequence[str]) -> IntArray:
    """The codes of model names (one per marker), shape (m,)."""
    return np.array([NAMES.index(n) for n in names], dtype=np.int64)


@jit_inline
def measurement_row(code: int, x: float, y: float, theta: float, mx: float, my: float) -> Row:
    """The :data:`~sensectl.core.sensors.row.Row` of model ``code`` at q = (x, y, theta) for
    the marker (mx, my)."""
    if code == SQUARED_RANGE:
        return squared_range.row(x, y, theta, mx, my)
    if code == RANGE:
        return range_.row(x, y, theta, mx, my)
    if code == BEARING:
        return bearing.row(x, y, theta, mx, my)
    return relative_bearing.row(x, y, theta, mx, my)


@jit_inline
def is_angle(code: int) -> bool:
    """Whether model ``code`` measures an angle."""
    return code == BEARING or code == RELATIVE_BEARING


@jit_inline
def information(
    x: float, y: float, theta: float, markers: FloatArray, models: IntArray, R_inv: FloatArray,
    Hs: FloatArray, dHs: FloatArray, out: FloatArray,
) -> bool:
    """I = H^T R^-1 H and dI/dq_j (j = x, y, theta) at q = (x, y, theta).

    Writes ``out`` (4, 6): row 0 the six unique entries of I (00, 01, 02, 11, 12, 22), rows
    1-3 those of dI/dx, dI/dy, dI/dtheta. ``Hs`` (m, 3) and ``dHs`` (m, 3, 3) are scratch
    (the rows and their Jacobians). Returns False when a marker's measurement is singular
    there (``out`` is then zero).
    """
    m = markers.shape[0]
    for a in range(m):
        ok, _, h0, h1, h2, d00, d01, d02, d10, d11, d12, d20, d21, d22 = measurement_row(
            models[a], x, y, theta, markers[a, 0], markers[a, 1]
        )
        if not ok:
            for k in range(4):
                for e in range(6):
                    out[k, e] = 0.0
            return False
        Hs[a, 0] = h0
        Hs[a, 1] = h1
        Hs[a, 2] = h2
        dHs[a, 0, 0] = d00
        dHs[a, 0, 1] = d01
        dHs[a, 0, 2] = d02
        dHs[a, 1, 0] = d10
        dHs[a, 1, 1] = d11
        dHs[a, 1, 2] = d12
        dHs[a, 2, 0] = d20
        dHs[a, 2, 1] = d21
        dHs[a, 2, 2] = d22
    for k in range(4):
        for e in range(6):
            out[k, e] = 0.0
    for a in range(m):
        for b in range(m):
            r = R_inv[a, b]
            if r == 0.0:
                continue
            e = 0
            for i in range(3):
                for j in range(i, 3):
                    # I_ij += r H_ai H_bj (symmetrised over the pair (a, b) by the double loop)
                    out[0, e] += r * Hs[a, i] * Hs[b, j]
                    for k in range(3):
                        out[1 + k, e] += r * (dHs[a, i, k] * Hs[b, j] + Hs[a, i] * dHs[b, j, k])
                    e += 1
    return True


def reference_rows(
    q: FloatArray, markers: FloatArray, models: Sequence[int]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """numpy reference: h (m,), H (m, 3), dH/dq (m, 3, 3) with each marker's model."""
    m = markers.shape[0]
    h, H, dH = np.empty(m), np.empty((m, 3)), np.empty((m, 3, 3))
    for a, code in enumerate(models):
        ha, Ha, dHa = MODELS[int(code)].reference(np.asarray(q, float), markers[a : a + 1])
        h[a], H[a], dH[a] = ha[0], Ha[0], dHa[0]
    return h, H, dH

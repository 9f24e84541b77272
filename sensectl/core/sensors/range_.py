"""Range to a marker: h = r = |p - m| (a time-of-flight or radio ranging sensor).

Noise intensity R [m^2 s]. H = [(x - m_x)/r, (y - m_y)/r, 0] (a unit vector: the information of
one range does not grow with the distance, unlike a squared range). dH/dp = (I - u u^T) / r with
u = (p - m)/r. Singular at r = 0 (the direction is undefined): a measurement closer than
``RANGE_FLOOR`` ends the run as diverged.
"""

from __future__ import annotations

import math

import numpy as np

from sensectl.core._jit import jit_inline
from sensectl.core.sensors.row import Row
from sensectl.core.types import FloatArray

NAME = "range"
ANGLE = False
NOISE_UNITS = "m^2 s"
SINGULAR_AT_MARKER = True  # the direction (p - m)/r is undefined at r = 0
DEPENDS_ON_HEADING = False  # h depends on the position only
#: Closer than this [m] to a marker the range's Jacobian is undefined.
RANGE_FLOOR = 1e-6


@jit_inline
def row(x: float, y: float, theta: float, mx: float, my: float) -> Row:
    """See :func:`sensectl.core.sensors.squared_range.row`."""
    ex = x - mx
    ey = y - my
    r = math.sqrt(ex * ex + ey * ey)
    if not r > RANGE_FLOOR:
        return (False, r, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ux = ex / r
    uy = ey / r
    inv_r = 1.0 / r
    return (True, r, ux, uy, 0.0,
            (1.0 - ux * ux) * inv_r, -ux * uy * inv_r, 0.0,
            -ux * uy * inv_r, (1.0 - uy * uy) * inv_r, 0.0,
            0.0, 0.0, 0.0)  # fmt: skip


def reference(q: FloatArray, markers: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """numpy reference: h (m,), H (m, 3), dH/dq (m, 3, 3)."""
    d = q[:2][None, :] - markers
    r = np.hypot(d[:, 0], d[:, 1])
    u = d / r[:, None]
    H = np.zeros((markers.shape[0], 3))
    H[:, :2] = u
    dH = np.zeros((markers.shape[0], 3, 3))
    dH[:, :2, :2] = (np.eye(2)[None] - u[:, :, None] * u[:, None, :]) / r[:, None, None]
    return r, H, dH

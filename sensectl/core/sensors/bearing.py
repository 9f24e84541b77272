"""World-frame bearing of a marker: h = atan2(m_y - y, m_x - x) (an azimuth in a fixed frame,
e.g. a compass-aligned camera or a radio direction finder).

Noise intensity R [rad^2 s]; the innovation is wrapped. With (dx, dy) = (m_x - x, m_y - y) and
r^2 = dx^2 + dy^2: H = [dy / r^2, -dx / r^2, 0] (its size 1 / r: close markers carry more
information). Singular at r = 0: closer than ``RANGE_FLOOR`` ends the run as diverged.
"""

from __future__ import annotations

import math

import numpy as np

from sensectl.core._jit import jit_inline
from sensectl.core.sensors.range_ import RANGE_FLOOR
from sensectl.core.sensors.row import Row
from sensectl.core.types import FloatArray

NAME = "bearing"
ANGLE = True
NOISE_UNITS = "rad^2 s"
SINGULAR_AT_MARKER = True  # H grows as 1/r
DEPENDS_ON_HEADING = False  # the world-frame azimuth: the position only


@jit_inline
def row(x: float, y: float, theta: float, mx: float, my: float) -> Row:
    """See :func:`sensectl.core.sensors.squared_range.row`."""
    dx = mx - x
    dy = my - y
    r2 = dx * dx + dy * dy
    if not r2 > RANGE_FLOOR * RANGE_FLOOR:
        return (False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    inv_r2 = 1.0 / r2
    inv_r4 = inv_r2 * inv_r2
    # H = (dy, -dx) / r^2 with d(dx)/dx = d(dy)/dy = -1
    return (True, math.atan2(dy, dx), dy * inv_r2, -dx * inv_r2, 0.0,
            2.0 * dx * dy * inv_r4, (dy * dy - dx * dx) * inv_r4, 0.0,
            (dy * dy - dx * dx) * inv_r4, -2.0 * dx * dy * inv_r4, 0.0,
            0.0, 0.0, 0.0)  # fmt: skip


def reference(q: FloatArray, markers: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """numpy reference: h (m,), H (m, 3), dH/dq (m, 3, 3)."""
    d = markers - q[:2][None, :]
    r2 = d[:, 0] ** 2 + d[:, 1] ** 2
    H = np.zeros((markers.shape[0], 3))
    H[:, 0] = d[:, 1] / r2
    H[:, 1] = -d[:, 0] / r2
    dH = np.zeros((markers.shape[0], 3, 3))
    dH[:, 0, 0] = 2.0 * d[:, 0] * d[:, 1] / r2**2
    dH[:, 0, 1] = dH[:, 1, 0] = (d[:, 1] ** 2 - d[:, 0] ** 2) / r2**2
    dH[:, 1, 1] = -2.0 * d[:, 0] * d[:, 1] / r2**2
    return np.arctan2(d[:, 1], d[:, 0]), H, dH

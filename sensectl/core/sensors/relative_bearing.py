"""Bearing of a marker in the robot's frame: h = atan2(m_y - y, m_x - x) - theta (what a camera
or a lidar on the robot sees of a landmark).

Noise intensity R [rad^2 s]; the innovation is wrapped. H = [dy / r^2, -dx / r^2, -1]: the
measurement depends on the heading, so H^T R^-1 H is no longer confined to the position block
(the heading becomes observable from one marker). dH/dq as for the world-frame bearing (the
heading column is constant). Singular at r = 0.
"""

from __future__ import annotations

import math

import numpy as np

from sensectl.core._jit import jit_inline
from sensectl.core.angles import wrap
from sensectl.core.sensors import bearing
from sensectl.core.sensors.row import Row
from sensectl.core.types import FloatArray

NAME = "relative_bearing"
ANGLE = True
NOISE_UNITS = "rad^2 s"
SINGULAR_AT_MARKER = True  # H grows as 1/r
DEPENDS_ON_HEADING = True  # h = azimuth - theta: H_theta = -1


@jit_inline
def row(x: float, y: float, theta: float, mx: float, my: float) -> Row:
    """See :func:`sensectl.core.sensors.squared_range.row`."""
    ok, h, hx, hy, _, d00, d01, d02, d10, d11, d12, d20, d21, d22 = bearing.row(
        x, y, theta, mx, my
    )
    if not ok:
        return ok, h, hx, hy, 0.0, d00, d01, d02, d10, d11, d12, d20, d21, d22
    return ok, wrap(h - theta), hx, hy, -1.0, d00, d01, d02, d10, d11, d12, d20, d21, d22


def reference(q: FloatArray, markers: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """numpy reference: h (m,), H (m, 3), dH/dq (m, 3, 3)."""
    h, H, dH = bearing.reference(q, markers)
    H[:, 2] = -1.0
    return np.asarray(math.pi - np.mod(math.pi - (h - q[2]), 2.0 * math.pi)), H, dH

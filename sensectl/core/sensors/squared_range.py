"""The paper's sensor (eq. 20): the squared distance to a marker, h = (x - m_x)^2 + (y - m_y)^2.

Noise intensity R [m^4 s]. H = dh/dq = [2 (x - m_x), 2 (y - m_y), 0], linear in the position, so
dH/dq = [[2, 0, 0], [0, 2, 0], [0, 0, 0]]. No singularity. The information a squared range
carries grows with the distance (|H| = 2 r): under these models the informative paths leave
the markers.
"""

from __future__ import annotations

import numpy as np

from sensectl.core._jit import jit_inline
from sensectl.core.sensors.row import Row
from sensectl.core.types import FloatArray

NAME = "squared_range"
ANGLE = False  # the measurement is not an angle (its innovation is not wrapped)
NOISE_UNITS = "m^4 s"
SINGULAR_AT_MARKER = False  # h = r^2 is smooth everywhere
DEPENDS_ON_HEADING = False  # h depends on the position only (H_theta = 0)

@jit_inline
def row(x: float, y: float, theta: float, mx: float, my: float) -> Row:
    """(ok, h, H_x, H_y, H_theta, then dH/dq row by row: dH_x/d(x, y, theta), dH_y/d(...),
    dH_theta/d(...)) at q = (x, y, theta) for the marker (mx, my)."""
    ex = x - mx
    ey = y - my
    return (True, ex * ex + ey * ey, 2.0 * ex, 2.0 * ey, 0.0,
            2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0)  # fmt: skip


def reference(q: FloatArray, markers: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """numpy reference: h (m,), H (m, 3) and dH/dq (m, 3, 3) at q (3,) for markers (m, 2)."""
    d = q[:2][None, :] - markers
    H = np.zeros((markers.shape[0], 3))
    H[:, :2] = 2.0 * d
    dH = np.zeros((markers.shape[0], 3, 3))
    dH[:, 0, 0] = dH[:, 1, 1] = 2.0
    return np.sum(d * d, axis=1), H, dH

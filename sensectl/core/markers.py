"""Markers measured by their sensor models (eq. 20 and the others of :mod:`sensectl.core.sensors`):
the readable reference of the compiled measurement in ``loop_step``.

Every function takes the markers (m, 2) and, optionally, each marker's model (codes of
``sensectl.core.sensors.NAMES``; None: the paper's squared distances).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sensectl.core import sensors
from sensectl.core.angles import wrap
from sensectl.core.types import FloatArray


def _codes(markers: FloatArray, models: Sequence[int] | None) -> Sequence[int]:
    return (0,) * markers.shape[0] if models is None else models


def measure(q: FloatArray, markers: FloatArray, models: Sequence[int] | None = None) -> FloatArray:
    """h(q), shape (m,); angles wrapped into (-pi, pi]."""
    codes = _codes(markers, models)
    h = sensors.reference_rows(q, markers, codes)[0]
    return np.array([float(wrap(v)) if sensors.ANGLES[c] else v for v, c in zip(h, codes,
                                                                                   strict=True)])


def jacobian_H(
    q: FloatArray, markers: FloatArray, models: Sequence[int] | None = None
) -> FloatArray:
    """H(q) = dh/dq, shape (m, 3)."""
    return sensors.reference_rows(q, markers, _codes(markers, models))[1]


def innovation(
    z: FloatArray, q: FloatArray, markers: FloatArray, models: Sequence[int] | None = None
) -> FloatArray:
    """z - h(q), shape (m,), wrapped into (-pi, pi] for the angle models."""
    codes = _codes(markers, models)
    d = z - sensors.reference_rows(q, markers, codes)[0]
    return np.array([float(wrap(v)) if sensors.ANGLES[c] else v for v, c in zip(d, codes,
                                                                                   strict=True)])

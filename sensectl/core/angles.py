"""Angles: the one wrapping function of sensectl, and its convention.

Every heading difference (the coherency error, the EKF innovation and update, the reported and
recorded estimation errors) is wrapped by :func:`wrap` into (-pi, pi]: a = pi - ((pi - a) mod 2 pi).
It is compiled (callable from the kernels) and takes a float or a float array.
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit

_A = TypeVar("_A", float, NDArray[np.float64])


@jit
def wrap(a: _A) -> _A:
    """``a`` wrapped into (-pi, pi], same shape (float or float array)."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))

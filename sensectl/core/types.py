"""The array type of sensectl's annotations, defined once and imported everywhere.

``FloatArray`` is a float64 numpy array of any shape; each function's docstring gives the shape.
This module is part of the core (numpy only), so every layer may import it
(``tests/unit/test_layers.py``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: A float64 array of any shape.
FloatArray = npt.NDArray[np.float64]

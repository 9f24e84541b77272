"""A seed's random streams: the one place that derives them.

Every generator of a run derives from ``SeedSequence(entropy=config.seed, spawn_key=(seed,
purpose))``: the scenario's ``seed`` is the entropy, the seed index and the purpose the key.
One stream per purpose means that drawing more from one (a longer run, more optimum starts)
moves no other, and the planner never enters the key, so every planner of a seed sees the same
path guess and the same noise. Whatever needs a seed's stream (the closed loop, the offline
optimum, the report's endpoint study, the benchmarks) asks :func:`stream`; a stream derived by
hand elsewhere would drift from this the day the derivation changes.
"""

from __future__ import annotations

import numpy as np

#: The purposes: the initial random path, the actuation noise, the measurement noise, the
#: further random starts of the offline optimum (drawn only when it is asked for), and the
#: truth of what the state estimates besides the pose (the estimated markers' true positions;
#: drawn only when a marker is estimated).
PURPOSE_PATH, PURPOSE_ACTUATION, PURPOSE_MEASUREMENT, PURPOSE_OPTIMUM = 0, 1, 2, 3
PURPOSE_TRUTH = 4


def stream(entropy: int, seed: int, purpose: int) -> np.random.Generator:
    """The generator of seed index ``seed`` for ``purpose`` (one of the ``PURPOSE_*``) under the
    scenario seed ``entropy``."""
    return np.random.default_rng(np.random.SeedSequence(entropy=entropy, spawn_key=(seed, purpose)))


def streams(
    entropy: int, seed: int
) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """A run's three generators: initial path, actuation noise, measurement noise."""
    return (stream(entropy, seed, PURPOSE_PATH), stream(entropy, seed, PURPOSE_ACTUATION),
            stream(entropy, seed, PURPOSE_MEASUREMENT))

"""What a pre-planner returns: the path the robot starts on and every iterate on the way."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensectl.core.types import FloatArray


@dataclass(frozen=True)
class Preplan:
    """The pre-planning of one run.

    ``ctrls[k]`` are the control points before iterate k's update (law: one update; NLP: one
    solver iteration), ``ctrls[done]`` the result; ``values[k]`` and ``matrices[k]`` are task
    4's J and its information matrix at ``ctrls[k]`` (NaN for the random planner). ``method``
    is the pre-planner that produced the result (``"law"`` or ``"nlp"``); ``note`` says why the
    NLP's result was not used, when it was not.
    """

    done: int  # iterates with finite results (all of them unless ``diverged``)
    diverged: bool  # iterate ``done + 1`` produced non-finite control points
    ctrls: FloatArray  # (done + 1, N, 2)
    values: FloatArray  # (done,)
    matrices: FloatArray  # (done, 3, 3)
    coherency_error: FloatArray  # (3,) q_gamma(0) - q_hat of the result (zeros if none ran)
    method: str = "law"
    note: str = ""

    @property
    def result(self) -> FloatArray:
        """The control points the robot starts on, shape (N, 2)."""
        return np.ascontiguousarray(self.ctrls[self.done])

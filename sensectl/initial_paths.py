"""Initial guesses of the path: a straight line and the seed's random path, both on budget.

Both start at the estimated initial position with the estimated heading (so state coherency
holds at s = 0) and are scaled so that their control effort (eq. 6) equals the budget.

Random paths: the control polygon starts at q_hat(t0) and leaves along theta_hat(t0); each further
leg turns by a normal angle of standard deviation ``random_turn_std`` clipped to
``+-random_turn_max`` and has a length drawn uniformly in [0.5, 1.5] (relative units); the polygon
is then scaled about its first point until E(x_c, 0, 1) equals the budget.
"""

from __future__ import annotations

import numpy as np

from sensectl.config import PathConfig
from sensectl.core import bspline, tasks
from sensectl.core.types import FloatArray


class InfeasibleBudget(ValueError):
    """No path of the requested shape spends exactly the energy budget."""


def _energy(
    ctrl: FloatArray, knots: FloatArray, degree: int, T_inv: FloatArray, M: FloatArray
) -> float:
    return tasks.energy(ctrl, knots, degree, 0.0, T_inv, M, 16)[0]


def straight_path(
    estimate: FloatArray, path: PathConfig, knots: FloatArray, T_inv: FloatArray, M: FloatArray
) -> FloatArray:
    """Control points (N, 2) of the straight segment along theta_hat(t0) that spends the budget.

    Control points at the Greville abscissae make |gamma'(s)| = L constant, and then
    E = L |T^{-1} (1, 0)|_M exactly.
    """
    xi = bspline.greville(knots, path.degree)
    unit = T_inv[:, 0]
    length = path.energy / float(np.sqrt(unit @ M @ unit))
    direction = np.array([np.cos(estimate[2]), np.sin(estimate[2])])
    return np.asarray(estimate[:2][None, :] + length * xi[:, None] * direction[None, :])


def random_path(
    estimate: FloatArray,
    path: PathConfig,
    knots: FloatArray,
    T_inv: FloatArray,
    M: FloatArray,
    rng: np.random.Generator,
) -> FloatArray:
    """The seed's random control points (N, 2), scaled to spend the budget."""
    n = path.control_points
    turns = np.clip(
        rng.normal(0.0, path.random_turn_std, n - 2), -path.random_turn_max, path.random_turn_max
    )
    lengths = rng.uniform(0.5, 1.5, n - 1)
    heading = estimate[2] + np.concatenate([[0.0], np.cumsum(turns)])
    legs = lengths[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    shape = np.vstack([np.zeros(2), np.cumsum(legs, axis=0)])

    def excess(scale: float) -> float:
        return _energy(estimate[:2] + scale * shape, knots, path.degree, T_inv, M) - path.energy

    lo, hi = 1e-3, 1.0
    while excess(hi) < 0.0:
        hi *= 2.0
    while excess(lo) > 0.0 and lo > 1e-9:
        lo *= 0.1
    if excess(lo) > 0.0:
        # the turns of the polygon cost energy whatever its size (turning on the spot does):
        # no scale spends exactly the budget
        raise InfeasibleBudget(
            f"the energy budget {path.energy:g} cannot pay for the random path's turns at any "
            f"size (they alone cost {excess(lo) + path.energy:.4g}): raise path.energy, or "
            "use energy units in which turning is cheaper"
        )
    from scipy.optimize import brentq  # imported here: 0.3 s of start-up otherwise

    scale = brentq(excess, lo, hi, xtol=1e-12, rtol=1e-12)
    return np.asarray(estimate[:2] + scale * shape)

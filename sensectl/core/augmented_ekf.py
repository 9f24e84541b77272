"""The EKF over the augmented state q = (x, y, theta, l_1 .. l_k): the pose and the positions of
the k markers that are estimated (landmarks), as pure functions of a belief (reference, numpy).

State order: the pose's three entries, then each landmark's (x, y), slot j at 3 + 2j,
n = 3 + 2k; ``slots`` (m,) gives each measurement row its marker's slot (-1: a known marker;
the rows of one marker, a range-bearing sensor's two, share it). Landmarks are static: the
prediction moves the pose as :func:`sensectl.core.ekf.predict` does and leaves them, with

    F = blockdiag(F_pose (3, 3), I_2k),   Q = blockdiag(B V B^T dt, 0_2k)

(no process noise on a static landmark). A marker's measurement depends on the pose and on
p - l (every model of :mod:`sensectl.core.sensors`), so its row of H over its landmark's columns
is minus its position columns; h and H are evaluated at the landmarks' current estimates
(:func:`state_markers`). Along a fixed path the filter's information converges, as dt -> 0, to
eq. (7) over the whole state (``information.cre_information_ivp`` with
``PathModel.slots``; tested, with its NEES over many seeds in the chi^2(n) band).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sensectl.core import ekf
from sensectl.core import markers as mk
from sensectl.core import unicycle as uni
from sensectl.core.angles import wrap
from sensectl.core.ekf import Belief
from sensectl.core.types import FloatArray


def state_size(slots: Sequence[int]) -> int:
    """n = 3 + 2 k for the k landmark slots of the rows."""
    return 3 + 2 * (max(slots, default=-1) + 1)


def state_markers(mean: FloatArray, markers: FloatArray, slots: Sequence[int]) -> FloatArray:
    """The rows' markers (m, 2) as the state has them: a landmark's at its estimate
    (mean[3 + 2j : 5 + 2j] for slot j), the others at their known positions."""
    placed = np.array(markers, dtype=np.float64, copy=True)
    for row, slot in enumerate(slots):
        if slot >= 0:
            placed[row] = mean[3 + 2 * slot : 5 + 2 * slot]
    return placed


def jacobian_H(mean: FloatArray, markers: FloatArray, slots: Sequence[int],
               models: Sequence[int] | None = None) -> FloatArray:
    """H = dh/dq over the augmented state (m, n): the pose columns of
    :func:`sensectl.core.markers.jacobian_H` at the landmarks' estimates, and minus the position
    columns in the columns of the row's landmark."""
    placed = state_markers(mean, markers, slots)
    H3 = mk.jacobian_H(mean[:3], placed, models)
    H = np.zeros((markers.shape[0], max(state_size(slots), mean.shape[0])))
    H[:, :3] = H3
    for row, slot in enumerate(slots):
        if slot >= 0:
            H[row, 3 + 2 * slot : 5 + 2 * slot] = -H3[row, :2]
    return H


def predict(belief: Belief, u: FloatArray, dt: float, T: FloatArray, V: FloatArray
            ) -> tuple[Belief, FloatArray, FloatArray]:
    """One step of constant wheel speeds ``u``: the pose moves (:func:`.unicycle.step`), the
    landmarks stay. Returns the belief, F (n, n) and Q (n, n) (module docstring)."""
    n = belief.mean.shape[0]
    pose, F3 = uni.step(belief.mean[:3], u, dt, T)
    F = np.eye(n)
    F[:3, :3] = F3
    Q = np.zeros((n, n))
    Q[:3, :3] = ekf.process_noise(belief.mean[:3], T, V, dt)
    mean = belief.mean.copy()
    mean[:3] = pose
    return ekf.propagate(belief, mean, F, Q), F, Q


def update(belief: Belief, z: FloatArray, markers: FloatArray, R: FloatArray,
           slots: Sequence[int], models: Sequence[int] | None = None,
           ) -> tuple[Belief, FloatArray, FloatArray]:
    """Measurement update with z (m,) of covariance R (m, m), h and H at the landmarks'
    estimates (angle innovations and the heading wrapped). Returns the belief, H (m, n) and the
    gain K (n, m)."""
    placed = state_markers(belief.mean, markers, slots)
    H = jacobian_H(belief.mean, markers, slots, models)
    new, K = ekf.correct(belief, mk.innovation(z, belief.mean[:3], placed, models), H, R)
    mean = new.mean.copy()
    mean[2] = float(wrap(mean[2]))
    return Belief(mean, new.cov), H, K


def error(estimate: FloatArray, truth: FloatArray) -> FloatArray:
    """q_hat - q (n,), the heading's difference wrapped into (-pi, pi]."""
    e = np.asarray(estimate, dtype=np.float64) - truth
    e[2] = float(wrap(e[2]))
    return e


def nees(belief: Belief, truth: FloatArray) -> float:
    """The normalised estimation error squared e^T P^-1 e (chi^2(n) for a consistent filter)."""
    e = error(belief.mean, truth)
    return float(e @ np.linalg.solve(belief.cov, e))

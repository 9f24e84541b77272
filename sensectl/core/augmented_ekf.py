"""The EKF over the augmented state q = (x, y, theta, l_1 .. l_k): the pose and the positions of
the k markers that are estimated (landmarks), as pure functions of a belief (reference, numpy).

State order: the pose's three entries, then each landmark's (x, y) in the order of
``landmarks`` (marker indices), n = 3 + 2k. Landmarks are static: the prediction moves the pose
as :func:`sensectl.core.ekf.predict` does and leaves them, with

    F = blockdiag(F_pose (3, 3), I_2k),   Q = blockdiag(B V B^T dt, 0_2k)

(no process noise on a static landmark). A marker's measurement depends on the pose and on
p - l (every model of :mod:`sensectl.core.sensors`), so its row of H over its landmark's columns
is minus its position columns; h and H are evaluated at the landmarks' current estimates
(:func:`state_markers`). Along a fixed path the filter's information converges, as dt -> 0, to
eq. (7) over the whole state (``information.cre_information_ivp`` with
``PathModel.landmarks``; tested, with its NEES over many seeds in the chi^2(n) band).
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


def state_size(landmarks: Sequence[int]) -> int:
    """n = 3 + 2 k."""
    return 3 + 2 * len(landmarks)


def state_markers(mean: FloatArray, markers: FloatArray, landmarks: Sequence[int]) -> FloatArray:
    """The markers (m, 2) as the state has them: the estimated ones at their estimates
    (mean[3 + 2j : 5 + 2j] for landmark j), the others at their known positions."""
    placed = np.array(markers, dtype=np.float64, copy=True)
    for slot, marker in enumerate(landmarks):
        placed[marker] = mean[3 + 2 * slot : 5 + 2 * slot]
    return placed


def jacobian_H(mean: FloatArray, markers: FloatArray, landmarks: Sequence[int],
               models: Sequence[int] | None = None) -> FloatArray:
    """H = dh/dq over the augmented state (m, n): the pose columns of
    :func:`sensectl.core.markers.jacobian_H` at the landmarks' estimates, and minus the position
    columns in each landmark's two."""
    placed = state_markers(mean, markers, landmarks)
    H3 = mk.jacobian_H(mean[:3], placed, models)
    H = np.zeros((markers.shape[0], state_size(landmarks)))
    H[:, :3] = H3
    for slot, marker in enumerate(landmarks):
        H[marker, 3 + 2 * slot : 5 + 2 * slot] = -H3[marker, :2]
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
           landmarks: Sequence[int], models: Sequence[int] | None = None,
           ) -> tuple[Belief, FloatArray, FloatArray]:
    """Measurement update with z (m,) of covariance R (m, m), h and H at the landmarks'
    estimates (angle innovations and the heading wrapped). Returns the belief, H (m, n) and the
    gain K (n, m)."""
    placed = state_markers(belief.mean, markers, landmarks)
    H = jacobian_H(belief.mean, markers, landmarks, models)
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

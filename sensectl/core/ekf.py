"""Continuous-discrete Extended Kalman Filter as pure functions of an immutable belief.

Noise intensities are continuous-time (``docs/method.md``, "Noise conventions"): over a step of
length dt the actuation noise on the wheel speeds has covariance V/dt, so the state receives
``Q = B V B^T dt``; a measurement taken once per step has covariance ``R/dt``. With these, the
filter's information along a fixed path converges to the Riccati solution of eq. (7) as dt -> 0.

Updates use the Joseph form and linear solves (never an explicit inverse); covariances are
symmetrised after every operation; the heading is wrapped.

The closed loop runs the same algebra compiled, in one call per step
(:func:`sensectl.core.loop_step.step`); these functions are its tested reference.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from sensectl.core import markers as mk
from sensectl.core import unicycle as uni
from sensectl.core._jit import jit
from sensectl.core.angles import wrap
from sensectl.core.types import FloatArray


class Belief(NamedTuple):
    """Gaussian belief over q = (x, y, theta): mean shape (3,), cov shape (3, 3)."""

    mean: FloatArray
    cov: FloatArray


def symmetrize(P: FloatArray) -> FloatArray:
    return np.asarray(0.5 * (P + P.T))


@jit
def _spd_inverse(P: FloatArray) -> FloatArray:
    Y = np.linalg.solve(P, np.eye(P.shape[0]))
    return 0.5 * (Y + Y.T)


def information(P: FloatArray) -> FloatArray:
    """P^{-1} of a covariance by a linear solve (compiled: called once per planner update)."""
    return np.asarray(_spd_inverse(np.ascontiguousarray(P, dtype=np.float64)))


def covariance_predict(P: FloatArray, F: FloatArray, Q: FloatArray) -> FloatArray:
    """P+ = F P F^T + Q, shape (n, n)."""
    return symmetrize(F @ P @ F.T + Q)


def kalman_gain(P: FloatArray, H: FloatArray, R: FloatArray) -> FloatArray:
    """K = P H^T (H P H^T + R)^{-1} by a linear solve, shape (n, m)."""
    S = symmetrize(H @ P @ H.T + R)
    return np.asarray(np.linalg.solve(S, H @ P).T)


def joseph_update(P: FloatArray, H: FloatArray, R: FloatArray, K: FloatArray) -> FloatArray:
    """Error covariance after an update with any gain K: (I-KH) P (I-KH)^T + K R K^T."""
    IKH = np.eye(P.shape[0]) - K @ H
    return symmetrize(IKH @ P @ IKH.T + K @ R @ K.T)


def process_noise(mean: FloatArray, T: FloatArray, V: FloatArray, dt: float) -> FloatArray:
    """Q = B(theta) V B(theta)^T dt for wheel-speed noise of intensity V, shape (3, 3)."""
    B = uni.jacobian_B(mean, T)
    return np.asarray(B @ V @ B.T * dt)


def propagate(belief: Belief, mean_next: FloatArray, F: FloatArray, Q: FloatArray) -> Belief:
    """Generic EKF prediction: mean from the model, covariance on its Jacobian F."""
    return Belief(mean_next, covariance_predict(belief.cov, F, Q))


def correct(
    belief: Belief, innovation: FloatArray, H: FloatArray, R: FloatArray
) -> tuple[Belief, FloatArray]:
    """Generic EKF correction with a given innovation z - h(mean); returns the belief and gain."""
    K = kalman_gain(belief.cov, H, R)
    return Belief(belief.mean + K @ innovation, joseph_update(belief.cov, H, R, K)), K


def predict(
    belief: Belief, u: FloatArray, dt: float, T: FloatArray, V: FloatArray
) -> tuple[Belief, FloatArray, FloatArray]:
    """Propagate the unicycle belief over one step of constant wheel speeds ``u``.

    Returns the new belief, the transition Jacobian F (3, 3) and the process noise Q (3, 3)
    (so that other covariances can be propagated on the same linearisation).
    """
    Q = process_noise(belief.mean, T, V, dt)
    mean, F = uni.step(belief.mean, u, dt, T)
    return propagate(belief, mean, F, Q), F, Q


def update(
    belief: Belief, z: FloatArray, markers: FloatArray, R: FloatArray,
    models: Sequence[int] | None = None,
) -> tuple[Belief, FloatArray, FloatArray]:
    """Measurement update with measurements ``z`` (m,) of covariance ``R`` (m, m) of the
    markers' ``models`` (None: squared distances); angle innovations are wrapped.

    Returns the new belief (heading wrapped), the measurement Jacobian H (m, 3) and the gain K.
    """
    H = mk.jacobian_H(belief.mean, markers, models)
    new, K = correct(belief, mk.innovation(z, belief.mean, markers, models), H, R)
    mean = new.mean.copy()
    mean[2] = float(wrap(mean[2]))
    return Belief(mean, new.cov), H, K


def linear_kf_step(
    belief: Belief,
    F: FloatArray,
    Bu: FloatArray,
    Q: FloatArray,
    H: FloatArray,
    z: FloatArray,
    R: FloatArray,
) -> Belief:
    """One step of the plain (linear) Kalman filter, used to check the EKF in tests."""
    mean = F @ belief.mean + Bu
    P = covariance_predict(belief.cov, F, Q)
    K = kalman_gain(P, H, R)
    return Belief(mean + K @ (z - H @ mean), joseph_update(P, H, R, K))

"""One step of the closed loop over the augmented state, compiled: :func:`.loop_step.step` with
markers whose positions are estimated.

The state is q = (x, y, theta, l_1 .. l_k), n = 3 + 2k: the pose, then each landmark's (x, y),
slot j at columns 3 + 2j, 4 + 2j (the order of :mod:`sensectl.core.augmented_ekf`, the numpy
reference these numbers are those of, up to rounding; ``tests/unit/test_loop_step_n.py``
composes it with :mod:`~sensectl.core.unicycle` and compares). ``slots`` (m,) gives each
measurement row its marker's slot, -1 for a known marker (the rows of one marker, a
range-bearing sensor's two, share it). Items 1-6 of :mod:`.loop_step`, with

1. the flat inputs u = T^{-1} (v, v kappa) at s and
2. the timing law (midpoint rule, the last step shortened to end at s = 1) unchanged;
3. the true pose moving on the exact arc of u + w, w = chol(V) xi_w / sqrt(h); the true
   landmarks ``landmarks`` (k, 2) are static (not part of the returned truth);
4. the prediction moving the pose on the arc of u and leaving the landmarks,

       F = blockdiag(F_pose (3, 3), I_2k),   Q = blockdiag(B V_f B^T h, 0_2k),

   B = G(theta_hat) T (3, 2): no process noise on a static landmark. The covariance is
   propagated block by block: P_pp <- F_p P_pp F_p^T + Q_p, P_pl <- F_p P_pl, P_ll unchanged
   (the consistent and actual covariances likewise, with the true V);
5. each row measuring z_i = h_i(q_pose, m_i) + (chol(R) xi_z)_i / sqrt(h), with m_i the row's
   nominal marker (``spec.markers[i]``) for slot -1, else the true landmark
   ``landmarks[slot]``; the prediction h_i(q_hat_pose, m_hat_i) and H are evaluated at the
   landmark's *estimate* m_hat_i = mean[3 + 2 slot : 5 + 2 slot] (the nominal marker is then
   not used). A row's H (1, n) is its model's (H_x, H_y, H_theta) over the pose columns and
   minus (H_x, H_y) over its landmark's columns (h depends on p - m for every model of
   :mod:`sensectl.core.sensors`), zero elsewhere. The update is that of :mod:`.loop_step`:
   K = P H^T S^{-1}, S = H P H^T + R/h by a Cholesky solve (H's sparsity used: each row has at
   most five non-zero columns), Joseph form (I - K H) P (I - K H)^T + K (R/h) K^T, angle
   measurements, angle innovations and the heading wrapped; the consistent covariance takes its
   own optimal gain, the actual one the filter's gain. A singular measurement (a range or a
   bearing at its marker, the truth at the true landmark or the estimate at the estimated one)
   stops the step;
6. the energy sqrt(u^T M u) h.

Status codes, :class:`~.loop_step.StepSpec`, :class:`~.loop_step.StepState` and
:class:`~.loop_step.StepResult` are those of :mod:`.loop_step`; here ``state.q_true`` is the
true pose (3,), ``state.mean`` (n,) and the covariances (n, n). With every slot -1 (k = 0,
n = 3) :func:`step_n` is :func:`.loop_step.step` (tested to rounding).
"""

from __future__ import annotations

import math

import numpy as np

from sensectl.core._jit import jit
from sensectl.core.angles import wrap
from sensectl.core.loop_step import (
    NOT_POSITIVE_DEFINITE,
    SINGULAR_MEASUREMENT,
    SINGULAR_PATH,
    IntArray,
    StepResult,
    StepSpec,
    StepState,
    _mm,
    _mv,
    _process_noise,
    _sym,
    flat_inputs,
    grow_noise,
    outcome,
    true_pose,
)
from sensectl.core.sensors import is_angle, measurement_row
from sensectl.core.types import FloatArray
from sensectl.core.unicycle import _arc

#: The pose's columns in the state (x, y, theta).
POSE = 3
#: At most this many non-zero columns in a row of H: the pose's three and one landmark's two.
ROW_COLUMNS = POSE + 2


@jit
def check_slots(slots: IntArray, m: int, n: int, k: int) -> None:
    """Raise ValueError unless ``slots`` has one entry per row (m) and each slot is -1 or a
    landmark j < k whose columns 3 + 2j, 4 + 2j lie in a state of size n = 3 + 2k."""
    if slots.shape[0] != m:
        raise ValueError("slots must have one entry per measurement row")
    if n != POSE + 2 * k:
        raise ValueError("the state size must be 3 + 2 k for k landmarks")
    for i in range(m):
        if slots[i] < -1 or slots[i] >= k:
            raise ValueError("a slot must be -1 or the index of a landmark")


@jit
def row_columns(slots: IntArray) -> tuple[IntArray, IntArray]:
    """The non-zero columns of each row of H: ``cols`` (m, 5), the first ``count[i]`` (3 or 5)
    of row i: 0, 1, 2 and, for slot j >= 0, 3 + 2j, 4 + 2j."""
    m = slots.shape[0]
    cols = np.zeros((m, ROW_COLUMNS), dtype=np.int64)
    count = np.empty(m, dtype=np.int64)
    for i in range(m):
        for c in range(POSE):
            cols[i, c] = c
        count[i] = POSE
        if slots[i] >= 0:
            cols[i, POSE] = POSE + 2 * slots[i]
            cols[i, POSE + 1] = POSE + 2 * slots[i] + 1
            count[i] = ROW_COLUMNS
    return cols, count


@jit
def _predict_n(P: FloatArray, F_pose: FloatArray, Q_pose: FloatArray) -> FloatArray:
    """F P F^T + Q with F = blockdiag(F_pose, I) and Q = blockdiag(Q_pose, 0), symmetrised;
    P (n, n), F_pose and Q_pose (3, 3). By blocks: the pose block F_p P_pp F_p^T + Q_p, the
    pose-landmark blocks F_p P_pl and P_lp F_p^T, the landmark block unchanged."""
    n = P.shape[0]
    Pn = P.copy()
    FP = np.zeros((POSE, n))  # F_p P[:3, :]
    for i in range(POSE):
        for j in range(n):
            acc = 0.0
            for e in range(POSE):
                acc += F_pose[i, e] * P[e, j]
            FP[i, j] = acc
    for i in range(POSE):
        for j in range(POSE):
            acc = 0.0
            for e in range(POSE):
                acc += FP[i, e] * F_pose[j, e]
            Pn[i, j] = acc + Q_pose[i, j]
        for j in range(POSE, n):
            Pn[i, j] = FP[i, j]
    for i in range(POSE, n):  # P_lp F_p^T
        for j in range(POSE):
            acc = 0.0
            for e in range(POSE):
                acc += P[i, e] * F_pose[j, e]
            Pn[i, j] = acc
    return _sym(Pn)


@jit
def _gain_n(
    P: FloatArray, H: FloatArray, R_step: FloatArray, cols: IntArray, count: IntArray
) -> tuple[bool, FloatArray]:
    """K = P H^T S^{-1}, S = H P H^T + R_step (m, m), by a Cholesky solve; (ok, K (n, m)).
    H P and H P H^T sum over each row's non-zero columns only (:func:`row_columns`)."""
    m, n = H.shape[0], P.shape[0]
    HP = np.empty((m, n))
    for i in range(m):
        for c in range(n):
            acc = 0.0
            for t in range(count[i]):
                e = cols[i, t]
                acc += H[i, e] * P[e, c]
            HP[i, c] = acc
    S = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for t in range(count[j]):
                e = cols[j, t]
                acc += HP[i, e] * H[j, e]
            S[i, j] = acc + R_step[i, j]
    S = _sym(S)
    L = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            acc = S[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False, np.zeros((n, m))
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    # solve S X = H P (X = K^T, m x n): forward then backward substitution
    X = HP
    for c in range(n):
        for i in range(m):
            acc = X[i, c]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc / L[i, i]
        for i in range(m - 1, -1, -1):
            acc = X[i, c]
            for k in range(i + 1, m):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / L[i, i]
    K = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            K[i, j] = X[j, i]
    return True, K


@jit
def _joseph_n(P: FloatArray, H: FloatArray, R_step: FloatArray, K: FloatArray) -> FloatArray:
    """(I - K H) P (I - K H)^T + K R_step K^T, symmetrised; P (n, n), H (m, n), K (n, m)."""
    n = P.shape[0]
    IKH = _mm(K, H)
    for i in range(n):
        for j in range(n):
            IKH[i, j] = (1.0 if i == j else 0.0) - IKH[i, j]
    Pn = _mm(_mm(IKH, P), IKH.T)
    KRK = _mm(_mm(K, R_step), K.T)
    for i in range(n):
        for j in range(n):
            Pn[i, j] += KRK[i, j]
    return _sym(Pn)


@jit
def row_markers(markers: FloatArray, slots: IntArray, landmarks: FloatArray, mean: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Each row's marker as the truth has it (landmarks[slot] for an estimated one) and as the
    filter believes it (mean[3 + 2 slot : 5 + 2 slot]), both (m, 2); a known marker's own
    position in both."""
    true_markers = markers.copy()
    est_markers = markers.copy()
    for i in range(markers.shape[0]):
        slot = slots[i]
        if slot >= 0:
            true_markers[i, 0] = landmarks[slot, 0]
            true_markers[i, 1] = landmarks[slot, 1]
            est_markers[i, 0] = mean[POSE + 2 * slot]
            est_markers[i, 1] = mean[POSE + 2 * slot + 1]
    return true_markers, est_markers


@jit
def measure_n(
    models: IntArray, true_markers: FloatArray, est_markers: FloatArray, slots: IntArray,
    q_pose: FloatArray, mean: FloatArray, nu: FloatArray,
) -> tuple[bool, FloatArray, FloatArray, FloatArray]:
    """The measurements, innovations and H of item 5 (module docstring).

    Parameters
    ----------
    models (m,) codes; true_markers, est_markers (m, 2) each row's marker as the truth has it
    and as the filter believes it (:func:`row_markers`); slots (m,); q_pose (3,) the true pose;
    mean (n,) the predicted estimate; nu (m,) the measurement noise (already scaled to R/h).

    Returns
    -------
    (ok, z (m,), innovation (m,), H (m, n)): z_i = h_i(q_pose, m_i) + nu_i, the innovation
    z_i - h_i(mean_pose, m_hat_i), both wrapped for an angle. ok False at the first singular
    row (z NaN from there on).
    """
    m, n = true_markers.shape[0], mean.shape[0]
    z = np.full(m, np.nan)
    innovation = np.zeros(m)
    H = np.zeros((m, n))
    for i in range(m):
        code = models[i]
        slot = slots[i]
        true = measurement_row(code, q_pose[0], q_pose[1], q_pose[2], true_markers[i, 0],
                               true_markers[i, 1])
        pred = measurement_row(code, mean[0], mean[1], mean[2], est_markers[i, 0],
                               est_markers[i, 1])
        if not (true[0] and pred[0]):
            return False, z, innovation, H
        z[i] = true[1] + nu[i]
        innovation[i] = z[i] - pred[1]
        if is_angle(code):
            z[i] = wrap(z[i])
            innovation[i] = wrap(innovation[i])
        H[i, 0] = pred[2]
        H[i, 1] = pred[3]
        H[i, 2] = pred[4]
        if slot >= 0:  # dh/dm = -dh/dp
            H[i, POSE + 2 * slot] = -pred[2]
            H[i, POSE + 2 * slot + 1] = -pred[3]
    return True, z, innovation, H


@jit
def step_n(
    ctrl: FloatArray, spec: StepSpec, state: StepState, slots: IntArray, landmarks: FloatArray,
    xi_w: FloatArray, xi_z: FloatArray,
) -> StepResult:
    """One closed-loop step over the augmented state (module docstring, items 1-6).

    Parameters
    ----------
    ctrl : (N, 2) control points; spec : the run's fixed inputs (``spec.markers`` (m, 2) the
    rows' nominal markers, unused for a row whose slot >= 0); state : the step's start, with
    q_true (3,) the true pose, mean (n,) and P, P_cons, P_act (n, n), n = 3 + 2k; slots : (m,)
    int64 each row's landmark slot, -1 for a known marker; landmarks : (k, 2) the true landmark
    positions; xi_w : (2,), xi_z : (m,) standard normal draws.

    Returns
    -------
    A :class:`~.loop_step.StepResult` with z (m,) and the state after: the true pose (3,), the
    mean (n,) and the three covariances (n, n). With a status other than ``OK`` the step
    stopped where it found the problem and its ``state`` is the input (``NOT_FINITE``: the
    outputs). Slots inconsistent with n and k raise ValueError (:func:`check_slots`).
    """
    T, M, markers, models = spec.T, spec.M, spec.markers, spec.models
    V, V_filter = spec.V, spec.V_filter
    s, q_true, mean, P, P_cons, P_act = state
    m, n = markers.shape[0], mean.shape[0]
    check_slots(slots, m, n, landmarks.shape[0])
    z = np.full(m, np.nan)
    ok, speed_s, u, h, ds, root_h, w, nu, R_step = flat_inputs(ctrl, spec, s, xi_w, xi_z)
    if not ok:
        return StepResult(SINGULAR_PATH, 0.0, speed_s, 0.0, u, z, state)
    q_next = true_pose(q_true, u, w, root_h, T, h)  # the landmarks do not move
    # prediction on the filter's arc: the pose moves, the landmark estimates stay
    Q_true = _process_noise(mean[2], T, V, h)
    Q_filter = _process_noise(mean[2], T, V_filter, h)
    pose_pred, F_pose = _arc(
        mean, T[0, 0] * u[0] + T[0, 1] * u[1], T[1, 0] * u[0] + T[1, 1] * u[1], h
    )
    mean_pred = mean.copy()
    for i in range(POSE):
        mean_pred[i] = pose_pred[i]
    P_pred = _predict_n(P, F_pose, Q_filter)
    P_cons_pred = _predict_n(P_cons, F_pose, Q_true)
    P_act_pred = _predict_n(P_act, F_pose, Q_true)
    # measurement and update: z from the truth, H and the innovation at the prediction
    true_markers, est_markers = row_markers(markers, slots, landmarks, mean_pred)
    grow_noise(spec.growth, true_markers, est_markers, q_next, mean_pred, nu, R_step)
    ok_z, z, innovation, H = measure_n(models, true_markers, est_markers, slots, q_next,
                                       mean_pred, nu)
    if not ok_z:
        return StepResult(SINGULAR_MEASUREMENT, h, speed_s, 0.0, u, z, state)
    cols, count = row_columns(slots)
    ok, K = _gain_n(P_pred, H, R_step, cols, count)
    ok_cons, K_cons = _gain_n(P_cons_pred, H, R_step, cols, count)
    if not (ok and ok_cons):
        return StepResult(NOT_POSITIVE_DEFINITE, h, speed_s, 0.0, u, z, state)
    correction = _mv(K, innovation)
    mean_next = np.empty(n)
    for i in range(n):
        mean_next[i] = mean_pred[i] + correction[i]
    mean_next[2] = wrap(mean_next[2])
    P_next = _joseph_n(P_pred, H, R_step, K)
    P_cons_next = _joseph_n(P_cons_pred, H, R_step, K_cons)
    P_act_next = _joseph_n(P_act_pred, H, R_step, K)
    after = StepState(min(1.0, s + ds), q_next, mean_next, P_next, P_cons_next, P_act_next)
    return outcome(M, u, h, speed_s, z, after)

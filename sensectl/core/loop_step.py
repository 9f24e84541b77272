"""One step of the closed loop, compiled: what ``simulate.run`` does between planner updates.

Over one simulation step of nominal length dt, starting at path parameter s (the numbers are
those of the readable pieces it replaces, up to rounding; ``tests/unit/test_loop_step.py``
composes :mod:`sensectl.core.ekf`, :mod:`~sensectl.core.unicycle` and
:mod:`~sensectl.core.markers` and compares):

1. flat inputs at s (Sec. V): u = T^{-1} (v, v kappa), kappa = (x' y'' - y' x'') / |gamma'|^3;
2. the timing law ds/dt = v / |gamma'(s)| by the midpoint rule; the step is shortened to
   h = (1 - s) |gamma'(s_mid)| / v when it would pass s = 1;
3. the true robot moves on the exact arc of u + w, w = chol(V) xi_w / sqrt(h) ~ N(0, V/h);
4. the EKF predicts on the arc of u with Q = B(q_hat) V_f B(q_hat)^T h; the *consistent* and
   *actual* covariances are propagated on the same F with the true V;
5. the markers measure z = h(q) + chol(R) xi_z / sqrt(h) ~ N(h(q), R/h) (eq. 20, or each
   marker's model of :mod:`sensectl.core.sensors`; angles wrapped); the EKF updates (gain by a
   Cholesky solve of S = H P H^T + R/h, Joseph form, heading and angle innovations wrapped); the
   consistent covariance takes its own optimal gain, the actual one the filter's gain. A
   measurement that is singular (a range or bearing at a marker) stops the step;
6. the energy spent grows by sqrt(u^T M u) h (eq. 6).

The standard normal draws xi_w (2,) and xi_z (m,) come from the caller, so that the random
streams stay where the seeds say (``sensectl.seeds.streams``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit
from sensectl.core.angles import wrap
from sensectl.core.bspline import basis_derivatives
from sensectl.core.sensors import is_angle, measurement_row, noise_scale
from sensectl.core.types import FloatArray
from sensectl.core.unicycle import _arc

IntArray = NDArray[np.int64]

#: ``step`` status codes.
OK, SINGULAR_PATH, NOT_POSITIVE_DEFINITE, NOT_FINITE, SINGULAR_MEASUREMENT = 0, 1, 2, 3, 4

#: |gamma'(s)| at or below this is a singular path (the heading is undefined).
SPEED_FLOOR = 1e-9

@jit
def _path_derivatives(
    ctrl: FloatArray, knots: FloatArray, degree: int, s: float
) -> tuple[float, float, float, float]:
    """(x', y', x'', y'') of the spline at s."""
    span, ders = basis_derivatives(knots, degree, s, 2)
    base = span - degree
    dx = dy = ddx = ddy = 0.0
    for j in range(degree + 1):
        dx += ders[1, j] * ctrl[base + j, 0]
        dy += ders[1, j] * ctrl[base + j, 1]
        ddx += ders[2, j] * ctrl[base + j, 0]
        ddy += ders[2, j] * ctrl[base + j, 1]
    return dx, dy, ddx, ddy


@jit
def _mm(A: FloatArray, B: FloatArray) -> FloatArray:
    """A B for small matrices, by loops (no BLAS call: cheaper for 3 x 3 and quicker to compile)."""
    n, k, m = A.shape[0], A.shape[1], B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for e in range(k):
                acc += A[i, e] * B[e, j]
            C[i, j] = acc
    return C


@jit
def _mv(A: FloatArray, x: FloatArray) -> FloatArray:
    """A x for a small matrix, by loops."""
    y = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        acc = 0.0
        for e in range(A.shape[1]):
            acc += A[i, e] * x[e]
        y[i] = acc
    return y


@jit
def _sym(A: FloatArray) -> FloatArray:
    """(A + A^T) / 2 in place; returns A."""
    for i in range(A.shape[0]):
        for j in range(i + 1, A.shape[0]):
            v = 0.5 * (A[i, j] + A[j, i])
            A[i, j] = v
            A[j, i] = v
    return A


@jit
def _process_noise(theta: float, T: FloatArray, V: FloatArray, h: float) -> FloatArray:
    """Q = B V B^T h with B = G(theta) T (3, 2), shape (3, 3)."""
    c, sn = math.cos(theta), math.sin(theta)
    B = np.empty((3, 2))
    for j in range(2):
        B[0, j] = c * T[0, j]
        B[1, j] = sn * T[0, j]
        B[2, j] = T[1, j]
    Q = _mm(_mm(B, V), B.T)
    for i in range(3):
        for j in range(3):
            Q[i, j] *= h
    return Q


@jit
def _predict(P: FloatArray, F: FloatArray, Q: FloatArray) -> FloatArray:
    """F P F^T + Q, symmetrised, shape (3, 3)."""
    Pn = _mm(_mm(F, P), F.T)
    for i in range(3):
        for j in range(3):
            Pn[i, j] += Q[i, j]
    return _sym(Pn)


@jit
def _gain(P: FloatArray, H: FloatArray, R_step: FloatArray) -> tuple[bool, FloatArray]:
    """K = P H^T S^{-1}, S = H P H^T + R_step (m, m), by a Cholesky solve; (ok, K (3, m))."""
    m = H.shape[0]
    HP = _mm(H, P)
    S = _mm(HP, H.T)
    for i in range(m):
        for j in range(m):
            S[i, j] += R_step[i, j]
    S = _sym(S)
    L = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            acc = S[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False, np.zeros((3, m))
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    # solve S X = H P (X = K^T, m x 3): forward then backward substitution
    X = HP
    for c in range(3):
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
    K = np.empty((3, m))
    for i in range(3):
        for j in range(m):
            K[i, j] = X[j, i]
    return True, K


@jit
def _joseph(P: FloatArray, H: FloatArray, R_step: FloatArray, K: FloatArray) -> FloatArray:
    """(I - K H) P (I - K H)^T + K R K^T, symmetrised, shape (3, 3)."""
    IKH = _mm(K, H)
    for i in range(3):
        for j in range(3):
            IKH[i, j] = (1.0 if i == j else 0.0) - IKH[i, j]
    Pn = _mm(_mm(IKH, P), IKH.T)
    KRK = _mm(_mm(K, R_step), K.T)
    for i in range(3):
        for j in range(3):
            Pn[i, j] += KRK[i, j]
    return _sym(Pn)


@jit
def finite(a: FloatArray) -> bool:
    """All entries of a contiguous array finite."""
    for x in a.ravel():
        if not math.isfinite(x):
            return False
    return True


class StepSpec(NamedTuple):
    """What stays fixed over a run, as :func:`step` reads it (one per run, built by the loop)."""

    knots: FloatArray  # (N + degree + 1,) the clamped knots of the path
    degree: int
    speed: float  # v [m/s]
    dt: float  # the nominal step [s]
    T: FloatArray  # (2, 2) wheel matrix: (v, omega) = T (omega_R, omega_L)
    T_inv: FloatArray  # (2, 2)
    M: FloatArray  # (2, 2) energy weight (eq. 6)
    markers: FloatArray  # (m, 2)
    models: IntArray  # (m,) sensor-model codes (``sensectl.core.sensors.NAMES``)
    R: FloatArray  # (m, m) measurement-noise intensity
    R_chol: FloatArray  # (m, m) its lower Cholesky factor
    V: FloatArray  # (2, 2) the true actuation-noise intensity
    V_chol: FloatArray  # (2, 2) a factor F F^T = V
    V_filter: FloatArray  # (2, 2) what the filter assumes
    growth: FloatArray  # (m, 2) each row's noise growth (d0 [m], k): R(q) = S R S (grow_noise)


class StepState(NamedTuple):
    """What one step advances: the path parameter, the truth and the three covariances."""

    s: float  # path parameter in [0, 1]
    q_true: FloatArray  # (3,) the true state
    mean: FloatArray  # (3,) the filter's estimate
    P: FloatArray  # (3, 3) the filter's covariance
    P_cons: FloatArray  # (3, 3) the consistent covariance (true V, optimal gain)
    P_act: FloatArray  # (3, 3) the actual covariance (true V, the filter's gain)


class StepResult(NamedTuple):
    """A step's outcome: its status and what it measured, and the state after it."""

    status: int  # ``OK`` or why the step stopped
    h: float  # the step's length [s]
    speed_s: float  # |gamma'(s)| at the start
    energy: float  # the energy increment sqrt(u^T M u) h
    u: FloatArray  # (2,) the wheel speeds applied
    z: FloatArray  # (m,) the measurements (NaN where the step stopped before them)
    state: StepState  # after the step (the input state when it stopped early)


@jit
def flat_inputs(
    ctrl: FloatArray, spec: StepSpec, s: float, xi_w: FloatArray, xi_z: FloatArray
) -> tuple[bool, float, FloatArray, float, float, float, FloatArray, FloatArray, FloatArray]:
    """Items 1-2 of the module docstring and the step's noise: (ok, |gamma'(s)|, u (2,), h,
    ds, sqrt(h), w = chol(V) xi_w (2,), nu = chol(R) xi_z / sqrt(h) (m,), R / h (m, m)); ok is
    false (and the rest zero) on a singular path."""
    knots, degree, speed, dt, T_inv = spec.knots, spec.degree, spec.speed, spec.dt, spec.T_inv
    m = spec.markers.shape[0]
    dx, dy, ddx, ddy = _path_derivatives(ctrl, knots, degree, s)
    speed_s = math.hypot(dx, dy)
    u = np.zeros(2)
    if not speed_s > SPEED_FLOOR:
        return False, speed_s, u, 0.0, 0.0, 0.0, np.zeros(2), np.zeros(m), np.zeros((m, m))
    kappa = (dx * ddy - dy * ddx) / speed_s**3
    u[0] = T_inv[0, 0] * speed + T_inv[0, 1] * speed * kappa
    u[1] = T_inv[1, 0] * speed + T_inv[1, 1] * speed * kappa
    # timing law, midpoint rule; the last step is shortened to end at s = 1
    s_mid = min(1.0, s + 0.5 * dt * speed / speed_s)
    mx, my, _, _ = _path_derivatives(ctrl, knots, degree, s_mid)
    speed_mid = math.hypot(mx, my)
    ds = dt * speed / speed_mid
    h = dt
    if s + ds >= 1.0:
        h = (1.0 - s) * speed_mid / speed
        ds = 1.0 - s
    root_h = math.sqrt(h)
    w = _mv(spec.V_chol, xi_w)
    nu = _mv(spec.R_chol, xi_z)
    R_step = np.empty((m, m))
    for i in range(m):
        nu[i] /= root_h
        for j in range(m):
            R_step[i, j] = spec.R[i, j] / h
    return True, speed_s, u, h, ds, root_h, w, nu, R_step


@jit
def grow_noise(growth: FloatArray, true_markers: FloatArray, est_markers: FloatArray,
               q_true: FloatArray, q_est: FloatArray, nu: FloatArray, R_step: FloatArray) -> None:
    """Noise that grows with the distance to each row's marker, in place: R(q) = S(q) R S(q),
    S = diag(s_a), s_a = (1 + d_a^2 / d0_a^2)^(k_a / 2) (:func:`sensectl.core.sensors.
    noise_scale`). The truth's draw nu (m,) (chol(R) xi / sqrt(h)) becomes S(q_true) nu, a draw
    of R(q_true) / h, at the true markers; the filter's R_step (m, m) = R / h becomes S(q_est)
    R_step S(q_est), at the markers it believes in. Nothing changes when every k is 0."""
    m = growth.shape[0]
    grows = False
    for a in range(m):
        if growth[a, 1] != 0.0:
            grows = True
    if not grows:
        return
    s_est = np.empty(m)
    for a in range(m):
        d0, k = growth[a, 0], growth[a, 1]
        nu[a] *= noise_scale(q_true[0], q_true[1], true_markers[a, 0], true_markers[a, 1], d0, k)
        s_est[a] = noise_scale(q_est[0], q_est[1], est_markers[a, 0], est_markers[a, 1], d0, k)
    for a in range(m):
        for b in range(m):
            R_step[a, b] *= s_est[a] * s_est[b]


@jit
def true_pose(q_true: FloatArray, u: FloatArray, w: FloatArray, root_h: float, T: FloatArray,
              h: float) -> FloatArray:
    """Item 3: the true pose after the exact arc of u + w / sqrt(h) (heading wrapped), (3,)."""
    uw = np.empty(2)
    for i in range(2):
        uw[i] = u[i] + w[i] / root_h
    q_next, _ = _arc(
        q_true, T[0, 0] * uw[0] + T[0, 1] * uw[1], T[1, 0] * uw[0] + T[1, 1] * uw[1], h
    )
    q_next[2] = wrap(q_next[2])
    return q_next


@jit
def outcome(M: FloatArray, u: FloatArray, h: float, speed_s: float, z: FloatArray,
            after: StepState) -> StepResult:
    """Item 6 and the status of a step that ran to its end: the energy sqrt(u^T M u) h, and
    ``NOT_FINITE`` when the truth, the mean or a covariance of ``after`` is not finite."""
    Mu = _mv(M, u)
    energy = math.sqrt(u[0] * Mu[0] + u[1] * Mu[1]) * h
    status = OK
    ok_all = finite(after.q_true) and finite(after.mean) and finite(after.P)
    if not (ok_all and finite(after.P_cons) and finite(after.P_act)):
        status = NOT_FINITE
    return StepResult(status, h, speed_s, energy, u, z, after)


@jit
def step(
    ctrl: FloatArray, spec: StepSpec, state: StepState, xi_w: FloatArray, xi_z: FloatArray
) -> StepResult:
    """One closed-loop step (module docstring, items 1-6).

    Parameters
    ----------
    ctrl : (N, 2) control points; spec : the run's fixed inputs; state : the step's start;
    xi_w : (2,), xi_z : (m,) standard normal draws.

    Returns
    -------
    A :class:`StepResult`. With a status other than ``OK`` the step stopped where it found the
    problem and its ``state`` is the input (``NOT_FINITE``: the outputs).
    """
    T, M, markers, models = spec.T, spec.M, spec.markers, spec.models
    V, V_filter = spec.V, spec.V_filter
    s, q_true, mean, P, P_cons, P_act = state
    m = markers.shape[0]
    z = np.full(m, np.nan)
    ok, speed_s, u, h, ds, root_h, w, nu, R_step = flat_inputs(ctrl, spec, s, xi_w, xi_z)
    if not ok:
        return StepResult(SINGULAR_PATH, 0.0, speed_s, 0.0, u, z, state)
    q_next = true_pose(q_true, u, w, root_h, T, h)
    # prediction on the filter's arc
    Q_true = _process_noise(mean[2], T, V, h)
    Q_filter = _process_noise(mean[2], T, V_filter, h)
    mean_pred, F = _arc(mean, T[0, 0] * u[0] + T[0, 1] * u[1], T[1, 0] * u[0] + T[1, 1] * u[1], h)
    P_pred = _predict(P, F, Q_filter)
    P_cons_pred = _predict(P_cons, F, Q_true)
    P_act_pred = _predict(P_act, F, Q_true)
    grow_noise(spec.growth, markers, markers, q_next, mean_pred, nu, R_step)
    # measurement and update: z from the truth, H and the innovation at the prediction
    H = np.zeros((m, 3))
    innovation = np.empty(m)
    for i in range(m):
        code = models[i]
        true = measurement_row(code, q_next[0], q_next[1], q_next[2], markers[i, 0],
                               markers[i, 1])
        pred = measurement_row(code, mean_pred[0], mean_pred[1], mean_pred[2], markers[i, 0],
                               markers[i, 1])
        if not (true[0] and pred[0]):
            return StepResult(SINGULAR_MEASUREMENT, h, speed_s, 0.0, u, z, state)
        z[i] = true[1] + nu[i]
        innovation[i] = z[i] - pred[1]
        if is_angle(code):
            z[i] = wrap(z[i])
            innovation[i] = wrap(innovation[i])
        H[i, 0] = pred[2]
        H[i, 1] = pred[3]
        H[i, 2] = pred[4]
    ok, K = _gain(P_pred, H, R_step)
    ok_cons, K_cons = _gain(P_cons_pred, H, R_step)
    if not (ok and ok_cons):
        return StepResult(NOT_POSITIVE_DEFINITE, h, speed_s, 0.0, u, z, state)
    correction = _mv(K, innovation)
    mean_next = np.empty(3)
    for i in range(3):
        mean_next[i] = mean_pred[i] + correction[i]
    mean_next[2] = wrap(mean_next[2])
    P_next = _joseph(P_pred, H, R_step, K)
    P_cons_next = _joseph(P_cons_pred, H, R_step, K_cons)
    P_act_next = _joseph(P_act_pred, H, R_step, K)
    after = StepState(min(1.0, s + ds), q_next, mean_next, P_next, P_cons_next, P_act_next)
    return outcome(M, u, h, speed_s, z, after)

"""Information measures along a planned path and their exact gradients (reference version).

Everything is written in the path parameter s (fixed knots, s in [0, 1]) with the timing law of
constant forward speed v, ``dt/ds = |gamma'(s)| / v``. Multiplying *every* term of eq. (7) by dt/ds
(the paper's eq. (11) scales only the measurement term) gives, for Y = P^{-1},

    dY/ds = -Y A_s - A_s^T Y + c H^T R^{-1} H - Y Q_s Y,                       (eq. 7 in s)
    A_s = (dt/ds) A = [[0, 0, -y'], [0, 0, x'], [0, 0, 0]],   c = |gamma'| / v,
    Q_s = (dt/ds) B V B^T = (1/v) [[W11 g' g'^T / |g'|, W12 g'], [W12 g'^T, W22 |g'|]],

with g = gamma(s), g' = gamma'(s) and W = T V T^T. The observability Gramian (eqs. 3-4, W = R^{-1})
is integrated the same way: dS/ds = A_s S, S(s_t) = I, dG/ds = c S^T H^T R^{-1} H S.

Both are integrated with classical RK4 on a fixed grid of ``n_steps`` over [s_t, 1], and their
derivatives with respect to every control-point coordinate are propagated through the *same*
scheme (forward sensitivities, eq. 19): the result is the exact derivative of the discrete
solution. Parameters are ordered p = (x_1 .. x_N, y_1 .. y_N).

The augmented state. With ``PathModel.slots`` the state is q = (x, y, theta, l_1 .. l_k),
n = 3 + 2k, the l_j the positions of markers whose positions are estimated (static: their rows
of A_s and Q_s are zero). A measurement row depends on the pose and on p - l of its marker, so
its row over the landmark's columns is minus its position columns (every model of
:mod:`sensectl.core.sensors`): H_n = [H_pose, 0 .. -H_p .. 0]; the rows of one marker (a
range-bearing sensor's two) share its landmark's columns. Every matrix below is then
n x n (A_s and Q_s embedded in the pose block), and :func:`marginal` gives the information of a
block b of the state, the inverse of the block P_bb of P = Y^{-1} (the Schur complement of Y).
With no landmark, n = 3 and everything is the paper's.

This module is the readable reference the tests trust; ``sensectl.core.kernels`` holds the
compiled production versions, tested against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensectl.core import bspline, sensors
from sensectl.core.types import FloatArray


@dataclass(frozen=True)
class PathModel:
    """What the information integrals need to know about robot, sensor and noise.

    Attributes
    ----------
    markers : (m, 2) marker positions.
    R_inv : (m, m) inverse measurement-noise intensity.
    W : (2, 2) T V T^T, the actuation-noise intensity on (v, omega).
    speed : constant forward speed v.
    models : (m,) each marker's sensor model (codes of ``sensectl.core.sensors.NAMES``);
        None: every marker a squared range (the paper's).
    slots : (m,) each row's landmark slot j (its marker's position is the state's entries
        3 + 2j, 4 + 2j, and ``markers`` holds its current estimate), -1 for a known marker;
        () none: the paper's n = 3. Rows of one marker share its slot.
    growth : (m, 2) each row's noise growth (d0 [m], k), R_a(q) = R_a (1 + d_a^2 / d0^2)^k
        with d_a the distance to its marker; None: constant noise (the paper's). The rows are
        then whitened (``sensors.reference_rows``): H^T R(q)^-1 H is the information of the
        rows H / s at the constant R, s = (1 + d^2 / d0^2)^(k/2).
    """

    markers: FloatArray
    R_inv: FloatArray
    W: FloatArray
    speed: float
    models: tuple[int, ...] | None = None
    slots: tuple[int, ...] = ()
    growth: FloatArray | None = None

    @property
    def codes(self) -> tuple[int, ...]:
        return self.models if self.models is not None else (0,) * self.markers.shape[0]

    @property
    def n(self) -> int:
        """The state's dimension, 3 + 2 (number of estimated landmarks)."""
        return 3 + 2 * (max(self.slots, default=-1) + 1)


# --------------------------------------------------------------------------------------------
# Path samples and their tangents
# --------------------------------------------------------------------------------------------


def rk4_nodes(s_t: float, n_steps: int) -> tuple[FloatArray, float]:
    """All RK4 evaluation points on [s_t, 1] (nodes and midpoints), shape (2 n + 1,), and h."""
    h = (1.0 - s_t) / n_steps
    return np.asarray(s_t + 0.5 * h * np.arange(2 * n_steps + 1), dtype=np.float64), h


def _tangents(basis: FloatArray) -> FloatArray:
    """d(point)/dp for p = (x_1..x_N, y_1..y_N): (n_pts, N) -> (n_pts, 2N, 2)."""
    n_pts, n_ctrl = basis.shape
    out = np.zeros((n_pts, 2 * n_ctrl, 2))
    out[:, :n_ctrl, 0] = basis
    out[:, n_ctrl:, 1] = basis
    return out


def path_samples(
    ctrl: FloatArray, knots: FloatArray, degree: int, s: FloatArray, n_der: int
) -> tuple[list[FloatArray], list[FloatArray]]:
    """gamma^(k)(s) (n_pts, 2) and their parameter tangents (n_pts, 2N, 2) for k = 0..n_der."""
    basis = bspline.dense_basis(knots, degree, np.asarray(s, dtype=float), n_der)
    return [basis[k] @ ctrl for k in range(n_der + 1)], [
        _tangents(basis[k]) for k in range(n_der + 1)
    ]


# --------------------------------------------------------------------------------------------
# Right-hand sides and their directional derivatives
# --------------------------------------------------------------------------------------------


def _a_s(gd: FloatArray, n: int = 3) -> FloatArray:
    """A_s for one point (n, n) or for stacked tangents (..., 2) -> (..., n, n)."""
    A = np.zeros(gd.shape[:-1] + (n, n))
    A[..., 0, 2] = -gd[..., 1]
    A[..., 1, 2] = gd[..., 0]
    return A


def _pose(g: FloatArray, gd: FloatArray) -> FloatArray:
    return np.array([g[0], g[1], np.arctan2(gd[1], gd[0])])


def state_rows(q: FloatArray, model: PathModel) -> tuple[FloatArray, FloatArray, FloatArray]:
    """h (m,), H (m, n) over the whole state and dH/dq (m, n, 3) along the pose q (3,).

    The pose columns are the models' rows (``sensors.reference_rows``); a row of an estimated
    landmark has minus its position columns in the landmark's (h depends on p - l), so have
    their derivatives.
    """
    h, H3, dH3 = sensors.reference_rows(q, model.markers, model.codes, model.growth)
    m = model.markers.shape[0]
    H = np.zeros((m, model.n))
    dH = np.zeros((m, model.n, 3))
    H[:, :3] = H3
    dH[:, :3, :] = dH3
    for row, slot in enumerate(model.slots):
        if slot < 0:
            continue
        col = 3 + 2 * slot
        H[row, col : col + 2] = -H3[row, :2]
        dH[row, col : col + 2, :] = -dH3[row, :2, :]
    return h, H, dH


def measurement_information(g: FloatArray, gd: FloatArray, model: PathModel) -> FloatArray:
    """I = H^T R^{-1} H at the pose (g, atan2(g')) of the path sample (g (2,), g' (2,)), (n, n)."""
    _, H, _ = state_rows(_pose(g, gd), model)
    return np.asarray(H.T @ model.R_inv @ H)


def _measurement_information_dot(
    g: FloatArray, gd: FloatArray, gdot: FloatArray, gddot: FloatArray, model: PathModel
) -> FloatArray:
    """dI/dp along the path sample's tangents gdot, gddot (P, 2), shape (P, n, n).

    dI/dq_k = dH_k^T R^-1 H + H^T R^-1 dH_k with dH_k = dH/dq_k, and q = (g, atan2(g')), so
    dtheta = (x' dy' - y' dx') / |g'|^2.
    """
    _, H, dH = state_rows(_pose(g, gd), model)
    dI = np.einsum("aik,ab,bj->kij", dH, model.R_inv, H)  # (3, n, n): k, i, j
    dI = dI + np.transpose(dI, (0, 2, 1))
    theta_dot = (gd[0] * gddot[:, 1] - gd[1] * gddot[:, 0]) / (gd @ gd)
    qdot = np.column_stack([gdot, theta_dot])  # (P, 3)
    return np.asarray(np.einsum("pk,kij->pij", qdot, dI))


def noise_term(gd: FloatArray, model: PathModel) -> FloatArray:
    """Q_s = (dt/ds) B V B^T at heading tangent g' (2,), shape (n, n) (zero off the pose)."""
    W = model.W
    n = float(np.hypot(gd[0], gd[1]))
    Q = np.zeros((model.n, model.n))
    Q[:2, :2] = W[0, 0] * np.outer(gd, gd) / n
    Q[:2, 2] = W[0, 1] * gd
    Q[2, :2] = W[0, 1] * gd
    Q[2, 2] = W[1, 1] * n
    return Q / model.speed


def _noise_term_dot(gd: FloatArray, gddot: FloatArray, model: PathModel) -> FloatArray:
    W = model.W
    n = float(np.hypot(gd[0], gd[1]))
    ndot = gddot @ gd / n  # (P,)
    outer = np.einsum("pi,j->pij", gddot, gd)
    Q = np.zeros((gddot.shape[0], model.n, model.n))
    Q[:, :2, :2] = W[0, 0] * (
        (outer + np.transpose(outer, (0, 2, 1))) / n
        - np.outer(gd, gd)[None] * (ndot / n**2)[:, None, None]
    )
    Q[:, :2, 2] = W[0, 1] * gddot
    Q[:, 2, :2] = W[0, 1] * gddot
    Q[:, 2, 2] = W[1, 1] * ndot
    return Q / model.speed


def riccati_rhs(Y: FloatArray, g: FloatArray, gd: FloatArray, model: PathModel) -> FloatArray:
    """dY/ds of eq. (7) written in s (module docstring), shape (n, n)."""
    A = _a_s(gd, model.n)
    c = float(np.hypot(gd[0], gd[1])) / model.speed
    Q = noise_term(gd, model)
    return -Y @ A - A.T @ Y + c * measurement_information(g, gd, model) - Y @ Q @ Y


def _riccati_rhs_dot(
    Y: FloatArray,
    Yd: FloatArray,
    g: FloatArray,
    gd: FloatArray,
    gdot: FloatArray,
    gddot: FloatArray,
    model: PathModel,
) -> FloatArray:
    """Directional derivatives of :func:`riccati_rhs` (eq. 19), shape (P, n, n)."""
    A = _a_s(gd, model.n)
    Ad = _a_s(gddot, model.n)
    n = float(np.hypot(gd[0], gd[1]))
    c = n / model.speed
    cdot = gddot @ gd / (n * model.speed)
    HRH = measurement_information(g, gd, model)
    Q = noise_term(gd, model)
    Qd = _noise_term_dot(gd, gddot, model)
    AdT = np.transpose(Ad, (0, 2, 1))
    return (
        -Yd @ A
        - Y @ Ad
        - AdT @ Y
        - A.T @ Yd
        + cdot[:, None, None] * HRH
        + c * _measurement_information_dot(g, gd, gdot, gddot, model)
        - Yd @ Q @ Y
        - Y @ Qd @ Y
        - Y @ Q @ Yd
    )


# --------------------------------------------------------------------------------------------
# CRE information and the observability Gramian, with sensitivities
# --------------------------------------------------------------------------------------------


def cre_information(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    Y_t: FloatArray,
    model: PathModel,
    n_steps: int,
) -> tuple[FloatArray, FloatArray]:
    """P^{-1}(1) propagated from ``Y_t`` = P^{-1}(s_t) by eq. (7), and its gradient (eq. 19).

    Returns
    -------
    Y : ndarray, shape (n, n)
    dY : ndarray, shape (2N, n, n)
        dY / dp, p = (x_1 .. x_N, y_1 .. y_N).
    """
    s, h = rk4_nodes(s_t, n_steps)
    (g, gd), (gt, gdt) = path_samples(ctrl, knots, degree, s, 1)
    P = 2 * ctrl.shape[0]
    Y = np.array(Y_t, dtype=float)
    dY = np.zeros((P, model.n, model.n))

    def f(i: int, Yi: FloatArray, dYi: FloatArray) -> tuple[FloatArray, FloatArray]:
        return (
            riccati_rhs(Yi, g[i], gd[i], model),
            _riccati_rhs_dot(Yi, dYi, g[i], gd[i], gt[i], gdt[i], model),
        )

    for k in range(n_steps):
        i0, im, i1 = 2 * k, 2 * k + 1, 2 * k + 2
        k1, d1 = f(i0, Y, dY)
        k2, d2 = f(im, Y + 0.5 * h * k1, dY + 0.5 * h * d1)
        k3, d3 = f(im, Y + 0.5 * h * k2, dY + 0.5 * h * d2)
        k4, d4 = f(i1, Y + h * k3, dY + h * d3)
        Y = Y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        dY = dY + h / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4)
    return 0.5 * (Y + Y.T), 0.5 * (dY + np.transpose(dY, (0, 2, 1)))


def cre_information_ivp(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    Y_t: FloatArray,
    model: PathModel,
    rtol: float = 1e-10,
    atol: float = 1e-10,
) -> FloatArray:
    """P^{-1}(1) by an adaptive integrator (scipy ``solve_ivp``, Radau), the accuracy reference."""
    from scipy.integrate import solve_ivp  # imported here: a run never needs it

    def rhs(s: float, y: FloatArray) -> FloatArray:
        (g, gd), _ = path_samples(ctrl, knots, degree, np.array([s]), 1)
        return riccati_rhs(y.reshape(model.n, model.n), g[0], gd[0], model).ravel()

    sol = solve_ivp(
        rhs, (s_t, 1.0), np.asarray(Y_t, float).ravel(), method="Radau", rtol=rtol, atol=atol
    )
    Y = sol.y[:, -1].reshape(model.n, model.n)
    return np.asarray(0.5 * (Y + Y.T))


def observability_gramian(
    ctrl: FloatArray,
    knots: FloatArray,
    degree: int,
    s_t: float,
    model: PathModel,
    n_steps: int,
) -> tuple[FloatArray, FloatArray]:
    """Observability Gramian G_o(s_t, 1) of eqs. (3)-(4) with W = R^{-1}, and its gradient.

    Returns
    -------
    G : ndarray, shape (n, n)
    dG : ndarray, shape (2N, n, n)
    """
    s, h = rk4_nodes(s_t, n_steps)
    (g, gd), (gt, gdt) = path_samples(ctrl, knots, degree, s, 1)
    P = 2 * ctrl.shape[0]
    n = model.n
    S = np.eye(n)
    G = np.zeros((n, n))
    dS = np.zeros((P, n, n))
    dG = np.zeros((P, n, n))

    def f(
        i: int, Si: FloatArray, dSi: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        A = _a_s(gd[i], n)
        Ad = _a_s(gdt[i], n)
        norm = float(np.hypot(gd[i][0], gd[i][1]))
        c = norm / model.speed
        cdot = gdt[i] @ gd[i] / (norm * model.speed)
        HRH = measurement_information(g[i], gd[i], model)
        HRHd = _measurement_information_dot(g[i], gd[i], gt[i], gdt[i], model)
        SdT = np.transpose(dSi, (0, 2, 1))
        fS = A @ Si
        fdS = Ad @ Si + A @ dSi
        fG = c * Si.T @ HRH @ Si
        fdG = cdot[:, None, None] * (Si.T @ HRH @ Si) + c * (
            SdT @ HRH @ Si + Si.T @ HRHd @ Si + Si.T @ HRH @ dSi
        )
        return fS, fdS, fG, fdG

    for k in range(n_steps):
        i0, im, i1 = 2 * k, 2 * k + 1, 2 * k + 2
        a1, b1, c1, e1 = f(i0, S, dS)
        a2, b2, c2, e2 = f(im, S + 0.5 * h * a1, dS + 0.5 * h * b1)
        a3, b3, c3, e3 = f(im, S + 0.5 * h * a2, dS + 0.5 * h * b2)
        a4, b4, c4, e4 = f(i1, S + h * a3, dS + h * b3)
        S = S + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        dS = dS + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        G = G + h / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4)
        dG = dG + h / 6.0 * (e1 + 2 * e2 + 2 * e3 + e4)
    return 0.5 * (G + G.T), 0.5 * (dG + np.transpose(dG, (0, 2, 1)))


# --------------------------------------------------------------------------------------------
# Schatten norm (eq. 9)
# --------------------------------------------------------------------------------------------


def schatten(M: FloatArray, mu: float) -> float:
    """||M||_mu = (sum_i lambda_i^mu)^(1/mu) of a symmetric positive-definite M (eq. 9).

    For mu << -1 a smooth under-approximation of lambda_min: n^(1/mu) lambda_min <= ||M||_mu
    <= lambda_min (E-optimal as mu -> -inf); mu = -1 is 1 / tr M^-1 (A-optimal); mu = 0 is
    det(M)^(1/n), the limit (D-optimal). Computed with the smallest eigenvalue factored out (no
    overflow).
    """
    lam = np.linalg.eigvalsh(M)
    if mu == 0.0:
        return float(np.exp(np.mean(np.log(lam))))
    lmin = lam[0]
    return float(lmin * np.sum((lam / lmin) ** mu) ** (1.0 / mu))


def schatten_gradient(M: FloatArray, dM: FloatArray, mu: float) -> tuple[float, FloatArray]:
    """||M||_mu and its gradient for dM = dM/dp of shape (P, n, n).

    d||M||_mu/dp = (sum lambda^mu)^(1/mu - 1) sum_i lambda_i^(mu-1) v_i^T (dM/dp) v_i
    (the paper's printed expression is garbled; this is the chain rule with
    d lambda_i / dp = v_i^T (dM/dp) v_i for distinct eigenvalues). mu = 0:
    d det(M)^(1/n) / dp = (det(M)^(1/n) / n) sum_i v_i^T (dM/dp) v_i / lambda_i.
    """
    lam, vec = np.linalg.eigh(M)
    dlam = np.einsum("ik,pij,jk->pk", vec, dM, vec)  # (P, n)
    if mu == 0.0:
        value = float(np.exp(np.mean(np.log(lam))))
        return value, dlam @ (value / (lam.size * lam))
    lmin = lam[0]
    ratio = lam / lmin
    total = np.sum(ratio**mu)
    value = float(lmin * total ** (1.0 / mu))
    # weights w_i = (sum lambda^mu)^(1/mu-1) lambda_i^(mu-1), scaled to avoid overflow
    weights = total ** (1.0 / mu - 1.0) * ratio ** (mu - 1.0)
    return value, dlam @ weights


# --------------------------------------------------------------------------------------------
# The information of a block of the state (the marginal information)
# --------------------------------------------------------------------------------------------


def marginal(M: FloatArray, block: tuple[int, ...]) -> FloatArray:
    """The information of the state block b that M = P^{-1} (n, n) holds: S = (P_bb)^{-1},
    the Schur complement of M's other block, shape (|b|, |b|); M itself when b is the whole
    state."""
    if len(block) == M.shape[0]:
        return np.asarray(M[np.ix_(block, block)])
    P = np.linalg.inv(M)
    return np.asarray(np.linalg.inv(P[np.ix_(block, block)]))


def marginal_gradient(
    M: FloatArray, dM: FloatArray, block: tuple[int, ...]
) -> tuple[FloatArray, FloatArray]:
    """:func:`marginal` S and its derivatives for dM (P, n, n): dS = S E^T P dM P E S with P =
    M^{-1} and E the block's columns of the identity (from d(X^{-1}) = -X^{-1} dX X^{-1},
    twice); shapes (|b|, |b|) and (P, |b|, |b|)."""
    S = marginal(M, block)
    if len(block) == M.shape[0]:
        return S, np.asarray(dM[:, block][:, :, block])
    G = np.linalg.inv(M)[:, block] @ S  # P E S, (n, |b|)
    return S, np.asarray(np.einsum("ia,pij,jb->pab", G, dM, G))

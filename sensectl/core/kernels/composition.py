"""The strict-priority composition of Sec. IV (eqs. 14, 18 and onwards), compiled.

Reference: ``tasks.prioritized_velocity`` (numpy's ``pinv``); the tests compare.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]
#: Singular values <= RCOND * s_max are truncated (numpy's ``pinv`` rule).
RCOND = 1e-8
#: A task whose projected Jacobian has max |.| <= DROP_TOL * max(max |J|, 1) is dropped.
DROP_TOL = 1e-10


@jit
def small_pinv(A: FloatArray, k: int, rcond: float, out: FloatArray) -> None:
    """Moore-Penrose pseudo-inverse of the first k rows of A (k x n, k small) into out[:, :k].

    One-sided (Hestenes) Jacobi: plane rotations U^T A = W until the rows of W are orthogonal,
    so that A = U diag(sigma) V^T with sigma_a = |w_a| and v_a = w_a / sigma_a (accurate to
    rounding, like LAPACK's SVD). Singular values <= rcond * sigma_max are truncated, numpy's
    ``pinv`` rule: A^+ = sum_{sigma_a > cut} w_a u_a^T / sigma_a^2.
    """
    n = A.shape[1]
    Wm = np.empty((k, n))
    U = np.zeros((k, k))
    for a in range(k):
        U[a, a] = 1.0
        for b in range(n):
            Wm[a, b] = A[a, b]
    for _ in range(60):
        rotated = False
        for a in range(k - 1):
            for b in range(a + 1, k):
                al = 0.0
                be = 0.0
                ga = 0.0
                for e in range(n):
                    al += Wm[a, e] * Wm[a, e]
                    be += Wm[b, e] * Wm[b, e]
                    ga += Wm[a, e] * Wm[b, e]
                if abs(ga) <= 1e-15 * math.sqrt(al * be) or ga == 0.0:
                    continue
                rotated = True
                zeta = (be - al) / (2.0 * ga)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for e in range(n):
                    wa = Wm[a, e]
                    wb = Wm[b, e]
                    Wm[a, e] = cs * wa - sn * wb
                    Wm[b, e] = sn * wa + cs * wb
                for e in range(k):
                    ua = U[e, a]
                    ub = U[e, b]
                    U[e, a] = cs * ua - sn * ub
                    U[e, b] = sn * ua + cs * ub
        if not rotated:
            break
    sig2 = np.empty(k)
    smax = 0.0
    for a in range(k):
        acc = 0.0
        for e in range(n):
            acc += Wm[a, e] * Wm[a, e]
        sig2[a] = acc
        smax = max(smax, math.sqrt(acc))
    cut = rcond * smax
    for e in range(n):
        for c in range(k):
            out[e, c] = 0.0
    for a in range(k):
        if math.sqrt(sig2[a]) > cut:
            for e in range(n):
                w = Wm[a, e] / sig2[a]
                for c in range(k):
                    out[e, c] += w * U[c, a]


@jit
def prioritized(
    J_all: FloatArray, xdot_all: FloatArray, rows: IntArray, rcond: float, drop_tol: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """u_r and N_r of the strict-priority recursion (see ``tasks.prioritized_velocity``).

    Task i occupies rows rows[i] .. rows[i+1]-1 of J_all (K, n) and xdot_all (K,). A task whose
    projected Jacobian J_i N_{i-1} has max |.| <= drop_tol max(max |J_i|, 1) is dropped; the
    pseudo-inverse truncates singular values <= rcond s_max (numpy's rule; closed form for one
    row, one-sided Jacobi SVD otherwise: :func:`small_pinv`).

    Returns u (n,), N (n, n) and kept (r,).
    """
    n = J_all.shape[1]
    n_tasks = rows.shape[0] - 1
    u = np.zeros(n)
    N = np.eye(n)
    kept = np.zeros(n_tasks, dtype=np.bool_)
    k_max = 0
    for ti in range(n_tasks):
        k_max = max(k_max, rows[ti + 1] - rows[ti])
    JN = np.empty((k_max, n))
    pinv = np.empty((n, k_max))
    resid = np.empty(k_max)
    for ti in range(n_tasks):
        r0 = rows[ti]
        k = rows[ti + 1] - r0
        # JN = J_i N_{i-1}, and the drop test on max |J N| against max(max |J|, 1)
        jmax = 0.0
        jnmax = 0.0
        for a in range(k):
            for b in range(n):
                acc = 0.0
                for e in range(n):
                    acc += J_all[r0 + a, e] * N[e, b]
                JN[a, b] = acc
                jmax = max(jmax, abs(J_all[r0 + a, b]))
                jnmax = max(jnmax, abs(acc))
        if jnmax <= drop_tol * max(jmax, 1.0):
            continue
        if k == 1:
            sig2 = 0.0
            for b in range(n):
                sig2 += JN[0, b] * JN[0, b]
            keep = math.sqrt(sig2) > rcond * math.sqrt(sig2)
            for b in range(n):
                pinv[b, 0] = JN[0, b] / sig2 if keep else 0.0
        else:
            small_pinv(JN, k, rcond, pinv)
        # u += pinv (xdot - J u);  N -= pinv JN, symmetrised
        for a in range(k):
            acc = xdot_all[r0 + a]
            for e in range(n):
                acc -= J_all[r0 + a, e] * u[e]
            resid[a] = acc
        for b in range(n):
            acc = 0.0
            for a in range(k):
                acc += pinv[b, a] * resid[a]
            u[b] += acc
        for b in range(n):
            for e in range(n):
                acc = 0.0
                for a in range(k):
                    acc += pinv[b, a] * JN[a, e]
                N[b, e] -= acc
        for b in range(n):
            for e in range(b + 1, n):
                v = 0.5 * (N[b, e] + N[e, b])
                N[b, e] = v
                N[e, b] = v
        kept[ti] = True
    return u, N, kept


def prioritized_velocity(
    tasks: Sequence[tuple[FloatArray, FloatArray]],
    gradient: FloatArray | None,
    n: int,
    rcond: float = RCOND,
    drop_tol: float = DROP_TOL,
) -> tuple[FloatArray, FloatArray, list[bool]]:
    """Compiled equivalent of ``tasks.prioritized_velocity`` (same arguments, same returns).

    Parameters
    ----------
    tasks : sequence of (J, xdot) with J of shape (k, n) and xdot of shape (k,), highest first.
    gradient : (n,) or None, the lowest-priority ascent direction.
    n : number of optimisation variables.

    Returns
    -------
    u : ndarray, shape (n,); N : ndarray, shape (n, n); kept : list of bool.
    """
    Js = [np.atleast_2d(np.asarray(J, dtype=np.float64)) for J, _ in tasks]
    xs = [np.atleast_1d(np.asarray(x, dtype=np.float64)) for _, x in tasks]
    rows = np.zeros(len(Js) + 1, dtype=np.int64)
    rows[1:] = np.cumsum([J.shape[0] for J in Js])
    J_all = np.ascontiguousarray(np.vstack(Js)) if Js else np.zeros((0, n))
    x_all = np.ascontiguousarray(np.concatenate(xs)) if xs else np.zeros(0)
    u, N, kept = prioritized(J_all, x_all, rows, float(rcond), float(drop_tol))
    if gradient is not None:
        u = u + N @ gradient
    return u, N, [bool(k) for k in kept]

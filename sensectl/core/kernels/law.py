"""One update of the prioritised task law (Sec. IV), compiled: what ``planners.law_step`` runs.

Reference: the composition of ``tasks.coherency``, ``tasks.regularity`` (+ ``tasks.keep_out``),
``tasks.energy`` and ``tasks.prioritized_velocity`` (``tests/unit/test_kernels.py`` compares
update by update).
"""

from __future__ import annotations

import math

import numpy as np

from sensectl.core._jit import jit
from sensectl.core.angles import wrap
from sensectl.core.kernels.composition import DROP_TOL, RCOND, prioritized
from sensectl.core.kernels.quadrature import coherency_jacobian, keep_out_terms, quadrature_terms
from sensectl.core.kernels.specs import LawSettings, LawSettingsArg, SplineArg, SplineSpec
from sensectl.core.types import FloatArray


@jit
def law(
    ctrl: FloatArray,
    spline: SplineArg,
    s_t: float,
    q_hat: FloatArray,
    energy_left: float,
    settings: LawSettingsArg,
    info_gradient: FloatArray,
    info_value: float,
    use_information: bool,
) -> tuple[FloatArray, FloatArray, float, float, bool, bool, bool]:
    """Advance the control points by one planner period under the prioritised law.

    Tasks, highest first, each with xdot_i = -K_i o_i: coherency o_1 = q_gamma - q_hat (heading
    wrapped, eqs. 13-14), regularity U while U > 0 (eqs. 15-18, plus the keep-out barrier B
    around the markers ``settings.avoid`` when there are any, o_2 = U + B; the rate saturated,
    xdot_2 = -min(K_2 o_2, c |grad o_2|) with c = ``regularity_speed_cap``), energy
    o_3 = E(x_c, s_t, 1) - energy_left (Sec. IV-C); then, if ``use_information``, the ascent
    period K_4 N_3 grad J / J of log J in their null space (Sec. IV-D), capped in norm at
    ``step_cap`` times the fraction of the budget left (near the end of the path a fixed-size
    move of the last control points kinks the short remaining path and overspends the budget).

    Parameters
    ----------
    ctrl : (N, 2). spline, settings : the specs (or their plain tuples, see :mod:`.specs`).
    q_hat : (3,). energy_left : E_bar minus the energy spent so far.
    info_gradient : (2N,) dJ/dp (ignored unless ``use_information``). info_value : J > 0.

    Returns
    -------
    new_ctrl : (N, 2); o1 : (3,); U (o_2: with the keep-out barrier, if any); o3; kept flags
    of (coherency, regularity, energy).
    """
    spline = SplineSpec(*spline)
    settings = LawSettings(*settings)
    knots = spline.knots
    degree = spline.degree
    T_inv = settings.T_inv
    M = settings.M
    delta_min = settings.delta_min
    delta_max = settings.delta_max
    gl_x = settings.gl_x
    gl_w = settings.gl_w
    gain_coherency = settings.gain_coherency
    gain_regularity = settings.gain_regularity
    gain_energy = settings.gain_energy
    period = settings.period
    gain_information = settings.gain_information
    step_cap = settings.step_cap
    energy_budget = settings.energy_budget
    n_ctrl = ctrl.shape[0]
    n = 2 * n_ctrl
    q, J1 = coherency_jacobian(ctrl, knots, degree, s_t)
    o1 = np.empty(3)
    for a in range(3):
        o1[a] = q[a] - q_hat[a]
    o1[2] = wrap(o1[2])
    E, dE, U, dU = quadrature_terms(
        ctrl, knots, degree, s_t, T_inv, M, delta_min, delta_max, gl_x, gl_w, True, True
    )
    B = 0.0
    if settings.avoid.shape[0] > 0:
        # the keep-out barrier joins the regularity potential (same task, same saturation);
        # skipped without singular markers, so that U and dU stay bit for bit the paper's
        B = keep_out_terms(ctrl, knots, degree, s_t, settings.avoid, settings.keep_out, gl_x,
                           gl_w, dU)
        U += B
    o3 = E - energy_left
    active = U > 0.0
    n_rows = 5 if active else 4
    J_all = np.empty((n_rows, n))
    xdot = np.empty(n_rows)
    rows = np.empty(4 if active else 3, dtype=np.int64)
    for a in range(3):
        for b in range(n):
            J_all[a, b] = J1[a, b]
        xdot[a] = -gain_coherency * o1[a]
    rows[0] = 0
    rows[1] = 3
    r = 3
    if active:
        grad_norm2 = 0.0
        for b in range(n):
            J_all[r, b] = dU[b]
            grad_norm2 += dU[b] * dU[b]
        # saturated: -min(K2 U, c |grad U|), so that the task alone moves the control points at
        # most c [m/s]; U grows without bound as |gamma'| nears delta_min, and one explicit
        # step of -K2 U would then overshoot by metres
        xdot[r] = -min(gain_regularity * U, settings.regularity_speed_cap * math.sqrt(grad_norm2))
        r += 1
        rows[2] = r
    for b in range(n):
        J_all[r, b] = dE[b]
    xdot[r] = -gain_energy * o3
    rows[rows.shape[0] - 1] = r + 1
    u, N, kept = prioritized(J_all, xdot, rows, RCOND, DROP_TOL)
    if B > 0.0 and kept[1]:
        u = _cap_task_2(J_all, xdot, u, settings.regularity_speed_cap)
    # step = period u (+ the capped ascent period K_4 N_3 grad J / J)
    step = np.empty(n)
    for b in range(n):
        step[b] = period * u[b]
    if use_information:
        scale = period * gain_information
        ascent = np.empty(n)
        norm2 = 0.0
        for b in range(n):
            acc = 0.0
            for e in range(n):
                acc += N[b, e] * (info_gradient[e] / info_value)
            ascent[b] = scale * acc
            norm2 += ascent[b] * ascent[b]
        norm = math.sqrt(norm2)
        # the cap shrinks with the budget left: near the end of the path a fixed-size move of
        # the last control points kinks the short remaining path and overspends the budget
        cap = step_cap * min(1.0, max(0.0, energy_left / energy_budget))
        shrink = cap / norm if norm > cap else 1.0
        for b in range(n):
            step[b] += ascent[b] * shrink
    new_ctrl = np.empty((n_ctrl, 2))
    for j in range(n_ctrl):
        new_ctrl[j, 0] = ctrl[j, 0] + step[j]
        new_ctrl[j, 1] = ctrl[j, 1] + step[n_ctrl + j]
    k_reg = kept[1] if active else False
    return new_ctrl, o1, U, o3, kept[0], k_reg, kept[kept.shape[0] - 1]


@jit
def _cap_task_2(J_all: FloatArray, xdot: FloatArray, u: FloatArray, cap: float) -> FloatArray:
    """u with what task 2 (row 3 of the five) adds to it capped at ``cap`` [m/s] in norm.

    Applied while the keep-out barrier is active. Its gradient comes mostly from the nodes
    next to s_t, which the coherency task pins: J_2 N_1 is then small beside J_2 u_1, and
    (J_2 N_1)^+ (xdot_2 - J_2 u_1) can move the control points by metres however the rate is
    saturated. The change that task 2 makes, u - u', u' the composition without it, is scaled
    down to ``cap`` (the rate's saturation c): the task alone moves the points at most c.
    """
    n = J_all.shape[1]
    J_wo = np.empty((4, n))
    xdot_wo = np.empty(4)
    for a in range(3):
        for b in range(n):
            J_wo[a, b] = J_all[a, b]
        xdot_wo[a] = xdot[a]
    for b in range(n):
        J_wo[3, b] = J_all[4, b]
    xdot_wo[3] = xdot[4]
    rows_wo = np.empty(3, dtype=np.int64)
    rows_wo[0] = 0
    rows_wo[1] = 3
    rows_wo[2] = 4
    u_wo, _, _ = prioritized(J_wo, xdot_wo, rows_wo, RCOND, DROP_TOL)
    norm2 = 0.0
    for b in range(n):
        norm2 += (u[b] - u_wo[b]) * (u[b] - u_wo[b])
    norm = math.sqrt(norm2)
    if not norm > cap:
        return u
    shrink = cap / norm
    out = np.empty(n)
    for b in range(n):
        out[b] = u_wo[b] + (u[b] - u_wo[b]) * shrink
    return out

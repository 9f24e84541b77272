"""Sensor models: how a marker is measured (h, H), one module each, registered by name.

=====================  ======================================  ==================  ===========
name                   h                                       R units             depends on
=====================  ======================================  ==================  ===========
``squared_range``      (x - m_x)^2 + (y - m_y)^2 (eq. 20)      m^4 s               position
``range``              |p - m|                                 m^2 s               position
``bearing``            atan2(m_y - y, m_x - x)                 rad^2 s             position
``relative_bearing``   atan2(m_y - y, m_x - x) - theta         rad^2 s             pose
=====================  ======================================  ==================  ===========

A *sensor* measures a marker by one row of a model or, for the compound sensors of
:data:`COMPOUND`, by several: ``range_bearing`` gives a range row and a world-frame bearing row
per marker, ``range_relative_bearing`` a range and a robot-frame bearing (the common SLAM
landmark sensor); its noise is the 2 x 2 diagonal block of R, one intensity per row in that
row's units. :func:`expand` turns the markers' sensors into rows; everything downstream
(the EKF, the kernels) sees rows.

(:mod:`.row` says what a model module provides.) A run gives every marker a model (the codes
of :data:`NAMES`, an int array beside the marker positions). The compiled EKF step and the
information kernels call :func:`measurement_row` with a marker's code; :func:`information`
assembles, at one point of a path, the measurement information I = H^T R^-1 H (3 x 3, eq. 7)
and its derivatives dI/dq_j, whatever the models, so the kernels need no change for a new one.

Markers whose positions are estimated (the augmented state of :mod:`sensectl.core.kernels.
state`, the paper's future work) use the same rows: every model here measures the pose against
p - m, so dh/dm = -dh/dp and a landmark's columns of H are minus its position columns.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit_inline
from sensectl.core.sensors import bearing, range_, relative_bearing, squared_range
from sensectl.core.sensors.row import Row
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]

#: The registered models; a model's code is its index.
MODELS = (squared_range, range_, bearing, relative_bearing)
NAMES: tuple[str, ...] = tuple(m.NAME for m in MODELS)
#: Whether each code's measurement is an angle (its innovation is wrapped).
ANGLES: tuple[bool, ...] = tuple(m.ANGLE for m in MODELS)
#: The units of each code's entry of R (a continuous-time intensity).
NOISE_UNITS: tuple[str, ...] = tuple(m.NOISE_UNITS for m in MODELS)
#: Whether each code's measurement is singular at the marker (ranges, bearings).
SINGULAR: tuple[bool, ...] = tuple(m.SINGULAR_AT_MARKER for m in MODELS)
#: Whether each code's measurement depends on the heading theta.
HEADING: tuple[bool, ...] = tuple(m.DEPENDS_ON_HEADING for m in MODELS)
#: The codes, as the compiled dispatch :func:`measurement_row` names them.
SQUARED_RANGE, RANGE, BEARING, RELATIVE_BEARING = tuple(
    MODELS.index(m) for m in (squared_range, range_, bearing, relative_bearing)
)


#: The compound sensors: each marker measured by one row of each of these models, in order.
COMPOUND: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "range_bearing": ("range", "bearing"),
    "range_relative_bearing": ("range", "relative_bearing"),
})
#: Every sensor a marker may have: the row models and the compound sensors.
SENSOR_NAMES: tuple[str, ...] = NAMES + tuple(COMPOUND)


def row_models(sensor: str) -> tuple[str, ...]:
    """The models of the rows by which ``sensor`` measures one marker."""
    return COMPOUND.get(sensor, (sensor,))


def expand(sensors: Sequence[str]) -> tuple[IntArray, IntArray]:
    """The measurement rows of markers measured by ``sensors`` (one per marker): each row's
    model code (r,) and the index of its marker (r,), the rows of a marker consecutive."""
    row_codes: list[int] = []
    owner: list[int] = []
    for marker, sensor in enumerate(sensors):
        for model in row_models(sensor):
            row_codes.append(NAMES.index(model))
            owner.append(marker)
    return np.array(row_codes, dtype=np.int64), np.array(owner, dtype=np.int64)


def codes(names: Sequence[str]) -> IntArray:
    """The codes of model names (one per marker), shape (m,)."""
    return np.array([NAMES.index(n) for n in names], dtype=np.int64)


@jit_inline
def measurement_row(code: int, x: float, y: float, theta: float, mx: float, my: float) -> Row:
    """The :data:`~sensectl.core.sensors.row.Row` of model ``code`` at q = (x, y, theta) for
    the marker (mx, my)."""
    if code == SQUARED_RANGE:
        return squared_range.row(x, y, theta, mx, my)
    if code == RANGE:
        return range_.row(x, y, theta, mx, my)
    if code == BEARING:
        return bearing.row(x, y, theta, mx, my)
    return relative_bearing.row(x, y, theta, mx, my)


@jit_inline
def grown_row(code: int, x: float, y: float, theta: float, mx: float, my: float, d0: float,
              k: float) -> Row:
    """:func:`measurement_row` whitened for noise that grows with the distance d to the marker,
    R(q) = R (1 + d^2 / d0^2)^k: with s = (1 + d^2 / d0^2)^(k/2), H R(q)^-1 H^T is the
    information of the row H / s at the constant R, and d(H_u / s)/dq_j = (dH_u/dq_j -
    H_u dln s/dq_j) / s with dln s/dx = k (x - m_x) / (d0^2 + d^2) (the same in y; s does not
    depend on theta). h is left as it is. k = 0 (no growth) returns the row itself."""
    row = measurement_row(code, x, y, theta, mx, my)
    if k == 0.0:
        return row
    ok, h, h0, h1, h2, d00, d01, d02, d10, d11, d12, d20, d21, d22 = row
    ex = x - mx
    ey = y - my
    a = d0 * d0 + ex * ex + ey * ey
    inv = (a / (d0 * d0)) ** (-0.5 * k)
    lx = k * ex / a
    ly = k * ey / a
    return (ok, h, h0 * inv, h1 * inv, h2 * inv,
            (d00 - h0 * lx) * inv, (d01 - h0 * ly) * inv, d02 * inv,
            (d10 - h1 * lx) * inv, (d11 - h1 * ly) * inv, d12 * inv,
            (d20 - h2 * lx) * inv, (d21 - h2 * ly) * inv, d22 * inv)


@jit_inline
def noise_scale(x: float, y: float, mx: float, my: float, d0: float, k: float) -> float:
    """s = (1 + d^2 / d0^2)^(k/2), the growth of a row's noise standard deviation at distance
    d = |(x, y) - (m_x, m_y)| (R(q) = s R s); 1 when k = 0."""
    if k == 0.0:
        return 1.0
    ex = x - mx
    ey = y - my
    value: float = (1.0 + (ex * ex + ey * ey) / (d0 * d0)) ** (0.5 * k)
    return value


@jit_inline
def depends_on_heading(code: int) -> bool:
    """Whether model ``code``'s measurement depends on theta (its module's
    ``DEPENDS_ON_HEADING``): then H_theta may be non-zero and I is not confined to the position
    block; otherwise theta may be given any value, and H_theta = 0 with dH/dtheta = 0."""
    return HEADING[code]


def singular_at_marker(code: int) -> bool:
    """Whether model ``code``'s measurement is singular at the marker: ranges and bearings
    (|H| or dH/dq unbounded as the robot nears it), not the paper's squared range (smooth)."""
    return SINGULAR[int(code)]


def singular_mask(models: IntArray) -> NDArray[np.bool_]:
    """Which markers (one code each, shape (m,)) are singular at the marker, shape (m,): the
    markers the pre-planning NLP and the law's keep-out barrier keep paths away from."""
    return np.array([singular_at_marker(int(c)) for c in models], dtype=bool).reshape(-1)


def singular_markers(markers: FloatArray, models: IntArray) -> FloatArray:
    """The positions (k, 2) of the markers of :func:`singular_mask` (k = 0: none)."""
    return np.ascontiguousarray(
        np.asarray(markers, dtype=np.float64).reshape(-1, 2)[singular_mask(models)]
    )


@jit_inline
def store_row(row: Row, a: int, Hs: FloatArray, dHs: FloatArray) -> bool:
    """Hs[a] (3,) = the row's H and dHs[a, i, k] = dH_i/dq_k (q: x, y, theta) of a
    :data:`~sensectl.core.sensors.row.Row`; returns whether the measurement is defined there."""
    ok, _, h0, h1, h2, d00, d01, d02, d10, d11, d12, d20, d21, d22 = row
    Hs[a, 0] = h0
    Hs[a, 1] = h1
    Hs[a, 2] = h2
    dHs[a, 0, 0] = d00
    dHs[a, 0, 1] = d01
    dHs[a, 0, 2] = d02
    dHs[a, 1, 0] = d10
    dHs[a, 1, 1] = d11
    dHs[a, 1, 2] = d12
    dHs[a, 2, 0] = d20
    dHs[a, 2, 1] = d21
    dHs[a, 2, 2] = d22
    return ok


@jit_inline
def is_angle(code: int) -> bool:
    """Whether model ``code`` measures an angle (its module's ``ANGLE``: the innovation is
    wrapped)."""
    return ANGLES[code]


#: How :func:`information` assembles I: every pair of markers (any R^-1), one rank-one term per
#: marker (diagonal R^-1), or that confined to the position block (no heading dependence).
PAIRS, DIAGONAL, DIAGONAL_POSITION = 0, 1, 2


def assembly(models: IntArray, R_inv: FloatArray, growth: FloatArray | None = None) -> int:
    """The cheapest exact assembly of I for these markers (:data:`PAIRS` ...): PAIRS for a
    full R or for noise that grows (any k of ``growth`` (m, 2) non-zero)."""
    if np.count_nonzero(R_inv - np.diag(np.diag(R_inv))):
        return PAIRS
    if growth is not None and np.any(np.asarray(growth)[:, 1] != 0.0):
        return PAIRS
    if any(depends_on_heading(int(c)) for c in models):
        return DIAGONAL
    return DIAGONAL_POSITION


@jit_inline
def information(
    x: float, y: float, theta: float, markers: FloatArray, models: IntArray, R_inv: FloatArray,
    variant: int, Hs: FloatArray, dHs: FloatArray, out: FloatArray, growth: FloatArray,
) -> bool:
    """I = H^T R^-1 H and dI/dq_j (j = x, y, theta) at q = (x, y, theta).

    Writes ``out`` (4, 6): row 0 the six unique entries of I (00, 01, 02, 11, 12, 22), rows
    1-3 those of dI/dx, dI/dy, dI/dtheta. ``variant`` (:func:`assembly`): :data:`PAIRS` sums
    every pair of markers, with ``Hs`` (m, 3) and ``dHs`` (m, 3, 3) as scratch;
    :data:`DIAGONAL` one rank-one term per marker, kept in registers; :data:`DIAGONAL_POSITION`
    that in the position block only. Returns False when a marker's measurement is singular
    there. Pass ``variant`` as a constant where speed matters (the kernels do): one branch is
    then compiled, and numba inlines the three at once into much slower code (measured 3x).
    ``growth`` (m, 2): each row's (d0, k) of :func:`grown_row` (k = 0: constant noise), read
    by :data:`PAIRS` only: noise that grows takes that assembly (:func:`assembly`), so the
    diagonal ones keep the constant noise's code and speed.
    """
    if variant == PAIRS:
        ok = _information_pairs(x, y, theta, markers, models, R_inv, Hs, dHs, out, growth)
    elif variant == DIAGONAL:
        ok = _information_diagonal(x, y, theta, markers, models, R_inv, out)
    else:
        ok = _information_diagonal_position(x, y, markers, models, R_inv, out)
    return ok  # one return: numba inlines early returns inside callers' loops into slow code


@jit_inline
def _information_pairs(
    x: float, y: float, theta: float, markers: FloatArray, models: IntArray, R_inv: FloatArray,
    Hs: FloatArray, dHs: FloatArray, out: FloatArray, growth: FloatArray,
) -> bool:
    """:func:`information` for any R^-1: every pair of markers."""
    m = markers.shape[0]
    ok_all = True
    for a in range(m):
        row = grown_row(models[a], x, y, theta, markers[a, 0], markers[a, 1], growth[a, 0],
                        growth[a, 1])
        ok_all = store_row(row, a, Hs, dHs) and ok_all
    for k in range(4):
        for e in range(6):
            out[k, e] = 0.0
    for a in range(m):
        for b in range(m):
            r = R_inv[a, b]
            e = 0
            for i in range(3):
                for j in range(i, 3):
                    # I_ij += r H_ai H_bj over every pair (a, b): (H^T R^-1 H)_ij
                    out[0, e] += r * Hs[a, i] * Hs[b, j]
                    for k in range(3):
                        out[1 + k, e] += r * (dHs[a, i, k] * Hs[b, j] + Hs[a, i] * dHs[b, j, k])
                    e += 1
    return ok_all


@jit_inline
def _information_diagonal(
    x: float, y: float, theta: float, markers: FloatArray, models: IntArray, R_inv: FloatArray,
    out: FloatArray,
) -> bool:
    """:func:`information` for a diagonal R^-1: I = sum_a r_a H_a H_a^T, each term's
    derivative r_a (dH_a,k H_a^T + H_a dH_a,k^T), everything in scalars."""
    i00 = i01 = i02 = i11 = i12 = i22 = 0.0
    x00 = x01 = x02 = x11 = x12 = x22 = 0.0
    y00 = y01 = y02 = y11 = y12 = y22 = 0.0
    t00 = t01 = t02 = t11 = t12 = t22 = 0.0
    ok_all = True
    for a in range(markers.shape[0]):
        ok, _, h0, h1, h2, d00, d01, d02, d10, d11, d12, d20, d21, d22 = measurement_row(
            models[a], x, y, theta, markers[a, 0], markers[a, 1]
        )
        ok_all = ok_all and ok
        r = R_inv[a, a]
        g0 = r * h0
        g1 = r * h1
        g2 = r * h2
        i00 += g0 * h0
        i01 += g0 * h1
        i02 += g0 * h2
        i11 += g1 * h1
        i12 += g1 * h2
        i22 += g2 * h2
        # d(H H^T)_ij / dq_k = dH_i/dq_k H_j + H_i dH_j/dq_k, with dH_i/dq_k = d_ik
        x00 += 2.0 * g0 * d00
        x01 += g0 * d10 + g1 * d00
        x02 += g0 * d20 + g2 * d00
        x11 += 2.0 * g1 * d10
        x12 += g1 * d20 + g2 * d10
        x22 += 2.0 * g2 * d20
        y00 += 2.0 * g0 * d01
        y01 += g0 * d11 + g1 * d01
        y02 += g0 * d21 + g2 * d01
        y11 += 2.0 * g1 * d11
        y12 += g1 * d21 + g2 * d11
        y22 += 2.0 * g2 * d21
        t00 += 2.0 * g0 * d02
        t01 += g0 * d12 + g1 * d02
        t02 += g0 * d22 + g2 * d02
        t11 += 2.0 * g1 * d12
        t12 += g1 * d22 + g2 * d12
        t22 += 2.0 * g2 * d22
    _store(out, 0, i00, i01, i02, i11, i12, i22)
    _store(out, 1, x00, x01, x02, x11, x12, x22)
    _store(out, 2, y00, y01, y02, y11, y12, y22)
    _store(out, 3, t00, t01, t02, t11, t12, t22)
    return ok_all


@jit_inline
def _information_diagonal_position(
    x: float, y: float, markers: FloatArray, models: IntArray, R_inv: FloatArray,
    out: FloatArray,
) -> bool:
    """:func:`_information_diagonal` when no marker's measurement depends on theta: H_theta = 0
    and dH/dtheta = 0, so only the position block of I and of dI/dx, dI/dy is non-zero.

    (One return, at the end: numba inlines a function with early returns in a loop into much
    slower code, measured 5x.)"""
    ok_all = True
    i00 = i01 = i11 = 0.0
    x00 = x01 = x11 = 0.0
    y00 = y01 = y11 = 0.0
    for a in range(markers.shape[0]):
        ok, _, h0, h1, _, d00, d01, _, d10, d11, _, _, _, _ = measurement_row(
            models[a], x, y, 0.0, markers[a, 0], markers[a, 1]
        )
        ok_all = ok_all and ok
        r = R_inv[a, a]
        g0 = r * h0
        g1 = r * h1
        i00 += g0 * h0
        i01 += g0 * h1
        i11 += g1 * h1
        x00 += 2.0 * g0 * d00
        x01 += g0 * d10 + g1 * d00
        x11 += 2.0 * g1 * d10
        y00 += 2.0 * g0 * d01
        y01 += g0 * d11 + g1 * d01
        y11 += 2.0 * g1 * d11
    _store(out, 0, i00, i01, 0.0, i11, 0.0, 0.0)
    _store(out, 1, x00, x01, 0.0, x11, 0.0, 0.0)
    _store(out, 2, y00, y01, 0.0, y11, 0.0, 0.0)
    _store(out, 3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return ok_all


@jit_inline
def _store(
    out: FloatArray, k: int, s00: float, s01: float, s02: float, s11: float, s12: float,
    s22: float,
) -> None:
    out[k, 0] = s00
    out[k, 1] = s01
    out[k, 2] = s02
    out[k, 3] = s11
    out[k, 4] = s12
    out[k, 5] = s22


def reference_rows(
    q: FloatArray, markers: FloatArray, models: Sequence[int], growth: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """numpy reference: h (m,), H (m, 3), dH/dq (m, 3, 3) with each marker's model; with
    ``growth`` (m, 2) of (d0, k) per row, H and dH/dq of the rows whitened as
    :func:`grown_row` does (H / s, s = (1 + d^2 / d0^2)^(k/2), differentiated)."""
    m = markers.shape[0]
    h, H, dH = np.empty(m), np.empty((m, 3)), np.empty((m, 3, 3))
    q = np.asarray(q, float)
    for a, code in enumerate(models):
        ha, Ha, dHa = MODELS[int(code)].reference(q, markers[a : a + 1])
        h[a], H[a], dH[a] = ha[0], Ha[0], dHa[0]
        if growth is not None and growth[a, 1] != 0.0:
            d0, k = growth[a]
            e = q[:2] - markers[a]
            scale = (1.0 + e @ e / d0**2) ** (0.5 * k)
            dlog = np.array([*(k * e / (d0**2 + e @ e)), 0.0])  # d ln s / dq
            dH[a] = (dH[a] - np.outer(H[a], dlog)) / scale
            H[a] = H[a] / scale
    return h, H, dH

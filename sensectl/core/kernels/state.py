"""The augmented state q = (x, y, theta, l_1 .. l_k) as the compiled kernels see it: its spec and
the per-node measurement information over the whole state, compiled.

A marker whose position is estimated is a *landmark* of the state: its two coordinates follow
the pose's three, slot j at 3 + 2j (n = 3 + 2k; ``StateSpec.slots`` gives each measurement
row its marker's slot, the rows of one marker, a range-bearing sensor's two, sharing it; -1 a
known marker). Landmarks are static
(their rows of A_s and of Q_s are zero) and a marker's measurement depends on the pose and on
p - l, so its row over the landmark's columns is minus its position columns (every model of
:mod:`sensectl.core.sensors`); so are their derivatives along the pose. Reference:
``information.state_rows`` and ``information.measurement_information``.

Storage. A symmetric n x n matrix of the kernels is kept as its pose columns (n, 3) (rows 3..
hold the landmark-pose block, rows 0..2 the pose block) and its landmark block (2k, 2k). The
measurement information c I (I = H^T R^-1 H) is zero in the landmark block except where R^-1
couples two landmarks' rows (the 2 x 2 diagonal blocks when R is diagonal): ``pairs`` lists
those (slot j, slot l), both orders, and only they are read. Per node, :func:`state_nodes`
keeps ``par`` and ``dpar`` of :mod:`.horizon` (the pose block of c I and of c dI/dx, c dI/dy,
c dI/dtheta), ``CP`` (n_nodes, n, 3), the pose columns of c I, and ``CL`` (n_nodes, len(pairs),
2, 2), its landmark blocks; the landmark rows of c dI/dq are taken again from the measurement
rows when the cotangents need them (:func:`state_cotangents`): storing them (3 n^2 per node)
made the kernels' tables outgrow the caches, and the allocator's trimming of them cost more
than the arithmetic. The kernels allocate their large tables (CP, the stage states, the
cotangents' pose columns) as one block: C's allocator returns a freed block below twice the
largest one it has seen to the heap without trimming it, so the next call finds it (measured:
separate tables of n >= 11 spent half of each call in page faults).
A node where a marker's measurement is singular holds NaN.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sensectl.core._jit import jit, jit_inline
from sensectl.core.kernels.horizon import CDT, CDX, CDY, CI, DX, DY, INV_N2, horizon_nodes
from sensectl.core.kernels.specs import InformationSpec, SplineSpec
from sensectl.core.sensors import grown_row, store_row
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]

#: The most columns a marker's row touches: the pose's three and its landmark's two.
ROW_WIDTH = 5


class StateSpec(NamedTuple):
    """What the general-n kernels add to :class:`~.specs.InformationSpec`.

    slots (m,): each measurement row's landmark slot j (its marker's position, which
    ``InformationSpec.markers`` then holds as its current estimate, is states 3 + 2j, 4 + 2j),
    -1 for a known marker (slots 0 .. k - 1; the rows of one marker share one); block (n_b,):
    the states whose marginal information the criterion measures (sorted, distinct; all n of
    them: the whole information matrix).
    """

    slots: IntArray
    block: IntArray


StateArg = StateSpec | tuple[Any, ...]


def state_size(slots: IntArray) -> int:
    """n = 3 + 2 k for the k landmarks of the rows' ``slots``."""
    slots = np.asarray(slots, dtype=np.int64)
    return 3 + 2 * (int(slots.max()) + 1 if slots.size else 0)


def row_slots(owner: IntArray, estimated: IntArray) -> IntArray:
    """Each row's slot (m,) for rows of the markers ``owner`` (m,) (:func:`sensectl.core.
    sensors.expand`), when the markers ``estimated`` (k,) (in the state's order) are
    landmarks."""
    slot_of = {int(marker): j for j, marker in enumerate(np.asarray(estimated).tolist())}
    return np.array([slot_of.get(int(a), -1) for a in np.asarray(owner).tolist()],
                    dtype=np.int64)


@jit_inline
def _landmark_count(slots: IntArray) -> int:
    """k, the number of landmark slots."""
    k = 0
    for a in range(slots.shape[0]):
        k = max(k, slots[a] + 1)
    return k


@jit_inline
def _path_point(ctrl: FloatArray, span: IntArray, B: FloatArray, i: int) -> tuple[float, float]:
    """gamma(s_i) from the basis samples of :func:`.spline.sample_basis`."""
    n_basis = B.shape[2]
    base = span[i] - (n_basis - 1)
    gx = 0.0
    gy = 0.0
    for j in range(n_basis):
        gx += B[i, 0, j] * ctrl[base + j, 0]
        gy += B[i, 0, j] * ctrl[base + j, 1]
    return gx, gy


@jit
def landmark_pairs(slots: IntArray, R_inv: FloatArray) -> IntArray:
    """The (slot j, slot l, row a, row b) of every pair of landmark rows, both orders, that
    R^-1 couples (a = b included when its entry is non-zero): where c I's landmark block may be
    non-zero."""
    m = slots.shape[0]
    count = 0
    for a in range(m):
        for b in range(m):
            if slots[a] >= 0 and slots[b] >= 0 and R_inv[a, b] != 0.0:
                count += 1
    pairs = np.empty((count, 4), np.int64)
    e = 0
    for a in range(m):
        for b in range(m):
            if slots[a] >= 0 and slots[b] >= 0 and R_inv[a, b] != 0.0:
                pairs[e, 0] = slots[a]
                pairs[e, 1] = slots[b]
                pairs[e, 2] = a
                pairs[e, 3] = b
                e += 1
    return pairs


@jit_inline
def _unpack(table: FloatArray, i: int, col: int, out: FloatArray) -> None:
    """out[:3, :3] = the symmetric 3 x 3 matrix stored at table[i, col : col + 6]."""
    e = col
    for a in range(3):
        for b in range(a, 3):
            out[a, b] = table[i, e]
            out[b, a] = table[i, e]
            e += 1


@jit_inline
def _rows(info: InformationSpec, needed: Any, gx: float, gy: float, theta: float,
          Hs: FloatArray, dHs: FloatArray) -> bool:
    """The pose values Hs[a] (3,) and derivatives dHs[a, u, q] = d H_u / d q (q: x, y, theta)
    of the measurement rows of the ``needed`` markers at the pose (gx, gy, theta)
    (:func:`sensectl.core.sensors.store_row`); a landmark's columns are -Hs[a, :2] (their
    derivatives -dHs[a, :2]). False where one is singular."""
    ok_all = True
    for a in range(info.markers.shape[0]):
        if needed[a]:
            row = grown_row(info.models[a], gx, gy, theta, info.markers[a, 0],
                            info.markers[a, 1], info.growth[a, 0], info.growth[a, 1])
            ok_all = store_row(row, a, Hs, dHs) and ok_all
    return ok_all


@jit
def needed_markers(slots: IntArray, R_inv: FloatArray) -> Any:
    """(m,) bool: the landmarks' rows and those R^-1 couples to one (the rows that the
    landmark rows of c I read)."""
    m = R_inv.shape[0]
    needed = np.zeros(m, np.bool_)
    for a in range(m):
        if slots[a] < 0:
            continue
        needed[a] = True
        for b in range(m):
            if R_inv[a, b] != 0.0:
                needed[b] = True
    return needed


@jit_inline
def _node_pose(ctrl: FloatArray, span: IntArray, B: FloatArray, par: FloatArray, i: int,
               inv_v: float) -> tuple[float, float, float, float]:
    """gamma(s_i), the heading atan2(y', x') and c = |gamma'| / v at node i."""
    gx, gy = _path_point(ctrl, span, B, i)
    dx = par[i, DX]
    dy = par[i, DY]
    return gx, gy, math.atan2(dy, dx), math.sqrt(dx * dx + dy * dy) * inv_v


@jit
def state_nodes(
    ctrl: FloatArray, spline: SplineSpec, s_t: float, n_steps: int, info: InformationSpec,
    slots: IntArray, pairs: IntArray, CP: FloatArray,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """span, B, par, dpar of :func:`.horizon.horizon_nodes`; fills CP (n_nodes, n, 3), the pose
    columns of c I at the 2 n_steps + 1 RK4 nodes over [s_t, 1], and returns CL (n_nodes,
    len(pairs), 2, 2), its landmark block's 2 x 2 blocks ``pairs`` (module docstring).

    The pose block is :func:`.horizon.horizon_nodes`'s (H's pose columns do not depend on what
    is estimated); only the landmarks' rows are computed here, from the landmarks' measurement
    rows and the rows R^-1 couples them to."""
    span, B, par, dpar = horizon_nodes(ctrl, spline, s_t, n_steps, info)
    m = info.markers.shape[0]
    k = _landmark_count(slots)
    n_nodes = span.shape[0]
    needed = needed_markers(slots, info.R_inv)
    Hs = np.zeros((m, 3))
    dHs = np.zeros((m, 3, 3))
    CL = np.zeros((n_nodes, pairs.shape[0], 2, 2))
    inv_v = 1.0 / info.speed
    for i in range(n_nodes):
        CP[i] = 0.0
        _unpack(par, i, CI, CP[i])
        if k == 0:
            continue
        gx, gy, theta, c = _node_pose(ctrl, span, B, par, i, inv_v)
        if not (_rows(info, needed, gx, gy, theta, Hs, dHs) and not math.isnan(par[i, CI])):
            CP[i] = np.nan
            CL[i] = np.nan
            continue
        for a in range(m):  # rows 3 + 2j + u of c I = c H^T R^-1 H: H's are -Hs[a, u]
            j = slots[a]
            if j < 0:
                continue
            for b in range(m):
                r = c * info.R_inv[a, b]
                if r == 0.0:
                    continue
                for u in range(2):
                    hu = -r * Hs[a, u]
                    for w in range(3):
                        CP[i, 3 + 2 * j + u, w] += hu * Hs[b, w]
        for e in range(pairs.shape[0]):
            a = pairs[e, 2]
            b = pairs[e, 3]
            r = c * info.R_inv[a, b]
            for u in range(2):
                for v in range(2):
                    CL[i, e, u, v] = r * Hs[a, u] * Hs[b, v]
    return span, B, par, dpar, CL


@jit
def state_tables(
    ctrl: FloatArray, spline: SplineSpec, s_t: float, info: InformationSpec, state: StateSpec,
    n: int, extra: int,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray,
           FloatArray, FloatArray]:
    """What both general-n kernels set up: the landmark ``pairs`` and :func:`state_nodes`'
    tables, with the large ones in one block (module docstring): CP (n_nodes, n, 3), the
    cotangents' pose columns (n_nodes, n, 3), zeroed, and ``extra`` more floats for the
    kernel's own (the stage states of CRE). Returns span, B, par, dpar, CP, CL, pairs, the
    cotangent table and the extra floats (extra,)."""
    n_nodes = 2 * info.n_steps + 1
    pairs = landmark_pairs(state.slots, info.R_inv)
    size = n_nodes * n * 3
    work = np.empty(2 * size + extra)
    CP = work[:size].reshape((n_nodes, n, 3))
    cotangents = work[size:2 * size].reshape((n_nodes, n, 3))
    cotangents[:, :, :] = 0.0
    span, B, par, dpar, CL = state_nodes(ctrl, spline, s_t, info.n_steps, info, state.slots,
                                         pairs, CP)
    return span, B, par, dpar, CP, CL, pairs, cotangents, work[2 * size:]


@jit_inline
def landmark_sum(YL: FloatArray, weight: FloatArray, CL: FloatArray, pairs: IntArray) -> None:
    """YL (2k, 2k) += sum_i weight[i] c I_i over the landmark blocks ``pairs``."""
    for i in range(CL.shape[0]):
        wi = weight[i]
        for e in range(pairs.shape[0]):
            j = 2 * pairs[e, 0]
            o = 2 * pairs[e, 1]
            for u in range(2):
                for v in range(2):
                    YL[j + u, o + v] += wi * CL[i, e, u, v]


@jit_inline
def _table_inner(L: FloatArray, table: FloatArray, i: int, col: int) -> float:
    """<L[:3, :3], S> for the symmetric S stored at table[i, col : col + 6]."""
    value: float = (L[0, 0] * table[i, col] + L[1, 1] * table[i, col + 3]
                    + L[2, 2] * table[i, col + 5] + (L[0, 1] + L[1, 0]) * table[i, col + 1]
                    + (L[0, 2] + L[2, 0]) * table[i, col + 2]
                    + (L[1, 2] + L[2, 1]) * table[i, col + 4])
    return value


@jit
def state_cotangents(
    LP: FloatArray, weight: FloatArray, LL: FloatArray, pairs: IntArray, ctrl: FloatArray,
    span: IntArray, B: FloatArray, par: FloatArray, dpar: FloatArray, CP: FloatArray,
    CL: FloatArray, info: InformationSpec, slots: IntArray, bar: FloatArray,
) -> None:
    """Add to bar (n_nodes, 4) = dJ/d(x, y, x', y') the measurement information's part.

    The summed cotangent of the stage terms <Lambda, c I> at node i is given by its pose
    columns LP[i] (n_nodes, n, 3) and by weight[i] LL, its landmark block (LL (2k, 2k) is the
    same at every stage: no stage touches it). As :func:`.horizon.information_cotangents` for
    n = 3: <L, c dI/dx>, <L, c dI/dy> along the position, <L, c dI/dtheta> along
    theta = atan2(y', x') and <L, c I> g' / |g'|^2 through c = |g'| / v. The pose block's
    c dI/dq are ``dpar``'s; the landmark rows' are taken from the measurement rows again
    (cheaper than storing them)."""
    m = info.markers.shape[0]
    k = _landmark_count(slots)
    n = LP.shape[1]
    needed = needed_markers(slots, info.R_inv)
    Hs = np.zeros((m, 3))
    dHs = np.zeros((m, 3, 3))
    inv_v = 1.0 / info.speed
    for i in range(LP.shape[0]):
        L = LP[i]
        wl = weight[i]
        t = _table_inner(L, par, i, CI)
        gx = _table_inner(L, dpar, i, CDX)
        gy = _table_inner(L, dpar, i, CDY)
        gt = _table_inner(L, dpar, i, CDT)
        if k > 0:
            for a in range(3, n):  # the landmark-pose block, twice
                t += 2.0 * (L[a, 0] * CP[i, a, 0] + L[a, 1] * CP[i, a, 1] + L[a, 2] * CP[i, a, 2])
            for e in range(pairs.shape[0]):
                j = 2 * pairs[e, 0]
                o = 2 * pairs[e, 1]
                t += wl * (LL[j, o] * CL[i, e, 0, 0] + LL[j, o + 1] * CL[i, e, 0, 1]
                           + LL[j + 1, o] * CL[i, e, 1, 0] + LL[j + 1, o + 1] * CL[i, e, 1, 1])
            px, py, theta, c = _node_pose(ctrl, span, B, par, i, inv_v)
            if not _rows(info, needed, px, py, theta, Hs, dHs):
                gx = np.nan
                gy = np.nan
                gt = np.nan
            else:
                for a in range(m):
                    j = slots[a]
                    if j < 0:
                        continue
                    for b in range(m):
                        r = c * info.R_inv[a, b]
                        if r == 0.0:
                            continue
                        for u in range(2):
                            row = 3 + 2 * j + u
                            hu = -Hs[a, u]
                            for w in range(3):
                                lw = 2.0 * r * L[row, w]
                                hw = Hs[b, w]
                                gx += lw * (hu * dHs[b, w, 0] - dHs[a, u, 0] * hw)
                                gy += lw * (hu * dHs[b, w, 1] - dHs[a, u, 1] * hw)
                                gt += lw * (hu * dHs[b, w, 2] - dHs[a, u, 2] * hw)
                for e in range(pairs.shape[0]):
                    jj = pairs[e, 0]
                    oo = pairs[e, 1]
                    a = pairs[e, 2]
                    b = pairs[e, 3]
                    r = wl * c * info.R_inv[a, b]
                    for u in range(2):
                        hu = Hs[a, u]
                        for v in range(2):
                            lv = r * LL[2 * jj + u, 2 * oo + v]
                            hv = Hs[b, v]
                            gx += lv * (hu * dHs[b, v, 0] + dHs[a, u, 0] * hv)
                            gy += lv * (hu * dHs[b, v, 1] + dHs[a, u, 1] * hv)
                            gt += lv * (hu * dHs[b, v, 2] + dHs[a, u, 2] * hv)
        dx = par[i, DX]
        dy = par[i, DY]
        inv_n2 = par[i, INV_N2]
        bar[i, 0] += gx
        bar[i, 1] += gy
        bar[i, 2] += (t * dx - gt * dy) * inv_n2
        bar[i, 3] += (t * dy + gt * dx) * inv_n2


@jit
def assemble(P: FloatArray, LB: FloatArray) -> FloatArray:
    """The symmetric (n, n) matrix of pose columns P (n, 3) and landmark block LB (2k, 2k)."""
    n = P.shape[0]
    M = np.empty((n, n))
    for a in range(n):
        for j in range(3):
            value = 0.5 * (P[a, j] + P[j, a]) if a < 3 else P[a, j]
            M[a, j] = value
            M[j, a] = value
    for a in range(3, n):
        for b in range(3, n):
            M[a, b] = 0.5 * (LB[a - 3, b - 3] + LB[b - 3, a - 3])
    return M

"""Which rows of a plot a viewer needs: Ramer-Douglas-Peucker simplification of time series.

A recorded plot leaves out the rows that the straight line between their kept neighbours draws
within :data:`PLOT_TOLERANCE` of each series' range (a pixel of a plot 1000 pixels high), so
that a smooth series keeps a tenth of its rows or fewer and a noisy one nearly all, every kept
value unchanged. Pure numerics (numpy, and numba for the recursion, compiled on first use); no
viewer SDK: :mod:`sensectl.recording.rerun` draws what this keeps.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import cast

import numpy as np
from numpy.typing import NDArray

from sensectl.core.types import FloatArray

__all__ = ["PLOT_TOLERANCE", "as_columns", "simplify"]

#: A plot leaves out the rows a straight line through their kept neighbours draws within this
#: fraction of the series' range (:func:`simplify`): a pixel of a plot 1000 pixels high.
PLOT_TOLERANCE = 1e-3


def simplify(
    t: FloatArray, values: FloatArray, tolerance: float = PLOT_TOLERANCE
) -> NDArray[np.int64]:
    """The rows of a plot to draw: Ramer-Douglas-Peucker on the values, over time.

    Keeps the first and the last row, every row with a non-finite value and its neighbours, and
    the fewest others the recursive split needs for the straight lines between kept rows to
    pass within ``tolerance`` times the series' range (of its finite values) of every row left
    out, in each series. A constant series keeps its first and last row; a noisy one nearly
    every row.

    A segment between kept rows splits at its row farthest from the chord (the first on a tie;
    for a segment whose ends share a time, from its first row's values), the distance being the
    largest over the series in units of their ranges; a segment with a NaN distance (a NaN
    time) is not split. The recursion runs compiled (:func:`_rdp_kernel`: numba, cached on
    disk, loaded on the first call).

    Parameters
    ----------
    t : ndarray, shape (rows,)
        Non-decreasing times (the plot's horizontal axis).
    values : ndarray, shape (rows,) or (rows, k)
        The series, one per column.

    Returns
    -------
    ndarray, shape (kept,)
        Increasing row indices.
    """
    t = np.ascontiguousarray(t, dtype=np.float64)
    v = as_columns(values)
    if t.shape != v.shape[:1]:
        raise ValueError(f"simplify: {t.shape[0]} times for {v.shape[0]} rows")
    finite = np.asarray(np.isfinite(v).all(axis=1), dtype=bool)
    keep: NDArray[np.bool_] = ~finite
    keep[1:] |= ~finite[1:] | ~finite[:-1]
    keep[:-1] |= ~finite[1:]
    if len(keep):
        keep[[0, -1]] = True
    if keep.all() or not finite.any():
        return np.flatnonzero(keep).astype(np.int64)
    if v.shape[1] == 0:
        raise ValueError("simplify: no series")
    span = np.ptp(v[finite], axis=0)
    u = np.ascontiguousarray(v / np.where(span > 0, span, 1.0))  # in units of each range
    _rdp_kernel()(t, u, keep, float(tolerance))
    return np.flatnonzero(keep).astype(np.int64)


#: The one signature :func:`_rdp_kernel` compiles (eagerly: no other is ever compiled).
_RDP_SIGNATURE = "void(float64[::1], float64[:, ::1], boolean[::1], float64)"


@functools.cache
def _rdp_kernel() -> Callable[[FloatArray, FloatArray, NDArray[np.bool_], float], None]:
    """:func:`_rdp_split` compiled, on first use (``import numba`` stays off this module's
    import, as the SDKs stay off ``sensectl.recording``'s).

    ``cache=True`` (on disk, ``NUMBA_CACHE_DIR``: ~0.5 s to compile once, a few ms to load in
    each process); ``error_model="numpy"``; and, unlike the core's kernels
    (``sensectl.core._jit``), ``fastmath=False``: no fused multiply-adds, so that every distance
    rounds as numpy's ``u[a] + w * (u[b] - u[a])`` does and the kept rows never depend on the
    compiler.
    """
    import numba as nb

    jit = nb.njit(_RDP_SIGNATURE, cache=True, error_model="numpy", fastmath=False)
    return cast(Callable[[FloatArray, FloatArray, NDArray[np.bool_], float], None], jit(_rdp_split))


def _rdp_split(t: FloatArray, u: FloatArray, keep: NDArray[np.bool_], tolerance: float) -> None:
    """Ramer-Douglas-Peucker in place (:func:`simplify`, compiled by :func:`_rdp_kernel`).

    Splits every segment between consecutive rows of ``keep`` (both finite: a non-finite row's
    neighbours are kept) at its row farthest from the chord, if farther than ``tolerance``,
    and the two halves the same way (an explicit stack), setting ``keep`` at each split.

    Parameters
    ----------
    t : ndarray, shape (rows,)
    u : ndarray, shape (rows, k)
        The series, in units of their ranges.
    keep : ndarray of bool, shape (rows,)
        The rows kept so far, with the first and the last.
    """
    n, k = u.shape
    stack = np.empty((n, 2), dtype=np.int64)  # open segments, disjoint: fewer than n
    top = 0
    a = 0
    for b in range(1, n):
        if keep[b]:
            if b - a > 1:
                stack[top, 0], stack[top, 1] = a, b
                top += 1
            a = b
    while top > 0:
        top -= 1
        a, b = stack[top, 0], stack[top, 1]
        dt = t[b] - t[a]
        farthest, at, nan = -1.0, -1, False
        for i in range(a + 1, b):
            w = (t[i] - t[a]) / dt if dt > 0 else 0.0
            deviation = -1.0
            for j in range(k):
                d = abs(u[i, j] - (u[a, j] + w * (u[b, j] - u[a, j])))
                if d != d:  # a NaN distance: the segment is not split
                    nan = True
                    break
                deviation = max(deviation, d)
            if nan:
                break
            if deviation > farthest:  # strictly: the first row of the largest distance
                farthest, at = deviation, i
        if nan or not farthest > tolerance:
            continue
        keep[at] = True
        if at - a > 1:
            stack[top, 0], stack[top, 1] = a, at
            top += 1
        if b - at > 1:
            stack[top, 0], stack[top, 1] = at, b
            top += 1


def as_columns(values: FloatArray) -> FloatArray:
    """Series as columns: shape (rows,) -> (rows, 1), (rows, k) as is."""
    v = np.asarray(values, dtype=np.float64)
    return v[:, None] if v.ndim == 1 else v

"""The numba decorators of every compiled function in :mod:`sensectl.core` (one place for the
compile options).

``cache=True``: compiled once, loaded from numba's on-disk cache afterwards.
``error_model="numpy"``: a division by zero (a singular path, |gamma'| = 0) yields inf/nan, which
the closed loop catches as non-finite numbers, instead of raising ZeroDivisionError.
``fastmath={"contract"}``: fused multiply-adds only, no reassociation, so results stay within
rounding of the numpy references.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba as nb

_F = TypeVar("_F", bound=Callable[..., Any])

_OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy", "fastmath": {"contract"}}


def jit(fn: _F) -> _F:
    """``numba.njit`` with the options above."""
    return cast(_F, nb.njit(**_OPTIONS)(fn))


def jit_inline(fn: _F) -> _F:
    """:func:`jit`, inlined at numba IR level: the small hot helpers, and degree-generic bodies,
    whose loops unroll when the call site passes the constant degree 3."""
    return cast(_F, nb.njit(inline="always", **_OPTIONS)(fn))

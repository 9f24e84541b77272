"""The numba decorators of every compiled function in :mod:`sensectl.core` (one place for the
compile options).

Every compiled function must set these options explicitly: numba compiles a function that does
not set an option with the option of its first *caller*, and caches that. A B-spline routine
first compiled for a kernel (fused multiply-adds) and one first compiled for the numpy
reference (none) round differently, so without explicit options the numbers of a run depended on
which code had filled numba's cache first (``tests/unit/test_compile_options.py``).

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


def options() -> dict[str, Any]:
    """The options above, as keywords of ``numba.njit``: a new dict (and ``fastmath`` set) per
    call, so the module holds no mutable state (numba keeps the set it is given)."""
    return {"cache": True, "error_model": "numpy", "fastmath": {"contract"}}


def jit(fn: _F) -> _F:
    """``numba.njit`` with the options above."""
    return cast(_F, nb.njit(**options())(fn))


def jit_inline(fn: _F) -> _F:
    """:func:`jit`, inlined at numba IR level: the small hot helpers, and degree-generic bodies,
    whose loops unroll when the call site passes the constant degree 3."""
    return cast(_F, nb.njit(inline="always", **options())(fn))

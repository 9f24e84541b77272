"""Every compiled function of the core sets the compile options itself.

numba compiles a function that leaves an option unset with its first caller's option and caches
that version; the numbers of a run then depend on which code filled the cache first (a B-spline
routine first compiled for a kernel fuses multiply-adds, one first compiled for the reference
does not). So every dispatcher in :mod:`sensectl.core` must carry the options of
``sensectl.core._jit`` explicitly.
"""

from __future__ import annotations

import importlib
import pkgutil

import numba
import pytest

import sensectl.core
from sensectl.core import _jit


def _dispatchers() -> list[tuple[str, numba.core.registry.CPUDispatcher]]:
    found = []
    for info in pkgutil.walk_packages(sensectl.core.__path__, "sensectl.core."):
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, numba.core.registry.CPUDispatcher) and (
                value.py_func.__module__ == module.__name__
            ):
                found.append((f"{module.__name__}.{name}", value))
    return found


DISPATCHERS = _dispatchers()


def test_the_core_has_compiled_functions() -> None:
    assert len(DISPATCHERS) > 20


@pytest.mark.parametrize(("name", "dispatcher"), DISPATCHERS, ids=[n for n, _ in DISPATCHERS])
def test_compile_options_are_explicit(
    name: str, dispatcher: numba.core.registry.CPUDispatcher
) -> None:
    options = dispatcher.targetoptions
    for key in ("error_model", "fastmath"):  # the options that change the numbers
        assert key in options, f"{name} leaves {key!r} to its first caller"
        assert options[key] == _jit.options()[key], f"{name}: {key}"
    assert type(dispatcher._cache).__name__ != "NullCache", f"{name} is not cached on disk"


def test_every_file_of_compiled_functions_keys_the_cache_folder() -> None:
    """The cache folder's digest covers every source that compiles functions
    (``sensectl.COMPILED_SOURCES``): one left out would load a stale callee after an edit."""
    import re
    from pathlib import Path

    import sensectl

    package = Path(sensectl.__file__).parent
    covered = {f for pattern in sensectl.COMPILED_SOURCES for f in package.glob(pattern)}
    compiling = re.compile(r"^\s*@jit\b|\bnjit\(|\bnb\.jit\(|\bnumba\.jit\(", re.MULTILINE)
    found = {f for f in package.rglob("*.py") if compiling.search(f.read_text())}
    assert found, "no compiled function found: the pattern is wrong"
    assert found <= covered, sorted(str(f.relative_to(package)) for f in found - covered)

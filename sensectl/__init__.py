"""sensectl: optimal active sensing with process and measurement noise (ICRA 2018).

Importing the package first pins the numeric environment (:func:`sensectl.numeric_env.pin`:
the compiled kernels' target, OpenBLAS's core type, numpy's SIMD level, so that every x86-64
CPU with AVX2 and FMA computes the same bits), before numpy or numba load. It then decides,
before any of its modules imports numba, where numba keeps the compiled kernels
(``docs/architecture.md``, "Where the compiled kernels are cached"): the folder
``NUMBA_CACHE_DIR`` names when the user sets it, else a per-user cache folder keyed by the
sensectl version, the content of the compiled code and its target
(:func:`default_jit_cache_dir`), never the installed package, so that installs, upgrades and
uninstalls leave nothing behind. The choice is exported as ``NUMBA_CACHE_DIR``, so every
process of a sweep (fork server, pool workers, local Dask workers) inherits the same folder.
When the folder cannot be written, the kernels are compiled into a temporary folder that lives
as long as this process (each command compiles them again) and one warning says so
(:data:`JIT_CACHE_PROBLEM`).
"""

from __future__ import annotations

import atexit
import hashlib
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path

from sensectl import numeric_env

__version__ = "0.1.0"

#: The folder numba caches the compiled kernels in (what ``NUMBA_CACHE_DIR`` says).
JIT_CACHE_DIR: Path
#: Why the intended folder could not be used (``None``: it is used).
JIT_CACHE_PROBLEM: str | None = None


#: The files whose functions are compiled (numba, ``cache=True``), relative to the package.
COMPILED_SOURCES = ("core/**/*.py", "recording/simplify.py")


def compiled_sources_digest(package: Path | None = None) -> str:
    """SHA-256 (first 12 hex digits) of every :data:`COMPILED_SOURCES` file's path and content,
    and of the compile target (``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` as set).

    numba invalidates a compiled function's cached code when *its own* file changes, not when a
    function it calls, in another file, does: an upgrade that changed only a callee would load
    the caller's stale code (and its numbers). A cache folder per digest cannot. The target is
    part of the key so that a pinned and a native build never share a folder.
    """
    root = Path(__file__).parent if package is None else Path(package)
    files = sorted({f for pattern in COMPILED_SOURCES for f in root.glob(pattern)})
    digest = hashlib.sha256()
    for variable in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES"):
        digest.update(f"{variable}={os.environ.get(variable, '<host>')}\0".encode())
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def default_jit_cache_dir() -> Path:
    """The per-user cache folder of this version's compiled kernels.

    ``$XDG_CACHE_HOME`` (else ``~/.cache``) ``/sensectl/<version>/numba-<digest>`` on Linux,
    ``~/Library/Caches/sensectl/<version>/numba-<digest>`` on macOS,
    ``%LOCALAPPDATA%\\sensectl\\<version>\\numba-<digest>`` on Windows, ``<digest>`` that of
    the compiled code (:func:`compiled_sources_digest`): a change to any compiled function gets
    a fresh folder (folders of earlier code may be deleted at any time). numba keys each source
    file's entries by the file's folder and content, so several installs of one code share it.
    """
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "sensectl" / __version__ / f"numba-{compiled_sources_digest()}"


def jit_cache_is_cold() -> bool:
    """Whether the kernel cache (:data:`JIT_CACHE_DIR`) holds no compiled kernel yet: the first
    command after an install (or after a change to the compiled code) compiles them, once."""
    return not any(JIT_CACHE_DIR.rglob("*.nbi"))


def _unwritable(path: Path) -> str | None:
    """Why numba could not cache into ``path`` (the check numba itself makes), or ``None``."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


def _choose_jit_cache() -> tuple[Path, str | None]:
    """Set ``NUMBA_CACHE_DIR`` to a writable folder; return it and the problem, if any."""
    wanted = os.environ.get("NUMBA_CACHE_DIR")
    try:
        intended = Path(wanted) if wanted else default_jit_cache_dir()
    except RuntimeError:  # no home folder to put the per-user cache in
        intended = Path(tempfile.gettempdir()) / "sensectl-jit-cache"
    problem = _unwritable(intended)
    chosen = intended
    if problem is not None:
        chosen = Path(tempfile.mkdtemp(prefix="sensectl-jit-"))
        atexit.register(shutil.rmtree, chosen, ignore_errors=True)
        problem = (
            f"cannot write the compiled-kernel cache {intended} ({problem}): compiling the "
            "kernels for this command only (about a minute at each start); set NUMBA_CACHE_DIR "
            "to a "
            "writable folder to keep them"
        )
    os.environ["NUMBA_CACHE_DIR"] = str(chosen)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before sensectl: make it read the variable again
        numba.core.config.reload_config()
    return chosen, problem


#: The numeric-environment variables this import set (those the user had set are kept).
NUMERIC_PINS = numeric_env.pin()
JIT_CACHE_DIR, JIT_CACHE_PROBLEM = _choose_jit_cache()
if JIT_CACHE_PROBLEM is not None:
    # Unconfigured, logging prints the bare line on stderr; this process's children inherit a
    # writable NUMBA_CACHE_DIR and stay silent, so a command warns once.
    logging.getLogger("sensectl").warning("warning: %s", JIT_CACHE_PROBLEM)

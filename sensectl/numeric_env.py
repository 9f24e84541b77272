"""The numeric environment: what a run's numbers depend on besides the code and its inputs.

Three parts of the machine choose, by CPU, which instructions compute a result, and so its
last bits (``docs/method.md``, "Same numbers on every CPU"):

- **numba** compiles the kernels for the host (``-mcpu=native``): the vector width and which
  multiply-adds ``fastmath={"contract"}`` fuses differ between an AVX-512 Xeon and a Zen 3.
- **OpenBLAS** (numpy's and scipy's copies) picks its kernels by CPU: ``SkylakeX`` (AVX-512)
  on a recent Xeon, ``Haswell`` on a Zen; their dot products and norms sum in another order.
  SLSQP's linear algebra, ``eigh``, ``solve`` and numba's ``np.linalg`` all go through it.
- **numpy** dispatches its ufuncs by CPU: with AVX-512 (``X86_V4``) ``exp``, ``log``, ``sin``,
  ``power``, ``arctan2`` run SIMD approximations that differ from the C library's in the last
  bit.

:func:`pin` fixes all three for every x86-64 CPU with AVX2 and FMA (x86-64-v3: Intel since
Haswell, AMD since Zen), by setting, before numpy and numba load, ``NUMBA_CPU_NAME=x86-64-v3``
(with ``NUMBA_CPU_FEATURES`` empty: the name's own features, none of the host's), ``OPENBLAS_
CORETYPE=Haswell``, ``NPY_DISABLE_CPU_FEATURES`` (numpy's AVX-512 targets) and
``NUMBA_DISABLE_INTEL_SVML=1`` (numba would vectorise ``exp`` with Intel's SVML where it is
installed). The C library's ``exp``/``log``/``atan2`` (glibc) choose their FMA variant on every
such CPU, so they need no pin. A variable the user set is kept (their choice wins), and so is
one that the workplace sets; the fingerprint records what was in force.

:func:`fingerprint` reads back, in the running process, what the numbers depend on: the
compiled code's target, the BLAS core types, numpy's SIMD level, the C library, the versions of
the numerical packages. Its ``id`` hashes all of it but the CPU model and the host name:
two processes with the same ``id`` compute the same bits, on any CPU.

This module imports neither numpy nor numba at import time (it must run before them).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import sys
from importlib import metadata
from typing import Any

#: The compiled kernels' target (LLVM's CPU name): every x86-64 CPU with AVX2 and FMA.
KERNEL_TARGET = "x86-64-v3"
#: OpenBLAS's kernels (numpy's and scipy's): the AVX2 + FMA ones, on every x86-64-v3 CPU.
BLAS_CORE = "Haswell"
#: numpy's dispatch targets above x86-64-v3 (numpy >= 2.4; and the names before it).
NUMPY_ABOVE_V3 = ("X86_V4", "AVX512_ICL", "AVX512_SPR")
NUMPY_ABOVE_V3_BEFORE_2_4 = (
    "AVX512F", "AVX512CD", "AVX512_KNL", "AVX512_KNM", "AVX512_SKX", "AVX512_CLX",
    "AVX512_CNL", "AVX512_ICL", "AVX512_SPR",
)
#: The instruction-set flags (Linux ``/proc/cpuinfo`` names) that x86-64-v3 requires.
V3_FLAGS = ("avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave")
#: Packages whose code computes the numbers (their versions are part of the fingerprint).
NUMERIC_PACKAGES = ("numpy", "scipy", "numba", "llvmlite")
#: The variables :func:`pin` sets (when unset) and the fingerprint reports.
PINNED_VARIABLES = (
    "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_DISABLE_INTEL_SVML", "OPENBLAS_CORETYPE",
    "NPY_DISABLE_CPU_FEATURES",
)


def _cpu_flags() -> frozenset[str] | None:
    """The host CPU's feature flags (Linux), or ``None`` where they cannot be read."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.partition(":")[2].split())
    except OSError:
        return None
    return None


def cpu_model() -> str:
    """The host CPU's model name (``/proc/cpuinfo``; else what ``platform`` says)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def host_is_x86_64_v3() -> bool:
    """Whether this is an x86-64 CPU with every x86-64-v3 feature (Linux; elsewhere False)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    flags = _cpu_flags()
    return flags is not None and all(flag in flags for flag in V3_FLAGS)


def _numpy_above_v3() -> tuple[str, ...]:
    try:
        major, minor = (int(p) for p in metadata.version("numpy").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return NUMPY_ABOVE_V3
    return NUMPY_ABOVE_V3 if (major, minor) >= (2, 4) else NUMPY_ABOVE_V3_BEFORE_2_4


def pinned_settings() -> dict[str, str]:
    """The variables that make this host compute the x86-64-v3 bits (empty elsewhere)."""
    if not host_is_x86_64_v3():
        return {"NUMBA_DISABLE_INTEL_SVML": "1"}
    return {
        "NUMBA_CPU_NAME": KERNEL_TARGET,
        "NUMBA_CPU_FEATURES": "",
        "NUMBA_DISABLE_INTEL_SVML": "1",
        "OPENBLAS_CORETYPE": BLAS_CORE,
        "NPY_DISABLE_CPU_FEATURES": " ".join(_numpy_above_v3()),
    }


def pin(environ: dict[str, str] | None = None) -> dict[str, str]:
    """Set each of :func:`pinned_settings` that is not set yet; return those it set.

    Children (pool workers, local Dask workers) inherit them. numba re-reads its configuration
    when it was imported already; numpy and OpenBLAS read theirs when they load, so a process
    that loaded numpy before sensectl keeps the host's BLAS kernels and SIMD level
    (:func:`fingerprint` says so).
    """
    env = os.environ if environ is None else environ
    applied = {k: v for k, v in pinned_settings().items() if k not in env}
    env.update(applied)
    numba = sys.modules.get("numba")
    if applied and environ is None and numba is not None:
        numba.core.config.reload_config()
    return applied


def _kernel_target() -> str:
    """The target numba compiles for in this process: ``cpu`` or ``cpu [features]``.

    numba's configuration when numba is loaded, else the variables it will read (a parent
    process that only writes files need not load numba to say what its workers compile for).
    """
    numba = sys.modules.get("numba")
    if numba is not None:
        name, features = numba.core.config.CPU_NAME, numba.core.config.CPU_FEATURES
    else:
        name, features = os.environ.get("NUMBA_CPU_NAME"), os.environ.get("NUMBA_CPU_FEATURES")
    if name is None:
        from llvmlite import binding

        name = f"native:{binding.get_host_cpu_name()}"
    return name if not features else f"{name} [{features}]"


def _blas_cores() -> str:
    """The OpenBLAS core types in use (numpy's and scipy's libraries), e.g. ``Haswell``."""
    import scipy.linalg  # noqa: F401 - loads scipy's OpenBLAS, which SLSQP uses
    from threadpoolctl import threadpool_info

    cores = sorted({
        str(info.get("architecture"))
        for info in threadpool_info() if info.get("internal_api") == "openblas"
    })
    return ",".join(cores) or "none"


def _numpy_simd() -> str:
    """The highest of numpy's dispatch targets that this process uses, e.g. ``X86_V3``."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    enabled = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    return enabled[-1] if enabled else "baseline"


def _libm() -> str:
    """The C library and the variant of its ``exp``/``log`` it picks (glibc: by FMA + AVX2)."""
    name, version = platform.libc_ver()
    flags = _cpu_flags() or frozenset()
    variant = "fma" if {"fma", "avx2"} <= flags else "sse2"
    return f"{name or sys.platform} {version} {variant}".strip()


def _versions() -> dict[str, str]:
    out: dict[str, str] = {}
    for name in NUMERIC_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "none"
    return out


#: Fingerprint entries that do not change the numbers (left out of its ``id``).
UNKEYED = ("cpu", "host", "id")


@functools.cache
def fingerprint() -> dict[str, Any]:
    """What this process's numbers depend on, with an ``id`` (12 hex digits) of the keyed part.

    ``machine``, ``kernel_target`` (numba's CPU name and features), ``blas`` (OpenBLAS core
    types), ``numpy_simd`` (numpy's highest dispatch target in use), ``libm``, ``packages``
    (numpy, scipy, numba, llvmlite versions) are keyed; ``cpu`` (the model name) and ``host``
    are not: the pin makes every x86-64-v3 CPU compute the same bits.
    """
    doc: dict[str, Any] = {
        "machine": platform.machine(),
        "kernel_target": _kernel_target(),
        "blas": _blas_cores(),
        "numpy_simd": _numpy_simd(),
        "libm": _libm(),
        "packages": _versions(),
        "cpu": cpu_model(),
        "host": platform.node(),
    }
    keyed = {k: v for k, v in doc.items() if k not in UNKEYED}
    doc["id"] = hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:12]
    return doc


def is_pinned(doc: dict[str, Any]) -> bool:
    """Whether a fingerprint is that of the pinned x86-64-v3 environment."""
    return (
        doc.get("kernel_target") == KERNEL_TARGET
        and doc.get("blas") == BLAS_CORE
        and doc.get("numpy_simd") in ("X86_V3", "AVX2", "FMA3")
    )


def describe(doc: dict[str, Any]) -> str:
    """One line: the keyed entries of a fingerprint (for warnings and the report)."""
    packages = doc.get("packages", {})
    versions = " ".join(f"{k} {v}" for k, v in packages.items()) if packages else ""
    return (
        f"{doc.get('id', '?')}: kernels {doc.get('kernel_target')}, BLAS {doc.get('blas')}, "
        f"numpy {doc.get('numpy_simd')}, {doc.get('libm')}; {versions}"
    )


def difference(old: dict[str, Any], new: dict[str, Any]) -> str:
    """The keyed entries in which two fingerprints differ, ``name old -> new``, comma-separated
    (packages one by one); empty when their ``id`` is the same."""
    if old.get("id") == new.get("id"):
        return ""
    changes = []
    for key in new:
        if key in UNKEYED:
            continue
        if key == "packages":
            before, after = old.get(key, {}), new.get(key, {})
            changes += [f"{name} {before.get(name)} -> {after.get(name)}"
                        for name in after if before.get(name) != after.get(name)]
        elif old.get(key) != new.get(key):
            changes.append(f"{key.replace('_', ' ')} {old.get(key)} -> {new.get(key)}")
    return ", ".join(changes) or f"id {old.get('id')} -> {new.get('id')}"

"""The numeric environment: what :func:`sensectl.numeric_env.pin` sets (and keeps), what the
fingerprint keys, and that this process runs pinned (the suite computes the CLI's bits)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import sensectl
from sensectl import numeric_env

V3_HOST = numeric_env.host_is_x86_64_v3()
#: The variables a user may have set on purpose before running the suite.
USER_SET = [k for k in numeric_env.PINNED_VARIABLES if k not in sensectl.NUMERIC_PINS]


def test_pin_sets_only_what_is_unset_and_keeps_the_users_choice() -> None:
    env = {"OPENBLAS_CORETYPE": "SandyBridge"}
    applied = numeric_env.pin(env)
    assert env["OPENBLAS_CORETYPE"] == "SandyBridge"  # the user's (or the workplace's) wins
    assert "OPENBLAS_CORETYPE" not in applied
    assert env == {"OPENBLAS_CORETYPE": "SandyBridge", **applied}
    if V3_HOST:
        assert applied["NUMBA_CPU_NAME"] == numeric_env.KERNEL_TARGET
        assert applied["NUMBA_CPU_FEATURES"] == ""  # the target's features, none of the host's
    assert applied["NUMBA_DISABLE_INTEL_SVML"] == "1"
    assert numeric_env.pin(env) == {}  # a second call changes nothing


def test_only_an_x86_64_v3_host_is_pinned(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(numeric_env.platform, "machine", lambda: "aarch64")
    assert not numeric_env.host_is_x86_64_v3()
    assert numeric_env.pinned_settings() == {"NUMBA_DISABLE_INTEL_SVML": "1"}
    monkeypatch.setattr(numeric_env.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(numeric_env, "_cpu_flags", lambda: frozenset({"avx", "sse2"}))  # no AVX2
    assert not numeric_env.host_is_x86_64_v3()
    monkeypatch.setattr(numeric_env, "_cpu_flags", lambda: frozenset(numeric_env.V3_FLAGS))
    assert numeric_env.pinned_settings()["OPENBLAS_CORETYPE"] == numeric_env.BLAS_CORE


def test_the_fingerprints_id_keys_the_numbers_not_the_cpu_model() -> None:
    doc = numeric_env.fingerprint()
    assert set(doc) >= {"kernel_target", "blas", "numpy_simd", "libm", "packages", "cpu", "id"}
    other_cpu = {**doc, "cpu": "Intel(R) Xeon(R) Platinum 8488C", "host": "elsewhere"}
    assert numeric_env.difference(doc, other_cpu) == ""
    native = {**doc, "kernel_target": "native:skylake-avx512", "id": "0" * 12}
    assert numeric_env.difference(doc, native) == (
        f"kernel target {doc['kernel_target']} -> native:skylake-avx512")
    upgraded = {**doc, "packages": {**doc["packages"], "numpy": "9.0"}, "id": "1" * 12}
    assert numeric_env.difference(doc, upgraded).startswith("numpy ")


@pytest.mark.skipif(not V3_HOST or bool(USER_SET),
                    reason=f"not an x86-64-v3 host, or {USER_SET} set by the user")
def test_this_process_runs_pinned() -> None:
    """The suite's process was pinned before numpy loaded (the root conftest imports sensectl
    first): kernels for x86-64-v3, OpenBLAS's Haswell kernels in numpy's and scipy's copies,
    numpy without its AVX-512 loops."""
    doc = numeric_env.fingerprint()
    assert numeric_env.is_pinned(doc), doc


@pytest.mark.skipif(not V3_HOST, reason="not an x86-64-v3 host")
def test_a_user_override_shows_in_the_fingerprint() -> None:
    """A process whose BLAS core the user chose (here an older one) says so: its runs carry
    another ``id``, so a folder or a stored-digits comparison knows they are not the pin's."""
    code = ("import json, sensectl.numeric_env as e; d = e.fingerprint(); "
            "print(json.dumps([d['blas'], d['id'], e.is_pinned(d)]))")
    # two children that pin themselves (whatever this process runs under, e.g. the suite run
    # under an emulated target), one of them with the user's BLAS core
    clean = {k: v for k, v in os.environ.items() if k not in numeric_env.PINNED_VARIABLES}

    def child(**extra: str) -> tuple[str, str, bool]:
        out = subprocess.run([sys.executable, "-c", code], env={**clean, **extra},
                             capture_output=True, text=True, check=True).stdout
        blas, env_id, pinned = json.loads(out)
        return blas, env_id, pinned

    _, pinned_id, pinned = child()
    blas, env_id, overridden = child(OPENBLAS_CORETYPE="SandyBridge")
    assert pinned and blas == "Sandybridge" and not overridden
    assert env_id != pinned_id


def test_the_kernel_cache_is_keyed_by_the_target(monkeypatch: pytest.MonkeyPatch) -> None:
    """Whatever target this process runs under (the pin, or one a user set): each target has
    its own digest, and so its own cache folder."""
    digests = {}
    for target in ("x86-64-v3", "znver3", None):
        if target is None:
            monkeypatch.delenv("NUMBA_CPU_NAME", raising=False)
        else:
            monkeypatch.setenv("NUMBA_CPU_NAME", target)
        digests[target] = sensectl.compiled_sources_digest()
    assert len(set(digests.values())) == len(digests), digests
    monkeypatch.setenv("NUMBA_CPU_FEATURES", "+avx2")
    assert sensectl.compiled_sources_digest() != digests[None]

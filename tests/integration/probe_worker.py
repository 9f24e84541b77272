"""A sweep worker that reports where its process keeps numba's compiled kernels (the JIT cache
tests): passed to an executor like :func:`sensectl.sweep.run_task`, pickled by reference, so the
worker processes import this module by name (see ``crash_worker``). Keep it light."""

from __future__ import annotations

from sensectl.sweep import Task


def numba_cache_dir(task: Task) -> str:
    """The worker process's ``numba.config.CACHE_DIR`` (what numba caches into)."""
    import numba

    return str(numba.config.CACHE_DIR)

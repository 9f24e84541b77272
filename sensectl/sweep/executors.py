"""Where tasks run: the :class:`Executor` protocol the engine needs, and its two implementations,
a local process pool (:class:`ProcessExecutor`) and a Dask cluster (:class:`DaskExecutor`).

The process pool forks its workers from a warm fork server (:data:`FORKSERVER_PRELOAD`, start
method chosen by :func:`default_start_method`); a worker that dies breaks the pool, which the
engine then rebuilds (:meth:`Executor.restart`). Dask reschedules the task of a dead worker by
itself. :func:`make_executor` builds either from the options of a sweep.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Literal, Protocol

from sensectl import forkserver
from sensectl.sweep.tasks import MAX_ATTEMPTS, Outcome, Task
from sensectl.sweep.worker import init_worker

ExecutorKind = Literal["process", "dask"]

#: Modules the fork server imports once, so that its forked workers start warm (the last one
#: runs one tiny run per planner: compiled code loaded before any worker is forked).
FORKSERVER_PRELOAD = forkserver.PRELOAD


class Executor(Protocol):
    """The small interface the sweep loop needs from a pool of workers."""

    #: Tasks kept in flight (submitted, result not yet taken): bounds the parent's memory.
    capacity: int

    def submit(self, fn: Callable[[Task], Outcome], task: Task) -> Future[Outcome]:
        """Start ``fn(task)`` on a worker."""
        ...

    def wait(self, futures: set[Future[Outcome]], timeout: float) -> set[Future[Outcome]]:
        """Block until one of ``futures`` is done (or ``timeout`` seconds); the done ones."""
        ...

    def is_broken(self, exc: BaseException) -> bool:
        """Whether ``exc`` (from a future) means a worker process died and broke the pool."""
        ...

    def restart(self) -> None:
        """Replace a broken pool by a fresh one (all its futures have resolved)."""
        ...

    def close(self, *, cancel: bool) -> None:
        """Release the workers; ``cancel`` ends running tasks at once (interrupt)."""
        ...


def default_start_method() -> str:
    """``forkserver`` where available (workers fork from a warm server: no per-worker import
    of numpy/scipy/numba/pandas, seconds each), else ``spawn``. Never ``fork``: the parent may
    hold threads (rich's refresh thread, Dask's loop)."""
    return "forkserver" if forkserver.available() else "spawn"


class ProcessExecutor:
    """``ProcessPoolExecutor`` of ``jobs`` workers on a ``forkserver`` (or ``spawn``) context.

    Workers are started by a fork server that preloaded :data:`FORKSERVER_PRELOAD`; each pool
    hands its workers the parent's *current* environment (the fork server keeps the one it
    started with), so environment variables read at run time behave as with ``spawn``.
    Variables read at import time (e.g. BLAS thread counts) must be set before the first sweep
    of a process.
    """

    def __init__(self, jobs: int, start_method: str | None = None) -> None:
        self.jobs = jobs
        self.capacity = 2 * jobs
        method = start_method or default_start_method()
        self._ctx = mp.get_context(method)
        if method == "forkserver":
            self._ctx.set_forkserver_preload(list(FORKSERVER_PRELOAD))
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.jobs,
            mp_context=self._ctx,
            initializer=init_worker,
            initargs=(os.getpid(), dict(os.environ)),
        )

    def submit(self, fn: Callable[[Task], Outcome], task: Task) -> Future[Outcome]:
        return self._pool.submit(fn, task)

    def wait(self, futures: set[Future[Outcome]], timeout: float) -> set[Future[Outcome]]:
        done, _ = futures_wait(futures, timeout=timeout, return_when=FIRST_COMPLETED)
        return set(done)

    def is_broken(self, exc: BaseException) -> bool:
        return isinstance(exc, BrokenProcessPool)

    def restart(self) -> None:
        self._shutdown(self._pool, cancel=True)
        self._pool = self._new_pool()

    def close(self, *, cancel: bool) -> None:
        self._shutdown(self._pool, cancel=cancel)

    @staticmethod
    def _shutdown(pool: ProcessPoolExecutor, *, cancel: bool) -> None:
        if not cancel:
            pool.shutdown(wait=True)
            return
        # Private but stable since 3.2: the only way to end *running* tasks of the pool.
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        for process in processes:
            with contextlib.suppress(Exception):
                process.join(5.0)
                if process.is_alive():
                    process.kill()
                    process.join(5.0)
        pool.shutdown(wait=True)


class DaskExecutor:
    """A Dask ``distributed`` cluster: the given scheduler, or a local one of ``jobs`` processes.

    Dask reschedules the task of a dead worker by itself; the local cluster allows one retry
    (``distributed.scheduler.allowed-failures`` = :data:`MAX_ATTEMPTS` - 1), after which the
    future raises ``KilledWorker`` and the run is written as ``"failed"``.
    """

    def __init__(self, jobs: int, scheduler: str | None = None) -> None:
        import logging

        import dask
        import distributed

        dist: Any = distributed
        self.capacity = 2 * jobs
        self._cluster: Any = None
        self._client: Any
        if scheduler is not None:
            self._client = dist.Client(scheduler)
        else:
            config = {"distributed.scheduler.allowed-failures": MAX_ATTEMPTS - 1}
            with dask.config.set(config), _sigint_ignored_by_children():
                self._cluster = dist.LocalCluster(
                    n_workers=jobs,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,  # deaths are reported per run instead
                )
            self._client = dist.Client(self._cluster)
        self._counter = 0

    def submit(self, fn: Callable[[Task], Outcome], task: Task) -> Future[Outcome]:
        self._counter += 1
        key = f"sensectl-{task.label.replace('/', '-')}-{os.getpid()}-{self._counter}"
        # a distributed.Future: the same result()/done() protocol as concurrent.futures'
        future: Future[Outcome] = self._client.submit(fn, task, pure=False, key=key)
        return future

    def wait(self, futures: set[Future[Outcome]], timeout: float) -> set[Future[Outcome]]:
        import distributed

        wait: Any = distributed.wait
        try:
            done, _ = wait(list(futures), timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set()
        return set(done)

    def is_broken(self, exc: BaseException) -> bool:
        return False

    def restart(self) -> None:  # pragma: no cover - never broken
        pass

    def close(self, *, cancel: bool) -> None:
        with contextlib.suppress(Exception):
            self._client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()


@contextlib.contextmanager
def _sigint_ignored_by_children() -> Iterator[None]:
    """Ignore SIGINT while child processes start, so that they inherit "ignored".

    A terminal's Ctrl-C reaches the whole process group; Dask's nannies and workers would each
    print a KeyboardInterrupt traceback, while the parent shuts them down anyway. (A Ctrl-C
    during these few seconds of start-up is lost.) Main thread only; elsewhere a no-op.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def make_executor(kind: ExecutorKind, jobs: int, scheduler: str | None = None) -> Executor:
    """The executor ``kind`` with ``jobs`` workers (``scheduler``: a Dask scheduler address)."""
    if kind == "dask":
        return DaskExecutor(jobs, scheduler)
    return ProcessExecutor(jobs)

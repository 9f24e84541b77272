"""Where tasks run: the :class:`Executor` protocol the engine needs, and its two implementations,
a local process pool (:class:`ProcessExecutor`) and a Dask cluster (:class:`DaskExecutor`).

The process pool forks its workers from a warm fork server (:data:`FORKSERVER_PRELOAD`, start
method chosen by :func:`default_start_method`); a worker that dies breaks the pool, which the
engine then rebuilds (:meth:`Executor.restart`). Dask reschedules the task of a dead worker by
itself. :func:`make_executor` builds either from the options of a sweep.

Dask workers are warmed before the first task: :class:`DaskExecutor` registers
:func:`warm_up_plugin` (a worker plugin, also on workers that join later), which imports
:mod:`sensectl.warmup` on each worker: the compiled kernels are loaded from the worker's cache,
or compiled once where the worker has none (a cluster node's first sweep), before any run.

A Dask executor is the one that can be *lost* (:meth:`Executor.lost`): it connects within a
deadline (:data:`CONNECT_TIMEOUT`, or the sweep's) and raises
:class:`~sensectl.sweep.faults.SchedulerUnreachableError` when no scheduler with a worker
answers in time, and while the sweep runs it raises :class:`~sensectl.sweep.faults.
ExecutorLost` when the scheduler is gone or no worker is left for as long.

A ``tls://`` scheduler is reached with the client certificates of :mod:`sensectl.sweep.tls`
(the sweep's files or Dask's own configuration), checked before anything connects; a scheduler
that refuses the TLS handshake (or resets a plain ``tcp://`` client) is a
:class:`~sensectl.sweep.faults.SchedulerUnreachableError` that says so.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import re
import signal
import socket
import ssl
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Literal, Protocol

from sensectl import forkserver
from sensectl.sweep.faults import ExecutorLost, SchedulerProblem, SchedulerUnreachableError
from sensectl.sweep.tasks import MAX_ATTEMPTS, Outcome, Task
from sensectl.sweep.tls import TLSFiles, client_security, uses_tls
from sensectl.sweep.worker import init_worker

ExecutorKind = Literal["process", "dask"]

#: Modules the fork server imports once, so that its forked workers start warm (the last one
#: runs one tiny run per planner: compiled code loaded before any worker is forked).
FORKSERVER_PRELOAD = forkserver.PRELOAD
#: Name of the worker plugin that warms the compiled code of every Dask worker.
WARM_UP_PLUGIN = "sensectl-warmup"
#: Seconds to wait for a Dask scheduler and one of its workers, at the start and whenever the
#: sweep loses them (the command line's ``--connect-timeout``).
CONNECT_TIMEOUT = 10.0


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

    def lost(self, exc: BaseException) -> str | None:
        """What was lost, when ``exc`` (from a future or a submission) means the executor
        itself is gone (its scheduler lost): the task is not at fault and the sweep must stop.
        ``None`` for any other error."""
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

    def lost(self, exc: BaseException) -> str | None:
        return None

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
        manager = getattr(pool, "_executor_manager_thread", None)
        result_queue = getattr(pool, "_result_queue", None)  # shutdown() forgets it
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
        # A worker terminated while it was sending a result leaves a partial message in the
        # result pipe: the pool's manager thread then waits in recv() for bytes no process will
        # write (this process holds the pipe's write end too), and the interpreter's exit, which
        # joins that thread, hangs. With every worker gone, closing our write end gives the
        # thread EOF: it marks the pool broken and ends.
        with contextlib.suppress(Exception):
            result_queue._writer.close()  # type: ignore[union-attr]
        if manager is not None:
            manager.join(5.0)
        pool.shutdown(wait=True)


class DaskExecutor:
    """A Dask ``distributed`` cluster: the given scheduler, or a local one of ``jobs`` processes.

    Dask reschedules the task of a dead worker by itself; the local cluster allows one retry
    (``distributed.scheduler.allowed-failures`` = :data:`MAX_ATTEMPTS` - 1), after which the
    future raises ``KilledWorker`` and the run is written as ``"failed"``.

    A given scheduler must answer, and have a worker, within ``connect_timeout`` seconds, or
    :class:`~sensectl.sweep.faults.SchedulerUnreachableError` is raised (nothing has run). While
    the sweep runs, :meth:`wait` raises :class:`~sensectl.sweep.faults.ExecutorLost` when the
    client lost its scheduler or the cluster had no worker for ``connect_timeout`` seconds.
    ``distributed``'s own log lines (reconnection attempts, tracebacks) are silenced unless
    ``SENSECTL_DEBUG`` is set: the sweep reports these faults itself.

    A ``tls://`` scheduler is reached with ``tls`` (the client's certificates), else with
    Dask's TLS configuration (:func:`~sensectl.sweep.tls.client_security`, whose
    :class:`~sensectl.sweep.tls.TLSConfigError` is raised before any connection).
    """

    def __init__(self, jobs: int, scheduler: str | None = None, *,
                 connect_timeout: float = CONNECT_TIMEOUT, tls: TLSFiles | None = None) -> None:
        import dask
        import distributed

        dist: Any = distributed
        self.capacity = 2 * jobs
        self.connect_timeout = connect_timeout
        self._where = (f"the Dask scheduler at {scheduler}" if scheduler is not None
                       else "the local Dask cluster")
        self._cluster: Any = None
        self._client: Any
        security = client_security(scheduler, tls)
        self._logs = _QuietLogs()
        if scheduler is not None:
            self._client = _connect(scheduler, connect_timeout, security)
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
        self.warm_up_s = _warm_up_workers(self._client)
        self._counter = 0
        self._workerless_since: float | None = None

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
            self._check_cluster()
            return set()
        except (CancelledError, OSError) as exc:  # futures cancelled, comm closed: no scheduler
            raise ExecutorLost(f"lost the connection to {self._where} ({_reason(exc)})") from exc
        return set(done)

    def _check_cluster(self) -> None:
        """Raise :class:`ExecutorLost` when the client lost its scheduler for good, or when no
        worker was left for ``connect_timeout`` seconds (tasks would wait forever)."""
        status = str(getattr(self._client, "status", "running"))
        if status in ("closing", "closed", "failed"):
            raise ExecutorLost(f"lost the connection to {self._where}")
        if status != "running":  # reconnecting: distributed cancels the futures if it fails
            return
        info: Any = self._client.scheduler_info(n_workers=1)
        if info.get("workers"):
            self._workerless_since = None
            return
        now = time.monotonic()
        if self._workerless_since is None:
            self._workerless_since = now
        elif now - self._workerless_since > self.connect_timeout:
            raise ExecutorLost(f"every worker of {self._where} is gone (none for "
                               f"{self.connect_timeout:g} s)")

    def is_broken(self, exc: BaseException) -> bool:
        return False

    def lost(self, exc: BaseException) -> str | None:
        from distributed.comm.core import CommClosedError

        status = str(getattr(self._client, "status", "running"))
        if isinstance(exc, CancelledError | CommClosedError) or status != "running":
            return f"lost the connection to {self._where} ({_reason(exc)})"
        return None

    def restart(self) -> None:  # pragma: no cover - never broken
        pass

    def close(self, *, cancel: bool) -> None:
        with contextlib.suppress(Exception):
            self._client.close(timeout=self.connect_timeout)
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
        self._logs.restore()


def warm_up_plugin() -> Any:
    """A ``distributed`` worker plugin (:data:`WARM_UP_PLUGIN`) whose set-up imports
    :mod:`sensectl.warmup`, once per worker process: a worker started with
    ``--preload sensectl.warmup``, or warmed by an earlier sweep, is not warmed again.

    The set-up runs in the worker's event-loop thread and blocks it while it lasts (0.5-2 s
    from the worker's compiled-kernel cache; 50-60 s for the first compile on this machine,
    well within the scheduler's ``worker-ttl`` of 5 minutes): compiling in a thread beside the
    running event loop took 40 % longer here (68 s against 48 s).
    """
    from distributed.diagnostics.plugin import WorkerPlugin

    class WarmUp(WorkerPlugin):
        idempotent = True
        name = WARM_UP_PLUGIN

        def setup(self, worker: Any) -> None:
            _import_warmup()

    return WarmUp()


def _import_warmup() -> None:
    import importlib

    importlib.import_module("sensectl.warmup")  # runs simulate.warm_up() once per process


def _warm_up_workers(client: Any) -> float:
    """Register :func:`warm_up_plugin` with ``client``'s scheduler: it returns once every
    current worker is warm (later workers warm as they join). Seconds it took; a failure is
    ignored (the first runs then warm the workers themselves)."""
    start = time.monotonic()
    with contextlib.suppress(Exception):
        client.register_plugin(warm_up_plugin(), name=WARM_UP_PLUGIN)
    return time.monotonic() - start


def _reason(exc: BaseException) -> str:
    """The reason distributed gives for cancelled futures (``scheduler-connection-lost``), else
    the exception's type."""
    from distributed.comm.core import CommClosedError

    if isinstance(exc, CommClosedError):
        return "connection closed"
    groups = getattr(exc, "groups", None) or [exc]
    reasons = {str(getattr(group, "reason", "") or "") for group in groups} - {""}
    return ", ".join(sorted(reasons)) or type(exc).__name__


def _connect(scheduler: str, timeout: float, security: Any = None) -> Any:
    """A ``distributed.Client`` of ``scheduler`` with a worker, within ``timeout`` seconds
    (``security``: a ``distributed.security.Security``, for a ``tls://`` scheduler).

    The connection is made in a daemon thread: a peer that accepts the connection but never
    speaks Dask's protocol would hold ``Client()`` past its own timeout.

    Raises
    ------
    SchedulerUnreachableError
        Nothing answers (refused, timed out), something that is not a Dask scheduler answers,
        the address is malformed, the TLS handshake fails, or the scheduler has no worker.
    """
    import distributed
    from distributed.comm.addressing import get_address_host_port

    dist: Any = distributed
    try:
        host, port = get_address_host_port(scheduler)  # a bad one leaves a half-made Client
    except ValueError as exc:
        raise SchedulerUnreachableError(f"not a Dask scheduler address: {scheduler} ({exc})",
                                        scheduler, timeout, "address") from exc
    deadline = time.monotonic() + timeout
    unreachable = _probe(host, port, deadline)
    if unreachable is not None:
        raise SchedulerUnreachableError(
            f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s "
            f"({unreachable})", scheduler, timeout, "unreachable")
    left = max(deadline - time.monotonic(), 1.0)
    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = dist.Client(scheduler, timeout=left, security=security)
        except BaseException as exc:  # noqa: BLE001 - reported below, whatever it is
            box["error"] = exc

    thread = threading.Thread(target=connect, name="sensectl-dask-connect", daemon=True)
    thread.start()
    thread.join(left + 1.0)
    if thread.is_alive():
        raise SchedulerUnreachableError(
            f"something answers at {scheduler}, but not as a Dask scheduler (no reply within "
            f"{timeout:g} s)", scheduler, timeout, "not-dask")
    error = box.get("error")
    if error is not None:
        fact, kind = _connect_fact(scheduler, error, timeout)
        raise SchedulerUnreachableError(fact, scheduler, timeout, kind) from error
    client = box["client"]
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError) as exc:
        with contextlib.suppress(Exception):
            client.close(timeout=timeout)
        raise SchedulerUnreachableError(
            f"the Dask scheduler at {scheduler} has no worker (waited {timeout:g} s)",
            scheduler, timeout, "idle") from exc
    return client


def _probe(host: str, port: int, deadline: float) -> str | None:
    """Try a TCP connection to ``host:port`` until ``deadline`` (a scheduler may still be
    starting); ``None`` once one is accepted, else why the last attempt failed."""
    why = "no answer"
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return why
        try:
            socket.create_connection((host, port), timeout=min(left, 2.0)).close()
            return None
        except ConnectionRefusedError:
            why = "connection refused"
        except socket.gaierror:
            return f"unknown host {host!r}"
        except TimeoutError:
            why = "no answer"
        except OSError as exc:
            why = (exc.strerror or str(exc)).lower()
        time.sleep(min(0.2, max(deadline - time.monotonic(), 0.0)))


def _connect_fact(scheduler: str, error: BaseException,
                  timeout: float) -> tuple[str, SchedulerProblem]:
    """Why ``distributed.Client(scheduler)`` failed, in a few words, and which kind it is."""
    from distributed.comm.core import FatalCommClosedError

    if isinstance(error, ValueError):
        return f"not a Dask scheduler address: {scheduler} ({error})", "address"
    chain: list[BaseException] = []
    cause: BaseException | None = error
    while cause is not None and len(chain) < 10:
        chain.append(cause)
        cause = cause.__cause__ or cause.__context__
    handshake = [c for c in chain if isinstance(c, ssl.SSLError | FatalCommClosedError)]
    if handshake:
        return (f"the TLS handshake with the Dask scheduler at {scheduler} failed "
                f"({_handshake_reason(handshake[-1])})", "tls")
    if isinstance(error, OSError | TimeoutError):
        if any(isinstance(c, ConnectionRefusedError) for c in chain):
            why = "connection refused"
        elif any(isinstance(c, ConnectionResetError) for c in chain) and not uses_tls(scheduler):
            why = ("the scheduler reset the connection, as a TLS scheduler does to a plain "
                   "tcp:// client: give its tls:// address")
        elif "Timed out" in str(error):
            why = "no answer"
        else:
            why = str(error) or type(error).__name__
        return (f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s ({why})",
                "unreachable")
    return (f"something answers at {scheduler}, but not as a Dask scheduler "
            f"({type(error).__name__})", "not-dask")


def _handshake_reason(error: BaseException) -> str:
    """OpenSSL's words for a failed handshake (``certificate verify failed: self-signed
    certificate in certificate chain``, ``tlsv1 alert unknown ca``): distributed keeps some only
    in its message."""
    if isinstance(error, ssl.SSLEOFError):
        return ("the scheduler ended the handshake, as it does with a client certificate its CA "
                "did not sign")
    reason = getattr(error, "reason", None)
    if reason:
        verify = getattr(error, "verify_message", None)
        words = str(reason).replace("_", " ").lower()
        return f"{words}: {verify}" if verify else words
    found = re.search(r"\[SSL: \w+\] ([^(]+)", str(error))
    if found:
        return found.group(1).strip()
    return str(error).split(". ")[0] or type(error).__name__


class _QuietLogs:
    """Silence ``distributed``'s loggers (those with their own level too) in this process until
    :meth:`restore`, unless ``SENSECTL_DEBUG`` is set."""

    def __init__(self) -> None:
        self._levels: dict[str, int] = {}
        if os.environ.get("SENSECTL_DEBUG", "") not in ("", "0"):
            return
        names = ["distributed", *(name for name in logging.root.manager.loggerDict
                                  if name.startswith("distributed."))]
        for name in names:
            logger = logging.getLogger(name)
            self._levels[name] = logger.level
            logger.setLevel(logging.CRITICAL)

    def restore(self) -> None:
        for name, level in self._levels.items():
            logging.getLogger(name).setLevel(level)
        self._levels = {}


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


def make_executor(kind: ExecutorKind, jobs: int, scheduler: str | None = None, *,
                  connect_timeout: float = CONNECT_TIMEOUT,
                  tls: TLSFiles | None = None) -> Executor:
    """The executor ``kind`` with ``jobs`` workers (``scheduler``: a Dask scheduler address,
    reached within ``connect_timeout`` seconds; ``tls``: the client's certificates for a
    ``tls://`` one, else Dask's TLS configuration)."""
    if kind == "dask":
        return DaskExecutor(jobs, scheduler, connect_timeout=connect_timeout, tls=tls)
    return ProcessExecutor(jobs)

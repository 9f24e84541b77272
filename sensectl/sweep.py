"""Sweeps: tasks, executors, resume, locking and retries (the orchestration layer).

A sweep is the product *seed indices x grid points x planners*; each element is one
independent :class:`Task`. Workers (:func:`run_task`) are top-level functions that take one
picklable task and return the run's :class:`~sensectl.runresult.RunResult` (or a failure row;
with recordings, :func:`record_in_worker` also encodes the run's ``.rrd`` and ``.mcap`` to bytes
where it ran); **only the parent writes files** (:func:`write_run`), as results arrive, so a
sweep of any size keeps the parent's memory flat: at most ``Executor.capacity`` results are in
flight.

Guarantees (see ``design.md``, "The command line" and "Results contract"):

* **Resume.** A run whose ``summary.json`` exists is done and never redone; the others are run.
  A folder holding another scenario digest (or the other layout) is refused unless ``force``.
* **One writer per folder.** :class:`FolderLock` holds ``fcntl.flock`` on ``DIR/.lock``; the
  OS drops it when the process dies, so a killed sweep never blocks its own resume.
* **Crash isolation.** A worker process that dies (``os._exit``, a signal, the OOM killer)
  breaks the process pool: the pool is rebuilt and every task that was in flight is retried
  *alone* (one task in flight), so a second death is attributable; a task that dies twice is
  written as status ``"failed"`` with the reason, and the sweep goes on.
* **Identical numbers** for any executor and number of workers: the worker only calls
  ``sensectl.simulate.run(config, planner, seed)``, whose streams derive from the scenario
  seed and the seed index alone.

Test hook: the environment variable ``SENSECTL_TEST_CRASH`` (read only in :func:`run_task`, in
the worker process) makes matching tasks kill their worker with ``os._exit(1)``. Its value is
a comma-separated list of ``planner:seed`` (every attempt) or ``planner:seed:first`` (the first
attempt only, so the retry succeeds). Set it in the parent's environment before the sweep
starts: every (re)built process pool hands the parent's current environment to its workers,
and Dask's local workers inherit it. Never set it outside tests.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import math
import multiprocessing as mp
import os
import shutil
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sensectl import forkserver, results
from sensectl.config import PLANNER_NAMES, RunConfig
from sensectl.runresult import SUMMARY_COLUMNS, RunResult

if TYPE_CHECKING:
    from sensectl.scenario import Scenario

#: Environment variable of the crash-injection test hook (see the module docstring).
CRASH_ENV = "SENSECTL_TEST_CRASH"
#: Attempts per task when its worker process dies (the first run plus one retry).
MAX_ATTEMPTS = 2
#: Statuses a run can end with: the simulator's three, plus ``failed`` (no result: an
#: exception or a dead worker). Only ``ok`` enters the statistics.
STATUSES = ("ok", "timeout", "diverged", "failed")



@dataclass(frozen=True)
class Recorded:
    """A run with its recordings, encoded in the worker; the parent only writes the bytes."""

    result: RunResult
    files: dict[str, bytes]  # file name -> content; empty when encoding failed
    warning: str = ""  # why encoding failed (the run's numbers are sound regardless)


Outcome = RunResult | Recorded | dict[str, Any]
ExecutorKind = Literal["process", "dask"]
Layout = Literal["flat", "grid"]


class SweepError(Exception):
    """Bad input found before anything ran (exit code 2): one message per problem."""

    def __init__(self, problems: str | Sequence[str]) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("; ".join(self.problems))


class FolderLockedError(SweepError):
    """The output folder is in use by another sensectl process."""


# --- tasks ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One run: a planner at a seed index (and a grid point), with the config it needs.

    Picklable (plain frozen dataclasses only), so it crosses process and machine boundaries.
    ``params`` holds the swept values of the point as ``(dotted name, value)`` pairs.
    """

    planner: str
    seed: int
    config: RunConfig
    point: str | None = None
    params: tuple[tuple[str, Any], ...] = ()
    attempt: int = 0

    @property
    def label(self) -> str:
        """Short name for messages: ``[point/]planner/seed-k``."""
        prefix = f"{self.point}/" if self.point is not None else ""
        return f"{prefix}{self.planner}/seed-{self.seed}"

    def run_dir(self, root: Path) -> Path:
        """The run's folder below ``root`` (see :func:`sensectl.results.run_dir`)."""
        return results.run_dir(root, self.planner, self.seed, self.point)

    def decorate(self, row: dict[str, Any]) -> dict[str, Any]:
        """The summary row with ``point`` and the swept parameters after ``seed``."""
        out: dict[str, Any] = {"planner": self.planner, "seed": self.seed}
        if self.point is not None:
            out["point"] = self.point
            out.update(self.params)
        out.update((k, v) for k, v in row.items() if k not in out)
        return out


def plan_tasks(
    scenario: Scenario,
    planners: Sequence[str],
    seeds: Iterable[int],
    *,
    use_grid: bool = True,
) -> list[Task]:
    """Every (seed, point, planner) task of ``scenario``, seed indices outermost.

    With ``use_grid`` and a ``[sweep]`` grid, one task per grid point (``p000``, ...);
    otherwise the base scenario only (flat layout).
    """
    points: list[tuple[str | None, tuple[tuple[str, Any], ...], RunConfig]]
    grid = scenario.grid_points() if use_grid else []
    if grid:
        points = [(name, tuple(values.items()), sc.to_config()) for name, values, sc in grid]
    else:
        points = [(None, (), scenario.to_config())]
    return [
        Task(planner=planner, seed=seed, config=config, point=point, params=params)
        for seed in seeds
        for point, params, config in points
        for planner in planners
    ]


def failure_row(task: Task, reason: str, wall_s: float = math.nan) -> dict[str, Any]:
    """A summary row for a run that produced no result (status ``"failed"``)."""
    row: dict[str, Any] = {column: math.nan for column in SUMMARY_COLUMNS}
    row.update(
        planner=task.planner, seed=task.seed, status="failed", reason=reason, wall_s=wall_s
    )
    return row


# --- the worker -------------------------------------------------------------------------------


def _crash_requested(task: Task) -> bool:
    spec = os.environ.get(CRASH_ENV, "")
    for entry in filter(None, (e.strip() for e in spec.split(","))):
        parts = entry.split(":")
        if len(parts) < 2 or parts[0] != task.planner or parts[1] != str(task.seed):
            continue
        if len(parts) > 2 and parts[2] == "first" and task.attempt > 0:
            continue
        return True
    return False


def run_task(task: Task) -> Outcome:
    """Worker: run one task and return its :class:`RunResult`, or a failure row.

    Pure apart from the test hook ``SENSECTL_TEST_CRASH`` (module docstring): writes nothing.
    Any exception of the simulation becomes status ``"failed"`` with ``reason`` = exception type
    and message; the simulator itself reports numerical trouble as ``diverged``/``timeout``.
    """
    if _crash_requested(task):
        os._exit(1)
    start = time.perf_counter()
    try:
        from sensectl.simulate import run

        return run(task.config, task.planner, task.seed)
    except Exception as exc:  # noqa: BLE001 - a run's failure must never fail the sweep
        return failure_row(task, f"{type(exc).__name__}: {exc}", time.perf_counter() - start)


def record_in_worker(
    worker: Callable[[Task], Outcome], metadata: dict[str, str], task: Task
) -> Outcome:
    """Worker: ``worker(task)``, then the run's recordings encoded where it ran.

    Encoding (~0.06 s a run) then runs in parallel on the workers instead of one after another
    in the parent; the bytes travel back with the result, so workers on other machines (Dask)
    need no access to the results folder. A recorder failure becomes ``Recorded.warning``.
    """
    outcome = worker(task)
    if not isinstance(outcome, RunResult):
        return outcome
    try:
        from sensectl.recording import encode_recordings

        return Recorded(outcome, encode_recordings(outcome, _metadata(task, metadata)))
    except Exception as exc:  # noqa: BLE001 - a recorder bug must not lose the run
        return Recorded(outcome, {}, f"recording failed: {type(exc).__name__}: {exc}")


def _watch_parent(main_pid: int, ppid: int) -> None:
    """Exit when the sweep's process dies (SIGKILL gives it no chance to end its workers).

    Dead means gone, replaced (pid reuse) or a zombie: a killed parent stays a zombie until
    its own parent reaps it, and meanwhile a fork-server worker keeps the server alive.
    """
    import psutil

    try:
        main = psutil.Process(main_pid)
    except psutil.Error:
        os._exit(1)
    while True:
        time.sleep(1.0)
        if os.getppid() != ppid:  # reparented: our parent (sweep or fork server) died
            os._exit(1)
        try:
            if not main.is_running() or main.status() == psutil.STATUS_ZOMBIE:
                os._exit(1)
        except psutil.NoSuchProcess:
            os._exit(1)
        except psutil.Error:
            pass


def _init_worker(main_pid: int, environ: dict[str, str]) -> None:
    """Process-pool worker initialiser: the parent's environment, Ctrl-C left to the parent,
    and a watchdog that ends the worker with the sweep's process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.clear()
    os.environ.update(environ)
    watchdog = threading.Thread(target=_watch_parent, args=(main_pid, os.getppid()),
                                daemon=True)
    watchdog.start()


# --- executors --------------------------------------------------------------------------------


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


#: Modules the fork server imports once, so that its forked workers start warm (the last one
#: runs one tiny run per planner: compiled code loaded before any worker is forked).
FORKSERVER_PRELOAD = forkserver.PRELOAD


def default_start_method() -> str:
    """``forkserver`` where available (workers fork from a warm server: no per-worker import
    of numpy/scipy/numba/pandas, seconds each), else ``spawn``. Never ``fork``: the parent may
    hold threads (rich's refresh thread, Dask's loop)."""
    return "forkserver" if forkserver.available() else "spawn"


class ProcessExecutor:
    """``ProcessPoolExecutor`` of ``jobs`` workers on a ``forkserver`` (or ``spawn``) context.

    Workers are started by a fork server that preloaded :data:`FORKSERVER_PRELOAD`; each pool
    hands its workers the parent's *current* environment (the fork server keeps the one it
    started with), so environment variables read at run time, such as the crash test hook,
    behave as with ``spawn``. Variables read at import time (e.g. BLAS thread counts) must be
    set before the first sweep of a process.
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
            initializer=_init_worker,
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
    (``distributed.scheduler.allowed-failures = 1``), after which the future raises
    ``KilledWorker`` and the run is written as ``"failed"``.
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


# --- progress ---------------------------------------------------------------------------------


class Progress(Protocol):
    """Where the sweep loop reports (the CLI draws a rich progress bar on stderr)."""

    def start(self, total: int, done: int) -> None:
        """``total`` tasks, ``done`` of them finished before (resume)."""
        ...

    def advance(self, task: Task, status: str) -> None:
        """One run finished with ``status``."""
        ...

    def note(self, message: str) -> None:
        """A line for the user (pool rebuilt, recording failed, ...)."""
        ...

    def stop(self) -> None:
        """The loop ended (normally or not)."""
        ...


class SilentProgress:
    """A :class:`Progress` that reports nothing."""

    def start(self, total: int, done: int) -> None:
        pass

    def advance(self, task: Task, status: str) -> None:
        pass

    def note(self, message: str) -> None:
        pass

    def stop(self) -> None:
        pass


# --- writing one run (the parent only) --------------------------------------------------------


def _metadata(task: Task, extra: dict[str, str]) -> dict[str, str]:
    meta = dict(extra)
    meta.update(planner=task.planner, seed=str(task.seed))
    if task.point is not None:
        meta["point"] = task.point
        meta.update((name, repr(value)) for name, value in task.params)
    return meta


def write_run(root: Path, task: Task, outcome: Outcome, *, progress: Progress) -> dict[str, Any]:
    """Write one finished run below ``root``; ``summary.json`` last. Returns its row.

    Any leftover of an earlier, interrupted write of this run (no ``summary.json``) is removed
    first. Every file is written atomically (temporary file + rename). A recorder failure is
    reported through ``progress.note`` but does not fail the run: its numbers are sound.
    """
    path = task.run_dir(root)
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    files: dict[str, bytes] = {}
    if isinstance(outcome, Recorded):
        files = outcome.files
        if outcome.warning:
            progress.note(f"warning: {task.label}: {outcome.warning}")
        outcome = outcome.result
    if isinstance(outcome, RunResult):
        results.atomic_write_columns(path / results.TIMESERIES, outcome.timeseries)
        results.atomic_write_columns(path / results.PLAN, outcome.plan)
        for name, data in files.items():
            results.atomic_write_bytes(path / name, data)
        row = dict(outcome.summary)
    else:
        row = dict(outcome)
    row = task.decorate(row)
    results.atomic_write_json(path / results.RUN_SUMMARY, row)
    return row


def _done_row(task: Task, root: Path) -> dict[str, Any] | None:
    """The row of a finished run (its ``summary.json``), or ``None`` if it still has to run."""
    path = task.run_dir(root) / results.RUN_SUMMARY
    if not path.exists():
        return None
    try:
        return results.read_run_summary(path)
    except (OSError, ValueError):
        return None  # unreadable (cannot happen with atomic writes): run it again


# --- the loop ---------------------------------------------------------------------------------


@dataclass
class ExecutionReport:
    """What :func:`execute` did: statuses of every task (skipped ones included)."""

    total: int = 0
    skipped: int = 0
    ran: int = 0
    retried: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    not_ok: list[tuple[str, str, str]] = field(default_factory=list)  # (label, status, reason)


def execute(
    tasks: Sequence[Task],
    root: Path,
    make: Callable[[], Executor],
    *,
    record: bool = True,
    metadata: dict[str, str] | None = None,
    progress: Progress | None = None,
    worker: Callable[[Task], Outcome] = run_task,
    max_attempts: int = MAX_ATTEMPTS,
    poll: float = 0.5,
) -> ExecutionReport:
    """Run the tasks not done yet, writing each result as it arrives.

    Parameters
    ----------
    tasks : every task of the sweep; those with a ``summary.json`` below ``root`` are skipped.
    root : the results folder (locked by the caller).
    make : builds the executor, only when some task remains.
    record : recordings (``sensectl.recording``) for each run, encoded by the workers
        (:func:`record_in_worker`) and written here.
    metadata : string metadata for the recordings (scenario, digest, ...).
    progress : where to report; silent by default.
    worker : the top-level worker function (picklable).
    max_attempts : attempts of a task whose worker process died.
    poll : seconds between wake-ups while waiting (keeps Ctrl-C responsive).

    Raises
    ------
    KeyboardInterrupt
        After ending the workers and removing the run being written: nothing partial is left.
    """
    progress = progress or SilentProgress()
    meta = metadata or {}
    if record:
        worker = functools.partial(record_in_worker, worker, meta)
    report = ExecutionReport(total=len(tasks))
    todo: deque[Task] = deque()
    for task in tasks:
        done_row = _done_row(task, root)
        if done_row is None:
            todo.append(task)
        else:
            report.skipped += 1
            _count(report, task, done_row)
    progress.start(report.total, report.skipped)
    if not todo:
        progress.stop()
        return report

    suspects: deque[Task] = deque()  # lost with a broken pool: retried one at a time, alone
    inflight: dict[Future[Outcome], Task] = {}
    writing: Path | None = None
    executor = make()
    broken = False  # the pool broke: take the in-flight futures' results, then restart
    lost: list[Task] = []  # tasks lost with the current break
    cancel = True
    try:
        while todo or suspects or inflight:
            if not broken:
                broken = _fill(executor, worker, todo, suspects, inflight)
            if inflight:
                for future in executor.wait(set(inflight), poll):
                    task = inflight.pop(future)
                    outcome, died = _outcome(executor, future, task, max_attempts)
                    del future  # with its result: nothing but ``outcome`` holds it now
                    if died:
                        broken = True
                        if outcome is None:  # retry it alone once the pool is rebuilt
                            lost.append(task)
                            suspects.append(replace(task, attempt=task.attempt + 1))
                            report.retried += 1
                            continue
                        progress.note(f"warning: {task.label} killed its worker process on "
                                      f"each of {max_attempts} attempts: marked failed")
                    assert outcome is not None
                    writing = task.run_dir(root)
                    row = write_run(root, task, outcome, progress=progress)
                    writing = None
                    del outcome
                    report.ran += 1
                    _count(report, task, row)
                    progress.advance(task, str(row.get("status")))
            if broken and not inflight:
                if lost:
                    labels = ", ".join(t.label for t in lost)
                    progress.note(
                        f"warning: a worker process died; rebuilding the pool and retrying the "
                        f"{len(lost)} run(s) in flight one at a time ({labels})"
                    )
                    lost = []
                executor.restart()
                broken = False
        cancel = False
    finally:
        executor.close(cancel=cancel)
        if writing is not None and not (writing / results.RUN_SUMMARY).exists():
            shutil.rmtree(writing, ignore_errors=True)
        progress.stop()
    return report


def _outcome(
    executor: Executor, future: Future[Outcome], task: Task, max_attempts: int
) -> tuple[Outcome | None, bool]:
    """``(outcome, died)`` of a finished future; ``died``: its worker process died.

    The outcome is ``None`` when the worker died and a retry is due, a failure row when the
    worker died on the last attempt or the future raised anything else.
    """
    try:
        return future.result(), False
    except Exception as exc:  # noqa: BLE001 - every error becomes a row, never a crash
        if not executor.is_broken(exc):
            return failure_row(task, f"{type(exc).__name__}: {exc}"), False
        if task.attempt + 1 < max_attempts:
            return None, True
        reason = f"worker process died ({type(exc).__name__}) on each of {max_attempts} attempts"
        return failure_row(task, reason), True


def _fill(
    executor: Executor,
    worker: Callable[[Task], Outcome],
    todo: deque[Task],
    suspects: deque[Task],
    inflight: dict[Future[Outcome], Task],
) -> bool:
    """Submit work: suspects one at a time and alone, otherwise up to the capacity.

    Returns True when the pool turned out to be broken on submission.
    """
    while True:
        if suspects:
            if inflight:
                return False
            source = suspects
        elif todo and len(inflight) < executor.capacity:
            source = todo
        else:
            return False
        task = source.popleft()
        try:
            future = executor.submit(worker, task)
        except Exception as exc:
            if not executor.is_broken(exc):
                raise
            source.appendleft(task)  # the pool broke under us: resubmit after the restart
            return True
        inflight[future] = task


def _count(report: ExecutionReport, task: Task, row: dict[str, Any]) -> None:
    status = str(row.get("status", "failed"))
    report.statuses[status] += 1
    if status != "ok":
        reason = row.get("reason")
        report.not_ok.append((task.label, status, reason if isinstance(reason, str) else ""))


# --- the folder: checks, lock, digest ---------------------------------------------------------


def check_output_dir(path: Path) -> list[str]:
    """Problems with writing results to ``path`` (nothing is created)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            return [f"--out: {path} exists and is not a folder"]
        if not os.access(path, os.W_OK | os.X_OK):
            return [f"--out: {path} is not writable"]
        return []
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return [f"--out: cannot create {path}: {ancestor} is not a folder"]
    if not os.access(ancestor, os.W_OK | os.X_OK):
        return [f"--out: cannot create {path}: {ancestor} is not writable"]
    return []


class FolderLock:
    """An exclusive, non-blocking ``fcntl.flock`` on ``DIR/.lock`` (dies with the process)."""

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / results.LOCK
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock or raise :class:`FolderLockedError` naming the holder's pid."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = ""
            with contextlib.suppress(OSError, ValueError):
                holder = f" (pid {int(os.pread(fd, 32, 0).decode().strip())})"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EACCES, errno.EAGAIN):
                raise FolderLockedError(
                    f"{self.path.parent} is in use by another sensectl process{holder}; "
                    "wait for it to finish or choose another --out"
                ) from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Drop the lock (the file stays: deleting lock files races with new holders)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def check_folder(root: Path, digest: str, layout: Layout, *, force: bool) -> dict[str, Any] | None:
    """Check that ``root`` holds nothing but this scenario; with ``force``, clear other results.

    Returns the previous manifest when the folder holds this scenario (resume), else ``None``.
    Raises :class:`SweepError` for a folder holding another digest or layout (without force).
    """
    manifest = results.read_manifest(root)
    has_runs = (root / results.RUNS).exists()
    if manifest is None and not has_runs:
        return None
    if manifest is not None:
        same_layout = manifest.get("layout", layout) == layout
        if manifest.get("digest") == digest and same_layout:
            return manifest
    if not force:
        if manifest is None:
            what = "runs of an unknown scenario (no manifest.json)"
        elif manifest.get("digest") != digest:
            what = (f"results of a different scenario (digest {str(manifest.get('digest'))[:12]}, "
                    f"this one {digest[:12]})")
        else:
            what = (f"{manifest.get('layout')} results of this scenario (this is a {layout} one: "
                    "`sensectl run` ignores the grid, `sensectl sweep` uses it)")
        raise SweepError(f"--out: {root} holds {what}; use --force to replace them "
                         "or choose another --out")
    clear_results(root)
    return None


def remove_stale_temporaries(root: Path) -> None:
    """Remove temporary files a killed writer left beside ``manifest.json``/``summary.parquet``.

    Only called under the folder lock (no live writer). Unfinished run folders are cleared by
    :func:`write_run` when their run is redone.
    """
    for name in (results.MANIFEST, results.SUMMARY):
        for tmp in root.glob(f".{name}.*.tmp"):
            tmp.unlink(missing_ok=True)


def clear_results(root: Path) -> None:
    """Remove the results sensectl wrote into ``root`` (runs, tables, manifest, report)."""
    shutil.rmtree(root / results.RUNS, ignore_errors=True)
    shutil.rmtree(root / results.REPORT, ignore_errors=True)
    for name in (results.SUMMARY, results.MANIFEST):
        (root / name).unlink(missing_ok=True)


# --- the whole command ------------------------------------------------------------------------


class SweepOptions(BaseModel):
    """The options of ``sensectl run`` / ``sensectl sweep``, validated once at the edge.

    ``seeds`` are the seed indices to run; ``planners`` default to the scenario's.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    out: Path
    seeds: tuple[int, ...]
    planners: tuple[str, ...] | None = None
    use_grid: bool = True
    executor: ExecutorKind = "process"
    jobs: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1)
    scheduler: str | None = None
    record: bool = True
    force: bool = False
    command: tuple[str, ...] = ()

    @field_validator("seeds")
    @classmethod
    def _seeds_nonnegative(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if not value:
            raise ValueError("at least one seed is needed")
        if any(k < 0 for k in value):
            raise ValueError("seed indices are 0-based and cannot be negative")
        if len(set(value)) != len(value):
            raise ValueError("seed indices repeat")
        return value

    @field_validator("planners")
    @classmethod
    def _known_planners(cls, value: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if value is None:
            return None
        if not value:
            raise ValueError("at least one planner is needed")
        unknown = [p for p in value if p not in PLANNER_NAMES]
        if unknown:
            raise ValueError(
                f"unknown planner {', '.join(map(repr, unknown))} "
                f"(known: {', '.join(PLANNER_NAMES)})"
            )
        return tuple(dict.fromkeys(value))

    @model_validator(mode="after")
    def _scheduler_needs_dask(self) -> SweepOptions:
        if self.scheduler is not None and self.executor != "dask":
            raise ValueError("--scheduler needs --executor dask")
        return self


@dataclass
class SweepOutcome:
    """The result of :func:`run_sweep`: the folder, what ran, and the rebuilt summary table."""

    root: Path
    report: ExecutionReport
    summary: pd.DataFrame
    tasks: list[Task]

    @property
    def exit_code(self) -> int:
        """0 when every run of this invocation is ``ok``, else 1."""
        return 0 if not self.report.not_ok else 1


def _layout(scenario: Scenario, use_grid: bool) -> Layout:
    return "grid" if use_grid and scenario.grid_points() else "flat"


def run_sweep(
    scenario: Scenario,
    options: SweepOptions,
    *,
    progress: Progress | None = None,
    make: Callable[[], Executor] | None = None,
    worker: Callable[[Task], Outcome] = run_task,
) -> SweepOutcome:
    """Run (or resume) a sweep of ``scenario`` into ``options.out``; see the module docstring.

    Validates before creating anything, takes the folder lock, checks the digest (refusing or,
    with ``force``, clearing), writes ``manifest.json``, runs the remaining tasks, rebuilds
    ``summary.parquet`` and completes the manifest.

    Raises
    ------
    SweepError
        Bad input or a folder that cannot be used (nothing was written).
    KeyboardInterrupt
        Interrupted: workers ended, nothing partial left, manifest marked ``interrupted``.
    """
    problems = check_output_dir(options.out)
    if problems:
        raise SweepError(problems)
    planners = options.planners or tuple(scenario.planners)
    tasks = plan_tasks(scenario, planners, options.seeds, use_grid=options.use_grid)
    layout = _layout(scenario, options.use_grid)
    digest = scenario.digest()
    root = Path(options.out)
    progress = progress or SilentProgress()
    if make is None:
        def make() -> Executor:
            return make_executor(options.executor, options.jobs, options.scheduler)

    root.mkdir(parents=True, exist_ok=True)
    with FolderLock(root):
        previous = check_folder(root, digest, layout, force=options.force)
        remove_stale_temporaries(root)
        manifest = results.build_manifest(
            digest=digest,
            layout=layout,
            scenario=scenario.resolved(),
            command=options.command,
            invocation={
                "planners": list(planners),
                "seeds": list(options.seeds),
                "points": _points(tasks),
                "executor": options.executor,
                "jobs": options.jobs,
                "scheduler": options.scheduler,
                "record": options.record,
                "force": options.force,
            },
            started=results.utc_now(),
            previous=previous,
        )
        results.write_manifest(root, manifest)
        metadata = {"scenario": str(scenario.name), "digest": digest}
        try:
            report = execute(tasks, root, make, record=options.record, metadata=metadata,
                             progress=progress, worker=worker)
        except BaseException:
            manifest.update(status="interrupted", finished=results.utc_now())
            with contextlib.suppress(Exception):
                results.rebuild_summary(root)
                results.write_manifest(root, manifest)
            raise
        summary = results.rebuild_summary(root)
        manifest.update(
            status="complete",
            finished=results.utc_now(),
            counts={"total": report.total, "skipped": report.skipped, "ran": report.ran,
                    **dict(report.statuses)},
        )
        results.write_manifest(root, manifest)
    return SweepOutcome(root=root, report=report, summary=summary, tasks=tasks)


def _points(tasks: Sequence[Task]) -> dict[str, dict[str, Any]]:
    points: dict[str, dict[str, Any]] = {}
    for task in tasks:
        if task.point is not None:
            points.setdefault(task.point, dict(task.params))
    return points


def iter_rows(outcome: SweepOutcome) -> Iterator[dict[str, Any]]:
    """The summary rows of this invocation's tasks (read back from their ``summary.json``)."""
    for task in outcome.tasks:
        path = task.run_dir(outcome.root) / results.RUN_SUMMARY
        if path.exists():
            yield results.read_run_summary(path)

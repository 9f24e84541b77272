"""Sweeps: seed indices x grid points x planners as independent tasks, run on a process pool or
a Dask cluster, written into one results folder (the orchestration layer).

Modules, each owning one concern:

* :mod:`~sensectl.sweep.tasks` : :class:`Task`, :func:`plan_tasks`, what a worker returns
  (:data:`Outcome`, :class:`Recorded`) and the row of a run that produced nothing.
* :mod:`~sensectl.sweep.worker` : what runs in a worker process (:func:`run_task`,
  :func:`record_in_worker`), its initialiser and the watchdog that ends it with the sweep.
* :mod:`~sensectl.sweep.executors` : the :class:`Executor` protocol, :class:`ProcessExecutor`,
  :class:`DaskExecutor`, :func:`make_executor`.
* :mod:`~sensectl.sweep.tls` : the client's certificates for a ``tls://`` Dask scheduler
  (:class:`TLSFiles` or Dask's TLS configuration), checked before connecting
  (:class:`TLSConfigError`).
* :mod:`~sensectl.sweep.engine` : the loop (:func:`execute`: in-flight accounting, retries,
  :class:`ExecutionReport`), writing one run (:func:`write_run`), the :class:`Progress`
  protocol it reports through (it never prints).
* :mod:`~sensectl.sweep.folder` : the results folder's guard (:func:`check_output_dir`,
  :class:`FolderLock`, :func:`check_folder`, clearing and clean-up) and its errors.
* :mod:`~sensectl.sweep.faults` : faults of the environment (:class:`SweepStopped` after the
  start, :class:`SchedulerUnreachableError` before it, :class:`ExecutorLost`) and their words.
* :mod:`~sensectl.sweep.command` : the whole sweep, :func:`run_sweep`, from a
  :class:`SweepRequest` of plain, already validated values (the command line validates its
  options in :mod:`sensectl.cli_options`).

Guarantees (``docs/method.md``, "Reproducibility" and "Results contract"):

* **Resume.** A run whose ``summary.json`` exists is done and never redone; the others are run.
  A folder holding another scenario digest (or the other layout) is refused unless ``force``.
* **One writer per folder.** :class:`FolderLock` holds ``fcntl.flock`` on ``DIR/.lock``; the
  OS drops it when the process dies, so a killed sweep never blocks its own resume.
* **Only the parent writes files**, as results arrive: at most ``Executor.capacity`` results
  are in flight, so a sweep of any size keeps the parent's memory flat.
* **Crash isolation.** A worker process that dies (``os._exit``, a signal, the OOM killer)
  breaks the process pool: the pool is rebuilt and every task that was in flight is retried
  *alone* (one task in flight), so a second death is attributable; a task that dies twice is
  written as status ``"failed"`` with the reason, and the sweep goes on.
* **Faults of the environment** (disk full, a folder that refuses writes or vanishes, a lost
  Dask scheduler or every worker) stop the sweep with :class:`SweepStopped`: finished runs
  kept, nothing partial, manifest ``interrupted``; the same request resumes.
* **Identical numbers** for any executor and number of workers: the worker only calls
  ``sensectl.simulate.run(config, planner, seed)``, whose streams derive from the scenario
  seed and the seed index alone.

Faults are injected by tests through the ``worker`` argument of :func:`run_sweep` and
:func:`execute` (a picklable wrapper of :func:`run_task`), never by production code.
"""

from __future__ import annotations

from sensectl.sweep.command import SweepOutcome, SweepRequest, iter_rows, run_sweep
from sensectl.sweep.engine import (
    ExecutionReport,
    Progress,
    SilentProgress,
    execute,
    write_run,
)
from sensectl.sweep.executors import (
    CONNECT_TIMEOUT,
    FORKSERVER_PRELOAD,
    DaskExecutor,
    Executor,
    ExecutorKind,
    ProcessExecutor,
    default_start_method,
    make_executor,
)
from sensectl.sweep.faults import (
    ExecutorLost,
    SchedulerUnreachableError,
    SweepStopped,
    os_error_fact,
)
from sensectl.sweep.folder import (
    FolderLock,
    FolderLockedError,
    FolderMismatchError,
    FolderWatch,
    Layout,
    OutputFolderError,
    SweepError,
    check_folder,
    check_output_dir,
    clear_results,
    layout_of,
    remove_stale_temporaries,
)
from sensectl.sweep.tasks import (
    MAX_ATTEMPTS,
    STATUSES,
    Outcome,
    Recorded,
    Task,
    failure_row,
    plan_tasks,
)
from sensectl.sweep.tls import TLSConfigError, TLSFiles
from sensectl.sweep.worker import record_in_worker, run_task

__all__ = [
    "CONNECT_TIMEOUT", "FORKSERVER_PRELOAD", "MAX_ATTEMPTS", "STATUSES", "DaskExecutor",
    "ExecutionReport", "Executor", "ExecutorKind", "ExecutorLost", "FolderLock",
    "FolderLockedError", "FolderMismatchError", "Layout", "Outcome", "OutputFolderError",
    "ProcessExecutor", "Progress", "Recorded", "SchedulerUnreachableError", "SilentProgress",
    "SweepError", "SweepOutcome", "SweepRequest", "SweepStopped", "TLSConfigError", "TLSFiles",
    "Task", "check_folder",
    "check_output_dir", "clear_results", "default_start_method", "execute", "failure_row",
    "FolderWatch", "iter_rows", "layout_of", "make_executor", "os_error_fact",
    "plan_tasks", "record_in_worker", "remove_stale_temporaries", "run_sweep", "run_task",
    "write_run",
]


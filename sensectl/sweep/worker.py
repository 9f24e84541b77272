"""What runs in a worker process: one task in, one outcome out, nothing written.

:func:`run_task` is the production worker (a top-level function: picklable by reference, for
any executor); :func:`record_in_worker` wraps a worker to encode the run's recordings where it
ran. :func:`init_worker` prepares each process-pool worker (the parent's environment, Ctrl-C
left to the parent, a watchdog that ends the worker with the sweep's process).

A worker never writes files: only the parent does (:func:`sensectl.sweep.engine.write_run`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from sensectl.runresult import NUMERIC_ENV, NUMERIC_ENVIRONMENT, RunResult
from sensectl.sweep.tasks import Outcome, Recorded, Task, failure_row


def run_task(task: Task) -> Outcome:
    """Worker: run one task and return its :class:`RunResult`, or a failure row.

    Pure: writes nothing. Any exception of the simulation becomes status ``"failed"`` with
    ``reason`` = exception type and message; the simulator itself reports numerical trouble as
    ``diverged``/``timeout``. The numbers depend on the task alone
    (``sensectl.simulate.run(config, planner, seed)`` derives its streams from the scenario seed
    and the seed index), so they are identical for any executor and number of workers.
    """
    start = time.perf_counter()
    single_threaded_blas()
    outcome: RunResult | dict[str, Any]
    try:
        from sensectl.simulate import run

        outcome = run(task.config, task.planner, task.seed)
    except Exception as exc:  # noqa: BLE001 - a run's failure must never fail the sweep
        outcome = failure_row(task, f"{type(exc).__name__}: {exc}", time.perf_counter() - start)
    stamp(outcome.summary if isinstance(outcome, RunResult) else outcome)
    return outcome


def stamp(row: dict[str, Any]) -> None:
    """Add this worker's numeric environment to a summary row: its ``id`` as the column
    ``numeric_env`` (the summary table's) and the whole fingerprint as ``numeric_environment``
    (``summary.json`` only; :func:`sensectl.numeric_env.fingerprint`)."""
    from sensectl.numeric_env import fingerprint

    doc = fingerprint()
    row[NUMERIC_ENV] = doc["id"]
    row[NUMERIC_ENVIRONMENT] = dict(doc)


@functools.cache
def single_threaded_blas() -> None:
    """Limit BLAS/LAPACK to one thread in this worker process (once per process).

    The runs are small (3 x 3 matrices, SLSQP's subproblems of ~20 variables); a sweep already
    puts one worker on each core, and a multi-threaded OpenBLAS in each of them oversubscribes
    the cores: SLSQP ran 4-6x slower in a 2-worker sweep (measured). Workers only: a process
    that calls ``simulate.run`` itself keeps its own setting.
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def record_in_worker(
    worker: Callable[[Task], Outcome], metadata: dict[str, str], task: Task,
    seeds: frozenset[int] | None = None,
) -> Outcome:
    """Worker: ``worker(task)``, then, for a recorded run (seed index in ``seeds``; every run
    when ``seeds`` is None), its recordings encoded where it ran; an unrecorded run comes back
    without its plan history (``plan`` empty: the parent writes no ``plan.parquet``, and the
    table does not travel).

    Encoding (~0.06 s a run) then runs in parallel on the workers instead of one after another
    in the parent; the bytes travel back with the result, so workers on other machines (Dask)
    need no access to the results folder. A recorder failure becomes ``Recorded.warning``.
    """
    outcome = worker(task)
    if not isinstance(outcome, RunResult):
        return outcome
    if seeds is not None and task.seed not in seeds:
        return dataclasses.replace(outcome, plan={}) if outcome.plan else outcome
    try:
        from sensectl.recording import encode_recordings

        files = encode_recordings(outcome, recording_metadata(task, metadata))
        return Recorded(outcome, files)
    except Exception as exc:  # noqa: BLE001 - a recorder bug must not lose the run
        return Recorded(outcome, {}, f"recording failed: {type(exc).__name__}: {exc}")


def recording_metadata(task: Task, extra: dict[str, str]) -> dict[str, str]:
    """The string metadata of a run's recordings: ``extra`` plus the task's names and values."""
    meta = dict(extra)
    meta.update(planner=task.planner, seed=str(task.seed))
    if task.point is not None:
        meta["point"] = task.point
        meta.update((name, repr(value)) for name, value in task.params)
    return meta


def init_worker(main_pid: int, environ: dict[str, str]) -> None:
    """Process-pool worker initialiser: the parent's environment, Ctrl-C left to the parent,
    and a watchdog that ends the worker with the sweep's process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.clear()
    os.environ.update(environ)
    watchdog = threading.Thread(target=_watch_parent, args=(main_pid, os.getppid()),
                                daemon=True)
    watchdog.start()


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

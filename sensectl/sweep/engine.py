"""The sweep loop: run the tasks not done yet on an executor, write each result as it arrives,
retry the tasks a dead worker took with it, and account for every task.

:func:`execute` owns the in-flight accounting (at most ``Executor.capacity`` results in the
parent at once, so a sweep of any size keeps the parent's memory flat), the retries (the tasks
in flight when a worker process died are retried *alone*, one at a time, so that a second
death is attributable; a task that dies :data:`~sensectl.sweep.tasks.MAX_ATTEMPTS` times is
written as ``"failed"`` and the sweep goes on) and the :class:`ExecutionReport`. Only the parent
writes files (:func:`write_run`); a run is done when its ``summary.json`` exists.

The engine never prints: it reports through the :class:`Progress` protocol (the CLI draws a
progress bar; :class:`SilentProgress` reports nothing).

Faults of the environment stop the loop with :class:`~sensectl.sweep.faults.SweepStopped`
(counting the finished runs): a write that fails (disk full, quota, read-only, permissions),
the results folder deleted or moved away (checked before each write, so that no write recreates
it), or the executor lost. The run being written is removed, so nothing partial is left. A
finished run whose files do not read back (``sensectl.results.run_problem``) is run again,
and said through ``progress.note``.
"""

from __future__ import annotations

import functools
import shutil
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from sensectl import results
from sensectl.runresult import RunResult
from sensectl.sweep.executors import Executor
from sensectl.sweep.faults import ExecutorLost, SweepStopped, os_error_fact, write_fault
from sensectl.sweep.folder import FolderWatch
from sensectl.sweep.tasks import MAX_ATTEMPTS, Outcome, Recorded, Task, failure_row
from sensectl.sweep.worker import record_in_worker, run_task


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


@dataclass
class ExecutionReport:
    """What :func:`execute` did: statuses of every task (skipped ones included)."""

    total: int = 0
    skipped: int = 0
    ran: int = 0
    retried: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    not_ok: list[tuple[str, str, str]] = field(default_factory=list)  # (label, status, reason)


# --- one run's folder (the parent only) ---------------------------------------------------------


def write_run(root: Path, task: Task, outcome: Outcome, *, progress: Progress) -> dict[str, Any]:
    """Write one finished run below ``root``; ``summary.json`` last. Returns its row.

    Every run gets ``timeseries.parquet`` (and ``optimum.parquet`` when it has one); a recorded
    run (a :class:`Recorded` outcome) also ``plan.parquet`` and its recordings.

    Any leftover of an earlier, interrupted write of this run (no ``summary.json``) is removed
    first. Every file is written atomically (temporary file + rename). A recorder failure is
    reported through ``progress.note`` but does not fail the run: its numbers are sound.
    """
    path = task.run_dir(root)
    if path.exists():
        shutil.rmtree(path)
    _make_below(root, path)
    files: dict[str, bytes] = {}
    recorded = isinstance(outcome, Recorded)
    if isinstance(outcome, Recorded):
        files = outcome.files
        if outcome.warning:
            progress.note(f"warning: {task.label}: {outcome.warning}")
        outcome = outcome.result
    if isinstance(outcome, RunResult):
        results.atomic_write_columns(path / results.TIMESERIES, outcome.timeseries)
        if recorded:  # the plan history is part of a run's record (``--record``)
            results.atomic_write_columns(path / results.PLAN, outcome.plan)
        if outcome.optimum is not None:
            results.atomic_write_columns(path / results.OPTIMUM, outcome.optimum)
        for name, data in files.items():
            results.atomic_write_bytes(path / name, data)
        row = dict(outcome.summary)
    else:
        row = dict(outcome)
    row = task.decorate(row)
    results.atomic_write_json(path / results.RUN_SUMMARY, row)
    return row


def _make_below(root: Path, path: Path) -> None:
    """Create ``path`` and its missing parents below ``root``, never ``root`` itself: a results
    folder deleted while the sweep runs must not come back as an empty one."""
    current = root
    for part in path.relative_to(root).parts:
        current = current / part
        current.mkdir(exist_ok=True)


def _lacks_record(run: Path, row: dict[str, Any]) -> bool:
    """Whether the finished run in ``run`` (summary ``row``) has no record: a run that produced
    a result writes ``plan.parquet`` exactly when it is recorded (a failed run has nothing to
    record)."""
    return row.get("status") != "failed" and not (run / results.PLAN).exists()


def _done_row(task: Task, root: Path, progress: Progress) -> dict[str, Any] | None:
    """The row of a finished run (its ``summary.json``), or ``None`` if it still has to run.

    A run whose files do not read back (damaged outside sensectl: atomic writes leave nothing
    partial) is run again, and the progress is told why.
    """
    run = task.run_dir(root)
    if not (run / results.RUN_SUMMARY).exists():
        return None
    problem = results.run_problem(run)
    if problem is None:
        try:
            return results.read_run_summary(run / results.RUN_SUMMARY)
        except (OSError, ValueError) as exc:
            problem = f"{run / results.RUN_SUMMARY} cannot be read ({exc})"
    progress.note(f"warning: {task.label}: {problem}: running it again")
    return None


# --- the loop -----------------------------------------------------------------------------------


def execute(
    tasks: Sequence[Task],
    root: Path,
    make: Callable[[], Executor],
    *,
    record: bool | frozenset[int] = True,
    metadata: dict[str, str] | None = None,
    progress: Progress | None = None,
    worker: Callable[[Task], Outcome] = run_task,
    max_attempts: int = MAX_ATTEMPTS,
    poll: float = 0.5,
) -> ExecutionReport:
    """Run the tasks not done yet, writing each result as it arrives.

    Parameters
    ----------
    tasks : every task of the sweep; those with a ``summary.json`` below ``root`` are skipped,
        unless they are to be recorded and were not (they run again: the same numbers).
    root : the results folder (locked by the caller).
    make : builds the executor, only when some task remains.
    record : which runs keep their record, the plan history (``plan.parquet``) and the
        recordings (``sensectl.recording``): every run (``True``), none (``False``), or the runs
        of these seed indices (a set); encoded by the workers
        (:func:`~sensectl.sweep.worker.record_in_worker`) and written here.
    metadata : string metadata for the recordings (scenario, digest, ...).
    progress : where to report; silent by default.
    worker : the top-level worker function (picklable); tests pass one that injects faults.
    max_attempts : attempts of a task whose worker process died.
    poll : seconds between wake-ups while waiting (keeps Ctrl-C responsive).

    Raises
    ------
    KeyboardInterrupt
        After ending the workers and removing the run being written: nothing partial is left.
    """
    progress = progress or SilentProgress()
    seeds = None if record is True else frozenset(record or ())
    worker = functools.partial(record_in_worker, worker, metadata or {}, seeds=seeds)
    report = ExecutionReport(total=len(tasks))
    todo = _remaining(tasks, root, seeds, report, progress)
    progress.start(report.total, report.skipped)
    if not todo:
        progress.stop()
        return report
    _Loop(root, make(), worker, todo, report, progress, max_attempts, poll).run()
    return report


def _remaining(
    tasks: Sequence[Task], root: Path, seeds: frozenset[int] | None, report: ExecutionReport,
    progress: Progress,
) -> deque[Task]:
    """The tasks to run: those without a readable ``summary.json``, and the finished ones that
    lack the record asked for now (``seeds``: their seed indices; ``None``: every run). The
    others are counted in ``report`` as skipped."""
    todo: deque[Task] = deque()
    unrecorded = 0  # finished, but without the record asked for now
    for task in tasks:
        row = _done_row(task, root, progress)
        if row is not None and (seeds is None or task.seed in seeds) and _lacks_record(
                task.run_dir(root), row):
            unrecorded += 1
            row = None
        if row is None:
            todo.append(task)
        else:
            report.skipped += 1
            _count(report, task, row)
    if unrecorded:
        progress.note(f"recording {unrecorded} finished run(s) that were run without "
                      f"their record (--record): running them again (the same numbers)")
    return todo


class _Loop:
    """One execution: submit, collect, write, and recover from a broken pool.

    ``todo`` runs up to the executor's capacity; a task lost with a broken pool becomes a
    *suspect*, retried alone once the pool is rebuilt (:meth:`_recover`). ``writing`` is the run
    folder being written, removed if the loop stops before its ``summary.json``.
    """

    def __init__(
        self, root: Path, executor: Executor, worker: Callable[[Task], Outcome],
        todo: deque[Task], report: ExecutionReport, progress: Progress, max_attempts: int,
        poll: float,
    ) -> None:
        self.root, self.executor, self.worker = root, executor, worker
        self.todo, self.report, self.progress = todo, report, progress
        self.max_attempts, self.poll = max_attempts, poll
        self.suspects: deque[Task] = deque()  # lost with a broken pool: retried alone
        self.inflight: dict[Future[Outcome], Task] = {}
        self.lost: list[Task] = []  # tasks lost with the current break
        self.broken = False  # the pool broke: take the in-flight results, then restart
        self.writing: Path | None = None
        self.watch = FolderWatch(root) if root.is_dir() else None

    def run(self) -> None:
        """Until every task is written (or a fault stops the loop: nothing partial is left)."""
        cancel = True
        try:
            while self.todo or self.suspects or self.inflight:
                if not self.broken:
                    self.broken = _fill(self.executor, self.worker, self.todo, self.suspects,
                                        self.inflight)
                if self.inflight:
                    for future in self.executor.wait(set(self.inflight), self.poll):
                        self._collect(future)
                if self.broken and not self.inflight:
                    self._recover()
            cancel = False
        except ExecutorLost as exc:
            raise SweepStopped(str(exc), "cluster", self.report.skipped + self.report.ran,
                               self.report.total) from exc
        finally:
            self._close(cancel)

    def _collect(self, future: Future[Outcome]) -> None:
        """Take one finished future: write its outcome, or queue its task for a retry."""
        task = self.inflight.pop(future)
        outcome, died = _outcome(self.executor, future, task, self.max_attempts)
        del future  # with its result: nothing but ``outcome`` holds it now
        if died:
            self.broken = True
            if outcome is None:  # retry it alone once the pool is rebuilt
                self.lost.append(task)
                self.suspects.append(replace(task, attempt=task.attempt + 1))
                self.report.retried += 1
                return
            self.progress.note(f"warning: {task.label} killed its worker process on each of "
                               f"{self.max_attempts} attempts: marked failed")
        assert outcome is not None
        self._write(task, outcome)

    def _write(self, task: Task, outcome: Outcome) -> None:
        """Write one run (``summary.json`` last) and count it; a write fault stops the loop
        with the finished runs kept."""
        watch = self.watch
        if watch is not None and not watch.intact():
            raise _gone(watch, self.report)
        self.writing = task.run_dir(self.root)
        try:
            row = write_run(self.root, task, outcome, progress=self.progress)
        except OSError as exc:
            if watch is not None and not watch.intact():
                raise _gone(watch, self.report) from exc
            raise _write_stopped(exc, self.writing, self.report) from exc
        self.writing = None
        self.report.ran += 1
        _count(self.report, task, row)
        self.progress.advance(task, str(row.get("status")))

    def _recover(self) -> None:
        """Rebuild a broken pool once its in-flight results are in, saying which runs retry."""
        if self.lost:
            labels = ", ".join(t.label for t in self.lost)
            self.progress.note(
                f"warning: a worker process died; rebuilding the pool and retrying the "
                f"{len(self.lost)} run(s) in flight one at a time ({labels})"
            )
            self.lost = []
        self.executor.restart()
        self.broken = False

    def _close(self, cancel: bool) -> None:
        """End the executor (cancelling what runs when the loop stopped early), remove a run
        left half-written, stop watching and the progress."""
        self.executor.close(cancel=cancel)
        writing, watch = self.writing, self.watch
        if (writing is not None and (watch is None or watch.intact())
                and not (writing / results.RUN_SUMMARY).exists()):
            shutil.rmtree(writing, ignore_errors=True)
        if watch is not None:
            watch.close()
        self.progress.stop()


def _gone(watch: FolderWatch, report: ExecutionReport) -> SweepStopped:
    """The fault of a results folder that is no longer where the sweep started."""
    done = report.skipped + report.ran
    if watch.deleted():
        return SweepStopped(f"the results folder {watch.root} was deleted while the sweep ran",
                            "deleted", done, report.total)
    where = watch.moved_to()
    to = f"to {where}" if where is not None else "away"
    return SweepStopped(f"the results folder {watch.root} was moved {to} while the sweep ran",
                        "moved", done, report.total, where)


def _write_stopped(exc: OSError, run: Path, report: ExecutionReport) -> SweepStopped:
    """The fault of a failed write of the run folder ``run``, naming the file it was writing."""
    path = Path(exc.filename) if isinstance(exc.filename, str) and exc.filename else run
    return SweepStopped(f"cannot write {path}: {os_error_fact(exc)}", write_fault(exc),
                        report.skipped + report.ran, report.total, path)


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
        lost = executor.lost(exc)
        if lost is not None:
            raise ExecutorLost(lost) from exc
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
            lost = executor.lost(exc)
            if lost is not None:
                raise ExecutorLost(lost) from exc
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

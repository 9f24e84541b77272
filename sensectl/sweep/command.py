"""A whole sweep, as a command runs it: a :class:`SweepRequest` in, a results folder and a
:class:`SweepOutcome` out.

:func:`run_sweep` ties the layers together: it checks the folder (:mod:`sensectl.sweep.folder`),
takes its lock, writes ``manifest.json``, runs the remaining tasks (:func:`~sensectl.sweep.
engine.execute` on an executor of :mod:`sensectl.sweep.executors`), rebuilds
``summary.parquet`` and completes the manifest. The request holds plain values that the caller
has validated (the command line does it in :mod:`sensectl.cli_options`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sensectl import numeric_env, results
from sensectl.runresult import NUMERIC_ENVIRONMENT
from sensectl.sweep.engine import ExecutionReport, Progress, SilentProgress, execute
from sensectl.sweep.executors import CONNECT_TIMEOUT, Executor, ExecutorKind, make_executor
from sensectl.sweep.faults import SweepStopped, os_error_fact, write_fault
from sensectl.sweep.folder import (
    FolderLock,
    FolderWatch,
    OutputFolderError,
    check_folder,
    check_output_dir,
    layout_of,
    remove_stale_temporaries,
)
from sensectl.sweep.tasks import Outcome, Task, plan_tasks
from sensectl.sweep.tls import TLSFiles
from sensectl.sweep.worker import run_task

if TYPE_CHECKING:
    import pandas as pd

    from sensectl.scenario import Scenario


def _cpu_count() -> int:
    return os.cpu_count() or 1


@dataclass(frozen=True, kw_only=True)
class SweepRequest:
    """What to run and where, as plain values (validated by the caller).

    ``out`` : the results folder. ``seeds`` : the seed indices to run (distinct, >= 0).
    ``planners`` : the planners to run (known names); ``None``: the scenario's. ``use_grid`` :
    one task per point of the scenario's ``[sweep]`` grid (else the base scenario only).
    ``executor``, ``jobs`` (>= 1), ``scheduler`` (a Dask scheduler address; ``"dask"`` only) :
    where the runs execute. ``connect_timeout`` (> 0) : seconds to wait for the scheduler and a
    worker, at the start and whenever they are lost. ``tls_ca``, ``tls_cert``, ``tls_key`` :
    the client's certificates for a ``tls://`` scheduler (all three or none; none: Dask's TLS
    configuration), see :mod:`sensectl.sweep.tls`. ``record`` : which runs write recordings:
    ``"all"``, ``"none"``, ``"first:K"`` (every planner and point of the K lowest seed indices
    in ``seeds``), ``True`` / ``False`` (all / none), or ``None``: the scenario's
    ``[simulation] record``.
    ``force`` : replace the results of another scenario or layout in ``out``. ``command`` : the
    command line, for the manifest.
    """

    out: Path
    seeds: tuple[int, ...]
    planners: tuple[str, ...] | None = None
    use_grid: bool = True
    executor: ExecutorKind = "process"
    jobs: int = field(default_factory=_cpu_count)
    scheduler: str | None = None
    connect_timeout: float = CONNECT_TIMEOUT
    tls_ca: Path | None = None
    tls_cert: Path | None = None
    tls_key: Path | None = None
    record: bool | str | None = None
    force: bool = False
    command: tuple[str, ...] = ()

    @property
    def tls(self) -> TLSFiles | None:
        """The client's TLS files, when all three are given."""
        if self.tls_ca is None or self.tls_cert is None or self.tls_key is None:
            return None
        return TLSFiles(Path(self.tls_ca), Path(self.tls_cert), Path(self.tls_key))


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


def run_sweep(
    scenario: Scenario,
    request: SweepRequest,
    *,
    progress: Progress | None = None,
    make: Callable[[], Executor] | None = None,
    worker: Callable[[Task], Outcome] = run_task,
) -> SweepOutcome:
    """Run (or resume) a sweep of ``scenario`` into ``request.out``.

    Checks the folder before creating anything, connects to a Dask scheduler (when one is asked
    for and some run remains), takes the folder lock, checks the digest (refusing or, with
    ``force``, clearing; a folder holding the scenario's legacy digest resumes and its manifest
    gets the current one), writes ``manifest.json``, runs the remaining tasks, rebuilds
    ``summary.parquet`` and completes the manifest. ``make`` builds the executor (default: the
    request's); ``worker`` runs one task in a worker (a top-level, picklable callable: tests
    pass one that injects faults).

    Raises
    ------
    SweepError
        The sweep cannot start (nothing was written): :class:`OutputFolderError` (also when the
        folder refuses the first write), :class:`FolderLockedError`,
        :class:`FolderMismatchError`, :class:`~sensectl.sweep.faults.SchedulerUnreachableError`.
    SweepStopped
        A fault of the environment stopped the sweep after it started (disk full, a folder that
        refuses writes or vanished, the executor lost): the finished runs are kept, nothing
        partial is left, the manifest is marked ``interrupted`` where the folder allows it.
    KeyboardInterrupt
        Interrupted: workers ended, nothing partial left, manifest marked ``interrupted``.
    """
    problems = check_output_dir(request.out)
    if problems:
        raise OutputFolderError(problems)
    planners = request.planners or tuple(scenario.planners)
    tasks = plan_tasks(scenario, planners, request.seeds, use_grid=request.use_grid)
    root = Path(request.out)
    progress = progress or SilentProgress()
    with contextlib.ExitStack() as stack:
        if make is None:
            make = _executor_factory(request, tasks, root, stack)
        lock, previous = _open_folder(scenario, request, root, stack, progress)
        manifest = _start_manifest(scenario, request, planners, tasks, previous)
        watch = stack.enter_context(FolderWatch(root))
        metadata = {"scenario": str(scenario.name), "digest": manifest["digest"]}
        try:
            report = execute(tasks, root, make, record=recorded_seeds(scenario, request)[1],
                             metadata=metadata, progress=progress, worker=worker)
            summary = results.rebuild_summary(root)
        except BaseException as exc:
            manifest.update(status="interrupted", finished=results.utc_now())
            _stop(exc, watch, manifest, lock, tasks)
            raise
        _complete_manifest(root, manifest, report)
    return SweepOutcome(root=root, report=report, summary=summary, tasks=tasks)


def _open_folder(scenario: Scenario, request: SweepRequest, root: Path,
                 stack: contextlib.ExitStack, progress: Progress,
                 ) -> tuple[FolderLock, dict[str, Any] | None]:
    """Create the folder, take its lock (released by ``stack``), check its digest and layout
    (refusing another scenario's, or with ``force`` clearing it; a folder holding the legacy
    digest resumes), warn about another numeric environment and remove stale temporaries.
    Returns the lock and the previous manifest (``None`` for a new folder). A folder that
    exists is refused first, with nothing written, when a symbolic link in it (``.lock``,
    ``runs/...``, ``views/``, ``report/``) leads outside it, or a run folder is badly named
    (:func:`sensectl.safepath.check_results_folder`): a folder received from someone else must
    not make the sweep write elsewhere."""
    from sensectl.safepath import UnsafeFolderError, check_results_folder

    if root.is_dir():
        try:
            check_results_folder(root, summaries=False, refusing="refusing to write into it")
        except UnsafeFolderError as exc:
            raise OutputFolderError(str(exc)) from None
    try:
        root.mkdir(parents=True, exist_ok=True)
        lock = FolderLock(root).acquire()
    except OSError as exc:
        raise OutputFolderError(f"cannot write {exc.filename or root}: "
                                f"{os_error_fact(exc)}") from exc
    stack.callback(lock.release)
    previous = check_folder(root, scenario.digest(), layout_of(scenario, use_grid=request.use_grid),
                            force=request.force, legacy=(scenario.legacy_digest(),))
    if previous is not None:
        note_other_environment(root, previous, progress)
    remove_stale_temporaries(root)
    return lock, previous


def _start_manifest(scenario: Scenario, request: SweepRequest, planners: tuple[str, ...],
                    tasks: Sequence[Task], previous: dict[str, Any] | None) -> dict[str, Any]:
    """Build ``manifest.json`` for this invocation (status ``running``) and write it."""
    record_choice, recorded = recorded_seeds(scenario, request)
    manifest = results.build_manifest(
        digest=scenario.digest(),
        layout=layout_of(scenario, use_grid=request.use_grid),
        scenario=scenario.resolved(),
        command=request.command,
        invocation={
            "planners": list(planners),
            "seeds": list(request.seeds),
            "points": _points(tasks),
            "executor": request.executor,
            "jobs": request.jobs,
            "scheduler": request.scheduler,
            "record": record_choice,
            "recorded_seeds": sorted(recorded),
            "force": request.force,
        },
        started=results.utc_now(),
        previous=previous,
    )
    root = Path(request.out)
    try:
        results.write_manifest(root, manifest)
    except OSError as exc:
        raise OutputFolderError(f"cannot write {exc.filename or root}: "
                                f"{os_error_fact(exc)}") from exc
    return manifest


def _stop(exc: BaseException, watch: FolderWatch, manifest: dict[str, Any], lock: FolderLock,
          tasks: Sequence[Task]) -> None:
    """The sweep stopped on ``exc``: mark the manifest ``interrupted`` where the folder allows;
    a failure to rebuild the summary table becomes :class:`SweepStopped` (raised here), any
    other exception is re-raised by the caller."""
    marked = _mark_interrupted(watch, manifest, lock)
    if isinstance(exc, SweepStopped):
        exc.manifest_marked = marked
    elif isinstance(exc, OSError):  # rebuilding the summary table
        root = watch.root
        done = sum((task.run_dir(root) / results.RUN_SUMMARY).exists() for task in tasks)
        path = Path(exc.filename) if exc.filename else root / results.SUMMARY
        raise SweepStopped(f"cannot write {path}: {os_error_fact(exc)}",
                           write_fault(exc), done, len(tasks), path, marked) from exc


def _complete_manifest(root: Path, manifest: dict[str, Any], report: ExecutionReport) -> None:
    """Mark the manifest ``complete`` with this invocation's counts and write it."""
    manifest.update(
        status="complete",
        finished=results.utc_now(),
        counts={"total": report.total, "skipped": report.skipped, "ran": report.ran,
                **dict(report.statuses)},
    )
    try:
        results.write_manifest(root, manifest)
    except OSError as exc:
        raise SweepStopped(f"cannot write {root / results.MANIFEST}: {os_error_fact(exc)}",
                           write_fault(exc), report.total, report.total,
                           root / results.MANIFEST) from exc


def note_other_environment(root: Path, previous: dict[str, Any], progress: Progress) -> None:
    """Warn in one line when the folder's runs so far were computed in another numeric
    environment (``manifest.json``'s fingerprint) than this process's: they are kept, and the
    runs added now may differ from them in the last digits (``sensectl report`` lists the
    folder's environments)."""
    old = previous.get(NUMERIC_ENVIRONMENT)
    new = numeric_env.fingerprint()
    if isinstance(old, dict) and old.get("id") == new["id"]:
        return
    what = (f"another numeric environment ({numeric_env.difference(old, new)})"
            if isinstance(old, dict) else "an unrecorded numeric environment (an older sensectl)")
    progress.note(f"warning: {root} holds runs computed in {what}: they are kept; the runs "
                  "added now may differ from them in the last digits")


def recorded_seeds(scenario: Scenario, request: SweepRequest) -> tuple[str, frozenset[int]]:
    """The record choice in force (``"all"``, ``"none"`` or ``"first:K"``: the request's, else
    the scenario's ``[simulation] record``) and the seed indices whose runs it records."""
    from sensectl.config import parse_record

    choice = request.record
    if choice is None:
        choice = scenario.simulation.record
    elif isinstance(choice, bool):
        choice = "all" if choice else "none"
    choice = choice.strip().lower()
    count = parse_record(choice)
    seeds = sorted(request.seeds)
    return choice, frozenset(seeds if count is None else seeds[:count])


def _executor_factory(request: SweepRequest, tasks: Sequence[Task], root: Path,
                      stack: contextlib.ExitStack) -> Callable[[], Executor]:
    """The request's executor, built lazily (only when some task remains), except a Dask
    scheduler: it is reached now, before anything is written, so that an unreachable one
    (:class:`~sensectl.sweep.faults.SchedulerUnreachableError`) leaves no trace. ``stack``
    closes it if the sweep does not get to use it."""
    def make() -> Executor:
        return make_executor(request.executor, request.jobs, request.scheduler,
                             connect_timeout=request.connect_timeout, tls=request.tls)

    pending = request.force or any(not (task.run_dir(root) / results.RUN_SUMMARY).exists()
                                   for task in tasks)  # (force may clear the folder)
    if request.executor != "dask" or request.scheduler is None or not pending:
        return make
    connected: list[Executor] = [make()]

    def close_unused() -> None:
        if connected:
            connected.pop().close(cancel=True)

    stack.callback(close_unused)

    def take() -> Executor:
        return connected.pop() if connected else make()

    return take


def _mark_interrupted(watch: FolderWatch, manifest: dict[str, Any], lock: FolderLock) -> bool:
    """Write the manifest marked ``interrupted`` (then rebuild ``summary.parquet``) if the folder
    is still the sweep's and takes writes; whether the manifest was written. A folder deleted or
    moved away is not recreated. On a full disk the lock's reserve is given back first, and the
    manifest goes before the summary table (which any later command rebuilds)."""
    root = watch.root
    if not watch.intact():
        return False
    lock.free_reserve()
    try:
        results.write_manifest(root, manifest)
    except Exception:  # noqa: BLE001 - the fault being reported matters more
        return False
    with contextlib.suppress(Exception):
        results.rebuild_summary(root)
    return True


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

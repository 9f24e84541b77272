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

from sensectl import results
from sensectl.sweep.engine import ExecutionReport, Progress, SilentProgress, execute
from sensectl.sweep.executors import Executor, ExecutorKind, make_executor
from sensectl.sweep.folder import (
    FolderLock,
    OutputFolderError,
    check_folder,
    check_output_dir,
    layout_of,
    remove_stale_temporaries,
)
from sensectl.sweep.tasks import Outcome, Task, plan_tasks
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
    where the runs execute. ``record`` : write each run's recordings. ``force`` : replace the
    results of another scenario or layout in ``out``. ``command`` : the command line, for the
    manifest.
    """

    out: Path
    seeds: tuple[int, ...]
    planners: tuple[str, ...] | None = None
    use_grid: bool = True
    executor: ExecutorKind = "process"
    jobs: int = field(default_factory=_cpu_count)
    scheduler: str | None = None
    record: bool = True
    force: bool = False
    command: tuple[str, ...] = ()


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

    Checks the folder before creating anything, takes the folder lock, checks the digest
    (refusing or, with ``force``, clearing), writes ``manifest.json``, runs the remaining tasks,
    rebuilds ``summary.parquet`` and completes the manifest. ``make`` builds the executor
    (default: the request's); ``worker`` runs one task in a worker (a top-level, picklable
    callable: tests pass one that injects faults).

    Raises
    ------
    SweepError
        A folder that cannot be used (nothing was written): :class:`OutputFolderError`,
        :class:`FolderLockedError`, :class:`FolderMismatchError`.
    KeyboardInterrupt
        Interrupted: workers ended, nothing partial left, manifest marked ``interrupted``.
    """
    problems = check_output_dir(request.out)
    if problems:
        raise OutputFolderError(problems)
    planners = request.planners or tuple(scenario.planners)
    tasks = plan_tasks(scenario, planners, request.seeds, use_grid=request.use_grid)
    layout = layout_of(scenario, use_grid=request.use_grid)
    digest = scenario.digest()
    root = Path(request.out)
    progress = progress or SilentProgress()
    if make is None:
        def make() -> Executor:
            return make_executor(request.executor, request.jobs, request.scheduler)

    root.mkdir(parents=True, exist_ok=True)
    with FolderLock(root):
        previous = check_folder(root, digest, layout, force=request.force)
        remove_stale_temporaries(root)
        manifest = results.build_manifest(
            digest=digest,
            layout=layout,
            scenario=scenario.resolved(),
            command=request.command,
            invocation={
                "planners": list(planners),
                "seeds": list(request.seeds),
                "points": _points(tasks),
                "executor": request.executor,
                "jobs": request.jobs,
                "scheduler": request.scheduler,
                "record": request.record,
                "force": request.force,
            },
            started=results.utc_now(),
            previous=previous,
        )
        results.write_manifest(root, manifest)
        metadata = {"scenario": str(scenario.name), "digest": digest}
        try:
            report = execute(tasks, root, make, record=request.record, metadata=metadata,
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

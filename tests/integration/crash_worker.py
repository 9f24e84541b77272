"""A sweep worker that kills its own process on chosen tasks: the reliability tests' crashes.

:class:`CrashingWorker` wraps the production worker (:func:`sensectl.sweep.run_task`) and
``os._exit(1)``s on the tasks its ``crash`` spec names, which breaks a process pool exactly like
an OOM kill. The spec is a comma-separated list of ``planner:seed`` (every attempt) or
``planner:seed:first`` (the first attempt only, so the retry succeeds).

It is passed as ``worker=`` to :func:`sensectl.sweep.run_sweep`, so it travels to the workers
pickled by reference: the worker processes import this module by its name, ``crash_worker``,
through the ``sys.path`` they inherit from the test process (pytest puts ``tests/integration``
on it; the fork server and spawned Dask workers receive the parent's ``sys.path``). Keep it
free of heavy imports.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from sensectl.sweep import Outcome, Task, run_task


def crash_requested(spec: str, task: Task) -> bool:
    """Whether ``spec`` (``planner:seed[:first]``, comma-separated) names this attempt of
    ``task``."""
    for entry in filter(None, (e.strip() for e in spec.split(","))):
        parts = entry.split(":")
        if len(parts) < 2 or parts[0] != task.planner or parts[1] != str(task.seed):
            continue
        if len(parts) > 2 and parts[2] == "first" and task.attempt > 0:
            continue
        return True
    return False


@dataclass(frozen=True)
class CrashingWorker:
    """:func:`~sensectl.sweep.run_task`, except that the tasks ``crash`` names kill the worker
    process (``os._exit(1)``) instead of running."""

    crash: str

    def __call__(self, task: Task) -> Outcome:
        if crash_requested(self.crash, task):
            os._exit(1)
        return run_task(task)

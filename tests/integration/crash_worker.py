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


@dataclass(frozen=True)
class PacedWorker:
    """:func:`~sensectl.sweep.run_task` after a ``pause`` (seconds): a sweep that cannot finish
    between its first finished run and a signal the test sends right after it."""

    pause: float

    def __call__(self, task: Task) -> Outcome:
        import time

        time.sleep(self.pause)
        return run_task(task)


def half_sent_result(task: Task) -> Outcome:
    """Write the first bytes of a result message into the pool's result pipe, then stall: the
    state a worker terminated while it sends its result leaves behind (the pool's manager
    thread waits in ``recv`` for the rest)."""
    import multiprocessing
    import struct
    import time

    result_queue = multiprocessing.current_process()._args[1]  # type: ignore[attr-defined]
    os.write(result_queue._writer.fileno(), struct.pack("!i", 1 << 20) + b"partial")
    time.sleep(600)
    raise AssertionError("terminated before")


# ``python crash_worker.py pause ARGS...``: the CLI (``sensectl ARGS...``) whose sweeps run
# ``PacedWorker(pause)``; the interruption tests start it as a terminal would start the command.
if __name__ == "__main__":  # pragma: no cover - run in a subprocess by the tests
    import functools
    import sys

    import sensectl.sweep
    from sensectl.cli import app

    paced = PacedWorker(float(sys.argv[1]))
    sensectl.sweep.run_sweep = functools.partial(sensectl.sweep.run_sweep, worker=paced)
    app(sys.argv[2:], prog_name="sensectl")

"""The process pool's fork server: what it preloads, and starting it early.

Workers of :class:`sensectl.sweep.executors.ProcessExecutor` are forked from one server process
per sweep that has imported :data:`PRELOAD` (the last module runs one tiny run per planner, so
the compiled code is in memory before any worker exists). The server starts on the pool's first
task unless :func:`start` ran before: the CLI calls it as soon as the scenario is valid, so that
the server's imports (~1 s) overlap the parent's own instead of following them. If the command then
stops (a bad option: exit 2), the server ends by itself when its imports are done: it writes
nothing and holds no lock.

This module imports nothing heavy (the CLI calls it before importing the sweep engine).
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.forkserver

#: Modules the fork server imports once, so that the workers it forks start warm.
PRELOAD = ("sensectl.sweep", "sensectl.simulate", "sensectl.warmup")


def available() -> bool:
    """This platform has the ``forkserver`` start method (POSIX)."""
    return "forkserver" in mp.get_all_start_methods()


def start() -> None:
    """Start the fork server now, preloading :data:`PRELOAD` in the background; a no-op where
    there is no fork server or it already runs. Returns at once."""
    if not available():
        return
    mp.get_context("forkserver").set_forkserver_preload(list(PRELOAD))
    multiprocessing.forkserver.ensure_running()

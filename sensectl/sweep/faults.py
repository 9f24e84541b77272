"""Faults of a sweep's environment, as the engine reports them: what happened, where, and what
is left on disk.

Two kinds, by when they strike:

* before anything is written: :class:`SchedulerUnreachableError` (a
  :class:`~sensectl.sweep.folder.SweepError`: the command exits 2);
* after the sweep started: :class:`SweepStopped`, raised by :func:`~sensectl.sweep.run_sweep`
  once the finished runs are safe on disk and the manifest says ``interrupted`` (where the
  folder still takes writes). It counts the finished runs; the same command resumes.

The engine raises :class:`ExecutorLost` when its executor is gone (a Dask scheduler or every
worker lost); :func:`os_error_fact` words an ``OSError`` (disk full, quota, read-only,
permissions) and :func:`write_fault` tells which of them stop a sweep. Messages name paths and
facts only: the command line adds the options that fix them.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sensectl.sweep.folder import SweepError

#: What stopped a sweep: disk full or over quota (``space``), a folder that refuses writes
#: (``access``: read-only, permissions), the results folder ``deleted`` or ``moved`` away, the
#: executor lost (``cluster``), another input/output error (``io``).
StopKind = Literal["space", "access", "deleted", "moved", "cluster", "io"]

_SPACE = frozenset({errno.ENOSPC, errno.EDQUOT})
_ACCESS = frozenset({errno.EROFS, errno.EACCES, errno.EPERM})
_GONE = frozenset({errno.ENOENT, errno.ESTALE})

#: A short fact per errno, for the ones a user meets while writing results.
_FACTS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOENT: "no such file or folder",
    errno.ESTALE: "stale file handle (the folder was removed on the server)",
    errno.EIO: "input/output error",
}


#: Why a Dask scheduler cannot be used: a malformed ``address``, nothing answering in time
#: (``unreachable``), a peer that is not a Dask scheduler (``not-dask``), no worker (``idle``),
#: a failed TLS handshake (``tls``: a certificate that the other side's CA did not sign).
SchedulerProblem = Literal["address", "unreachable", "not-dask", "idle", "tls"]


class SchedulerUnreachableError(SweepError):
    """The Dask scheduler cannot be reached (or answers, but not as a Dask scheduler), or has
    no worker, within the connect timeout: nothing was written. ``kind`` says which."""

    def __init__(self, problem: str, address: str, timeout: float,
                 kind: SchedulerProblem = "unreachable") -> None:
        super().__init__(problem)
        self.address = address
        self.timeout = timeout
        self.kind = kind


class ExecutorLost(Exception):
    """The executor itself is gone (a Dask scheduler or every worker lost): the runs in flight
    are not at fault and are not written."""


@dataclass(eq=False)
class SweepStopped(Exception):
    """The sweep stopped before its end because of its environment.

    ``fact`` says what happened (naming the path or the address), ``kind`` which
    :data:`StopKind`; ``finished`` of ``total`` runs are done and on disk (those of earlier
    invocations included), nothing partial is left; ``manifest_marked`` tells whether
    ``manifest.json`` could be marked ``interrupted``; ``path`` is the file or folder that
    refused the write, if any (for ``moved``: where the results folder is now, if known).
    """

    fact: str
    kind: StopKind
    finished: int = 0
    total: int = 0
    path: Path | None = None
    manifest_marked: bool = False

    def __str__(self) -> str:
        return f"{self.fact}: {self.finished} of {self.total} runs finished"


def os_error_fact(exc: OSError) -> str:
    """``exc`` in a few words (``"no space left on the device"``), without the path."""
    if exc.errno in _FACTS:
        return _FACTS[exc.errno]
    return (exc.strerror or str(exc) or type(exc).__name__).lower()


def write_fault(exc: OSError) -> StopKind:
    """Which :data:`StopKind` an ``OSError`` met while writing results is."""
    if exc.errno in _SPACE:
        return "space"
    if exc.errno in _ACCESS:
        return "access"
    if exc.errno in _GONE:
        return "deleted"
    return "io"


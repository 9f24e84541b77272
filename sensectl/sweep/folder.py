"""The results folder's guard: may we write there, who else is, and what it already holds.

Before anything runs, :func:`check_output_dir` finds problems with writing to the folder,
:class:`FolderLock` makes this process its only writer (an ``fcntl.flock`` on ``DIR/.lock``,
which the OS drops when the process dies, so a killed sweep never blocks its own resume), and
:func:`check_folder` compares what the folder holds with this sweep: the same scenario digest
and :data:`Layout` resume; anything else is refused unless ``force``, which clears it
(:func:`clear_results`). :func:`remove_stale_temporaries` cleans up after a killed writer.
While the sweep runs, :class:`FolderWatch` tells whether the folder is still the one it
started in (not deleted or moved away, which a write would otherwise silently undo by creating a
new, empty folder of the same name).

The errors (:class:`SweepError` and its subclasses) name the folder and the fact; the command
line adds the options that fix them.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from sensectl import results

if TYPE_CHECKING:
    from sensectl.scenario import Scenario

#: How runs are laid out: ``runs/<planner>/seed-k`` (flat) or ``runs/<point>/<planner>/seed-k``.
Layout = Literal["flat", "grid"]


class SweepError(Exception):
    """The sweep cannot start (exit code 2, nothing was written): one message per problem."""

    def __init__(self, problems: str | Sequence[str]) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("; ".join(self.problems))


class OutputFolderError(SweepError):
    """The results folder cannot be created or written (see :func:`check_output_dir`)."""


class FolderLockedError(SweepError):
    """The results folder is in use by another sensectl process."""


class FolderMismatchError(SweepError):
    """The results folder holds other results: another scenario, or this one in the other
    layout (``layouts`` = (found, wanted) then)."""

    def __init__(self, problem: str, layouts: tuple[str, str] | None = None) -> None:
        super().__init__(problem)
        self.layouts = layouts


def layout_of(scenario: Scenario, *, use_grid: bool) -> Layout:
    """The layout of a sweep of ``scenario``: ``grid`` when it uses a ``[sweep]`` grid."""
    return "grid" if use_grid and scenario.grid_points() else "flat"


def check_output_dir(path: Path) -> list[str]:
    """Problems with writing results to ``path``, each naming the path (nothing is created)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            return [f"{path} exists and is not a folder"]
        if not os.access(path, os.W_OK | os.X_OK):
            return [f"{path} is not writable"]
        return []
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return [f"cannot create {path}: {ancestor} is not a folder"]
    if not os.access(ancestor, os.W_OK | os.X_OK):
        return [f"cannot create {path}: {ancestor} is not writable"]
    return []


#: Open flag that refuses a symbolic link as the last component (``O_NOFOLLOW``; 0 where absent).
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
#: Bytes the lock file holds while a sweep runs, given back (:meth:`FolderLock.free_reserve`)
#: when the disk fills up, so that the manifest can still be marked ``interrupted``.
RESERVE = 256 * 1024


class FolderLock:
    """An exclusive, non-blocking ``fcntl.flock`` on ``DIR/.lock`` (dies with the process).

    While held, the file also keeps :data:`RESERVE` bytes of the disk (newlines after the
    holder's pid): a write that fails on a full disk may free nothing (it fails at its first
    page), and the manifest must still be written then.
    """

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / results.LOCK
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock or raise :class:`FolderLockedError` naming the holder's pid.

        The lock is held on a read-only descriptor (the pid is written through another one,
        closed at once): a sweep keeps no file open for writing, so that the file system can
        still be remounted read-only under it (the sweep then stops and says so).
        """
        # O_NOFOLLOW: a ``.lock`` that is a symbolic link (a folder from elsewhere) is refused
        # (ELOOP), never truncated through
        fd = os.open(self.path, os.O_RDONLY | os.O_CREAT | os.O_CLOEXEC | _NOFOLLOW, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = ""
            with contextlib.suppress(OSError, ValueError):
                holder = f" (pid {int(os.pread(fd, 32, 0).decode().strip())})"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EACCES, errno.EAGAIN):
                raise FolderLockedError(
                    f"{self.path.parent} is in use by another sensectl process{holder}"
                ) from None
            raise
        try:
            pid = os.open(self.path, os.O_WRONLY | os.O_TRUNC | os.O_CLOEXEC | _NOFOLLOW)
            try:
                os.write(pid, self._pid_line())
                with contextlib.suppress(OSError):  # a disk already full keeps no reserve
                    os.write(pid, b"\n" * RESERVE)
            finally:
                os.close(pid)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    @staticmethod
    def _pid_line() -> bytes:
        return f"{os.getpid()}\n".encode()

    def free_reserve(self) -> None:
        """Give the reserve back to the disk (the lock and the pid stay); never raises."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.truncate(self.path, len(self._pid_line()))

    def release(self) -> None:
        """Drop the lock (the file stays, without the reserve: deleting lock files races with
        new holders)."""
        if self._fd is not None:
            self.free_reserve()
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


class FolderWatch:
    """Whether a folder is still the one it was when the watch began: not deleted, not moved
    away (:meth:`intact`).

    The watch holds the folder open, so that its inode cannot be reused by a new folder of the
    same name (a file system frees a deleted folder's inode only once nothing holds it).
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._fd: int | None = os.open(self.root,
                                       os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | os.O_CLOEXEC)

    def intact(self) -> bool:
        """The folder still exists under its name, and is the one watched."""
        if self._fd is None:
            return False
        try:
            own = os.fstat(self._fd)
            now = os.stat(self.root)
        except OSError:
            return False
        return own.st_nlink > 0 and (own.st_dev, own.st_ino) == (now.st_dev, now.st_ino)

    def moved_to(self) -> Path | None:
        """Where the watched folder is now if it was moved away (Linux tells it, through
        ``/proc``), else ``None`` (deleted, or not known)."""
        if self._fd is None:
            return None
        try:
            if os.fstat(self._fd).st_nlink == 0:
                return None  # deleted
            where = Path(os.readlink(f"/proc/self/fd/{self._fd}"))
        except OSError:
            return None
        return where if where.is_absolute() and where != self.root.absolute() else None

    def deleted(self) -> bool:
        """The watched folder was deleted (not merely moved)."""
        try:
            return self._fd is not None and os.fstat(self._fd).st_nlink == 0
        except OSError:
            return False

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_folder(
    root: Path, digest: str, layout: Layout, *, force: bool, legacy: Sequence[str] = ()
) -> dict[str, Any] | None:
    """Check that ``root`` holds nothing but this scenario; with ``force``, clear other results.

    Returns the previous manifest when the folder holds this scenario (resume), else ``None``.
    A manifest holding one of the ``legacy`` digests (this scenario's digest by an earlier rule,
    :meth:`~sensectl.scenario.Scenario.legacy_digest`) holds this scenario too; the manifest
    the sweep writes next holds ``digest``. Raises :class:`FolderMismatchError` for a folder
    holding another digest or layout (without force).
    """
    manifest = results.read_manifest(root)
    has_runs = (root / results.RUNS).exists()
    if manifest is None and not has_runs:
        return None
    if manifest is not None:
        same_layout = manifest.get("layout", layout) == layout
        if manifest.get("digest") in (digest, *legacy) and same_layout:
            return manifest
    if not force:
        layouts = None
        if manifest is None:
            state = "damaged" if (root / results.MANIFEST).exists() else "missing"
            what = (f"runs of an unknown scenario ({root / results.MANIFEST} is {state}, so "
                    "which scenario they belong to cannot be checked)")
        elif manifest.get("digest") not in (digest, *legacy):
            what = (f"results of a different scenario (digest {str(manifest.get('digest'))[:12]}, "
                    f"this one {digest[:12]})")
        else:
            layouts = (str(manifest.get("layout")), layout)
            what = f"{layouts[0]} results of this scenario, not {layout} ones"
        raise FolderMismatchError(f"{root} holds {what}", layouts)
    clear_results(root)
    return None


def remove_stale_temporaries(root: Path) -> None:
    """Remove temporary files a killed writer left beside ``manifest.json``/``summary.parquet``.

    Only called under the folder lock (no live writer). Unfinished run folders are cleared by
    :func:`~sensectl.sweep.engine.write_run` when their run is redone.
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

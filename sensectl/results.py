"""The results contract on disk: run folders, atomic writes, and a loader for notebooks.

Layout (``docs/method.md``, "Results contract"; README, "Results folder")::

    DIR/manifest.json
    DIR/summary.parquet
    DIR/runs[/<point>]/<planner>/seed-<k>/{summary.json, timeseries.parquet, [optimum.parquet,]
                                          and for a recorded run: plan.parquet, recording.mcap,
                                          recording.rrd}

Damage done outside sensectl (a truncated table, a summary that is not JSON) is found by
:func:`run_problem`; a ``summary.parquet`` that misses runs (its writer was killed while
rebuilding it) by :func:`summary_is_current`, and :func:`load` then builds the table from the
runs' ``summary.json`` files instead. A failed write names the file it was writing (not its
temporary file), so that the caller can say which one.
"""

from __future__ import annotations

import errno
import json
import math
import os
import platform
import secrets
import socket
import subprocess
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sensectl.numeric_env import fingerprint
from sensectl.runresult import NUMERIC_ENVIRONMENT

SCHEMA_VERSION = 1
MANIFEST = "manifest.json"
SUMMARY = "summary.parquet"
RUN_SUMMARY = "summary.json"
TIMESERIES = "timeseries.parquet"
PLAN = "plan.parquet"
OPTIMUM = "optimum.parquet"
LOCK = ".lock"
RUNS = "runs"
REPORT = "report"
#: The side-by-side recordings of ``sensectl view DIR`` (:mod:`sensectl.recording.combined`).
VIEWS = "views"

#: Packages whose versions the manifest records (the numbers depend on them).
RECORDED_PACKAGES = ("numpy", "scipy", "numba", "pandas", "pyarrow", "pydantic")
#: Columns ``summary.parquet`` is sorted by (``point`` only when a grid exists).
SORT_COLUMNS = ("point", "planner", "seed")


def run_dir(root: Path, planner: str, seed: int, point: str | None = None) -> Path:
    """Folder of one run: ``root/runs[/point]/planner/seed-k``."""
    base = root / "runs"
    if point is not None:
        base = base / point
    return base / planner / f"seed-{seed}"


#: Attempts at a fresh temporary name before giving up (each name has 64 random bits).
_TEMP_ATTEMPTS = 100


def _create_temporary(path: Path) -> Path:
    """Create an empty, unique ``.<name>.<random>.tmp`` beside ``path``; return its path.

    ``os.open(..., O_CREAT | O_EXCL, 0o666)`` lets the kernel apply the process umask, so the
    file gets the mode of a file created the ordinary way (0o666 minus the umask: results are
    meant to be read by other tools and users; ``mkstemp`` would give 0o600) without reading the
    umask, whose only reader, ``os.umask``, *sets* it for the whole process (a race with other
    threads creating files). ``O_EXCL`` and a random name make it unique, as ``mkstemp`` does.
    """
    for _ in range(_TEMP_ATTEMPTS):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(errno.EEXIST, "no unused temporary file name", str(path.parent))


#: What ``fsync`` of a folder raises on file systems that cannot sync folders.
_DIR_FSYNC_UNSUPPORTED = frozenset({errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP})


def fsync_dir(path: Path) -> None:
    """Flush the folder ``path`` itself (its entries: a rename into it) to stable storage.

    File systems that cannot sync a folder say so with ``EINVAL`` or ``ENOTSUP``/``EOPNOTSUPP``
    (some network and FUSE file systems): there the rename is as durable as the file system
    makes it, and refusing to write results at all would help no one, so these are ignored, as
    is a folder we may write into but not read (it cannot be opened to be synced). Any other
    error (``EIO``: the data may be lost) is raised.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | os.O_CLOEXEC)
    except PermissionError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in _DIR_FSYNC_UNSUPPORTED:
            raise
    finally:
        os.close(fd)


def _naming(exc: OSError, path: Path) -> OSError:
    """``exc`` as an ``OSError`` of the same errno (and subclass) naming ``path``.

    Writers fail with errors that name nothing (``write``, pyarrow's ``Error writing bytes``)
    or the temporary file; the caller needs the file that could not be written.
    """
    if exc.errno is None:
        return exc
    return OSError(exc.errno, os.strerror(exc.errno), str(path))


@contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success fsync it, rename it to ``path`` and
    fsync the folder (so that the rename survives a crash). On any exception the temporary file
    is removed and ``path`` is left as it was. Every writer of the results folder goes through
    this one primitive.

    The file gets the mode of a file created the ordinary way (0o666 minus the umask); the
    process umask is never touched (thread-safe). An ``OSError`` (disk full, read-only, ...)
    is raised naming ``path``, whatever file the failing call named.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = _create_temporary(path)
    except OSError as exc:
        raise _naming(exc, path) from exc
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDWR | os.O_CLOEXEC)  # the writer's data, before the rename
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:
        with suppress(OSError):  # a read-only or vanished folder refuses this too
            tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise _naming(exc, path) from exc
        raise
    try:
        fsync_dir(path.parent)
    except OSError as exc:
        raise _naming(exc, path) from exc


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_nan_to_none(v) for v in value]
    return value


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON (non-finite floats become ``null``) atomically."""
    text = json.dumps(_nan_to_none(obj), indent=2, sort_keys=False, default=_json_default)
    atomic_write_bytes(path, (text + "\n").encode())


def atomic_write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a DataFrame to Parquet atomically (temporary file + rename)."""
    with atomic_output(path) as tmp:
        frame.to_parquet(tmp, index=False)


#: zstd level of the run tables: 3 is within 1 % of level 19's size at a fraction of its time.
PARQUET_ZSTD_LEVEL = 3


def atomic_write_columns(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write numeric columns (equal lengths) to Parquet atomically, as ``pyarrow`` tables.

    Lossless (every value reads back bit for bit). Dictionary encoding is off: for float time
    series it never pays (it is tried and dropped), and writing without it is ~4x faster and
    the files ~15 % smaller. Float columns are stored with the ``BYTE_STREAM_SPLIT`` encoding
    (the bytes of each value in separate streams: sign and exponent compress, the noisy low
    mantissa does not) and every column is compressed with zstd (:data:`PARQUET_ZSTD_LEVEL`):
    a Fig. 2 run's time series and plan history are 25 % smaller than with snappy and plain
    encoding (0.34 MB instead of 0.44 MB; measured), about 6 bytes per float64, the floor for
    simulated values.
    The footer holds neither column statistics (nothing filters these tables by value) nor the
    Arrow schema (plain numeric and boolean columns read back with the same types from the
    Parquet schema alone): 2.5 % of a time series' file.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(dict(columns))
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp, use_dictionary=False, compression="zstd",
                       compression_level=PARQUET_ZSTD_LEVEL,
                       use_byte_stream_split=floats or False, write_statistics=False,
                       store_schema=False)


def read_run_summary(path: Path) -> dict[str, Any]:
    """Read a ``summary.json``; ``null`` numbers come back as NaN."""
    row: dict[str, Any] = json.loads(path.read_text())
    return {k: (math.nan if v is None else v) for k, v in row.items()}


def iter_run_summaries(
    root: Path, *, skip_damaged: bool = False
) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Every finished run below ``root/runs`` (a ``summary.json`` exists), in sorted order.

    A ``summary.json`` that does not read back raises, or is skipped with ``skip_damaged``
    (:func:`run_problem` says what is wrong with it).
    """
    for path in sorted((root / "runs").rglob(RUN_SUMMARY)):
        try:
            row = read_run_summary(path)
        except (OSError, ValueError):
            if skip_damaged:
                continue
            raise
        yield path.parent, row


def _parquet_problem(path: Path) -> str | None:
    """Why ``path`` is not a readable Parquet file (its footer is checked), or ``None``."""
    import pyarrow.parquet as pq

    if not path.exists():
        return f"{path} is missing"
    try:
        pq.read_metadata(path)
    except (OSError, ValueError) as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"{path} is damaged ({detail})"
    return None


def run_problem(run: Path) -> str | None:
    """Why the finished run in the folder ``run`` does not read back, or ``None``.

    Checks that ``summary.json`` is a JSON object with a ``status``, and, for a run that
    produced a result (any status but ``failed``), that ``timeseries.parquet`` is there and
    that it and the other tables present (``plan.parquet``: recorded runs only;
    ``optimum.parquet``) end with a valid Parquet footer (a truncated file does not).
    Recordings are not checked.
    """
    summary = run / RUN_SUMMARY
    try:
        row = json.loads(summary.read_text())
    except FileNotFoundError:
        return f"{summary} is missing"
    except (OSError, ValueError) as exc:
        what = "not valid JSON" if isinstance(exc, ValueError) else os.strerror(exc.errno or 5)
        return f"{summary} is damaged ({what})"
    if not isinstance(row, dict) or "status" not in row:
        return f"{summary} is damaged (not a run summary)"
    if row.get("status") == "failed":
        return None  # a run that produced nothing has no tables
    tables = [run / TIMESERIES, *(t for t in (run / PLAN, run / OPTIMUM) if t.exists())]
    for table in tables:
        problem = _parquet_problem(table)
        if problem is not None:
            return problem
    return None


def summary_is_current(root: Path) -> bool:
    """Whether ``DIR/summary.parquet`` holds every finished run: it reads back, has one row per
    readable ``summary.json`` (as :func:`rebuild_summary` writes it) and is newer than each.

    It is not while a sweep runs, nor after its writer was killed while rebuilding it (the
    previous table, or none, is then on disk); the next sweep, or ``sensectl report``, rebuilds
    it.
    """
    import pyarrow.parquet as pq

    path = Path(root) / SUMMARY
    try:
        built = path.stat().st_mtime_ns
        rows = int(pq.read_metadata(path).num_rows)
    except (OSError, ValueError):
        return False
    runs = list((Path(root) / RUNS).rglob(RUN_SUMMARY))
    try:
        if any(run.stat().st_mtime_ns > built for run in runs):
            return False
    except OSError:
        return False
    return rows == sum(1 for _ in iter_run_summaries(Path(root), skip_damaged=True))


@dataclass(frozen=True)
class Results:
    """A results folder, loaded: the manifest, the summary table, per-run tables on demand."""

    root: Path
    manifest: dict[str, Any]
    summary: pd.DataFrame

    def run_path(self, planner: str, seed: int, point: str | None = None) -> Path:
        return run_dir(self.root, planner, seed, point)

    def timeseries(self, planner: str, seed: int, point: str | None = None) -> pd.DataFrame:
        return pd.read_parquet(self.run_path(planner, seed, point) / TIMESERIES)

    def plan(self, planner: str, seed: int, point: str | None = None) -> pd.DataFrame:
        """The run's plan history; only recorded runs keep one.

        Raises
        ------
        FileNotFoundError
            Saying so, when the run was not recorded (``--record``).
        """
        path = self.run_path(planner, seed, point) / PLAN
        if not path.exists() and (path.parent / RUN_SUMMARY).exists():
            raise FileNotFoundError(
                f"{path}: {planner} seed {seed} was not recorded, so it kept no plan history "
                "(run the sweep again with a --record that includes the seed: same numbers)")
        return pd.read_parquet(path)


def load(root: str | Path) -> Results:
    """Load a results folder written by ``sensectl run`` or ``sensectl sweep``.

    ``summary.parquet`` is used when it holds every finished run (:func:`summary_is_current`);
    otherwise the table is built from the runs' ``summary.json`` files (a sweep still running,
    or one killed while rebuilding the table), skipping those that do not read back.
    """
    root = Path(root)
    manifest = read_manifest(root) or {}
    summary: pd.DataFrame | None = None
    if summary_is_current(root):
        try:
            summary = pd.read_parquet(root / SUMMARY)
        except (OSError, ValueError):
            summary = None
    if summary is None:
        summary = summary_frame([row for _, row in iter_run_summaries(root, skip_damaged=True)])
    return Results(root=root, manifest=manifest, summary=summary)


# --- manifest ---------------------------------------------------------------------------------


def utc_now() -> str:
    """The current time, ISO 8601 in UTC with an explicit offset (manifest timestamps)."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def git_info(path: Path | None = None) -> dict[str, Any]:
    """Commit and dirty flag of the git checkout holding ``path`` (default: this package).

    Returns ``{"commit": None, "dirty": None}`` when git is absent, the package is not in a
    checkout, or the checkout has no commit yet.
    """
    where = path if path is not None else Path(__file__).resolve().parent.parent
    unknown: dict[str, Any] = {"commit": None, "dirty": None}
    try:
        head = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        if head.returncode != 0:
            return unknown
        status = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return unknown
    dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
    return {"commit": head.stdout.strip(), "dirty": dirty}


def package_versions(names: Sequence[str] = RECORDED_PACKAGES) -> dict[str, str | None]:
    """Installed versions of ``names`` (``None`` for a package that is not installed)."""
    versions: dict[str, str | None] = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def host_info() -> dict[str, Any]:
    """Where the results were computed: host name, platform, Python, CPU count."""
    return {
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
    }


def read_manifest(root: Path) -> dict[str, Any] | None:
    """The folder's ``manifest.json``, or ``None`` when there is none (or it is unreadable)."""
    path = Path(root) / MANIFEST
    try:
        manifest: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


def build_manifest(
    *,
    digest: str,
    layout: str,
    scenario: dict[str, Any],
    command: Sequence[str],
    invocation: dict[str, Any],
    started: str,
    previous: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A fresh manifest for one invocation (``finished`` stays ``None`` until it ends).

    Parameters
    ----------
    digest : the scenario digest the folder holds (resume / refusal key).
    layout : ``"grid"`` (``runs/<point>/...``) or ``"flat"`` (``runs/<planner>/...``).
    scenario : the resolved scenario (JSON-able).
    command : the command line.
    invocation : the options of this invocation (planners, seeds, executor, jobs, ...).
    started : ISO timestamp of the start.
    previous : the manifest found in the folder (same digest): its invocations are kept in
        ``history`` and its ``created`` time is carried over.
    """
    from sensectl import __version__

    history: list[dict[str, Any]] = []
    created = started
    if previous is not None:
        history = list(previous.get("history", []))
        history.append({k: previous.get(k) for k in ("command", "started", "finished", "status")})
        created = previous.get("created", previous.get("started", started))
    return {
        "schema_version": SCHEMA_VERSION,
        "sensectl_version": __version__,
        "digest": digest,
        "layout": layout,
        "status": "running",
        "created": created,
        "started": started,
        "finished": None,
        "command": list(command),
        "invocation": invocation,
        "host": host_info(),
        "git": git_info(),
        "packages": package_versions(),
        NUMERIC_ENVIRONMENT: fingerprint(),
        "scenario": scenario,
        "history": history,
    }


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    """Write ``DIR/manifest.json`` atomically."""
    atomic_write_json(Path(root) / MANIFEST, manifest)


# --- summary table ----------------------------------------------------------------------------


def summary_frame(rows: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """Rows of ``summary.json`` files as one table sorted by (point,) planner, seed."""
    frame = pd.DataFrame([{k: v for k, v in row.items() if k != NUMERIC_ENVIRONMENT}
                          for row in rows])
    if frame.empty:
        return frame
    keys = [c for c in SORT_COLUMNS if c in frame.columns]
    return frame.sort_values(keys, kind="mergesort").reset_index(drop=True)


def rebuild_summary(root: Path) -> pd.DataFrame:
    """Rebuild ``DIR/summary.parquet`` from every run's ``summary.json`` (atomically).

    Only the small summary rows are read, never the per-run tables, so this is cheap for any
    number of runs. A ``summary.json`` that does not read back is left out (a sweep runs its run
    again). Returns the table written (an empty table writes no file).
    """
    root = Path(root)
    frame = summary_frame([row for _, row in iter_run_summaries(root, skip_damaged=True)])
    if frame.empty:
        (root / SUMMARY).unlink(missing_ok=True)
        return frame
    atomic_write_parquet(root / SUMMARY, frame)
    return frame

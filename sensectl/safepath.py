"""Inputs from others: the names and the paths of a results folder, checked before they are used.

A scenario file or a results folder may come from someone else (an archive, a shared drive).
Nothing in it may make sensectl write outside ``--out`` (or outside the folder given to
``sensectl report`` or ``sensectl view``), read outside it, or execute anything:

* :data:`NAME` is the one rule of every name that becomes part of a path: the scenario ``name``
  (``results/<name>``) and, in a results folder, the grid points, planners and ``seed-<k>``
  folders below ``runs/`` and ``views/`` and the ``planner`` and ``point`` values (and the
  swept parameters' column names) of the summaries, from which the report builds run paths and
  file names. Letters, digits, ``_``, ``.``, ``-``, not starting with ``.``: no path separator,
  no ``..``, no absolute path, no NUL or other control character, no hidden name (sensectl's
  own temporary files start with a dot). The scenario model applies it at the pydantic layer
  (:func:`name_problem`), :func:`check_results_folder` to a folder's contents.
* :func:`check_results_folder` walks what sensectl reads or writes in a results folder
  (``manifest.json``, ``summary.parquet``, ``.lock``, and everything below ``runs/``,
  ``views/`` and ``report/``) and refuses a symbolic link that leads outside the folder (one to
  another place inside it is fine), anything but folders, files and such links (a FIFO would
  hang its reader), a folder name that breaks :data:`NAME` and, with ``summaries``, a
  ``summary.json``, ``summary.parquet`` or ``manifest.json`` whose names would do so. ``sensectl
  report`` and ``sensectl view`` call it before they read anything, ``sensectl run`` and
  ``sensectl sweep`` before they write into a folder that exists; :func:`check_run_folder`
  does it for the run folder given to ``sensectl view``.

Nothing read from a folder is executed: manifests and summaries are read with ``json.loads``,
tables with pyarrow (Parquet; pyarrow >= 14.0.1 never unpickles an extension type), recordings
by Rerun's own reader; nothing is unpickled or evaluated, and no stored command is run.

Every problem is one line (:class:`UnsafeFolderError`) naming the path (control characters
shown escaped) and why. Layering: the standard library only (pyarrow, lazily, to read the
name columns of ``summary.parquet``; :mod:`sensectl.results`, lazily, for the file names).
"""

from __future__ import annotations

import json
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "NAME",
    "NAME_PATTERN",
    "NAME_RULE",
    "UnsafeFolderError",
    "check_results_folder",
    "check_run_folder",
    "name_problem",
    "shown",
]

#: Every name that becomes part of a path (a scenario name, a grid point, a planner, a seed
#: folder): letters, digits, '_', '.', '-', not starting with '.'.
NAME_PATTERN = r"[A-Za-z0-9_-][A-Za-z0-9_.-]*"
NAME = re.compile(NAME_PATTERN)
#: :data:`NAME` in words, for messages.
NAME_RULE = "only letters, digits, '_', '.', '-' and not start with '.'"
#: What a refusal to read says at its end (``sensectl report`` and ``sensectl view``).
REFUSING_TO_READ = "refusing to read it"
#: The summary fields that name paths: the report builds ``runs/<point>/<planner>/seed-<seed>``
#: and its file names (``fig1_<point>.png``) from them.
_NAME_FIELDS = ("planner", "point")


class UnsafeFolderError(ValueError):
    """A results folder holds something that would lead sensectl outside it (one line)."""


def shown(text: object) -> str:
    """``text`` on one line: control and other unprintable characters escaped (``\\n``,
    ``\\x00``), everything else as it is (so paths in any script stay readable)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot name a folder or file of a results folder (:data:`NAME`), or
    ``None``: e.g. ``"must use only letters, digits, '_', '.', '-' and not start with '.', got
    '../x'"``."""
    if not isinstance(name, str):
        return f"must be a text, got {shown(repr(name))}"
    if not name:
        return "must not be empty"
    if NAME.fullmatch(name) is None:
        return f"must use {NAME_RULE}, got {shown(repr(name))}"
    return None


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def _entries(top: Path, real_root: str, refusing: str) -> Iterator[tuple[Path, os.stat_result]]:
    """``top`` and everything below it, as (path, stat of what it leads to): a symbolic link is
    followed when it stays inside ``real_root`` and refused otherwise; a dangling one inside is
    skipped (nothing can be read through it), each folder is visited once (links may loop)."""
    seen: set[tuple[int, int]] = set()
    stack = [top]
    while stack:
        path = stack.pop()
        try:
            info = os.lstat(path)
        except FileNotFoundError:
            continue
        if stat.S_ISLNK(info.st_mode):
            real = os.path.realpath(path)
            if not _inside(real, real_root):
                raise UnsafeFolderError(
                    f"{shown(path)}: a symbolic link to {shown(os.readlink(path))}, outside the "
                    f"results folder; {refusing}")
            try:
                info = os.stat(path)
            except OSError:
                continue
        if stat.S_ISDIR(info.st_mode):
            if (info.st_dev, info.st_ino) in seen:
                continue
            seen.add((info.st_dev, info.st_ino))
            yield path, info
            try:
                names = sorted(os.listdir(path), reverse=True)
            except OSError:
                continue  # an unreadable folder: its reader says so
            stack.extend(path / name for name in names)
        elif stat.S_ISREG(info.st_mode):
            yield path, info
        else:
            raise UnsafeFolderError(f"{shown(path)}: not a file or a folder (a FIFO, socket or "
                                    f"device), which sensectl never writes; {refusing}")


def check_results_folder(root: str | os.PathLike[str], *, summaries: bool = True,
                         refusing: str = REFUSING_TO_READ) -> None:
    """Refuse a results folder that would lead sensectl outside it (see the module's docstring).

    Checked: ``manifest.json``, ``summary.parquet``, ``.lock`` and everything below ``runs/``,
    ``views/`` and ``report/``: no symbolic link leading outside ``root`` (on the way or at the
    end), nothing but folders and files, every folder below ``runs/`` and ``views/`` named by
    :data:`NAME`. With ``summaries`` also the values sensectl builds paths from: ``planner`` and
    ``point`` (:data:`NAME`) and ``seed`` (an integer >= 0) of every ``summary.json`` below
    ``runs/`` and of ``summary.parquet``, the names of their swept-parameter columns (the ones
    with a dot), and the scenario ``name`` in ``manifest.json``. A file that does not read
    back is left to the reader (the report marks it damaged).

    Raises
    ------
    UnsafeFolderError
        On the first problem, in one line ending with ``refusing``.
    """
    from sensectl import results

    base = Path(root)
    real_root = os.path.realpath(base)
    found: list[Path] = []
    for name in (results.MANIFEST, results.SUMMARY, results.LOCK, results.RUNS, results.VIEWS,
                 results.REPORT):
        top = base / name
        named = name in (results.RUNS, results.VIEWS)
        for path, info in _entries(top, real_root, refusing):
            if stat.S_ISDIR(info.st_mode):
                if named and path != top and (problem := name_problem(path.name)) is not None:
                    raise UnsafeFolderError(f"{shown(path)}: a folder name that {problem}; "
                                            f"{refusing}")
            elif name == results.RUNS and path.name == results.RUN_SUMMARY:
                found.append(path)
    if summaries:
        for path in found:
            _check_summary_json(path, refusing)
        _check_summary_table(base / results.SUMMARY, refusing)
        _check_manifest(base / results.MANIFEST, refusing)


def check_run_folder(run: str | os.PathLike[str], *, refusing: str = REFUSING_TO_READ) -> None:
    """:func:`check_results_folder` for the results folder holding the run folder ``run`` (the
    nearest folder above it, as given, with a ``manifest.json``), or, for a run folder on its
    own, the same walk of ``run`` itself."""
    from sensectl import results

    given = Path(os.path.abspath(run))
    root = next((p for p in given.parents if (p / results.MANIFEST).is_file()), None)
    if root is not None:
        check_results_folder(root, summaries=False, refusing=refusing)
        return
    for _ in _entries(given, os.path.realpath(given), refusing):
        pass


def _field_problem(key: str, value: object) -> str | None:
    if key == "seed":
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
        return None if ok else f"must be an integer >= 0, got {shown(repr(value))}"
    return name_problem(value)


def _check_summary_json(path: Path, refusing: str) -> None:
    try:
        row = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # damaged: the report says so and leaves the run out
    if not isinstance(row, dict):
        return
    for key in (*_NAME_FIELDS, "seed"):
        if key in row and (problem := _field_problem(key, row[key])) is not None:
            raise UnsafeFolderError(f"{shown(path)}: {key} {problem}; {refusing}")
    _check_columns(path, row, refusing)


def _check_columns(path: Path, columns: object, refusing: str) -> None:
    """The swept parameters' names (the columns with a dot) name figure files too."""
    for column in columns if isinstance(columns, dict | list) else ():
        if "." in str(column) and (problem := name_problem(column)) is not None:
            raise UnsafeFolderError(f"{shown(path)}: a column name that {problem}; {refusing}")


def _check_summary_table(path: Path, refusing: str) -> None:
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    if not path.is_file():
        return
    try:
        names = list(pq.read_schema(path).names)
        table = pq.read_table(path, columns=[c for c in (*_NAME_FIELDS, "seed") if c in names])
    except (OSError, ValueError, pa.ArrowException):
        return  # damaged: rebuilt from the runs' summary.json files
    _check_columns(path, names, refusing)
    for key in _NAME_FIELDS:
        if key in table.column_names:
            for value in table.column(key).unique().to_pylist():
                if value is not None and (problem := name_problem(value)) is not None:
                    raise UnsafeFolderError(f"{shown(path)}: column {key}: {problem}; "
                                            f"{refusing}")
    if "seed" in table.column_names:
        seeds = table.column("seed")
        lowest = pc.min(seeds).as_py() if pa.types.is_integer(seeds.type) else None
        if not pa.types.is_integer(seeds.type) or (lowest is not None and lowest < 0):
            got = f"the lowest is {lowest}" if lowest is not None else f"its type is {seeds.type}"
            raise UnsafeFolderError(f"{shown(path)}: column seed must hold integers >= 0 "
                                    f"({got}); {refusing}")


def _check_manifest(path: Path, refusing: str) -> None:
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # missing or damaged: the report says so
    scenario = manifest.get("scenario") if isinstance(manifest, dict) else None
    if isinstance(scenario, dict) and "name" in scenario:
        if (problem := name_problem(scenario["name"])) is not None:
            raise UnsafeFolderError(f"{shown(path)}: scenario.name {problem}; {refusing}")

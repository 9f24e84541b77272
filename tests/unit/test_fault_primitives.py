"""The primitives behind the environment-fault messages: a failed write names its file and leaves
nothing, errnos are worded, damaged run folders and a stale ``summary.parquet`` are found, a
deleted folder is told from a new one of the same name.

The command-line behaviour built on them is in ``tests/integration/test_faults.py``.
"""

from __future__ import annotations

import errno
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sensectl import results
from sensectl.sweep import FolderWatch, os_error_fact
from sensectl.sweep.faults import write_fault


def make_run(root: Path, planner: str, seed: int, status: str = "ok") -> Path:
    """A finished run folder as the sweep writes it (tables first, summary.json last)."""
    run = results.run_dir(root, planner, seed)
    if status != "failed":
        results.atomic_write_columns(run / results.TIMESERIES, {"t": np.arange(50.0)})
        results.atomic_write_columns(run / results.PLAN, {"t": np.arange(5.0)})
    results.atomic_write_json(run / results.RUN_SUMMARY,
                              {"planner": planner, "seed": seed, "status": status, "x": 1.0})
    return run


# --- atomic_output ----------------------------------------------------------------------------


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EROFS])
def test_a_failed_write_names_the_target_and_leaves_the_old_file(
    tmp_path: Path, code: int
) -> None:
    target = tmp_path / "table.parquet"
    target.write_bytes(b"old")
    with pytest.raises(OSError) as caught, results.atomic_output(target) as tmp:
        tmp.write_bytes(b"half of the new")
        raise OSError(code, "write failed")  # as write(2) and pyarrow raise: no file name
    assert caught.value.errno == code
    assert caught.value.filename == str(target)
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.parquet"]  # no temporary left


def test_errors_other_than_os_errors_pass_unchanged(tmp_path: Path) -> None:
    with pytest.raises(KeyError), results.atomic_output(tmp_path / "x") as tmp:
        tmp.write_bytes(b"x")
        raise KeyError("writer bug")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("code", "fact", "kind"), [
    (errno.ENOSPC, "no space left on the device", "space"),
    (errno.EDQUOT, "disk quota exceeded", "space"),
    (errno.EROFS, "read-only file system", "access"),
    (errno.EACCES, "permission denied", "access"),
    (errno.ENOENT, "no such file or folder", "deleted"),
    (errno.EIO, "input/output error", "io"),
])
def test_os_errors_are_worded_and_classified(code: int, fact: str, kind: str) -> None:
    exc = OSError(code, os.strerror(code), "/somewhere")
    assert os_error_fact(exc) == fact
    assert write_fault(exc) == kind


# --- damaged runs -----------------------------------------------------------------------------


def test_an_intact_run_and_a_failed_one_have_no_problem(tmp_path: Path) -> None:
    assert results.run_problem(make_run(tmp_path, "og", 0)) is None
    assert results.run_problem(make_run(tmp_path, "og", 1, status="failed")) is None


def test_damaged_runs_are_found_and_named(tmp_path: Path) -> None:
    truncated = make_run(tmp_path, "og", 0)
    table = truncated / results.TIMESERIES
    table.write_bytes(table.read_bytes()[: table.stat().st_size // 2])
    problem = str(results.run_problem(truncated))
    assert problem.startswith(f"{table} is damaged (") and "\n" not in problem, problem

    not_json = make_run(tmp_path, "og", 1)
    (not_json / results.RUN_SUMMARY).write_text('{"planner": "og", "seed"')
    assert results.run_problem(not_json) == (
        f"{not_json / results.RUN_SUMMARY} is damaged (not valid JSON)")

    not_a_row = make_run(tmp_path, "og", 2)
    (not_a_row / results.RUN_SUMMARY).write_text("[1, 2]")
    assert "not a run summary" in str(results.run_problem(not_a_row))

    missing = make_run(tmp_path, "og", 3)
    (missing / results.TIMESERIES).unlink()
    assert results.run_problem(missing) == f"{missing / results.TIMESERIES} is missing"

    unrecorded = make_run(tmp_path, "og", 4)  # no plan history: a run --record left out
    (unrecorded / results.PLAN).unlink()
    assert results.run_problem(unrecorded) is None
    loaded = results.Results(root=tmp_path, manifest={}, summary=pd.DataFrame())
    make_run(tmp_path, "og", 6)
    assert len(loaded.plan("og", 6)) == 5  # a recorded run's plan history
    with pytest.raises(FileNotFoundError, match="og seed 4 was not recorded"):
        loaded.plan("og", 4)
    recorded = make_run(tmp_path, "og", 5)  # a plan history that is there must read back
    plan = recorded / results.PLAN
    plan.write_bytes(plan.read_bytes()[: plan.stat().st_size // 2])
    assert str(results.run_problem(recorded)).startswith(f"{plan} is damaged (")


# --- summary.parquet --------------------------------------------------------------------------


def test_a_summary_table_that_misses_runs_is_not_current(tmp_path: Path) -> None:
    for seed in range(2):
        make_run(tmp_path, "og", seed)
    assert not results.summary_is_current(tmp_path)  # none yet
    results.rebuild_summary(tmp_path)
    assert results.summary_is_current(tmp_path)

    time.sleep(0.01)
    make_run(tmp_path, "og", 2)  # a run after the table (its writer was killed rebuilding it)
    assert not results.summary_is_current(tmp_path)
    assert len(results.load(tmp_path).summary) == 3  # built from the summary.json files

    results.rebuild_summary(tmp_path)
    time.sleep(0.01)
    results.atomic_write_json(results.run_dir(tmp_path, "og", 0) / results.RUN_SUMMARY,
                              {"planner": "og", "seed": 0, "status": "ok", "x": 2.0})
    assert not results.summary_is_current(tmp_path)  # a run redone after the table
    assert results.load(tmp_path).summary["x"].tolist() == [2.0, 1.0, 1.0]

    results.rebuild_summary(tmp_path)
    summary = tmp_path / results.SUMMARY
    summary.write_bytes(summary.read_bytes()[:100])  # truncated
    assert not results.summary_is_current(tmp_path)
    assert len(results.load(tmp_path).summary) == 3


def test_load_and_rebuild_skip_a_summary_json_that_does_not_read_back(tmp_path: Path) -> None:
    for seed in range(3):
        make_run(tmp_path, "og", seed)
    (results.run_dir(tmp_path, "og", 1) / results.RUN_SUMMARY).write_text("{not json")
    assert results.load(tmp_path).summary["seed"].tolist() == [0, 2]
    results.rebuild_summary(tmp_path)
    assert pd.read_parquet(tmp_path / results.SUMMARY)["seed"].tolist() == [0, 2]


# --- the folder of a sweep --------------------------------------------------------------------


def test_a_folder_deleted_moved_or_made_again_is_not_the_watched_one(tmp_path: Path) -> None:
    root = tmp_path / "out"
    root.mkdir()
    with FolderWatch(root) as watch:
        assert watch.intact() and not watch.deleted()
        shutil.rmtree(root)
        assert not watch.intact() and watch.deleted() and watch.moved_to() is None
        root.mkdir()  # a new folder of the same name (the watch keeps the old inode in use)
        assert not watch.intact()
    shutil.rmtree(root)
    root.mkdir()
    with FolderWatch(root) as watch:
        root.rename(tmp_path / "moved")
        assert not watch.intact() and not watch.deleted()
        if Path("/proc/self/fd").is_dir():
            assert watch.moved_to() == tmp_path / "moved"


def test_the_lock_keeps_a_reserve_while_held_and_gives_it_back(tmp_path: Path) -> None:
    from sensectl.sweep.folder import RESERVE, FolderLock

    lock = FolderLock(tmp_path).acquire()
    path = tmp_path / results.LOCK
    assert path.stat().st_size >= RESERVE
    lock.free_reserve()  # what a sweep stopped by a full disk does before marking the manifest
    assert int(path.read_text()) == os.getpid()
    lock.release()
    assert path.stat().st_size < 32

"""Reliability of sweeps: worker crashes, Ctrl-C, SIGKILL of the parent, the folder lock.

Crashes are injected by a test worker (``crash_worker.CrashingWorker``) that the CLI's sweep is
given instead of the production one: it ``os._exit(1)``s for the named tasks, which breaks the
process pool exactly like an OOM kill; the rest of the command is the real one. Interruptions
run the real CLI in a subprocess (its own session, so SIGINT reaches the parent and its workers
like a terminal's Ctrl-C), each run paced by a short sleep (``crash_worker.PacedWorker``) so
that the sweep is still running when the test signals it right after the first finished run.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import crash_worker
import pandas as pd
import psutil
import pytest
import tomli_w
from cli_helpers import QUICK, SEEDS, comparable, invoke, mtimes, reference_dir
from crash_worker import CrashingWorker, crash_requested

import sensectl.sweep
from sensectl import results
from sensectl.config import RunConfig
from sensectl.sweep import FolderLock, ProcessExecutor, Task, run_sweep

#: Generous bound [s] on waiting for a subprocess event on a loaded 2-core machine.
PATIENCE = 120.0
#: Sleep [s] before each run of an interrupted sweep: the 5 runs after the first take >= 2.5 s,
#: far longer than the test needs to signal (a quick run itself takes 0.01-0.1 s).
PACE = 0.5


def sweep_args(out: Path, jobs: int = 2, scenario: Path = QUICK) -> list[str]:
    return ["sweep", str(scenario), "--seeds", str(SEEDS), "--jobs", str(jobs), "--no-record",
            "--quiet", "--out", str(out)]


def summary(root: Path) -> pd.DataFrame:
    return pd.read_parquet(root / results.SUMMARY)


def wait_for(condition: Any, what: str, timeout: float = PATIENCE) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    """The summary of an uninterrupted, crash-free sweep."""
    return summary(reference_dir(tmp_path_factory))


@pytest.fixture(scope="module")
def two_planners(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """quick.toml with og and random only (4 runs: cheaper crash tests)."""
    data = tomllib.loads(QUICK.read_text())
    data["planners"] = ["og", "random"]
    path = tmp_path_factory.mktemp("scenarios") / "two.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def without_cre(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[frame.planner != "cre"].reset_index(drop=True)


@pytest.fixture
def crash(monkeypatch: pytest.MonkeyPatch) -> Callable[[str], None]:
    """``crash(spec)``: the CLI's sweeps (in this process) run ``CrashingWorker(spec)``.

    The CLI looks ``run_sweep`` up in ``sensectl.sweep`` when it runs; only the worker it is
    given changes, everything else is the real command.
    """

    def inject(spec: str) -> None:
        crashing = functools.partial(run_sweep, worker=CrashingWorker(spec))
        monkeypatch.setattr(sensectl.sweep, "run_sweep", crashing)

    return inject


# --- worker crashes ---------------------------------------------------------------------------


@pytest.mark.parametrize(("spec", "planner", "seed", "attempt", "expected"), [
    ("og:1", "og", 1, 0, True),
    ("og:1", "og", 1, 1, True),  # every attempt
    ("og:1", "og", 0, 0, False),
    ("og:1", "random", 1, 0, False),
    ("og:0:first,random:1:first", "random", 1, 0, True),
    ("og:0:first,random:1:first", "random", 1, 1, False),  # the retry runs
    ("", "og", 1, 0, False),
])
def test_crash_spec_names_tasks_and_attempts(
    spec: str, planner: str, seed: int, attempt: int, expected: bool
) -> None:
    task = Task(planner=planner, seed=seed, config=RunConfig(), attempt=attempt)
    assert crash_requested(spec, task) is expected


def test_worker_crash_is_retried_then_failed_and_others_finish(
    reference: pd.DataFrame, two_planners: Path, tmp_path: Path, crash: Callable[[str], None]
) -> None:
    crash("og:1")
    out = tmp_path / "crash"
    result = invoke(*sweep_args(out, scenario=two_planners))

    assert result.exit_code == 1, result.output
    assert "1 of 4 runs not ok (1 failed)" in result.stderr
    assert "og/seed-1: failed: worker process died" in result.stderr
    assert "rebuilding the pool" in result.stderr
    assert "og/seed-1 killed its worker process on each of 2 attempts" in result.stderr
    assert "Traceback" not in result.output
    got = summary(out)
    crashed = (got.planner == "og") & (got.seed == 1)
    assert got.loc[crashed, "status"].tolist() == ["failed"]
    assert "on each of 2 attempts" in got.loc[crashed, "reason"].item()
    assert (got.loc[~crashed, "status"] == "ok").all()
    # the other runs are unaffected, bit for bit (dtypes aside: the failed row's NaN makes
    # integer columns float)
    expected = without_cre(reference)
    keep = ~((expected.planner == "og") & (expected.seed == 1))
    pd.testing.assert_frame_equal(
        comparable(got[~crashed]).drop(columns="reason"),
        comparable(expected[keep]).drop(columns="reason"),
        check_dtype=False,
    )
    # a failed run is done: it holds its summary.json and nothing else
    failed_dir = results.run_dir(out, "og", 1)
    assert [p.name for p in failed_dir.iterdir()] == [results.RUN_SUMMARY]


def test_worker_crash_on_first_attempt_only_is_retried_successfully(
    reference: pd.DataFrame, two_planners: Path, tmp_path: Path, crash: Callable[[str], None]
) -> None:
    crash("og:0:first,random:1:first")
    out = tmp_path / "crash-once"
    result = invoke(*sweep_args(out, scenario=two_planners))
    assert result.exit_code == 0, result.output
    assert "retrying" in result.stderr
    pd.testing.assert_frame_equal(comparable(summary(out)), comparable(without_cre(reference)))


# --- interruptions ----------------------------------------------------------------------------


def start_sweep(out: Path) -> subprocess.Popen[str]:
    """The CLI in a subprocess (its own session: a process group like a terminal job), its runs
    paced (:class:`crash_worker.PacedWorker`) so that the sweep is still running when the test
    signals it after the first finished run."""
    paced = [sys.executable, str(Path(crash_worker.__file__)), str(PACE)]
    return subprocess.Popen(
        [*paced, *sweep_args(out, jobs=1)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )


def first_run_done(process: subprocess.Popen[str], out: Path) -> list[psutil.Process]:
    """Wait for the first summary.json; return the sweep's child processes (its workers)."""
    wait_for(lambda: process.poll() is not None or list(out.glob("runs/*/*/summary.json")),
             "the first finished run")
    assert process.poll() is None, process.communicate()
    return list(psutil.Process(process.pid).children(recursive=True))


def assert_all_ended(processes: list[psutil.Process]) -> None:
    def ended() -> bool:
        return all(not p.is_running() or p.status() == psutil.STATUS_ZOMBIE for p in processes)

    wait_for(ended, "the workers to end", timeout=15.0)


def assert_intact(out: Path) -> None:
    """Nothing partial: every run folder is complete and every file reads back."""
    assert not list(out.rglob("*.tmp"))
    for path in out.glob("runs/*/*"):
        assert (path / results.RUN_SUMMARY).exists(), f"partial run left: {path}"
        results.read_run_summary(path / results.RUN_SUMMARY)
        assert len(pd.read_parquet(path / results.TIMESERIES)) > 0
        if (path / results.PLAN).exists():  # recorded runs only
            assert len(pd.read_parquet(path / results.PLAN)) > 0
    json.loads((out / results.MANIFEST).read_text())


def resume_and_compare(out: Path, reference: pd.DataFrame) -> None:
    kept = mtimes(out)
    assert 1 <= len(kept) < 6
    result = invoke(*sweep_args(out))
    assert result.exit_code == 0, result.output
    assert f"{len(kept)} of 6 runs already done" in result.stderr
    assert {p: t for p, t in mtimes(out).items() if p in kept} == kept  # not redone
    pd.testing.assert_frame_equal(comparable(summary(out)), comparable(reference))


def test_sigkill_of_the_parent_leaves_a_resumable_folder(
    reference: pd.DataFrame, tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    process = start_sweep(out)
    workers = first_run_done(process, out)
    process.kill()
    process.communicate(timeout=PATIENCE)
    assert process.returncode == -signal.SIGKILL
    assert_all_ended(workers)  # orphaned workers notice and exit
    # no corrupt file (a leftover *.tmp or a run folder without summary.json is allowed:
    # the resume removes or redoes it)
    for path in out.rglob(results.RUN_SUMMARY):
        results.read_run_summary(path)
    for path in out.rglob("*.parquet"):
        pd.read_parquet(path)
    resume_and_compare(out, reference)
    assert_intact(out)


def test_ctrl_c_stops_cleanly_and_resumes(reference: pd.DataFrame, tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    process = start_sweep(out)
    workers = first_run_done(process, out)
    os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, stderr = process.communicate(timeout=PATIENCE)

    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert_all_ended(workers)
    assert_intact(out)
    assert json.loads((out / results.MANIFEST).read_text())["status"] == "interrupted"
    FolderLock(out).acquire().release()  # the lock was released
    resume_and_compare(out, reference)


def test_stopping_a_pool_whose_worker_was_sending_a_result_leaves_no_thread_behind() -> None:
    """A worker ended mid-message must not leave the pool's manager thread waiting for the rest:
    the interpreter joins that thread at exit, so the CLI would hang after Ctrl-C."""
    pool = ProcessExecutor(1)
    future = pool.submit(crash_worker.half_sent_result,
                         Task(planner="random", seed=0, config=RunConfig()))
    manager, result_queue = pool._pool._executor_manager_thread, pool._pool._result_queue
    assert manager is not None and result_queue is not None
    wait_for(lambda: future.running(), "the task to start")
    time.sleep(0.5)  # the partial message is written
    try:
        pool.close(cancel=True)
        assert not manager.is_alive()
    finally:  # leave no hung thread to the rest of the suite, whatever happened
        result_queue._writer.close()


# --- one writer per folder --------------------------------------------------------------------

HOLDER = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
print("locked", flush=True)
time.sleep(120)
"""


def test_a_second_writer_is_refused_and_the_lock_dies_with_its_holder(tmp_path: Path) -> None:
    out = tmp_path / "locked"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out / results.LOCK)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        refused = invoke(*sweep_args(out))
        assert refused.exit_code == 2
        assert refused.stderr.startswith("error: ")
        assert "in use by another sensectl process" in refused.stderr
        assert "Traceback" not in refused.output
        assert sorted(p.name for p in out.iterdir()) == [results.LOCK]  # nothing written
    finally:
        holder.kill()
        holder.wait()
    # the holder died: its lock with it
    data = tomllib.loads(QUICK.read_text())
    data["planners"] = ["random"]
    small = tmp_path / "small.toml"
    small.write_text(tomli_w.dumps(data))
    result = invoke("sweep", str(small), "--seeds", "1", "--jobs", "1", "--no-record",
                    "--quiet", "--out", str(out))
    assert result.exit_code == 0, result.output


def test_lock_names_the_holding_sensectl_process(tmp_path: Path) -> None:
    with FolderLock(tmp_path):
        refused = invoke(*sweep_args(tmp_path))
    assert refused.exit_code == 2
    assert f"(pid {os.getpid()})" in refused.stderr
    assert not (tmp_path / results.MANIFEST).exists()


# --- Dask ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_dask_worker_crash_is_retried_then_failed(
    tmp_path: Path, crash: Callable[[str], None]
) -> None:
    pytest.importorskip("distributed")
    crash("og:1")
    out = tmp_path / "dask-crash"
    result = invoke(*sweep_args(out), "--executor", "dask")
    assert result.exit_code == 1, result.output
    rows = {(r["planner"], r["seed"]): r for r in summary(out).to_dict("records")}
    assert rows.pop(("og", 1))["status"] == "failed"
    assert all(r["status"] == "ok" for r in rows.values())
    reason = str(summary(out).set_index(["planner", "seed"])["reason"].to_dict()[("og", 1)])
    assert "KilledWorker" in reason

"""Faults of the environment, injected for real where this machine allows it (issue #20).

Each test checks what a user sees -- one ``error: ...`` line on stderr, no traceback, the
documented exit code -- and what is left on disk: finished runs kept, nothing partial, the
manifest ``interrupted``, and that the same command then resumes to results equal to an
uninterrupted sweep's (``cli_helpers.reference_dir``).

How each fault is made: a closed port and a socket that never answers (Dask scheduler); a small
tmpfs that fills up and is remounted read-only (as root; otherwise ``OSError(ENOSPC)`` injected
at the write primitive, ``results.atomic_output``, and ``chmod``); ``shutil.rmtree`` and a
rename of the results folder while the sweep runs; truncated and non-JSON files. Mid-sweep
faults strike right after the sweep has written a given number of runs (a hook around the
engine's ``write_run``); everything else is the real command.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from cli_helpers import (
    QUICK,
    SEEDS,
    DaskCluster,
    Tmpfs,
    assert_same_results,
    free_port,
    invoke,
    reference_dir,
)

from sensectl import results
from sensectl.sweep import CONNECT_TIMEOUT, engine
from sensectl.sweep.folder import RESERVE

#: Runs of a sweep of quick.toml with SEEDS seeds.
TOTAL = 3 * SEEDS
#: Generous bound [s] on a subprocess's own start-up (imports) on a loaded 2-core machine.
STARTUP = 20.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return reference_dir(tmp_path_factory)


def sweep_args(out: Path, *extra: str) -> list[str]:
    return ["sweep", str(QUICK), "--seeds", str(SEEDS), "--jobs", "2", "--no-record",
            "--quiet", "--out", str(out), *extra]


def cli(*args: str, env: dict[str, str] | None = None,
        timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """The real command line in a subprocess."""
    return subprocess.run([sys.executable, "-m", "sensectl.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def one_error_line(stderr: str, *fragments: str) -> str:
    """The single ``error:`` line of stderr, holding every fragment; no traceback anywhere."""
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, stderr
    for fragment in fragments:
        assert fragment in errors[0], (fragment, errors[0])
    return errors[0]


def finished(out: Path) -> int:
    return len(list((out / results.RUNS).rglob(results.RUN_SUMMARY)))


def assert_nothing_partial(out: Path) -> None:
    """No temporary file; every run folder is finished and reads back."""
    assert not list(out.rglob("*.tmp")), list(out.rglob("*.tmp"))
    for run in out.glob("runs/*/*"):
        assert results.run_problem(run) is None, results.run_problem(run)


def manifest_status(out: Path) -> str:
    return str(json.loads((out / results.MANIFEST).read_text())["status"])


def after_runs(monkeypatch: pytest.MonkeyPatch, count: int, action: Callable[[], None]) -> None:
    """Run ``action`` once the sweep has written ``count`` runs (in this process's sweeps)."""
    real = engine.write_run
    written = [0]

    def hooked(root: Path, task: Any, outcome: Any, *, progress: Any) -> dict[str, Any]:
        row = real(root, task, outcome, progress=progress)
        written[0] += 1
        if written[0] == count:
            action()
        return row

    monkeypatch.setattr(engine, "write_run", hooked)


# --- the Dask scheduler -------------------------------------------------------------------------


def test_an_unreachable_scheduler_exits_2_within_the_timeout_writing_nothing(
    tmp_path: Path
) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    start = time.monotonic()
    done = cli(*sweep_args(out, "--executor", "dask", "--scheduler", address,
                           "--connect-timeout", "1"))
    elapsed = time.monotonic() - start
    assert done.returncode == 2, done.stderr
    one_error_line(done.stderr, f"--scheduler: cannot reach the Dask scheduler at {address} "
                   "within 1 s (connection refused); nothing was written", "--connect-timeout")
    assert elapsed < 1 + STARTUP
    assert not out.exists()


def test_a_peer_that_is_not_a_scheduler_is_given_up_within_the_timeout(tmp_path: Path) -> None:
    """A port that accepts connections but never speaks Dask (Client() alone would hang)."""
    pytest.importorskip("distributed")
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted: list[socket.socket] = []
    stop = threading.Event()

    def serve() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            with contextlib.suppress(OSError):
                accepted.append(server.accept()[0])

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    try:
        start = time.monotonic()
        done = cli(*sweep_args(out, "--executor", "dask", "--scheduler", address,
                               "--connect-timeout", "1"))
        elapsed = time.monotonic() - start
    finally:
        stop.set()
        thread.join()
        for conn in accepted:
            conn.close()
        server.close()
    assert done.returncode == 2, done.stderr
    one_error_line(done.stderr, f"something answers at {address}, but not as a Dask scheduler")
    assert elapsed < 1 + STARTUP
    assert not out.exists()


def test_the_connect_timeout_default_is_the_engines() -> None:
    assert f"[default: {CONNECT_TIMEOUT:g}" in " ".join(invoke("sweep", "--help").stdout.split())


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    pytest.importorskip("distributed")
    running = DaskCluster(tmp_path / "dask.log")
    running.start()
    try:
        yield running
    finally:
        running.stop()


def sweep_until(out: Path, runs: int, args: list[str], action: Callable[[], None]
                ) -> subprocess.CompletedProcess[str]:
    """The real sweep in a subprocess; ``action`` once ``runs`` runs are on disk."""
    process = subprocess.Popen([sys.executable, "-m", "sensectl.cli", *args],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while finished(out) < runs and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    action()
    stdout, stderr = process.communicate(timeout=120)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


@pytest.mark.parametrize("lost", ["scheduler", pytest.param("worker", marks=pytest.mark.slow)])
def test_a_lost_scheduler_or_worker_keeps_the_finished_runs_and_resumes(
    reference: Path, tmp_path: Path, cluster: DaskCluster, lost: str
) -> None:
    out = tmp_path / "out"
    args = sweep_args(out, "--executor", "dask", "--scheduler", cluster.address,
                      "--connect-timeout", "3")
    kill = cluster.kill_scheduler if lost == "scheduler" else cluster.kill_worker
    done = sweep_until(out, 2, args, kill)
    assert done.returncode == 1, done.stderr
    kept = finished(out)
    fact = ("lost the connection to the Dask scheduler at" if lost == "scheduler" else
            "every worker of the Dask scheduler at")
    one_error_line(done.stderr, fact, f"{kept} of {TOTAL} runs finished and are kept",
                   "run the same command to resume")
    assert 2 <= kept < TOTAL
    statuses = {results.read_run_summary(p)["status"] for p in out.rglob(results.RUN_SUMMARY)}
    assert statuses == {"ok"}  # the runs in flight were not written as failed
    assert manifest_status(out) == "interrupted"
    assert_nothing_partial(out)

    if lost == "scheduler":
        cluster.stop()
        cluster.start()
    else:
        cluster.start_worker()
    again = cli(*args)
    assert again.returncode == 0, again.stderr
    assert f"{kept} of {TOTAL} runs already done" in again.stderr
    assert_same_results(out, reference)


# --- the disk fills up ------------------------------------------------------------------------


def room_for(reference: Path, runs: float) -> int:
    """KB of tmpfs that hold the folder's manifest, its lock with the lock's reserve and
    ``runs`` of its runs (tmpfs counts whole 4 KB pages per file and folder)."""
    def pages(path: Path) -> int:
        return 4096 * max(1, -(-path.stat().st_size // 4096))

    per_run = sum(pages(p) for p in (reference / results.RUNS).rglob("*")) / TOTAL
    manifest = pages(reference / results.MANIFEST)
    # a manifest being replaced, the lock's pid and reserve
    return int((2 * manifest + 3 * 4096 + RESERVE + runs * per_run) // 1024)


def inject_full_disk(monkeypatch: pytest.MonkeyPatch, out: Path, code: int,
                     after: int) -> Callable[[], None]:
    """Writes below ``out/runs`` fail with ``code`` once ``after`` runs are finished, as
    ``write(2)`` fails (inside ``atomic_output``, no file name); returns "free the space"."""
    real = results.atomic_output
    full = [True]

    @contextlib.contextmanager
    def filling(path: Path) -> Iterator[Path]:
        with real(path) as tmp:
            yield tmp
            if (full[0] and out / results.RUNS in path.parents and path.name == results.TIMESERIES
                    and finished(out) >= after):
                raise OSError(code, os.strerror(code))

    monkeypatch.setattr(results, "atomic_output", filling)
    return lambda: full.__setitem__(0, False)


@pytest.mark.parametrize("how", ["tmpfs", "ENOSPC", "EDQUOT"])
def test_a_full_disk_stops_cleanly_and_the_same_command_resumes(
    reference: Path, tmp_path: Path, tmpfs: Tmpfs, monkeypatch: pytest.MonkeyPatch, how: str
) -> None:
    if how == "tmpfs":
        disk = tmpfs.mount(f"size={room_for(reference, runs=3.5)}k")
        out = disk / "out"

        def free() -> None:
            tmpfs.remount(disk, "size=4m")
    else:
        out = tmp_path / "out"
        free = inject_full_disk(monkeypatch, out, getattr(errno, how), after=3)
    done = invoke(*sweep_args(out))
    assert done.exit_code == 1, done.output
    kept = finished(out)
    fact = "disk quota exceeded" if how == "EDQUOT" else "no space left on the device"
    line = one_error_line(done.stderr, f"cannot write {out / 'runs'}", fact,
                          f"{kept} of {TOTAL} runs finished and are kept, nothing partial",
                          "free some space", "run the same command to resume")
    assert ".tmp" not in line  # it names the file, not its temporary
    assert 1 <= kept < TOTAL
    assert_nothing_partial(out)
    assert manifest_status(out) == "interrupted"

    free()
    again = invoke(*sweep_args(out))
    assert again.exit_code == 0, again.output
    assert f"{kept} of {TOTAL} runs already done" in again.stderr
    assert_same_results(out, reference)


# --- the output folder refuses writes, or vanishes --------------------------------------------


def test_a_folder_made_read_only_mid_sweep_stops_naming_it_and_resumes(
    reference: Path, tmp_path: Path, tmpfs: Tmpfs, monkeypatch: pytest.MonkeyPatch
) -> None:
    if os.geteuid() == 0:  # chmod does not stop root: a read-only remount does
        disk = tmpfs.mount("size=4m")
        out = disk / "out"
        after_runs(monkeypatch, 2, lambda: tmpfs.remount(disk, "ro"))

        def writable() -> None:
            tmpfs.remount(disk, "rw")
        fact = "read-only file system"
    else:
        out = tmp_path / "out"

        def chmod(mode: int) -> None:
            for path in [out, *out.rglob("*")]:
                if path.is_dir():
                    path.chmod(mode)

        after_runs(monkeypatch, 2, lambda: chmod(0o555))

        def writable() -> None:
            chmod(0o755)
        fact = "permission denied"
    done = invoke(*sweep_args(out))
    assert done.exit_code == 1, done.output
    writable()
    kept = finished(out)
    one_error_line(done.stderr, f"cannot write {out / 'runs'}", fact,
                   f"{kept} of {TOTAL} runs finished and are kept",
                   "make it writable again", "run the same command to resume")
    assert kept == 2
    assert not list(out.rglob("*.tmp"))
    monkeypatch.undo()
    again = invoke(*sweep_args(out))
    assert again.exit_code == 0, again.output
    assert f"2 of {TOTAL} runs already done" in again.stderr
    assert_same_results(out, reference)


@pytest.mark.parametrize("how", ["deleted", "moved"])
def test_a_folder_deleted_or_moved_mid_sweep_is_not_made_again(
    reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, how: str
) -> None:
    out = tmp_path / "out"
    moved = tmp_path / "moved"
    if how == "deleted":
        after_runs(monkeypatch, 2, lambda: shutil.rmtree(out))
    else:
        after_runs(monkeypatch, 2, lambda: out.rename(moved))
    done = invoke(*sweep_args(out))
    assert done.exit_code == 1, done.output
    if how == "deleted":
        one_error_line(done.stderr, f"the results folder {out} was deleted while the sweep ran",
                       f"the 2 of {TOTAL} runs that had finished went with it",
                       "the same command starts again")
    else:
        one_error_line(done.stderr, f"the results folder {out} was moved to {moved} while the "
                       f"sweep ran", f"2 of {TOTAL} runs finished and are kept in it",
                       "move it back and run the same command to resume",
                       f"(or resume there with --out {moved})")
    assert not out.exists()  # no write made it again, empty
    monkeypatch.undo()
    if how == "moved":
        assert finished(moved) == 2
        moved.rename(out)
    again = invoke(*sweep_args(out))
    assert again.exit_code == 0, again.output
    if how == "moved":
        assert f"2 of {TOTAL} runs already done" in again.stderr
    assert_same_results(out, reference)


# --- damaged files --------------------------------------------------------------------------


def truncate(path: Path) -> None:
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size // 2)


@pytest.fixture
def damaged(reference: Path, tmp_path: Path) -> Path:
    """A copy of the reference folder with one truncated table and one non-JSON summary."""
    out = tmp_path / "damaged"
    shutil.copytree(reference, out)
    truncate(results.run_dir(out, "og", 1) / results.TIMESERIES)
    (results.run_dir(out, "random", 0) / results.RUN_SUMMARY).write_text("{\"planner\": \"ra")
    return out


def test_report_lists_damaged_runs_and_uses_the_rest(damaged: Path) -> None:
    done = invoke("report", damaged, "--format", "json")
    assert done.exit_code == 0, done.output
    assert "Traceback" not in done.output
    warnings = [line for line in done.stderr.splitlines() if line.startswith("warning: ")]
    assert any(line.startswith("warning: og/seed-1: ") and "timeseries.parquet is damaged"
               in line for line in warnings), warnings
    assert any(line.startswith("warning: random/seed-0: ") and "summary.json is damaged "
               "(not valid JSON)" in line for line in warnings), warnings
    report = json.loads(done.stdout)
    counts = {row["planner"]: row for row in report["counts"]}
    assert {p: (c["ok"], c["damaged"]) for p, c in counts.items()} == {
        "cre": (2, 0), "og": (1, 1), "random": (1, 1)}
    not_ok = {(row["planner"], row["seed"]): row for row in report["not_ok"]}
    assert set(not_ok) == {("og", 1), ("random", 0)}
    assert {row["status"] for row in not_ok.values()} == {"damaged"}
    assert "timeseries.parquet is damaged" in not_ok["og", 1]["reason"]
    assert "summary.json is damaged (not valid JSON)" in not_ok["random", 0]["reason"]
    again = invoke("report", damaged)  # the table rebuilt the first time is current now
    assert again.exit_code == 0 and "did not match" not in again.stderr, again.stderr


def test_report_rebuilds_a_damaged_summary_table(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "table"
    shutil.copytree(reference, out)
    truncate(out / results.SUMMARY)
    done = invoke("report", out)
    assert done.exit_code == 0, done.output
    assert f"warning: {out / results.SUMMARY} did not match the runs' summary.json files" in (
        done.stderr)
    assert results.summary_is_current(out)
    assert_same_results(out, reference)


def test_report_without_a_manifest_says_so(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "no-manifest"
    shutil.copytree(reference, out)
    (out / results.MANIFEST).unlink()
    done = invoke("report", out)
    assert done.exit_code == 0, done.output
    assert f"warning: {out / results.MANIFEST} is missing or damaged" in done.stderr


@pytest.mark.parametrize("how", ["tmpfs", "injected"])
def test_a_report_that_does_not_fit_on_the_disk_leaves_the_old_one(
    reference: Path, tmp_path: Path, tmpfs: Tmpfs, monkeypatch: pytest.MonkeyPatch, how: str
) -> None:
    if how == "tmpfs":
        out = tmpfs.mount("size=700k") / "out"  # the results fit, their report does not
        shutil.copytree(reference, out, ignore=shutil.ignore_patterns("report"))
    else:
        out = tmp_path / "out"
        shutil.copytree(reference, out, ignore=shutil.ignore_patterns("report"))

        def full(*args: Any, **kwargs: Any) -> None:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        monkeypatch.setattr(pd.DataFrame, "to_csv", full)
    (out / results.REPORT).mkdir()
    (out / results.REPORT / "report.md").write_text("the previous report")
    done = invoke("report", out)
    assert done.exit_code == 1, done.output
    one_error_line(done.stderr, f"cannot write the report into {out / results.REPORT}: no "
                   "space left on the device", "the previous report, if any, is unchanged",
                   "free some space")
    assert sorted(p.name for p in (out / results.REPORT).iterdir()) == ["report.md"]
    assert (out / results.REPORT / "report.md").read_text() == "the previous report"
    assert not list(out.glob(".report-*"))


def test_a_resuming_sweep_runs_damaged_runs_again_and_says_so(
    reference: Path, damaged: Path
) -> None:
    (damaged / results.SUMMARY).unlink()
    done = invoke(*sweep_args(damaged))
    assert done.exit_code == 0, done.output
    notes = [line for line in done.stderr.splitlines() if line.startswith("warning: ")]
    assert len(notes) == 2, done.stderr
    by_run = {line.split(": ")[1]: line for line in notes}
    assert set(by_run) == {"og/seed-1", "random/seed-0"}, notes
    assert all(line.endswith(": running it again") for line in notes), notes
    assert "timeseries.parquet is damaged" in by_run["og/seed-1"]
    assert "summary.json is damaged (not valid JSON)" in by_run["random/seed-0"]
    assert f"{TOTAL - 2} of {TOTAL} runs already done" in done.stderr
    assert_nothing_partial(damaged)
    assert_same_results(damaged, reference)


def test_a_resuming_sweep_refuses_runs_without_a_manifest(reference: Path,
                                                          tmp_path: Path) -> None:
    out = tmp_path / "no-manifest"
    shutil.copytree(reference, out)
    (out / results.MANIFEST).write_text("{\"schema_ver")
    before = sorted(p.name for p in out.iterdir())
    done = invoke(*sweep_args(out))
    assert done.exit_code == 2, done.output
    one_error_line(done.stderr, f"{out / results.MANIFEST} is damaged", "--force")
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One recorded run (``sensectl run quick --planner random``)."""
    out = tmp_path_factory.mktemp("recorded") / "out"
    done = invoke("run", QUICK, "--planner", "random", "--out", out)
    assert done.exit_code == 0, done.output
    return results.run_dir(out, "random", 0)


@pytest.mark.parametrize("damage", ["truncated", "not-rerun"])
def test_view_names_a_damaged_recording_and_exits_2(
    recorded: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, damage: str
) -> None:
    run = tmp_path / "run"
    shutil.copytree(recorded, run)
    rrd = run / "recording.rrd"
    if damage == "truncated":
        truncate(rrd)
    else:
        rrd.write_bytes(b"this is not a recording" * 10)
    monkeypatch.setenv("DISPLAY", ":0")  # the display check comes after the file's
    done = invoke("view", run)
    assert done.exit_code == 2, done.output
    one_error_line(done.stderr, f"{rrd} is damaged", f"delete {run}")


# --- SIGKILL while summary.parquet is rebuilt -------------------------------------------------

KILLED_WHILE_REBUILDING = """
import sys, time
from pathlib import Path
from sensectl import results
marker = Path(sys.argv[1])

def stalled(path, frame):
    with results.atomic_output(path) as tmp:
        frame.to_parquet(tmp, index=False)
        marker.write_text("rebuilding")
        time.sleep(600)  # SIGKILLed here, the temporary file written, not yet renamed

results.atomic_write_parquet = stalled
sys.argv = ["sensectl", *sys.argv[2:]]
from sensectl.cli import app
app()
"""


def test_sigkill_while_the_summary_is_rebuilt_then_the_next_command_rebuilds_it(
    reference: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    shutil.rmtree(out / results.RUNS / "og")  # the first sweep had not finished og's runs
    results.rebuild_summary(out)
    marker = tmp_path / "rebuilding"
    process = subprocess.Popen(
        [sys.executable, "-c", KILLED_WHILE_REBUILDING, str(marker), *sweep_args(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not marker.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.kill()
    _, stderr = process.communicate(timeout=60)
    assert marker.exists(), stderr
    assert finished(out) == TOTAL  # every run is done ...
    assert len(pd.read_parquet(out / results.SUMMARY)) == TOTAL - SEEDS  # ... the table is old
    assert list(out.glob(".summary.parquet.*.tmp"))
    assert not results.summary_is_current(out)

    done = invoke("report", out)
    assert done.exit_code == 0, done.output
    assert "did not match the runs' summary.json files" in done.stderr
    assert not list(out.glob("*.tmp"))
    assert_same_results(out, reference)
    again = invoke(*sweep_args(out))
    assert again.exit_code == 0 and f"all {TOTAL} runs already done" in again.stderr


# --- --debug, and errors nobody expected ------------------------------------------------------


@pytest.mark.parametrize("where", ["first", "last", "variable"])
def test_debug_shows_the_traceback_before_the_error(
    where: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    args = ["sweep", str(QUICK), "--executor", "dask", "--scheduler", "nonsense",
            "--out", str(tmp_path / "out")]
    plain = invoke(*args)
    assert plain.exit_code == 2 and "Traceback" not in plain.stderr
    if where == "first":
        args.insert(0, "--debug")
    elif where == "last":
        args.append("--debug")
    else:
        monkeypatch.setenv("SENSECTL_DEBUG", "1")
    shown = invoke(*args)
    assert shown.exit_code == 2, shown.output
    assert "Traceback (most recent call last)" in shown.stderr
    assert shown.stderr.strip().splitlines()[-1].startswith(
        "error: --scheduler: not a Dask scheduler address: nonsense")
    assert os.environ.get("SENSECTL_DEBUG") == ("1" if where == "variable" else None)


def test_an_unexpected_error_is_one_line_and_a_bug_report_hint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sensectl.sweep

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("an invariant broke\nover two lines")

    monkeypatch.setattr(sensectl.sweep, "run_sweep", broken)
    done = invoke(*sweep_args(tmp_path / "out"))
    assert done.exit_code == 1
    one_error_line(done.stderr, "unexpected RuntimeError: an invariant broke over two lines",
                   "--debug")
    shown = invoke("--debug", *sweep_args(tmp_path / "out"))
    assert "Traceback (most recent call last)" in shown.stderr and shown.exit_code == 1

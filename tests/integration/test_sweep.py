"""Sweeps through the CLI: identical numbers for any executor and worker count, grid layout,
resume, digest refusal and --force, and the parent's bounded memory.

Every sweep runs the real simulator on ``scenarios/quick.toml`` without recordings, with few
seeds (about 1 s per run), so the whole module takes well under a minute on two cores.
"""

from __future__ import annotations

import gc
import json
import shutil
import weakref
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from cli_helpers import QUICK, SEEDS, comparable, derived, invoke, mtimes, reference_dir

from sensectl import results
from sensectl.config import RunConfig
from sensectl.runresult import SUMMARY_COLUMNS, RunResult
from sensectl.scenario import load_scenario
from sensectl.sweep import (
    FolderLock,
    FolderLockedError,
    FolderMismatchError,
    OutputFolderError,
    SweepError,
    SweepRequest,
    Task,
    execute,
    run_sweep,
)


def sweep(out: Path, *extra: str, scenario: Path = QUICK) -> Any:
    return invoke("sweep", str(scenario), "--seeds", str(SEEDS), "--no-record", "--quiet",
                  "--out", str(out), *extra)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return reference_dir(tmp_path_factory)


def test_reference_sweep_is_complete_and_sorted(reference: Path) -> None:
    summary = pd.read_parquet(reference / results.SUMMARY)
    assert len(summary) == 3 * SEEDS
    assert list(summary.columns[:2]) == ["planner", "seed"]
    assert set(SUMMARY_COLUMNS) <= set(summary.columns)
    assert list(zip(summary.planner, summary.seed, strict=True)) == [
        (p, k) for p in ("cre", "og", "random") for k in range(SEEDS)
    ]
    assert (summary.status == "ok").all()
    assert (summary.wall_s > 0).all()
    # seeds differ (the comparison below would be vacuous on constant columns)
    assert summary.info_lambda_min.nunique() == len(summary)
    for planner, seed in zip(summary.planner, summary.seed, strict=True):
        run = results.run_dir(reference, planner, int(seed))
        assert {p.name for p in run.iterdir()} == {"summary.json", "timeseries.parquet"}
        assert len(pd.read_parquet(run / results.TIMESERIES)) > 10


def test_manifest_records_provenance(reference: Path) -> None:
    manifest = json.loads((reference / results.MANIFEST).read_text())
    assert manifest["schema_version"] == results.SCHEMA_VERSION
    assert manifest["digest"] == load_scenario(QUICK).digest()
    assert manifest["scenario"] == load_scenario(QUICK).resolved()
    assert manifest["status"] == "complete"
    assert manifest["layout"] == "flat"
    assert manifest["started"] <= manifest["finished"]
    assert set(manifest["git"]) == {"commit", "dirty"}
    assert set(results.RECORDED_PACKAGES) <= set(manifest["packages"])
    assert manifest["packages"]["numpy"] == np.__version__
    assert manifest["host"]["hostname"]
    assert manifest["command"]
    assert manifest["invocation"]["seeds"] == list(range(SEEDS))
    assert manifest["counts"] == {"total": 6, "skipped": 0, "ran": 6, "ok": 6}


def test_one_worker_gives_identical_numbers(reference: Path, tmp_path: Path) -> None:
    result = sweep(tmp_path / "one", "--jobs", "1")
    assert result.exit_code == 0, result.output
    pd.testing.assert_frame_equal(
        comparable(pd.read_parquet(tmp_path / "one" / results.SUMMARY)),
        comparable(pd.read_parquet(reference / results.SUMMARY)),
    )
    # the per-run tables too
    run = results.run_dir(tmp_path / "one", "og", 1)
    pd.testing.assert_frame_equal(
        pd.read_parquet(run / results.TIMESERIES),
        pd.read_parquet(results.run_dir(reference, "og", 1) / results.TIMESERIES),
    )


def test_dask_local_cluster_gives_identical_numbers(reference: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    result = sweep(tmp_path / "dask", "--jobs", "2", "--executor", "dask")
    assert result.exit_code == 0, result.output
    pd.testing.assert_frame_equal(
        comparable(pd.read_parquet(tmp_path / "dask" / results.SUMMARY)),
        comparable(pd.read_parquet(reference / results.SUMMARY)),
    )


def test_resume_finishes_only_missing_runs(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "resume"
    shutil.copytree(reference, out)
    (out / results.SUMMARY).unlink()
    # an interrupted write: tables present, no summary.json, a stray temporary file
    (results.run_dir(out, "og", 1) / results.RUN_SUMMARY).unlink()
    (results.run_dir(out, "og", 1) / ".timeseries.parquet.x1y2.tmp").write_bytes(b"partial")
    shutil.rmtree(results.run_dir(out, "random", 0))
    kept = mtimes(out)
    assert len(kept) == 4

    result = sweep(out, "--jobs", "2")
    assert result.exit_code == 0, result.output
    assert "4 of 6 runs already done" in result.stderr
    assert "2 ran, 4 already done" in result.stderr
    assert "failures" not in result.stderr  # --quiet: no progress bar
    assert {p: t for p, t in mtimes(out).items() if p in kept} == kept  # never redone
    assert not list(out.rglob("*.tmp"))
    pd.testing.assert_frame_equal(
        comparable(pd.read_parquet(out / results.SUMMARY)),
        comparable(pd.read_parquet(reference / results.SUMMARY)),
    )
    manifest = json.loads((out / results.MANIFEST).read_text())
    assert len(manifest["history"]) == 1 and manifest["counts"]["skipped"] == 4

    before = mtimes(out)
    again = sweep(out, "--jobs", "2")
    assert again.exit_code == 0
    assert "all 6 runs already done" in again.stderr
    assert mtimes(out) == before


def test_a_folder_of_the_previous_digest_rule_resumes_and_gets_the_new_digest(
    reference: Path, tmp_path: Path
) -> None:
    """A folder whose manifest holds the scenario's digest by rule version 1 (every resolved
    value: what sensectl wrote before) resumes: nothing redone, the manifest rewritten with
    the current digest, the earlier invocation in its history."""
    out = tmp_path / "legacy"
    shutil.copytree(reference, out)
    scenario = load_scenario(QUICK)
    manifest = json.loads((out / results.MANIFEST).read_text())
    manifest["digest"] = scenario.legacy_digest()
    (out / results.MANIFEST).write_text(json.dumps(manifest))
    before = mtimes(out)

    again = sweep(out, "--jobs", "1")
    assert again.exit_code == 0, again.output
    assert "all 6 runs already done" in again.stderr
    assert mtimes(out) == before
    rewritten = json.loads((out / results.MANIFEST).read_text())
    assert rewritten["digest"] == scenario.digest() != scenario.legacy_digest()
    assert len(rewritten["history"]) == len(manifest["history"]) + 1


def test_different_scenario_is_refused_unless_force(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "other"
    shutil.copytree(reference, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    other = derived(tmp_path, "other", **{"actuation.scale": 0.5, "planners": ["random"]})

    refused = invoke("sweep", str(other), "--seeds", "1", "--no-record", "--quiet",
                     "--out", str(out))
    assert refused.exit_code == 2
    assert "different scenario" in refused.stderr and "--force" in refused.stderr
    assert refused.stderr.startswith("error: ")
    assert "Traceback" not in refused.output
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before

    forced = invoke("sweep", str(other), "--seeds", "1", "--no-record", "--quiet",
                    "--out", str(out), "--force")
    assert forced.exit_code == 0, forced.output
    assert sorted(p.parent.relative_to(out) for p in out.rglob(results.RUN_SUMMARY)) == [
        Path("runs/random/seed-0")
    ]
    summary = pd.read_parquet(out / results.SUMMARY)
    assert list(summary.planner) == ["random"]
    manifest = json.loads((out / results.MANIFEST).read_text())
    assert manifest["digest"] == load_scenario(other).digest()
    assert manifest["history"] == []


def test_grid_sweep_layout_columns_and_run_refusal(tmp_path: Path) -> None:
    grid = derived(tmp_path, "grid", sweep={"actuation.scale": [0.5, 2.0]},
                   planners=["og", "random"])
    out = tmp_path / "grid-out"

    result = invoke("sweep", str(grid), "--seeds", "1", "--jobs", "2", "--no-record",
                    "--out", str(out))
    assert result.exit_code == 0, result.output
    # the progress bar (done/total, failures, elapsed, remaining) goes to stderr only
    assert "4/4" in result.stderr and "failures 0" in result.stderr
    assert "remaining" in result.stderr and "elapsed" in result.stderr
    summary = pd.read_parquet(out / results.SUMMARY)
    assert list(summary.columns[:4]) == ["planner", "seed", "point", "actuation.scale"]
    assert list(zip(summary.point, summary.planner, summary["actuation.scale"], strict=True)) == [
        ("p000", "og", 0.5), ("p000", "random", 0.5), ("p001", "og", 2.0), ("p001", "random", 2.0)
    ]
    for point, planner in zip(summary.point, summary.planner, strict=True):
        row = json.loads((out / "runs" / point / planner / "seed-0" / "summary.json").read_text())
        assert row["point"] == point
    # more actuation noise, less information, for the same seed and planner
    trace = summary.set_index(["point", "planner"])["cov_trace"].to_dict()
    assert trace[("p001", "og")] > trace[("p000", "og")]
    manifest = json.loads((out / results.MANIFEST).read_text())
    assert manifest["layout"] == "grid"
    assert manifest["invocation"]["points"] == {"p000": {"actuation.scale": 0.5},
                                                "p001": {"actuation.scale": 2.0}}
    table = result.stdout.splitlines()
    assert table[0].split()[:4] == ["point", "planner", "runs", "ok"]
    assert [line.split()[:4] for line in table[1:]] == [
        ["p000", "og", "1", "1"], ["p000", "random", "1", "1"],
        ["p001", "og", "1", "1"], ["p001", "random", "1", "1"],
    ]

    # `run` ignores the grid: it may not mix flat runs into this grid folder
    refused = invoke("run", str(grid), "--no-record", "--out", str(out))
    assert refused.exit_code == 2
    assert "grid is ignored" in refused.stderr and "--force" in refused.stderr
    assert f"--out: {out} holds grid results of this scenario, not flat ones" in refused.stderr
    assert "`sensectl run` ignores the grid, `sensectl sweep` uses it" in refused.stderr


# --- the engine's own errors: they name the folder, never a command-line option ----------------


def test_run_sweep_errors_name_the_folder_and_no_option(tmp_path: Path) -> None:
    scenario = load_scenario(QUICK)

    def refusal(out: Path, error: type[SweepError]) -> str:
        with pytest.raises(error) as caught:
            run_sweep(scenario, SweepRequest(out=out, seeds=(0,), jobs=1, record=False))
        message = str(caught.value)
        assert str(out) in message and "--" not in message, message
        return message

    assert "exists and is not a folder" in refusal(QUICK, OutputFolderError)
    locked = tmp_path / "locked"
    locked.mkdir()
    with FolderLock(locked):
        assert "in use by another sensectl process" in refusal(locked, FolderLockedError)
    other = tmp_path / "other"
    other.mkdir()
    (other / results.MANIFEST).write_text(json.dumps({"digest": "0123456789abcdef"}))
    assert "results of a different scenario (digest 0123456789ab" in refusal(
        other, FolderMismatchError)
    assert sorted(p.name for p in other.iterdir()) == [results.LOCK, results.MANIFEST]


# --- the parent's memory stays flat -----------------------------------------------------------

REFS: list[weakref.ref[RunResult]] = []  # RunResult is unhashable: no WeakSet
PEAK = [0]


def alive() -> int:
    """RunResults still referenced from anywhere."""
    gc.collect()
    return sum(ref() is not None for ref in REFS)

ROWS = 5_000  # ~1 MB of timeseries per fake result


class InlineExecutor:
    """Runs each task at submission, in this process: the loop's bookkeeping, no processes."""

    capacity = 3

    def submit(self, fn: Any, task: Task) -> Future[Any]:
        future: Future[Any] = Future()
        future.set_result(fn(task))
        return future

    def wait(self, futures: set[Future[Any]], timeout: float) -> set[Future[Any]]:
        return {f for f in futures if f.done()}

    def is_broken(self, exc: BaseException) -> bool:
        return False

    def lost(self, exc: BaseException) -> str | None:
        return None

    def restart(self) -> None:
        pass

    def close(self, *, cancel: bool) -> None:
        pass


def big_worker(task: Task) -> RunResult:
    """A fake worker returning a large result; records how many results are alive."""
    PEAK[0] = max(PEAK[0], alive())
    summary: dict[str, Any] = {c: 0.0 for c in SUMMARY_COLUMNS}
    summary.update(planner=task.planner, seed=task.seed, status="ok", reason="")
    columns = {f"c{i}": np.full(ROWS, float(task.seed)) for i in range(30)}
    result = RunResult(summary=summary, timeseries=columns, plan={},  # as unrecorded
                       markers=np.zeros((2, 2)), knots=np.zeros(10), degree=3,
                       initial_ctrl=np.zeros((6, 2)), preplanned_ctrl=np.zeros((6, 2)),
                       final_ctrl=np.zeros((6, 2)), energy_budget=1.0)
    REFS.append(weakref.ref(result))
    return result


def test_results_stream_to_disk_with_bounded_memory(tmp_path: Path) -> None:
    tasks = [Task(planner="random", seed=k, config=RunConfig()) for k in range(24)]
    report = execute(tasks, tmp_path, InlineExecutor, record=False, worker=big_worker)
    assert report.ran == 24 and report.statuses == {"ok": 24}
    assert len(list((tmp_path / "runs").rglob(results.RUN_SUMMARY))) == 24
    # at most the in-flight results (plus the one being written) were ever alive together
    assert 1 <= PEAK[0] <= InlineExecutor.capacity + 1
    assert alive() == 0


class RecordingProgress:
    """A silent progress that keeps the notes."""

    def __init__(self) -> None:
        self.notes: list[str] = []

    def start(self, total: int, done: int) -> None:
        pass

    def advance(self, task: Task, status: str) -> None:
        pass

    def note(self, message: str) -> None:
        self.notes.append(message)

    def stop(self) -> None:
        pass


def quick_config() -> RunConfig:
    return load_scenario(QUICK).to_config()


def test_recordings_are_encoded_by_the_worker_and_written_by_the_parent(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sensectl.sweep import Recorded, engine

    config = quick_config()
    tasks = [Task(planner=p, seed=0, config=config) for p in ("cre", "random")]
    seen: list[type] = []
    real = engine.record_in_worker

    def spy(worker: Any, metadata: dict[str, str], task: Task, seeds: Any = None) -> Any:
        outcome = real(worker, metadata, task, seeds)
        seen.append(type(outcome))
        return outcome

    monkeypatch.setattr(engine, "record_in_worker", spy)  # where execute looks it up
    report = execute(tasks, tmp_path, InlineExecutor, record=True, metadata={"scenario": "q"})
    assert report.statuses == {"ok": 2}
    assert seen == [Recorded, Recorded]
    for task in tasks:
        run = task.run_dir(tmp_path)
        names = sorted(p.name for p in run.iterdir())
        assert names == ["plan.parquet", "recording.mcap", "recording.rrd", "summary.json",
                         "timeseries.parquet"]
        assert (run / "recording.rrd").stat().st_size > 10_000
        assert (run / "recording.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_a_recorder_failure_keeps_the_run_and_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sensectl.recording

    def broken(*args: Any, **kwargs: Any) -> dict[str, bytes]:
        raise RuntimeError("encoder bug (simulated)")

    monkeypatch.setattr(sensectl.recording, "encode_recordings", broken)
    tasks = [Task(planner="random", seed=0, config=quick_config())]
    progress = RecordingProgress()
    report = execute(tasks, tmp_path, InlineExecutor, record=True, progress=progress)
    assert report.statuses == {"ok": 1}
    run = tasks[0].run_dir(tmp_path)
    assert sorted(p.name for p in run.iterdir()) == ["plan.parquet", "summary.json",
                                                      "timeseries.parquet"]
    assert len(progress.notes) == 1
    assert "recording failed: RuntimeError: encoder bug (simulated)" in progress.notes[0]

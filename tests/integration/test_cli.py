"""The command line through Typer's CliRunner: every command, its output streams, its errors.

Bad input must exit 2 with one ``error:`` line per problem, no traceback, and nothing written
(every test that expects an error runs in an empty working folder and checks it stays empty).
Runs use the real simulator on ``scenarios/quick.toml`` without recordings unless a test is
about recordings.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from cli_helpers import QUICK, derived, invoke

from sensectl import results
from sensectl.report import build_report

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
COMMANDS = ("validate", "schema", "run", "sweep", "report", "view")
RUN_COLUMNS = ["planner", "seed", "status", "info_lambda_min", "info_lambda_max", "err_pos",
               "energy", "wall_s"]


def assert_bad_input(result: Any, *fragments: str) -> list[str]:
    """Exit 2, ``error:`` lines on stderr naming each fragment, nothing on stdout."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert result.stdout == ""
    lines: list[str] = result.stderr.strip().splitlines()
    for fragment in fragments:
        assert any(fragment in line for line in lines), (fragment, lines)
    return lines


def table(stdout: str) -> list[dict[str, str]]:
    """Parse the whitespace-aligned table a command prints."""
    header, *rows = [line.split() for line in stdout.strip().splitlines()]
    assert all(len(row) == len(header) for row in rows)
    return [dict(zip(header, row, strict=True)) for row in rows]


@pytest.fixture
def empty_cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty working folder (the default --out lands in ./results)."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


# --- help, validate, schema ---------------------------------------------------------------------


def test_help_lists_every_command() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    for command in COMMANDS:
        assert command in result.stdout
    listed = [line.split()[1] for line in result.stdout.splitlines()
              if line.startswith("│ ") and len(line.split()) > 2]
    assert [c for c in listed if c in COMMANDS] == list(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_each_command_has_help(command: str) -> None:
    result = invoke(command, "--help")
    assert result.exit_code == 0
    assert "Usage" in result.stdout


@pytest.mark.parametrize(("scenario", "expected"), [
    ("quick.toml", "ok: quick (9 runs)"),              # 3 seeds x 3 planners
    ("noise-sweep.toml", "ok: noise-sweep (240 runs)"),  # 20 seeds x 3 planners x 4 points
])
def test_validate_prints_ok_and_the_number_of_runs(scenario: str, expected: str) -> None:
    result = invoke("validate", SCENARIOS / scenario)
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == expected


def test_schema_prints_the_json_schema() -> None:
    result = invoke("schema")
    assert result.exit_code == 0
    schema = json.loads(result.stdout)
    assert "json-schema.org" in schema["$schema"]
    assert {"name", "seed", "seeds", "planners", "markers", "sweep"} <= set(schema["properties"])


# --- bad input: exit 2, one line per problem, nothing written -----------------------------------

BAD_FIELDS = {"markers.noise": [-0.9, 0.9], "path.energy": 0.0, "planners": ["cre", "ogg"]}


@pytest.mark.parametrize("command", ["validate", "run", "sweep"])
def test_scenario_problems_are_listed_one_per_line(
    command: str, empty_cwd: Path, tmp_path: Path
) -> None:
    bad = derived(tmp_path, "bad", **BAD_FIELDS)
    lines = assert_bad_input(invoke(command, bad),
                             "markers.noise[0]", "path.energy", "planners[1]")
    assert len(lines) == 3
    assert all(line.startswith("error: ") for line in lines)
    assert list(empty_cwd.iterdir()) == []


@pytest.mark.parametrize("command", ["validate", "run", "sweep"])
def test_missing_or_broken_scenario_file(command: str, empty_cwd: Path, tmp_path: Path) -> None:
    assert_bad_input(invoke(command, tmp_path / "nope.toml"), "nope.toml", "not found")
    broken = tmp_path / "broken.toml"
    broken.write_text('name = "x"\n[markers\n')
    assert_bad_input(invoke(command, broken), "not valid TOML at line 2")
    assert list(empty_cwd.iterdir()) == []


@pytest.mark.parametrize(("args", "fragment"), [
    (["sweep", QUICK, "--jobs", "0"], "--jobs: at least one worker is needed (got 0)"),
    (["sweep", QUICK, "--seeds", "0"], "--seeds: at least one seed"),
    (["sweep", QUICK, "--seeds", "-3"], "--seeds"),
    (["sweep", QUICK, "--scheduler", "tcp://127.0.0.1:1"], "--scheduler needs --executor dask"),
    (["sweep", QUICK, "--executor", "threads"], "--executor"),
    (["run", QUICK, "--planner", "cre", "--planner", "nope"], "unknown planner 'nope'"),
    (["run", QUICK, "--seed", "-1"], "--seed:"),
    (["run", QUICK, "--out", QUICK], f"--out: {QUICK} exists and is not a folder"),
    (["sweep", QUICK, "--out", QUICK / "sub"],
     f"--out: cannot create {QUICK / 'sub'}: {QUICK} is not a folder"),
    (["sweep", QUICK, "--executor", "dask", "--scheduler", "nonsense"],
     "--scheduler: not a Dask scheduler address: nonsense"),
    (["sweep", QUICK, "--executor", "dask", "--connect-timeout", "0"],
     "--connect-timeout: must be a positive number of seconds (got 0)"),
], ids=["jobs-0", "seeds-0", "seeds-negative", "scheduler-without-dask", "executor-unknown",
        "planner-unknown", "seed-negative", "out-is-a-file", "out-below-a-file",
        "scheduler-address", "connect-timeout-0"])
def test_bad_options_exit_2_before_anything_is_written(
    args: list[Any], fragment: str, empty_cwd: Path
) -> None:
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert fragment in result.stderr
    assert list(empty_cwd.iterdir()) == []


def test_the_dask_executor_without_dask_installed_says_what_to_install(
    empty_cwd: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "distributed" else real(name, *a))
    result = invoke("sweep", QUICK, "--executor", "dask")
    assert_bad_input(result, "--executor dask needs Dask, which is not installed: "
                             "pip install 'sensectl[dask]'")
    assert list(empty_cwd.iterdir()) == []


# --- run ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """``sensectl run quick --planner random --planner og --seed 1 --no-record``."""
    out = tmp_path_factory.mktemp("two") / "out"
    result = invoke("run", QUICK, "--planner", "random", "--planner", "og", "--seed", "1",
                    "--no-record", "--out", out)
    return out, result


def test_run_planner_option_is_repeatable(two_runs: tuple[Path, Any]) -> None:
    out, result = two_runs
    assert result.exit_code == 0, result.output
    rows = table(result.stdout)
    assert list(rows[0]) == RUN_COLUMNS
    assert [(r["planner"], r["seed"], r["status"]) for r in rows] == [
        ("random", "1", "ok"), ("og", "1", "ok")
    ]
    assert sorted(p.parent.relative_to(out) for p in out.rglob(results.RUN_SUMMARY)) == [
        Path("runs/og/seed-1"), Path("runs/random/seed-1")
    ]
    for row in rows:
        saved = results.read_run_summary(results.run_dir(out, row["planner"], 1) / "summary.json")
        assert float(row["info_lambda_min"]) == pytest.approx(saved["info_lambda_min"], rel=1e-3)
        assert float(row["err_pos"]) == pytest.approx(
            math.hypot(saved["err_x"], saved["err_y"]), rel=1e-3)
        assert float(row["energy"]) == pytest.approx(saved["energy"], rel=1e-3)
    summary = pd.read_parquet(out / results.SUMMARY)
    assert list(zip(summary.planner, summary.seed, strict=True)) == [("og", 1), ("random", 1)]
    # progress and notes go to stderr, never to stdout
    assert "2/2" in result.stderr and "results:" in result.stderr


def test_run_default_out_is_results_slash_name(empty_cwd: Path, tmp_path: Path) -> None:
    small = derived(tmp_path, "small", name="tiny", planners=["random"])
    result = invoke("run", small, "--no-record")
    assert result.exit_code == 0, result.output
    assert (empty_cwd / "results" / "tiny" / "runs" / "random" / "seed-0" / "summary.json").exists()


def test_run_ignores_the_grid_and_says_so(tmp_path: Path) -> None:
    grid = derived(tmp_path, "grid", sweep={"actuation.scale": [0.5, 2.0]}, planners=["random"])
    out = tmp_path / "out"
    result = invoke("run", grid, "--no-record", "--out", out)
    assert result.exit_code == 0, result.output
    assert "grid is ignored" in result.stderr
    assert (out / "runs" / "random" / "seed-0" / "summary.json").exists()
    assert not (out / "runs" / "p000").exists()
    assert "point" not in pd.read_parquet(out / results.SUMMARY).columns


def test_run_exits_1_when_a_run_is_not_ok(tmp_path: Path) -> None:
    capped = derived(tmp_path, "capped", planners=["random", "og"],
                     **{"simulation.time_cap": 0.5})
    out = tmp_path / "out"
    result = invoke("run", capped, "--no-record", "--out", out)
    assert result.exit_code == 1, result.output
    assert "2 of 2 runs not ok (2 timeout)" in result.stderr
    assert [r["status"] for r in table(result.stdout)] == ["timeout", "timeout"]
    # both runs finished and are done: a re-run does not redo them, and still exits 1
    again = invoke("run", capped, "--no-record", "--out", out)
    assert again.exit_code == 1
    assert "all 2 runs already done" in again.stderr


def test_run_records_by_default_and_view_needs_a_display(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "rec"
    result = invoke("run", QUICK, "--planner", "random", "--out", out)
    assert result.exit_code == 0, result.output
    run = results.run_dir(out, "random", 0)
    for name in ("recording.rrd", "recording.mcap"):
        assert (run / name).stat().st_size > 1000
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    viewed = invoke("view", run)
    assert viewed.exit_code == 1
    assert viewed.stderr.startswith("error: no display")
    assert "Traceback" not in viewed.output


def test_view_rejects_missing_folders_and_recordings(
    two_runs: tuple[Path, Any], tmp_path: Path
) -> None:
    assert_bad_input(invoke("view", tmp_path / "nope"), "no such run folder")
    out, _ = two_runs
    # an unrecorded run: the line names the results folder and the seed to view instead
    line = assert_bad_input(invoke("view", results.run_dir(out, "og", 1)), "not recorded")[0]
    assert f"`sensectl view {out.resolve()} --seed 1`" in line, line


# --- report -------------------------------------------------------------------------------------


def test_report_prints_the_report_path_or_json(two_runs: tuple[Path, Any]) -> None:
    out, _ = two_runs
    md = invoke("report", out)
    assert md.exit_code == 0, md.output
    path = Path(md.stdout.strip())
    assert path.is_file() and path.suffix == ".md"
    as_json = invoke("report", out, "--format", "json")
    assert as_json.exit_code == 0, as_json.output
    data = json.loads(as_json.stdout)
    assert data == json.loads(json.dumps(build_report(out, "json").data, default=str))


def test_report_rejects_what_is_not_a_results_folder(tmp_path: Path) -> None:
    assert_bad_input(invoke("report", tmp_path / "nope"), "no such results folder")
    assert_bad_input(invoke("report", tmp_path), str(tmp_path))
    assert_bad_input(invoke("report", tmp_path, "--format", "pdf"), "--format")


# --- what is recorded ---------------------------------------------------------------------------


def _recorded(out: Path) -> dict[tuple[str, int], bool]:
    """(planner, seed) -> whether the run is recorded: both recordings and the plan history;
    an unrecorded run has its time series but none of the three."""
    found = {}
    record = {"recording.rrd", "recording.mcap", "plan.parquet"}
    for summary in (out / "runs").rglob("summary.json"):
        names = {p.name for p in summary.parent.iterdir()}
        assert "timeseries.parquet" in names  # every run
        both = record <= names
        assert both or not names & record
        found[(summary.parent.parent.name, int(summary.parent.name.removeprefix("seed-")))] = both
    return found


def test_sweep_records_the_first_seeds_as_the_scenario_says(tmp_path: Path) -> None:
    """``[simulation] record = "first:1"``: every planner of seed 0 recorded, seeds 1-2 not;
    the manifest names the choice and the recorded seeds; ``--record all`` overrides it."""
    scenario = derived(tmp_path, "first1", **{"simulation.record": "first:1"})
    out = tmp_path / "out"
    result = invoke("sweep", scenario, "--seeds", "3", "--jobs", "2", "--quiet", "--out", out)
    assert result.exit_code == 0, result.output
    recorded = _recorded(out)
    assert len(recorded) == 9
    assert {key for key, rec in recorded.items() if rec} == {(p, 0) for p in ("cre", "og",
                                                                             "random")}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["invocation"]["record"] == "first:1"
    assert manifest["invocation"]["recorded_seeds"] == [0]

    out_all = tmp_path / "all"
    result = invoke("run", scenario, "--planner", "random", "--seed", "2", "--record", "all",
                    "--out", out_all)
    assert result.exit_code == 0, result.output
    assert _recorded(out_all) == {("random", 2): True}

    # asking for more records later re-runs only the runs without one, with the same numbers
    before = pd.read_parquet(out / "summary.parquet")
    result = invoke("sweep", scenario, "--seeds", "3", "--jobs", "2", "--record", "all",
                    "--out", out)
    assert result.exit_code == 0, result.output
    assert "recording 6 finished run(s)" in result.output
    assert all(_recorded(out).values()) and len(_recorded(out)) == 9
    after = pd.read_parquet(out / "summary.parquet")
    timing = [c for c in before.columns if c.endswith("_s") or c == "ms_per_iteration"]
    pd.testing.assert_frame_equal(before.drop(columns=timing), after.drop(columns=timing))


@pytest.mark.parametrize(
    ("args", "fragment"),
    [(("--record", "first:x"), "--record: must be 'all', 'none' or 'first:K'"),
     (("--record", "some"), "--record: must be"),
     (("--record", "all", "--no-record"), "--record: 'all' contradicts --no-record")],
    ids=["bad-k", "bad-word", "contradiction"],
)
def test_bad_record_choices_exit_2_and_write_nothing(
    tmp_path: Path, args: tuple[str, ...], fragment: str
) -> None:
    out = tmp_path / "out"
    lines = assert_bad_input(invoke("sweep", QUICK, "--seeds", "1", *args, "--out", out),
                             fragment)
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert not out.exists()


def test_a_bad_record_key_in_the_scenario_names_the_field(tmp_path: Path) -> None:
    scenario = derived(tmp_path, "badrec", **{"simulation.record": "first:-2"})
    out = tmp_path / "out"
    lines = assert_bad_input(invoke("run", scenario, "--out", out), "simulation.record: must be")
    assert len(lines) == 1 and not out.exists()


@pytest.mark.parametrize("args", [("schema",), ("--help",)], ids=["command", "help"])
def test_a_closed_output_pipe_ends_quietly(args: tuple[str, ...]) -> None:
    """``sensectl schema | head -1``: the reader leaves early; no error line, no traceback,
    exit 1 (the framework's rule for a closed pipe), whether the command or the help printed."""
    proc = subprocess.Popen([sys.executable, "-m", "sensectl.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before the command writes: every write fails with EPIPE
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1
    assert stderr == "", stderr


def test_a_cold_kernel_cache_is_said_in_one_line(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The first command after an install compiles the kernels: one ``note:`` line on stderr
    says what, where, about how long and that it happens once; nothing when the cache is warm,
    nor when every run is already done."""
    import sensectl

    monkeypatch.setattr(sensectl, "jit_cache_is_cold", lambda: True)
    out = tmp_path / "out"
    first = invoke("run", QUICK, "--planner", "random", "--out", out)
    assert first.exit_code == 0, first.output
    notes = [line for line in first.stderr.splitlines() if line.startswith("note: compiling")]
    assert len(notes) == 1 and "once" in notes[0] and str(sensectl.JIT_CACHE_DIR) in notes[0]
    again = invoke("run", QUICK, "--planner", "random", "--out", out)  # all done: nothing runs
    assert "note: compiling" not in again.stderr
    monkeypatch.setattr(sensectl, "jit_cache_is_cold", lambda: False)
    warm = invoke("run", QUICK, "--planner", "random", "--out", tmp_path / "warm")
    assert warm.exit_code == 0 and "note: compiling" not in warm.stderr


def test_the_progress_bar_says_it_compiles_until_the_first_run_ends() -> None:
    from rich.console import Console

    from sensectl.cli import COMPILING, RichProgress

    bar = RichProgress(Console(file=open(os.devnull, "w"), force_terminal=True),  # noqa: SIM115
                       enabled=True, label="quick", cold=True)
    bar.start(3, 0)
    (task,) = bar._bar.tasks
    assert task.description == f"quick ({COMPILING})"
    bar.advance(None, "ok")  # type: ignore[arg-type]
    assert bar._bar.tasks[0].description == "quick"
    bar.stop()


def test_a_run_that_estimates_markers_shows_its_map(tmp_path: Path) -> None:
    """``sensectl run`` and ``sweep`` add the landmarks' RMS error and λmax(P) of the map when
    markers are estimated, and keep their columns otherwise."""
    scenario = derived(tmp_path, "slam", planners=["random"],
                       **{"markers.estimated": [True, False], "markers.prior": [0.2]})
    ran = invoke("run", scenario, "--planner", "random", "--out", tmp_path / "run")
    assert ran.exit_code == 0, ran.output
    header, row = ran.stdout.splitlines()[:2]
    assert "landmark_err_rms" in header.split() and "landmark_cov_lambda_max" in header.split()
    value = float(row.split()[header.split().index("landmark_cov_lambda_max")])
    assert 0.0 < value < 0.2  # the measurements made the map more certain than its prior
    swept = invoke("sweep", scenario, "--seeds", "1", "--out", tmp_path / "sweep")
    assert swept.exit_code == 0, swept.output
    assert "median_landmark_err_rms" in swept.stdout.splitlines()[0].split()
    plain = invoke("run", QUICK, "--planner", "random", "--out", tmp_path / "plain")
    assert "landmark_err_rms" not in plain.stdout

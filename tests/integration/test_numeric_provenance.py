"""A folder remembers the numeric environment of its runs: the manifest holds the sweep's,
each ``summary.json`` its worker's; a resume under another one warns in one line and keeps the
runs; the report says when a folder mixes environments."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from cli_helpers import QUICK, invoke

from sensectl import numeric_env, results
from sensectl.runresult import NUMERIC_ENV, NUMERIC_ENVIRONMENT

OTHER = {"id": "0123456789ab", "kernel_target": "native:skylake-avx512", "blas": "SkylakeX"}


def _sweep(out: Path, seeds: int) -> str:
    result = invoke("sweep", QUICK, "--seeds", str(seeds), "--jobs", "1", "--no-record",
                    "--quiet", "--out", out)
    assert result.exit_code == 0, result.output
    return str(result.stderr)


def test_runs_and_manifest_record_the_numeric_environment(tmp_path: Path) -> None:
    out = tmp_path / "quick"
    stderr = _sweep(out, 1)
    assert "numeric environment" not in stderr
    here = numeric_env.fingerprint()
    manifest = json.loads((out / results.MANIFEST).read_text())
    assert manifest[NUMERIC_ENVIRONMENT]["id"] == here["id"]
    for run, row in results.iter_run_summaries(out):
        assert row[NUMERIC_ENV] == here["id"], run
        assert row[NUMERIC_ENVIRONMENT]["kernel_target"] == here["kernel_target"]
    summary = pd.read_parquet(out / results.SUMMARY)
    assert set(summary[NUMERIC_ENV]) == {here["id"]}
    assert NUMERIC_ENVIRONMENT not in summary.columns  # summary.json only

    # the folder's runs so far made elsewhere: a resume warns once, keeps them, adds the rest
    manifest[NUMERIC_ENVIRONMENT] = {**here, **OTHER}
    results.write_manifest(out, manifest)
    kept = {run: (run / results.RUN_SUMMARY).stat().st_mtime_ns
            for run, _ in results.iter_run_summaries(out)}
    stderr = _sweep(out, 2)
    warnings = [line for line in stderr.splitlines() if "numeric environment" in line]
    assert len(warnings) == 1, stderr
    assert warnings[0].startswith(f"warning: {out} holds runs computed in another numeric "
                                  "environment (kernel target native:skylake-avx512 -> ")
    assert "they are kept" in warnings[0]
    assert all((run / results.RUN_SUMMARY).stat().st_mtime_ns == t for run, t in kept.items())
    assert len(list(results.iter_run_summaries(out))) == 2 * len(kept)


def test_the_report_says_when_a_folder_mixes_environments(tmp_path: Path) -> None:
    out = tmp_path / "quick"
    _sweep(out, 1)
    result = invoke("report", out)
    assert result.exit_code == 0, result.output
    assert "mixes" not in result.stderr
    text = (out / results.REPORT / "report.md").read_text()
    assert "Numeric environment: every run was computed in " in text

    run = next(run for run, row in results.iter_run_summaries(out) if row["planner"] == "og")
    row = json.loads((run / results.RUN_SUMMARY).read_text())
    row[NUMERIC_ENV] = OTHER["id"]
    row[NUMERIC_ENVIRONMENT] = {**row[NUMERIC_ENVIRONMENT], **OTHER}
    results.atomic_write_json(run / results.RUN_SUMMARY, row)
    results.rebuild_summary(out)
    result = invoke("report", out)
    assert result.exit_code == 0, result.output
    notes = [line for line in result.stderr.splitlines() if "numeric environments" in line]
    assert notes == [f"warning: {out} mixes 2 numeric environments (2 run(s) in "
                     f"{numeric_env.fingerprint()['id']}, 1 run(s) in {OTHER['id']}): their "
                     "runs may differ in the last digits (the report's first paragraph says "
                     "how)"], result.stderr
    text = (out / results.REPORT / "report.md").read_text()
    assert "This folder mixes 2 numeric environments" in text
    assert "kernels native:skylake-avx512, BLAS SkylakeX" in text
    data = json.loads((out / results.REPORT / "report.json").read_text())
    assert [e["runs"] for e in data["numeric_environments"]] == [2, 1]

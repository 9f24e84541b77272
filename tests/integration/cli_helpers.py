"""Helpers shared by the CLI, sweep and reliability tests (one copy, imported by each)."""

from __future__ import annotations

import json
import os
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import tomli_w
from typer.testing import CliRunner

from sensectl import results
from sensectl.cli import app
from sensectl.runresult import TIMING_COLUMNS

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
QUICK = SCENARIOS / "quick.toml"
SEEDS = 2  # 2 seeds x 3 planners = 6 runs of about 1 s


def invoke(*args: str | Path) -> Any:
    """Run the CLI in-process; an unexpected exception fails the test with its traceback."""
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def comparable(frame: pd.DataFrame) -> pd.DataFrame:
    """The summary without timing columns (wall_s, ms_per_iteration, anything ending in _s)."""
    drop = [c for c in frame.columns if c in TIMING_COLUMNS or c.endswith("_s")]
    return frame.drop(columns=drop).reset_index(drop=True)


def mtimes(root: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in (root / "runs").rglob(results.RUN_SUMMARY)}


def reference_dir(factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted sweep of quick.toml on 2 process workers, made once per session.

    Shared by the sweep test modules through the session's base temporary folder (the sweep is
    deterministic: whichever module makes it first, the folder is the same); an incomplete
    folder is simply resumed.
    """
    out = factory.getbasetemp() / "quick-reference"
    manifest = out / "manifest.json"
    if not (manifest.exists() and json.loads(manifest.read_text()).get("status") == "complete"):
        result = invoke("sweep", str(QUICK), "--seeds", str(SEEDS), "--jobs", "2",
                        "--no-record", "--quiet", "--out", str(out))
        assert result.exit_code == 0, result.output
    return out


def derived(tmp_path: Path, stem: str, **changes: Any) -> Path:
    """quick.toml with ``{"section.field": value}`` / ``{"field": value}`` changes applied
    (``sweep={...}`` sets the grid)."""
    data = tomllib.loads(QUICK.read_text())
    for key, value in changes.items():
        section, _, field = key.rpartition(".")
        (data.setdefault(section, {}) if section else data)[field] = value
    path = tmp_path / f"{stem}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


class Tmpfs:
    """Mounts small tmpfs file systems below ``base`` (root only) and unmounts them after."""

    def __init__(self, base: Path) -> None:
        self.base = base
        self.mounted: list[Path] = []

    def mount(self, options: str) -> Path:
        if os.geteuid() != 0:
            pytest.skip("mounting a tmpfs needs root (the injected variants cover the rest)")
        path = self.base / f"fs{len(self.mounted)}"
        path.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        self.mounted.append(path)
        return path

    @staticmethod
    def remount(path: Path, options: str) -> None:
        subprocess.run(["mount", "-o", f"remount,{options}", str(path)], check=True)

    def unmount_all(self) -> None:
        for path in self.mounted:
            subprocess.run(["umount", "-l", str(path)], capture_output=True)


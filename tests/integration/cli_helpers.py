"""Helpers shared by the CLI, sweep and reliability tests (one copy, imported by each)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import tomli_w
from typer.testing import CliRunner

import sensectl
from sensectl import results
from sensectl.cli import app
from sensectl.runresult import TIMING_COLUMNS
from sensectl.sweep.tls import TLSFiles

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


def assert_same_results(out: Path, reference: Path) -> None:
    """The summary and every run's tables equal the reference sweep's, bit for bit (timing
    columns aside)."""
    pd.testing.assert_frame_equal(comparable(pd.read_parquet(out / results.SUMMARY)),
                                  comparable(pd.read_parquet(reference / results.SUMMARY)))
    runs = sorted(reference.glob("runs/*/*"))
    assert runs
    for run in runs:
        same = out / run.relative_to(reference)
        for table in (results.TIMESERIES, results.PLAN):  # plan.parquet: where both recorded
            if table == results.TIMESERIES or (run / table).exists() and (same / table).exists():
                pd.testing.assert_frame_equal(pd.read_parquet(same / table),
                                              pd.read_parquet(run / table))


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class DaskCluster:
    """A ``dask scheduler`` and ``dask worker`` processes (one worker process of one thread
    each) as subprocesses on 127.0.0.1, on a fixed port; their output goes to ``log``.

    ``worker_env`` is added to the workers' environment (e.g. an empty ``NUMBA_CACHE_DIR``: a
    worker on a machine without the compiled-kernel cache). ``pin_by_preload`` starts the
    workers as the README says, from an environment without the numeric pins that this test
    process inherited from sensectl, with ``--preload-nanny sensectl`` to set them. ``tls``
    makes it a TLS cluster (``tls://`` address): the scheduler and the workers use these
    files, as the README starts them (``--tls-ca-file``, ``--tls-cert``, ``--tls-key``).
    """

    def __init__(self, log: Path, *, worker_env: dict[str, str] | None = None,
                 pin_by_preload: bool = False, tls: TLSFiles | None = None) -> None:
        self.port = free_port()
        self.tls = tls
        self.address = f"{'tls' if tls is not None else 'tcp'}://127.0.0.1:{self.port}"
        self.log = log
        self.worker_env = worker_env or {}
        self.pin_by_preload = pin_by_preload
        self.scheduler: subprocess.Popen[bytes] | None = None
        self.workers: list[subprocess.Popen[bytes]] = []

    def _start(self, *args: str, env: dict[str, str] | None = None,
               unset: tuple[str, ...] = ()) -> subprocess.Popen[bytes]:
        base = {k: v for k, v in os.environ.items() if k not in unset}
        with open(self.log, "ab") as log:
            return subprocess.Popen([str(Path(sys.executable).parent / "dask"), *args],
                                    stdout=log, stderr=log, start_new_session=True,
                                    env={**base, **(env or {})})

    def _tls_args(self) -> tuple[str, ...]:
        if self.tls is None:
            return ()
        return ("--tls-ca-file", str(self.tls.ca), "--tls-cert", str(self.tls.cert),
                "--tls-key", str(self.tls.key))

    def start(self, workers: int = 1) -> None:
        protocol = ("--protocol", "tls") if self.tls is not None else ()
        self.scheduler = self._start("scheduler", "--host", "127.0.0.1", "--port",
                                     str(self.port), "--no-dashboard", *protocol,
                                     *self._tls_args())
        for _ in range(workers):
            self.start_worker()

    def start_worker(self) -> None:
        # the worker imports the tests' modules by name, as the sweep's own workers do
        preload = ("--preload-nanny", "sensectl") if self.pin_by_preload else ()
        unset = tuple(sensectl.NUMERIC_PINS) if self.pin_by_preload else ()
        self.workers.append(self._start(
            "worker", self.address, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
            "--no-dashboard", *preload, *self._tls_args(), env=self.worker_env, unset=unset))

    @staticmethod
    def _kill(process: subprocess.Popen[bytes] | None) -> None:
        if process is not None and process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, 9)
            process.wait(30)

    def kill_scheduler(self) -> None:
        self._kill(self.scheduler)

    def kill_worker(self) -> None:
        """Kill every worker."""
        for worker in self.workers:
            self._kill(worker)
        self.workers = []

    def stop(self) -> None:
        self.kill_worker()
        self.kill_scheduler()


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


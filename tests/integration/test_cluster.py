"""A real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, each a
separate process, and ``sensectl sweep --executor dask --scheduler ADDR`` in another.

The sweep must equal the process pool's bit for bit (timing columns aside), and every worker
must have been warmed by the sweep's worker plugin before its first run. The workers start as
the README says, from an environment without the numeric pins, ``--preload-nanny sensectl``
setting them before the worker process (and its numpy) starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_helpers import QUICK, SEEDS, DaskCluster, assert_same_results, reference_dir

import sensectl
from sensectl import numeric_env, results
from sensectl.runresult import NUMERIC_ENV
from sensectl.sweep.executors import WARM_UP_PLUGIN

#: Workers of the cluster.
WORKERS = 2
#: Seconds the workers may take to join the scheduler (imports on a loaded 2-core machine).
JOIN_TIMEOUT_S = 120


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    distributed = pytest.importorskip("distributed")
    running = DaskCluster(tmp_path / "dask.log", pin_by_preload=True)
    running.start(workers=WORKERS)
    try:
        # both workers must have joined, or the sweep could run on the first one alone
        with distributed.Client(running.address, timeout=JOIN_TIMEOUT_S) as client:
            client.wait_for_workers(WORKERS, timeout=JOIN_TIMEOUT_S)
        yield running
    finally:
        running.stop()


def test_a_sweep_on_a_real_cluster_equals_the_process_pool_sweep_bit_for_bit(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, cluster: DaskCluster
) -> None:
    reference = reference_dir(tmp_path_factory)  # quick.toml on 2 process-pool workers
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "sensectl.cli", "sweep", str(QUICK), "--seeds", str(SEEDS),
         "--executor", "dask", "--scheduler", cluster.address, "--connect-timeout", "60",
         "--no-record", "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert done.returncode == 0, done.stderr
    assert_same_results(out, reference)
    invocation = json.loads((out / results.MANIFEST).read_text())["invocation"]
    assert (invocation["executor"], invocation["scheduler"]) == ("dask", cluster.address)
    log = cluster.log.read_text()
    assert log.count(f"Starting Worker plugin {WARM_UP_PLUGIN}") == WORKERS, log[-3000:]
    # the workers computed in this process's numeric environment, pinned before numpy loaded
    here = numeric_env.fingerprint()["id"]
    rows = [row for _, row in results.iter_run_summaries(out)]
    assert {row[NUMERIC_ENV] for row in rows} == {here}
    distributed = pytest.importorskip("distributed")
    pinned = tuple(sensectl.NUMERIC_PINS)

    def start_environment() -> dict[str, str]:
        """In a worker: the pinned variables of the environment its process started with
        (Linux's ``/proc/self/environ``, which later changes of ``os.environ`` do not touch):
        what numpy and OpenBLAS read when the worker loaded them, before it imported sensectl.
        A nested function, so that it travels by value (the workers cannot import tests)."""
        start = open("/proc/self/environ", "rb").read().decode(errors="replace").split("\0")
        env = dict(item.split("=", 1) for item in start if "=" in item)
        return {k: env[k] for k in pinned if k in env}

    with distributed.Client(cluster.address, timeout=JOIN_TIMEOUT_S) as client:
        seen = client.run(start_environment)
    assert len(seen) == WORKERS
    assert all(env == {k: os.environ[k] for k in sensectl.NUMERIC_PINS} for env in seen.values())


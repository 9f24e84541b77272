"""Dask workers without the compiled-kernel cache: what the first runs pay, with and without the
warm-up plugin that ``DaskExecutor`` registers (``sensectl.sweep.executors.warm_up_plugin``).

Starts ``dask scheduler`` and ``--workers`` ``dask worker`` processes on 127.0.0.1, each with an
empty ``NUMBA_CACHE_DIR`` (a cluster node's first sweep), runs ``sensectl sweep
scenarios/quick.toml --seeds 2 --executor dask --scheduler ADDR`` against them, and prints the
sweep's wall time and each run's ``wall_s``. ``--no-plugin`` runs the same sweep with the
warm-up disabled. Plain Python, no assertions; each variant compiles everything once (about a
minute here)::

    python benchmarks/dask_warmup.py            # with the warm-up plugin
    python benchmarks/dask_warmup.py --no-plugin
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "scenarios" / "quick.toml"
#: The sweep's program: the CLI, or the CLI with the warm-up plugin replaced by a no-op.
PROGRAMS = {
    True: "from sensectl.cli import app; app()",
    False: ("import sensectl.sweep.executors as ex; ex._warm_up_workers = lambda client: 0.0; "
            "from sensectl.cli import app; app()"),
}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-plugin", action="store_true", help="disable the warm-up plugin")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    dask = str(Path(sys.executable).parent / "dask")
    base = Path(tempfile.mkdtemp(prefix="sensectl-dask-warmup-"))
    cache = base / "numba"
    cache.mkdir()
    address = f"tcp://127.0.0.1:{free_port()}"
    log = open(base / "dask.log", "wb")  # noqa: SIM115 - closed below
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    processes = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port",
                                   address.rsplit(":", 1)[1], "--no-dashboard"],
                                  stdout=log, stderr=log, start_new_session=True)]
    processes += [subprocess.Popen([dask, "worker", address, "--host", "127.0.0.1",
                                    "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                   stdout=log, stderr=log, start_new_session=True, env=env)
                  for _ in range(args.workers)]
    try:
        start = time.monotonic()
        done = subprocess.run(
            [sys.executable, "-c", PROGRAMS[not args.no_plugin], "sweep", str(QUICK), "--seeds",
             "2", "--executor", "dask", "--scheduler", address, "--connect-timeout", "60",
             "--no-record", "--quiet", "--out", str(base / "out")],
            capture_output=True, text=True, check=False)
        wall = time.monotonic() - start
        if done.returncode != 0:
            raise SystemExit(done.stderr)
        runs = pd.read_parquet(base / "out" / "summary.parquet")
        print(f"warm-up plugin: {'no' if args.no_plugin else 'yes'}; {args.workers} workers "
              f"without a kernel cache; load average {os.getloadavg()[0]:.2f}")
        print(f"sweep wall time: {wall:.1f} s")
        print("runs' wall_s, slowest first:",
              ", ".join(f"{w:.2f}" for w in sorted(runs["wall_s"], reverse=True)))
    finally:
        for process in processes:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(30)
        log.close()
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()

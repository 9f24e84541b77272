"""sensectl performance figures: compiled kernels, one planner iteration, JIT, runs and sweeps.

Plain Python, no timing assertions: it measures and prints. Usage (from the repository root)::

    .venv/bin/python benchmarks/run.py            # everything (a few minutes)
    .venv/bin/python benchmarks/run.py --quick    # a small subset, under a minute
    .venv/bin/python benchmarks/run.py --json     # one flat JSON object on stdout instead
    .venv/bin/python benchmarks/run.py --rss      # also the parent's peak RSS of a long sweep
    .venv/bin/python benchmarks/run.py --scale N  # only an N-run sweep: time, disk, RSS, fds

Timings are wall-clock minima over repeated batches (the machine is shared; the minimum is the
least disturbed measurement). See ``benchmarks/README.md`` for what each figure means.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sensectl  # noqa: E402, F401 - first: pins the numeric environment before numpy loads

# isort: split
import numba  # noqa: E402
import numpy as np  # noqa: E402

# isort: split
from sensectl import simulate  # noqa: E402
from sensectl.config import RunConfig  # noqa: E402
from sensectl.core import information, kernels, sensors  # noqa: E402
from sensectl.initial_paths import straight_path  # noqa: E402
from sensectl.planners import PlanningProblem, law_step, make_planner  # noqa: E402

Figures = dict[str, Any]


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def machine() -> Figures:
    """CPU model, core count, date and versions (strings and numbers, flat)."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count() or 1,
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def per_call(fn: Callable[[], object], batch: int, batches: int) -> float:
    """Minimum over ``batches`` of the mean wall time [s] of ``batch`` consecutive calls."""
    fn()
    best = float("inf")
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        best = min(best, (time.perf_counter() - t0) / batch)
    return best


def table1_inputs() -> tuple[PlanningProblem, np.ndarray, np.ndarray, np.ndarray]:
    """Table I defaults: the straight initial path from q_hat(t0) = (-10.4, -0.5, -0.3) spending
    E_bar (~10.9 m), bent slightly (seeded), the filter information P0^{-1} and q_hat(t0)."""
    config = RunConfig()
    problem = PlanningProblem.from_config(config)
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    line = straight_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M)
    ctrl = line + np.random.default_rng(0).normal(0.0, 0.05, line.shape)
    info = np.linalg.inv(np.diag(np.asarray(config.initial.covariance, dtype=float)))
    return problem, np.ascontiguousarray(ctrl), info, q_hat


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------


def kernel_figures(quick: bool) -> Figures:
    problem, ctrl, info, q_hat = table1_inputs()
    cfg = problem.cfg
    zero = np.zeros((3, 3))
    batches = 100 if quick else 400
    spline, spec = problem.packed.spline, problem.packed.information  # as the planners call them
    cre = per_call(lambda: kernels.cre_cost_grad(ctrl, spline, 0.0, info, zero, spec), 10, batches)
    og = per_call(lambda: kernels.og_cost_grad(ctrl, spline, 0.0, info, spec), 10, batches)
    noiseless = make_planner("cg").prediction_spec(problem)  # its prediction: W = 0
    cg = per_call(
        lambda: kernels.cre_cost_grad(ctrl, spline, 0.0, info, zero, noiseless), 10, batches
    )
    per_model = {}
    for name in sensors.NAMES:  # the CRE kernel with every marker of one sensor model
        other = PlanningProblem.assemble(
            dataclasses.replace(problem.data(),
                                models=sensors.codes([name] * problem.markers.shape[0])),
            n_ctrl=problem.n_ctrl, degree=problem.degree, cfg=cfg,
        )
        per_model[f"cre_cost_grad_ms_{name}"] = 1e3 * per_call(
            functools.partial(kernels.cre_cost_grad, ctrl, other.packed.spline, 0.0, info, zero,
                              other.packed.information),
            10, batches,
        )
    model = information.PathModel(problem.markers, problem.R_inv, problem.W, problem.speed)

    def reference() -> None:
        Y, dY = information.cre_information(
            ctrl, problem.knots, problem.degree, 0.0, info, model, cfg.horizon_steps
        )
        information.schatten_gradient(Y, dY, cfg.schatten_mu)

    ref = per_call(reference, 1, 2 if quick else 5)
    iteration = {}
    for name in ("cre", "og", "random"):
        planner = make_planner(name)

        def update(planner: Any = planner) -> None:
            law_step(problem, planner, ctrl, 0.0, q_hat, info, 0.0)

        iteration[name] = per_call(update, 10, batches // 2)
    return {
        "horizon_steps": cfg.horizon_steps,
        "cre_cost_grad_ms": 1e3 * cre,
        "og_cost_grad_ms": 1e3 * og,
        "cg_cost_grad_ms": 1e3 * cg,
        **per_model,
        "reference_cre_cost_grad_ms": 1e3 * ref,
        "cre_speedup_vs_reference": ref / cre,
        "planner_iteration_ms": 1e3 * iteration["cre"],
        "planner_iteration_og_ms": 1e3 * iteration["og"],
        "planner_iteration_random_ms": 1e3 * iteration["random"],
    }


#: The augmented-state figures' markers: Table I's two (known) and five more that the n = 9
#: and n = 13 problems estimate (3 and 5 landmarks), so that only the state size changes.
STATE_MARKERS = ((0.0, 1.0), (0.0, -1.0), (-6.0, 2.0), (-3.0, -2.5), (1.5, 2.0), (3.0, -1.5),
                 (-8.0, -2.0))
STATE_LANDMARKS = {3: (), 9: (2, 3, 4), 13: (2, 3, 4, 5, 6)}


def state_figures(quick: bool) -> Figures:
    """CRE cost + gradient for the state sizes n = 3, 9, 13 (0, 3, 5 estimated landmarks) on
    one problem of seven squared-range markers: n = 3 by the paper's kernel
    (``cre_cost_grad_ms_n3``) and by the general one (``cre_cost_grad_general_ms_n3``), and the
    ratios of n = 9 and n = 13 to the paper's kernel at n = 3."""
    from sensectl.core.kernels.riccati_n import cre_cost_grad_n
    from sensectl.core.kernels.state import StateSpec, row_slots

    problem, ctrl, info, _ = table1_inputs()
    markers = np.array(STATE_MARKERS)
    variant = PlanningProblem.assemble(
        dataclasses.replace(problem.data(), markers=markers,
                            models=sensors.codes(["squared_range"] * markers.shape[0]),
                            R=0.9 * np.eye(markers.shape[0]), growth=None),
        n_ctrl=problem.n_ctrl, degree=problem.degree, cfg=problem.cfg,
    )
    spline, spec = variant.packed.spline, variant.packed.information
    batches = 50 if quick else 200
    out: Figures = {}
    zero3 = np.zeros((3, 3))
    out["cre_cost_grad_ms_n3"] = 1e3 * per_call(
        functools.partial(kernels.cre_cost_grad, ctrl, spline, 0.0, info, zero3, spec), 10,
        batches)
    for n, landmarks in STATE_LANDMARKS.items():
        Y = np.zeros((n, n))
        Y[:3, :3] = info
        Y[3:, 3:] = np.eye(n - 3)  # a 1 m^2 prior on each landmark coordinate
        slots = row_slots(np.arange(markers.shape[0]), np.array(landmarks, dtype=np.int64))
        state = tuple(StateSpec(slots, np.arange(n)))
        key = "cre_cost_grad_general_ms_n3" if n == 3 else f"cre_cost_grad_ms_n{n}"
        out[key] = 1e3 * per_call(
            functools.partial(cre_cost_grad_n, ctrl, spline, 0.0, Y, np.zeros((n, n)), spec,
                              state), 10, batches)
    for n in (9, 13):
        out[f"cre_cost_grad_ratio_n{n}"] = (out[f"cre_cost_grad_ms_n{n}"]
                                            / out["cre_cost_grad_ms_n3"])
    return out


_JIT_SNIPPET = """
import json, time
t0 = time.perf_counter()
from sensectl.simulate import warm_up
t1 = time.perf_counter()
warm_up()   # one tiny run per planner: touches every compiled function of a run
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_runs_s": t2 - t1}))
"""


def jit_figures() -> Figures:
    """First calls in fresh processes: with an empty numba cache, then with the one it wrote.

    ``NUMBA_CACHE_DIR`` points at a temporary folder, so the project's own ``__pycache__`` is
    neither cleared nor used.
    """
    with tempfile.TemporaryDirectory(prefix="sensectl-jit-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            proc = subprocess.run(
                [sys.executable, "-c", _JIT_SNIPPET], cwd=ROOT, env=env, check=True,
                capture_output=True, text=True,
            )
            out.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return {
        "jit_compile_s": out[0]["first_runs_s"],
        "jit_cache_load_s": out[1]["first_runs_s"],
        "import_s": out[1]["import_s"],
    }


def run_figures(quick: bool) -> tuple[Figures, Any]:
    config = RunConfig()
    simulate.run(config, "cre", 0)  # warm: caches loaded, code paths touched
    best = float("inf")
    result = None
    for _ in range(1 if quick else 3):
        t0 = time.perf_counter()
        result = simulate.run(config, "cre", 0)
        best = min(best, time.perf_counter() - t0)
    assert result is not None
    summary = result.summary
    return {
        "table1_cre_run_s": best,
        "table1_cre_status": summary["status"],
        "table1_cre_planner_updates": int(summary["iterations"]),
        "table1_cre_ms_per_planner_update": float(summary["ms_per_iteration"]),
    }, result


def preplan_figures(quick: bool) -> Figures:
    """The default pre-planner (the NLP) on Table I for CRE (one solve: the initial guess is the
    straight one), and the offline optimum with 8 starts (seed 0's random paths)."""
    from sensectl.preplanning import preplan
    from sensectl.preplanning.optimum import offline_optimum, seed_starts

    config = RunConfig()
    problem = PlanningProblem.from_config(config)
    planner = make_planner("cre")
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    info = np.linalg.inv(np.diag(np.asarray(config.initial.covariance, dtype=float)))
    straight = straight_path(q_hat, config.path, problem.knots, problem.T_inv, problem.M)
    paths = seed_starts(config, problem, 0, 8).paths  # as run 0 draws them
    pre = preplan(problem, planner, straight, q_hat, info, straight)  # warm
    value = planner.objective(problem, pre.result, 0.0, info)
    assert value is not None
    best_pre = best_opt = float("inf")
    for _ in range(2 if quick else 5):
        t0 = time.perf_counter()
        pre = preplan(problem, planner, straight, q_hat, info, straight)
        best_pre = min(best_pre, time.perf_counter() - t0)
        t0 = time.perf_counter()
        opt = offline_optimum(problem, planner, q_hat, info, paths, pre.result, value.value)
        best_opt = min(best_opt, time.perf_counter() - t0)
    return {
        "preplan_ms": 1e3 * best_pre,
        "preplan_value": value.value,
        "optimum_ms": 1e3 * best_opt,
        "optimum_value": opt.value,
        "optimum_distinct": opt.distinct,
    }


def record_figures(result: Any, run_s: float) -> Figures:
    try:
        from sensectl.recording import write_recordings
    except ImportError:
        return {}
    best = float("inf")
    with tempfile.TemporaryDirectory(prefix="sensectl-rec-") as tmp:
        # the first write imports both SDKs (~0.4 s, once per process): untimed
        write_recordings(result, Path(tmp) / "warm", {"scenario": "table1"})
        for k in range(5):
            t0 = time.perf_counter()
            write_recordings(result, Path(tmp) / f"run{k}", {"scenario": "table1"})
            best = min(best, time.perf_counter() - t0)
    return {"record_write_s": best, "record_overhead_ratio": (run_s + best) / run_s}


def _sweep_seconds(n_seeds: int, jobs: int) -> float:
    """``sweep.run_sweep`` of fig2.toml on ``n_seeds`` seeds in this process (the fork server,
    once started by an earlier sweep of this process, is reused: pool start-up included, the
    fork server's own start-up not)."""
    from sensectl.scenario import load_scenario
    from sensectl.sweep import SweepRequest, run_sweep

    scenario = load_scenario(ROOT / "scenarios" / "fig2.toml")
    with tempfile.TemporaryDirectory(prefix="sensectl-sweep-") as tmp:
        request = SweepRequest(
            out=Path(tmp) / "fig2", seeds=tuple(range(n_seeds)), jobs=jobs, record=False,
            force=True,
        )
        t0 = time.perf_counter()
        outcome = run_sweep(scenario, request)
        elapsed = time.perf_counter() - t0
        if outcome.report.ran != len(outcome.tasks):
            raise RuntimeError(f"sweep ran {outcome.report.ran} of {len(outcome.tasks)} tasks")
    return elapsed


def _cli_sweep_seconds(
    n_seeds: int, jobs: int, record: bool = False, optimum: bool = True
) -> float:
    """``sensectl sweep scenarios/fig2.toml`` as a user runs it, in a fresh process: interpreter
    start, imports, fork server, JIT cache loading and writing the results all included.
    ``optimum=False``: the same scenario with ``optimum_starts = 0``."""
    with tempfile.TemporaryDirectory(prefix="sensectl-cli-") as tmp:
        scenario = ROOT / "scenarios" / "fig2.toml"
        if not optimum:
            text = scenario.read_text().replace("optimum_starts = 8 ", "optimum_starts = 0 ")
            scenario = Path(tmp) / "fig2.toml"
            scenario.write_text(text)
        cmd = [
            sys.executable, "-m", "sensectl.cli", "sweep", str(scenario),
            "--seeds", str(n_seeds), "--jobs", str(jobs), "--quiet",
            "--out", str(Path(tmp) / "fig2"), *([] if record else ["--no-record"]),
        ]  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        return time.perf_counter() - t0


def sweep_figures(quick: bool, n_seeds: int | None) -> Figures:
    """Fig. 2's sweep (40 seeds x 3 planners, 2 workers) and the 1 -> 2 worker speed-up.

    The ``fig2_sweep_*`` figures are the CLI end to end, each the minimum of two (so that
    they compare with each other on a machine whose speed drifts). The speed-up compares in-process
    sweeps after an untimed one has started the fork server (which would otherwise be charged
    to whichever sweep runs first), alternating 1 and 2 workers three times, minima kept, so
    that a change of the machine's speed between them biases neither side.
    """
    try:
        import sensectl.sweep  # noqa: F401
    except ImportError:
        return {}
    figures: Figures = {}
    if not quick:
        figures["fig2_sweep_s"] = min(_cli_sweep_seconds(40, 2) for _ in range(2))
        figures["fig2_sweep_recorded_s"] = min(
            _cli_sweep_seconds(40, 2, record=True) for _ in range(2))
        figures["fig2_sweep_no_optimum_recorded_s"] = min(
            _cli_sweep_seconds(40, 2, record=True, optimum=False) for _ in range(2))
    seeds = n_seeds or (4 if quick else 20)
    _sweep_seconds(1, 2)  # starts the fork server (untimed)
    one = two = float("inf")
    for _ in range(1 if quick else 3):
        two = min(two, _sweep_seconds(seeds, 2))
        one = min(one, _sweep_seconds(seeds, 1))
    figures.update(sweep_seeds=seeds, sweep_1_worker_s=one, sweep_2_workers_s=two,
                   speedup_2_workers=one / two)
    return figures


_BUSY_SNIPPET = """
import time
t0 = time.perf_counter()
x = 0
for i in range(10_000_000):
    x += i
print(time.perf_counter() - t0)
"""


def machine_figures(quick: bool) -> Figures:
    """How fast this machine is right now, and what it gives two processes at once.

    A fixed pure-Python loop (10^7 additions, no memory traffic) alone, and in two processes
    started together; minima of three rounds. The machine is a shared VM whose speed drifts by
    up to 2x within an hour: compare other figures only with the same ``machine_busy_loop_s``,
    and read ``speedup_2_workers`` against ``machine_speedup_2_procs`` (the ceiling here).
    """

    def busy(n_procs: int) -> float:
        procs = [
            subprocess.Popen([sys.executable, "-c", _BUSY_SNIPPET], stdout=subprocess.PIPE,
                             text=True)
            for _ in range(n_procs)
        ]  # fmt: skip
        return max(float(p.communicate()[0]) for p in procs)

    one = two = float("inf")
    for _ in range(1 if quick else 3):
        one = min(one, busy(1))
        two = min(two, busy(2))
    return {"machine_busy_loop_s": one, "machine_speedup_2_procs": 2.0 * one / two}


_RSS_SNIPPET = """
import json, resource, sys, tempfile
from pathlib import Path
from sensectl.scenario import load_scenario
from sensectl.sweep import SweepRequest, run_sweep
scenario = load_scenario(Path("scenarios") / "fig2.toml")
with tempfile.TemporaryDirectory() as tmp:
    run_sweep(scenario, SweepRequest(out=Path(tmp) / "out", seeds=tuple(range(int(sys.argv[1]))),
                                     jobs=2, record=False, force=True))
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def rss_figures(long_seeds: int) -> Figures:
    """Peak RSS of the sweep's parent process, for a short and a long sweep (2 workers)."""
    out = {}
    for seeds in (4, long_seeds):
        proc = subprocess.run(
            [sys.executable, "-c", _RSS_SNIPPET, str(seeds)], cwd=ROOT, check=True,
            capture_output=True, text=True,
        )
        out[seeds] = json.loads(proc.stdout.strip().splitlines()[-1])["peak_rss_mb"]
    return {"sweep_peak_rss_short_mb": out[4], "sweep_peak_rss_mb": out[long_seeds],
            "sweep_peak_rss_runs": 3 * long_seeds}


_SCALE_SNIPPET = """
import json, os, resource, sys, tempfile, threading, time
from pathlib import Path
from sensectl.scenario import load_scenario
from sensectl.sweep import SweepRequest, run_sweep
n_seeds, record = int(sys.argv[1]), (None if sys.argv[2] == "default" else sys.argv[2])
scenario = load_scenario(Path("scenarios") / "fig2.toml")
fds, stop = [0], threading.Event()
def watch():
    while not stop.is_set():
        fds[0] = max(fds[0], len(os.listdir("/proc/self/fd")))
        stop.wait(0.2)
thread = threading.Thread(target=watch, daemon=True)
thread.start()
with tempfile.TemporaryDirectory(dir=sys.argv[3]) as tmp:
    t0 = time.perf_counter()
    outcome = run_sweep(scenario, SweepRequest(out=Path(tmp) / "out", seeds=tuple(range(n_seeds)),
                                               jobs=2, record=record, force=True))
    wall = time.perf_counter() - t0
    stop.set(); thread.join()
    runs = sorted(p.parent for p in (Path(tmp) / "out" / "runs").rglob("summary.json"))
    sizes = [sum(f.stat().st_size for f in run.iterdir()) for run in runs]
    recorded = [(run / "recording.rrd").exists() for run in runs]
    total = sum(f.stat().st_size for f in (Path(tmp) / "out").rglob("*") if f.is_file())
print(json.dumps({"runs": len(runs), "ran": outcome.report.ran, "wall_s": wall,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "max_open_fds": fds[0], "disk_bytes": total,
                  "recorded_runs": sum(recorded),
                  "recorded_run_bytes": [s for s, r in zip(sizes, recorded) if r],
                  "unrecorded_run_bytes": [s for s, r in zip(sizes, recorded) if not r]}))
"""

#: The study the scale figures extrapolate to: 5 noise levels x 4 sensor models x 4 planners x
#: 100 seeds; with the default ``first:3`` its 3 x 5 x 4 x 4 = 240 runs of seeds 0-2 are recorded.
STUDY_RUNS, STUDY_RECORDED = 10_000, 240


def _scale_sweep(n_seeds: int, record: str) -> dict[str, Any]:
    """One Fig. 2 sweep of ``n_seeds`` x 3 planners on 2 workers in a fresh process."""
    with tempfile.TemporaryDirectory(prefix="sensectl-scale-") as tmp:
        proc = subprocess.run(
            [sys.executable, "-c", _SCALE_SNIPPET, str(n_seeds), record, tmp], cwd=ROOT,
            check=True, capture_output=True, text=True,
        )
    out: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    if out["ran"] != out["runs"]:
        raise RuntimeError(f"scale sweep ran {out['ran']} of {out['runs']} runs")
    return out


def scale_figures(n_runs: int) -> Figures:
    """``--scale N``: an N-run Fig. 2 sweep (N / 3 seeds x 3 planners, 2 workers) with the
    default record choice and the same without recordings, and a 60-run one for the parent's
    peak RSS: wall time, runs per second, disk per run and the 10,000-run extrapolation, the
    parent's peak RSS and most open file descriptors."""
    seeds = max(1, -(-n_runs // 3))
    small = _scale_sweep(20, "default")
    rec = _scale_sweep(seeds, "default")
    plain = _scale_sweep(seeds, "none")
    unrec = np.mean(rec["unrecorded_run_bytes"]) if rec["unrecorded_run_bytes"] else np.nan
    recd = np.mean(rec["recorded_run_bytes"]) if rec["recorded_run_bytes"] else np.nan
    study = (STUDY_RUNS - STUDY_RECORDED) * unrec + STUDY_RECORDED * recd
    return {
        "scale_runs": rec["runs"],
        "scale_wall_s": rec["wall_s"],
        "scale_runs_per_s": rec["runs"] / rec["wall_s"],
        "scale_unrecorded_runs_per_s": plain["runs"] / plain["wall_s"],
        "scale_throughput_ratio": (rec["runs"] / rec["wall_s"]) / (plain["runs"] / plain["wall_s"]),
        "scale_recorded_runs": rec["recorded_runs"],
        "scale_disk_mb": rec["disk_bytes"] / 1e6,
        "scale_disk_kb_per_run": rec["disk_bytes"] / rec["runs"] / 1e3,
        "scale_recorded_run_kb": recd / 1e3,
        "scale_unrecorded_run_kb": unrec / 1e3,
        "scale_study_10000_gb": study / 1e9,
        "scale_peak_rss_mb": rec["peak_rss_mb"],
        "scale_peak_rss_60_runs_mb": small["peak_rss_mb"],
        "scale_max_open_fds": rec["max_open_fds"],
        "scale_max_open_fds_60_runs": small["max_open_fds"],
    }


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------

_TARGETS = {
    "cre_cost_grad_ms": "<= 0.05",
    "og_cost_grad_ms": "<= 0.05",
    "planner_iteration_ms": "<= 0.2",
    "table1_cre_run_s": "<= 0.5",
    "record_overhead_ratio": "<= 1.25",
    "fig2_sweep_s": "<= 20",
    "speedup_2_workers": ">= 1.8",
    "scale_throughput_ratio": ">= 0.9",
    "scale_study_10000_gb": "<= 2",
}


def print_table(figures: Figures) -> None:
    width = max(len(k) for k in figures)
    print(f"sensectl benchmarks -- {figures['cpu']}, {figures['cores']} cores, "
          f"{figures['date']}, load {figures['load_average_1min']}")
    print(f"python {figures['python']}, numpy {figures['numpy']}, numba {figures['numba']}")
    print("-" * (width + 32))
    skip = {"cpu", "cores", "date", "python", "numpy", "numba", "load_average_1min"}
    for key, value in figures.items():
        if key in skip:
            continue
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        target = _TARGETS.get(key, "")
        print(f"{key:<{width}}  {shown:>12}  {target}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a small subset, under a minute")
    parser.add_argument("--json", action="store_true", help="print one flat JSON object")
    parser.add_argument("--rss", action="store_true",
                        help="also measure the sweep parent's peak RSS on a long sweep")
    parser.add_argument("--rss-seeds", type=int, default=200,
                        help="seeds of the long sweep for --rss (default 200: 600 runs)")
    parser.add_argument("--seeds", type=int, default=None,
                        help="seeds of the worker-scaling sweeps (default 20, or 4 with --quick)")
    parser.add_argument("--no-jit", action="store_true",
                        help="skip the JIT compile/cache-load subprocesses")
    parser.add_argument("--scale", type=int, default=None, metavar="N",
                        help="only the scale figures: an N-run Fig. 2 sweep with the default "
                             "record choice, and without recordings (see benchmarks/README.md)")
    args = parser.parse_args(argv)

    figures: Figures = machine()
    if args.scale is not None:
        figures.update(scale_figures(args.scale))
    else:
        figures.update(all_figures(args))
    if args.json:
        print(json.dumps(figures))
    else:
        print_table(figures)
    return 0


def all_figures(args: argparse.Namespace) -> Figures:
    """Every figure but the scale ones, as the options ask."""
    figures: Figures = {}
    figures.update(kernel_figures(args.quick))
    figures.update(state_figures(args.quick))
    figures.update(preplan_figures(args.quick))
    if not args.no_jit:
        figures.update(jit_figures())
    run, result = run_figures(args.quick)
    figures.update(run)
    figures.update(record_figures(result, run["table1_cre_run_s"]))
    figures.update(sweep_figures(args.quick, args.seeds))
    figures.update(machine_figures(args.quick))
    if "speedup_2_workers" in figures:
        figures["parallel_efficiency"] = (
            figures["speedup_2_workers"] / figures["machine_speedup_2_procs"]
        )
    if args.rss:
        figures.update(rss_figures(args.rss_seeds))
    return figures


if __name__ == "__main__":
    sys.exit(main())

"""Recordings round-trip: write ``recording.rrd`` / ``recording.mcap``, read them back with the
SDKs' own readers (``rerun.chunk.RrdReader``, ``rerun rrd verify``, ``mcap.reader.make_reader``
with the protobuf decoder) and compare with the run's arrays.

The main tests draw a synthetic :class:`RunResult` made here (a noisy unicycle along a B-spline,
every column consistent), so they never wait for the simulator; one more test draws a real
closed-loop run when ``sensectl.simulate.run`` exists.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.interpolate import BSpline

from sensectl.runresult import (
    BELIEF_COLUMNS,
    SUMMARY_COLUMNS,
    RunResult,
    plan_columns,
    timeseries_columns,
)

#: Rerun stores 2D positions as float32: compare them with this relative tolerance.
RTOL_F32 = 1e-6
#: ... and an absolute floor for values near zero [m] (float32 spacing at |x| ~ 16 m is ~2e-6).
ATOL_F32 = 1e-5
#: Scalars and MCAP poses/JSON keep float64: equal up to the last bit or two.
RTOL_F64 = 1e-12
#: Nanosecond timestamps are ``round(t * 1e9)``: exact, but allow one ns for the float product.
ATOL_NS = 1

METADATA = {"scenario": "synthetic", "note": "test"}


# --- a synthetic run -------------------------------------------------------------------------


def _clamped_knots(n_ctrl: int, degree: int) -> np.ndarray:
    interior = np.linspace(0.0, 1.0, n_ctrl - degree + 1)[1:-1]
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def synthetic_result(
    n_steps: int = 1100,
    dt: float = 0.02,
    n_ctrl: int = 6,
    degree: int = 3,
    n_markers: int = 2,
    n_preplan: int = 10,
    planner: str = "cre",
    seed: int = 0,
) -> RunResult:
    """A plausible run with every contract column: truth follows the final spline (plus noise),
    the estimate converges to it, P shrinks, the plan morphs from the preplanned to the final
    control points at one row per step (after ``n_preplan`` rows at t = 0)."""
    rng = np.random.default_rng(seed)
    knots = _clamped_knots(n_ctrl, degree)
    line = np.linspace(0.0, 1.0, n_ctrl)
    initial = np.column_stack([-10.0 + 15.0 * line, np.zeros(n_ctrl)])
    bump = np.sin(np.pi * line) * np.array([0.0, 2.0, -1.5, 1.5, -2.0, 0.0])[:n_ctrl]
    preplanned = initial + np.column_stack([np.zeros(n_ctrl), 0.5 * bump])
    final = initial + np.column_stack([np.zeros(n_ctrl), bump])

    t = np.arange(n_steps) * dt
    s = t / t[-1]
    path = BSpline(knots, final, degree)
    xy = path(s) + np.cumsum(rng.normal(0.0, 0.002, (n_steps, 2)), axis=0)
    vel = path.derivative()(s)
    theta = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0])) + rng.normal(0.0, 0.01, n_steps)
    decay = np.exp(-t / 3.0)[:, None]
    est = np.column_stack([xy, theta]) + decay * np.array([-0.4, -0.5, -0.3])
    est += rng.normal(0.0, 0.01, est.shape)
    est[n_steps // 2 :, 2] += 2.0 * np.pi  # an estimate that wound once more: same heading

    p_diag = 0.16 * decay + 0.01
    cov = np.zeros((n_steps, 3, 3))
    cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = p_diag[:, 0], 0.7 * p_diag[:, 0], p_diag[:, 0]
    cov[:, 0, 1] = cov[:, 1, 0] = 0.3 * p_diag[:, 0]
    cov[:, 0, 2] = cov[:, 2, 0] = 0.1 * p_diag[:, 0]
    info = np.linalg.eigvalsh(np.linalg.inv(cov))

    markers = np.array([[0.0, 1.0], [0.0, -1.0], [3.0, 2.0], [-3.0, -2.0]])[:n_markers]
    d2 = ((xy[:, None, :] - markers[None]) ** 2).sum(-1)
    d2 += rng.normal(0.0, 0.1, d2.shape)
    omega = np.gradient(theta, dt)
    v = np.linalg.norm(np.gradient(xy, dt, axis=0), axis=1)
    r, b = 0.1, 0.5
    w_r, w_l = (v + b * omega / 2) / r, (v - b * omega / 2) / r
    power = np.sqrt(0.01 * w_r**2 + 0.01 * w_l**2)
    energy = np.concatenate([[0.0], np.cumsum(power[:-1] * dt)])

    ts: dict[str, np.ndarray] = {
        "t": t,
        "s": s,
        "x": xy[:, 0],
        "y": xy[:, 1],
        "theta": theta,
        "x_hat": est[:, 0],
        "y_hat": est[:, 1],
        "theta_hat": est[:, 2],
        "P_xx": cov[:, 0, 0],
        "P_xy": cov[:, 0, 1],
        "P_xtheta": cov[:, 0, 2],
        "P_yy": cov[:, 1, 1],
        "P_ytheta": cov[:, 1, 2],
        "P_thetatheta": cov[:, 2, 2],
        "info_lambda_min": info[:, 0],
        "info_lambda_max": info[:, -1],
        "filter_info_lambda_min": 1.1 * info[:, 0],
        "filter_info_lambda_max": 1.1 * info[:, -1],
        "actual_cov_lambda_max": 1.0 / info[:, 0],
        "coherency_pos": rng.normal(0.0, 0.01, n_steps),
        "coherency_theta": rng.normal(0.0, 0.01, n_steps),
        **{f"z_{i + 1}": d2[:, i] for i in range(n_markers)},
        "omega_R": w_r,
        "omega_L": w_l,
        "energy": energy,
    }
    assert tuple(ts) == timeseries_columns(n_markers)

    rows = n_preplan + n_steps
    t_plan = np.concatenate([np.zeros(n_preplan), t])
    blend = np.concatenate([np.linspace(0.0, 0.5, n_preplan), 0.5 + 0.5 * s])
    ctrl = initial[None] + blend[:, None, None] * (final - initial)[None]
    step_of = np.concatenate([np.zeros(n_preplan, dtype=int), np.arange(n_steps)])
    plan: dict[str, np.ndarray] = {"t": t_plan, "s": np.concatenate([np.zeros(n_preplan), s])}
    plan.update({f"ctrl_x_{j + 1}": ctrl[:, j, 0] for j in range(n_ctrl)})
    plan.update({f"ctrl_y_{j + 1}": ctrl[:, j, 1] for j in range(n_ctrl)})
    for key in BELIEF_COLUMNS:
        plan[key] = ts[key][step_of]
    plan["pred_lambda_min"] = 1.5 * info[step_of, 0]
    plan["pred_lambda_max"] = 1.5 * info[step_of, -1]
    plan["cost"] = -np.log(plan["pred_lambda_min"])
    if planner == "random":  # no prediction, no cost (docs/method.md, "Results contract")
        for key in ("pred_lambda_min", "pred_lambda_max", "cost"):
            plan[key] = np.full(rows, np.nan)
    plan["energy_left"] = 15.0 - energy[step_of]
    assert tuple(plan) == plan_columns(n_ctrl)

    err = est[-1] - np.array([xy[-1, 0], xy[-1, 1], theta[-1]])
    summary: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS, math.nan)
    summary.update(
        planner=planner,
        seed=seed,
        status="ok",
        reason="",
        t_final=float(t[-1]),
        energy=float(energy[-1]),
        x=float(xy[-1, 0]),
        y=float(xy[-1, 1]),
        theta=float(theta[-1]),
        x_hat=float(est[-1, 0]),
        y_hat=float(est[-1, 1]),
        theta_hat=float(est[-1, 2]),
        err_x=float(err[0]),
        err_y=float(err[1]),
        err_theta=float((err[2] + np.pi) % (2 * np.pi) - np.pi),
        iterations=rows,
        wall_s=0.3,
        ms_per_iteration=0.3,
    )
    return RunResult(
        summary=summary,
        timeseries=ts,
        plan=plan,
        markers=markers,
        knots=knots,
        degree=degree,
        initial_ctrl=initial,
        preplanned_ctrl=preplanned,
        final_ctrl=final,
        energy_budget=15.0,
    )


@pytest.fixture(scope="module")
def result() -> RunResult:
    return synthetic_result()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory, result: RunResult) -> Path:
    from sensectl.recording import write_recordings

    path = tmp_path_factory.mktemp("run")
    written = write_recordings(result, path, METADATA)
    assert written == [path / "recording.rrd", path / "recording.mcap"]
    return path


def _ns(t: float | np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


# --- Rerun -----------------------------------------------------------------------------------


def _read_rrd(path: Path, blueprint: bool = False) -> dict[str, list[Any]]:
    """Record batches per entity path, read with rerun's own RRD reader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else None
    out: dict[str, list[Any]] = {}
    for chunk in reader.stream(store=store):
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _column(batches: list[Any], name: str) -> list[Any]:
    """The values of one column over the temporal chunks of an entity, in logging order."""
    import pyarrow as pa

    rows = [b for b in batches if name in b.column_names and "sim_time" in b.column_names]
    assert rows, f"no temporal column {name}"
    # Row ids (TUIDs) increase in logging order, also among rows at the same time.
    table = pa.Table.from_batches(rows).sort_by("rerun.controls.RowId")
    return table.column(name).to_pylist()


def _time_ns(batches: list[Any]) -> np.ndarray:
    import pyarrow as pa

    rows = [b for b in batches if "sim_time" in b.column_names]
    table = pa.Table.from_batches(rows)
    return np.sort(table.column("sim_time").cast(pa.int64()).to_numpy())


def test_rrd_entities_timelines_and_values(run_dir: Path, result: RunResult) -> None:
    from rerun.chunk import RrdReader

    from sensectl.recording import recording_id, recording_metadata

    path = run_dir / "recording.rrd"
    (entry,) = RrdReader(path).recordings()
    assert entry.application_id == "sensectl"
    assert entry.recording_id == recording_id(recording_metadata(result, METADATA))

    data = _read_rrd(path)
    expected = {
        "/map/markers",
        "/map/paths/initial",
        "/map/paths/preplanned",
        "/map/paths/final",
        "/map/truth/pose",
        "/map/truth/trail",
        "/map/estimate/pose",
        "/map/estimate/trail",
        "/map/estimate/covariance",
        "/map/plan/spline",
        "/map/plan/control_points",
        "/map/plan/control_polygon",
        "/plots/info_lambda_min/consistent",
        "/plots/info_lambda_min/filter",
        "/plots/info_lambda_min/predicted",
        "/plots/info_lambda_max/consistent",
        "/plots/info_lambda_max/filter",
        "/plots/info_lambda_max/predicted",
        "/plots/error/x",
        "/plots/error/y",
        "/plots/error/theta",
        "/plots/energy/spent",
        "/plots/energy/budget",
        "/plots/planner/cost",
        "/metadata",
        "/__properties/sensectl",
    }
    assert expected <= set(data), sorted(expected - set(data))
    # Bulk columns: a few chunks per entity (blocks of rows), never one per step or so.
    most_rows = max(len(result.timeseries["t"]), len(result.plan["t"]))
    limit = -(-most_rows // 100) + 1  # + the static style chunk
    assert max(len(v) for k, v in data.items() if k.startswith(("/map", "/plots"))) <= limit

    ts, plan = result.timeseries, result.plan
    n, rows = len(ts["t"]), len(plan["t"])
    t_ns = _time_ns(data["/plots/info_lambda_min/consistent"])
    assert t_ns[0] == 0
    assert abs(int(t_ns[-1]) - int(_ns(ts["t"][-1]))) <= ATOL_NS  # span = the run's duration
    np.testing.assert_allclose(t_ns, _ns(ts["t"]), atol=ATOL_NS, rtol=0)
    steps = _column(data["/plots/info_lambda_min/consistent"], "step")
    assert steps == list(range(n))

    scalars = "Scalars:scalars"
    lam = np.array(_column(data["/plots/info_lambda_min/consistent"], scalars))[:, 0]
    np.testing.assert_allclose(lam, ts["info_lambda_min"], rtol=RTOL_F64)
    lam_f = np.array(_column(data["/plots/info_lambda_max/filter"], scalars))[:, 0]
    np.testing.assert_allclose(lam_f, ts["filter_info_lambda_max"], rtol=RTOL_F64)
    err_theta = np.array(_column(data["/plots/error/theta"], scalars))[:, 0]
    wrapped = (ts["theta_hat"] - ts["theta"] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(err_theta, wrapped, rtol=RTOL_F64, atol=1e-15)
    assert np.all(np.abs(err_theta) <= np.pi)
    cost = np.array(_column(data["/plots/planner/cost"], scalars))[:, 0]
    np.testing.assert_allclose(cost, plan["cost"], rtol=RTOL_F64)
    budget = np.array(_column(data["/plots/energy/budget"], scalars))[:, 0]
    assert np.all(budget == result.energy_budget) and len(budget) == 2  # a constant: 2 rows
    np.testing.assert_allclose(_time_ns(data["/plots/energy/budget"]), _ns(ts["t"][[0, -1]]),
                               atol=ATOL_NS)

    # The map at MAP_RATE: frames are every k-th step from 0, and the last, on both timelines.
    from sensectl.recording.rerun import MAP_RATE, map_frames

    frames = map_frames(ts["t"])
    every = max(1, round(1.0 / (MAP_RATE * float(np.median(np.diff(ts["t"]))))))
    assert frames.tolist() == sorted({*range(0, n, every), n - 1}) and len(frames) < n
    assert _column(data["/map/truth/pose"], "step") == frames.tolist()
    np.testing.assert_allclose(_time_ns(data["/map/truth/pose"]), _ns(ts["t"][frames]),
                               atol=ATOL_NS)
    origins = np.array(_column(data["/map/truth/pose"], "Arrows2D:origins"))[:, 0, :]
    np.testing.assert_allclose(
        origins, np.column_stack([ts["x"], ts["y"]])[frames], rtol=RTOL_F32, atol=ATOL_F32
    )
    est = np.array(_column(data["/map/estimate/pose"], "Arrows2D:origins"))[:, 0, :]
    np.testing.assert_allclose(
        est, np.column_stack([ts["x_hat"], ts["y_hat"]])[frames], rtol=RTOL_F32, atol=ATOL_F32
    )

    # Every trail ends at the current position and starts at the first one.
    trails = _column(data["/map/truth/trail"], "LineStrips2D:strips")
    assert len(trails) == len(frames)
    for k in (0, 1, len(frames) // 2, len(frames) - 1):
        i = frames[k]
        strip = np.array(trails[k][0])
        np.testing.assert_allclose(
            strip[-1], [ts["x"][i], ts["y"][i]], rtol=RTOL_F32, atol=ATOL_F32
        )
        np.testing.assert_allclose(strip[0], [ts["x"][0], ts["y"][0]], rtol=RTOL_F32, atol=ATOL_F32)
        assert len(strip) <= 101

    # Ellipses: closed, and on the 3-sigma level set of the position covariance.
    ellipses = _column(data["/map/estimate/covariance"], "LineStrips2D:strips")
    assert len(ellipses) == len(frames)
    for k in (0, len(frames) // 3, len(frames) - 1):
        i = frames[k]
        pts = np.array(ellipses[k][0], dtype=np.float64)
        np.testing.assert_allclose(pts[0], pts[-1], atol=ATOL_F32)
        cov = np.array([[ts["P_xx"][i], ts["P_xy"][i]], [ts["P_xy"][i], ts["P_yy"][i]]])
        d = pts - [ts["x_hat"][i], ts["y_hat"][i]]
        m2 = np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d)
        np.testing.assert_allclose(m2, 9.0, rtol=1e-4)  # float32 vertices

    # Plan: one spline per map frame, of the latest plan row at or before it (at t0 the last
    # pre-planning row: the pre-planned path), on the B-spline of its control points.
    shown = np.searchsorted(plan["t"], ts["t"][frames] + 1e-12, side="right") - 1
    assert shown[0] == int(np.sum(plan["t"] == 0.0)) - 1 and len(shown) < rows
    splines = _column(data["/map/plan/spline"], "LineStrips2D:strips")
    assert len(splines) == len(shown)
    np.testing.assert_allclose(
        _time_ns(data["/map/plan/spline"]), _ns(ts["t"][frames]), atol=ATOL_NS
    )
    n_ctrl = result.final_ctrl.shape[0]
    for k in (0, len(shown) // 2, len(shown) - 1):
        r = shown[k]
        ctrl = np.array(
            [[plan[f"ctrl_x_{j + 1}"][r], plan[f"ctrl_y_{j + 1}"][r]] for j in range(n_ctrl)]
        )
        pts = np.array(splines[k][0])
        ref = BSpline(result.knots, ctrl, result.degree)(np.linspace(0, 1, len(pts)))
        np.testing.assert_allclose(pts, ref, rtol=RTOL_F32, atol=ATOL_F32)
    ctrl_pts = _column(data["/map/plan/control_points"], "Points2D:positions")
    assert len(ctrl_pts) == len(shown) and all(len(p) == n_ctrl for p in ctrl_pts)
    # the plots keep every plan row
    assert len(_column(data["/plots/planner/cost"], "Scalars:scalars")) == rows

    # Metadata: recording property and a static text document.
    (prop,) = data["/__properties/sensectl"]
    meta = {
        k: prop.column(k).to_pylist()[0][0]
        for k in prop.column_names
        if ":" not in k and k != "rerun.controls.RowId"
    }
    assert meta["scenario"] == "synthetic" and meta["planner"] == "cre" and meta["seed"] == "0"
    assert meta["note"] == "test" and meta["version"]
    (doc,) = data["/metadata"]
    assert "synthetic" in doc.column("TextDocument:text").to_pylist()[0][0]


def test_rrd_embeds_blueprint(run_dir: Path) -> None:
    data = _read_rrd(run_dir / "recording.rrd", blueprint=True)
    kinds = []
    for key, batches in data.items():
        if key.startswith("/view/") and key.count("/") == 2:
            for b in batches:
                kinds += [v[0] for v in b.column("ViewBlueprint:class_identifier").to_pylist()]
    assert "2D" in kinds
    assert kinds.count("TimeSeries") >= 3
    assert "/time_panel" in data


def test_rerun_cli_verifies_rrd(run_dir: Path) -> None:
    proc = _rerun_cli_check("rrd", "verify", run_dir / "recording.rrd")
    assert proc.returncode == 0, proc.stderr[-2000:]


def _rerun_cli() -> Path:
    exe = Path(sys.executable).parent / "rerun"
    if exe.is_file():
        return exe
    found = shutil.which("rerun")
    if found is None:
        pytest.skip("no rerun executable")
    return Path(found)


def _rerun_cli_check(group: str, command: str, path: Path) -> subprocess.CompletedProcess[str]:
    """``rerun GROUP COMMAND PATH``; skipped where this rerun CLI lacks the command."""
    exe = _rerun_cli()
    help_ = subprocess.run([exe, group, "--help"], capture_output=True, text=True, timeout=60)
    if command not in help_.stdout:
        pytest.skip(f"this rerun CLI has no `{group} {command}`")
    return subprocess.run([exe, group, command, path], capture_output=True, text=True, timeout=60)


def test_rerun_cli_checks_mcap(run_dir: Path) -> None:
    """An independent MCAP reader (rerun's, in Rust) finds no structural or timeline issue."""
    proc = _rerun_cli_check("mcap", "check", run_dir / "recording.mcap")
    assert proc.returncode == 0, proc.stderr[-2000:]
    from sensectl.recording.mcap import TOPICS

    # Table rows: status, id, chunks, topic, issues.
    rows = [line.split() for line in proc.stdout.splitlines()]
    status = {r[3]: r[0] for r in rows if len(r) == 5 and r[3].startswith("/")}
    assert status == dict.fromkeys(TOPICS, "ok"), proc.stdout


# --- MCAP ------------------------------------------------------------------------------------


Messages = dict[str, list[tuple[int, Any]]]


def _read_mcap(path: Path) -> tuple[Any, Messages, dict[str, dict[str, str]]]:
    """(summary, {topic: [(log_time, decoded message)]}, {metadata name: record})."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    messages: dict[str, list[tuple[int, Any]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            assert message.publish_time == message.log_time
            if channel.message_encoding == "json":
                decoded: Any = json.loads(message.data)
            else:
                decoded = None
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
        # Decode the protobuf topics through the library's decoder.
        for topic in ("/truth/pose", "/estimate/pose", "/map", "/scene", "/tf"):
            messages[topic] = [
                (msg.log_time, dec)
                for _s, _c, msg, dec in reader.iter_decoded_messages(
                    topics=[topic], log_time_order=True
                )
            ]
    return summary, messages, metadata


def test_mcap_topics_counts_span_and_poses(run_dir: Path, result: RunResult) -> None:
    from sensectl.recording.mcap import SCENE_RATE

    summary, messages, metadata = _read_mcap(run_dir / "recording.mcap")
    ts = result.timeseries
    n = len(ts["t"])
    topics = {
        c.topic: (c.message_encoding, summary.schemas[c.schema_id].name)
        for c in summary.channels.values()
    }
    assert topics == {
        "/truth/pose": ("protobuf", "foxglove.PoseInFrame"),
        "/estimate/pose": ("protobuf", "foxglove.PoseInFrame"),
        "/metrics": ("json", "sensectl.Metrics"),
        "/map": ("protobuf", "foxglove.SceneUpdate"),
        "/scene": ("protobuf", "foxglove.SceneUpdate"),
        "/tf": ("protobuf", "foxglove.FrameTransforms"),
    }
    every = round(1.0 / (SCENE_RATE * 0.02))
    n_scene = len(np.unique(np.append(np.arange(0, n, every), n - 1)))
    counts = {t: len(m) for t, m in messages.items()}
    assert counts == {
        "/truth/pose": n,
        "/estimate/pose": n,
        "/metrics": n,
        "/map": 1,
        "/scene": n_scene,
        "/tf": n_scene,
    }
    # Written in log-time order: chunks cover disjoint time ranges (players stream front to back).
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    ends, starts = [c.message_end_time for c in chunks], [c.message_start_time for c in chunks]
    assert all(end <= start for end, start in zip(ends[:-1], starts[1:], strict=True))
    stats = summary.statistics
    assert stats.message_start_time == 0
    assert abs(stats.message_end_time - int(_ns(ts["t"][-1]))) <= ATOL_NS

    for topic, sx in (("/truth/pose", ""), ("/estimate/pose", "_hat")):
        log_times = np.array([t for t, _ in messages[topic]])
        np.testing.assert_allclose(log_times, _ns(ts["t"]), atol=ATOL_NS, rtol=0)
        poses = [m for _, m in messages[topic]]
        assert all(p.frame_id == "world" for p in poses)
        stamps = np.array([p.timestamp.seconds * 10**9 + p.timestamp.nanos for p in poses])
        np.testing.assert_array_equal(stamps, log_times)
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
        np.testing.assert_allclose(xy, np.column_stack([ts["x" + sx], ts["y" + sx]]), rtol=RTOL_F64)
        q = np.array([[p.pose.orientation.z, p.pose.orientation.w] for p in poses])
        yaw = 2 * np.arctan2(q[:, 0], q[:, 1])
        dyaw = (yaw - ts["theta" + sx] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(dyaw, 0.0, atol=1e-12)

    assert metadata["sensectl"]["scenario"] == "synthetic"
    assert metadata["sensectl"]["planner"] == "cre"
    assert metadata["sensectl"]["seed"] == "0"
    assert metadata["sensectl"]["note"] == "test"
    assert metadata["sensectl"]["version"]


def test_mcap_metrics_and_scene(run_dir: Path, result: RunResult) -> None:
    _, messages, _ = _read_mcap(run_dir / "recording.mcap")
    ts, plan = result.timeseries, result.plan
    metrics = [m for _, m in messages["/metrics"]]
    assert [m["step"] for m in metrics] == list(range(len(ts["t"])))
    for key in (
        "t",
        "info_lambda_min",
        "info_lambda_max",
        "filter_info_lambda_min",
        "filter_info_lambda_max",
        "energy",
    ):
        np.testing.assert_array_equal([m[key] for m in metrics], ts[key])  # repr round-trips
    np.testing.assert_allclose([m["err_x"] for m in metrics], ts["x_hat"] - ts["x"], rtol=RTOL_F64)
    assert all(abs(m["err_theta"]) <= math.pi for m in metrics)
    assert all(m["energy_budget"] == result.energy_budget for m in metrics)
    # The latest plan row at or before the step: at t0, the last pre-planning row.
    n_pre = int(np.sum(plan["t"] == 0.0))
    assert metrics[0]["cost"] == plan["cost"][n_pre - 1]
    assert metrics[-1]["pred_lambda_min"] == plan["pred_lambda_min"][-1]

    ((_, static),) = messages["/map"]
    ids = {e.id for e in static.entities}
    assert ids == {
        "markers",
        "path/initial",
        "path/preplanned",
        "path/final",
        "trajectory/truth",
        "trajectory/estimate",
    }
    markers = next(e for e in static.entities if e.id == "markers")
    np.testing.assert_allclose(
        [[s.pose.position.x, s.pose.position.y] for s in markers.spheres],
        result.markers,
        rtol=RTOL_F64,
    )
    truth = next(e for e in static.entities if e.id == "trajectory/truth")
    np.testing.assert_allclose(
        [[p.x, p.y] for p in truth.lines[0].points],
        np.column_stack([ts["x"], ts["y"]]),
        rtol=RTOL_F64,
    )

    n_ctrl = result.final_ctrl.shape[0]
    assert [t for t, _ in messages["/tf"]] == [t for t, _ in messages["/scene"]]
    every = max(1, len(messages["/scene"]) // 5)
    for (log_time, update), (_, tf) in zip(
        messages["/scene"][::every], messages["/tf"][::every], strict=True
    ):
        entities = {e.id: e for e in update.entities}
        assert set(entities) == {"estimate/covariance", "plan/spline", "plan/control_points"}
        i = int(np.argmin(np.abs(_ns(ts["t"]) - log_time)))
        frames = {f.child_frame_id: f for f in tf.transforms}
        assert {f.parent_frame_id for f in tf.transforms} == {"world"}
        for child, sx in (("robot", ""), ("robot_estimate", "_hat")):
            tr = frames[child]
            assert tr.timestamp.seconds * 10**9 + tr.timestamp.nanos == log_time
            np.testing.assert_allclose(
                [tr.translation.x, tr.translation.y],
                [ts["x" + sx][i], ts["y" + sx][i]],
                rtol=RTOL_F64,
            )
        pts = np.array([[p.x, p.y] for p in entities["estimate/covariance"].lines[0].points])
        cov = np.array([[ts["P_xx"][i], ts["P_xy"][i]], [ts["P_xy"][i], ts["P_yy"][i]]])
        d = pts - [ts["x_hat"][i], ts["y_hat"][i]]
        np.testing.assert_allclose(
            np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d), 9.0, rtol=1e-9
        )
        row = int(np.searchsorted(plan["t"], ts["t"][i] + 1e-12, side="right") - 1)
        ctrl = np.array(
            [[plan[f"ctrl_x_{j + 1}"][row], plan[f"ctrl_y_{j + 1}"][row]] for j in range(n_ctrl)]
        )
        spheres = entities["plan/control_points"].spheres
        np.testing.assert_allclose(
            [[s.pose.position.x, s.pose.position.y] for s in spheres], ctrl, rtol=RTOL_F64
        )
        spline = np.array([[p.x, p.y] for p in entities["plan/spline"].lines[0].points])
        ref = BSpline(result.knots, ctrl, result.degree)(np.linspace(0, 1, len(spline)))
        np.testing.assert_allclose(spline, ref, rtol=1e-9, atol=1e-12)


# --- both, atomicity, edge cases -------------------------------------------------------------


def test_no_temporary_files_left(run_dir: Path) -> None:
    assert sorted(p.name for p in run_dir.iterdir()) == ["recording.mcap", "recording.rrd"]


@pytest.mark.parametrize(
    ("module", "function"),
    [("sensectl.recording.rerun", "_log_run"), ("sensectl.recording.mcap", "_write_scene")],
    ids=["rrd", "mcap"],
)
def test_failure_mid_write_leaves_no_partial_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, result: RunResult, module: str, function: str
) -> None:
    import importlib

    from sensectl.recording import write_recordings

    mod = importlib.import_module(module)
    original = getattr(mod, function)

    def half_then_fail(*args: Any, **kwargs: Any) -> None:
        original(*args, **kwargs)  # the temporary file holds real data by now
        raise OSError("disk full (simulated)")

    # A fresh folder: nothing appears.
    monkeypatch.setattr(mod, function, half_then_fail)
    with pytest.raises(OSError, match="simulated"):
        write_recordings(result, tmp_path, METADATA)
    leftovers = sorted(p.name for p in tmp_path.iterdir())
    name = "recording.rrd" if module.endswith("rerun") else "recording.mcap"
    assert name not in leftovers and not any(p.endswith(".tmp") for p in leftovers), leftovers

    # A folder holding older recordings: they survive byte for byte.
    monkeypatch.setattr(mod, function, original)
    write_recordings(result, tmp_path, METADATA)
    before = (tmp_path / name).read_bytes()
    monkeypatch.setattr(mod, function, half_then_fail)
    with pytest.raises(OSError, match="simulated"):
        write_recordings(result, tmp_path, METADATA)
    assert (tmp_path / name).read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recording.mcap", "recording.rrd"]


def test_random_planner_and_sweep_metadata(tmp_path: Path) -> None:
    """No cost series when every cost is NaN; JSON gets null, not NaN; dotted metadata keys."""
    from sensectl.recording import write_recordings

    res = synthetic_result(n_steps=120, planner="random", seed=3)
    meta = {"scenario": "sweep", "point": "p001", "actuation.scale": "0.3"}
    write_recordings(res, tmp_path, meta)
    data = _read_rrd(tmp_path / "recording.rrd")
    assert "/plots/planner/cost" not in data
    assert "/plots/info_lambda_min/predicted" not in data
    assert "/plots/info_lambda_min/consistent" in data
    (prop,) = data["/__properties/sensectl"]
    assert prop.column("actuation.scale").to_pylist() == [["0.3"]]
    blueprint = _read_rrd(tmp_path / "recording.rrd", blueprint=True)
    names = [
        v[0]
        for k, b in blueprint.items()
        if k.startswith("/view/") and k.count("/") == 2
        for batch in b
        for v in batch.column("ViewBlueprint:display_name").to_pylist()
    ]
    assert "planner cost" not in names

    _, messages, metadata = _read_mcap(tmp_path / "recording.mcap")
    assert all(m["cost"] is None for _, m in messages["/metrics"])
    assert metadata["sensectl"]["actuation.scale"] == "0.3"
    assert metadata["sensectl"]["planner"] == "random"


def test_non_finite_values_become_null(tmp_path: Path) -> None:
    from sensectl.recording.mcap import write_mcap

    res = synthetic_result(n_steps=50)
    res.timeseries["info_lambda_min"][10] = np.nan
    res.timeseries["info_lambda_max"][11] = np.inf
    write_mcap(res, tmp_path / "recording.mcap", METADATA)
    _, messages, _ = _read_mcap(tmp_path / "recording.mcap")
    metrics = [m for _, m in messages["/metrics"]]
    assert metrics[10]["info_lambda_min"] is None and metrics[11]["info_lambda_max"] is None
    assert metrics[12]["info_lambda_min"] == res.timeseries["info_lambda_min"][12]


def test_write_is_cheap(tmp_path: Path, result: RunResult) -> None:
    """Loose guard against per-step slow paths (measured: ~0.05-0.1 s for 1100 steps)."""
    from sensectl.recording import write_recordings

    write_recordings(result, tmp_path, METADATA)  # SDK start-up (first call) excluded
    start = time.perf_counter()
    write_recordings(result, tmp_path, METADATA)
    assert time.perf_counter() - start < 2.0


# --- the viewer ------------------------------------------------------------------------------


def test_view_without_display_says_what_to_do(
    run_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sensectl.recording import RecordingError, view

    monkeypatch.setattr("platform.system", lambda: "Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RecordingError, match="no display") as info:
        view(run_dir)
    assert "rerun --web-viewer" in str(info.value) and "recording.rrd" in str(info.value)


def test_view_spawns_viewer_on_the_file(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sensectl.recording.rerun as rec_rerun
    from sensectl.recording import RecordingError

    calls: list[list[str]] = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rec_rerun.subprocess, "Popen", lambda args, **_: calls.append(args))
    rec_rerun.view(run_dir)
    assert calls and Path(calls[0][0]).name.startswith("rerun")
    assert calls[0][1:] == [str(run_dir / "recording.rrd")]
    with pytest.raises(RecordingError, match="no Rerun recording"):
        rec_rerun.view(tmp_path)


# --- a real closed-loop run ------------------------------------------------------------------


def test_real_run_round_trips(tmp_path: Path) -> None:
    try:
        from sensectl.config import PathConfig, PlannerConfig, RunConfig, SimulationConfig
        from sensectl.simulate import run
    except ImportError as exc:  # the simulator is written in parallel
        pytest.skip(f"sensectl.simulate not available: {exc}")
    from sensectl.recording import write_recordings

    config = RunConfig(
        path=PathConfig(energy=3.0),
        planner=PlannerConfig(
            horizon_steps=40, quadrature_nodes=40, preplan_iterations=10, period=0.02
        ),
        simulation=SimulationConfig(dt=0.02, time_cap=10),
    )
    res = run(config, "cre", 0)
    write_recordings(res, tmp_path, {"scenario": "quick"})
    ts = res.timeseries

    data = _read_rrd(tmp_path / "recording.rrd")
    t_ns = _time_ns(data["/plots/info_lambda_min/consistent"])
    np.testing.assert_allclose(t_ns, _ns(ts["t"]), atol=ATOL_NS, rtol=0)
    lam = np.array(_column(data["/plots/info_lambda_min/consistent"], "Scalars:scalars"))[:, 0]
    np.testing.assert_allclose(lam, ts["info_lambda_min"], rtol=RTOL_F64)
    from sensectl.recording.rerun import map_frames

    frames = len(map_frames(ts["t"]))  # the map at MAP_RATE, a plan on every frame
    assert len(_column(data["/map/plan/spline"], "LineStrips2D:strips")) == frames

    summary, messages, metadata = _read_mcap(tmp_path / "recording.mcap")
    assert summary.statistics.message_start_time == int(_ns(ts["t"][0]))
    assert abs(summary.statistics.message_end_time - int(_ns(ts["t"][-1]))) <= ATOL_NS
    xy = np.array([[p.pose.position.x, p.pose.position.y] for _, p in messages["/truth/pose"]])
    np.testing.assert_allclose(xy, np.column_stack([ts["x"], ts["y"]]), rtol=RTOL_F64)
    assert metadata["sensectl"]["planner"] == "cre"
    assert metadata["sensectl"]["scenario"] == "quick"


@pytest.mark.parametrize("n_steps", [0, 1, 3], ids=lambda n: f"{n}-steps")
def test_degenerate_runs_still_record(tmp_path: Path, n_steps: int) -> None:
    """A run that diverged early: few (or no) steps, no plan row, non-finite numbers."""
    import dataclasses

    from sensectl.recording import write_recordings

    full = synthetic_result(n_steps=50)
    ts = {k: v[:n_steps].copy() for k, v in full.timeseries.items()}
    if n_steps:
        for key in ("x_hat", "P_xx", "info_lambda_min"):
            ts[key][-1] = np.nan
    plan = {k: v[:0] for k, v in full.plan.items()}
    summary = dict(full.summary, status="diverged", reason="non-finite state")
    res = dataclasses.replace(full, timeseries=ts, plan=plan, summary=summary)
    write_recordings(res, tmp_path, METADATA)

    data = _read_rrd(tmp_path / "recording.rrd")
    assert "/map/markers" in data
    assert not any("sim_time" in b.column_names for b in data["/map/plan/spline"])
    from sensectl.recording.rerun import map_frames

    poses = [b for b in data["/map/truth/pose"] if "sim_time" in b.column_names]
    assert sum(b.num_rows for b in poses) == len(map_frames(ts["t"]))  # the first, the last
    _, messages, metadata = _read_mcap(tmp_path / "recording.mcap")
    assert len(messages.get("/truth/pose", [])) == n_steps
    assert len(messages.get("/metrics", [])) == n_steps
    assert len(messages["/map"]) == 1
    assert metadata["sensectl"]["status"] == "diverged"
    if n_steps:
        last = messages["/metrics"][-1][1]
        assert last["info_lambda_min"] is None and last["cost"] is None


def test_package_import_loads_no_sdk() -> None:
    """``import sensectl.recording`` stays cheap: the SDKs load on first use only."""
    sdks = ("rerun", "mcap", "mcap_protobuf", "foxglove_schemas_protobuf")
    code = f"import sys, sensectl.recording; print([m for m in {sdks!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_last_of_equal_times() -> None:
    from sensectl.recording.rerun import last_of_equal_times

    assert last_of_equal_times(np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.2])).tolist() == [2, 3, 5]
    assert last_of_equal_times(np.array([0.0, 0.5])).tolist() == [0, 1]
    assert last_of_equal_times(np.zeros(0)).tolist() == []


def test_encoded_recordings_equal_written_ones(
    tmp_path: Path, run_dir: Path, result: RunResult
) -> None:
    """``encode_recordings`` (what a sweep's workers return) holds the same recordings as
    ``write_recordings`` writes: the same entities and rows, the same MCAP messages."""
    from sensectl.recording import encode_recordings

    files = encode_recordings(result, METADATA)
    assert sorted(files) == ["recording.mcap", "recording.rrd"]
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    encoded, written = _read_rrd(tmp_path / "recording.rrd"), _read_rrd(run_dir / "recording.rrd")
    assert sorted(encoded) == sorted(written)
    for entity in written:
        assert sum(b.num_rows for b in encoded[entity]) == sum(b.num_rows for b in written[entity])
    _, messages, metadata = _read_mcap(tmp_path / "recording.mcap")
    _, messages_w, metadata_w = _read_mcap(run_dir / "recording.mcap")
    assert sorted(metadata["sensectl"]) == sorted(metadata_w["sensectl"])
    assert {k: len(v) for k, v in messages.items()} == {k: len(v) for k, v in messages_w.items()}
    assert messages["/metrics"] == messages_w["/metrics"]  # decoded JSON rows, value for value
    assert len(messages["/truth/pose"]) == len(result.timeseries["t"])

"""Recordings of a run that estimates markers (active SLAM): the landmarks' true positions,
estimates over time and 3-sigma ellipses on the map, their error and sqrt(lambda_max) in the
plots, in ``recording.rrd``, ``recording.mcap`` and the side-by-side view; read back with the
SDKs' own readers (as ``test_recording.py``) and compared with the run's table.

The main tests draw a synthetic run (``test_recording.synthetic_result`` plus two estimated
markers, one of them far from the robot's way); one draws a real closed-loop run of a small
``scenarios/active-slam.toml``; one looks at it in Rerun's web viewer in headless Chromium.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from chromium import DevTools, needs_chromium
from cli_helpers import invoke
from test_recording import (
    ATOL_F32,
    METADATA,
    RTOL_F32,
    _assert_plot,
    _column,
    _frames,
    _names,
    _read_mcap,
    _read_rrd,
    _rerun_cli_check,
    synthetic_result,
)

from sensectl import results
from sensectl.recording import (
    ELLIPSE_POINTS,
    ELLIPSE_SIGMA,
    LANDMARK_COLORS,
    landmarks,
    write_recordings,
)
from sensectl.runresult import RunResult, timeseries_columns

ROOT = Path(__file__).resolve().parents[2]
#: The synthetic run's estimated markers (0-based), of its four.
ESTIMATED = (2, 3)
#: Their true positions [m]: m4 far above the robot's way (the map's bounds must reach it).
TRUTH = np.array([[3.2, 1.7], [-2.0, 6.0]])
#: The entities of a run without landmarks (test_recording's list) and those landmarks add.
BASE_ENTITIES = {
    "/map/markers", "/map/paths", "/map/truth", "/map/estimate", "/map/plan",
    "/plots/info_lambda_min/estimate", "/plots/info_lambda_min/predicted",
    "/plots/info_lambda_max/estimate", "/plots/info_lambda_max/predicted",
    "/plots/error/estimate", "/plots/energy/spent", "/plots/planner/cost",
}
LANDMARK_ENTITIES = {"/map/landmarks/truth", "/map/landmarks/estimate",
                     "/plots/landmarks/error", "/plots/landmarks/sigma"}


def slam_result(n_steps: int = 600, seed: int = 0, planner: str = "cre") -> RunResult:
    """``synthetic_result`` with four markers, the last two estimated: each estimate starts at
    the nominal position (the prior mean) and converges to the truth with noise; each
    covariance starts at the prior (1 m^2 I) and shrinks into a tilted ellipse (P_xy != 0)."""
    base = synthetic_result(n_steps=n_steps, n_markers=4, seed=seed, planner=planner)
    rng = np.random.default_rng(seed + 100)
    ts = dict(base.timeseries)
    t = ts["t"]
    decay = np.exp(-t / 2.0)
    for j, i in enumerate(ESTIMATED):
        number = i + 1
        truth, nominal = TRUTH[j], base.markers[i]
        est = truth + decay[:, None] * (nominal - truth) + rng.normal(0.0, 0.01, (len(t), 2))
        var = 0.02 + 0.98 * decay  # from the prior's 1 m^2
        ts[f"marker_{number}_x"] = np.full(len(t), truth[0])
        ts[f"marker_{number}_y"] = np.full(len(t), truth[1])
        ts[f"marker_{number}_x_hat"] = est[:, 0]
        ts[f"marker_{number}_y_hat"] = est[:, 1]
        ts[f"marker_{number}_P_xx"] = var * (1.0 + 0.5 * j * (1 - decay))
        ts[f"marker_{number}_P_xy"] = (0.3 - 0.5 * j) * var * (1 - decay)
        ts[f"marker_{number}_P_yy"] = var * (0.4 + 0.6 * decay)
    assert tuple(ts) == timeseries_columns(4, ESTIMATED)
    return dataclasses.replace(base, timeseries=ts)


@pytest.fixture(scope="module")
def result() -> RunResult:
    return slam_result()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory, result: RunResult) -> Path:
    path = tmp_path_factory.mktemp("slam-run")
    write_recordings(result, path, METADATA)
    return path


def _p(ts: dict[str, np.ndarray], number: int, step: int) -> np.ndarray:
    """The 2x2 covariance of marker ``number`` at ``step``."""
    a, b, c = (ts[f"marker_{number}_P_{e}"][step] for e in ("xx", "xy", "yy"))
    return np.array([[a, b], [b, c]])


def _assert_ellipse(vertices: Any, centre: np.ndarray, cov: np.ndarray, rtol: float) -> None:
    """``vertices`` draw the closed ``ELLIPSE_SIGMA`` ellipse of ``cov`` around ``centre``: on its
    level set, and with semi-axes ``3 sqrt(eig(cov))``, read back from the vertices themselves
    (evenly spaced on the unit circle, then mapped by a square root L of cov: their second
    moment is ``9/2 cov``, and the farthest vertex lies within cos(pi / ELLIPSE_POINTS) of the
    major semi-axis)."""
    pts = np.asarray(vertices, dtype=np.float64)
    assert pts.shape == (ELLIPSE_POINTS + 1, 2)
    np.testing.assert_allclose(pts[0], pts[-1], atol=ATOL_F32)  # closed
    d = pts[:-1] - centre
    m2 = np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(m2, ELLIPSE_SIGMA**2, rtol=rtol)
    axes = ELLIPSE_SIGMA * np.sqrt(np.linalg.eigvalsh(cov))  # (minor, major)
    from_vertices = np.sqrt(2.0 * np.linalg.eigvalsh(d.T @ d / len(d)))
    np.testing.assert_allclose(from_vertices, axes, rtol=rtol)
    farthest = float(np.linalg.norm(d, axis=1).max())
    assert axes[1] * math.cos(math.pi / ELLIPSE_POINTS) * (1 - rtol) <= farthest
    assert farthest <= axes[1] * (1 + rtol)


# --- Rerun -----------------------------------------------------------------------------------


def _static(batches: list[Any], column: str) -> list[Any]:
    """The static values of ``column`` of an entity (its one static row)."""
    rows = [b.column(column).to_pylist()[0] for b in batches
            if column in b.column_names and "sim_time" not in b.column_names]
    assert len(rows) == 1, (column, len(rows))
    return list(rows[0])


def _rgba(rgb: tuple[int, ...], alpha: int = 255) -> int:
    r, g, b = rgb[:3]
    return (r << 24) | (g << 16) | (b << 8) | alpha


def test_rrd_draws_the_landmarks_truth_estimates_and_ellipses(
    run_dir: Path, result: RunResult
) -> None:
    from sensectl.recording.rerun import BLOCK_ROWS, LANDMARK_CROSS, map_frames

    data = _read_rrd(run_dir / "recording.rrd")
    drawn = {k for k in data if k.startswith(("/map", "/plots"))}
    assert drawn == BASE_ENTITIES | LANDMARK_ENTITIES
    ts = result.timeseries
    frames = map_frames(ts["t"])
    per_frame = -(-len(frames) // BLOCK_ROWS) + 1
    assert len(data["/map/landmarks/estimate"]) == per_frame  # few chunks, as every map part
    assert len(data["/map/landmarks/truth"]) == 1

    # The known markers only (an estimated one's nominal position is its prior mean).
    np.testing.assert_allclose(_static(data["/map/markers"], "Points2D:positions"),
                               result.markers[:2], rtol=RTOL_F32)
    assert _static(data["/map/markers"], "Points2D:labels") == ["m1", "m2"]

    # The truth: static, a labelled dot and a cross at each true position, in its colour.
    truth = data["/map/landmarks/truth"]
    np.testing.assert_allclose(_static(truth, "Points2D:positions"), TRUTH, rtol=RTOL_F32)
    assert _static(truth, "Points2D:labels") == ["m3 (true)", "m4 (true)"]
    crosses = np.array(_static(truth, "LineStrips2D:strips"))  # (2k strips, 2 vertices, 2)
    assert crosses.shape == (4, 2, 2)
    np.testing.assert_allclose(crosses.mean(axis=1), np.repeat(TRUTH, 2, axis=0), atol=ATOL_F32)
    np.testing.assert_allclose(np.abs(crosses - crosses.mean(axis=1, keepdims=True)),
                               LANDMARK_CROSS, rtol=RTOL_F32)
    colors = [_rgba(c) for c in LANDMARK_COLORS[:2]]
    assert _static(truth, "Points2D:colors") == colors
    assert _static(truth, "LineStrips2D:colors") == [colors[0]] * 2 + [colors[1]] * 2
    assert _rgba(LANDMARK_COLORS[0]) not in _static(data["/map/markers"], "Points2D:colors")
    est_style = data["/map/landmarks/estimate"]
    assert _static(est_style, "Points2D:colors") == colors
    assert _static(est_style, "Points2D:labels") == ["m3 estimate", "m4 estimate"]
    assert len(_static(est_style, "LineStrips2D:colors")) == 4  # k trails, k ellipses

    # Per map frame, on both timelines: the estimates, each one's trail, each one's ellipse.
    entity = data["/map/landmarks/estimate"]
    assert _column(entity, "step") == frames.tolist()
    est = np.stack([np.column_stack([ts[f"marker_{i}_x_hat"], ts[f"marker_{i}_y_hat"]])
                    for i in (3, 4)], axis=1)  # (n, k, 2)
    positions = np.array(_column(entity, "Points2D:positions"))
    np.testing.assert_allclose(positions, est[frames], rtol=RTOL_F32, atol=ATOL_F32)
    strips = _column(entity, "LineStrips2D:strips")
    assert {len(row) for row in strips} == {4}
    for k in (0, 1, len(frames) // 4, len(frames) // 2, len(frames) - 1):  # chosen times
        step = frames[k]
        for j, number in enumerate((3, 4)):
            trail = np.array(strips[k][j])
            np.testing.assert_allclose(trail[0], est[0, j], rtol=RTOL_F32, atol=ATOL_F32)
            np.testing.assert_allclose(trail[-1], est[step, j], rtol=RTOL_F32, atol=ATOL_F32)
            assert len(trail) <= 26
            _assert_ellipse(strips[k][2 + j], est[step, j], _p(ts, number, step), rtol=2e-4)


def test_rrd_plots_each_landmarks_error_and_sqrt_lambda_max(
    run_dir: Path, result: RunResult
) -> None:
    data = _read_rrd(run_dir / "recording.rrd")
    ts = result.timeseries
    err = np.column_stack([np.hypot(ts[f"marker_{i}_x_hat"] - ts[f"marker_{i}_x"],
                                    ts[f"marker_{i}_y_hat"] - ts[f"marker_{i}_y"])
                           for i in (3, 4)])
    sigma = np.column_stack([
        np.sqrt([np.linalg.eigvalsh(_p(ts, i, s))[-1] for s in range(len(ts["t"]))])
        for i in (3, 4)])
    # Every drawn value is the table's (up to the eigenvalue's rounding), the first and the last
    # step drawn, the rows left out within the plot's tolerance.
    _assert_plot(data["/plots/landmarks/error"], ts["t"], err)
    drawn = np.array(_column(data["/plots/landmarks/sigma"], "Scalars:scalars"))
    steps = np.array(_column(data["/plots/landmarks/sigma"], "step"))
    np.testing.assert_allclose(drawn, sigma[steps], rtol=1e-12)
    assert steps[0] == 0 and steps[-1] == len(ts["t"]) - 1
    assert len(steps) < len(ts["t"]) // 5  # smooth: few rows draw it
    assert _names(data["/plots/landmarks/error"]) == ["m3 |l̂ − l|", "m4 |l̂ − l|"]
    assert _names(data["/plots/landmarks/sigma"]) == ["m3 √λ_max(P)", "m4 √λ_max(P)"]
    # The error starts at |nominal - truth| and the uncertainty at the prior's 1 m.
    np.testing.assert_allclose(sigma[0], 1.0, rtol=1e-12)


def test_rrd_blueprint_has_the_landmarks_plot_and_bounds_that_reach_them(
    run_dir: Path, result: RunResult
) -> None:
    import pandas as pd

    from sensectl.recording.rerun import _map_bounds, folder_blueprint
    from sensectl.recording.rerun import blueprint as blueprint_of

    blueprint = _read_rrd(run_dir / "recording.rrd", blueprint=True)
    origins = [v[0] for k, b in blueprint.items() if k.startswith("/view/") and k.count("/") == 2
               for batch in b if "ViewBlueprint:space_origin" in batch.column_names
               for v in batch.column("ViewBlueprint:space_origin").to_pylist()]
    assert "plots/landmarks" in origins  # the embedded blueprint
    assert "plots/landmarks" in _view_origins(blueprint_of(result))
    (x0, x1), (y0, y1) = _map_bounds(result)
    ts = result.timeseries
    # m4 sits 6 m up, far above the robot's way: the (mirrored, y -> -y) bounds reach it.
    assert max(ts["y"].max(), ts["y_hat"].max()) < 3.0
    for x, y in TRUTH:
        assert x0 < x < x1 and y0 < -y < y1
    without = dataclasses.replace(result, timeseries={
        k: v for k, v in ts.items() if not k.startswith("marker_")})
    assert _map_bounds(without)[1][0] > -6.0  # without the landmark it would not
    # A run folder served to a browser: its layout finds the landmarks in timeseries.parquet.
    folder = run_dir.parent / "served"
    folder.mkdir(exist_ok=True)
    pd.DataFrame(ts).to_parquet(folder / results.TIMESERIES)
    assert "plots/landmarks" in _view_origins(folder_blueprint(folder))
    pd.DataFrame(without.timeseries).to_parquet(folder / results.TIMESERIES)
    assert "plots/landmarks" not in _view_origins(folder_blueprint(folder))


def _view_origins(blueprint: Any) -> list[str]:
    """The origins of every view of a blueprint (its containers walked)."""
    out: list[str] = []
    stack = [blueprint.root_container]
    while stack:
        item = stack.pop()
        if hasattr(item, "origin"):  # a view (its contents are entity-path expressions)
            out.append(str(item.origin))
        else:
            stack.extend(item.contents)
    return out


def test_rerun_cli_verifies_the_landmarks_rrd(run_dir: Path) -> None:
    proc = _rerun_cli_check("rrd", "verify", run_dir / "recording.rrd")
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_run_without_landmarks_draws_none() -> None:
    """Stripped of its landmarks' columns the run draws exactly test_recording's entities, every
    marker known, and no landmark plot in the layout."""
    import tempfile

    from sensectl.recording.rerun import blueprint, write_rrd

    res = slam_result(n_steps=120)
    plain = dataclasses.replace(res, timeseries={
        k: v for k, v in res.timeseries.items() if not k.startswith("marker_")})
    assert len(landmarks(plain.timeseries)) == 0
    with tempfile.TemporaryDirectory() as tmp:
        write_rrd(plain, Path(tmp) / "r.rrd", METADATA)
        data = _read_rrd(Path(tmp) / "r.rrd")
    assert {k for k in data if k.startswith(("/map", "/plots"))} == BASE_ENTITIES
    assert _static(data["/map/markers"], "Points2D:labels") == ["m1", "m2", "m3", "m4"]
    assert "plots/landmarks" not in _view_origins(blueprint(plain))


# --- MCAP ------------------------------------------------------------------------------------


def test_mcap_draws_the_landmarks_in_the_existing_topics(run_dir: Path, result: RunResult) -> None:
    from sensectl.recording.mcap import SCENE_RATE, TOPICS

    summary, messages, _ = _read_mcap(run_dir / "recording.mcap")
    ts = result.timeseries
    n = len(ts["t"])
    frames = _frames(ts["t"], SCENE_RATE)
    assert {c.topic for c in summary.channels.values()} == set(TOPICS)  # no new topic
    assert {t: len(m) for t, m in messages.items()} == {
        "/truth/pose": len(frames), "/estimate/pose": len(frames), "/metrics": n,
        "/planner": len(frames), "/map": 1, "/scene": len(frames), "/tf": len(frames)}

    # /map: the known markers, and a labelled cross at each landmark's true position.
    ((_, static),) = messages["/map"]
    entities = {e.id: e for e in static.entities}
    assert set(entities) == {"markers", "landmarks/truth", "path/initial", "path/preplanned",
                             "path/final", "trajectory/truth", "trajectory/estimate"}
    assert [t.text for t in entities["markers"].texts] == ["m1", "m2"]
    np.testing.assert_array_equal(
        [[s.pose.position.x, s.pose.position.y] for s in entities["markers"].spheres],
        result.markers[:2])
    truth = entities["landmarks/truth"]
    assert [t.text for t in truth.texts] == ["m3 (true)", "m4 (true)"]
    assert len(truth.lines) == 2
    for line, (x, y), rgb in zip(truth.lines, TRUTH, LANDMARK_COLORS, strict=False):
        pts = np.array([[p.x, p.y] for p in line.points])
        assert line.type == line.LINE_LIST and pts.shape == (4, 2)  # two segments
        np.testing.assert_allclose(pts.mean(axis=0), [x, y], rtol=1e-12)
        assert (line.color.r, line.color.g, line.color.b) == pytest.approx(
            [c / 255 for c in rgb], abs=1e-6)

    # /scene: each frame, the estimates (the table's, bit for bit) and their ellipses.
    for k, (log_time, update) in enumerate(messages["/scene"]):
        scene = {e.id: e for e in update.entities}
        assert set(scene) == {"estimate/covariance", "plan/spline", "plan/control_points",
                              "landmarks/estimate", "landmarks/covariance"}
        step = frames[k]
        assert log_time == round(ts["t"][step] * 1e9)
        spheres = scene["landmarks/estimate"].spheres
        np.testing.assert_array_equal(
            [[s.pose.position.x, s.pose.position.y] for s in spheres],
            [[ts[f"marker_{i}_x_hat"][step], ts[f"marker_{i}_y_hat"][step]] for i in (3, 4)])
        lines = scene["landmarks/covariance"].lines
        assert len(lines) == 2
        if k in (0, len(frames) // 3, len(frames) - 1):  # chosen times: the ellipses' axes
            for line, number in zip(lines, (3, 4), strict=True):
                pts = np.array([[p.x, p.y] for p in line.points])
                np.testing.assert_array_equal(pts.astype(np.float32), pts)  # drawn: float32
                centre = np.array([ts[f"marker_{number}_x_hat"][step],
                                   ts[f"marker_{number}_y_hat"][step]])
                _assert_ellipse(pts, centre, _p(ts, number, step), rtol=2e-4)

    # /metrics: every step, each landmark's error and sqrt(lambda_max) beside the pose's.
    metrics = [m for _, m in messages["/metrics"]]
    fields = [f.name for f in metrics[0].DESCRIPTOR.fields]
    assert fields[-4:] == ["marker_3_err", "marker_3_sigma_max", "marker_4_err",
                           "marker_4_sigma_max"]
    for number in (3, 4):
        err = np.hypot(ts[f"marker_{number}_x_hat"] - ts[f"marker_{number}_x"],
                       ts[f"marker_{number}_y_hat"] - ts[f"marker_{number}_y"])
        np.testing.assert_array_equal([getattr(m, f"marker_{number}_err") for m in metrics], err)
        sigma = np.sqrt([np.linalg.eigvalsh(_p(ts, number, s))[-1] for s in range(n)])
        np.testing.assert_allclose([getattr(m, f"marker_{number}_sigma_max") for m in metrics],
                                   sigma, rtol=1e-12)


def test_rerun_cli_checks_the_landmarks_mcap(run_dir: Path) -> None:
    from sensectl.recording.mcap import TOPICS

    proc = _rerun_cli_check("mcap", "check", run_dir / "recording.mcap")
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [line.split() for line in proc.stdout.splitlines()]  # status, id, chunks, topic, issues
    status = {r[3]: r[0] for r in rows if len(r) == 5 and r[3].startswith("/")}
    assert status == dict.fromkeys(TOPICS, "ok"), proc.stdout


def test_degenerate_landmark_runs_still_record(tmp_path: Path) -> None:
    """No step at all, or a landmark's covariance gone NaN: both files are still written."""
    full = slam_result(n_steps=40)
    for n_steps in (0, 2):
        ts = {k: v[:n_steps].copy() for k, v in full.timeseries.items()}
        if n_steps:
            ts["marker_3_P_xx"][-1] = np.nan
        plan = {k: v[:0] for k, v in full.plan.items()}
        res = dataclasses.replace(full, timeseries=ts, plan=plan)
        out = tmp_path / f"n{n_steps}"
        write_recordings(res, out, METADATA)
        data = _read_rrd(out / "recording.rrd")
        assert "/map/landmarks/truth" in data
        _, messages, _ = _read_mcap(out / "recording.mcap")
        assert len(messages.get("/metrics", [])) == n_steps


# --- a real closed-loop run ------------------------------------------------------------------


def small_slam_scenario(folder: Path, planners: list[str]) -> Path:
    """``scenarios/active-slam.toml``, small: 0.05 s steps, short horizons, law pre-planning
    (as ``test_active_slam.py``), the whole state's information, no grid; the numbers are not
    the study's."""
    data = tomllib.loads((ROOT / "scenarios" / "active-slam.toml").read_text())
    data.pop("sweep", None)
    data["planners"] = planners
    data["planner"].update(horizon_steps=40, quadrature_nodes=60, preplan="law",
                           preplan_iterations=50, period=0.05, objective="full")
    data["simulation"].update(dt=0.05, record="all")
    path = folder / "small-slam.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def test_a_real_active_slam_run_draws_its_landmarks(tmp_path: Path) -> None:
    from sensectl import simulate
    from sensectl.recording.mcap import SCENE_RATE
    from sensectl.recording.rerun import map_frames
    from sensectl.scenario import load_scenario

    config = load_scenario(small_slam_scenario(tmp_path, ["cre"])).to_config()
    res = simulate.run(config, "cre", 0)
    assert res.summary["status"] == "ok", res.summary["reason"]
    ts = res.timeseries
    marks = landmarks(ts)
    assert marks.numbers == [3, 4, 5]
    write_recordings(res, tmp_path, {"scenario": "small-slam"})

    data = _read_rrd(tmp_path / "recording.rrd")
    assert LANDMARK_ENTITIES <= set(data)
    assert _static(data["/map/markers"], "Points2D:labels") == ["m1", "m2"]
    frames = map_frames(ts["t"])
    strips = _column(data["/map/landmarks/estimate"], "LineStrips2D:strips")
    assert len(strips) == len(frames)
    for k in (0, len(frames) // 2, len(frames) - 1):
        step = frames[k]
        for j, number in enumerate(marks.numbers):
            centre = marks.estimate[step, j]
            _assert_ellipse(strips[k][3 + j], centre, _p(ts, number, step), rtol=1e-3)
    # The prior's 3 m ellipse at t0 shrinks as the robot measures the landmark.
    first = np.sqrt(np.linalg.eigvalsh(_p(ts, 3, 0)))
    np.testing.assert_allclose(first, 1.0, rtol=1e-12)
    assert marks.sigma_max()[-1].max() < 0.5

    summary, messages, _ = _read_mcap(tmp_path / "recording.mcap")
    scene = _frames(ts["t"], SCENE_RATE)
    assert len(messages["/scene"]) == len(scene)
    _, last = messages["/scene"][-1]
    ids = {e.id: e for e in last.entities}
    assert len(ids["landmarks/estimate"].spheres) == len(ids["landmarks/covariance"].lines) == 3
    metrics = messages["/metrics"][-1][1]
    assert metrics.marker_5_sigma_max == pytest.approx(marks.sigma_max()[-1, 2], rel=1e-12)


# --- the side-by-side view -------------------------------------------------------------------


@pytest.fixture(scope="module")
def slam_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("slam-sweep")
    out = base / "out"
    done = invoke("sweep", small_slam_scenario(base, ["cre", "random"]), "--seeds", "1",
                  "--jobs", "1", "--quiet", "--out", out)
    assert done.exit_code == 0, done.output
    return out


def test_the_side_by_side_view_draws_the_truth_and_each_planners_final_landmarks(
    slam_sweep: Path,
) -> None:
    import pandas as pd
    from rerun.chunk import RrdReader

    from sensectl.recording.combined import combined_recording

    combined = combined_recording(slam_sweep, 0)
    by_entity: dict[str, list[Any]] = {}
    for chunk in RrdReader(combined.path).stream():
        by_entity.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    tables = {p: pd.read_parquet(results.run_dir(slam_sweep, p, 0) / results.TIMESERIES)
              for p in ("cre", "random")}
    truth = np.array([[tables["cre"][f"marker_{i}_{a}"].iloc[0] for a in "xy"] for i in (3, 4, 5)])
    for table in tables.values():  # the seed's map: the same truth for every planner
        np.testing.assert_array_equal(
            [[table[f"marker_{i}_{a}"].iloc[-1] for a in "xy"] for i in (3, 4, 5)], truth)
    assert _static(by_entity["/map/markers"], "Points2D:labels") == ["m1", "m2"]
    shown = by_entity["/map/landmarks/truth"]
    np.testing.assert_allclose(_static(shown, "Points2D:positions"), truth, rtol=RTOL_F32)
    assert _static(shown, "Points2D:labels") == ["m3 (true)", "m4 (true)", "m5 (true)"]
    assert len(_static(shown, "LineStrips2D:strips")) == 6  # a cross each
    (doc,) = by_entity["/runs"]
    text = doc.column("TextDocument:text").to_pylist()[0][0]
    assert "landmark error, RMS [m]" in text
    cre = results.read_run_summary(results.run_dir(slam_sweep, "cre", 0) / results.RUN_SUMMARY)
    assert f" {float(cre['landmark_err_rms']):.3g} |" in text
    for planner, table in tables.items():
        final = np.array([[table[f"marker_{i}_{a}_hat"].iloc[-1] for a in "xy"]
                          for i in (3, 4, 5)])
        estimate = by_entity[f"/map/{planner}/landmarks/estimate"]
        np.testing.assert_allclose(_static(estimate, "Points2D:positions"), final,
                                   rtol=RTOL_F32, atol=ATOL_F32)
        ellipses = _static(by_entity[f"/map/{planner}/landmarks/covariance"],
                           "LineStrips2D:strips")
        assert len(ellipses) == 3
        last = len(table) - 1
        ts = {k: table[k].to_numpy() for k in table.columns}
        for j, number in enumerate((3, 4, 5)):
            _assert_ellipse(ellipses[j], final[j], _p(ts, number, last), rtol=1e-3)


# --- as a user sees it -----------------------------------------------------------------------

#: Pixels of each landmark's colour the web viewer must draw (crosses, trails, ellipses, plot
#: lines and legend: thousands).
MIN_PIXELS = 150
#: How far a drawn pixel may be from a landmark's colour, per channel (anti-aliasing).
COLOR_TOLERANCE = 24
#: Seconds the web viewer may take to start and draw.
VIEWER_TIMEOUT_S = 90


@needs_chromium
def test_the_web_viewer_draws_every_landmark_in_its_colour(
    run_dir: Path, result: RunResult, tmp_path: Path
) -> None:
    """Rerun's web viewer, in headless Chromium, draws each landmark in its colour (its cross,
    trail and ellipse on the map, its curves and legend in the plot); the screenshot is kept
    in the test's folder (``landmarks.png``)."""
    from PIL import Image

    from sensectl.recording.combined import served
    from sensectl.recording.rerun import blueprint

    def near(png: Path, rgb: tuple[int, int, int]) -> int:
        pixels = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)
        close = np.abs(pixels - np.asarray(rgb, dtype=np.int16)) <= COLOR_TOLERANCE
        return int(close.all(axis=-1).sum())

    with served(run_dir / "recording.rrd", layout=blueprint(result), web_port=0,
                grpc_port=0) as viewer, DevTools(height=1200) as browser:
        browser.navigate(viewer.url)
        started = browser.wait_for(
            lambda _: any("App started" in line for line in browser.console()), VIEWER_TIMEOUT_S)
        assert started, browser.console()[-5:]
        deadline = time.monotonic() + VIEWER_TIMEOUT_S
        while True:
            shot = browser.screenshot(tmp_path / "landmarks.png")
            counts = [near(shot, rgb) for rgb in LANDMARK_COLORS[:2]]
            if min(counts) >= MIN_PIXELS or time.monotonic() > deadline:
                break
            browser.wait_for(lambda _: False, 1.0)
    print(f"screenshot: {shot}", file=sys.stderr)
    assert min(counts) >= MIN_PIXELS, counts


def test_a_metrics_row_of_more_than_fifteen_fields_reads_back() -> None:
    """``/metrics`` of an OG run with landmarks has more than 15 fields: keys of field 16 and
    beyond take two bytes on the wire, and every row still parses back to its values."""
    from sensectl.recording.mcap import _rows_bytes, flat_message

    fields = (*((f"f{i}", "f") for i in range(20)), ("k", "i"))
    message = flat_message("Wide", fields)
    columns = {f"f{i}": np.arange(3, dtype=float) * i + 0.5 for i in range(20)}
    columns["k"] = np.array([1, 2, 3], dtype=np.int32)
    for row, blob in enumerate(_rows_bytes(columns)):
        parsed = message.FromString(blob)
        for i in range(20):
            assert getattr(parsed, f"f{i}") == columns[f"f{i}"][row]
        assert parsed.k == row + 1

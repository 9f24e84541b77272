"""Recordings round-trip: write ``recording.rrd`` / ``recording.mcap``, read them back with the
SDKs' own readers (``rerun.chunk.RrdReader``, ``rerun rrd verify``, ``mcap.reader.make_reader``
with the protobuf decoder) and compare with the run's arrays.

The main tests draw a synthetic :class:`RunResult` made here (a noisy unicycle along a B-spline,
every column consistent), so they never wait for the simulator; one more test draws a real
closed-loop run when ``sensectl.simulate.run`` exists.
"""

from __future__ import annotations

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
    plan: dict[str, np.ndarray] = {"t": t_plan}
    plan.update({f"ctrl_x_{j + 1}": ctrl[:, j, 0] for j in range(n_ctrl)})
    plan.update({f"ctrl_y_{j + 1}": ctrl[:, j, 1] for j in range(n_ctrl)})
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


def _names(batches: list[Any]) -> list[str]:
    """The legend names of a plot entity (its static SeriesLines)."""
    (style,) = [b for b in batches if "SeriesLines:names" in b.column_names]
    (names,) = style.column("SeriesLines:names").to_pylist()
    return list(names)


def _assert_plot(
    batches: list[Any], t: np.ndarray, table: np.ndarray, drawn: np.ndarray | None = None
) -> np.ndarray:
    """A plot entity draws ``table`` (shape (rows,) or (rows, k): a series per column, at the
    times ``t``) at some of its rows: the first and the last, every value the table's bit for
    bit, and the straight lines between them within ``PLOT_TOLERANCE`` of each series' range of
    every row left out. ``drawn`` (rows, k): where each series is drawn (default: everywhere).

    Returns the drawn rows (steps, increasing)."""
    from sensectl.recording.simplify import PLOT_TOLERANCE

    table = np.asarray(table, dtype=np.float64).reshape(len(t), -1)
    mask = np.ones(table.shape, dtype=bool) if drawn is None else drawn
    steps = np.array(_column(batches, "step"), dtype=np.int64)
    values = _column(batches, "Scalars:scalars")
    index = np.searchsorted(_ns(t), _time_ns(batches))  # the table rows drawn
    assert np.array_equal(_ns(t[index]), _time_ns(batches)) and np.all(np.diff(steps) > 0)
    assert index[0] == 0 and index[-1] == len(t) - 1
    assert [len(v) for v in values] == mask[index].sum(axis=1).tolist()
    np.testing.assert_array_equal(np.concatenate(values), table[index][mask[index]])
    finite = np.isfinite(table).all(axis=1)  # drawn with both neighbours: no line to check
    for j in range(table.shape[1]):
        line = np.interp(t, t[index], table[index, j])
        span = float(np.ptp(table[finite, j])) if finite.any() else 0.0
        error = np.abs(line - table[:, j])[finite & np.isfinite(line)]
        assert np.all(error <= PLOT_TOLERANCE * span * (1 + 1e-9) + 1e-12)
    return steps


def test_rrd_entities_timelines_and_values(run_dir: Path, result: RunResult) -> None:
    from rerun.chunk import RrdReader

    from sensectl.recording import recording_id, recording_metadata

    path = run_dir / "recording.rrd"
    (entry,) = RrdReader(path).recordings()
    assert entry.application_id == "sensectl"
    assert entry.recording_id == recording_id(recording_metadata(result, METADATA))

    data = _read_rrd(path)
    drawn_entities = {
        "/map/markers",
        "/map/paths",
        "/map/truth",
        "/map/estimate",
        "/map/plan",
        "/plots/info_lambda_min/estimate",
        "/plots/info_lambda_min/predicted",
        "/plots/info_lambda_max/estimate",
        "/plots/info_lambda_max/predicted",
        "/plots/error/estimate",
        "/plots/energy/spent",
        "/plots/planner/cost",
    }
    assert {k for k in data if k.startswith(("/map", "/plots"))} == drawn_entities
    assert {"/metadata", "/__properties/sensectl"} <= set(data)

    from sensectl.recording.rerun import BLOCK_ROWS, MAP_RATE, map_frames

    ts, plan = result.timeseries, result.plan
    n, rows = len(ts["t"]), len(plan["t"])
    frames = map_frames(ts["t"])
    # Few chunks (each costs ~3 kB): a plot is one chunk of rows and one of style; a map part
    # one per BLOCK_ROWS frames and one static (its mirror and style); the static parts one.
    chunks = {k: len(v) for k, v in data.items() if k in drawn_entities}
    per_frame = -(-len(frames) // BLOCK_ROWS) + 1
    assert chunks == {k: 2 if k.startswith("/plots") else 1 if k in {"/map/markers", "/map/paths"}
                      else per_frame for k in drawn_entities}  # fmt: skip

    # The plots: each value the table's, bit for bit, at the rows drawn (the first, the last,
    # and those simplify() keeps); the span is the run's duration.
    t_ns = _time_ns(data["/plots/error/estimate"])
    assert t_ns[0] == 0
    assert abs(int(t_ns[-1]) - int(_ns(ts["t"][-1]))) <= ATOL_NS
    lam = np.column_stack([ts["info_lambda_min"], ts["filter_info_lambda_min"]])
    _assert_plot(data["/plots/info_lambda_min/estimate"], ts["t"], lam)  # the filter differs
    lam = np.column_stack([ts["info_lambda_max"], ts["filter_info_lambda_max"]])
    _assert_plot(data["/plots/info_lambda_max/estimate"], ts["t"], lam)
    wrapped = (ts["theta_hat"] - ts["theta"] + np.pi) % (2 * np.pi) - np.pi
    errors = np.column_stack([ts["x_hat"] - ts["x"], ts["y_hat"] - ts["y"], wrapped])
    drawn = _assert_plot(data["/plots/error/estimate"], ts["t"], errors)
    assert len(drawn) > n // 2  # noisy: most steps drawn
    assert np.all(np.abs(errors[drawn, 2]) <= np.pi)
    energy = np.column_stack([ts["energy"], np.full(n, result.energy_budget)])
    drawn = _assert_plot(data["/plots/energy/spent"], ts["t"], energy)
    assert len(drawn) < n // 10  # smooth: a few rows draw it
    assert _names(data["/plots/energy/spent"]) == ["energy spent", "budget Ē"]
    assert _names(data["/plots/error/estimate"]) == ["x̂ − x [m]", "ŷ − y [m]", "θ̂ − θ [rad]"]

    # The map at MAP_RATE: frames are every k-th step from 0, and the last, on both timelines.
    every = max(1, round(1.0 / (MAP_RATE * float(np.median(np.diff(ts["t"]))))))
    assert frames.tolist() == sorted({*range(0, n, every), n - 1}) and len(frames) < n
    for part in ("/map/truth", "/map/estimate", "/map/plan"):
        assert _column(data[part], "step") == frames.tolist()
        np.testing.assert_allclose(_time_ns(data[part]), _ns(ts["t"][frames]), atol=ATOL_NS)
    for part, sx in (("/map/truth", ""), ("/map/estimate", "_hat")):
        xy = np.column_stack([ts["x" + sx], ts["y" + sx]])
        origins = np.array(_column(data[part], "Arrows2D:origins"))[:, 0, :]
        np.testing.assert_allclose(origins, xy[frames], rtol=RTOL_F32, atol=ATOL_F32)
        # Every trail (a part's first strip) ends at the current position, starts at the first.
        trails = _column(data[part], "LineStrips2D:strips")
        assert len(trails) == len(frames)
        assert {len(row) for row in trails} == {1 if part == "/map/truth" else 2}
        for k in (0, 1, len(frames) // 2, len(frames) - 1):
            strip = np.array(trails[k][0])
            np.testing.assert_allclose(strip[-1], xy[frames[k]], rtol=RTOL_F32, atol=ATOL_F32)
            np.testing.assert_allclose(strip[0], xy[0], rtol=RTOL_F32, atol=ATOL_F32)
            assert len(strip) <= 101

    # Ellipses (the estimate's second strip): closed, on the 3-sigma level set of P's position
    # block.
    from sensectl.recording import ELLIPSE_POINTS, SPLINE_SAMPLES

    ellipses = _column(data["/map/estimate"], "LineStrips2D:strips")
    for k in (0, len(frames) // 3, len(frames) - 1):
        i = frames[k]
        pts = np.array(ellipses[k][1], dtype=np.float64)
        assert len(pts) == ELLIPSE_POINTS + 1
        np.testing.assert_allclose(pts[0], pts[-1], atol=ATOL_F32)
        cov = np.array([[ts["P_xx"][i], ts["P_xy"][i]], [ts["P_xy"][i], ts["P_yy"][i]]])
        d = pts - [ts["x_hat"][i], ts["y_hat"][i]]
        m2 = np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d)
        np.testing.assert_allclose(m2, 9.0, rtol=1e-4)  # float32 vertices

    # Plan: per map frame, the latest plan row at or before it (at t0 the last pre-planning
    # row: the pre-planned path): its B-spline, its control polygon, its control points.
    shown = np.searchsorted(plan["t"], ts["t"][frames] + 1e-12, side="right") - 1
    assert shown[0] == int(np.sum(plan["t"] == 0.0)) - 1 and len(shown) < rows
    strips = _column(data["/map/plan"], "LineStrips2D:strips")
    ctrl_pts = _column(data["/map/plan"], "Points2D:positions")
    assert len(strips) == len(ctrl_pts) == len(shown)
    n_ctrl = result.final_ctrl.shape[0]
    for k in (0, len(shown) // 2, len(shown) - 1):
        r = shown[k]
        ctrl = np.array(
            [[plan[f"ctrl_x_{j + 1}"][r], plan[f"ctrl_y_{j + 1}"][r]] for j in range(n_ctrl)]
        )
        spline, polygon = (np.array(strip) for strip in strips[k])
        assert len(spline) == SPLINE_SAMPLES
        ref = BSpline(result.knots, ctrl, result.degree)(np.linspace(0, 1, len(spline)))
        np.testing.assert_allclose(spline, ref, rtol=RTOL_F32, atol=ATOL_F32)
        np.testing.assert_allclose(polygon, ctrl, rtol=RTOL_F32, atol=ATOL_F32)
        np.testing.assert_allclose(ctrl_pts[k], ctrl, rtol=RTOL_F32, atol=ATOL_F32)
    # The plan-row plots at the map frames too (plan.parquet keeps every row).
    for key, entity in (("pred_lambda_min", "/plots/info_lambda_min/predicted"),
                        ("pred_lambda_max", "/plots/info_lambda_max/predicted"),
                        ("cost", "/plots/planner/cost")):  # fmt: skip
        drawn = _assert_plot(data[entity], ts["t"][frames], plan[key][shown])
        assert set(drawn) <= set(frames.tolist())

    # The reference paths: one static entity, three strips (initial, preplanned, final).
    (paths,) = data["/map/paths"]
    (strips,) = paths.column("LineStrips2D:strips").to_pylist()
    assert len(strips) == 3
    for strip, ctrl in zip(strips, (result.initial_ctrl, result.preplanned_ctrl,
                                    result.final_ctrl), strict=True):  # fmt: skip
        ref = BSpline(result.knots, ctrl, result.degree)(np.linspace(0, 1, len(strip)))
        np.testing.assert_allclose(strip, ref, rtol=RTOL_F32, atol=ATOL_F32)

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


@pytest.mark.parametrize("differs", ["nowhere", "everywhere", "at-some-steps"])
def test_rrd_draws_the_filter_only_where_it_differs(tmp_path: Path, differs: str) -> None:
    """The filter's own information equals the consistent one bit for bit for every planner
    but OG: then it is not drawn (one series, one name); else beside it where they differ, and
    at the first step (the viewer counts a plot's series from its first row)."""
    from sensectl.recording.rerun import write_rrd

    res = synthetic_result(n_steps=300, planner="og" if differs == "everywhere" else "cre")
    ts = res.timeseries
    n = len(ts["t"])
    steps = {"nowhere": np.zeros(n, bool), "everywhere": np.ones(n, bool),
             "at-some-steps": (np.arange(n) >= 100) & (np.arange(n) < 150)}[differs]  # fmt: skip
    for which in ("min", "max"):
        key = f"info_lambda_{which}"
        ts["filter_" + key] = np.where(steps, ts["filter_" + key], ts[key])
    ts["info_lambda_min"][7] = ts["filter_info_lambda_min"][7] = np.nan  # NaN equals NaN
    write_rrd(res, tmp_path / "recording.rrd", METADATA)
    data = _read_rrd(tmp_path / "recording.rrd")
    for which in ("min", "max"):
        entity = data[f"/plots/info_lambda_{which}/estimate"]
        lam = np.column_stack([ts[f"info_lambda_{which}"], ts[f"filter_info_lambda_{which}"]])
        differ = ~((lam[:, 0] == lam[:, 1]) | np.isnan(lam).all(axis=1))  # NaN equals NaN
        expected = steps & (np.arange(n) != 7) if which == "min" else steps
        assert differ.tolist() == expected.tolist()
        drawn = differ | (differ.any() & (np.arange(n) == 0))
        rows = _assert_plot(entity, ts["t"], lam, np.column_stack([np.ones(n, bool), drawn]))
        names = [f"λ_{which}(P⁻¹) consistent", f"λ_{which}(P⁻¹) filter"]
        assert _names(entity) == names[: 1 + int(steps.any())]
        assert (7 in rows.tolist()) == (which == "min")  # a NaN is drawn, as the table's


def short_run(planner: str) -> RunResult:
    """A real closed-loop run, short: 3 J of budget, 0.02 s steps, small horizons."""
    from sensectl.config import PathConfig, PlannerConfig, RunConfig, SimulationConfig
    from sensectl.simulate import run

    config = RunConfig(
        path=PathConfig(energy=3.0),
        planner=PlannerConfig(
            horizon_steps=40, quadrature_nodes=40, preplan_iterations=10, period=0.02
        ),
        simulation=SimulationConfig(dt=0.02, time_cap=10),
    )
    return run(config, planner, 0)


def test_real_runs_draw_the_filter_of_og_only(tmp_path: Path) -> None:
    """In real closed-loop runs CRE's filter is the consistent one (not drawn), OG's ignores
    the process noise (drawn at every step but t0, where both are P0's)."""
    from sensectl.recording.rerun import filter_rows, write_rrd

    for planner in ("cre", "og"):
        res = short_run(planner)
        ts = res.timeseries
        write_rrd(res, tmp_path / f"{planner}.rrd", {"scenario": "quick"})
        data = _read_rrd(tmp_path / f"{planner}.rrd")
        for which in ("min", "max"):
            lam = np.column_stack([ts[f"info_lambda_{which}"], ts[f"filter_info_lambda_{which}"]])
            drawn = filter_rows(lam[:, 0], lam[:, 1])
            assert drawn.all() if planner == "og" else not drawn.any()
            entity = data[f"/plots/info_lambda_{which}/estimate"]
            _assert_plot(entity, ts["t"], lam, np.column_stack([np.ones(len(drawn), bool), drawn]))
            assert len(_names(entity)) == (2 if planner == "og" else 1)


#: The largest ``recording.rrd`` [bytes] of a Table I-like run: 1100 steps of 0.01 s (Table I
#: runs take ~1035-1090), the filter's own information drawn (as OG's), one plan row a step.
#: Before the plots were grouped and decimated and the map's parts merged: ~0.85 MB.
RRD_TABLE1_BYTES = 400_000


def test_rrd_of_a_table1_run_stays_small(tmp_path: Path) -> None:
    from sensectl.recording.rerun import write_rrd

    res = synthetic_result(dt=0.01, planner="og")
    write_rrd(res, tmp_path / "recording.rrd", METADATA)
    size = (tmp_path / "recording.rrd").stat().st_size
    assert size <= RRD_TABLE1_BYTES, f"recording.rrd is {size} bytes > {RRD_TABLE1_BYTES}"


def test_simplify_keeps_the_ends_non_finite_rows_and_the_tolerance() -> None:
    from sensectl.recording.simplify import PLOT_TOLERANCE, simplify

    t = np.linspace(0.0, 10.0, 1001)
    assert simplify(t, np.full(len(t), 15.0)).tolist() == [0, 1000]  # a constant: its ends
    assert simplify(t, 2.0 * t).tolist() == [0, 1000]  # a straight line too
    assert simplify(t[:2], np.zeros(2)).tolist() == [0, 1] and simplify(t[:0], t[:0]).size == 0
    rng = np.random.default_rng(1)
    values = np.column_stack([np.exp(-t), np.cumsum(rng.normal(size=len(t)))])
    values[[500, 501, 800], 0] = [np.nan, np.inf, np.nan]
    kept = simplify(t, values)
    assert {0, 499, 500, 501, 502, 799, 800, 801, 1000} <= set(kept.tolist())
    finite = np.isfinite(values).all(axis=1)
    for j in range(2):  # between kept rows, straight lines within the tolerance of every row
        ok = finite & np.isin(np.arange(len(t)), kept)
        for a, b in zip(kept[:-1], kept[1:], strict=True):
            if ok[a] and ok[b]:
                line = np.interp(t[a:b + 1], t[[a, b]], values[[a, b], j])
                span = np.ptp(values[finite, j])
                assert np.all(np.abs(line - values[a:b + 1, j]) <= PLOT_TOLERANCE * span * 1.000001)
    assert len(kept) < len(t)


def _rdp_reference(t: np.ndarray, values: np.ndarray, tolerance: float) -> list[int]:
    """simplify() of ``values`` (rows, k) written plainly: the kept ends and non-finite rows,
    then a recursive split of each segment between them at its first farthest row (none where
    a distance is NaN)."""
    n = len(t)
    finite = np.isfinite(values).all(axis=1)
    keep = {0, n - 1} | {j for i in np.flatnonzero(~finite) for j in (i - 1, i, i + 1)}
    keep &= set(range(n))
    if len(keep) == n or not finite.any():
        return sorted(keep)
    span = np.ptp(values[finite], axis=0)
    u = values / np.where(span > 0, span, 1.0)

    def split(a: int, b: int) -> None:
        if b - a < 2:
            return
        dt = t[b] - t[a]
        w = (t[a + 1:b] - t[a]) / dt if dt > 0 else np.zeros(b - a - 1)
        distance = np.abs(u[a + 1:b] - (u[a] + w[:, None] * (u[b] - u[a]))).max(axis=1)
        at = a + 1 + int(np.argmax(distance))  # the first largest, or the first NaN
        if distance[at - a - 1] > tolerance:
            keep.add(at)
            split(a, at)
            split(at, b)

    marks = sorted(keep)
    for a, b in zip(marks[:-1], marks[1:], strict=True):
        split(a, b)
    return sorted(keep)


def test_simplify_equals_a_recursive_reference() -> None:
    """Random walks, lattice walks and small integers (ties), repeated times, NaN/inf runs, NaN
    times."""
    from sensectl.recording.simplify import simplify

    rng = np.random.default_rng(7)
    for case in range(400):
        n, k = int(rng.integers(0, 200)), int(rng.integers(1, 4))
        t = np.cumsum(rng.exponential(size=n))
        if case % 4 == 1:
            t = np.sort(rng.integers(0, max(1, n // 3), size=n)).astype(float)
        steps = [rng.normal(size=(n, k)), rng.integers(-1, 2, size=(n, k)), np.zeros((n, k))]
        values = np.cumsum(steps[case % 3], axis=0).astype(float)
        if case % 5 == 2:
            values = rng.integers(0, 3, size=(n, k)).astype(float)
        if n and case % 3 == 0:
            start = int(rng.integers(0, n))
            values[start:start + int(rng.integers(1, 4)), int(rng.integers(0, k))] = np.nan
        if n and case % 7 == 0:
            values[int(rng.integers(0, n)), 0] = np.inf
        if n and case % 11 == 4:  # a NaN time: NaN distances, the segment left unsplit
            t[int(rng.integers(0, n))] = np.nan
        tolerance = float(rng.choice([1e-3, 0.0, 0.02, 0.3]))
        series = values[:, 0] if k == 1 and case % 2 else values
        kept = simplify(t, series, tolerance)
        assert kept.dtype == np.int64
        assert kept.tolist() == _rdp_reference(t, values, tolerance), f"case {case}"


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
    """(summary, {topic: [(log_time, decoded message)]}, {metadata name: record}); every topic
    decoded by ``mcap_protobuf``'s decoder (no other one is given)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    messages: dict[str, list[tuple[int, Any]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=True
        ):
            assert message.publish_time == message.log_time
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    return summary, messages, metadata


def _frames(t: np.ndarray, rate: float) -> np.ndarray:
    """The steps of the MCAP frames at ``rate`` Hz: every 1/(rate dt)-th, and the last."""
    n = len(t)
    every = max(1, round(1.0 / (rate * float(np.median(np.diff(t)))))) if n > 1 else 1
    return np.unique(np.append(np.arange(0, n, every), n - 1)) if n else np.zeros(0, dtype=int)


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
        "/metrics": ("protobuf", "sensectl.Metrics"),
        "/planner": ("protobuf", "sensectl.Planner"),
        "/map": ("protobuf", "foxglove.SceneUpdate"),
        "/scene": ("protobuf", "foxglove.SceneUpdate"),
        "/tf": ("protobuf", "foxglove.FrameTransforms"),
    }
    # One schema per message type (the two pose topics, /map and /scene share theirs).
    assert len(summary.schemas) == len(set(topics.values()))
    frames = _frames(ts["t"], SCENE_RATE)
    assert len(frames) == len(np.unique(np.append(np.arange(0, n, 5), n - 1)))  # dt 0.02: 10 Hz
    counts = {t: len(m) for t, m in messages.items()}
    assert counts == {
        "/truth/pose": len(frames),
        "/estimate/pose": len(frames),
        "/metrics": n,
        "/planner": len(frames),
        "/map": 1,
        "/scene": len(frames),
        "/tf": len(frames),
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
        np.testing.assert_allclose(log_times, _ns(ts["t"][frames]), atol=ATOL_NS, rtol=0)
        poses = [m for _, m in messages[topic]]
        assert all(p.frame_id == "world" for p in poses)
        stamps = np.array([p.timestamp.seconds * 10**9 + p.timestamp.nanos for p in poses])
        np.testing.assert_array_equal(stamps, log_times)
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
        # The table's values at the frames, bit for bit.
        np.testing.assert_array_equal(xy, np.column_stack([ts["x" + sx], ts["y" + sx]])[frames])
        q = np.array([[p.pose.orientation.z, p.pose.orientation.w] for p in poses])
        yaw = 2 * np.arctan2(q[:, 0], q[:, 1])
        dyaw = (yaw - ts["theta" + sx][frames] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(dyaw, 0.0, atol=1e-12)

    assert metadata["sensectl"]["scenario"] == "synthetic"
    assert metadata["sensectl"]["planner"] == "cre"
    assert metadata["sensectl"]["seed"] == "0"
    assert metadata["sensectl"]["note"] == "test"
    assert metadata["sensectl"]["version"]


def test_mcap_metrics_and_scene(run_dir: Path, result: RunResult) -> None:
    from sensectl.recording.mcap import SCENE_RATE

    _, messages, _ = _read_mcap(run_dir / "recording.mcap")
    ts, plan = result.timeseries, result.plan
    metrics = [m for _, m in messages["/metrics"]]
    assert [m.step for m in metrics] == list(range(len(ts["t"])))
    for key in (
        "t",
        "info_lambda_min",
        "info_lambda_max",
        "filter_info_lambda_min",  # here 1.1 x the consistent ones: written (OG-like)
        "filter_info_lambda_max",
        "energy",
    ):
        np.testing.assert_array_equal([getattr(m, key) for m in metrics], ts[key])  # float64
    np.testing.assert_allclose([m.err_x for m in metrics], ts["x_hat"] - ts["x"], rtol=RTOL_F64)
    assert all(abs(m.err_theta) <= math.pi for m in metrics)
    # No per-update or constant value repeated at every step.
    assert {f.name for f in metrics[0].DESCRIPTOR.fields}.isdisjoint(
        {"pred_lambda_min", "pred_lambda_max", "cost", "energy_budget"}
    )

    # /planner: at each frame, the plan row drawn in /scene, its values bit for bit.
    planner = messages["/planner"]
    assert [t for t, _ in planner] == [t for t, _ in messages["/scene"]]
    frame_t = ts["t"][_frames(ts["t"], SCENE_RATE)]
    rows = np.searchsorted(plan["t"], frame_t + 1e-12, side="right") - 1
    assert [m.row for _, m in planner] == rows.tolist()
    for key in ("t", "pred_lambda_min", "pred_lambda_max", "cost"):
        np.testing.assert_array_equal([getattr(m, key) for _, m in planner], plan[key][rows])
    assert all(m.energy_budget == result.energy_budget for _, m in planner)
    # The latest plan row at or before the frame: at t0, the last pre-planning row.
    n_pre = int(np.sum(plan["t"] == 0.0))
    assert planner[0][1].row == n_pre - 1 and planner[0][1].cost == plan["cost"][n_pre - 1]
    assert planner[-1][1].pred_lambda_min == plan["pred_lambda_min"][-1]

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
    np.testing.assert_array_equal(  # every step, the table's values bit for bit
        [[p.x, p.y, p.z] for p in truth.lines[0].points],
        np.column_stack([ts["x"], ts["y"], np.zeros(len(ts["t"]))]),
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
        # Drawn-only geometry is float32 (what Foxglove draws), z = 0 omitted on the wire.
        np.testing.assert_array_equal(pts.astype(np.float32), pts)
        assert all(p.z == 0.0 for p in entities["estimate/covariance"].lines[0].points)
        cov = np.array([[ts["P_xx"][i], ts["P_xy"][i]], [ts["P_xy"][i], ts["P_yy"][i]]])
        d = pts - [ts["x_hat"][i], ts["y_hat"][i]]
        np.testing.assert_allclose(  # |d| ~ 0.3 m, float32 error ~1e-6 m at |x| ~ 10 m
            np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d), 9.0, rtol=1e-4
        )
        row = int(np.searchsorted(plan["t"], ts["t"][i] + 1e-12, side="right") - 1)
        ctrl = np.array(
            [[plan[f"ctrl_x_{j + 1}"][row], plan[f"ctrl_y_{j + 1}"][row]] for j in range(n_ctrl)]
        )
        spheres = entities["plan/control_points"].spheres
        np.testing.assert_allclose(
            [[s.pose.position.x, s.pose.position.y] for s in spheres], ctrl, rtol=RTOL_F64
        )
        polygon = [[p.x, p.y] for p in entities["plan/control_points"].lines[0].points]
        np.testing.assert_array_equal(polygon, ctrl)  # control points: the table's, float64
        spline = np.array([[p.x, p.y] for p in entities["plan/spline"].lines[0].points])
        np.testing.assert_array_equal(spline.astype(np.float32), spline)
        ref = BSpline(result.knots, ctrl, result.degree)(np.linspace(0, 1, len(spline)))
        np.testing.assert_allclose(spline, ref, rtol=RTOL_F32, atol=ATOL_F32)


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
    assert "/plots/info_lambda_min/estimate" in data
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
    assert all(math.isnan(m.cost) for _, m in messages["/planner"])  # the table's NaN
    assert all(m.energy_budget == res.energy_budget for _, m in messages["/planner"])
    assert metadata["sensectl"]["actuation.scale"] == "0.3"
    assert metadata["sensectl"]["planner"] == "random"


def test_non_finite_values_stay_non_finite(tmp_path: Path) -> None:
    from sensectl.recording.mcap import write_mcap

    res = synthetic_result(n_steps=50)
    res.timeseries["info_lambda_min"][10] = np.nan
    res.timeseries["info_lambda_max"][11] = np.inf
    write_mcap(res, tmp_path / "recording.mcap", METADATA)
    _, messages, _ = _read_mcap(tmp_path / "recording.mcap")
    metrics = [m for _, m in messages["/metrics"]]
    assert math.isnan(metrics[10].info_lambda_min) and metrics[11].info_lambda_max == math.inf
    assert metrics[12].info_lambda_min == res.timeseries["info_lambda_min"][12]


@pytest.mark.parametrize("planner", ["cre", "og"])
def test_mcap_filter_fields_only_when_they_differ(tmp_path: Path, planner: str) -> None:
    """``filter_info_lambda_*`` equal ``info_lambda_*`` bit for bit for every planner but OG
    (whose filter ignores V): then ``/metrics`` and its schema leave them out."""
    from sensectl.recording.mcap import write_mcap

    res = synthetic_result(n_steps=60, planner=planner)
    ts = res.timeseries
    if planner != "og":
        for key in ("info_lambda_min", "info_lambda_max"):
            ts["filter_" + key] = ts[key].copy()
    ts["info_lambda_min"][7] = ts["filter_info_lambda_min"][7] = np.nan  # NaN equals NaN
    write_mcap(res, tmp_path / "recording.mcap", METADATA)
    summary, messages, _ = _read_mcap(tmp_path / "recording.mcap")
    (schema,) = [summary.schemas[c.schema_id] for c in summary.channels.values()
                 if c.topic == "/metrics"]
    metrics = [m for _, m in messages["/metrics"]]
    fields = [f.name for f in metrics[0].DESCRIPTOR.fields]
    filtered = {"filter_info_lambda_min", "filter_info_lambda_max"}
    assert (b"filter_info_lambda" in schema.data) == (planner == "og")
    if planner == "og":
        assert filtered <= set(fields)
        for key in filtered:
            np.testing.assert_array_equal([getattr(m, key) for m in metrics], ts[key])
    else:
        assert filtered.isdisjoint(fields)
    np.testing.assert_array_equal([m.info_lambda_max for m in metrics], ts["info_lambda_max"])


#: The largest ``recording.mcap`` [bytes] of a Table I-like run: 1100 steps of 0.01 s (Table I
#: runs take ~1035-1090), the filter's own eigenvalues written (as OG's), one plan row a step.
MCAP_TABLE1_BYTES = 250_000


def test_mcap_of_a_table1_run_stays_small() -> None:
    """The poses, plan rows and 3D scene at the frame rate, per-update and constant values not
    repeated at every step, drawn geometry in float32: a Table I run's file stays ~0.25 MB."""
    import io

    from sensectl.recording.mcap import write_mcap_to

    res = synthetic_result(dt=0.01)
    buffer = io.BytesIO()
    write_mcap_to(buffer, res, METADATA)
    size = len(buffer.getvalue())
    assert size <= MCAP_TABLE1_BYTES, f"recording.mcap is {size} bytes > {MCAP_TABLE1_BYTES}"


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
    from sensectl.recording import write_recordings

    res = short_run("cre")
    write_recordings(res, tmp_path, {"scenario": "quick"})
    ts = res.timeseries

    data = _read_rrd(tmp_path / "recording.rrd")
    _assert_plot(data["/plots/info_lambda_min/estimate"], ts["t"], ts["info_lambda_min"])
    from sensectl.recording.rerun import map_frames

    frames = len(map_frames(ts["t"]))  # the map at MAP_RATE, a plan on every frame
    assert len(_column(data["/map/plan"], "LineStrips2D:strips")) == frames

    summary, messages, metadata = _read_mcap(tmp_path / "recording.mcap")
    assert summary.statistics.message_start_time == int(_ns(ts["t"][0]))
    assert abs(summary.statistics.message_end_time - int(_ns(ts["t"][-1]))) <= ATOL_NS
    from sensectl.recording.mcap import SCENE_RATE

    xy = np.array([[p.pose.position.x, p.pose.position.y] for _, p in messages["/truth/pose"]])
    frames = _frames(ts["t"], SCENE_RATE)
    np.testing.assert_array_equal(xy, np.column_stack([ts["x"], ts["y"]])[frames])
    np.testing.assert_array_equal([m.energy for _, m in messages["/metrics"]], ts["energy"])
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
    assert not any("sim_time" in b.column_names for b in data["/map/plan"])
    from sensectl.recording.rerun import map_frames

    poses = [b for b in data["/map/truth"] if "sim_time" in b.column_names]
    assert sum(b.num_rows for b in poses) == len(map_frames(ts["t"]))  # the first, the last
    _, messages, metadata = _read_mcap(tmp_path / "recording.mcap")
    from sensectl.recording.mcap import SCENE_RATE

    assert len(messages.get("/truth/pose", [])) == len(_frames(ts["t"], SCENE_RATE))
    assert len(messages.get("/metrics", [])) == n_steps
    assert len(messages["/map"]) == 1
    assert metadata["sensectl"]["status"] == "diverged"
    if n_steps:
        last = messages["/metrics"][-1][1]
        assert math.isnan(last.info_lambda_min)
        plan = messages["/planner"][-1][1]  # no plan row: none drawn
        assert plan.row == -1 and math.isnan(plan.cost)
        assert plan.energy_budget == res.energy_budget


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
    for topic in ("/metrics", "/planner"):  # every row, value for value
        assert [(t, m.SerializeToString()) for t, m in messages[topic]] == [
            (t, m.SerializeToString()) for t, m in messages_w[topic]
        ]
    assert len(messages["/metrics"]) == len(result.timeseries["t"])

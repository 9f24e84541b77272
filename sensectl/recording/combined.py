"""Planners side by side: one Rerun recording of every planner of one seed, built from the run
folders' tables (``sensectl view DIR --seed K [--point P] [--web]``).

Nothing is simulated again: the recording is drawn from each run's ``timeseries.parquet`` and
``plan.parquet`` and the resolved scenario in ``manifest.json`` (markers, spline degree). It is
cached in the results folder, ``DIR/views[/<point>]/seed-<k>.rrd`` (written atomically), beside
``seed-<k>.json``, which holds the key of the runs it was drawn from (each table's size and
modification time, sensectl's version): when a run changes (a resumed sweep, ``--force``), the
key changes and the recording is drawn again.

Entity paths (``<planner>`` for each planner of the seed, in the scenario's order)
--------------------------------------------------------------------------------
``map/markers``                       Points2D, static: the known markers
``map/landmarks/truth``               with estimated markers (active SLAM), static: a cross
                                      (LineStrips2D) and a dot labelled ``m<i> (true)``
                                      (Points2D) at each landmark's true position (the same for
                                      every planner of a seed)
``map/<planner>/truth/trail``         LineStrips2D per shown step: true positions so far
``map/<planner>/truth/pose``          Arrows2D per shown step
``map/<planner>/estimate/pose``       Arrows2D per shown step (the EKF's estimate)
``map/<planner>/estimate/covariance`` LineStrips2D per shown step: 3-sigma position ellipse
``map/<planner>/plan/spline``         LineStrips2D per shown plan row: the planned path
``map/<planner>/paths/final``         LineStrips2D, static: the last plan
``map/<planner>/landmarks/estimate``  with estimated markers, static: Points2D, the filter's
                                      estimate of each landmark at the end of the run
``map/<planner>/landmarks/covariance`` LineStrips2D, static: their closed 3-sigma ellipses then
``plots/info_lambda_min/<planner>``   Scalars per step: lambda_min of the consistent P^-1
``plots/position_error/<planner>``    Scalars per step: |p_hat - p| [m]
``plots/heading_error/<planner>``     Scalars per step: |theta_hat - theta| (wrapped) [rad]
``plots/energy/<planner>``            Scalars per step: energy spent; ``plots/energy/budget``
``runs``                              TextDocument, static: one row per planner (with
                                      estimated markers, also their RMS error at the end)

Every planner's entities take its colour (:mod:`sensectl.palette`), the same as in the report's
figures; the landmarks' true positions take the markers' grey. The map shows the runs at
:data:`DISPLAY_PERIOD` (what a viewer shows smoothly; the plots keep every step) on the
timelines ``sim_time`` and ``step``.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import inspect
import ipaddress
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import urllib.parse
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray
from rerun.error_utils import catch_and_log_exceptions

from sensectl import __version__, palette, results
from sensectl.core.types import FloatArray
from sensectl.recording import (
    RRD_NAME,
    Landmarks,
    RecordingError,
    atomic_output,
    covariance_ellipses,
    known_markers,
    landmark_numbers,
    landmarks,
    map_ranges,
    plan_control_points,
    sample_splines,
    time_ns,
    wrap_angle,
)
from sensectl.recording.rerun import DamagedRecordingError, _rrd_problem, mirror_map
from sensectl.runresult import LANDMARK_COLUMNS

__all__ = [
    "DEFAULT_BIND",
    "DISPLAY_PERIOD",
    "VIEWS",
    "SeedRuns",
    "ViewError",
    "WebViewer",
    "bind_problem",
    "check_listen",
    "combined_recording",
    "is_loopback",
    "is_wildcard",
    "load_seed",
    "run_recording",
    "serve_web",
    "spawn_viewer",
    "url_host",
    "write_combined",
]

APPLICATION_ID = "sensectl"
#: Folder of the cached side-by-side recordings, inside the results folder.
VIEWS = results.VIEWS
#: Simulated seconds between two drawn states of the map (the plots keep every step).
DISPLAY_PERIOD = 0.05
#: Vertices of a drawn trail at most (older ones decimated).
TRAIL_VERTICES = 100
#: Length [m] of the drawn heading arrows.
ARROW_LENGTH = 0.5
#: Bump when what is drawn changes: cached recordings of another format are drawn again.
FORMAT = 2
#: Half the length [m] of each arm of the cross drawn at a landmark's true position.
LANDMARK_CROSS = 0.25
#: Radii in UI points (pixels at 100 % scaling) instead of metres: a fixed size on screen.
_UI_POINTS = rr.components.Radius.ui_points
#: The address ``view --web`` serves on unless ``--bind`` names another: this machine only.
DEFAULT_BIND = "127.0.0.1"

_TIMESERIES_COLUMNS = ("t", "x", "y", "theta", "x_hat", "y_hat", "theta_hat", "P_xx", "P_xy",
                       "P_yy", "info_lambda_min", "energy")


class ViewError(RecordingError):
    """The folder, seed or point asked for cannot be shown (bad input: exit 2)."""


@dataclass(frozen=True)
class PlannerRun:
    """One planner's run of the seed, as read from its folder.

    ``timeseries``: columns of :data:`_TIMESERIES_COLUMNS` and, with estimated markers, their
    :data:`~sensectl.runresult.LANDMARK_COLUMNS`, each of shape (n,); ``ctrl``: the plan rows'
    control points, shape (rows, N, 2), at times ``t_plan`` (rows,).
    """

    planner: str
    folder: Path
    summary: dict[str, Any]
    timeseries: dict[str, FloatArray]
    t_plan: FloatArray
    ctrl: FloatArray
    energy_left0: float  # energy left before the first update: the budget (nothing spent yet)


@dataclass(frozen=True)
class SeedRuns:
    """Every finished run of one seed (and grid point) of a results folder."""

    root: Path
    scenario: str
    seed: int
    point: str | None
    markers: FloatArray  # (m, 2)
    degree: int
    energy_budget: float
    runs: list[PlannerRun] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # "og: why" for runs that do not read back

    @property
    def label(self) -> str:
        where = f" / {self.point}" if self.point else ""
        return f"{self.scenario}{where} / seed {self.seed}"

    def landmarks(self) -> Landmarks:
        """The estimated markers, from the first run that has them (their truth is the seed's:
        the same for every planner); none (``k = 0``) without."""
        for run in self.runs:
            marks = landmarks(run.timeseries)
            if len(marks):
                return marks
        return landmarks({"t": np.zeros(0)})


# --- choosing the runs ------------------------------------------------------------------------


def _manifest(root: Path) -> dict[str, Any]:
    """The folder's manifest, once :func:`sensectl.safepath.check_results_folder` found nothing
    in it leading outside it (a symbolic link, a bad folder name), before anything is read."""
    from sensectl.safepath import UnsafeFolderError, check_results_folder

    if not root.is_dir():
        raise ViewError(f"{root}: no such results folder")
    try:
        check_results_folder(root, summaries=False)
    except UnsafeFolderError as exc:
        raise ViewError(str(exc)) from None
    manifest = results.read_manifest(root) if (root / results.MANIFEST).exists() else None
    if manifest is None or not isinstance(manifest.get("scenario"), dict):
        raise ViewError(f"{root}: not a results folder (no readable {results.MANIFEST}; "
                        "give the folder that `sensectl run` or `sensectl sweep` wrote)")
    return manifest


def _seed_folders(base: Path) -> dict[int, list[Path]]:
    """``{seed: [planner/seed-k folders with a summary.json]}`` below ``base``."""
    out: dict[int, list[Path]] = {}
    for summary in sorted(base.glob(f"*/seed-*/{results.RUN_SUMMARY}")):
        name = summary.parent.name.removeprefix("seed-")
        if name.isdigit():
            out.setdefault(int(name), []).append(summary.parent)
    return out


def _seeds_text(seeds: Sequence[int]) -> str:
    seeds = sorted(seeds)
    if not seeds:
        return "none finished"
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def load_seed(root: Path, seed: int, point: str | None = None) -> SeedRuns:
    """Read every finished run of ``seed`` (at grid point ``point``) below ``root``.

    Raises
    ------
    ViewError
        ``root`` is not a results folder; ``point`` is missing in a grid sweep, unknown, or
        given for a folder without a grid; no run of ``seed`` is finished (the message lists the
        seeds that are); or none of them reads back.
    """
    from sensectl.scenario import ScenarioError, parse_scenario

    root = Path(root)
    manifest = _manifest(root)
    try:
        scenario = parse_scenario(manifest["scenario"], source=str(root / results.MANIFEST))
    except ScenarioError as exc:
        raise ViewError(f"{root / results.MANIFEST}: its scenario does not validate "
                        f"({exc.problems[0] if exc.problems else exc})") from exc
    base = root / results.RUNS
    if manifest.get("layout") == "grid":
        points = {label: sc for label, _, sc in scenario.grid_points()}
        if point is None:
            raise ViewError(f"--point: {root} is a grid sweep: name a point with --point "
                            f"({', '.join(sorted(points)) or 'none'})")
        if point not in points:
            raise ViewError(f"--point: no point {point} in {root} (points: "
                            f"{', '.join(sorted(points))})")
        scenario = points[point]
        base = base / point
    elif point is not None:
        raise ViewError(f"--point: {root} has no grid (a flat folder); leave --point out")
    by_seed = _seed_folders(base)
    if seed not in by_seed:
        raise ViewError(f"--seed: no finished run of seed {seed} in {base} (seeds: "
                        f"{_seeds_text(list(by_seed))})")
    config = scenario.to_config()
    order = {name: i for i, name in enumerate(scenario.planners)}
    folders = sorted(by_seed[seed], key=lambda p: (order.get(p.parent.name, len(order)),
                                                   p.parent.name))
    runs: list[PlannerRun] = []
    skipped: list[str] = []
    for folder in folders:
        problem = results.run_problem(folder)
        if problem is None and results.read_run_summary(
                folder / results.RUN_SUMMARY).get("status") == "failed":
            problem = "the run failed: it has no tables"
        if problem is not None:
            skipped.append(f"{folder.parent.name}: {problem}")
            continue
        runs.append(_read_run(folder, int(config.path.control_points)))
    if not runs:
        raise ViewError(f"--seed: no run of seed {seed} in {base} reads back ("
                        f"{'; '.join(skipped)})")
    budgets = [r.energy_left0 for r in runs if math.isfinite(r.energy_left0)]
    return SeedRuns(
        root=root, scenario=scenario.name, seed=seed, point=point,
        markers=np.asarray(config.sensing.markers, dtype=np.float64).reshape(-1, 2),
        degree=int(config.path.degree),
        energy_budget=budgets[0] if budgets else float(config.path.energy),
        runs=runs, skipped=skipped,
    )


def _read_run(folder: Path, n_ctrl: int) -> PlannerRun:
    import pyarrow.parquet as pq

    names = pq.read_schema(folder / results.TIMESERIES).names
    extra = [c.format(i=i) for i in landmark_numbers(names) for c in LANDMARK_COLUMNS]
    columns = [*_TIMESERIES_COLUMNS, *extra]
    ts_table = pq.read_table(folder / results.TIMESERIES, columns=columns)
    ts = {name: np.asarray(ts_table.column(name).to_numpy(), dtype=np.float64)
          for name in columns}
    ctrl_names = [f"ctrl_{axis}_{j + 1}" for axis in "xy" for j in range(n_ctrl)]
    columns = ["t", *ctrl_names, "energy_left"]
    if (folder / results.PLAN).exists():
        plan_table = pq.read_table(folder / results.PLAN, columns=columns)
        plan = {name: np.asarray(plan_table.column(name).to_numpy(), dtype=np.float64)
                for name in plan_table.column_names}
    else:  # a run the sweep did not record keeps no plan history: no planned path to draw
        plan = {name: np.zeros(0) for name in columns}
    energy_left = plan["energy_left"]
    return PlannerRun(planner=folder.parent.name, folder=folder,
                      summary=results.read_run_summary(folder / results.RUN_SUMMARY),
                      timeseries=ts, t_plan=plan["t"], ctrl=plan_control_points(plan, n_ctrl),
                      energy_left0=float(energy_left[0]) if len(energy_left) else math.nan)


# --- the cache --------------------------------------------------------------------------------


def _cache_paths(root: Path, seed: int, point: str | None) -> tuple[Path, Path]:
    folder = root / VIEWS / point if point else root / VIEWS
    return folder / f"seed-{seed}.rrd", folder / f"seed-{seed}.json"


def _runs_key(runs: SeedRuns) -> str:
    """What the recording is drawn from: every table's size and modification time, the
    sensectl version and :data:`FORMAT` (SHA-256, hex)."""
    parts: list[Any] = [__version__, FORMAT, runs.point, runs.seed]
    for run in runs.runs:
        for name in (results.RUN_SUMMARY, results.TIMESERIES, results.PLAN):
            with contextlib.suppress(FileNotFoundError):  # no plan.parquet: not recorded
                stat = (run.folder / name).stat()
                parts.append([run.planner, name, stat.st_size, stat.st_mtime_ns])
    return hashlib.sha256(json.dumps(parts).encode("utf-8")).hexdigest()


def _cached(rrd: Path, key_file: Path, key: str) -> bool:
    try:
        stored = json.loads(key_file.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(stored, dict) and stored.get("key") == key and rrd.is_file()


@dataclass(frozen=True)
class Combined:
    """A side-by-side recording on disk: where, whether it was drawn now, and any notes
    (runs left out, a cache that could not be written)."""

    path: Path
    built: bool
    runs: SeedRuns
    notes: list[str]


def combined_recording(root: Path, seed: int, point: str | None = None) -> Combined:
    """The side-by-side recording of ``seed`` (at ``point``): the cached one when it is
    current, else drawn now and cached (atomically: the recording first, then its key).

    A results folder that cannot be written (read-only) gets the recording in a temporary
    folder instead, with a note saying so.

    Raises
    ------
    ViewError
        See :func:`load_seed`.
    """
    runs = load_seed(Path(root), seed, point)
    notes = [f"left out {why}" for why in runs.skipped]
    rrd, key_file = _cache_paths(runs.root, seed, point)
    key = _runs_key(runs)
    if _cached(rrd, key_file, key):
        return Combined(rrd, False, runs, notes)
    try:
        rrd.parent.mkdir(parents=True, exist_ok=True)
        write_combined(runs, rrd)
        results.atomic_write_json(key_file, {"key": key, "runs": [
            str(r.folder.relative_to(runs.root)) for r in runs.runs]})
    except OSError as exc:
        fallback = Path(tempfile.mkdtemp(prefix="sensectl-view-")) / rrd.name
        write_combined(runs, fallback)
        notes.append(f"cannot cache the recording in {rrd.parent} ({exc.strerror or exc}): "
                     f"written to {fallback} instead")
        return Combined(fallback, True, runs, notes)
    return Combined(rrd, True, runs, notes)


# --- drawing ----------------------------------------------------------------------------------


def _recording_id(runs: SeedRuns) -> str:
    key = f"sensectl:combined|{runs.scenario}|{runs.point or ''}|{runs.seed}|{__version__}"
    return str(uuid.uuid5(uuid.NAMESPACE_URL, key))


def write_combined(runs: SeedRuns, path: Path) -> None:
    """Draw ``runs`` side by side into the Rerun file ``path`` (atomically), with its
    blueprint."""
    with atomic_output(Path(path)) as tmp:
        rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=_recording_id(runs))
        try:
            with catch_and_log_exceptions(strict=True):
                rec.save(tmp, default_blueprint=blueprint(runs))
                _log(rec, runs)
            rec.flush()
        finally:
            rec.disconnect()


def _shown(t: FloatArray, period: float = DISPLAY_PERIOD) -> NDArray[np.int64]:
    """Indices of the rows drawn on the map: the last row of each ``period`` of simulated time
    (and always the last row), ``t`` non-decreasing, shape (k,)."""
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    bins = np.floor(np.asarray(t, dtype=np.float64) / period + 1e-9).astype(np.int64)
    return np.flatnonzero(np.append(bins[1:] != bins[:-1], True)).astype(np.int64)


def _indexes(t: FloatArray, steps: NDArray[np.int64]) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("sim_time", duration=time_ns(t).astype("timedelta64[ns]")),
            rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64))]


def _strips(vertices: FloatArray, lengths: NDArray[np.int64]) -> rr.ComponentColumnList:
    """One variable-length line strip per row (``lengths`` (rows,), ``vertices``
    (sum(lengths), 2)), built as one Arrow array."""
    strip_type = rr.components.LineStrip2D.arrow_type()
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]), type=pa.int32())
    flat = pa.array(np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1))
    points = pa.FixedSizeListArray.from_arrays(flat, type=strip_type.value_type)
    return rr.LineStrips2D.columns(strips=pa.ListArray.from_arrays(offsets, points,
                                                                    type=strip_type))


def _trails(xy: FloatArray, rows: NDArray[np.int64]) -> tuple[FloatArray, NDArray[np.int64]]:
    """The trail up to each of ``rows``: ``xy[0:i:d]`` then ``xy[i]``, at most
    :data:`TRAIL_VERTICES` + 1 vertices each (``xy`` (n, 2)); flattened vertices and lengths."""
    d = max(1, -(-len(xy) // TRAIL_VERTICES))
    parts = [np.concatenate([xy[0:i:d], xy[i:i + 1]]) for i in rows]
    lengths = np.array([len(p) for p in parts], dtype=np.int64)
    return (np.concatenate(parts) if parts else np.zeros((0, 2))), lengths


def _log(rec: rr.RecordingStream, runs: SeedRuns) -> None:
    rec.send_recording_name(f"{runs.label}: {', '.join(r.planner for r in runs.runs)}")
    rec.send_property("sensectl", rr.AnyValues(
        scenario=runs.scenario, seed=str(runs.seed), point=runs.point or "",
        planners=",".join(r.planner for r in runs.runs), version=__version__))
    # Rerun's 2D views draw y downwards (image coordinates): each part of the map is mirrored
    # so that y points up, as in the report's figures (the hovered values stay the true ones).
    marks = runs.landmarks()
    mirror_map(rec, ("map/markers", *(["map/landmarks"] if len(marks) else []),
                     *(f"map/{run.planner}" for run in runs.runs)))
    known, labels = known_markers(runs.markers, marks.numbers)
    rec.log("map/markers", rr.Points2D(
        known, radii=0.15, colors=palette.RECORDING_MARKER, labels=labels), static=True)
    if len(marks):
        arms = LANDMARK_CROSS * np.array([[[-1.0, -1.0], [1.0, 1.0]], [[-1.0, 1.0], [1.0, -1.0]]])
        rec.log("map/landmarks/truth",
                rr.LineStrips2D([truth + arm for truth in marks.truth for arm in arms],
                                radii=_UI_POINTS(1.25), colors=palette.RECORDING_MARKER),
                rr.Points2D(marks.truth, radii=_UI_POINTS(2.5), colors=palette.RECORDING_MARKER,
                            labels=[f"{label} (true)" for label in marks.labels]),
                static=True)
    rec.log("runs", rr.TextDocument(_runs_table(runs), media_type=rr.MediaType.MARKDOWN),
            static=True)
    longest = max(len(r.timeseries["t"]) for r in runs.runs)
    t_longest = next(r.timeseries["t"] for r in runs.runs if len(r.timeseries["t"]) == longest)
    rec.send_columns("plots/energy/budget", indexes=_indexes(t_longest, np.arange(longest)),
                     columns=rr.Scalars.columns(scalars=np.full(longest, runs.energy_budget)))
    rec.log("plots/energy/budget",
            rr.SeriesLines(names="budget Ē", colors=palette.RECORDING_GREY), static=True)
    for run in runs.runs:
        _log_planner(rec, run, runs.degree)


def _log_planner(rec: rr.RecordingStream, run: PlannerRun, degree: int) -> None:
    ts, name = run.timeseries, run.planner
    color = palette.planner_rgb(name)
    t = ts["t"]
    n = len(t)
    steps = np.arange(n)
    shown = _shown(t)
    where = f"map/{name}"

    xy = np.column_stack([ts["x"], ts["y"]])
    heading = ARROW_LENGTH * np.column_stack([np.cos(ts["theta"]), np.sin(ts["theta"])])
    rec.send_columns(f"{where}/truth/trail", indexes=_indexes(t[shown], shown),
                     columns=_strips(*_trails(xy, shown)))
    rec.log(f"{where}/truth/trail", rr.LineStrips2D.from_fields(colors=color, radii=0.02),
            static=True)
    rec.send_columns(f"{where}/truth/pose", indexes=_indexes(t[shown], shown),
                     columns=rr.Arrows2D.columns(origins=xy[shown], vectors=heading[shown]))
    rec.log(f"{where}/truth/pose", rr.Arrows2D.from_fields(colors=color, radii=0.035,
                                                           labels=name, show_labels=True),
            static=True)

    est = np.column_stack([ts["x_hat"], ts["y_hat"]])
    est_heading = ARROW_LENGTH * np.column_stack([np.cos(ts["theta_hat"]),
                                                  np.sin(ts["theta_hat"])])
    rec.send_columns(f"{where}/estimate/pose", indexes=_indexes(t[shown], shown),
                     columns=rr.Arrows2D.columns(origins=est[shown], vectors=est_heading[shown]))
    rec.log(f"{where}/estimate/pose", rr.Arrows2D.from_fields(colors=(*color, 150), radii=0.02),
            static=True)
    ellipses = covariance_ellipses(ts["x_hat"][shown], ts["y_hat"][shown], ts["P_xx"][shown],
                                   ts["P_xy"][shown], ts["P_yy"][shown])
    rec.send_columns(f"{where}/estimate/covariance", indexes=_indexes(t[shown], shown),
                     columns=_strips(ellipses.reshape(-1, 2),
                                     np.full(len(shown), ellipses.shape[1], dtype=np.int64)))
    rec.log(f"{where}/estimate/covariance",
            rr.LineStrips2D.from_fields(colors=(*color, 170), radii=0.01), static=True)

    # The plan: of the rows of each display period only the last (pre-planning shows as the
    # path the robot starts on); each row happens during the last step started at or before it.
    knots = _knots(run.ctrl.shape[1], degree)
    rows = _shown(run.t_plan)
    plan_steps = np.clip(np.searchsorted(t, run.t_plan[rows] + 1e-12, side="right") - 1, 0,
                         max(n - 1, 0))
    if len(rows):  # a run without its plan history (not recorded) has no planned path
        splines = sample_splines(knots, degree, run.ctrl[rows])  # (rows, samples, 2)
        rec.send_columns(f"{where}/plan/spline", indexes=_indexes(run.t_plan[rows], plan_steps),
                         columns=_strips(splines.reshape(-1, 2),
                                         np.full(len(rows), splines.shape[1], dtype=np.int64)))
        rec.log(f"{where}/plan/spline",
                rr.LineStrips2D.from_fields(colors=(*color, 200), radii=0.012), static=True)
    if len(run.ctrl):
        rec.log(f"{where}/paths/final", rr.LineStrips2D(
            [sample_splines(knots, degree, run.ctrl[-1])], radii=0.008, colors=(*color, 110),
            labels=f"{name}: last plan", show_labels=False), static=True)

    _log_final_landmarks(rec, run, color)

    err_pos = np.hypot(ts["x_hat"] - ts["x"], ts["y_hat"] - ts["y"])
    err_theta = np.abs(wrap_angle(ts["theta_hat"] - ts["theta"]))
    for entity, values in (
        (f"plots/info_lambda_min/{name}", ts["info_lambda_min"]),
        (f"plots/position_error/{name}", err_pos),
        (f"plots/heading_error/{name}", err_theta),
        (f"plots/energy/{name}", ts["energy"]),
    ):
        rec.send_columns(entity, indexes=_indexes(t, steps),
                         columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))
        rec.log(entity, rr.SeriesLines(names=name, colors=color, widths=1.5), static=True)


def _log_final_landmarks(rec: rr.RecordingStream, run: PlannerRun,
                         color: tuple[int, int, int]) -> None:
    """The planner's estimate of each landmark at the end of its run and its 3-sigma ellipse
    (static, in its colour, as its last plan); nothing without estimated markers or steps."""
    marks = landmarks(run.timeseries)
    if not len(marks) or not len(run.timeseries["t"]):
        return
    where, name = f"map/{run.planner}/landmarks", run.planner
    rec.log(f"{where}/estimate", rr.Points2D(
        marks.estimate[-1], radii=_UI_POINTS(3.5), colors=color,
        labels=[f"{name}: {label} estimate" for label in marks.labels], show_labels=False),
        static=True)
    ellipses = marks.ellipses(slice(-1, None))[0]  # (k, ELLIPSE_POINTS + 1, 2)
    rec.log(f"{where}/covariance", rr.LineStrips2D(
        list(ellipses), radii=_UI_POINTS(1.0), colors=(*color, 220),
        labels=[f"{name}: {label} 3σ at the end" for label in marks.labels],
        show_labels=False), static=True)


def _knots(n_ctrl: int, degree: int) -> FloatArray:
    """The clamped uniform knots of the path (the simulation's, ``core.bspline``)."""
    from sensectl.core.bspline import clamped_uniform_knots

    return clamped_uniform_knots(n_ctrl, degree)


def _runs_table(runs: SeedRuns) -> str:
    """One row per planner; with estimated markers also the landmarks' RMS error at the end
    (the summary's ``landmark_err_rms``)."""
    slam = len(runs.landmarks()) > 0
    rows = ["| planner | status | λmin(P⁻¹)(t_f) | position error [m] | energy |"
            + (" landmark error, RMS [m] |" if slam else ""),
            "|---|---|---|---|---|" + ("---|" if slam else "")]
    for run in runs.runs:
        s = run.summary
        err = math.hypot(float(s.get("err_x", math.nan)), float(s.get("err_y", math.nan)))
        rows.append(f"| {run.planner} | {s.get('status', '')} | "
                    f"{float(s.get('info_lambda_min', math.nan)):.4g} | {err:.3g} | "
                    f"{float(s.get('energy', math.nan)):.4g} |"
                    + (f" {_number(s.get('landmark_err_rms')):.3g} |" if slam else ""))
    return f"**{runs.label}**\n\n" + "\n".join(rows) + "\n"


def _number(value: Any) -> float:
    """A summary value as a float (NaN when missing or not a number)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _bounds(runs: SeedRuns) -> tuple[tuple[float, float], tuple[float, float]]:
    """The map's ranges (:func:`~sensectl.recording.map_ranges`, y mirrored) covering the
    markers, every trajectory and every plan, the landmarks' true positions and every
    planner's final estimates."""
    pts = [runs.markers, runs.landmarks().truth]
    for run in runs.runs:
        pts.append(np.column_stack([run.timeseries["x"], run.timeseries["y"]]))
        if len(run.ctrl):
            pts += [run.ctrl[0], run.ctrl[-1]]
        pts.append(landmarks(run.timeseries).estimate[-1:])
    return map_ranges(pts)


def blueprint(runs: SeedRuns) -> rrb.Blueprint:
    """The map of every planner beside a column of plots that overlay them."""
    x_range, y_range = _bounds(runs)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="map", name=f"map: {runs.label}",
                                  visual_bounds=rrb.VisualBounds2D(x_range=x_range,
                                                                   y_range=y_range)),
                rrb.TextDocumentView(origin="runs", name="runs"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots/info_lambda_min",
                                   name="λmin(P⁻¹): information (consistent)"),
                rrb.TimeSeriesView(origin="plots/position_error", name="position error [m]"),
                rrb.TimeSeriesView(origin="plots/heading_error", name="heading error [rad]"),
                rrb.TimeSeriesView(origin="plots/energy", name="energy spent and budget"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),  # the play bar; expand to scrub
        collapse_panels=True,
    )


# --- showing it -------------------------------------------------------------------------------


def run_recording(run_dir: Path) -> Path:
    """``run_dir/recording.rrd`` once Rerun's reader opens it whole.

    Raises
    ------
    DamagedRecordingError
        It does not read back (truncated, or not a Rerun file); the message says how to write
        it again.
    """
    path = Path(run_dir) / RRD_NAME
    problem = _rrd_problem(path)
    if problem is not None:
        raise DamagedRecordingError(
            f"{path} is damaged ({problem}); to write it again, delete {Path(run_dir)} and run "
            "the command that made it again (the other runs are kept)")
    return path


def spawn_viewer(path: Path) -> None:
    """Open ``path`` in the native Rerun viewer (a detached process; returns at once).

    Raises
    ------
    RecordingError
        No display (Linux without ``DISPLAY``/``WAYLAND_DISPLAY``: the message names
        ``--web``), or no ``rerun`` executable.
    """
    if (sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY")):
        raise RecordingError(
            f"no display here (neither DISPLAY nor WAYLAND_DISPLAY is set), so the Rerun viewer "
            f"cannot open a window; the recording is {path}: add --web to serve it to a browser, "
            f"or copy it to a machine with a display and run `rerun {path.name}` there")
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    exe = str(beside) if beside.is_file() else shutil.which("rerun")
    if exe is None:
        raise RecordingError("the `rerun` executable was not found (pip install rerun-sdk)")
    subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)


def bind_problem(bind: str) -> str | None:
    """Why ``bind`` cannot be the address the servers listen on (``--bind``), or ``None``: it
    must be an IP address (IPv4 or IPv6; ``0.0.0.0`` and ``::`` are every interface)."""
    try:
        ipaddress.ip_address(bind)
    except ValueError:
        return (f"--bind: must be an IP address of this machine (127.0.0.1, the default; "
                f"0.0.0.0 or :: for every interface), not {bind!r}")
    return None


def is_loopback(bind: str) -> bool:
    """Whether servers listening on ``bind`` are reachable from this machine only."""
    return ipaddress.ip_address(bind).is_loopback


def is_wildcard(bind: str) -> bool:
    """Whether ``bind`` is every interface (``0.0.0.0``, ``::``)."""
    return ipaddress.ip_address(bind).is_unspecified


def url_host(bind: str) -> str:
    """The host part of the URL that reaches servers listening on ``bind``: the address itself
    (in brackets for IPv6), or, for every interface, this machine's host name."""
    address = ipaddress.ip_address(bind)
    if address.is_unspecified:
        return socket.gethostname()
    return f"[{address}]" if address.version == 6 else str(address)


def _family(bind: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ipaddress.ip_address(bind).version == 6 else socket.AF_INET


def free_port(host: str = DEFAULT_BIND) -> int:
    """A TCP port that is free on ``host`` (an IP address) now."""
    with socket.socket(_family(host)) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def _bind_error(bind: str, port: int) -> OSError | None:
    """What listening on ``bind:port`` fails with now (a port in use, an address that is not
    this machine's), or ``None``."""
    with socket.socket(_family(bind)) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((bind, port))
        except OSError as exc:
            return exc
    return None


def check_listen(bind: str, web_port: int, grpc_port: int) -> None:
    """Raise :class:`ViewError` naming the option when a server cannot listen where asked:
    ``bind`` is not an IP address of this machine, or a port (0: any free one) is taken."""
    problem = bind_problem(bind)
    if problem is not None:
        raise ViewError(problem)
    for option, port in (("--web-port", web_port), ("--grpc-port", grpc_port)):
        exc = _bind_error(bind, port)
        if exc is None:
            continue
        if exc.errno == errno.EADDRINUSE:
            raise ViewError(f"{option}: port {port} is in use on {bind} (another viewer?); pass "
                            "another port, or 0 for a free one")
        raise ViewError(f"--bind: cannot listen on {bind} "
                        f"({os.strerror(exc.errno) if exc.errno else exc}): give an address of "
                        "this machine (127.0.0.1, the default; 0.0.0.0 or :: for every interface)")


def _sdk_takes(function: Any, *names: str) -> bool:
    """Whether the Rerun SDK's ``function`` takes every keyword of ``names`` (older SDKs lack
    ``bind_ip`` and ``cors_allow_origin``)."""
    parameters = inspect.signature(function).parameters
    return all(name in parameters for name in names)


@dataclass
class WebViewer:
    """A served recording: the page to open, where both servers listen, and the stream that
    holds the gRPC server (it stops when the stream is closed, or the process ends)."""

    url: str
    grpc_url: str
    bind: str
    web_port: int
    grpc_port: int
    stream: rr.RecordingStream

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.stream.disconnect()


def serve_web(path: Path, runs: SeedRuns | None = None, *, web_port: int = 9090,
              grpc_port: int = 9876, bind: str = DEFAULT_BIND,
              layout: rrb.Blueprint | None = None) -> WebViewer:
    """Serve the recording ``path`` to browsers: Rerun's web viewer over HTTP on ``web_port``
    and the recording over gRPC on ``grpc_port`` (Rerun's relay and ``rr.serve_web_viewer``;
    0 picks a free port), both listening on ``bind`` only (:data:`DEFAULT_BIND`: this machine).
    Returns at once; the servers run while this process does.

    ``runs`` gives the blueprint (the layout); without it ``layout`` does (one run's:
    :func:`sensectl.recording.rerun.folder_blueprint`), else the viewer's default layout.
    The URL names the address in use (:func:`url_host`), and the relay accepts the page from
    there (CORS: the web viewer's origin, on any host name for every interface).

    Raises
    ------
    ViewError
        ``bind`` is not an IP address of this machine (the message names ``--bind``), a port
        is taken (``--web-port`` / ``--grpc-port``), or the Rerun SDK cannot choose the address
        it listens on (too old: it would listen on every interface).
    """
    from rerun.chunk import RrdReader

    check_listen(bind, web_port, grpc_port)  # the address, and the ports asked for
    stream = rr.RecordingStream
    relay = getattr(stream, "serve_relay", None) or stream.serve_grpc  # older SDKs: serve_grpc
    if not (_sdk_takes(relay, "bind_ip") and _sdk_takes(rr.serve_web_viewer, "bind_ip")):
        raise ViewError(f"--web: rerun-sdk {rr.__version__} cannot choose the address it "
                        "listens on (it would serve every interface); upgrade it (pip install "
                        "-U rerun-sdk), or open the recording in a viewer window")
    web_port = web_port or free_port(bind)
    grpc_port = grpc_port or free_port(bind)
    host = url_host(bind)
    page = f"http://{'*' if is_wildcard(bind) else host}:{web_port}"
    cors: dict[str, Any] = ({"cors_allow_origin": [page]}
                            if _sdk_takes(relay, "cors_allow_origin") else {})
    rec = stream(application_id=APPLICATION_ID, recording_id=_recording_id(runs) if runs else None)
    try:
        grpc_url = relay(rec, bind_ip=bind, grpc_port=grpc_port,
                         default_blueprint=blueprint(runs) if runs else layout, **cors)
        rec.send_chunks(RrdReader(path).stream())
        rec.flush()
        rr.serve_web_viewer(bind_ip=bind, web_port=web_port, open_browser=False,
                            connect_to=grpc_url)
    except RuntimeError as exc:
        rec.disconnect()
        raise ViewError(f"--web-port/--grpc-port: cannot serve the viewer ({exc})") from exc
    served_at = urllib.parse.urlsplit(grpc_url)
    proxy = urllib.parse.urlunsplit(served_at._replace(netloc=f"{host}:{grpc_port}"))
    url = f"http://{host}:{web_port}/?url={urllib.parse.quote(proxy, safe='')}"
    return WebViewer(url=url, grpc_url=grpc_url, bind=bind, web_port=web_port,
                     grpc_port=grpc_port, stream=rec)


@contextlib.contextmanager
def served(path: Path, runs: SeedRuns | None = None, **kwargs: Any) -> Iterator[WebViewer]:
    """:func:`serve_web` for the block."""
    viewer = serve_web(path, runs, **kwargs)
    try:
        yield viewer
    finally:
        viewer.close()

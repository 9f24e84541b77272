"""Rerun adapter (rerun-sdk 0.46): one run -> ``recording.rrd`` with its blueprint.

The only module of sensectl that imports ``rerun``. One explicit
``rr.RecordingStream(application_id="sensectl", recording_id=...)`` per file, never ``rr.init``
or any global/thread-local stream, and columns sent in bulk with ``send_columns`` (a few calls
per entity, in blocks of ``BLOCK_ROWS`` rows; no per-step Python loop). Two timelines:
``sim_time`` (a duration, simulation seconds) and ``step`` (the simulation step index; plan
rows carry the step they happened in).

Entity paths
------------
``map/markers``                   Points2D, static: marker positions, labelled ``m1 .. mm``
``map/paths/initial``             LineStrips2D, static: initial guess (before pre-planning)
``map/paths/preplanned``          LineStrips2D, static: path when the robot starts moving
``map/paths/final``               LineStrips2D, static: path at the end of the run
``map/truth/trail``               LineStrips2D per map frame: true positions so far (decimated
                                  prefix + the current position)
``map/truth/pose``                Arrows2D per map frame: true position and heading
``map/estimate/trail``            LineStrips2D per map frame: estimated positions so far
``map/estimate/pose``             Arrows2D per map frame: estimated position and heading
``map/estimate/covariance``       LineStrips2D per map frame: closed 3-sigma ellipse, P's
                                  position block
``map/plan/spline``               LineStrips2D per map frame: the latest planned path at or before
                                  it, 100 samples on [0, 1] (at t0 the last pre-planning row:
                                  the pre-planned path)
``map/plan/control_points``       Points2D per map frame: its control points
``map/plan/control_polygon``      LineStrips2D per map frame: the control polygon
``plots/info_lambda_min/*``       Scalars: lambda_min of P^-1, ``consistent`` and ``filter`` per
                                  step, ``predicted`` (the planner's) per plan row
``plots/info_lambda_max/*``       Scalars: the same for lambda_max
``plots/error/{x,y,theta}``       Scalars: estimate - truth (theta wrapped)
``plots/energy/{spent,budget}``   Scalars: energy spent so far and the budget E_bar
``plots/planner/cost``            Scalars per plan row (plan-row series that are all NaN, e.g.
                                  cost and predictions of ``random``, are left out)
``metadata``                      TextDocument, static: scenario, planner, seed, version, status
``__properties/sensectl``         recording property with the same key-value pairs

Map frames are the steps at ``MAP_RATE`` Hz of simulation time, and the last step: what a
viewer can show (a 2D view redraws far slower than 100 Hz of steps), at a fifth of the bytes of
drawing every step and every planner update (``plan.parquet`` keeps every row). The plots
keep every step and every plan row; the constant budget line is two rows (start and end).

Colours come from :mod:`sensectl.palette`: the planner's own colour (the same as in the
report's figures) for the plan, the reference paths, the planner's prediction and cost and the
energy spent; neutral and yellow roles for truth, estimate and markers (a dark background).

Reading back (tests): ``rerun.chunk.RrdReader(path)`` -- ``rerun.dataframe`` and
``rr.recording.load_recording`` no longer exist in 0.41 -- and ``rerun rrd verify``.
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import subprocess
import sys
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray
from rerun.error_utils import catch_and_log_exceptions

from sensectl import palette
from sensectl.recording import (
    RRD_NAME,
    RecordingError,
    atomic_output,
    covariance_ellipses,
    map_ranges,
    plan_control_points,
    recording_id,
    recording_metadata,
    sample_splines,
    time_ns,
    wrap_angle,
)
from sensectl.runresult import RunResult

__all__ = ["RecordingError", "blueprint", "folder_blueprint", "layout", "view", "write_rrd"]

FloatArray = NDArray[np.float64]

APPLICATION_ID = "sensectl"
#: Longest prefix (in vertices) of a drawn trail; older vertices are decimated to keep the file
#: O(n * TRAIL_VERTICES) instead of O(n^2).
TRAIL_VERTICES = 100
#: Rows per ``send_columns`` call (one chunk) of the map entities. ``rerun rrd verify`` (and any
#: reader that walks a chunk row by row) is quadratic in the rows of a chunk of list-valued
#: components: 1600 ellipses in one chunk take 3 s to verify, in blocks of 200 rows 0.5 s.
BLOCK_ROWS = 200
#: Rate [Hz of simulation time] of the map frames (trails, ellipse, plan): see the docstring.
MAP_RATE = 20.0
#: Length [m] of the drawn heading arrows.
ARROW_LENGTH = 0.5

# Colours (sensectl.palette): the roles; the planner's own colour for its plan, its
# predictions, its cost and the energy it spends.
_TRUTH = palette.RECORDING_TRUTH
_ESTIMATE = palette.RECORDING_ESTIMATE
_COVARIANCE = (*palette.RECORDING_ESTIMATE, 200)
_MARKER = palette.RECORDING_MARKER
_GREY = palette.RECORDING_GREY
_ERR_X, _ERR_Y, _ERR_THETA = palette.RECORDING_ERRORS


def _plan_color(result: RunResult) -> tuple[int, int, int]:
    """The run's planner colour (RGB 0-255)."""
    return palette.planner_rgb(str(result.summary.get("planner", "")))


def write_rrd(result: RunResult, path: Path, metadata: Mapping[str, str]) -> None:
    """Write one run as a Rerun recording with an embedded blueprint, atomically.

    Parameters
    ----------
    result : RunResult
        ``timeseries`` columns of shape (n,), ``plan`` columns of shape (rows,).
    path : Path
        Destination ``.rrd``; written through a temporary file in the same folder + rename.
    metadata : mapping of str to str
        Completed by :func:`sensectl.recording.recording_metadata`.
    """
    meta = recording_metadata(result, metadata)
    with atomic_output(Path(path)) as tmp:
        rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=recording_id(meta))
        try:
            # Strict for this thread only: a misuse of the SDK raises instead of warning and
            # silently dropping a column (rerun's default).
            with catch_and_log_exceptions(strict=True):
                rec.save(tmp, default_blueprint=blueprint(result))
                _log_run(rec, result, meta)
            rec.flush()
        finally:
            rec.disconnect()


class DamagedRecordingError(RecordingError):
    """``recording.rrd`` exists but does not read back (truncated, or not a Rerun file)."""


def _rrd_problem(path: Path) -> str | None:
    """Why ``path`` is not a whole Rerun recording, or ``None``: Rerun's own reader must open it
    without the warning it gives a file with no footer (a truncated one). The reader's log line
    on stderr is silenced (the caller words the problem)."""
    try:
        from rerun.chunk import RrdReader
    except ImportError:  # an SDK without the reader: let the viewer judge
        return None
    with warnings.catch_warnings(record=True) as caught, _stderr_silenced():
        warnings.simplefilter("always")
        try:
            entries = RrdReader(path).recordings()
        except Exception as exc:  # noqa: BLE001 - any failure to read is the answer
            return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if any("footer" in str(w.message) or "truncated" in str(w.message) for w in caught):
        return "truncated: it has no footer"
    if not entries:
        return "it holds no recording"
    return None


@contextlib.contextmanager
def _stderr_silenced() -> Iterator[None]:
    """Point file descriptor 2 at /dev/null for the block (native code logs there)."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def view(run_dir: Path) -> None:
    """Spawn the Rerun viewer on ``run_dir/recording.rrd`` (returns at once).

    Raises
    ------
    DamagedRecordingError
        If the file does not read back (truncated, or not a Rerun recording).
    RecordingError
        If the file is missing, if no display is available (Linux without ``DISPLAY`` or
        ``WAYLAND_DISPLAY``: the message says how to view it elsewhere or in a browser), or if
        the ``rerun`` executable cannot be found.
    """
    path = Path(run_dir) / RRD_NAME
    if not path.is_file():
        raise RecordingError(
            f"no Rerun recording at {path} (was the run made with --no-record, or not finished?)"
        )
    problem = _rrd_problem(path)
    if problem is not None:
        raise DamagedRecordingError(
            f"{path} is damaged ({problem}); to write it again, delete {Path(run_dir)} and run "
            "the command that made it again (the other runs are kept)"
        )
    if (
        platform.system() == "Linux"
        and not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")
    ):
        raise RecordingError(
            f"no display here (neither DISPLAY nor WAYLAND_DISPLAY is set), so the Rerun viewer "
            f"cannot open a window. Instead: copy {path} to a machine with a display and run "
            f"`rerun {path.name}` there; or serve it to a browser with "
            f"`rerun --web-viewer {path}` (web viewer on port 9090, data on gRPC port 9876; "
            f"over SSH forward both, e.g. `ssh -L 9090:localhost:9090 -L 9876:localhost:9876`)."
        )
    exe = _rerun_executable()
    subprocess.Popen(  # no shell: the path is one argument
        [exe, str(path)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def _rerun_executable() -> str:
    """The ``rerun`` CLI of this environment (beside the interpreter), else the one on PATH."""
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise RecordingError("the `rerun` executable was not found (pip install rerun-sdk)")
    return found


def blueprint(result: RunResult) -> rrb.Blueprint:
    """The layout the file opens with: the map beside a column of time-series plots."""
    x_range, y_range = _map_bounds(result)
    bounds = rrb.VisualBounds2D(x_range=x_range, y_range=y_range)
    return layout(bounds, has_cost=_has_cost(result))


def folder_blueprint(run_dir: Path) -> rrb.Blueprint:
    """:func:`blueprint` for a run folder's ``recording.rrd`` without the run in memory (when it
    is served to a browser): the map fits itself to what is drawn; the planner-cost plot when
    ``plan.parquet`` has a finite cost."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from sensectl import results

    has_cost = False
    with contextlib.suppress(Exception):
        cost = pq.read_table(Path(run_dir) / results.PLAN, columns=["cost"])["cost"]
        has_cost = bool(pc.any(pc.is_finite(cost)).as_py())
    return layout(None, has_cost=has_cost)


def layout(bounds: rrb.VisualBounds2D | None, *, has_cost: bool) -> rrb.Blueprint:
    """The map (``bounds``, or fitted by the viewer) and the run's metadata beside a column of
    time-series plots (the planner's cost when ``has_cost``)."""
    plots = [
        rrb.TimeSeriesView(origin="plots/info_lambda_min", name="λ_min(P⁻¹): information"),
        rrb.TimeSeriesView(origin="plots/info_lambda_max", name="λ_max(P⁻¹)"),
        rrb.TimeSeriesView(origin="plots/error", name="estimation error (estimate - truth)"),
        rrb.TimeSeriesView(origin="plots/energy", name="energy"),
    ]
    if has_cost:
        plots.append(rrb.TimeSeriesView(origin="plots/planner", name="planner cost"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="map", name="map", visual_bounds=bounds),
                rrb.TextDocumentView(origin="metadata", name="run"),
                row_shares=[6, 1],
            ),
            rrb.Vertical(*plots),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=True,
    )


# --- drawing ---------------------------------------------------------------------------------


class _Timeline:
    """Rows on both timelines: ``sim_time`` (ns, a duration) and ``step``; sends in blocks."""

    def __init__(self, rec: rr.RecordingStream, t: FloatArray, steps: NDArray[np.int64]) -> None:
        self.rec = rec
        self.t_ns = time_ns(t).astype("timedelta64[ns]")
        self.steps = np.asarray(steps, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.steps)

    def send(self, entity: str, make: Callable[[int, int], Iterable[Any]]) -> None:
        """``send_columns`` of the rows ``[a, b)`` made by ``make(a, b)``, BLOCK_ROWS at a time."""
        for a in range(0, len(self), BLOCK_ROWS):
            b = min(a + BLOCK_ROWS, len(self))
            self.rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn("sim_time", duration=self.t_ns[a:b]),
                    rr.TimeColumn("step", sequence=self.steps[a:b]),
                ],
                columns=make(a, b),
            )

    def send_arrows(self, entity: str, origins: FloatArray, vectors: FloatArray) -> None:
        """One arrow per row, ``origins`` and ``vectors`` of shape (rows, 2)."""
        self.send(
            entity,
            lambda a, b: rr.Arrows2D.columns(origins=origins[a:b], vectors=vectors[a:b]),
        )

    def send_points(self, entity: str, points: FloatArray) -> None:
        """``k`` points per row, ``points`` of shape (rows, k, 2)."""
        k = points.shape[1]
        self.send(
            entity,
            lambda a, b: rr.Points2D.columns(positions=points[a:b].reshape(-1, 2)).partition(
                np.full(b - a, k)
            ),
        )

    def send_strips(self, entity: str, vertices: FloatArray, lengths: NDArray[np.int64]) -> None:
        """One line strip per row: row i is ``vertices[offsets[i]:offsets[i + 1]]``."""
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        self.send(
            entity,
            lambda a, b: _strip_column(vertices[offsets[a] : offsets[b]], lengths[a:b]),
        )


def _log_run(rec: rr.RecordingStream, result: RunResult, meta: Mapping[str, str]) -> None:
    ts, plan = result.timeseries, result.plan
    t = np.asarray(ts["t"], dtype=np.float64)
    n = len(t)
    per_step = _Timeline(rec, t, np.arange(n))
    t_plan = np.asarray(plan["t"], dtype=np.float64)
    # A plan row happens during the last step that started at or before it.
    step_of_row = np.clip(np.searchsorted(t, t_plan + 1e-12, side="right") - 1, 0, n - 1)
    per_update = _Timeline(rec, t_plan, step_of_row)
    # The map at MAP_RATE (module docstring): each frame shows the latest plan row at or
    # before its step (at t0 the last pre-planning row: the pre-planned path).
    frames = map_frames(t)
    per_frame = _Timeline(rec, t[frames], frames)
    latest = np.searchsorted(t_plan, t[frames] + 1e-12, side="right") - 1
    planned = latest >= 0
    per_plan_frame = _Timeline(rec, t[frames[planned]], frames[planned])

    _log_metadata(rec, meta)
    _log_static_map(rec, result)
    plan_color = _plan_color(result)

    # Poses and trails, per map frame.
    for who, color, xs, ys, th in (
        ("truth", _TRUTH, ts["x"], ts["y"], ts["theta"]),
        ("estimate", _ESTIMATE, ts["x_hat"], ts["y_hat"], ts["theta_hat"]),
    ):
        xy = np.column_stack([xs, ys])
        heading = ARROW_LENGTH * np.column_stack([np.cos(th), np.sin(th)])
        per_frame.send_arrows(f"map/{who}/pose", xy[frames], heading[frames])
        rec.log(f"map/{who}/pose", rr.Arrows2D.from_fields(colors=color, radii=0.03), static=True)
        per_frame.send_strips(f"map/{who}/trail", *_trails(xy, frames))
        rec.log(
            f"map/{who}/trail", rr.LineStrips2D.from_fields(colors=color, radii=0.015), static=True
        )

    ellipses = covariance_ellipses(
        ts["x_hat"][frames], ts["y_hat"][frames], ts["P_xx"][frames], ts["P_xy"][frames],
        ts["P_yy"][frames],
    )
    per_frame.send_strips("map/estimate/covariance", *_flat(ellipses))
    rec.log(
        "map/estimate/covariance",
        rr.LineStrips2D.from_fields(
            colors=_COVARIANCE, radii=0.01, labels="3σ position covariance", show_labels=False
        ),
        static=True,
    )

    # The plan, per planner update.
    n_ctrl = result.final_ctrl.shape[0]
    ctrl = plan_control_points(plan, n_ctrl)[latest[planned]]  # (frames with a plan, N, 2)
    per_plan_frame.send_strips(
        "map/plan/spline", *_flat(sample_splines(result.knots, result.degree, ctrl))
    )
    rec.log("map/plan/spline", rr.LineStrips2D.from_fields(colors=plan_color, radii=0.02),
            static=True)
    per_plan_frame.send_points("map/plan/control_points", ctrl)
    rec.log(
        "map/plan/control_points", rr.Points2D.from_fields(colors=plan_color, radii=0.08),
        static=True,
    )
    per_plan_frame.send_strips("map/plan/control_polygon", *_flat(ctrl))
    rec.log(
        "map/plan/control_polygon",
        rr.LineStrips2D.from_fields(colors=(*plan_color, 110), radii=0.008),
        static=True,
    )

    # Time series (one list<f64> per row: cheap to read back, sent whole).
    err_theta = wrap_angle(ts["theta_hat"] - ts["theta"])
    ends = np.unique([0, n - 1]) if n else np.zeros(0, dtype=np.int64)  # a constant: 2 rows
    per_end = _Timeline(rec, t[ends], ends)
    series: list[tuple[str, str, tuple[int, int, int], Any, _Timeline]] = []
    for which in ("min", "max"):
        series += [
            (f"plots/info_lambda_{which}/consistent", f"λ_{which}(P⁻¹) consistent", _TRUTH,
             ts[f"info_lambda_{which}"], per_step),
            (f"plots/info_lambda_{which}/filter", f"λ_{which}(P⁻¹) filter", _ESTIMATE,
             ts[f"filter_info_lambda_{which}"], per_step),
            (f"plots/info_lambda_{which}/predicted", f"λ_{which} predicted by the planner",
             plan_color, plan[f"pred_lambda_{which}"], per_update),
        ]  # fmt: skip
    series += [
        ("plots/error/x", "x̂ − x [m]", _ERR_X, ts["x_hat"] - ts["x"], per_step),
        ("plots/error/y", "ŷ − y [m]", _ERR_Y, ts["y_hat"] - ts["y"], per_step),
        ("plots/error/theta", "θ̂ − θ [rad]", _ERR_THETA, err_theta, per_step),
        ("plots/energy/spent", "energy spent", plan_color, ts["energy"], per_step),
        ("plots/energy/budget", "budget Ē", _GREY, np.full(len(ends), float(result.energy_budget)),
         per_end),
    ]  # fmt: skip
    if _has_cost(result):
        series.append(("plots/planner/cost", "planner cost", plan_color, plan["cost"],
                       per_update))
    for entity, name, color, values, timeline in series:
        values = np.asarray(values, dtype=np.float64)
        if timeline is per_update and not np.isfinite(values).any():
            continue  # e.g. the predictions of the random planner
        rec.send_columns(
            entity,
            indexes=[
                rr.TimeColumn("sim_time", duration=timeline.t_ns),
                rr.TimeColumn("step", sequence=timeline.steps),
            ],
            columns=rr.Scalars.columns(scalars=values),
        )
        rec.log(entity, rr.SeriesLines(names=name, colors=color), static=True)


def _log_metadata(rec: rr.RecordingStream, meta: Mapping[str, str]) -> None:
    rec.send_recording_name(f"{meta['scenario']} / {meta['planner']} / seed {meta['seed']}")
    rec.send_property("sensectl", rr.AnyValues(**cast(dict[str, Any], dict(meta))))
    table = "\n".join(f"| {k} | {v} |" for k, v in meta.items())
    rec.log(
        "metadata",
        rr.TextDocument(f"| key | value |\n|---|---|\n{table}\n", media_type=rr.MediaType.MARKDOWN),
        static=True,
    )


#: The map's top-level entities. Rerun's 2D views draw y downwards (image coordinates): each is
#: mirrored so that y points up, as in the report's figures (hovered values stay the true ones).
MAP_PARTS = ("map/markers", "map/paths", "map/truth", "map/estimate", "map/plan")


def mirror_map(rec: rr.RecordingStream, parts: Sequence[str]) -> None:
    """Mirror the map's top-level entities ``parts`` (y -> -y) so that y points up."""
    for part in parts:
        rec.log(part, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)


def _log_static_map(rec: rr.RecordingStream, result: RunResult) -> None:
    mirror_map(rec, MAP_PARTS)
    markers = np.asarray(result.markers, dtype=np.float64).reshape(-1, 2)
    rec.log(
        "map/markers",
        rr.Points2D(
            markers,
            radii=0.15,
            colors=_MARKER,
            labels=[f"m{i + 1}" for i in range(len(markers))],
        ),
        static=True,
    )
    plan_color = _plan_color(result)
    for name, ctrl, color in (
        ("initial", result.initial_ctrl, (*_GREY, 160)),
        ("preplanned", result.preplanned_ctrl, (*plan_color, 140)),
        ("final", result.final_ctrl, (*plan_color, 255)),
    ):
        rec.log(
            f"map/paths/{name}",
            rr.LineStrips2D(
                [sample_splines(result.knots, result.degree, ctrl)],
                radii=0.012,
                colors=color,
                labels=f"{name} path",
                show_labels=False,  # shown on hover
            ),
            static=True,
        )


def last_of_equal_times(t: FloatArray) -> NDArray[np.int64]:
    """Indices of the rows not followed by a row of the same time (t non-decreasing)."""
    t = np.asarray(t, dtype=np.float64)
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.append(t[1:] != t[:-1], True)).astype(np.int64)


def map_frames(t: FloatArray, rate: float = MAP_RATE) -> NDArray[np.int64]:
    """Steps drawn on the map: every ``round(1 / (rate dt))``-th step from 0, and the last.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Step times [s] (the step dt is their median spacing).

    Returns
    -------
    ndarray, shape (frames,)
        Increasing step indices (empty when ``n == 0``).
    """
    n = len(t)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    every = max(1, round(1.0 / (rate * dt))) if dt > 0 else 1
    return np.unique(np.append(np.arange(0, n, every), n - 1)).astype(np.int64)


def _trails(
    xy: FloatArray, rows: NDArray[np.int64] | None = None
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Vertices of the trail at the steps ``rows`` (default: every step), flattened: the row of
    step i is ``xy[0:i:d]`` then ``xy[i]``.

    ``d = ceil(n / TRAIL_VERTICES)``, so each row has at most ``TRAIL_VERTICES + 1`` vertices.

    Returns
    -------
    vertices : ndarray, shape (sum(lengths), 2)
    lengths : ndarray, shape (len(rows),)
    """
    n = len(xy)
    d = max(1, -(-n // TRAIL_VERTICES))
    rows = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
    lengths = -(-rows // d) + 1  # ceil(i / d) decimated vertices, then the current one
    starts = np.cumsum(lengths) - lengths
    k = np.repeat(np.arange(len(rows)), lengths)  # the output row of each vertex
    pos = np.arange(int(lengths.sum())) - starts[k]
    idx = np.where(pos == lengths[k] - 1, rows[k], pos * d)
    return xy[idx], lengths.astype(np.int64)


def _flat(strips: FloatArray) -> tuple[FloatArray, NDArray[np.int64]]:
    """Equal-length strips, shape (rows, m, 2) -> (vertices (rows * m, 2), lengths (rows,))."""
    rows, m = strips.shape[:2]
    return strips.reshape(-1, 2), np.full(rows, m, dtype=np.int64)


def _strip_column(vertices: FloatArray, lengths: NDArray[np.int64]) -> rr.ComponentColumnList:
    """One variable-length line strip per row, built as one Arrow array (no per-row Python).

    Parameters
    ----------
    vertices : ndarray, shape (sum(lengths), 2)
    lengths : ndarray, shape (rows,)
        Vertices of each row's strip.
    """
    strip_type = rr.components.LineStrip2D.arrow_type()  # list<fixed_size_list<float32, 2>>
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]), type=pa.int32())
    flat = pa.array(np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1))
    points = pa.FixedSizeListArray.from_arrays(flat, type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(offsets, points, type=strip_type)
    return rr.LineStrips2D.columns(strips=strips)  # an Arrow array of the exact type is taken as is


def _has_cost(result: RunResult) -> bool:
    cost = result.plan.get("cost")
    return cost is not None and bool(np.isfinite(np.asarray(cost, dtype=np.float64)).any())


def _map_bounds(result: RunResult) -> tuple[tuple[float, float], tuple[float, float]]:
    """The map's ranges (:func:`~sensectl.recording.map_ranges`, y mirrored) covering markers,
    trajectories and every drawn path."""
    ts = result.timeseries
    return map_ranges([
        np.asarray(result.markers, dtype=np.float64).reshape(-1, 2),
        np.column_stack([ts["x"], ts["y"]]),
        np.column_stack([ts["x_hat"], ts["y_hat"]]),
        np.asarray(result.initial_ctrl, dtype=np.float64),
        np.asarray(result.final_ctrl, dtype=np.float64),
    ])

"""Rerun adapter (rerun-sdk 0.46): one run -> ``recording.rrd`` with its blueprint.

The only module of sensectl that imports ``rerun``. One explicit
``rr.RecordingStream(application_id="sensectl", recording_id=...)`` per file, never ``rr.init``
or any global/thread-local stream, and columns sent in bulk with ``send_columns`` (a few calls
per entity, in blocks of ``BLOCK_ROWS`` rows; no per-step Python loop). Two timelines:
``sim_time`` (a duration, simulation seconds) and ``step`` (the simulation step index); every
row is at a step (a plan row is drawn at the map frames that show it).

Entity paths
------------
Each map entity holds every archetype of its part (they share its time columns) and is mirrored
(``MIRROR_SCALE``) in its one static chunk, with its style:

``map/markers``             Points2D, static: the known markers' positions, labelled ``m1 .. mm``
                            (an estimated marker is drawn as a landmark instead)
``map/paths``               LineStrips2D, static: three strips, the initial guess (before
                            pre-planning), the path when the robot starts moving, the path at
                            the end of the run (labels on hover)
``map/truth``               per map frame: Arrows2D, the true position and heading;
                            LineStrips2D, the true positions so far (decimated prefix + the
                            current position)
``map/estimate``            per map frame: Arrows2D, the estimated position and heading;
                            LineStrips2D, two strips: the estimated positions so far, the
                            closed 3-sigma ellipse of P's position block (``ELLIPSE_POINTS``)
``map/plan``                per map frame: LineStrips2D, two strips: the latest planned path
                            at or before it (``SPLINE_SAMPLES`` on [0, 1]; at t0 the last
                            pre-planning row, the pre-planned path) and its control polygon;
                            Points2D, its control points
``map/landmarks/truth``     only for a run with estimated markers (active SLAM), static:
                            LineStrips2D, a cross per landmark (``LANDMARK_CROSS``) at its true
                            position; Points2D, a dot there labelled ``m<i> (true)``; each
                            landmark in its colour (:data:`~sensectl.palette.LANDMARK_COLORS`)
``map/landmarks/estimate``  with it, per map frame: Points2D, the k estimated positions
                            (labels on hover); LineStrips2D, 2k strips: the estimates of each
                            landmark so far (as the robot's trail, ``LANDMARK_TRAIL_VERTICES``),
                            then the closed 3-sigma ellipse of each landmark's P
                            (``ELLIPSE_POINTS``)
``plots/info_lambda_min/estimate``
                            Scalars per step: lambda_min of the consistent P^-1 and, where it
                            differs (:func:`filter_rows`: OG's), of the filter's own P^-1
``plots/info_lambda_min/predicted``
                            Scalars per map frame: the planner's prediction in the latest plan
                            row at or before it
``plots/info_lambda_max/*`` the same for lambda_max
``plots/error/estimate``    Scalars per step, three series: x, y, theta of estimate - truth
                            (theta wrapped)
``plots/energy/spent``      Scalars per step, two series: energy spent so far, the budget E_bar
``plots/planner/cost``      Scalars per map frame, as the predictions (plan-row series that are
                            all NaN, e.g. cost and predictions of ``random``, are left out)
``plots/landmarks/error``   with the landmarks, Scalars per step, k series: |l_hat - l| [m]
``plots/landmarks/sigma``   Scalars per step, k series: sqrt(lambda_max) of each landmark's P [m]
                            (the standard deviation along its ellipse's major axis; the
                            ellipse's semi-major axis is three times it)
``metadata``                TextDocument, static: scenario, planner, seed, version, status
``__properties/sensectl``   recording property with the same key-value pairs

A plot is one entity per view and rate: its series side by side in one multi-value Scalars row,
their names and colours in one static SeriesLines (a series missing from a row is a gap in its
line).

Rates and sizes
---------------
A Table I run (~1050 steps, ~1050 plan rows) takes ~0.4 MB instead of ~0.8 MB. What costs:
every chunk ~1.5 kB of Arrow schema plus ~1.2 kB in the file's footer (its chunk index; the
blueprint alone is 22 chunks, ~65 kB), hence few entities, each one chunk for a Table I run
(``BLOCK_ROWS`` rows per chunk); and every row ~20 bytes of row id and two time columns besides
its values, hence few rows:

- Map frames are the steps at ``MAP_RATE`` Hz of simulation time, and the last step: what a
  viewer can show (a 2D view redraws far slower than 100 Hz of steps), at a fifth of the bytes
  of drawing every step and every planner update.
- The plan-row series (predictions, cost) are drawn at the map frames, as the map's plan:
  ``plan.parquet`` keeps every row.
- The plots are *decimated* (needed for the size: the per-step series alone took ~140 kB),
  losslessly to the eye: :func:`~sensectl.recording.simplify.simplify` leaves out the rows
  that the straight line between their kept neighbours draws within its ``PLOT_TOLERANCE`` of
  the series' range (a pixel of a plot 1000 pixels high). The smooth series (information,
  energy, the constant budget) keep a tenth of their rows or fewer, the noisy estimation errors
  and predictions nearly all. Every drawn value is the table's, bit for bit, at the step it is
  drawn at.
- The filter's own information is drawn only where it differs from the consistent one (bit for
  bit equal for every planner but OG).
- Estimated landmarks (active SLAM) add ~0.26 MB to a run of ~1050 steps with three of them,
  mostly their ellipses (float32 vertices compress poorly) and the noisy error plot.

Colours come from :mod:`sensectl.palette`: the planner's own colour (the same as in the
report's figures) for the plan, the reference paths, the planner's prediction and cost and the
energy spent; neutral and gold roles for truth, estimate and markers (legible on a dark and a
light background); each estimated landmark its own colour
(:data:`~sensectl.palette.LANDMARK_COLORS`) on the map and in its plots.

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
    recording_id,
    recording_metadata,
    sample_splines,
    time_ns,
    wrap_angle,
)
from sensectl.recording.simplify import as_columns, simplify
from sensectl.runresult import RunResult

__all__ = ["RecordingError", "blueprint", "folder_blueprint", "layout", "view", "write_rrd"]

#: Makes the columns of the rows ``[a, b)`` of one entity (:meth:`_Timeline.send`).
Columns = Callable[[int, int], Iterable[Any]]

APPLICATION_ID = "sensectl"
#: Longest prefix (in vertices) of a drawn trail; older vertices are decimated to keep the file
#: O(n * TRAIL_VERTICES) instead of O(n^2).
TRAIL_VERTICES = 100
#: Rows per ``send_columns`` call (one chunk) of the map entities. ``rerun rrd verify`` (and any
#: reader that walks a chunk row by row) is quadratic in the rows of a chunk of list-valued
#: components: 1600 ellipses in one chunk take 3 s to verify, in blocks of 200 rows 0.5 s. At
#: least the ~210 map frames of a Table I run (~10 s at MAP_RATE): one chunk each (~3 kB saved).
BLOCK_ROWS = 256
#: Rate [Hz of simulation time] of the map frames (trails, ellipse, plan): see the docstring.
MAP_RATE = 20.0
#: Length [m] of the drawn heading arrows.
ARROW_LENGTH = 0.5
#: Half the length [m] of each arm of the cross drawn at a landmark's true position.
LANDMARK_CROSS = 0.25
#: Radii in UI points (pixels at 100 % scaling) instead of metres: a fixed size on screen.
_UI_POINTS = rr.components.Radius.ui_points
#: Longest prefix (in vertices) of a landmark's drawn trail of estimates: it moves little after
#: its first sightings. (The file hardly depends on it -- the prefixes repeat and compress --
#: but a reader holds each chunk whole: at TRAIL_VERTICES its chunk would be ~1.7x larger.)
LANDMARK_TRAIL_VERTICES = 25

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
    return layout(bounds, has_cost=_has_cost(result),
                  has_landmarks=bool(landmark_numbers(result.timeseries)))


def folder_blueprint(run_dir: Path) -> rrb.Blueprint:
    """:func:`blueprint` for a run folder's ``recording.rrd`` without the run in memory (when it
    is served to a browser): the map fits itself to what is drawn; the planner-cost plot when
    ``plan.parquet`` has a finite cost; the landmarks' plot when ``timeseries.parquet`` has
    estimated markers' columns."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from sensectl import results

    has_cost = has_landmarks = False
    with contextlib.suppress(Exception):
        cost = pq.read_table(Path(run_dir) / results.PLAN, columns=["cost"])["cost"]
        has_cost = bool(pc.any(pc.is_finite(cost)).as_py())
    with contextlib.suppress(Exception):
        names = pq.read_schema(Path(run_dir) / results.TIMESERIES).names
        has_landmarks = bool(landmark_numbers(names))
    return layout(None, has_cost=has_cost, has_landmarks=has_landmarks)


def layout(
    bounds: rrb.VisualBounds2D | None, *, has_cost: bool, has_landmarks: bool = False
) -> rrb.Blueprint:
    """The map (``bounds``, or fitted by the viewer) and the run's metadata beside a column of
    time-series plots (the planner's cost when ``has_cost``, the estimated landmarks' error and
    uncertainty when ``has_landmarks``)."""
    plots = [
        rrb.TimeSeriesView(origin="plots/info_lambda_min", name="λ_min(P⁻¹): information"),
        rrb.TimeSeriesView(origin="plots/info_lambda_max", name="λ_max(P⁻¹)"),
        rrb.TimeSeriesView(origin="plots/error", name="estimation error (estimate - truth)"),
        rrb.TimeSeriesView(origin="plots/energy", name="energy"),
    ]
    if has_cost:
        plots.append(rrb.TimeSeriesView(origin="plots/planner", name="planner cost"))
    if has_landmarks:
        # The legend where the curves are not: they start at the prior's ~1 m and fall.
        plots.append(rrb.TimeSeriesView(origin="plots/landmarks",
                                        name="landmarks: error |l̂ − l| and √λ_max(P) [m]",
                                        plot_legend=rrb.Corner2D.RightTop))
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
        self.t = np.asarray(t, dtype=np.float64)
        self.t_ns = time_ns(t).astype("timedelta64[ns]")
        self.steps = np.asarray(steps, dtype=np.int64)

    def rows(self, index: NDArray[np.int64]) -> _Timeline:
        """The rows ``index`` of this timeline."""
        return _Timeline(self.rec, self.t[index], self.steps[index])

    def __len__(self) -> int:
        return len(self.steps)

    def indexes(self, a: int = 0, b: int | None = None) -> list[rr.TimeColumn]:
        """The time columns of the rows ``[a, b)`` (default: every row)."""
        return [
            rr.TimeColumn("sim_time", duration=self.t_ns[a:b]),
            rr.TimeColumn("step", sequence=self.steps[a:b]),
        ]

    def send(self, entity: str, *makes: Columns) -> None:
        """One ``send_columns`` per ``BLOCK_ROWS`` rows ``[a, b)``, of the columns every
        ``make(a, b)`` makes (the archetypes of one entity share its time columns)."""
        for a in range(0, len(self), BLOCK_ROWS):
            b = min(a + BLOCK_ROWS, len(self))
            columns = [column for make in makes for column in make(a, b)]
            self.rec.send_columns(entity, indexes=self.indexes(a, b), columns=columns)


def _arrows(origins: FloatArray, vectors: FloatArray) -> Columns:
    """One arrow per row, ``origins`` and ``vectors`` of shape (rows, 2)."""
    return lambda a, b: rr.Arrows2D.columns(origins=origins[a:b], vectors=vectors[a:b])


def _points(points: FloatArray) -> Columns:
    """``k`` points per row, ``points`` of shape (rows, k, 2)."""
    k = points.shape[1]
    return lambda a, b: rr.Points2D.columns(positions=points[a:b].reshape(-1, 2)).partition(
        np.full(b - a, k, dtype=np.int32)
    )


def _strips(*parts: tuple[FloatArray, NDArray[np.int64]]) -> Columns:
    """``len(parts)`` line strips per row, in the order of ``parts``.

    Parameters
    ----------
    *parts : (vertices, lengths)
        One strip per row each: ``lengths`` of shape (rows,), ``vertices`` of shape
        (sum(lengths), 2), row i's strip following row i - 1's.
    """
    vertices, lengths = _interleave(parts)  # (rows * m strips): row-major
    m = len(parts)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return lambda a, b: _strip_column(
        vertices[offsets[a * m] : offsets[b * m]], lengths[a * m : b * m], per_row=m
    )


def _interleave(
    parts: Sequence[tuple[FloatArray, NDArray[np.int64]]],
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Strips of ``m = len(parts)`` kinds, row-major: row i's strip of each part in turn.

    Returns
    -------
    vertices : ndarray, shape (sum(lengths), 2)
    lengths : ndarray, shape (rows * m,)
        Strip ``i * m + j`` is row i's strip of part j.
    """
    lengths = np.stack([np.asarray(n, dtype=np.int64) for _, n in parts], axis=1)  # (rows, m)
    if lengths.shape[1] == 1:
        return np.asarray(parts[0][0], dtype=np.float64), lengths.reshape(-1)
    # Where each strip starts in the concatenation of the parts' vertices.
    bases = np.cumsum([0, *(len(v) for v, _ in parts)])[:-1]
    starts = np.stack(
        [base + np.cumsum(n) - n for base, n in zip(bases, lengths.T, strict=True)], axis=1
    ).reshape(-1)
    flat = lengths.reshape(-1)
    out_starts = np.cumsum(flat) - flat
    index = np.repeat(starts - out_starts, flat) + np.arange(int(flat.sum()))
    every = np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1, 2) for v, _ in parts])
    return every[index], flat


def _log_run(rec: rr.RecordingStream, result: RunResult, meta: Mapping[str, str]) -> None:
    ts, plan = result.timeseries, result.plan
    t = np.asarray(ts["t"], dtype=np.float64)
    n = len(t)
    per_step = _Timeline(rec, t, np.arange(n))
    t_plan = np.asarray(plan["t"], dtype=np.float64)
    # The map at MAP_RATE (module docstring): each frame shows the latest plan row at or
    # before its step (at t0 the last pre-planning row: the pre-planned path).
    frames = map_frames(t)
    per_frame = _Timeline(rec, t[frames], frames)
    latest = np.searchsorted(t_plan, t[frames] + 1e-12, side="right") - 1
    planned = latest >= 0
    per_plan_frame = _Timeline(rec, t[frames[planned]], frames[planned])

    _log_metadata(rec, meta)
    plan_color = _plan_color(result)
    marks = landmarks(ts)
    _log_static_map(rec, result, plan_color, marks)

    # Per map frame: the poses and trails, the estimate's covariance ellipse, the plan.
    def pose(xs: FloatArray, ys: FloatArray, th: FloatArray) -> tuple[FloatArray, FloatArray]:
        heading = ARROW_LENGTH * np.column_stack([np.cos(th), np.sin(th)])
        return np.column_stack([xs, ys]), heading

    xy, heading = pose(ts["x"], ts["y"], ts["theta"])
    per_frame.send("map/truth", _arrows(xy[frames], heading[frames]), _strips(_trails(xy, frames)))
    xy, heading = pose(ts["x_hat"], ts["y_hat"], ts["theta_hat"])
    ellipses = covariance_ellipses(
        ts["x_hat"][frames], ts["y_hat"][frames], ts["P_xx"][frames], ts["P_xy"][frames],
        ts["P_yy"][frames],
    )  # fmt: skip
    per_frame.send(
        "map/estimate",
        _arrows(xy[frames], heading[frames]),
        _strips(_trails(xy, frames), _flat(ellipses)),
    )
    n_ctrl = result.final_ctrl.shape[0]
    ctrl = plan_control_points(plan, n_ctrl)[latest[planned]]  # (frames with a plan, N, 2)
    splines = sample_splines(result.knots, result.degree, ctrl)
    per_plan_frame.send("map/plan", _strips(_flat(splines), _flat(ctrl)), _points(ctrl))
    if len(marks):
        _log_landmarks(per_frame, marks, frames)

    # Time series (module docstring): one entity per plot and rate, its series side by side in
    # each row (one list<f64> per row: cheap to read back), the rows simplify() keeps.
    for which in ("min", "max"):
        consistent = np.asarray(ts[f"info_lambda_{which}"], dtype=np.float64)
        own = np.asarray(ts[f"filter_info_lambda_{which}"], dtype=np.float64)
        drawn = filter_rows(consistent, own)
        _send_series(
            rec, f"plots/info_lambda_{which}/estimate", per_step,
            np.column_stack([consistent, own]),
            [f"λ_{which}(P⁻¹) consistent", f"λ_{which}(P⁻¹) filter"], [_TRUTH, _ESTIMATE],
            drawn=np.column_stack([np.ones(n, dtype=bool), drawn]),
        )  # fmt: skip
        if _has_finite(plan, f"pred_lambda_{which}"):
            _send_series(
                rec, f"plots/info_lambda_{which}/predicted", per_plan_frame,
                np.asarray(plan[f"pred_lambda_{which}"], dtype=np.float64)[latest[planned]],
                [f"λ_{which} predicted by the planner"], [plan_color],
            )  # fmt: skip
    err_theta = wrap_angle(ts["theta_hat"] - ts["theta"])
    _send_series(
        rec, "plots/error/estimate", per_step,
        np.column_stack([ts["x_hat"] - ts["x"], ts["y_hat"] - ts["y"], err_theta]),
        ["x̂ − x [m]", "ŷ − y [m]", "θ̂ − θ [rad]"], [_ERR_X, _ERR_Y, _ERR_THETA],
    )  # fmt: skip
    _send_series(
        rec, "plots/energy/spent", per_step,
        np.column_stack([ts["energy"], np.full(n, float(result.energy_budget))]),
        ["energy spent", "budget Ē"], [plan_color, _GREY],
    )  # fmt: skip
    if _has_cost(result):
        _send_series(
            rec, "plots/planner/cost", per_plan_frame,
            np.asarray(plan["cost"], dtype=np.float64)[latest[planned]], ["planner cost"],
            [plan_color],
        )  # fmt: skip
    if len(marks):
        _send_series(rec, "plots/landmarks/error", per_step, marks.error(),
                     [f"{label} |l̂ − l|" for label in marks.labels], marks.colors)
        _send_series(rec, "plots/landmarks/sigma", per_step, marks.sigma_max(),
                     [f"{label} √λ_max(P)" for label in marks.labels],
                     [(*c, 130) for c in marks.colors])


def _log_landmarks(per_frame: _Timeline, marks: Landmarks, frames: NDArray[np.int64]) -> None:
    """``map/landmarks/estimate`` at the map frames ``frames`` (shape (frames,)): the k current
    estimates, each one's trail (:func:`_trails`) and 3-sigma ellipse."""
    k = len(marks)
    estimate = marks.estimate[frames]  # (frames, k, 2)
    trails = [_trails(marks.estimate[:, j], frames, LANDMARK_TRAIL_VERTICES) for j in range(k)]
    ellipses = marks.ellipses(frames)  # (frames, k, ELLIPSE_POINTS + 1, 2)
    per_frame.send(
        "map/landmarks/estimate",
        _points(estimate),
        _strips(*trails, *(_flat(ellipses[:, j]) for j in range(k))),
    )


def filter_rows(consistent: FloatArray, own: FloatArray) -> NDArray[np.bool_]:
    """The steps at which the filter's own information is drawn beside the consistent one.

    Where the two differ bit for bit (OG's filter ignores the process noise: nearly every
    step), and then also the first step: the viewer takes a plot's number of series from its
    first row. None when they are equal at every step (every other planner: the line would
    hide under the consistent one).

    Parameters
    ----------
    consistent, own : ndarray, shape (n,)
        ``info_lambda_*`` and ``filter_info_lambda_*``.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    a = np.ascontiguousarray(consistent, dtype=np.float64).view(np.int64)
    b = np.ascontiguousarray(own, dtype=np.float64).view(np.int64)
    drawn: NDArray[np.bool_] = a != b
    if drawn.any():
        drawn[0] = True
    return drawn


def _send_series(
    rec: rr.RecordingStream,
    entity: str,
    timeline: _Timeline,
    values: FloatArray,
    names: Sequence[str],
    colors: Sequence[tuple[int, ...]],
    drawn: NDArray[np.bool_] | None = None,
) -> None:
    """One plot entity: ``k`` series side by side, at the rows of ``timeline`` that
    :func:`simplify` keeps; its names and colours static.

    Parameters
    ----------
    values : ndarray, shape (rows,) or (rows, k)
    names, colors : sequence, length k
        The series' legend names and colours; a series drawn at no row is left out of both.
    drawn : ndarray of bool, shape (rows, k), optional
        Where each series is drawn (default: everywhere); a row holds the first
        ``drawn[i].sum()`` series (series j drawn implies j - 1 drawn), a series missing from a
        row is a gap in its line.
    """
    values = as_columns(values)
    kept = simplify(timeline.t, values)
    shown = timeline.rows(kept)
    mask = np.ones(values.shape, dtype=bool) if drawn is None else np.asarray(drawn, dtype=bool)
    mask = mask[kept]
    column = rr.Scalars.columns(scalars=values[kept][mask]).partition(
        mask.sum(axis=1).astype(np.int32)
    )
    rec.send_columns(entity, indexes=shown.indexes(), columns=column)
    k = max(1, int(mask.any(axis=0).sum()))
    rec.log(entity, rr.SeriesLines(names=list(names[:k]), colors=list(colors[:k])), static=True)


def _log_metadata(rec: rr.RecordingStream, meta: Mapping[str, str]) -> None:
    rec.send_recording_name(f"{meta['scenario']} / {meta['planner']} / seed {meta['seed']}")
    rec.send_property("sensectl", rr.AnyValues(**cast(dict[str, Any], dict(meta))))
    table = "\n".join(f"| {k} | {v} |" for k, v in meta.items())
    rec.log(
        "metadata",
        rr.TextDocument(f"| key | value |\n|---|---|\n{table}\n", media_type=rr.MediaType.MARKDOWN),
        static=True,
    )


#: Rerun's 2D views draw y downwards (image coordinates): each of the map's entities is mirrored
#: (y -> -y) so that y points up, as in the report's figures (hovered values stay the true ones).
MIRROR_SCALE = (1.0, -1.0, 1.0)


def mirror_map(rec: rr.RecordingStream, parts: Sequence[str]) -> None:
    """Mirror the map's top-level entities ``parts`` (y -> -y) so that y points up."""
    for part in parts:
        rec.log(part, rr.Transform3D(scale=MIRROR_SCALE), static=True)


def _log_static_map(
    rec: rr.RecordingStream,
    result: RunResult,
    plan_color: tuple[int, int, int],
    marks: Landmarks,
) -> None:
    """The map's static part: one chunk per entity, its mirror (:data:`MIRROR_SCALE`) with its
    static data or the style of its per-frame rows."""
    mirror = rr.Transform3D(scale=MIRROR_SCALE)
    markers, labels = known_markers(result.markers, marks.numbers)
    rec.log("map/markers", mirror, rr.Points2D(markers, radii=0.15, colors=_MARKER, labels=labels),
            static=True)  # fmt: skip
    if len(marks):
        _log_static_landmarks(rec, marks)
    paths = [result.initial_ctrl, result.preplanned_ctrl, result.final_ctrl]
    rec.log(
        "map/paths",
        mirror,
        rr.LineStrips2D(
            list(sample_splines(result.knots, result.degree, np.stack(paths))),
            radii=0.012,
            colors=[(*_GREY, 160), (*plan_color, 140), (*plan_color, 255)],
            labels=["initial path", "preplanned path", "final path"],
            show_labels=False,  # shown on hover
        ),
        static=True,
    )
    rec.log(
        "map/truth",
        mirror,
        rr.Arrows2D.from_fields(colors=_TRUTH, radii=0.03),
        rr.LineStrips2D.from_fields(colors=_TRUTH, radii=0.015),
        static=True,
    )
    rec.log(
        "map/estimate",
        mirror,
        rr.Arrows2D.from_fields(colors=_ESTIMATE, radii=0.03),
        rr.LineStrips2D.from_fields(
            colors=[_ESTIMATE, _COVARIANCE], radii=[0.015, 0.01],
            labels=["estimated positions", "3σ position covariance"], show_labels=False,
        ),
        static=True,
    )  # fmt: skip
    rec.log(
        "map/plan",
        mirror,
        rr.LineStrips2D.from_fields(
            colors=[plan_color, (*plan_color, 110)], radii=[0.02, 0.008],
            labels=["planned path", "control polygon"], show_labels=False,
        ),
        rr.Points2D.from_fields(colors=plan_color, radii=0.08),
        static=True,
    )  # fmt: skip


def _log_static_landmarks(rec: rr.RecordingStream, marks: Landmarks) -> None:
    """``map/landmarks/truth`` (a labelled cross at each true position) and the style of
    ``map/landmarks/estimate``, each landmark in its colour."""
    mirror = rr.Transform3D(scale=MIRROR_SCALE)
    colors, k = marks.colors, len(marks)
    arms = LANDMARK_CROSS * np.array([[[-1.0, -1.0], [1.0, 1.0]], [[-1.0, 1.0], [1.0, -1.0]]])
    crosses = [truth + arm for truth in marks.truth for arm in arms]  # two strips a landmark
    # Dots and lines of a fixed size on screen (UI points): legible zoomed out and in, where
    # a landmark's last ellipse (~0.2 m) is as small as a dot of the robot's scale.
    rec.log(
        "map/landmarks/truth",
        mirror,
        rr.LineStrips2D(crosses, radii=_UI_POINTS(1.25), colors=[c for c in colors for _ in arms]),
        rr.Points2D(marks.truth, radii=_UI_POINTS(2.5), colors=colors,
                    labels=[f"{label} (true)" for label in marks.labels]),
        static=True,
    )  # fmt: skip
    rec.log(
        "map/landmarks/estimate",
        mirror,
        rr.Points2D.from_fields(colors=colors, radii=_UI_POINTS(4.0),
                                labels=[f"{label} estimate" for label in marks.labels],
                                show_labels=False),
        rr.LineStrips2D.from_fields(
            colors=[*((*c, 150) for c in colors), *((*c, 220) for c in colors)],
            radii=_UI_POINTS([0.75] * k + [1.0] * k),
            labels=[*(f"{label}: estimates so far" for label in marks.labels),
                    *(f"{label}: 3σ covariance" for label in marks.labels)],
            show_labels=False,
        ),
        static=True,
    )  # fmt: skip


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
    xy: FloatArray, rows: NDArray[np.int64] | None = None, vertices: int = TRAIL_VERTICES
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Vertices of the trail at the steps ``rows`` (default: every step), flattened: the row of
    step i is ``xy[0:i:d]`` then ``xy[i]``.

    ``d = ceil(n / vertices)``, so each row has at most ``vertices + 1`` vertices.

    Returns
    -------
    vertices : ndarray, shape (sum(lengths), 2)
    lengths : ndarray, shape (len(rows),)
    """
    n = len(xy)
    d = max(1, -(-n // vertices))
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


def _strip_column(
    vertices: FloatArray, lengths: NDArray[np.int64], per_row: int = 1
) -> rr.ComponentColumnList:
    """``per_row`` variable-length line strips per row, built as one Arrow array (no per-row
    Python).

    Parameters
    ----------
    vertices : ndarray, shape (sum(lengths), 2)
    lengths : ndarray, shape (rows * per_row,)
        Vertices of each strip, row by row.
    """
    strip_type = rr.components.LineStrip2D.arrow_type()  # list<fixed_size_list<float32, 2>>
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]), type=pa.int32())
    flat = pa.array(np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1))
    points = pa.FixedSizeListArray.from_arrays(flat, type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(offsets, points, type=strip_type)
    column = rr.LineStrips2D.columns(strips=strips)  # an Arrow array of the exact type: as is
    if per_row == 1:
        return column
    return column.partition(np.full(len(lengths) // per_row, per_row, dtype=np.int32))


def _has_finite(columns: Mapping[str, Any], key: str) -> bool:
    """Whether ``columns[key]`` exists and has a finite value (else its plot is left out)."""
    values = columns.get(key)
    return values is not None and bool(np.isfinite(np.asarray(values, dtype=np.float64)).any())


def _has_cost(result: RunResult) -> bool:
    return _has_finite(result.plan, "cost")


def _map_bounds(result: RunResult) -> tuple[tuple[float, float], tuple[float, float]]:
    """The map's ranges (:func:`~sensectl.recording.map_ranges`, y mirrored) covering markers,
    trajectories, every drawn path and the estimated landmarks (true positions, estimates,
    final ellipses)."""
    ts = result.timeseries
    marks = landmarks(ts)
    return map_ranges([
        np.asarray(result.markers, dtype=np.float64).reshape(-1, 2),
        np.column_stack([ts["x"], ts["y"]]),
        np.column_stack([ts["x_hat"], ts["y_hat"]]),
        np.asarray(result.initial_ctrl, dtype=np.float64),
        np.asarray(result.final_ctrl, dtype=np.float64),
        marks.truth,
        marks.estimate,
        marks.ellipses(slice(-1, None)),
    ])

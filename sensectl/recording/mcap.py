"""MCAP adapter for Foxglove (mcap 1.x, foxglove-schemas-protobuf): one run -> ``recording.mcap``.

The only module of sensectl that imports ``mcap`` / ``mcap_protobuf`` / the Foxglove schemas.
Every message is in frame ``world`` (the plane z = 0); ``log_time`` = ``publish_time`` = the
message's ``timestamp`` = simulation time in nanoseconds since the start of the run. Every topic
is protobuf: ``mcap_protobuf``'s decoder reads them all.

Topics
------
The frames: every step for ``/metrics``; at ~``SCENE_RATE`` Hz of simulation time (every
``1 / (SCENE_RATE dt)``-th step from the first, and the last: :func:`scene_steps`) for the rest.

``/truth/pose``      ``foxglove.PoseInFrame``, each frame: true position, yaw as a quaternion
``/estimate/pose``   ``foxglove.PoseInFrame``, each frame: the EKF estimate
``/metrics``         ``sensectl.Metrics``, every step, for the Plot panel: ``step``, ``t``,
                     ``info_lambda_min``, ``info_lambda_max`` (consistent P^-1),
                     ``filter_info_lambda_min``, ``filter_info_lambda_max`` (the filter's own,
                     only when they differ from the consistent ones at some step: OG's filter
                     ignores V; the schema is built per run), ``err_x``, ``err_y``,
                     ``err_theta`` (estimate - truth, angle wrapped), ``energy`` (spent);
                     with estimated markers (active SLAM), for each (``i`` its 1-based
                     number): ``marker_i_err`` (|l_hat - l| [m]) and ``marker_i_sigma_max``
                     (sqrt(lambda_max) of its P [m]: its ellipse's semi-major axis / 3)
``/planner``         ``sensectl.Planner``, each frame: the plan row drawn in ``/scene`` (the
                     latest at or before the frame; pre-planning rows all sit at t0, their last
                     is drawn there): ``row`` (its index in ``plan.parquet``, -1 if none yet),
                     ``t``, ``pred_lambda_min``, ``pred_lambda_max``, ``cost`` (NaN for random),
                     and ``energy_budget`` (constant: plotted against ``/metrics.energy``)
``/map``             ``foxglove.SceneUpdate``, once at t0, entities that never expire:
                     ``markers`` (spheres + labels: the known markers), ``path/initial``,
                     ``path/preplanned``, ``path/final``, ``trajectory/truth`` and
                     ``trajectory/estimate`` (every step); with estimated markers also
                     ``landmarks/truth`` (a cross, ``LINE_LIST``, and a label ``m<i> (true)``
                     at each true position)
``/scene``           ``foxglove.SceneUpdate``, each frame: ``estimate/covariance`` (closed
                     3-sigma ellipse, ``ELLIPSE_POINTS``), ``plan/spline`` (the planned path,
                     ``SPLINE_SAMPLES``), ``plan/control_points`` (spheres + control polygon);
                     with estimated markers also ``landmarks/estimate`` (a sphere at each
                     estimate) and ``landmarks/covariance`` (each one's closed 3-sigma ellipse)
``/tf``              ``foxglove.FrameTransforms``, each frame: frames ``robot`` (truth) and
                     ``robot_estimate`` in ``world`` (for the 3D panel's follow mode and axes)

``sensectl.Metrics`` and ``sensectl.Planner`` are flat messages of ``double`` fields (``step``,
``row``: ``sfixed32``) built at run time (:func:`flat_message`); non-finite values stay NaN or
infinite. The tables keep every step and every plan row; the file keeps what a viewer shows:
every step of the plots, and the 3D scene at ``SCENE_RATE``.

Precision: values of the run's tables (poses, trajectories, control points, metrics, plan
values) are the tables' float64 bit for bit. Drawn-only geometry (ellipse vertices, sampled
splines) is rounded to float32 (:func:`drawn`), the precision Foxglove's renderer keeps.

Colours (:mod:`sensectl.palette`): the planner's own colour for its paths, planned spline and
control points; neutral and gold roles for truth, estimate and markers (legible on a dark and a
light background); each estimated landmark its own
(:data:`~sensectl.palette.LANDMARK_COLORS`, as in the Rerun file).

A run without estimated markers has exactly the topics, entities and fields above without the
landmarks' (the ``/metrics`` schema is built per run).

A metadata record named ``sensectl`` holds scenario, planner, seed, status, version (and any
other key the caller passes, e.g. a sweep point's parameters).

Size (a Table I run: ~0.25 MB): zstd chunks; one schema per message type; what costs is each
message's record and 16-byte index entry and the doubles' mantissas, hence the poses and the
plan at the frame rate, no per-step copy of per-update or constant values, float32 geometry.

Cost (the file must be cheap next to the run it records): the flat messages of every row, and
repeated ``Point3`` fields, the bulk of ``/scene``, are encoded for all rows at once with numpy
in protobuf's wire format (``/scene``'s parsed by protobuf itself, ``MergeFromString``); the
poses refill one message object. What remains is mostly the mcap writer's own ~5 us per message.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from operator import itemgetter
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FieldDescriptorProto, FileDescriptorProto
from google.protobuf.message import Message
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema
from numpy.typing import NDArray

from sensectl import palette
from sensectl.core.types import FloatArray
from sensectl.recording import (
    Landmarks,
    atomic_output,
    covariance_ellipses,
    known_markers,
    landmarks,
    plan_control_points,
    recording_metadata,
    sample_splines,
    time_ns,
    wrap_angle,
)
from sensectl.runresult import RunResult

__all__ = ["FRAME", "SCENE_RATE", "TOPICS", "flat_message", "scene_steps", "write_mcap"]

FRAME = "world"
#: Target rate [Hz] of the frames: ``/scene``, ``/tf``, ``/planner``, poses (metrics: every step).
SCENE_RATE = 10.0
TOPICS = ("/truth/pose", "/estimate/pose", "/metrics", "/planner", "/map", "/scene", "/tf")
#: Precision of drawn-only geometry (:func:`drawn`): what Foxglove's renderer keeps.
DRAWN_DTYPE = np.float32
#: Chunk compression. zstd: ~30 % smaller than LZ4 for ~3 ms more per 1100 steps.
COMPRESSION = CompressionType.ZSTD
#: Plan columns in ``/planner``, at the rows drawn in ``/scene`` (every column and row is in
#: ``plan.parquet``).
PLAN_FIELDS = ("pred_lambda_min", "pred_lambda_max", "cost")
#: The filter's own eigenvalues of P^-1 and the consistent ones they equal bit for bit unless the
#: filter ignores V (OG): ``/metrics`` carries the former only when they differ.
FILTER_FIELDS = {
    "filter_info_lambda_min": "info_lambda_min",
    "filter_info_lambda_max": "info_lambda_max",
}


def _color(rgb: tuple[int, int, int], alpha: float = 1.0) -> Color:
    """A Foxglove colour from RGB 0-255 (:mod:`sensectl.palette`) and an alpha in [0, 1]."""
    r, g, b = rgb
    return Color(r=r / 255.0, g=g / 255.0, b=b / 255.0, a=alpha)


# Colours (sensectl.palette): the roles, and the planner's colour for its paths and plan.
_TRUTH_FAINT = _color(palette.RECORDING_TRUTH, 0.6)
_ESTIMATE_FAINT = _color(palette.RECORDING_ESTIMATE, 0.6)
_COVARIANCE = _color(palette.RECORDING_ESTIMATE, 0.8)
_MARKER = _color(palette.RECORDING_MARKER)
_GREY = _color(palette.RECORDING_GREY, 0.7)
#: Half the length [m] of each arm of the cross drawn at a landmark's true position.
LANDMARK_CROSS = 0.25


def _plan_colors(result: RunResult) -> tuple[Color, Color]:
    """The run's planner colour, opaque and faint (the pre-planned path, the control polygon)."""
    rgb = palette.planner_rgb(str(result.summary.get("planner", "")))
    return _color(rgb), _color(rgb, 0.45)


def write_mcap(result: RunResult, path: Path, metadata: Mapping[str, str]) -> None:
    """Write one run as a Foxglove-readable MCAP file, atomically (temporary file + rename).

    Parameters
    ----------
    result : RunResult
        ``timeseries`` columns of shape (n,), ``plan`` columns of shape (rows,).
    path : Path
        Destination ``.mcap``.
    metadata : mapping of str to str
        Completed by :func:`sensectl.recording.recording_metadata`; stored as the ``sensectl``
        metadata record.
    """
    with atomic_output(Path(path)) as tmp, open(tmp, "wb") as fh:
        write_mcap_to(fh, result, metadata)


def write_mcap_to(stream: IO[bytes], result: RunResult, metadata: Mapping[str, str]) -> None:
    """Write one run as MCAP to an open binary stream (a file or ``io.BytesIO``)."""
    meta = recording_metadata(result, metadata)
    writer = Writer(stream, compression=COMPRESSION)
    writer.start(profile="", library="sensectl")
    _write_run(writer, result)
    writer.add_metadata("sensectl", dict(meta))
    writer.finish()  # type: ignore[no-untyped-call]


# --- writing ---------------------------------------------------------------------------------


class _Stream:
    """Channels registered on first use (one per topic) and messages buffered until ``write``.

    Messages are produced topic by topic; ``write`` adds them to the file in log-time order
    (stable: at equal times, in the order produced), so chunks cover disjoint time ranges and
    a player streams the file front to back. Sequence numbers (optional in MCAP) are left 0:
    ``/metrics`` carries its ``step``, ``/planner`` its ``row`` (~4 kB less a Table I run).
    """

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.ids: dict[str, int] = {}
        self.schemas: dict[type[Message], int] = {}
        self.messages: list[tuple[int, int, bytes]] = []  # (log_time, channel, data)

    def add(self, channel: int, log_time: int, data: bytes) -> None:
        self.messages.append((log_time, channel, data))

    def write(self) -> None:
        add = self.writer.add_message
        for log_time, channel, data in sorted(self.messages, key=itemgetter(0)):
            add(channel, log_time, data, log_time)  # sequence 0: the counters are in the data
        self.messages.clear()

    def protobuf(self, topic: str, message_type: type[Message]) -> int:
        """The channel of ``topic`` (registered on first use); one schema per message type."""
        if topic not in self.ids:
            if message_type not in self.schemas:
                self.schemas[message_type] = register_schema(self.writer, message_type)
            schema_id = self.schemas[message_type]
            self.ids[topic] = self.writer.register_channel(topic, "protobuf", schema_id)
        return self.ids[topic]


def _write_run(writer: Writer, result: RunResult) -> None:
    """Every topic of one run, then the messages in log-time order."""
    ts = result.timeseries
    t_ns = time_ns(ts["t"])
    out = _Stream(writer)
    _write_static_map(out, result, int(t_ns[0]) if len(t_ns) else 0)
    frames = scene_steps(ts["t"])
    rows = _plan_rows(result, frames)
    for topic, prefix in (("/truth/pose", ""), ("/estimate/pose", "_hat")):
        _write_poses(
            out,
            out.protobuf(topic, PoseInFrame),
            t_ns[frames],
            ts["x" + prefix][frames],
            ts["y" + prefix][frames],
            ts["theta" + prefix][frames],
        )
    _write_rows(out, "/metrics", "Metrics", t_ns, _metrics(result))
    _write_rows(out, "/planner", "Planner", t_ns[frames], _planner(result, rows))
    _write_scene(out, result, t_ns, frames, rows)
    out.write()


def scene_steps(t: FloatArray) -> NDArray[np.intp]:
    """The frames: the steps of ``/scene``, ``/tf``, ``/planner`` and the poses, every
    ``1 / (SCENE_RATE dt)``-th step from the first, and the last; ``t`` of shape (n,), the result
    of shape (frames,)."""
    t = np.asarray(t, dtype=np.float64)
    n = len(t)
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    every = max(1, round(1.0 / (SCENE_RATE * dt)))
    return np.unique(np.append(np.arange(0, n, every), n - 1)).astype(np.intp)


def _plan_rows(result: RunResult, frames: NDArray[np.intp]) -> NDArray[np.intp]:
    """The latest plan row at or before each step of ``frames`` (shape (frames,)), -1 before the
    first one (pre-planning rows all sit at t0: their last is drawn at t0)."""
    t = np.asarray(result.timeseries["t"], dtype=np.float64)[frames]
    t_plan = np.asarray(result.plan["t"], dtype=np.float64)
    return (np.searchsorted(t_plan, t + 1e-12, side="right") - 1).astype(np.intp)


def _write_poses(
    out: _Stream,
    channel: int,
    t_ns: NDArray[np.int64],
    x: FloatArray,
    y: FloatArray,
    theta: FloatArray,
) -> None:
    """One ``PoseInFrame`` per frame (arrays of shape (frames,)); a single message object is
    refilled and serialised."""
    half = 0.5 * np.asarray(theta, dtype=np.float64)
    rows = zip(
        t_ns.tolist(),
        np.asarray(x, dtype=np.float64).tolist(),
        np.asarray(y, dtype=np.float64).tolist(),
        np.sin(half).tolist(),
        np.cos(half).tolist(),
        strict=True,
    )
    msg = PoseInFrame(frame_id=FRAME)
    stamp, pos, quat = msg.timestamp, msg.pose.position, msg.pose.orientation
    for ns, px, py, qz, qw in rows:
        stamp.seconds, stamp.nanos = divmod(ns, 1_000_000_000)
        pos.x, pos.y, quat.z, quat.w = px, py, qz, qw
        out.add(channel, ns, msg.SerializeToString())


def _metrics(result: RunResult) -> dict[str, NDArray[Any]]:
    """The ``/metrics`` fields, each of shape (n,): see the module docstring.

    The filter's own eigenvalues are left out when they equal the consistent ones at every step
    (every planner but OG, whose filter ignores V: :data:`FILTER_FIELDS`).
    """
    ts = result.timeseries
    n = len(ts["t"])
    out: dict[str, NDArray[Any]] = {
        "step": np.arange(n, dtype=np.int32),
        "t": np.asarray(ts["t"], dtype=np.float64),
    }
    for key in ("info_lambda_min", "info_lambda_max"):
        out[key] = np.asarray(ts[key], dtype=np.float64)
    if not all(
        np.array_equal(ts[filtered], ts[consistent], equal_nan=True)
        for filtered, consistent in FILTER_FIELDS.items()
    ):
        for key in FILTER_FIELDS:
            out[key] = np.asarray(ts[key], dtype=np.float64)
    out["err_x"] = np.asarray(ts["x_hat"] - ts["x"], dtype=np.float64)
    out["err_y"] = np.asarray(ts["y_hat"] - ts["y"], dtype=np.float64)
    out["err_theta"] = wrap_angle(ts["theta_hat"] - ts["theta"])
    out["energy"] = np.asarray(ts["energy"], dtype=np.float64)
    marks = landmarks(ts)
    for j, (err, sigma) in enumerate(zip(marks.error().T, marks.sigma_max().T, strict=True)):
        out[f"marker_{marks.numbers[j]}_err"] = err
        out[f"marker_{marks.numbers[j]}_sigma_max"] = sigma
    return out


def _planner(result: RunResult, rows: NDArray[np.intp]) -> dict[str, NDArray[Any]]:
    """The ``/planner`` fields, each of shape (frames,), at the plan rows ``rows`` (shape
    (frames,), -1: no row yet, then ``row`` = -1 and the plan's values NaN)."""
    plan = result.plan
    present = rows >= 0
    out: dict[str, NDArray[Any]] = {"row": rows.astype(np.int32)}
    for key in ("t", *PLAN_FIELDS):
        values = np.asarray(plan[key], dtype=np.float64)
        at_rows = values[np.clip(rows, 0, None)] if len(values) else np.full(len(rows), np.nan)
        out[key] = np.where(present, at_rows, np.nan)
    out["energy_budget"] = np.full(len(rows), float(result.energy_budget))
    return out


def _write_rows(
    out: _Stream,
    topic: str,
    name: str,
    t_ns: NDArray[np.int64],
    columns: Mapping[str, NDArray[Any]],
) -> None:
    """One message ``sensectl.<name>`` per row on ``topic``, its fields ``columns`` in order.

    ``t_ns`` of shape (rows,); each column of shape (rows,), ``int32`` (written ``sfixed32``) or
    ``float64`` (``double``, NaN and infinities as they are). The schema lists exactly these
    fields (:func:`flat_message`); the messages are encoded for all rows at once
    (:func:`_rows_bytes`).
    """
    if not len(t_ns):
        return
    fields = tuple((key, values.dtype.kind) for key, values in columns.items())
    channel = out.protobuf(topic, flat_message(name, fields))
    for ns, data in zip(t_ns.tolist(), _rows_bytes(columns), strict=True):
        out.add(channel, ns, data)


def _write_static_map(out: _Stream, result: RunResult, t0_ns: int) -> None:
    """``/map``: what does not change (markers, the three reference paths, both trajectories)."""
    ts = result.timeseries
    stamp_s, stamp_n = divmod(t0_ns, 1_000_000_000)
    entities = []
    marks = landmarks(ts)
    markers, labels = known_markers(result.markers, marks.numbers)
    marker_entity = SceneEntity(frame_id=FRAME, id="markers")
    for label, (mx, my) in zip(labels, markers.tolist(), strict=True):
        marker_entity.spheres.append(
            SpherePrimitive(pose=_pose(mx, my), size=Vector3(x=0.3, y=0.3, z=0.3), color=_MARKER)
        )
        marker_entity.texts.append(
            TextPrimitive(
                pose=_pose(mx, my + 0.35),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=_MARKER,
                text=label,
            )
        )
    entities.append(marker_entity)
    if len(marks):
        entities.append(_landmarks_truth(marks))
    plan_color, plan_faint = _plan_colors(result)
    for name, ctrl, color in (
        ("path/initial", result.initial_ctrl, _GREY),
        ("path/preplanned", result.preplanned_ctrl, plan_faint),
        ("path/final", result.final_ctrl, plan_color),
    ):
        entity = SceneEntity(frame_id=FRAME, id=name)
        _add_line(entity, color, 0.03, drawn(sample_splines(result.knots, result.degree, ctrl)))
        entities.append(entity)
    for name, xs, ys, color in (
        ("trajectory/truth", ts["x"], ts["y"], _TRUTH_FAINT),
        ("trajectory/estimate", ts["x_hat"], ts["y_hat"], _ESTIMATE_FAINT),
    ):
        entity = SceneEntity(frame_id=FRAME, id=name)
        _add_line(entity, color, 0.02, np.column_stack([xs, ys]))
        entities.append(entity)
    for entity in entities:
        entity.timestamp.seconds, entity.timestamp.nanos = stamp_s, stamp_n
    update = SceneUpdate(entities=entities)
    out.add(out.protobuf("/map", SceneUpdate), t0_ns, update.SerializeToString())


def _landmarks_truth(marks: Landmarks) -> SceneEntity:
    """``landmarks/truth``: at each landmark's true position a cross (a ``LINE_LIST`` of two
    segments, ``LANDMARK_CROSS``) and its label, in its colour."""
    entity = SceneEntity(frame_id=FRAME, id="landmarks/truth")
    arms = LANDMARK_CROSS * np.array([[-1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [1.0, -1.0]])
    for label, rgb, (lx, ly) in zip(marks.labels, marks.colors, marks.truth.tolist(),
                                    strict=True):
        line = _add_line(entity, _color(rgb), 0.04, np.array([lx, ly]) + arms)
        line.type = LinePrimitive.LINE_LIST
        entity.texts.append(
            TextPrimitive(pose=_pose(lx, ly + 0.35), billboard=True, font_size=14.0,
                          scale_invariant=True, color=_color(rgb), text=f"{label} (true)")
        )
    return entity


def _write_scene(
    out: _Stream,
    result: RunResult,
    t_ns: NDArray[np.int64],
    frames: NDArray[np.intp],
    rows: NDArray[np.intp],
) -> None:
    """At the steps ``frames`` of :func:`scene_steps` (shape (frames,)): ``/scene`` (covariance
    ellipse, the planned spline and control points of plan row ``rows[k]``, shape (frames,)) and
    ``/tf`` (frames ``robot`` and ``robot_estimate`` in ``world``); ``t_ns`` of shape (n,).
    With estimated markers ``/scene`` also holds their estimates and 3-sigma ellipses."""
    ts, plan = result.timeseries, result.plan
    marks = landmarks(ts)
    plan_color, plan_faint = _plan_colors(result)
    rows = np.clip(rows, 0, None)  # before the first update (none in practice): the first row
    has_plan = len(plan["t"]) > 0

    ellipses = covariance_ellipses(
        ts["x_hat"][frames],
        ts["y_hat"][frames],
        ts["P_xx"][frames],
        ts["P_xy"][frames],
        ts["P_yy"][frames],
    )
    ell_bytes = _points_bytes(drawn(ellipses))
    if has_plan:
        ctrl = plan_control_points(plan, result.final_ctrl.shape[0])[rows]  # (k, N, 2)
        spline_bytes = _points_bytes(drawn(sample_splines(result.knots, result.degree, ctrl)))
        poly_bytes = _points_bytes(ctrl)
        ctrl_list = ctrl.tolist()

    # One message refilled per update: only timestamps, points and sphere positions change.
    update = SceneUpdate()
    lines: list[tuple[LinePrimitive, list[bytes]]] = []
    cov = update.entities.add(frame_id=FRAME, id="estimate/covariance")
    lines.append((_add_line(cov, _COVARIANCE, 0.02), ell_bytes))
    positions: list[Vector3] = []
    if has_plan:
        spline = update.entities.add(frame_id=FRAME, id="plan/spline")
        lines.append((_add_line(spline, plan_color, 0.04), spline_bytes))
        points = update.entities.add(frame_id=FRAME, id="plan/control_points")
        lines.append((_add_line(points, plan_faint, 0.015), poly_bytes))
        for _ in range(ctrl.shape[1]):
            sphere = points.spheres.add(size=Vector3(x=0.16, y=0.16, z=0.16), color=plan_color)
            sphere.pose.orientation.w = 1.0
            positions.append(sphere.pose.position)
    # The landmarks: a sphere at each estimate, each one's ellipse (moved as the plan's).
    landmark_positions: list[Vector3] = []
    if len(marks):
        estimates = update.entities.add(frame_id=FRAME, id="landmarks/estimate")
        for rgb in marks.colors:
            sphere = estimates.spheres.add(size=Vector3(x=0.18, y=0.18, z=0.18),
                                           color=_color(rgb))
            sphere.pose.orientation.w = 1.0
            landmark_positions.append(sphere.pose.position)
        covariance = update.entities.add(frame_id=FRAME, id="landmarks/covariance")
        ellipses = drawn(marks.ellipses(frames))  # (frames, k, ELLIPSE_POINTS + 1, 2)
        for j, rgb in enumerate(marks.colors):
            lines.append((_add_line(covariance, _color(rgb, 0.85), 0.02),
                          _points_bytes(ellipses[:, j])))
    landmark_list = marks.estimate[frames].tolist()  # (frames, k, 2)
    stamps = [entity.timestamp for entity in update.entities]
    tf = FrameTransforms()
    transforms = []
    for child, sx in (("robot", ""), ("robot_estimate", "_hat")):
        frame = tf.transforms.add(parent_frame_id=FRAME, child_frame_id=child)
        half = 0.5 * np.asarray(ts["theta" + sx], dtype=np.float64)[frames]
        values = np.column_stack(
            [ts["x" + sx][frames], ts["y" + sx][frames], np.sin(half), np.cos(half)]
        )
        transforms.append((frame, values.tolist()))
        stamps.append(frame.timestamp)
    scene_channel = out.protobuf("/scene", SceneUpdate)
    tf_channel = out.protobuf("/tf", FrameTransforms)
    for seq, k in enumerate(frames.tolist()):
        ns = int(t_ns[k])
        stamp_s, stamp_n = divmod(ns, 1_000_000_000)
        for stamp in stamps:
            stamp.seconds, stamp.nanos = stamp_s, stamp_n
        for frame, values in transforms:
            px, py, qz, qw = values[seq]
            frame.translation.x, frame.translation.y = px, py
            frame.rotation.z, frame.rotation.w = qz, qw
        out.add(tf_channel, ns, tf.SerializeToString())
        for line, encoded in lines:
            del line.points[:]
            line.MergeFromString(encoded[seq])
        if has_plan:
            for position, (cx, cy) in zip(positions, ctrl_list[seq], strict=True):
                position.x, position.y = cx, cy
        for position, (lx, ly) in zip(landmark_positions, landmark_list[seq], strict=True):
            position.x, position.y = lx, ly
        out.add(scene_channel, ns, update.SerializeToString())


# --- protobuf helpers ------------------------------------------------------------------------


def _pose(x: float, y: float, yaw: float = 0.0) -> Pose:
    return Pose(
        position=Vector3(x=x, y=y, z=0.0),
        orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)),
    )


def _add_line(
    entity: SceneEntity, color: Color, thickness: float, xy: FloatArray | None = None
) -> LinePrimitive:
    """Append a ``LINE_STRIP`` to ``entity``, through ``xy`` (shape (k, 2)) if given."""
    line: LinePrimitive = entity.lines.add(type=LinePrimitive.LINE_STRIP, thickness=thickness)
    line.color.CopyFrom(color)
    line.pose.orientation.w = 1.0
    if xy is not None:
        line.MergeFromString(_points_bytes(xy)[0])
    return line


def drawn(xy: FloatArray) -> FloatArray:
    """Drawn-only geometry (ellipse vertices, sampled splines; any shape) rounded to float32.

    Foxglove's 3D panel draws vertices as float32 (WebGL buffers), so this loses nothing it
    shows, and doubles with 29 zero mantissa bits compress better (``/scene`` ~40 % smaller).
    Values of the run's tables (control points, poses, trajectories, metrics) are never rounded.
    """
    return np.asarray(xy, dtype=np.float64).astype(DRAWN_DTYPE).astype(np.float64)


def _wire_tag(field_number: int, wire_type: int) -> int:
    tag = (field_number << 3) | wire_type
    assert tag < 0x80, "single-byte tags only"
    return tag


def _tag_bytes(field_number: int, wire_type: int) -> bytes:
    """A field's key as protobuf writes it: the varint of (number << 3) | wire type (one byte
    up to field 15, two beyond: a ``/metrics`` row with landmarks has more than 15 fields)."""
    tag = (field_number << 3) | wire_type
    out = bytearray()
    while tag >= 0x80:
        out.append((tag & 0x7F) | 0x80)
        tag >>= 7
    out.append(tag)
    return bytes(out)


# Protobuf wire types: 64-bit, length-delimited, 32-bit.
_DOUBLE = 1
_LEN = 2
_FIXED32 = 5
#: The scalar kinds of a flat message, by numpy dtype kind: (protobuf type, wire type, layout).
_SCALARS = {
    "f": (FieldDescriptorProto.TYPE_DOUBLE, _DOUBLE, "<f8"),
    "i": (FieldDescriptorProto.TYPE_SFIXED32, _FIXED32, "<i4"),
}


@functools.cache
def flat_message(name: str, fields: tuple[tuple[str, str], ...]) -> type[Message]:
    """The protobuf message class ``sensectl.<name>``: scalar ``fields`` numbered from 1 in order.

    Parameters
    ----------
    name : str
        The message's name in package ``sensectl`` (the MCAP schema is ``sensectl.<name>``).
    fields : tuple of (field name, kind)
        Kind ``"f"``: ``double``; ``"i"``: ``sfixed32`` (numpy's dtype kinds of float64 / int32).

    Each distinct field list gets its own descriptor pool (a run's ``/metrics`` has the filter's
    fields or not), so two of them under one name never collide; built once per process.
    """
    proto = FileDescriptorProto(name=f"sensectl/{name}.proto", package="sensectl", syntax="proto3")
    message = proto.message_type.add(name=name)
    for number, (field, kind) in enumerate(fields, start=1):
        message.field.add(
            name=field,
            number=number,
            type=_SCALARS[kind][0],
            label=FieldDescriptorProto.LABEL_OPTIONAL,
        )
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    message_class: type[Message] = message_factory.GetMessageClass(
        pool.FindMessageTypeByName(f"sensectl.{name}")
    )
    return message_class


def _rows_bytes(columns: Mapping[str, NDArray[Any]]) -> list[bytes]:
    """Wire format of one :func:`flat_message` per row, all rows encoded at once.

    Parameters
    ----------
    columns : mapping of str to ndarray, each of shape (rows,)
        ``float64`` or ``int32`` values of the fields numbered 1, 2, ... in order.

    Returns
    -------
    list of bytes, length rows
        Each parses with the message's ``FromString``. Every field is written, zeros too
        (proto3 accepts them), so every row has the same length: one structured array.
    """
    layout: list[tuple[str, str]] = []
    tags = [_tag_bytes(number, _SCALARS[values.dtype.kind][1])
            for number, values in enumerate(columns.values(), start=1)]
    for number, (values, tag) in enumerate(zip(columns.values(), tags, strict=True), start=1):
        layout += [(f"tag{number}", f"S{len(tag)}"),
                   (f"value{number}", _SCALARS[values.dtype.kind][2])]
    n = len(next(iter(columns.values()))) if columns else 0
    rec = np.empty(n, dtype=np.dtype(layout))
    for number, (values, tag) in enumerate(zip(columns.values(), tags, strict=True), start=1):
        rec[f"tag{number}"] = tag
        rec[f"value{number}"] = values
    blob, size = rec.tobytes(), rec.dtype.itemsize
    return [blob[i * size : (i + 1) * size] for i in range(n)]


_POINTS_TAG = _wire_tag(LinePrimitive.DESCRIPTOR.fields_by_name["points"].number, _LEN)
_XY_TAGS = [_wire_tag(Point3.DESCRIPTOR.fields_by_name[a].number, _DOUBLE) for a in "xy"]
_POINT_DTYPE = np.dtype(
    [("tag", "u1"), ("len", "u1"), ("tx", "u1"), ("x", "<f8"), ("ty", "u1"), ("y", "<f8")]
)  # packed: 20 bytes, a length-delimited Point3 of x and y (z = 0 is proto3's default: omitted)


def _points_bytes(xy: FloatArray | None) -> list[bytes]:
    """Wire-format ``repeated Point3 points`` of a ``LinePrimitive``, one blob per polyline.

    Parameters
    ----------
    xy : ndarray, shape (k, m, 2) or (m, 2)
        ``k`` polylines of ``m`` vertices (z = 0: not written, proto3 reads it back as 0).

    Returns
    -------
    list of bytes, length k (1 for a 2-D input)
        Each parses with ``LinePrimitive.MergeFromString`` into ``m`` points.
    """
    pts = np.asarray(xy, dtype=np.float64)
    if pts.ndim == 2:
        pts = pts[None]
    k, m = pts.shape[:2]
    rec = np.empty((k, m), dtype=_POINT_DTYPE)
    rec["tag"], rec["len"] = _POINTS_TAG, _POINT_DTYPE.itemsize - 2
    rec["tx"], rec["ty"] = _XY_TAGS
    rec["x"], rec["y"] = pts[..., 0], pts[..., 1]
    blob = rec.tobytes()
    size = m * _POINT_DTYPE.itemsize
    return [blob[i * size : (i + 1) * size] for i in range(k)]

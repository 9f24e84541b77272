"""MCAP adapter for Foxglove (mcap 1.x, foxglove-schemas-protobuf): one run -> ``recording.mcap``.

The only module of sensectl that imports ``mcap`` / ``mcap_protobuf`` / the Foxglove schemas.
Every message is in frame ``world`` (the plane z = 0); ``log_time`` = ``publish_time`` = the
message's ``timestamp`` = simulation time in nanoseconds since the start of the run.

Topics
------
``/truth/pose``      ``foxglove.PoseInFrame``, every step: true position, yaw as a quaternion
``/estimate/pose``   ``foxglove.PoseInFrame``, every step: the EKF estimate
``/metrics``         JSON (``jsonschema``), every step, for the Plot panel: ``step``, ``t``,
                     ``info_lambda_min``, ``info_lambda_max`` (consistent P^-1),
                     ``filter_info_lambda_min``, ``filter_info_lambda_max``, ``err_x``,
                     ``err_y``, ``err_theta`` (estimate - truth, angle wrapped), ``energy``,
                     ``energy_budget``, and from the latest planner update at or before the
                     step ``pred_lambda_min``, ``pred_lambda_max``, ``cost``; non-finite -> null
``/map``             ``foxglove.SceneUpdate``, once at t0, entities that never expire:
                     ``markers`` (spheres + labels), ``path/initial``, ``path/preplanned``,
                     ``path/final``, ``trajectory/truth`` and ``trajectory/estimate`` (whole run)
``/scene``           ``foxglove.SceneUpdate``, at ~``SCENE_RATE`` Hz (and at the last step):
                     ``estimate/covariance`` (closed 3-sigma ellipse), ``plan/spline`` (the latest
                     planned path), ``plan/control_points`` (spheres + control polygon)
``/tf``              ``foxglove.FrameTransforms``, with ``/scene``: frames ``robot`` (truth) and
                     ``robot_estimate`` in ``world`` (for the 3D panel's follow mode and axes)

Colours (:mod:`sensectl.palette`): the planner's own colour for its paths, planned spline and
control points; neutral and yellow roles for truth, estimate and markers (a dark background).

A metadata record named ``sensectl`` holds scenario, planner, seed, status, version (and any
other key the caller passes, e.g. a sweep point's parameters).

Cost (the file must be cheap next to the run it records): repeated ``Point3`` fields, the bulk
of ``/scene``, are encoded for all updates at once with numpy in protobuf's wire format and
parsed by protobuf itself (``MergeFromString``); the per-step messages refill one message object
(poses) or one text template (metrics). What remains is the mcap writer's own ~5 us per message
and float formatting (~1 us per JSON value), hence few JSON fields and ``/scene`` at 10 Hz.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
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
from google.protobuf.message import Message
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema
from numpy.typing import NDArray

from sensectl import palette
from sensectl.recording import (
    atomic_output,
    covariance_ellipses,
    plan_control_points,
    recording_metadata,
    sample_splines,
    time_ns,
    wrap_angle,
)
from sensectl.runresult import RunResult

__all__ = ["FRAME", "SCENE_RATE", "TOPICS", "write_mcap"]

FloatArray = NDArray[np.float64]

FRAME = "world"
#: Target rate [Hz] of ``/scene`` updates (poses and metrics stay at every step).
SCENE_RATE = 10.0
TOPICS = ("/truth/pose", "/estimate/pose", "/metrics", "/map", "/scene", "/tf")
#: Chunk compression. zstd: ~30 % smaller than LZ4 for ~3 ms more per 1100 steps.
COMPRESSION = CompressionType.ZSTD
#: Plan columns repeated in ``/metrics`` (each value costs ~1 us to format: keep this short;
#: every column is in ``plan.parquet``).
PLAN_FIELDS = ("pred_lambda_min", "pred_lambda_max", "cost")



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
    a player streams the file front to back.
    """

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.ids: dict[str, int] = {}
        self.messages: list[tuple[int, int, bytes, int]] = []  # (log_time, channel, data, seq)

    def add(self, channel: int, log_time: int, data: bytes, sequence: int) -> None:
        self.messages.append((log_time, channel, data, sequence))

    def write(self) -> None:
        add = self.writer.add_message
        for log_time, channel, data, sequence in sorted(self.messages, key=itemgetter(0)):
            add(channel, log_time, data, log_time, sequence)
        self.messages.clear()

    def protobuf(self, topic: str, message_type: type[Message]) -> int:
        if topic not in self.ids:
            schema_id = register_schema(self.writer, message_type)
            self.ids[topic] = self.writer.register_channel(topic, "protobuf", schema_id)
        return self.ids[topic]

    def json(
        self, topic: str, schema_name: str, fields: Sequence[str], integers: Sequence[str]
    ) -> int:
        if topic not in self.ids:
            props: dict[str, Any] = {k: {"type": ["number", "null"]} for k in fields}
            props.update({k: {"type": "integer"} for k in integers})
            schema = {"type": "object", "title": schema_name, "properties": props}
            schema_id = self.writer.register_schema(
                schema_name, "jsonschema", json.dumps(schema).encode()
            )
            self.ids[topic] = self.writer.register_channel(topic, "json", schema_id)
        return self.ids[topic]


def _write_run(writer: Writer, result: RunResult) -> None:
    """Every topic of one run, then the messages in log-time order."""
    ts = result.timeseries
    t_ns = time_ns(ts["t"])
    out = _Stream(writer)
    _write_static_map(out, result, int(t_ns[0]) if len(t_ns) else 0)
    for topic, prefix in (("/truth/pose", ""), ("/estimate/pose", "_hat")):
        _write_poses(
            out,
            out.protobuf(topic, PoseInFrame),
            t_ns,
            ts["x" + prefix],
            ts["y" + prefix],
            ts["theta" + prefix],
        )

    fields = _metrics(result)
    _write_json_rows(
        out,
        out.json("/metrics", "sensectl.Metrics", list(fields), ["step"]),
        t_ns,
        "step",
        fields,
    )
    _write_scene(out, result, t_ns)
    out.write()


def _write_poses(
    out: _Stream,
    channel: int,
    t_ns: NDArray[np.int64],
    x: FloatArray,
    y: FloatArray,
    theta: FloatArray,
) -> None:
    """One ``PoseInFrame`` per step; a single message object is refilled and serialised."""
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
    for seq, (ns, px, py, qz, qw) in enumerate(rows):
        stamp.seconds, stamp.nanos = divmod(ns, 1_000_000_000)
        pos.x, pos.y, quat.z, quat.w = px, py, qz, qw
        out.add(channel, ns, msg.SerializeToString(), seq)


def _metrics(result: RunResult) -> dict[str, FloatArray]:
    """The ``/metrics`` fields, each of shape (n,): see the module docstring."""
    ts, plan = result.timeseries, result.plan
    t = np.asarray(ts["t"], dtype=np.float64)
    out: dict[str, FloatArray] = {"t": t}
    for key in (
        "info_lambda_min",
        "info_lambda_max",
        "filter_info_lambda_min",
        "filter_info_lambda_max",
    ):
        out[key] = np.asarray(ts[key], dtype=np.float64)
    out["err_x"] = np.asarray(ts["x_hat"] - ts["x"], dtype=np.float64)
    out["err_y"] = np.asarray(ts["y_hat"] - ts["y"], dtype=np.float64)
    out["err_theta"] = wrap_angle(ts["theta_hat"] - ts["theta"])
    out["energy"] = np.asarray(ts["energy"], dtype=np.float64)
    out["energy_budget"] = np.full(len(t), float(result.energy_budget))
    # The planner's latest update at or before each step (NaN before the first one).
    t_plan = np.asarray(plan["t"], dtype=np.float64)
    row = np.searchsorted(t_plan, t + 1e-12, side="right") - 1
    for key in PLAN_FIELDS:
        values = np.asarray(plan[key], dtype=np.float64)
        latest = values[np.clip(row, 0, None)] if len(values) else np.full(len(t), np.nan)
        out[key] = np.where(row >= 0, latest, np.nan)
    return out


def _json_column(values: FloatArray) -> list[str]:
    """JSON text of every value (``repr``: shortest exact round trip; non-finite -> ``null``).

    A constant or all-missing column is formatted once (float formatting is the cost here).
    """
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    if not finite.any():
        return ["null"] * len(v)
    if finite.all() and (v == v[0]).all():
        return [repr(float(v[0]))] * len(v)
    out = list(map(repr, v.tolist()))
    for i in np.flatnonzero(~finite).tolist():
        out[i] = "null"
    return out


def _write_json_rows(
    out: _Stream,
    channel: int,
    t_ns: NDArray[np.int64],
    counter: str,
    columns: Mapping[str, FloatArray],
) -> None:
    """One JSON object per row, ``{counter: i, key: value, ...}``, keys in ``columns`` order."""
    template = "{" + f'"{counter}": %d' + "".join(f', "{k}": %s' for k in columns) + "}"
    texts = [_json_column(v) for v in columns.values()]
    for i, (ns, *row) in enumerate(zip(t_ns.tolist(), *texts, strict=True)):
        out.add(channel, ns, (template % (i, *row)).encode(), i)


def _write_static_map(out: _Stream, result: RunResult, t0_ns: int) -> None:
    """``/map``: what does not change (markers, the three reference paths, both trajectories)."""
    ts = result.timeseries
    stamp_s, stamp_n = divmod(t0_ns, 1_000_000_000)
    entities = []
    markers = np.asarray(result.markers, dtype=np.float64).reshape(-1, 2)
    marker_entity = SceneEntity(frame_id=FRAME, id="markers")
    for i, (mx, my) in enumerate(markers.tolist()):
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
                text=f"m{i + 1}",
            )
        )
    entities.append(marker_entity)
    plan_color, plan_faint = _plan_colors(result)
    for name, ctrl, color in (
        ("path/initial", result.initial_ctrl, _GREY),
        ("path/preplanned", result.preplanned_ctrl, plan_faint),
        ("path/final", result.final_ctrl, plan_color),
    ):
        entity = SceneEntity(frame_id=FRAME, id=name)
        _add_line(entity, color, 0.03, sample_splines(result.knots, result.degree, ctrl))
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
    out.add(out.protobuf("/map", SceneUpdate), t0_ns, update.SerializeToString(), 0)


def _write_scene(out: _Stream, result: RunResult, t_ns: NDArray[np.int64]) -> None:
    """At ~SCENE_RATE Hz: ``/scene`` (covariance ellipse, latest planned spline, control points)
    and ``/tf`` (frames ``robot`` and ``robot_estimate`` in ``world``)."""
    ts, plan = result.timeseries, result.plan
    plan_color, plan_faint = _plan_colors(result)
    t = np.asarray(ts["t"], dtype=np.float64)
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    every = max(1, round(1.0 / (SCENE_RATE * dt)))
    steps = np.unique(np.append(np.arange(0, n, every), n - 1)) if n else np.zeros(0, dtype=int)
    # The latest plan row at or before each scene time (preplanning rows all sit at t0).
    t_plan = np.asarray(plan["t"], dtype=np.float64)
    rows = np.clip(np.searchsorted(t_plan, t[steps] + 1e-12, side="right") - 1, 0, None)
    has_plan = len(t_plan) > 0

    ellipses = covariance_ellipses(
        ts["x_hat"][steps],
        ts["y_hat"][steps],
        ts["P_xx"][steps],
        ts["P_xy"][steps],
        ts["P_yy"][steps],
    )
    ell_bytes = _points_bytes(ellipses)
    if has_plan:
        ctrl = plan_control_points(plan, result.final_ctrl.shape[0])[rows]  # (k, N, 2)
        spline_bytes = _points_bytes(sample_splines(result.knots, result.degree, ctrl))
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
    stamps = [entity.timestamp for entity in update.entities]
    tf = FrameTransforms()
    frames = []
    for child, sx in (("robot", ""), ("robot_estimate", "_hat")):
        frame = tf.transforms.add(parent_frame_id=FRAME, child_frame_id=child)
        half = 0.5 * np.asarray(ts["theta" + sx], dtype=np.float64)[steps]
        values = np.column_stack(
            [ts["x" + sx][steps], ts["y" + sx][steps], np.sin(half), np.cos(half)]
        )
        frames.append((frame, values.tolist()))
        stamps.append(frame.timestamp)
    scene_channel = out.protobuf("/scene", SceneUpdate)
    tf_channel = out.protobuf("/tf", FrameTransforms)
    for seq, k in enumerate(steps.tolist()):
        ns = int(t_ns[k])
        stamp_s, stamp_n = divmod(ns, 1_000_000_000)
        for stamp in stamps:
            stamp.seconds, stamp.nanos = stamp_s, stamp_n
        for frame, values in frames:
            px, py, qz, qw = values[seq]
            frame.translation.x, frame.translation.y = px, py
            frame.rotation.z, frame.rotation.w = qz, qw
        out.add(tf_channel, ns, tf.SerializeToString(), seq)
        for line, encoded in lines:
            del line.points[:]
            line.MergeFromString(encoded[seq])
        if has_plan:
            for position, (cx, cy) in zip(positions, ctrl_list[seq], strict=True):
                position.x, position.y = cx, cy
        out.add(scene_channel, ns, update.SerializeToString(), seq)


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


def _wire_tag(field_number: int, wire_type: int) -> int:
    tag = (field_number << 3) | wire_type
    assert tag < 0x80, "single-byte tags only"
    return tag


_DOUBLE, _LEN = 1, 2  # protobuf wire types: 64-bit, length-delimited
_POINTS_TAG = _wire_tag(LinePrimitive.DESCRIPTOR.fields_by_name["points"].number, _LEN)
_XYZ_TAGS = [_wire_tag(Point3.DESCRIPTOR.fields_by_name[a].number, _DOUBLE) for a in "xyz"]
_POINT_DTYPE = np.dtype(
    [
        ("tag", "u1"),
        ("len", "u1"),
        ("tx", "u1"),
        ("x", "<f8"),
        ("ty", "u1"),
        ("y", "<f8"),
        ("tz", "u1"),
        ("z", "<f8"),
    ]
)  # packed: 29 bytes, a length-delimited Point3 of three explicit doubles


def _points_bytes(xy: FloatArray | None) -> list[bytes]:
    """Wire-format ``repeated Point3 points`` of a ``LinePrimitive``, one blob per polyline.

    Parameters
    ----------
    xy : ndarray, shape (k, m, 2) or (m, 2)
        ``k`` polylines of ``m`` vertices (z = 0).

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
    rec["tx"], rec["ty"], rec["tz"] = _XYZ_TAGS
    rec["x"], rec["y"], rec["z"] = pts[..., 0], pts[..., 1], 0.0
    blob = rec.tobytes()
    size = m * _POINT_DTYPE.itemsize
    return [blob[i * size : (i + 1) * size] for i in range(k)]

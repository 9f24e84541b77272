"""MCAP adapter for Foxglove (mcap 1.x, foxglove-schemas-protobuf): one run -> ``recording.mcap``.

The only module of sensectl that imports ``mcap`` / ``mcap_protobuf`` / the Foxglove schemas.
Every message is in frame ``world`` (the plane z = 0); ``log_time`` = ``publish_time`` = the
message's ``timestamp`` = simulation time in nanoseconds since the start of the run.

Topics
------
``/truth/pose``      ``foxglove.PoseInFrame``, every step: true position, yaw as a quaternion
``/estimate/pose``   ``foxglove.PoseInFrame``, every step: the EKF estimate
``/metrics``         JSON (``jsonschema``), every step, for the Plot panel: ``step``, ``t``, ``s``,
                     ``info_lambda_min``, ``info_lambda_max`` (consistent P^-1),
                     ``filter_info_lambda_min``, ``filter_info_lambda_max``,
                     ``actual_cov_lambda_max``, ``err_x``, ``err_y``, ``err_theta`` (estimate -
                     truth, angle wrapped), ``energy``, ``energy_budget``, and from the latest
                     planner update at or before the step ``plan_t``, ``pred_lambda_min``,
                     ``pred_lambda_max``, ``cost``, ``energy_left``; non-finite -> null
``/map``             ``foxglove.SceneUpdate``, once at t0, entities that never expire:
                     ``markers`` (spheres + labels), ``path/initial``, ``path/preplanned``,
                     ``path/final``, ``trajectory/truth`` and ``trajectory/estimate`` (whole run)
``/scene``           ``foxglove.SceneUpdate``, at ~``SCENE_RATE`` Hz (and at the last step):
                     ``estimate/covariance`` (closed 3-sigma ellipse), ``plan/spline`` (the latest
                     planned path), ``plan/control_points`` (spheres + control polygon)

A metadata record named ``sensectl`` holds scenario, planner, seed, status, version.

Cost: repeated ``Point3`` fields (the bulk of ``/scene``) are encoded for all updates at once
with numpy in protobuf's wire format and parsed by protobuf itself (``MergeFromString``); only
the few small messages per update are built as objects.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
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
TOPICS = ("/truth/pose", "/estimate/pose", "/metrics", "/map", "/scene")
#: Plan columns repeated in ``/metrics`` (``t`` as ``plan_t``).
#: LZ4: ~3x faster to write than zstd here, for a ~1.5x larger file; Foxglove reads both.
COMPRESSION = CompressionType.LZ4
PLAN_FIELDS = ("t", "pred_lambda_min", "pred_lambda_max", "cost", "energy_left")

_TRUTH_FAINT = Color(r=0.18, g=0.63, b=0.26, a=0.6)
_ESTIMATE_FAINT = Color(r=0.12, g=0.47, b=0.71, a=0.6)
_COVARIANCE = Color(r=1.0, g=0.5, b=0.05, a=1.0)
_PLAN = Color(r=0.58, g=0.40, b=0.74, a=1.0)
_PLAN_FAINT = Color(r=0.58, g=0.40, b=0.74, a=0.45)
_MARKER = Color(r=0.84, g=0.15, b=0.16, a=1.0)
_GREY = Color(r=0.6, g=0.6, b=0.6, a=0.7)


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
    meta = recording_metadata(result, metadata)
    with atomic_output(Path(path)) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, compression=COMPRESSION)
        writer.start(profile="", library="sensectl")
        _write_run(writer, result)
        writer.add_metadata("sensectl", dict(meta))
        writer.finish()  # type: ignore[no-untyped-call]


# --- writing ---------------------------------------------------------------------------------


class _Channels:
    """Schema and channel registration on first use, one channel per topic."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.ids: dict[str, int] = {}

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
    ts = result.timeseries
    t_ns = time_ns(ts["t"])
    channels = _Channels(writer)
    # Messages are added in time order per topic; the MCAP index orders them across topics.
    _write_static_map(writer, channels, result, int(t_ns[0]))
    for topic, prefix in (("/truth/pose", ""), ("/estimate/pose", "_hat")):
        _write_poses(
            writer,
            channels.protobuf(topic, PoseInFrame),
            t_ns,
            ts["x" + prefix],
            ts["y" + prefix],
            ts["theta" + prefix],
        )

    fields = _metrics(result)
    _write_json_rows(
        writer,
        channels.json("/metrics", "sensectl.Metrics", list(fields), ["step"]),
        t_ns,
        "step",
        fields,
    )
    _write_scene(writer, channels.protobuf("/scene", SceneUpdate), result, t_ns)


def _write_poses(
    writer: Writer,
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
        writer.add_message(channel, ns, msg.SerializeToString(), ns, seq)


def _metrics(result: RunResult) -> dict[str, FloatArray]:
    """The ``/metrics`` fields, each of shape (n,): see the module docstring."""
    ts, plan = result.timeseries, result.plan
    t = np.asarray(ts["t"], dtype=np.float64)
    out: dict[str, FloatArray] = {"t": t, "s": np.asarray(ts["s"], dtype=np.float64)}
    for key in (
        "info_lambda_min",
        "info_lambda_max",
        "filter_info_lambda_min",
        "filter_info_lambda_max",
        "actual_cov_lambda_max",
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
        out["plan_t" if key == "t" else key] = np.where(row >= 0, latest, np.nan)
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
    writer: Writer,
    channel: int,
    t_ns: NDArray[np.int64],
    counter: str,
    columns: Mapping[str, FloatArray],
) -> None:
    """One JSON object per row, ``{counter: i, key: value, ...}``, keys in ``columns`` order."""
    template = "{" + f'"{counter}": %d' + "".join(f', "{k}": %s' for k in columns) + "}"
    texts = [_json_column(v) for v in columns.values()]
    for i, (ns, *row) in enumerate(zip(t_ns.tolist(), *texts, strict=True)):
        writer.add_message(channel, ns, (template % (i, *row)).encode(), ns, i)


def _write_static_map(writer: Writer, channels: _Channels, result: RunResult, t0_ns: int) -> None:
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
    for name, ctrl, color in (
        ("path/initial", result.initial_ctrl, _GREY),
        ("path/preplanned", result.preplanned_ctrl, _PLAN_FAINT),
        ("path/final", result.final_ctrl, _PLAN),
    ):
        entity = SceneEntity(frame_id=FRAME, id=name)
        _add_line(entity, sample_splines(result.knots, result.degree, ctrl), color, 0.03)
        entities.append(entity)
    for name, xs, ys, color in (
        ("trajectory/truth", ts["x"], ts["y"], _TRUTH_FAINT),
        ("trajectory/estimate", ts["x_hat"], ts["y_hat"], _ESTIMATE_FAINT),
    ):
        entity = SceneEntity(frame_id=FRAME, id=name)
        _add_line(entity, np.column_stack([xs, ys]), color, 0.02)
        entities.append(entity)
    for entity in entities:
        entity.timestamp.seconds, entity.timestamp.nanos = stamp_s, stamp_n
    update = SceneUpdate(entities=entities)
    writer.add_message(
        channels.protobuf("/map", SceneUpdate), t0_ns, update.SerializeToString(), t0_ns, 0
    )


def _write_scene(writer: Writer, channel: int, result: RunResult, t_ns: NDArray[np.int64]) -> None:
    """``/scene`` at ~SCENE_RATE Hz: covariance ellipse, latest planned spline, control points."""
    ts, plan = result.timeseries, result.plan
    t = np.asarray(ts["t"], dtype=np.float64)
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    every = max(1, round(1.0 / (SCENE_RATE * dt)))
    steps = np.unique(np.append(np.arange(0, n, every), n - 1))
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

    sphere_template = SpherePrimitive(
        pose=_pose(0.0, 0.0), size=Vector3(x=0.16, y=0.16, z=0.16), color=_PLAN
    )
    for seq, k in enumerate(steps.tolist()):
        ns = int(t_ns[k])
        stamp_s, stamp_n = divmod(ns, 1_000_000_000)
        cov = SceneEntity(frame_id=FRAME, id="estimate/covariance")
        _add_line(cov, None, _COVARIANCE, 0.02, LinePrimitive.LINE_STRIP, ell_bytes[seq])
        entities = [cov]
        if has_plan:
            spline = SceneEntity(frame_id=FRAME, id="plan/spline")
            _add_line(spline, None, _PLAN, 0.04, LinePrimitive.LINE_STRIP, spline_bytes[seq])
            points = SceneEntity(frame_id=FRAME, id="plan/control_points")
            _add_line(points, None, _PLAN_FAINT, 0.015, LinePrimitive.LINE_STRIP, poly_bytes[seq])
            for cx, cy in ctrl_list[seq]:
                sphere = points.spheres.add()
                sphere.CopyFrom(sphere_template)
                sphere.pose.position.x, sphere.pose.position.y = cx, cy
            entities += [spline, points]
        for entity in entities:
            entity.timestamp.seconds, entity.timestamp.nanos = stamp_s, stamp_n
        writer.add_message(channel, ns, SceneUpdate(entities=entities).SerializeToString(), ns, seq)


# --- protobuf helpers ------------------------------------------------------------------------


def _pose(x: float, y: float, yaw: float = 0.0) -> Pose:
    return Pose(
        position=Vector3(x=x, y=y, z=0.0),
        orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)),
    )


def _add_line(
    entity: SceneEntity,
    xy: FloatArray | None,
    color: Color,
    thickness: float,
    kind: int = LinePrimitive.LINE_STRIP,
    encoded_points: bytes | None = None,
) -> None:
    """Append a ``LinePrimitive`` through ``xy`` (shape (k, 2)) or pre-encoded ``points``."""
    line = entity.lines.add()
    line.type = kind
    line.thickness = thickness
    line.color.CopyFrom(color)
    line.pose.orientation.w = 1.0
    line.MergeFromString(encoded_points if encoded_points is not None else _points_bytes(xy)[0])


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

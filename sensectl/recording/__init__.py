"""Recordings of one run: ``recording.rrd`` (Rerun) and ``recording.mcap`` (Foxglove).

Two adapters, one per SDK, and the only modules of sensectl that import them:

- :mod:`sensectl.recording.rerun`: :func:`~sensectl.recording.rerun.write_rrd`, ``view``;
- :mod:`sensectl.recording.mcap`: :func:`~sensectl.recording.mcap.write_mcap`.

This package itself imports neither SDK at import time (``import rerun`` alone costs ~0.4 s):
the adapters load on the first call of :func:`write_recordings` or :func:`view`. What both
adapters draw from a :class:`~sensectl.runresult.RunResult` -- covariance ellipses, sampled
splines, wrapped errors, timestamps, metadata, the estimated landmarks (:func:`landmarks`) -- is
computed here, once, vectorised over steps.

Time is simulation time everywhere: Rerun's ``sim_time`` timeline and MCAP's ``log_time`` /
``publish_time`` are both ``round(t * 1e9)`` nanoseconds since the start of the run.
"""

from __future__ import annotations

import io
import tempfile
import time
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import BSpline

from sensectl import __version__
from sensectl.core.types import FloatArray
from sensectl.palette import LANDMARK_COLORS
from sensectl.results import atomic_output
from sensectl.runresult import RunResult, landmark_numbers

__all__ = [
    "LANDMARK_COLORS",
    "MCAP_NAME",
    "RRD_NAME",
    "Landmarks",
    "RecordingError",
    "atomic_output",
    "covariance_ellipses",
    "covariance_lambda_max",
    "known_markers",
    "landmark_numbers",
    "landmarks",
    "map_ranges",
    "plan_control_points",
    "recording_id",
    "recording_metadata",
    "sample_splines",
    "time_ns",
    "view",
    "wrap_angle",
    "encode_recordings",
    "write_recordings",
]

RRD_NAME = "recording.rrd"
MCAP_NAME = "recording.mcap"

#: Radius of the drawn position-uncertainty ellipse, in standard deviations.
ELLIPSE_SIGMA = 3.0
#: Vertices of one ellipse (the closed strip repeats the first one).
ELLIPSE_POINTS = 32
#: Samples of one drawn spline on s in [0, 1].
SPLINE_SAMPLES = 50



class RecordingError(Exception):
    """A recording cannot be written or shown (the message says what to do instead)."""


def write_recordings(result: RunResult, run_dir: Path, metadata: Mapping[str, str]) -> list[Path]:
    """Write ``run_dir/recording.rrd`` and ``run_dir/recording.mcap``, each atomically.

    Each file is first written completely to a temporary file in ``run_dir``, fsynced, and
    renamed over its final name (``os.replace``): a reader never sees a partial recording, and
    a failure while writing a file leaves that file as it was (absent, or the previous one) and
    no temporary file behind. The Rerun file is written first; if the MCAP one then fails, the
    new ``.rrd`` stays (it is complete) and the exception propagates.

    Parameters
    ----------
    result : RunResult
        The run to draw.
    run_dir : Path
        The run's folder (created if missing).
    metadata : mapping of str to str
        At least ``scenario``; ``planner`` and ``seed`` default to the summary's, ``version``
        to sensectl's. Stored as Rerun recording properties and an MCAP metadata record.

    Returns
    -------
    list of Path
        ``[run_dir / "recording.rrd", run_dir / "recording.mcap"]``.
    """
    from sensectl.recording.mcap import write_mcap
    from sensectl.recording.rerun import write_rrd

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    rrd, mcap = run_dir / RRD_NAME, run_dir / MCAP_NAME
    write_rrd(result, rrd, metadata)
    write_mcap(result, mcap, metadata)
    return [rrd, mcap]


def encode_recordings(result: RunResult, metadata: Mapping[str, str]) -> dict[str, bytes]:
    """The two recordings of :func:`write_recordings` as bytes, ``{file name: content}``.

    For workers that do not share the results folder's file system (a sweep's workers encode,
    its parent writes): the Rerun SDK writes only to a file, so its recording goes through a
    private temporary folder; the MCAP one is written in memory.
    """
    from sensectl.recording.mcap import write_mcap_to
    from sensectl.recording.rerun import write_rrd

    with tempfile.TemporaryDirectory(prefix="sensectl-rrd-") as tmp:
        path = Path(tmp) / RRD_NAME
        write_rrd(result, path, metadata)
        rrd = path.read_bytes()
    buffer = io.BytesIO()
    write_mcap_to(buffer, result, metadata)
    return {RRD_NAME: rrd, MCAP_NAME: buffer.getvalue()}


def view(run_dir: Path) -> None:
    """Open ``run_dir/recording.rrd`` in the Rerun viewer (:func:`.rerun.view`)."""
    from sensectl.recording.rerun import view as _view

    _view(run_dir)


def recording_metadata(result: RunResult, metadata: Mapping[str, str]) -> dict[str, str]:
    """The metadata stored in both files: the caller's, completed from the run's summary.

    Keys always present: ``scenario``, ``planner``, ``seed``, ``status``, ``version``
    (sensectl's), ``created`` (wall-clock UTC, ISO 8601). Caller's keys win.
    """
    summary = result.summary
    out = {
        "scenario": "unnamed",
        "planner": str(summary.get("planner", "")),
        "seed": str(summary.get("seed", "")),
        "status": str(summary.get("status", "")),
        "version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    out.update({str(k): str(v) for k, v in metadata.items()})
    return out


def recording_id(metadata: Mapping[str, str]) -> str:
    """A deterministic UUID for one run: the same scenario, planner, seed, version -> same id."""
    key = "|".join(f"{k}={metadata.get(k, '')}" for k in ("scenario", "planner", "seed", "version"))
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "sensectl:" + key))


def time_ns(t: FloatArray) -> NDArray[np.int64]:
    """Simulation time [s] -> integer nanoseconds, same shape (the clock of both files)."""
    return np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def wrap_angle(a: FloatArray) -> FloatArray:
    """Angle(s) wrapped to [-pi, pi), same shape."""
    return np.asarray((np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


def covariance_ellipses(
    x: FloatArray,
    y: FloatArray,
    p_xx: FloatArray,
    p_xy: FloatArray,
    p_yy: FloatArray,
    n_sigma: float = ELLIPSE_SIGMA,
    n_points: int = ELLIPSE_POINTS,
) -> FloatArray:
    """Closed ``n_sigma`` ellipses of the position covariances, one per step.

    The ellipse ``{mu + n_sigma L u : |u| = 1}`` with ``L L^T = [[P_xx, P_xy], [P_xy, P_yy]]``
    (closed-form 2x2 Cholesky; a non-positive pivot is clipped to 0, so a degenerate covariance
    draws a segment instead of failing).

    Parameters
    ----------
    x, y, p_xx, p_xy, p_yy : ndarray, shape (n,)
        Centres and the position block of the covariance.

    Returns
    -------
    ndarray, shape (n, n_points + 1, 2)
        Vertices; the last repeats the first.
    """
    l11 = np.sqrt(np.clip(p_xx, 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        l21 = np.where(l11 > 0.0, p_xy / l11, 0.0)
    l22 = np.sqrt(np.clip(p_yy - l21**2, 0.0, None))
    phi = np.linspace(0.0, 2.0 * np.pi, n_points + 1)
    phi[-1] = 0.0
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty((len(x), n_points + 1, 2))
    out[..., 0] = x[:, None] + n_sigma * l11[:, None] * c
    out[..., 1] = y[:, None] + n_sigma * (l21[:, None] * c + l22[:, None] * s)
    return out


def covariance_lambda_max(p_xx: FloatArray, p_xy: FloatArray, p_yy: FloatArray) -> FloatArray:
    """The larger eigenvalue of each 2x2 covariance ``[[P_xx, P_xy], [P_xy, P_yy]]`` [m^2]
    (closed form), same shape as the entries; NaN where an entry is."""
    a, b, c = (np.asarray(v, dtype=np.float64) for v in (p_xx, p_xy, p_yy))
    return np.asarray((a + c) / 2.0 + np.hypot((a - c) / 2.0, b), dtype=np.float64)


@dataclass(frozen=True)
class Landmarks:
    """The estimated markers of one run, ``k`` of them, over its ``n`` steps (read by
    :func:`landmarks` from the ``marker_i_*`` columns of the time series).

    Attributes
    ----------
    numbers : list of int, length k
        1-based marker numbers (``i`` of ``marker_i_*``), increasing.
    truth : ndarray, shape (k, 2)
        True positions [m] (constant over the run; NaN when the run has no step).
    estimate : ndarray, shape (n, k, 2)
        The filter's estimates [m].
    cov : ndarray, shape (n, k, 3)
        The filter's covariance of each landmark: ``P_xx``, ``P_xy``, ``P_yy`` [m^2].
    """

    numbers: list[int]
    truth: FloatArray
    estimate: FloatArray
    cov: FloatArray

    def __len__(self) -> int:
        return len(self.numbers)

    @property
    def labels(self) -> list[str]:
        """``m<i>`` for each landmark: the marker's own label."""
        return [f"m{i}" for i in self.numbers]

    @property
    def colors(self) -> list[tuple[int, int, int]]:
        """Each landmark's colour (:data:`LANDMARK_COLORS`, in turn)."""
        return [LANDMARK_COLORS[j % len(LANDMARK_COLORS)] for j in range(len(self))]

    def error(self) -> FloatArray:
        """``|estimate - truth|`` [m], shape (n, k)."""
        return np.asarray(np.hypot(*np.moveaxis(self.estimate - self.truth[None], -1, 0)),
                          dtype=np.float64)

    def sigma_max(self) -> FloatArray:
        """``sqrt(lambda_max(P))`` [m] of each landmark's covariance (the standard deviation
        along its ellipse's major axis), shape (n, k)."""
        lam = covariance_lambda_max(self.cov[..., 0], self.cov[..., 1], self.cov[..., 2])
        return np.asarray(np.sqrt(np.clip(lam, 0.0, None)), dtype=np.float64)

    def ellipses(self, rows: NDArray[np.integer] | slice = slice(None)) -> FloatArray:
        """The closed 3-sigma ellipses (:func:`covariance_ellipses`) of every landmark at the
        steps ``rows`` (default: every step), shape (len(rows), k, ELLIPSE_POINTS + 1, 2)."""
        est, cov = self.estimate[rows], self.cov[rows]
        rows_n, k = est.shape[:2]
        flat = covariance_ellipses(est[..., 0].reshape(-1), est[..., 1].reshape(-1),
                                   cov[..., 0].reshape(-1), cov[..., 1].reshape(-1),
                                   cov[..., 2].reshape(-1))
        return flat.reshape(rows_n, k, *flat.shape[1:])


def known_markers(
    markers: FloatArray, estimated: Iterable[int] = ()
) -> tuple[FloatArray, list[str]]:
    """The markers whose positions are known (not estimated) and their labels ``m<i>``.

    Parameters
    ----------
    markers : ndarray, shape (m, 2)
        Every marker's nominal position [m] (an estimated marker's is its prior mean, not where
        it is: drawn as a landmark instead).
    estimated : iterable of int
        1-based numbers of the estimated markers (:attr:`Landmarks.numbers`).

    Returns
    -------
    positions : ndarray, shape (m - k, 2)
    labels : list of str, length m - k
    """
    markers = np.asarray(markers, dtype=np.float64).reshape(-1, 2)
    skip = set(estimated)
    keep = [i for i in range(len(markers)) if i + 1 not in skip]
    return markers[keep], [f"m{i + 1}" for i in keep]


def landmarks(timeseries: Mapping[str, FloatArray]) -> Landmarks:
    """The estimated markers of a run's time series (``k = 0`` when it has none).

    Parameters
    ----------
    timeseries : mapping of str to ndarray, each of shape (n,)
        Holds ``marker_i_x``, ``marker_i_y``, ``marker_i_x_hat``, ``marker_i_y_hat``,
        ``marker_i_P_xx``, ``marker_i_P_xy``, ``marker_i_P_yy`` for each estimated marker i.
    """
    numbers = landmark_numbers(timeseries)
    n = len(timeseries["t"]) if "t" in timeseries else 0

    def column(i: int, name: str) -> FloatArray:
        return np.asarray(timeseries[f"marker_{i}_{name}"], dtype=np.float64).reshape(-1)

    def stack(names: tuple[str, ...]) -> FloatArray:
        per = [np.stack([column(i, name) for name in names], axis=-1) for i in numbers]
        return np.stack(per, axis=1) if per else np.zeros((n, 0, len(names)))

    truth = stack(("x", "y"))
    return Landmarks(
        numbers=list(numbers),
        truth=truth[0] if len(truth) else np.full((len(numbers), 2), np.nan),
        estimate=stack(("x_hat", "y_hat")),
        cov=stack(("P_xx", "P_xy", "P_yy")),
    )


def plan_control_points(plan: Mapping[str, FloatArray], n_ctrl: int) -> FloatArray:
    """Control points of every plan row, shape (rows, N, 2), from ``ctrl_x_j`` / ``ctrl_y_j``."""
    cx = np.stack([plan[f"ctrl_x_{j + 1}"] for j in range(n_ctrl)], axis=-1)
    cy = np.stack([plan[f"ctrl_y_{j + 1}"] for j in range(n_ctrl)], axis=-1)
    return np.asarray(np.stack([cx, cy], axis=-1), dtype=np.float64)


def sample_splines(
    knots: FloatArray, degree: int, ctrl: FloatArray, n_samples: int = SPLINE_SAMPLES
) -> FloatArray:
    """Sample clamped B-splines on s in [0, 1], all at once.

    Parameters
    ----------
    knots : ndarray, shape (N + degree + 1,)
    degree : int
    ctrl : ndarray, shape (rows, N, 2) or (N, 2)
        Control points of one or many splines on the same knots.

    Returns
    -------
    ndarray, shape (rows, n_samples, 2) or (n_samples, 2)
    """
    ctrl = np.asarray(ctrl, dtype=np.float64)
    n_ctrl = len(knots) - degree - 1
    basis = BSpline(np.asarray(knots, dtype=np.float64), np.eye(n_ctrl), degree)(
        np.linspace(0.0, 1.0, n_samples)
    )  # (n_samples, N)
    return np.asarray(basis @ ctrl, dtype=np.float64)


def map_ranges(points: list[FloatArray]) -> tuple[tuple[float, float], tuple[float, float]]:
    """The map view's (x, y) ranges: the box of the finite ``points`` (each shape (n, 2)) with a
    10 % margin (half-widths at least 1 m), its y range negated for a map mirrored to draw y up
    (Rerun's 2D views draw y downwards); (-1, 1) on both axes when no point is finite."""
    allp = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in points])
    allp = allp[np.isfinite(allp).all(axis=1)]
    if len(allp) == 0:
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    centre, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0 * 1.1, 1.0)
    return ((float(centre[0] - half[0]), float(centre[0] + half[0])),
            (float(-centre[1] - half[1]), float(-centre[1] + half[1])))

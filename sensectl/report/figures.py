"""The report's figures: Fig. 1 and Fig. 2 of the paper, λmin(P⁻¹) over time, grid trends.

Every builder takes the figure's width in inches and returns a :class:`Plot`: the matplotlib
:class:`~matplotlib.figure.Figure` and the numbers it draws as a tidy DataFrame (written beside
the figure as CSV, so a user can redraw it). Layouts adapt to the width (a narrow figure stacks
what a wide one puts side by side); text sizes and line widths are in points and the same at
every width and in every format, so a 3.5 in figure in a paper's column and a 7 in one across
the page look alike.

Figures are built on :class:`~matplotlib.figure.Figure` objects and written by their own canvas:
pyplot (and with it any display or global figure registry) is never touched. Every figure is
drawn under matplotlib's default style plus :data:`RC`, whatever the user's matplotlibrc, with
the DejaVu fonts that ship with matplotlib; jitter comes from a fixed seed and the files carry no
date, so the same inputs give the same bytes. Vector formats embed their fonts:
``pdf.fonttype = 42`` embeds TrueType subsets (editable, searchable text; matplotlib's default,
Type 3, is refused by some publishers' checks), and ``svg.fonttype = "path"`` stores each glyph
once as a path (an SVG cannot embed a font file; ``"none"`` would leave the text to whatever
fonts the viewer has, so the look would vary). Colours: :mod:`sensectl.palette`.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, cast

import matplotlib
import matplotlib.style as mplstyle
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike

from sensectl import palette, runresult
from sensectl.core.angles import wrap
from sensectl.core.bspline import basis_matrix, clamped_uniform_knots
from sensectl.core.types import FloatArray
from sensectl.report.stats import CI_LEVEL, METRIC_LABELS, bootstrap_median_ci, finite
from sensectl.runresult import LANDMARK_COLUMNS

#: Formats a figure can be written in.
FIGURE_FORMATS: tuple[str, ...] = ("png", "pdf", "svg")
#: Named widths [in]: one column of a two-column paper, and the whole text width.
NAMED_WIDTHS: dict[str, float] = {"column": 3.5, "page": 7.0}
#: Range of a width given in inches.
MIN_WIDTH, MAX_WIDTH = 2.0, 20.0
#: Below this width [in] a figure stacks its panels.
NARROW = 5.0
#: Resolution of the PNG files [dots per inch]: a 7 in figure is 1400 px wide.
DPI = 200
#: Matplotlib settings of every figure (on top of the default style).
RC: dict[str, Any] = {
    "font.family": "DejaVu Sans",
    "mathtext.fontset": "dejavusans",
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "figure.titlesize": 9.0,
    "lines.linewidth": 1.0,
    "lines.markersize": 3.0,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "grid.linewidth": 0.3,
    "grid.color": palette.FIGURE_GRID,
    "legend.frameon": False,
    "legend.handlelength": 2.2,
    "axes.titlepad": 3.0,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.fonttype": "path",
    "svg.hashsalt": "sensectl",
    "savefig.dpi": DPI,
}
#: File metadata left out so that the same figure gives the same bytes (no creation date).
_METADATA: dict[str, dict[str, Any]] = {
    "png": {},
    "pdf": {"CreationDate": None, "ModDate": None},
    "svg": {"Date": None},
}
#: Line styles of the planners in display order (dotted is kept for the filter's own P⁻¹).
PLANNER_STYLES: tuple[Any, ...] = ("-", "--", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (8, 2)))
#: A y axis becomes logarithmic when its positive values span more than this ratio.
LOG_Y_SPAN = 100.0
#: A parameter axis becomes logarithmic when its positive values span more than this ratio.
LOG_X_SPAN = 10.0
#: Curves within this relative tolerance of one already drawn are not drawn again.
SAME_CURVE_RTOL = 1e-9
#: Points along an evaluated B-spline.
SPLINE_SAMPLES = 300
#: Half-width of the jitter of individual runs in the box plots (box width is 0.5).
JITTER = 0.12
#: Points of the normalised time t / t_f at which λmin(P⁻¹) is summarised over seeds.
TAU_SAMPLES = 101
#: Horizontal offset between the planners' markers in a trend figure (fraction of a step).
DODGE = 0.06
#: Mean width of a character of an axes title [in] (DejaVu Sans at 8 pt, a little spare).
TITLE_CHAR_IN = 0.068
#: Points along a drawn covariance ellipse (closed: the first point is repeated last).
ELLIPSE_SAMPLES = 121
#: Radius of the drawn covariance ellipses in standard deviations (3σ, as the summary's
#: ``landmark_area_3sigma``).
ELLIPSE_SIGMA = 3.0


@dataclass(frozen=True)
class Width:
    """A figure width: its name in file paths (``column``, ``page``, ``4.5in``) and inches."""

    label: str
    inches: float


def parse_widths(text: str) -> tuple[Width, ...]:
    """``"column"``, ``"page"``, a number of inches, or several of them comma-separated.

    Raises
    ------
    ValueError
        On an unknown name, a number outside [MIN_WIDTH, MAX_WIDTH], or a repeated width.
    """
    widths: list[Width] = []
    for item in (s.strip() for s in text.split(",")):
        if item in NAMED_WIDTHS:
            widths.append(Width(item, NAMED_WIDTHS[item]))
            continue
        try:
            inches = float(item.removesuffix("in"))
        except ValueError:
            raise ValueError(f"figure width {item!r}: use column (3.5 in), page (7 in) or a "
                             f"number of inches") from None
        if not MIN_WIDTH <= inches <= MAX_WIDTH:
            raise ValueError(f"figure width {item!r}: between {MIN_WIDTH:g} and "
                             f"{MAX_WIDTH:g} inches")
        widths.append(Width(f"{inches:g}in", inches))
    labels = [w.label for w in widths]
    if len(set(labels)) != len(labels) or len({w.inches for w in widths}) != len(widths):
        raise ValueError(f"figure widths repeat: {text!r}")
    return tuple(widths)


def parse_formats(text: str) -> tuple[str, ...]:
    """Comma-separated figure formats (of :data:`FIGURE_FORMATS`), duplicates dropped."""
    formats = [s.strip().lower() for s in text.split(",") if s.strip()]
    unknown = [f for f in formats if f not in FIGURE_FORMATS]
    if unknown or not formats:
        raise ValueError(f"figure formats {text!r}: choose from {', '.join(FIGURE_FORMATS)}")
    return tuple(dict.fromkeys(formats))


@dataclass(frozen=True)
class Plot:
    """A figure and the numbers it draws (tidy: one row per drawn value, columns per builder)."""

    figure: Figure
    data: pd.DataFrame


@contextmanager
def _style() -> Iterator[None]:
    with mplstyle.context("default"), matplotlib.rc_context(cast(Any, RC)):
        yield


#: The report's style and figure factory, for figure builders outside this module.
style = _style


def new_figure(width: float, height: float) -> Figure:
    """A figure of the report's look (see :func:`_new_figure`)."""
    return _new_figure(width, height)


def save_all(figure: Figure, paths: Sequence[Path]) -> None:
    """Write ``figure`` to each path (format from the suffix) with one layout for all of them.

    The layout is computed once, by Agg at :data:`DPI` (the PNG's own, so a PNG is the same
    bytes whichever other formats are asked), then kept: every format draws the same
    positions, and none is laid out again.
    """
    rest = list(paths)
    if rest and rest[0].suffix == ".png":
        save(figure, rest.pop(0))  # lays the figure out
    elif len(rest) > 1:
        with _style():
            figure.draw_without_rendering()
    if rest:
        figure.set_layout_engine("none")
    for path in rest:
        save(figure, path)


def save(figure: Figure, path: Path) -> None:
    """Write ``figure`` in the format of ``path``'s suffix (png, pdf, svg), deterministically."""
    fmt = path.suffix.lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"not a figure format: {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with _style():
        figure.savefig(path, format=fmt, dpi=DPI, metadata=_METADATA[fmt])


def _new_figure(width: float, height: float) -> Figure:
    """A figure of ``width`` x ``height`` inches with constrained layout and tight padding."""
    engine = ConstrainedLayoutEngine(w_pad=0.03, h_pad=0.03, wspace=0.04, hspace=0.04)
    return Figure(figsize=(width, height), dpi=DPI, layout=engine)


def _pair(fig: Figure, rows: int, cols: int, **kwargs: Any) -> tuple[Any, Any]:
    """The two subfigures of a 2 x 1 or 1 x 2 split of ``fig``."""
    subfigs = fig.subfigures(rows, cols, squeeze=False, **kwargs)
    assert isinstance(subfigs, np.ndarray) and subfigs.size == 2
    first, second = subfigs.ravel()
    return first, second


def _wide(values: FloatArray, span: float) -> bool:
    """True when every value is positive and max / min exceeds ``span``."""
    v = values[np.isfinite(values)]
    return bool(v.size and np.all(v > 0) and v.max() / v.min() > span)


def _style_of(index: int) -> Any:
    return PLANNER_STYLES[index % len(PLANNER_STYLES)]


def _fit_title(text: str, inches: float) -> str:
    """``text`` broken at spaces into lines that fit a panel ``inches`` wide (one line when it
    fits already): about :data:`TITLE_CHAR_IN` inches per character of a title."""
    chars = max(10, int(inches / TITLE_CHAR_IN))
    return text if len(text) <= chars else textwrap.fill(text, chars)


def _legend_below(fig: Figure, handles: list[Any], labels: list[str], ncol: int) -> None:
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=max(1, ncol))


# ---------------------------------------------------------------------------------------------
# Run tables


@dataclass(frozen=True)
class RunTrace:
    """The per-step and per-update tables of one run (None where the file is missing)."""

    planner: str
    seed: int
    timeseries: pd.DataFrame | None
    plan: pd.DataFrame | None
    optimum: pd.DataFrame | None = None  # optimum.parquet: one row per start of the optimum


def control_points(row: pd.Series) -> FloatArray:
    """Control points ``ctrl_x_j, ctrl_y_j`` of one plan row, shape (N, 2), j ascending."""
    def index(prefix: str) -> list[str]:
        cols = [c for c in row.index if re.fullmatch(rf"{prefix}\d+", str(c))]
        return sorted(cols, key=lambda c: int(str(c)[len(prefix):]))

    xs, ys = index("ctrl_x_"), index("ctrl_y_")
    return np.column_stack([row[xs].to_numpy(float), row[ys].to_numpy(float)])


def spline_curve(ctrl: FloatArray, degree: int, samples: int = SPLINE_SAMPLES) -> FloatArray:
    """Points of the clamped uniform B-spline with control points ``ctrl`` (N, 2) on s in [0, 1].

    Returns
    -------
    ndarray, shape (samples, 2)
    """
    knots = clamped_uniform_knots(len(ctrl), degree)
    return basis_matrix(knots, degree, np.linspace(0.0, 1.0, samples)) @ ctrl


def plan_splines(plan: pd.DataFrame) -> dict[str, FloatArray]:
    """Control points worth drawing from a plan table, keyed by role.

    ``initial``: the first row (the initial guess, before pre-planning); ``start``: the first row
    after t = 0 (the pre-planned path the robot starts on: the paper's thin blue line), when it
    differs; ``final``: the last row (the paper's thick blue line), when it differs.
    """
    if plan.empty:
        return {}
    t = plan["t"].to_numpy(float) if "t" in plan else np.zeros(len(plan))
    out = {"initial": control_points(plan.iloc[0])}
    moving = np.flatnonzero(t > 0.0)
    if moving.size:
        start = control_points(plan.iloc[int(moving[0])])
        if not np.allclose(start, out["initial"], rtol=SAME_CURVE_RTOL, atol=0.0):
            out["start"] = start
    final = control_points(plan.iloc[-1])
    if not any(np.allclose(final, c, rtol=SAME_CURVE_RTOL, atol=0.0) for c in out.values()):
        out["final"] = final
    return out


def best_optimum(table: pd.DataFrame | None) -> FloatArray | None:
    """Control points (N, 2) of the best start of an ``optimum.parquet`` table, or None."""
    if table is None or table.empty or "value" not in table:
        return None
    values = table["value"].to_numpy(float)
    if not np.isfinite(values).any():
        return None
    return control_points(table.iloc[int(np.nanargmax(values))])


def landmark_numbers(timeseries: pd.DataFrame | None) -> tuple[int, ...]:
    """The 1-based numbers of the markers a run estimated (:func:`sensectl.runresult.
    landmark_numbers` of its time series' columns; empty for None)."""
    return () if timeseries is None else runresult.landmark_numbers(timeseries.columns)


def ellipse_points(center: ArrayLike, cov: ArrayLike, sigma: float = ELLIPSE_SIGMA,
                   samples: int = ELLIPSE_SAMPLES) -> FloatArray:
    """The ``sigma``-standard-deviation ellipse {c + d : dᵀ P⁻¹ d = sigma²} of a 2-D Gaussian.

    Parameters
    ----------
    center : array_like, shape (2,), the mean c [m]
    cov : array_like, shape (2, 2), its covariance P [m²] (symmetrised; negative eigenvalues of
        rounding are taken as 0)
    sigma : radius in standard deviations
    samples : points, the first repeated last (a closed curve)

    Returns
    -------
    ndarray, shape (samples, 2) [m]; its area tends to π sigma² √det P as samples grow.
    """
    c = np.asarray(center, dtype=float).reshape(2)
    p = np.asarray(cov, dtype=float).reshape(2, 2)
    w, v = np.linalg.eigh(0.5 * (p + p.T))
    angle = np.linspace(0.0, 2.0 * np.pi, samples)
    circle = np.vstack([np.cos(angle), np.sin(angle)])  # (2, samples)
    axes = v @ (sigma * np.sqrt(np.clip(w, 0.0, None))[:, None] * circle)
    points: FloatArray = c + axes.T
    return points


def final_landmarks(timeseries: pd.DataFrame) -> list[tuple[int, FloatArray, FloatArray,
                                                             FloatArray]]:
    """Per estimated marker (:func:`landmark_numbers`) at the last row where its estimate and
    covariance are finite: (number, true position (2,) [m], estimate (2,) [m], filter
    covariance (2, 2) [m²]); markers without such a row are left out."""
    out = []
    for i in landmark_numbers(timeseries):
        cols = [c.format(i=i) for c in LANDMARK_COLUMNS]
        values = timeseries[cols].to_numpy(float)
        good = np.flatnonzero(np.isfinite(values).all(axis=1))
        if not good.size:
            continue
        x, y, xh, yh, pxx, pxy, pyy = values[good[-1]]
        out.append((i, np.array([x, y]), np.array([xh, yh]),
                    np.array([[pxx, pxy], [pxy, pyy]])))
    return out


def _rows(panel: str, series: str, planner: str, seed: int, x: Any, y: Any) -> pd.DataFrame:
    return pd.DataFrame({"panel": panel, "series": series, "planner": planner, "seed": seed,
                         "x": np.asarray(x, float), "y": np.asarray(y, float)})


# ---------------------------------------------------------------------------------------------
# Fig. 1: trajectories, estimation errors, lambda_min(P^-1) over time

#: Trajectory panel roles: (label, colour (None: the planner's), line width, line style).
_TRAJECTORY_ROLES: dict[str, tuple[str, str | None, float, Any]] = {
    "initial": ("initial guess", palette.FIGURE_CONTEXT, 0.8, ":"),
    "start": ("path at start", None, 0.7, "-"),
    "final": ("final B-spline", None, 2.0, "-"),
    "fixed": ("path (never re-planned)", None, 2.0, "-"),
    "optimum": ("best optimum at t0", None, 0.9, (0, (4, 2))),
    "true": ("true trajectory", palette.FIGURE_TRUTH, 1.3, "-"),
    "estimate": ("estimate", palette.FIGURE_ESTIMATE, 0.7, "-"),
}
#: How an estimated marker is drawn: its true position (an open black diamond), in the
#: planner's colour its final estimate (a cross) and its final 3σ ellipse (a thin line).
_LANDMARK_TRUE: dict[str, Any] = {"marker": "D", "ms": 3.5, "mfc": "none", "mew": 0.7, "ls": "none"}
_LANDMARK_ESTIMATE: dict[str, Any] = {"marker": "x", "ms": 4.0, "mew": 1.0, "ls": "none"}
_LANDMARK_ELLIPSE_LW = 0.9


def _landmarks(ax: Axes, trace: RunTrace, color: str, data: list[pd.DataFrame]) -> None:
    """The run's estimated markers at t_f (:func:`final_landmarks`), their rows appended to
    ``data``: series ``landmark_<i>_true``, ``landmark_<i>_estimate`` (one point each) and
    ``landmark_<i>_ellipse`` (the closed 3σ ellipse of the filter's P, :func:`ellipse_points`)."""
    if trace.timeseries is None:
        return
    for i, truth, estimate, cov in final_landmarks(trace.timeseries):
        ring = ellipse_points(estimate, cov)
        ax.plot(ring[:, 0], ring[:, 1], color=color, lw=_LANDMARK_ELLIPSE_LW)
        ax.plot(truth[0], truth[1], color=palette.FIGURE_TRUTH, **_LANDMARK_TRUE)
        ax.plot(estimate[0], estimate[1], color=color, **_LANDMARK_ESTIMATE)
        for role, xy in (("true", truth[None, :]), ("estimate", estimate[None, :]),
                         ("ellipse", ring)):
            data.append(_rows("trajectory", f"landmark_{i}_{role}", trace.planner, trace.seed,
                              xy[:, 0], xy[:, 1]))


def _trajectory_panel(ax: Axes, trace: RunTrace, markers: FloatArray, degree: int,
                      data: list[pd.DataFrame]) -> None:
    color = palette.planner_color(trace.planner)

    def draw(role: str, xy: FloatArray) -> None:
        _, c, lw, ls = _TRAJECTORY_ROLES[role]
        ax.plot(xy[:, 0], xy[:, 1], color=c or color, lw=lw, ls=ls)
        data.append(_rows("trajectory", role, trace.planner, trace.seed, xy[:, 0], xy[:, 1]))

    if trace.plan is not None:
        splines = plan_splines(trace.plan)
        if list(splines) == ["initial"]:
            splines = {"fixed": splines["initial"]}
        for role, ctrl in splines.items():
            draw(role, spline_curve(ctrl, degree))
    best = best_optimum(trace.optimum)
    if best is not None:
        draw("optimum", spline_curve(best, degree))
    ts = trace.timeseries
    if ts is not None and not ts.empty:
        draw("true", ts[["x", "y"]].to_numpy(float))
        draw("estimate", ts[["x_hat", "y_hat"]].to_numpy(float))
        ax.plot(ts["x"].iloc[:1], ts["y"].iloc[:1], "o", color=palette.FIGURE_TRUTH, ms=3)
    estimated = set(landmark_numbers(ts))
    known = markers[[j for j in range(len(markers)) if j + 1 not in estimated]]
    if known.size:  # an estimated marker's nominal position is not its true one
        ax.plot(known[:, 0], known[:, 1], "^", color=palette.FIGURE_MARKER, ms=4, ls="none")
    _landmarks(ax, trace, color, data)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{trace.planner}, seed {trace.seed}", color=color, fontweight="bold")
    ax.grid(True)


def _role_handles(landmarks: bool = False) -> tuple[list[Line2D], list[str]]:
    """Legend entries of the trajectory roles (planner-coloured roles shown in dark grey), and
    with ``landmarks`` those of the estimated markers."""
    handles, labels = [], []
    for role in ("true", "estimate", "initial", "start", "final", "optimum"):
        label, c, lw, ls = _TRAJECTORY_ROLES[role]
        handles.append(Line2D([], [], color=c or palette.FIGURE_ANY_PLANNER, lw=lw, ls=ls))
        labels.append(label)
    handles.append(Line2D([], [], color=palette.FIGURE_MARKER, marker="^", ls="none", ms=4))
    labels.append("known markers" if landmarks else "markers")
    if landmarks:
        handles.append(Line2D([], [], color=palette.FIGURE_TRUTH, **_LANDMARK_TRUE))
        labels.append("estimated marker: true position")
        handles.append(Line2D([], [], color=palette.FIGURE_ANY_PLANNER, **_LANDMARK_ESTIMATE))
        labels.append("its final estimate")
        handles.append(Line2D([], [], color=palette.FIGURE_ANY_PLANNER, marker="o", ms=7,
                              mfc="none", mew=_LANDMARK_ELLIPSE_LW, ls="none"))
        labels.append(f"its final {ELLIPSE_SIGMA:g}σ ellipse (filter)")
    return handles, labels


def fig1(traces: Sequence[RunTrace], markers: FloatArray, degree: int, width: float,
         title: str = "") -> Plot:
    """Fig. 1 of the paper: one trajectory panel per planner, the errors and λmin(P⁻¹) over t.

    Trajectory panels: the true trajectory (black), its estimate (grey), the initial guess
    (dotted grey), and in the planner's colour the path at the start of motion (thin), the final
    B-spline (thick) and the best local optimum at t0 (dashed, where computed); the known markers
    (triangles); the markers the run estimated (:func:`landmark_numbers`), at t_f: the true
    position (open black diamond), in the planner's colour the estimate (cross) and the 3σ
    ellipse of the filter's covariance. Time panels, all planners overlaid in their colours:
    e_x, e_y, e_θ = q̂ - q
    (angle wrapped) and λmin of the consistent P⁻¹ (the filter's own dotted, where it differs).
    Wide (>= :data:`NARROW` in): trajectories left, time panels right; narrow: stacked.

    Parameters
    ----------
    traces : one :class:`RunTrace` per planner, in display order
    markers : ndarray, shape (m, 2), every marker's nominal position [m] (those a run
        estimated are drawn from its time series instead)
    degree : B-spline degree of the path
    width : figure width [in]

    Returns
    -------
    Plot
        data columns ``panel`` (trajectory, error, lambda_min), ``series``, ``planner``,
        ``seed``, ``x``, ``y``: trajectory points (x, y [m]; an estimated marker i's series
        ``landmark_<i>_true``, ``landmark_<i>_estimate``, ``landmark_<i>_ellipse``); errors
        (t [s], error [m or rad], series e_x, e_y, e_theta); λmin (t [s], value; series
        consistent, filter).
    """
    data: list[pd.DataFrame] = []
    with _style():
        layout = _fig1_layout(width, max(len(traces), 1))
        planner_handles: list[Line2D] = []
        for i, trace in enumerate(traces):
            color = palette.planner_color(trace.planner)
            style = _style_of(i)
            _trajectory_panel(layout.trajectories[i], trace, markers, degree, data)
            planner_handles.append(Line2D([], [], color=color, ls=style, lw=1.2))
            _fig1_time_series(layout, trace, color, style, data)
        _fig1_time_axes(layout)
        if planner_handles:
            layout.lam.legend(planner_handles, [t.planner for t in traces], loc="best",
                              ncol=1 if len(traces) <= 3 else 2)
        handles, labels = _role_handles(any(landmark_numbers(t.timeseries) for t in traces))
        if layout.legend is not None:
            legend = layout.legend.legend(handles, labels, loc="center", borderaxespad=0.0)
            legend.set_in_layout(False)  # the slot's size, not the legend's, sets the layout
        else:
            _legend_below(layout.fig, handles, labels, 2 if layout.narrow else 4)
        if title:
            layout.fig.suptitle(title)
        fig = layout.fig
    frame = pd.concat(data, ignore_index=True) if data else _rows("", "", "", 0, [], [])
    return Plot(fig, frame)


class _Fig1Layout(NamedTuple):
    """Fig. 1's figure and axes: a trajectory panel per planner, three error panels and the
    lambda_min panel; ``legend`` the empty grid slot that takes the legend (narrow figures)."""

    fig: Figure
    trajectories: list[Axes]
    errors: Sequence[Axes]
    lam: Axes
    legend: Axes | None
    narrow: bool


def _fig1_layout(width: float, n: int) -> _Fig1Layout:
    """Wide (>= :data:`NARROW` in): the ``n`` trajectories left, the time panels right; narrow:
    the trajectories in a grid of two columns above the time panels."""
    legend_ax: Axes | None = None
    narrow = width < NARROW
    if narrow:
        cols = min(n, 2)
        rows = math.ceil(n / cols)
        spare = rows * cols > n  # an empty slot in the grid takes the legend
        traj_h, time_h = 1.75 * rows, 3.5
        fig = _new_figure(width, traj_h + time_h + (0.3 if spare else 0.9))
        top, bottom = _pair(fig, 2, 1, height_ratios=[traj_h, time_h])
        grid = np.atleast_2d(top.subplots(rows, cols, squeeze=False))
        traj_axes = list(grid.ravel())
        for extra in traj_axes[n:]:
            extra.set_axis_off()
        if spare:
            legend_ax = traj_axes[-1]
        time_axes = bottom.subplots(4, 1, sharex=True, height_ratios=[1, 1, 1, 1.5])
    else:
        height = max(1.95 * n, 5.0) + 0.6
        fig = _new_figure(width, height)
        left, right = _pair(fig, 1, 2, width_ratios=[1.0, 1.15])
        traj_axes = list(np.atleast_1d(left.subplots(n, 1, squeeze=False)[:, 0]))
        time_axes = right.subplots(4, 1, sharex=True, height_ratios=[1, 1, 1, 1.5])
    return _Fig1Layout(fig, traj_axes, time_axes[:3], time_axes[3], legend_ax, narrow)


def _fig1_time_series(layout: _Fig1Layout, trace: RunTrace, color: str, style: str,
                      data: list[pd.DataFrame]) -> None:
    """One planner's errors e_x, e_y, e_theta and lambda_min (consistent; the filter's own,
    dotted, where it differs) in the time panels, their rows appended to ``data``."""
    ts = trace.timeseries
    if ts is None or ts.empty:
        return
    t = ts["t"].to_numpy(float)
    errors = {"e_x": (ts["x_hat"] - ts["x"]).to_numpy(float),
              "e_y": (ts["y_hat"] - ts["y"]).to_numpy(float),
              "e_theta": wrap((ts["theta_hat"] - ts["theta"]).to_numpy(float))}
    for ax, (name, err) in zip(layout.errors, errors.items(), strict=True):
        ax.plot(t, err, color=color, ls=style, lw=0.8)
        data.append(_rows("error", name, trace.planner, trace.seed, t, err))
    lam = ts["info_lambda_min"].to_numpy(float)
    layout.lam.plot(t, lam, color=color, ls=style, lw=1.2)
    data.append(_rows("lambda_min", "consistent", trace.planner, trace.seed, t, lam))
    if "filter_info_lambda_min" in ts:
        filt = ts["filter_info_lambda_min"].to_numpy(float)
        if not np.allclose(filt, lam, rtol=SAME_CURVE_RTOL, atol=0.0, equal_nan=True):
            layout.lam.plot(t, filt, color=color, ls=":", lw=0.9)
            data.append(_rows("lambda_min", "filter", trace.planner, trace.seed, t, filt))


def _fig1_time_axes(layout: _Fig1Layout) -> None:
    """Labels, grids and titles of the error and lambda_min panels."""
    for ax, label in zip(layout.errors, (r"$\hat{x} - x$ [m]", r"$\hat{y} - y$ [m]",
                                         r"$\hat{\theta} - \theta$ [rad]"), strict=True):
        ax.set_ylabel(label)
        ax.grid(True)
        ax.axhline(0.0, color=palette.FIGURE_ZERO, lw=0.4)
    layout.errors[0].set_title("estimation error")
    lam_ax = layout.lam
    lam_ax.set_xlabel("t [s]")
    lam_ax.set_ylabel(r"$\lambda_{\min}(P^{-1})$")
    lam_ax.set_title(r"$\lambda_{\min}(P^{-1})$, consistent (dotted: the filter's own)")
    lam_ax.grid(True)


# ---------------------------------------------------------------------------------------------
# The estimated markers of one seed, zoomed


def landmark_figure(traces: Sequence[RunTrace], width: float, title: str = "") -> Plot:
    """The markers the runs of one seed estimated, at t_f: one panel per marker, zoomed on it.

    Each panel shows the marker's true position (open black diamond; the seed's, the same for
    every planner) and per planner, in its colour and line style, the final estimate (cross)
    and the 3σ ellipse of the filter's final covariance (:func:`final_landmarks`). Equal axes;
    panels wrap into rows (about 1.75 in each).

    Parameters
    ----------
    traces : one :class:`RunTrace` per planner of the seed, in display order
    width : figure width [in]

    Returns
    -------
    Plot
        data columns ``marker`` (1-based number), ``series`` (true, estimate, ellipse),
        ``planner``, ``seed``, ``x``, ``y`` [m] (the ellipse closed: its first point repeated).
    """
    finals = {t.planner: {i: (truth, est, cov) for i, truth, est, cov in
                          (final_landmarks(t.timeseries) if t.timeseries is not None else [])}
              for t in traces}
    numbers = sorted({i for per in finals.values() for i in per})
    data: list[pd.DataFrame] = []
    with _style():
        ncols = max(1, min(len(numbers), int(width // 1.75)))
        nrows = max(1, math.ceil(len(numbers) / ncols))
        side = min(width / ncols, 2.6)
        fig = _new_figure(width, side * nrows + 0.55)
        axes = list(np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False)).ravel())
        for extra in axes[len(numbers):]:
            extra.set_visible(False)
        handles: dict[str, Any] = {}
        for ax, i in zip(axes, numbers, strict=False):
            truth_drawn = False
            for k, trace in enumerate(traces):
                found = finals[trace.planner].get(i)
                if found is None:
                    continue
                truth, est, cov = found
                color = palette.planner_color(trace.planner)
                ring = ellipse_points(est, cov)
                line = ax.plot(ring[:, 0], ring[:, 1], color=color, ls=_style_of(k),
                               lw=_LANDMARK_ELLIPSE_LW + 0.2)[0]
                ax.plot(est[0], est[1], color=color, **_LANDMARK_ESTIMATE)
                handles.setdefault(trace.planner, line)
                if not truth_drawn:
                    ax.plot(truth[0], truth[1], color=palette.FIGURE_TRUTH,
                            **{**_LANDMARK_TRUE, "ms": 5.0}, zorder=3)
                    truth_drawn = True
                for series, xy in (("true", truth[None, :]), ("estimate", est[None, :]),
                                   ("ellipse", ring)):
                    frame = _rows("landmark", series, trace.planner, trace.seed, xy[:, 0],
                                  xy[:, 1]).drop(columns="panel")
                    data.append(frame.assign(marker=i))
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"marker {i}")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.grid(True)
        legend_handles = [*handles.values(),
                          Line2D([], [], color=palette.FIGURE_TRUTH, **{**_LANDMARK_TRUE,
                                                                          "ms": 5.0}),
                          Line2D([], [], color=palette.FIGURE_ANY_PLANNER, **_LANDMARK_ESTIMATE)]
        labels = [f"{p}: {ELLIPSE_SIGMA:g}σ ellipse" for p in handles] + [
            "true position", "final estimate"]
        _legend_below(fig, legend_handles, labels, min(len(labels), 6 if width >= NARROW else 3))
        if title:
            fig.suptitle(title)
    columns = ["marker", "series", "planner", "seed", "x", "y"]
    out = (pd.concat(data, ignore_index=True)[columns] if data else pd.DataFrame(columns=columns))
    return Plot(fig, out)


# ---------------------------------------------------------------------------------------------
# lambda_min(P^-1) over time: all planners of one seed; median and IQR over seeds


def lambda_seed_figure(traces: Sequence[RunTrace], width: float, title: str = "") -> Plot:
    """λmin of the consistent P⁻¹ over time, every planner of one seed on one axis.

    The filter's own λmin is dotted in the same colour where it differs (OG's filter ignores
    the actuation noise). Data columns: ``planner, seed, t [s], consistent, filter`` (filter
    NaN where the table lacks it).
    """
    data = []
    with _style():
        fig = _new_figure(width, 2.4 if width < NARROW else 2.9)
        ax = fig.subplots()
        for i, trace in enumerate(traces):
            ts = trace.timeseries
            if ts is None or ts.empty:
                continue
            color = palette.planner_color(trace.planner)
            t = ts["t"].to_numpy(float)
            lam = ts["info_lambda_min"].to_numpy(float)
            filt = (ts["filter_info_lambda_min"].to_numpy(float)
                    if "filter_info_lambda_min" in ts else np.full_like(t, np.nan))
            ax.plot(t, lam, color=color, ls=_style_of(i), lw=1.3, label=trace.planner)
            if not np.allclose(filt, lam, rtol=SAME_CURVE_RTOL, atol=0.0, equal_nan=True):
                ax.plot(t, filt, color=color, ls=":", lw=0.9,
                        label=f"{trace.planner}: filter's own")
            data.append(pd.DataFrame({"planner": trace.planner, "seed": trace.seed, "t": t,
                                      "consistent": lam, "filter": filt}))
        ax.set_xlabel("t [s]")
        ax.set_ylabel(r"$\lambda_{\min}(P^{-1})$")
        ax.grid(True)
        if ax.lines:
            ax.legend(loc="best", ncol=1 if len(ax.lines) <= 4 else 2)
        if title:
            ax.set_title(title)
    frame = (pd.concat(data, ignore_index=True) if data else
             pd.DataFrame(columns=["planner", "seed", "t", "consistent", "filter"]))
    return Plot(fig, frame)


def lambda_band(runs: Sequence[tuple[str, int, pd.DataFrame]],
                samples: int = TAU_SAMPLES) -> pd.DataFrame:
    """Median and quartiles of λmin(P⁻¹) over runs at each normalised time τ = t / t_f.

    Each run's ``info_lambda_min`` is linearly interpolated at ``τ · t_f`` (t_f: the run's last
    ``t``) on ``samples`` points of [0, 1], so τ = 1 is every run's final value.

    Parameters
    ----------
    runs : (planner, seed, timeseries with columns ``t``, ``info_lambda_min``) per run

    Returns
    -------
    DataFrame with columns ``planner, tau, n, median, q25, q75``: ``samples`` rows per planner
    (in order of first appearance), n = the runs with a finite value there.
    """
    tau = np.linspace(0.0, 1.0, samples)
    curves: dict[str, list[FloatArray]] = {}
    for planner, _, ts in runs:
        t = ts["t"].to_numpy(float)
        lam = ts["info_lambda_min"].to_numpy(float)
        ok = np.isfinite(t) & np.isfinite(lam)
        if ok.sum() < 2 or t[ok][-1] <= t[ok][0]:
            continue
        t, lam = t[ok], lam[ok]
        curves.setdefault(planner, []).append(np.interp(tau * t[-1], t, lam))
    frames = []
    for planner, rows in curves.items():
        stack = np.vstack(rows)  # (runs, samples)
        q25, med, q75 = np.nanquantile(stack, [0.25, 0.5, 0.75], axis=0)
        frames.append(pd.DataFrame({"planner": planner, "tau": tau,
                                    "n": np.isfinite(stack).sum(axis=0), "median": med,
                                    "q25": q25, "q75": q75}))
    return (pd.concat(frames, ignore_index=True) if frames else
            pd.DataFrame(columns=["planner", "tau", "n", "median", "q25", "q75"]))


def lambda_band_figure(band: pd.DataFrame, planners: Sequence[str], width: float,
                       title: str = "") -> Plot:
    """The :func:`lambda_band` table drawn: per planner the median (line) and the IQR (band)."""
    with _style():
        fig = _new_figure(width, 2.4 if width < NARROW else 2.9)
        ax = fig.subplots()
        for i, planner in enumerate(planners):
            rows = band[band["planner"] == planner]
            if rows.empty:
                continue
            color = palette.planner_color(planner)
            n = int(rows["n"].max())
            ax.fill_between(rows["tau"], rows["q25"], rows["q75"], color=color, alpha=0.18,
                            lw=0)
            ax.plot(rows["tau"], rows["median"], color=color, ls=_style_of(i), lw=1.3,
                    label=f"{planner} (n = {n})")
        ax.set_xlabel(r"normalised time $t\,/\,t_f$")
        ax.set_ylabel(r"$\lambda_{\min}(P^{-1})$")
        ax.set_xlim(0.0, 1.0)
        ax.grid(True)
        if ax.lines:
            ax.legend(loc="best")
        if title:
            ax.set_title(title)
    return Plot(fig, band.reset_index(drop=True))


# ---------------------------------------------------------------------------------------------
# Fig. 2: box plots with every run, paired by seed


def box_figure(frame: pd.DataFrame, planners: Sequence[str], metrics: Sequence[str],
               width: float, title: str = "") -> Plot:
    """Fig. 2 of the paper: per metric, a box per planner, every run a dot, seeds paired.

    ``frame`` holds the ok runs (columns ``planner``, ``seed`` and the metrics). Boxes show the
    quartiles and whiskers at 1.5 IQR (no fliers: the dots show every run). A thin grey line
    joins the runs of one seed of neighbouring planners (the same seed gives every planner the
    same initial path and noise: the paired design). Each seed has one horizontal offset for
    all planners, drawn from ``default_rng(SeedSequence(0))``.

    Returns
    -------
    Plot
        data columns ``metric, planner, seed, value`` (finite values only).
    """
    data = []
    with _style():
        fig = _new_figure(width, 2.6 if width < NARROW else 3.0)
        axes = np.atleast_1d(fig.subplots(1, len(metrics), squeeze=False)[0])
        seeds = sorted(int(s) for s in pd.unique(frame["seed"])) if "seed" in frame else []
        rng = np.random.default_rng(np.random.SeedSequence(0))
        offset = dict(zip(seeds, rng.uniform(-JITTER, JITTER, size=len(seeds)), strict=True))
        slot = width / max(len(metrics), 1) / max(len(planners), 1)
        for ax, metric in zip(axes, metrics, strict=True):
            values: dict[str, dict[int, float]] = {}
            for p in planners:
                rows = frame[frame["planner"] == p]
                v = pd.to_numeric(rows[metric], errors="coerce").to_numpy(float)
                s = rows["seed"].to_numpy(int)
                good = np.isfinite(v)
                values[p] = dict(zip(s[good].tolist(), v[good].tolist(), strict=True))
                data.append(pd.DataFrame({"metric": metric, "planner": p, "seed": s[good],
                                          "value": v[good]}))
            for i in range(len(planners) - 1):  # the pairing, beneath everything
                a, b = values[planners[i]], values[planners[i + 1]]
                for seed in sorted(a.keys() & b.keys()):
                    dx = offset[seed]
                    ax.plot([i + 1 + dx, i + 2 + dx], [a[seed], b[seed]],
                            color=palette.FIGURE_PAIRING, lw=0.4, alpha=0.6, zorder=1)
            groups = [np.array(list(values[p].values()), float) for p in planners]
            filled = [i for i, g in enumerate(groups) if g.size]
            if filled:
                boxes = ax.boxplot([groups[i] for i in filled],
                                   positions=[i + 1 for i in filled], widths=0.5,
                                   showfliers=False, patch_artist=True, zorder=2,
                                   medianprops={"color": palette.FIGURE_MEDIAN, "lw": 1.2},
                                   boxprops={"lw": 0.7}, whiskerprops={"lw": 0.7},
                                   capprops={"lw": 0.7})
                for patch, i in zip(boxes["boxes"], filled, strict=True):
                    patch.set_facecolor(palette.planner_color(planners[i]))
                    patch.set_alpha(0.3)
            for i, p in enumerate(planners):
                seeds_p = list(values[p].keys())
                xs = np.array([i + 1 + offset[s] for s in seeds_p])
                ax.plot(xs, list(values[p].values()), "o", ms=2.8, ls="none", zorder=3,
                        color=palette.planner_color(p), alpha=0.9, mec="white", mew=0.3)
            if slot >= 0.5:
                ax.set_xticks(range(1, len(planners) + 1),
                              [f"{p}\nn={g.size}" for p, g in zip(planners, groups, strict=True)])
            else:  # narrow slots: one slanted line per planner
                ax.set_xticks(range(1, len(planners) + 1),
                              [f"{p} ({g.size})" for p, g in zip(planners, groups, strict=True)],
                              rotation=40, ha="right", rotation_mode="anchor")
            ax.set_xlim(0.4, len(planners) + 0.6)
            if _wide(np.concatenate(groups) if groups else np.empty(0), LOG_Y_SPAN):
                ax.set_yscale("log")
            ax.set_title(_fit_title(METRIC_LABELS.get(metric, metric),
                                    width / max(len(metrics), 1)))
            ax.grid(True, axis="y")
        if title:
            fig.suptitle(title)
    frame_out = (pd.concat(data, ignore_index=True) if data else
                 pd.DataFrame(columns=["metric", "planner", "seed", "value"]))
    return Plot(fig, frame_out)


# ---------------------------------------------------------------------------------------------
# Trends over a parameter grid


def trend_table(frame: pd.DataFrame, planners: Sequence[str], metric: str, param: str,
                others: Sequence[str] = ()) -> pd.DataFrame:
    """Median of ``metric`` and its bootstrap CI per planner and grid point.

    ``frame`` holds the ok runs of every grid point (columns ``planner``, ``param``, ``metric``,
    ``others``). The interval is :func:`sensectl.report.stats.bootstrap_median_ci` (percentile,
    seeded: the same runs give the same interval).

    Returns
    -------
    DataFrame with columns ``*others, param, planner, n, median, ci_low, ci_high`` (one row per
    combination present; ``n`` finite values; CI NaN below the stats module's smallest group).
    """
    rows = []
    keys = [*others, param]
    for combo, sub in frame.groupby(keys, sort=True, dropna=True) if keys else []:
        combo = combo if isinstance(combo, tuple) else (combo,)
        for planner in planners:
            v: FloatArray = (finite(sub.loc[sub["planner"] == planner, metric])
                             if metric in sub else np.empty(0))
            if not len(v):
                continue
            low, high = bootstrap_median_ci(v)
            rows.append({**dict(zip(keys, combo, strict=True)), "planner": planner,
                         "n": len(v), "median": float(np.median(v)), "ci_low": low,
                         "ci_high": high})
    return pd.DataFrame(rows, columns=[*keys, "planner", "n", "median", "ci_low", "ci_high"])


def trend_figure(frame: pd.DataFrame, planners: Sequence[str], metric: str, param: str,
                 width: float, others: Sequence[str] = ()) -> Plot:
    """Median of ``metric`` against the swept ``param`` with its bootstrap CI, per planner.

    With further swept parameters ``others``, one panel per combination of their values
    (wrapped into rows at narrow widths). A numeric parameter spanning more than
    :data:`LOG_X_SPAN` gets a log axis; a non-numeric one is placed at 0, 1, ... in sorted
    order. The planners' markers are offset slightly so that their intervals do not overlap.

    Returns
    -------
    Plot
        data: :func:`trend_table`.
    """
    table = trend_table(frame, planners, metric, param, others)
    with _style():
        combos: list[tuple[Any, ...]] = (
            sorted({tuple(r) for r in frame[list(others)].itertuples(index=False)}, key=str)
            if others else [()]
        )
        ncols = max(1, min(len(combos), int(width // 2.3)))
        nrows = math.ceil(len(combos) / ncols)
        fig = _new_figure(width, (2.5 if width < NARROW else 2.9) * nrows + 0.4)
        axes = list(np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False)).ravel())
        for extra in axes[len(combos):]:
            extra.set_visible(False)
        numeric = pd.api.types.is_numeric_dtype(frame[param])
        levels = sorted(frame[param].dropna().unique(),
                        key=lambda v: float(v) if numeric else str(v))
        position = {v: (float(v) if numeric else float(k)) for k, v in enumerate(levels)}
        values = np.array(list(position.values()), dtype=float)
        log_x = bool(numeric and _wide(values, LOG_X_SPAN))
        handles: dict[str, Any] = {}
        for ax, combo in zip(axes, combos, strict=False):
            sub = table
            for name, value in zip(others, combo, strict=True):
                sub = sub[sub[name] == value]
            for i, planner in enumerate(planners):
                rows = sub[sub["planner"] == planner]
                if rows.empty:
                    continue
                shift = (i - (len(planners) - 1) / 2.0) * DODGE
                base = np.array([position[v] for v in rows[param]], dtype=float)
                if log_x:
                    step = np.log(values.max() / values.min()) / max(len(values) - 1, 1)
                    xs = base * np.exp(shift * step)
                else:
                    step = float(np.ptp(values)) / max(len(values) - 1, 1) or 1.0
                    xs = base + shift * step
                med = rows["median"].to_numpy(float)
                lo = rows["ci_low"].to_numpy(float)
                hi = rows["ci_high"].to_numpy(float)
                err = np.vstack([np.where(np.isfinite(lo), med - lo, 0.0),
                                 np.where(np.isfinite(hi), hi - med, 0.0)])
                color = palette.planner_color(planner)
                line = ax.errorbar(xs, med, yerr=err, color=color, ls=_style_of(i), lw=1.1,
                                   marker="o", ms=3.2, capsize=2.0, elinewidth=0.8)
                handles.setdefault(planner, line)
            if log_x:
                ax.set_xscale("log")
                ax.minorticks_off()
            ax.set_xticks(values, [f"{v:.4g}" if numeric else str(v) for v in levels])
            y = finite(frame[metric]) if metric in frame else np.empty(0)
            if _wide(y, LOG_Y_SPAN):
                ax.set_yscale("log")
            ax.set_xlabel(param)
            ax.set_ylabel(METRIC_LABELS.get(metric, metric))
            label = ", ".join(f"{n} = {v}" for n, v in zip(others, combo, strict=True))
            if label:
                ax.set_title(label)
            ax.grid(True)
        _legend_below(fig, list(handles.values()), list(handles), len(handles))
        fig.suptitle(f"median and its {CI_LEVEL:.0%} bootstrap interval over seeds (ok runs)"
                     if width >= NARROW else f"median, {CI_LEVEL:.0%} bootstrap interval")
    return Plot(fig, table)

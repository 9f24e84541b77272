"""The report's figures: Fig. 1 and Fig. 2 of the paper, and trends over a parameter grid.

Figures are built on :class:`matplotlib.figure.Figure` objects and written by the Agg canvas:
pyplot (and with it any display or global figure registry) is never touched. Every figure is
drawn under matplotlib's default style, whatever the user's matplotlibrc, and jitter comes from a
fixed seed, so the same inputs give the same PNG bytes.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib.style as mplstyle
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from sensectl.core.angles import wrap
from sensectl.core.bspline import basis_matrix, clamped_uniform_knots
from sensectl.report.stats import METRIC_LABELS, finite

FloatArray = NDArray[np.float64]

DPI = 110
#: Fig. 2 of the paper: CRE green, OG red, random blue; others cycle through the rest.
PLANNER_COLORS: dict[str, str] = {"cre": "tab:green", "og": "tab:red", "random": "tab:blue"}
_EXTRA_COLORS = ("tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
#: Colours of the error components x, y, theta (distinct from the planners' colours).
ERROR_COLORS = ("tab:purple", "tab:orange", "tab:brown")
#: Fig. 1 of the paper: CRE solid, OG dashed (dotted is kept for the filter's own P⁻¹).
PLANNER_STYLES = ("-", "--", "-.")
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


def planner_color(planner: str, index: int) -> str:
    """Colour of a planner: the paper's for cre/og/random, a fixed cycle otherwise."""
    return PLANNER_COLORS.get(planner, _EXTRA_COLORS[index % len(_EXTRA_COLORS)])


def save_png(fig: Figure, path: Path) -> None:
    """Write ``fig`` as PNG through the Agg canvas (no display, deterministic bytes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)


def _new_figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _wide(values: FloatArray, span: float) -> bool:
    """True when every value is positive and max / min exceeds ``span``."""
    v = values[np.isfinite(values)]
    return bool(v.size and np.all(v > 0) and v.max() / v.min() > span)


# ---------------------------------------------------------------------------------------------
# Fig. 1: trajectories, estimation errors, lambda_min(P^-1) over time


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


def _trajectory_panel(
    ax: Axes, trace: RunTrace, markers: FloatArray, degree: int, color: str
) -> None:
    spline_style = {"initial": ("0.6", 0.9, ":", "initial guess"),
                    "start": ("tab:blue", 0.9, "-", "path at start (pre-planned)"),
                    "final": ("tab:blue", 2.4, "-", "final B-spline"),
                    "fixed": ("tab:blue", 2.4, "-", "path (never replanned)")}
    if trace.plan is not None:
        splines = plan_splines(trace.plan)
        if list(splines) == ["initial"]:
            splines = {"fixed": splines["initial"]}
        for role, ctrl in splines.items():
            c, lw, ls, label = spline_style[role]
            curve = spline_curve(ctrl, degree)
            ax.plot(curve[:, 0], curve[:, 1], color=c, lw=lw, ls=ls, label=label)
    best = best_optimum(trace.optimum)
    if best is not None:
        curve = spline_curve(best, degree)
        ax.plot(curve[:, 0], curve[:, 1], color="tab:green", lw=1.2, ls="--",
                label="best local optimum at t0")
    ts = trace.timeseries
    if ts is not None and not ts.empty:
        ax.plot(ts["x"], ts["y"], color="black", lw=2.0, label="true trajectory")
        ax.plot(ts["x_hat"], ts["y_hat"], color="tab:red", lw=1.0, label="estimate")
        ax.plot(ts["x"].iloc[:1], ts["y"].iloc[:1], "o", color="black", ms=4)
    if markers.size:
        ax.plot(markers[:, 0], markers[:, 1], "^", color="0.2", ms=7, ls="none", label="markers")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{trace.planner} (seed {trace.seed})", color=color, fontsize=10)
    ax.grid(True, lw=0.3)


def fig1(
    traces: Sequence[RunTrace], markers: FloatArray, degree: int, title: str = ""
) -> Figure:
    """Fig. 1 of the paper, one trajectory panel per planner plus errors and λmin(P⁻¹).

    Left: per planner, the true trajectory (thick black), its estimate (red), the initial guess
    (dotted grey), the path at the start of motion (thin blue), the final B-spline (thick blue),
    the markers (triangles). Right, top: the estimation errors q̂ - q (angle wrapped) over time;
    bottom: λmin of the consistent P⁻¹ (solid) and of the filter's own P⁻¹ (dotted, where it
    differs) over time, all planners on one axis.

    Parameters
    ----------
    traces : one :class:`RunTrace` per planner, in display order
    markers : ndarray, shape (m, 2)
    degree : B-spline degree of the path
    """
    with mplstyle.context("default"):
        n = max(len(traces), 1)
        fig = _new_figure(11.0, max(3.2 * n, 6.0))
        subfigs = fig.subfigures(1, 2, squeeze=False, width_ratios=[1.0, 1.25])
        assert isinstance(subfigs, np.ndarray)
        left, right = subfigs[0]
        traj_axes = np.atleast_1d(left.subplots(n, 1, squeeze=False)[:, 0])
        err_ax, lam_ax = right.subplots(2, 1, sharex=True)
        for i, trace in enumerate(traces):
            color = planner_color(trace.planner, i)
            _trajectory_panel(traj_axes[i], trace, markers, degree, color)
            ts = trace.timeseries
            if ts is None or ts.empty:
                continue
            style = PLANNER_STYLES[i % len(PLANNER_STYLES)]
            t = ts["t"].to_numpy(float)
            errors = {"x": ts["x_hat"] - ts["x"], "y": ts["y_hat"] - ts["y"],
                      "θ": wrap((ts["theta_hat"] - ts["theta"]).to_numpy(float))}
            for comp, (name, err) in enumerate(errors.items()):
                err_ax.plot(t, np.asarray(err, float), color=ERROR_COLORS[comp], ls=style, lw=1.0,
                            label=f"e_{name} {trace.planner}")
            lam = ts["info_lambda_min"].to_numpy(float)
            lam_ax.plot(t, lam, color=color, ls=style, lw=1.4, label=f"{trace.planner}")
            if "filter_info_lambda_min" in ts:
                filt = ts["filter_info_lambda_min"].to_numpy(float)
                if not np.allclose(filt, lam, rtol=SAME_CURVE_RTOL, atol=0.0, equal_nan=True):
                    lam_ax.plot(t, filt, color=color, ls=":", lw=1.0,
                                label=f"{trace.planner} (filter's own P)")
        if traces:
            handles, labels = traj_axes[0].get_legend_handles_labels()
            traj_axes[0].legend(handles, labels, fontsize=7, loc="best")
        err_ax.set_ylabel("q̂ − q [m, rad]")
        err_ax.set_title("estimation error", fontsize=10)
        err_ax.grid(True, lw=0.3)
        if err_ax.lines:
            err_ax.legend(fontsize=7, ncol=max(1, len(traces)), loc="best")
        lam_ax.set_xlabel("t [s]")
        lam_ax.set_ylabel("λmin(P⁻¹)")
        lam_ax.set_title("smallest eigenvalue of the information matrix", fontsize=10)
        lam_ax.grid(True, lw=0.3)
        if lam_ax.lines:
            lam_ax.legend(fontsize=8, loc="best")
        if title:
            fig.suptitle(title, fontsize=11)
    return fig


# ---------------------------------------------------------------------------------------------
# Fig. 2: box plots with the individual runs


def box_figure(
    frame: pd.DataFrame, planners: Sequence[str], metrics: Sequence[str], title: str = ""
) -> Figure:
    """Fig. 2 of the paper: per metric, a box per planner and every run as a jittered dot.

    ``frame`` holds the ok runs (columns ``planner`` and the metrics). Boxes show the quartiles
    and whiskers at 1.5 IQR (fliers are not drawn: the dots show every run). The jitter is drawn
    from ``default_rng(SeedSequence(0))``.
    """
    with mplstyle.context("default"):
        fig = _new_figure(4.2 * len(metrics), 4.2)
        axes = np.atleast_1d(fig.subplots(1, len(metrics), squeeze=False)[0])
        rng = np.random.default_rng(np.random.SeedSequence(0))
        for ax, metric in zip(axes, metrics, strict=True):
            groups = [finite(frame.loc[frame["planner"] == p, metric]) for p in planners]
            filled = [i for i, g in enumerate(groups) if g.size]
            if filled:
                boxes = ax.boxplot([groups[i] for i in filled], positions=[i + 1 for i in filled],
                                   widths=0.5, showfliers=False, patch_artist=True,
                                   medianprops={"color": "black"})
                for patch, i in zip(boxes["boxes"], filled, strict=True):
                    patch.set_facecolor(planner_color(planners[i], i))
                    patch.set_alpha(0.35)
            for i, g in enumerate(groups):
                jitter = rng.uniform(-JITTER, JITTER, size=g.size)
                ax.plot(i + 1 + jitter, g, "o", ms=3.5, color=planner_color(planners[i], i),
                        alpha=0.85, ls="none")
            ax.set_xticks(range(1, len(planners) + 1),
                          [f"{p}\n(n={g.size})" for p, g in zip(planners, groups, strict=True)])
            ax.set_xlim(0.4, len(planners) + 0.6)
            if _wide(np.concatenate(groups) if groups else np.empty(0), LOG_Y_SPAN):
                ax.set_yscale("log")
            ax.set_title(METRIC_LABELS.get(metric, metric), fontsize=10)
            ax.grid(True, axis="y", lw=0.3)
        if title:
            fig.suptitle(title, fontsize=11)
    return fig


# ---------------------------------------------------------------------------------------------
# Trends over a parameter grid


def trend_figure(
    frame: pd.DataFrame, planners: Sequence[str], metric: str, param: str,
    others: Sequence[str] = (),
) -> Figure:
    """Median and IQR band of ``metric`` against the swept ``param``, one line per planner.

    ``frame`` holds the ok runs of every grid point (columns ``planner``, ``param``, ``metric``
    and ``others``). With further swept parameters ``others``, one panel per combination of their
    values. A numeric parameter spanning more than :data:`LOG_X_SPAN` gets a log axis; a
    non-numeric one is placed at 0, 1, ... in sorted order.
    """
    with mplstyle.context("default"):
        combos: list[tuple[object, ...]] = (
            sorted({tuple(r) for r in frame[list(others)].itertuples(index=False)}, key=str)
            if others else [()]
        )
        fig = _new_figure(5.6 * len(combos), 4.2)
        axes = np.atleast_1d(fig.subplots(1, len(combos), squeeze=False)[0])
        numeric = pd.api.types.is_numeric_dtype(frame[param])
        levels = sorted(frame[param].dropna().unique(),
                        key=lambda v: float(v) if numeric else str(v))
        position = {v: (float(v) if numeric else float(k)) for k, v in enumerate(levels)}
        for ax, combo in zip(axes, combos, strict=True):
            sub = frame
            for name, value in zip(others, combo, strict=True):
                sub = sub[sub[name] == value]
            for i, planner in enumerate(planners):
                rows = sub[sub["planner"] == planner]
                xs, med, q25, q75 = [], [], [], []
                for level in levels:
                    v = finite(rows.loc[rows[param] == level, metric])
                    if v.size:
                        xs.append(position[level])
                        lo, mid, hi = np.quantile(v, [0.25, 0.5, 0.75])
                        med.append(mid)
                        q25.append(lo)
                        q75.append(hi)
                if not xs:
                    continue
                color = planner_color(planner, i)
                ax.plot(xs, med, "o-", color=color, lw=1.6, ms=4, label=f"{planner} median")
                ax.fill_between(xs, q25, q75, color=color, alpha=0.2, lw=0)
            values = np.array(list(position.values()), dtype=float)
            if numeric and _wide(values, LOG_X_SPAN):
                ax.set_xscale("log")
                ax.minorticks_off()
            # ticks at the grid's own values
            ax.set_xticks(values, [f"{v:.4g}" if numeric else str(v) for v in levels])
            y = finite(sub[metric]) if metric in sub else np.empty(0)
            if _wide(y, LOG_Y_SPAN):
                ax.set_yscale("log")
            ax.set_xlabel(param)
            ax.set_ylabel(METRIC_LABELS.get(metric, metric))
            label = ", ".join(f"{n} = {v}" for n, v in zip(others, combo, strict=True))
            ax.set_title(label or f"{METRIC_LABELS.get(metric, metric)} vs {param}", fontsize=10)
            ax.grid(True, lw=0.3)
            if ax.lines:
                ax.legend(fontsize=8, loc="best")
        fig.suptitle("median and interquartile range over seeds (ok runs)", fontsize=10)
    return fig

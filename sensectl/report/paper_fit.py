"""The paper fit: which grid point of a Table I set-up comes closest to the paper's Table I.

For a folder whose scenario is the paper's Table I set-up swept over parameters the paper does
not state (``scenarios/paper-assumptions.toml``), :func:`paper_fit_table` gives per grid point
the medians (over the ok runs) of lambda_min and lambda_max of P^-1(t_f) for CRE and OG, the
CRE / OG ratio of lambda_min, the final distance of each planner to the nearest marker, and two
distances to the paper's Table I (:data:`sensectl.report.stats.PAPER_TABLE1`):

* ``lambda_log_rms``: the root mean square of ln(ours / paper) over the four eigenvalues
  (CRE's and OG's lambda_min and lambda_max): 0 is a perfect match, ln 2 = 0.69 a factor of two
  on average. The ranking uses it.
* ``endpoint_rms`` [m]: the root mean square over the two planners of the distance between our
  median final position and the paper's q(t_f), where the paper's paths end (near the markers,
  x ~ -2.5) rather than how informative they are.

:func:`paths_figure` draws the closest points' runs beside the paper's final positions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from numpy.typing import NDArray

from sensectl.report.stats import PAPER_TABLE1

FloatArray = NDArray[np.float64]

PLANNERS = ("cre", "og")
LAMBDAS = ("info_lambda_min", "info_lambda_max")
COLUMNS = (
    "point", "cre_lambda_min", "cre_lambda_max", "og_lambda_min", "og_lambda_max", "ratio",
    "cre_marker_distance", "og_marker_distance", "lambda_log_rms", "endpoint_rms", "n_ok",
)
#: How many of the closest points the report shows in full, with a figure.
CLOSEST = 3


def markers_at(base: FloatArray, values: Mapping[str, Any]) -> FloatArray:
    """The marker positions (m, 2) at a grid point: the scenario's, times the point's
    ``markers.position_scale`` when it is swept."""
    return np.asarray(base, dtype=float) * float(values.get("markers.position_scale", 1.0))


def _nearest(x: float, y: float, markers: FloatArray) -> float:
    if not markers.size:
        return math.nan
    return float(np.min(np.hypot(markers[:, 0] - x, markers[:, 1] - y)))


def paper_fit_table(
    ok: pd.DataFrame, params: Sequence[str], base_markers: FloatArray
) -> pd.DataFrame:
    """One row per grid point (columns :data:`COLUMNS`), closest to the paper first.

    ``ok`` holds the ok runs with a ``point`` column and the swept ``params``; a point that
    lacks CRE or OG runs has NaN in their columns and sorts last.
    """
    rows = []
    for point, runs in ok.groupby("point", sort=True):
        values = {p: runs[p].iloc[0] for p in params if p in runs}
        markers = markers_at(base_markers, values)
        row: dict[str, Any] = {"point": str(point), **values, "n_ok": int(len(runs))}
        logs, ends = [], []
        for planner in PLANNERS:
            sub = runs[runs["planner"] == planner]
            paper = PAPER_TABLE1[planner]
            for metric in LAMBDAS:
                med = float(np.median(sub[metric])) if len(sub) else math.nan
                row[f"{planner}_{metric.removeprefix('info_')}"] = med
                logs.append(math.log(med / paper[metric]) if med > 0 else math.nan)
            x = float(np.median(sub["x"])) if len(sub) else math.nan
            y = float(np.median(sub["y"])) if len(sub) else math.nan
            row[f"{planner}_marker_distance"] = (
                float(np.median([_nearest(a, b, markers) for a, b in zip(sub["x"], sub["y"],
                                                                          strict=True)]))
                if len(sub) else math.nan)
            ends.append(math.hypot(x - paper["x"], y - paper["y"]))
        row["ratio"] = row["cre_lambda_min"] / row["og_lambda_min"]
        row["lambda_log_rms"] = math.sqrt(float(np.mean(np.square(logs))))
        row["endpoint_rms"] = math.sqrt(float(np.mean(np.square(ends))))
        rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        return pd.DataFrame(columns=list(COLUMNS))
    order = [c for c in COLUMNS if c != "n_ok"]
    table = table[["point", *[p for p in params if p in table], *order[1:], "n_ok"]]
    return table.sort_values(["lambda_log_rms", "endpoint_rms"], na_position="last",
                             kind="stable").reset_index(drop=True)


def paths_figure(
    traces: Sequence[tuple[str, Mapping[str, Any], Mapping[str, pd.DataFrame]]],
    base_markers: FloatArray,
    colors: Mapping[str, str],
) -> Figure:
    """One panel per point: each planner's trajectory (the run of median lambda_min) and the
    paper's final positions (stars, the paper's Fig. 1 described: CRE ends near (-2.9, -4.7),
    OG near (-2.5, -2.9), both close to the markers).

    ``traces``: (point label, its swept values, planner -> time series).
    """
    fig = Figure(figsize=(4.0 * max(len(traces), 1), 4.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, max(len(traces), 1), squeeze=False)[0])
    for ax, (label, values, series) in zip(axes, traces, strict=False):
        markers = markers_at(base_markers, values)
        for planner, ts in series.items():
            color = colors.get(planner, "0.3")
            ax.plot(ts["x"], ts["y"], color=color, lw=1.6, label=f"{planner} (ours)")
            paper = PAPER_TABLE1.get(planner)
            if paper is not None:
                ax.plot(paper["x"], paper["y"], "*", color=color, ms=13, mec="black", mew=0.6,
                        label=f"{planner}: the paper's q(t_f)")
        ax.plot(markers[:, 0], markers[:, 1], "^", color="0.2", ms=7, ls="none", label="markers")
        ax.plot(-10.0, 0.0, "o", color="black", ms=4)
        ax.set_aspect("equal", adjustable="datalim")
        where = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in values.items())
        ax.set_title(f"{label}: {where}", fontsize=8)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=6, loc="best")
    return fig

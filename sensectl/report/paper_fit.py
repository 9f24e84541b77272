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
  x ~ -2.5) rather than how informative they are; ``endpoint_rank`` ranks the points by it
  (1: the closest end).

:func:`paths_figure` draws the closest points' runs beside the paper's final positions;
:func:`endpoint_study` asks, under the folder's base assumptions, how much information a path
that ends where the paper's do gives up against the best path (the multi-start NLP).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from sensectl.core import ekf
from sensectl.core.types import FloatArray
from sensectl.palette import planner_color
from sensectl.planners import PlanningProblem, make_planner
from sensectl.preplanning.nlp import PreplanningNLP, solve
from sensectl.preplanning.optimum import endpoint_optimum, seed_starts
from sensectl.report import figures
from sensectl.report.stats import PAPER_TABLE1
from sensectl.scenario import parse_scenario

PLANNERS = ("cre", "og")
LAMBDAS = ("info_lambda_min", "info_lambda_max")
COLUMNS = (
    "point", "cre_lambda_min", "cre_lambda_max", "og_lambda_min", "og_lambda_max", "ratio",
    "cre_marker_distance", "og_marker_distance", "lambda_log_rms", "endpoint_rms",
    "endpoint_rank", "n_ok",
)
#: How many of the closest points the report shows in full, with a figure.
CLOSEST = 3
#: Swept parameters that make a grid an assumption study (what the paper leaves unstated): the
#: robot's geometry, the marker layout, the simulation's noise reading and step, the energy
#: budget and its units, the planner's gains and mu. A grid over only the noise scales (Fig. 2)
#: or over planner switches (the ablation) gets no paper-fit section.
UNSTATED = ("robot.", "markers.position", "markers.noise_growth", "simulation.", "path.",
            "planner.gain_", "planner.schatten_mu")


def is_assumption_study(params: Sequence[str]) -> bool:
    """Whether a grid over ``params`` sweeps at least one of the paper's unstated assumptions."""
    return any(p.startswith(UNSTATED) for p in params)
#: Starts of the endpoint study's NLPs (the offline optimum's: straight, seed path, random).
ENDPOINT_STARTS = 6


def markers_at(base: FloatArray, values: Mapping[str, Any]) -> FloatArray:
    """The marker positions (m, 2) at a grid point: the scenario's, times the point's
    ``markers.position_scale`` when it is swept."""
    scale = float(values.get("markers.position_scale", 1.0))
    return np.asarray(np.asarray(base, dtype=np.float64) * scale, dtype=np.float64)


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
    table["endpoint_rank"] = table["endpoint_rms"].rank(method="min", na_option="bottom")
    order = [c for c in COLUMNS if c != "n_ok"]
    table = table[["point", *[p for p in params if p in table], *order[1:], "n_ok"]]
    return table.sort_values(["lambda_log_rms", "endpoint_rms"], na_position="last",
                             kind="stable").reset_index(drop=True)


def paths_figure(
    traces: Sequence[tuple[str, Mapping[str, Any], Mapping[str, pd.DataFrame]]],
    base_markers: FloatArray,
    width: float,
) -> figures.Plot:
    """One panel per point: each planner's trajectory (its run of median lambda_min) and the
    paper's final positions (stars: the paper's Fig. 1 described, CRE ends near (-2.9, -4.7),
    OG near (-2.5, -2.9), both close to the markers).

    ``traces``: (point label, its swept values, planner -> time series).
    """
    rows = []
    with figures.style():
        n = max(len(traces), 1)
        cols = n if width >= figures.NARROW else 1
        fig = figures.new_figure(width, (2.6 + 0.15 * len(traces[0][1]) if traces else 2.6)
                                 * math.ceil(n / cols) + 0.4)
        axes = np.atleast_1d(fig.subplots(math.ceil(n / cols), cols, squeeze=False).ravel())
        for ax, (label, values, series) in zip(axes, traces, strict=False):
            markers = markers_at(base_markers, values)
            for planner, ts in series.items():
                color = planner_color(planner)
                ax.plot(ts["x"], ts["y"], color=color, lw=1.2, label=f"{planner}")
                rows.append(pd.DataFrame({"point": label, "planner": planner,
                                          "x": ts["x"].to_numpy(float),
                                          "y": ts["y"].to_numpy(float)}))
                paper = PAPER_TABLE1.get(planner)
                if paper is not None:
                    ax.plot(paper["x"], paper["y"], "*", color=color, ms=9, mec="black",
                            mew=0.5, label=f"{planner}: paper's q(t_f)")
            ax.plot(markers[:, 0], markers[:, 1], "^", color="0.3", ms=5, ls="none",
                    label="markers")
            ax.set_aspect("equal", adjustable="datalim")
            where = "\n".join(f"{k.split('.')[-1]} = {v}" for k, v in values.items())
            ax.set_title(f"{label}\n{where}", fontsize="small")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.grid(True)
        for ax in axes[len(traces):]:
            ax.set_visible(False)
        if traces:
            legend: dict[str, Any] = {}
            for ax in axes[:len(traces)]:
                for handle, name in zip(*ax.get_legend_handles_labels(), strict=True):
                    legend.setdefault(name, handle)
            labels = sorted(legend, key=lambda name: (name == "markers", name))
            handles = [legend[name] for name in labels]
            fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 5))
    data = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(
        columns=["point", "planner", "x", "y"])
    return figures.Plot(fig, data)


def endpoint_study(scenario: Mapping[str, Any], starts: int = ENDPOINT_STARTS) -> pd.DataFrame:
    """Under the folder's base assumptions (its scenario without the grid): for CRE and OG the
    best J at t0 (the pre-planning NLP's best local optimum from seed 0's ``starts`` offline
    optimum starts) and the best J of a path that ends where the paper's CRE or OG path ends
    (:func:`sensectl.preplanning.optimum.endpoint_optimum`, from the same starts), with their
    ratio. One row per (planner, paper endpoint).

    The starts are seed 0's as a run draws them (``optimum.seed_starts``); a random path the
    budget cannot pay for is skipped, the column ``note`` says why ("" when every start was
    drawn) and ``starts`` how many there were, so the study still has a row per pair.
    """
    base = dict(scenario)
    base["sweep"] = {}
    config = parse_scenario(base, source="manifest").to_config()
    problem = PlanningProblem.from_config(config)
    q_hat = np.asarray(config.initial.estimate, dtype=float)
    info = ekf.information(np.diag(np.asarray(config.initial.covariance, dtype=float)))
    drawn = seed_starts(config, problem, 0, starts)
    cfg = config.planner
    rows = []
    for planner in PLANNERS:
        plan = make_planner(planner)
        nlp = PreplanningNLP.of(problem, plan, q_hat, info)
        free = [r.value for r in (solve(nlp, p, cfg.nlp_max_iterations, cfg.nlp_tolerance)
                                  for p in drawn.paths) if r.success]
        best = max(free) if free else math.nan
        for target_of, paper in PAPER_TABLE1.items():
            target = np.array([paper["x"], paper["y"]])
            value, _ = endpoint_optimum(problem, plan, q_hat, info, target, drawn.paths)
            rows.append({"planner": planner, "ends_at": f"the paper's {target_of} q(t_f)",
                         "target_x": target[0], "target_y": target[1], "best_J": best,
                         "best_J_ending_there": value, "ratio": value / best,
                         "starts": len(drawn.paths), "note": drawn.skipped})
    return pd.DataFrame(rows)

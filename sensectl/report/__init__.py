"""The report of a results folder: the paper's Table I and figures, with honest statistics.

``build_report(DIR)`` reads ``DIR`` through :func:`sensectl.results.load` and writes::

    DIR/report/report.md      Markdown, figures linked as figures/*.png
    DIR/report/report.html    self-contained (inline CSS, figures as base64 PNG)
    DIR/report/report.json    every number of the report (what ``--format json`` prints)
    DIR/report/stats.csv      one row per (metric, planner a, planner b[, grid point])
    DIR/report/figures/*.png

The whole folder is built in a temporary folder next to it and then swapped in, so a reader
never sees a half-written report. Only runs with status ``ok`` enter the statistics; the others
are listed with their reason. With a ``[sweep]`` grid every grid point gets its own section and
each headline metric a trend figure over the swept parameter(s).
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sensectl import results
from sensectl.report import figures, render, stats
from sensectl.runresult import SUMMARY_COLUMNS

__all__ = ["ReportError", "ReportOutput", "build_report", "FORMATS"]

FORMATS = ("md", "html", "json")
FIGURES_DIR = "figures"
STATS_CSV = "stats.csv"
#: Relative tolerance of "this scenario is the paper's Table I set-up".
TABLE1_RTOL = 1e-9
#: The paper's Table I set-up (Sec. V): q(t0), q_hat(t0), diag P0, R, V, N, alpha, the energy
#: budget; the optimisers also start from the straight guess (Fig. 1), not a random path (Fig. 2).
TABLE1_SETUP: dict[str, tuple[float, ...]] = {
    "initial.state": (-10.0, 0.0, 0.0),
    "initial.estimate": (-10.4, -0.5, -0.3),
    "initial.covariance": (0.16, 0.16, 0.16),
    "R": (0.9, 0.9),
    "V": (0.9, 0.9),
    "path.control_points": (6,),
    "path.degree": (3,),
    "path.energy": (15.46,),
}
TABLE1_INITIAL_GUESS = "straight"
_REQUIRED = ("planner", "seed", "status")
#: Status columns of the run-count table, in this order (others follow, sorted).
_STATUSES = ("ok", "timeout", "diverged", "failed")


class ReportError(Exception):
    """The folder cannot be reported on (a one-line message says why)."""


@dataclass(frozen=True)
class ReportOutput:
    """What :func:`build_report` wrote: the file asked for, and the report's numbers."""

    path: Path
    data: dict[str, Any]


# ---------------------------------------------------------------------------------------------
# The scenario, as the manifest records it


def _get(tree: Mapping[str, Any], dotted: str) -> Any:
    node: Any = tree
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _with_values(scenario: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``scenario`` with the dotted ``values`` of one grid point set."""
    out: dict[str, Any] = copy.deepcopy(dict(scenario))
    for dotted, value in values.items():
        node = out
        *parents, leaf = dotted.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                break
        else:
            node[leaf] = value
    return out


def _numbers(value: Any, scale: Any) -> tuple[float, ...] | None:
    """``scale * value`` as a tuple of floats (a scalar, a list, or the diagonal of a diagonal
    matrix); None when ``value`` is not numeric (or a matrix is not diagonal)."""
    try:
        arr = np.asarray(value, dtype=float)
        factor = 1.0 if scale is None else float(scale)
    except (TypeError, ValueError):
        return None
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1]:
        if np.count_nonzero(arr - np.diag(np.diag(arr))):
            return None
        arr = np.diag(arr)
    return tuple(float(v) for v in factor * np.atleast_1d(arr))


def is_table1_like(scenario: Mapping[str, Any]) -> bool:
    """True when a resolved scenario has the paper's Table I set-up (see :data:`TABLE1_SETUP`)."""
    found = {
        "initial.state": _numbers(_get(scenario, "initial.state"), None),
        "initial.estimate": _numbers(_get(scenario, "initial.estimate"), None),
        "initial.covariance": _numbers(_get(scenario, "initial.covariance"), None),
        "R": _numbers(_get(scenario, "markers.noise"), _get(scenario, "markers.scale")),
        "V": _numbers(_get(scenario, "actuation.noise"), _get(scenario, "actuation.scale")),
        "path.control_points": _numbers(_get(scenario, "path.control_points"), None),
        "path.degree": _numbers(_get(scenario, "path.degree"), None),
        "path.energy": _numbers(_get(scenario, "path.energy"), None),
    }
    if (_get(scenario, "path.initial") or TABLE1_INITIAL_GUESS) != TABLE1_INITIAL_GUESS:
        return False
    for key, want in TABLE1_SETUP.items():
        got = found[key]
        if got is None or len(got) != len(want):
            return False
        if not np.allclose(got, want, rtol=TABLE1_RTOL, atol=0.0):
            return False
    return True


def _planner_order(summary: pd.DataFrame, scenario: Mapping[str, Any]) -> tuple[str, ...]:
    present = [str(p) for p in pd.unique(summary["planner"])]
    declared = [str(p) for p in (scenario.get("planners") or []) if str(p) in present]
    return tuple(declared + sorted(p for p in present if p not in declared))


def _grid_params(summary: pd.DataFrame, scenario: Mapping[str, Any]) -> tuple[str, ...]:
    if "point" not in summary:
        return ()
    sweep = scenario.get("sweep") or {}
    declared = [k for k in sweep if k in summary.columns]
    if declared:
        return tuple(declared)
    return tuple(str(c) for c in summary.columns if "." in str(c) and c not in SUMMARY_COLUMNS)


# ---------------------------------------------------------------------------------------------
# Analysis


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _table1(ok: pd.DataFrame, planners: tuple[str, ...]) -> pd.DataFrame:
    """Per planner the run with the median λmin(P⁻¹(t_f)) (the run itself when there is one)."""
    cols = ["x", "y", "theta", "x_hat", "y_hat", "theta_hat", "err_x", "err_y", "err_theta",
            "info_lambda_min", "info_lambda_max", "filter_info_lambda_min",
            "filter_info_lambda_max"]
    rows = []
    for planner in planners:
        runs = ok[ok["planner"] == planner].sort_values("seed", kind="stable")
        label = stats.median_row(runs, "info_lambda_min") if len(runs) else None
        if label is None:
            continue
        run = runs.loc[label]
        selection = (f"seed {int(run['seed'])}, its only ok run" if len(runs) == 1 else
                     f"seed {int(run['seed'])}, the median λmin(P⁻¹) of {len(runs)} ok runs")
        row = {"planner": planner, "seed": int(run["seed"]), "selection": selection}
        row.update({c: _scalar(run[c]) if c in run else math.nan for c in cols})
        rows.append(row)
    return pd.DataFrame(rows, columns=["planner", "seed", "selection", *cols])


def _section(point: str | None, values: dict[str, Any], runs: pd.DataFrame,
             planners: tuple[str, ...], table1_like: bool) -> render.Section:
    """Tables and comparisons of one grid point (Holm columns still NaN)."""
    ok = runs[runs["status"] == "ok"]
    return render.Section(
        point=point, values=values, table1=_table1(ok, planners), table1_like=table1_like,
        describe=stats.describe(ok, planners), nees=stats.nees_table(ok, planners),
        comparisons=stats.compare(ok, planners), preplanning=stats.preplanning_table(ok, planners),
    )


def _read(path: Path) -> pd.DataFrame | None:
    try:
        return pd.read_parquet(path)
    except (OSError, ValueError):
        return None


def _section_figures(res: results.Results, point: str | None, runs: pd.DataFrame,
                     planners: tuple[str, ...], scenario: Mapping[str, Any], seed: int,
                     work: Path) -> tuple[render.FigureRef, ...]:
    """Fig. 1 (one seed, every planner) and the two Fig. 2 box plots of one grid point."""
    suffix = "" if point is None else f"_{point}"
    where = "" if point is None else f" at {point}"
    seeds = sorted(int(k) for k in pd.unique(runs["seed"]))
    chosen = seed if seed in seeds else seeds[0]
    traces = []
    for planner in planners:
        if ((runs["planner"] == planner) & (runs["seed"] == chosen)).any():
            base = res.run_path(planner, chosen, point)
            optimum = base / results.OPTIMUM
            traces.append(figures.RunTrace(planner, chosen, _read(base / results.TIMESERIES),
                                           _read(base / results.PLAN),
                                           _read(optimum) if optimum.exists() else None))
    markers = np.asarray(_get(scenario, "markers.positions") or [], float).reshape(-1, 2)
    degree = int(_get(scenario, "path.degree") or 3)
    name = f"{FIGURES_DIR}/fig1{suffix}.png"
    figures.save_png(figures.fig1(traces, markers, degree, f"seed {chosen}{where}"), work / name)
    refs = [render.FigureRef(
        name, f"Fig. 1{where}, seed {chosen}: trajectories per planner (true: thick black, "
              "estimate: red, initial guess: dotted, path at the start of motion: thin blue, "
              "final B-spline: thick blue, the best local optimum at t0 where it was computed: "
              "dashed green, markers: triangles); estimation errors; λmin(P⁻¹) "
              "over time (consistent: one line style per planner; the filter's own: dotted).")]
    ok = runs[runs["status"] == "ok"]
    for tag, metrics, what in (("fig2", ("cov_lambda_max", "cov_trace"), "consistent"),
                               ("fig2_actual", ("actual_cov_lambda_max", "actual_cov_trace"),
                                "actual")):
        name = f"{FIGURES_DIR}/{tag}{suffix}.png"
        figures.save_png(figures.box_figure(ok, planners, metrics), work / name)
        refs.append(render.FigureRef(
            name, f"Fig. 2{where}: λmax(P(t_f)) and tr P(t_f) of the {what} covariance by "
                  "planner over the ok runs (boxes: quartiles, whiskers 1.5 IQR; dots: runs)."))
    return tuple(refs)


def _trend_figures(ok: pd.DataFrame, planners: tuple[str, ...], params: tuple[str, ...],
                   work: Path) -> tuple[render.FigureRef, ...]:
    """Per headline metric and swept parameter: median and IQR band against the parameter."""
    refs = []
    axes = params or ("point",)
    for metric in stats.HEADLINE_METRICS:
        for param in axes:
            others = tuple(p for p in axes if p != param)
            tag = "" if len(axes) == 1 else "_" + param.replace(".", "-")
            name = f"{FIGURES_DIR}/trend_{metric}{tag}.png"
            figures.save_png(figures.trend_figure(ok, planners, metric, param, others),
                             work / name)
            refs.append(render.FigureRef(
                name, f"{stats.METRIC_LABELS[metric]} against {param}: median (line) and "
                      "interquartile range (band) over the ok runs, one line per planner."))
    return tuple(refs)


def _load(root: Path) -> results.Results:
    if not root.is_dir():
        raise ReportError(f"not a results folder: {root}")
    try:
        res = results.load(root)
    except (OSError, ValueError) as exc:
        raise ReportError(f"cannot read results in {root}: {exc}") from exc
    if res.summary.empty:
        raise ReportError(f"no results in {root}")
    missing = [c for c in _REQUIRED if c not in res.summary.columns]
    if missing:
        raise ReportError(f"summary in {root} lacks columns {', '.join(missing)}")
    return res


def _counts(summary: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Runs per (point,) planner and status, one column per status."""
    table = pd.crosstab([summary[k] for k in [*keys, "planner"]], summary["status"])
    present = [s for s in _STATUSES if s in table.columns]
    table = table[present + sorted(c for c in table.columns if c not in _STATUSES)]
    table.columns.name = None
    return table.reset_index()


def analyse(res: results.Results, work: Path, seed: int = 0) -> render.ReportData:
    """Statistics and figures of a loaded results folder; figures are written below ``work``."""
    summary = res.summary.copy()
    summary["planner"] = summary["planner"].astype(str)
    summary["status"] = summary["status"].astype(str)
    summary["seed"] = pd.to_numeric(summary["seed"]).astype(int)
    scenario: Mapping[str, Any] = res.manifest.get("scenario") or {}
    planners = _planner_order(summary, scenario)
    params = _grid_params(summary, scenario)
    grid = "point" in summary
    keys = ["point"] if grid else []
    if grid:
        summary["point"] = summary["point"].astype(str)
    summary = summary.sort_values([*keys, "planner", "seed"], kind="stable")

    bad = summary[summary["status"] != "ok"]
    reason = bad["reason"] if "reason" in bad else pd.Series("", index=bad.index)
    not_ok = bad[[*keys, "planner", "seed", "status"]].assign(
        reason=reason.astype(object).where(reason.notna(), "")).reset_index(drop=True)

    groups = summary.groupby("point", sort=True) if grid else [(None, summary)]
    runs_at: dict[str | None, pd.DataFrame] = {}
    sections = []
    for point, runs in groups:
        key = None if point is None else str(point)
        values = {p: _scalar(runs[p].iloc[0]) for p in params}
        runs_at[key] = runs
        like = is_table1_like(_with_values(scenario, values))
        sections.append(_section(key, values, runs, planners, like))

    # Holm over the whole family of each test kind: every row of every grid point at once.
    table = stats.apply_holm(pd.concat(
        [s.comparisons.assign(point=s.point, **s.values) for s in sections], ignore_index=True))
    table = table[[*keys, *params, *stats.STATS_COLUMNS]]
    final = []
    for s in sections:
        rows = table["point"] == s.point if grid else np.ones(len(table), bool)
        final.append(replace(
            s, comparisons=table.loc[rows, list(stats.STATS_COLUMNS)].reset_index(drop=True),
            figures=_section_figures(res, s.point, runs_at[s.point], planners, scenario, seed,
                                     work)))
    trends: tuple[render.FigureRef, ...] = ()
    if grid:
        trends = _trend_figures(summary[summary["status"] == "ok"], planners, params, work)
    name = str(scenario.get("name") or res.root.name)
    return render.ReportData(root=res.root, name=name, manifest=dict(res.manifest),
                             planners=planners, grid_params=params,
                             counts=_counts(summary, keys), not_ok=not_ok,
                             sections=tuple(final), stats=table, trends=trends)


# ---------------------------------------------------------------------------------------------
# Files


def _swap_in(built: Path, target: Path) -> None:
    """Replace the folder ``target`` by ``built`` (two renames; the old one is then deleted)."""
    old: Path | None = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=".report-old-", dir=target.parent))
        os.replace(target, old / target.name)
    try:
        os.replace(built, target)
    except BaseException:
        if old is not None:
            os.replace(old / target.name, target)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def build_report(results_dir: Path, fmt: str = "md", *, seed: int = 0) -> ReportOutput:
    """Write the report of ``results_dir`` (all files, every format) and return one of them.

    Parameters
    ----------
    results_dir : a folder written by ``sensectl run`` or ``sensectl sweep``
    fmt : "md", "html" or "json": which file ``ReportOutput.path`` names
    seed : the seed index drawn in Fig. 1 (the smallest one present if it is missing)

    Returns
    -------
    ReportOutput
        ``path``: ``report/report.md``, ``report.html`` or ``report.json``; ``data``: every
        number of the report, JSON-able (NaN as None).

    Raises
    ------
    ReportError
        When the folder holds no results (or cannot be read).
    """
    if fmt not in FORMATS:
        raise ReportError(f"unknown format {fmt!r}: choose one of {', '.join(FORMATS)}")
    root = Path(results_dir)
    res = _load(root)
    target = root / results.REPORT
    try:
        work = Path(tempfile.mkdtemp(prefix=".report-", dir=root))
    except OSError as exc:
        raise ReportError(f"cannot write a report into {root}: {exc}") from exc
    try:
        os.chmod(work, root.stat().st_mode & 0o777)  # mkdtemp's 0700 would stick after the swap
        report = analyse(res, work, seed)
        report.stats.to_csv(work / STATS_CSV, index=False)
        blocks = render.document(report)
        (work / "report.md").write_text(render.to_markdown(blocks), encoding="utf-8")
        title = f"sensectl report: {report.name}"
        (work / "report.html").write_text(render.to_html(blocks, title, work), encoding="utf-8")
        files = {"md": target / "report.md", "html": target / "report.html",
                 "json": target / "report.json", "stats": target / STATS_CSV}
        data = render.to_json(report, files)
        (work / "report.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n",
                                          encoding="utf-8")
        _swap_in(work, target)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return ReportOutput(path=files[fmt], data=data)

"""The report of a results folder: the paper's Table I and figures, with honest statistics.

``build_report(DIR)`` reads ``DIR`` through :func:`sensectl.results.load` and writes::

    DIR/report/report.md      Markdown, figures linked (figures/NAME.png, or .svg)
    DIR/report/report.html    self-contained (inline CSS, figures embedded as base64)
    DIR/report/report.json    every number of the report (what ``--format json`` prints)
    DIR/report/stats.csv      one row per (metric, planner a, planner b[, grid point])
    DIR/report/figures/NAME.{png,pdf,svg}   each figure in each format asked, at the first width
    DIR/report/figures/NAME.csv             the numbers the figure draws
    DIR/report/figures/WIDTH/NAME.*         the same figures at each further width
    DIR/report/tables/NAME.tex              booktabs + siunitx tables; tables.tex inputs them all

Figures per grid point (suffix ``_<point>`` on a grid): ``fig1`` (one seed, every planner),
``lambda_min_seed`` (λmin(P⁻¹)(t) of that seed, planners overlaid), ``lambda_min_band`` (median
and IQR over the seeds; with two ok runs of a planner or more), ``fig2`` and ``fig2_actual``
(box plots, runs paired by seed); when markers are estimated also ``landmarks_seed`` (the
estimated markers of Fig. 1's seed, zoomed) and ``fig2_map`` (box plots of the map block); on a
grid also ``trend_<metric>[_<param>]`` (medians with bootstrap intervals). Tables: ``table1``,
``medians``, ``augmented`` (the pose block, the map block and the NEES over all n states, when
markers are estimated), ``preplanning`` (when recorded), ``nees``, ``comparisons`` (suffix
``_<point>``), and on a grid ``grid_<metric>``.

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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sensectl import numeric_env, results, safepath
from sensectl.report import ablation, figures, latex, paper_fit, render, stats
from sensectl.report.blocks import Block
from sensectl.runresult import NUMERIC_ENV, NUMERIC_ENVIRONMENT, SUMMARY_COLUMNS

__all__ = ["FORMATS", "FigureOptions", "ReportError", "ReportOutput", "build_report"]

FORMATS = ("md", "html", "json")
FIGURES_DIR = "figures"
TABLES_DIR = "tables"
#: The LaTeX document that inputs every table (``pdflatex tables.tex`` in ``tables/``).
TABLES_PREVIEW = "tables.tex"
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
    """The folder cannot be reported on, or an option is wrong (a one-line message says why)."""


@dataclass(frozen=True)
class FigureOptions:
    """Which figure files to write: formats (of ``figures.FIGURE_FORMATS``) and widths.

    The report shows (Markdown links, HTML embeds) the PNG, or the SVG when only vector
    formats are asked; when neither PNG nor SVG is asked the PNG is written all the same.
    """

    formats: tuple[str, ...] = ("png",)
    widths: tuple[figures.Width, ...] = field(
        default=(figures.Width("page", figures.NAMED_WIDTHS["page"]),))

    @classmethod
    def parse(cls, formats: str | Sequence[str] = "png", widths: str = "page") -> FigureOptions:
        """From the command line's text (``"png,pdf,svg"``, ``"column,page"``, ``"4.5"``).

        Raises
        ------
        ReportError
            On an unknown format or a bad width.
        """
        try:
            fmts = figures.parse_formats(formats if isinstance(formats, str)
                                         else ",".join(formats))
            return cls(fmts, figures.parse_widths(widths))
        except ValueError as exc:
            raise ReportError(str(exc)) from None

    @property
    def shown(self) -> str:
        """The format the Markdown and HTML reports show."""
        return "svg" if "svg" in self.formats and "png" not in self.formats else "png"

    @property
    def written(self) -> tuple[str, ...]:
        """Every format written (those asked, and the shown one), in a fixed order."""
        wanted = {*self.formats, self.shown}
        return tuple(f for f in figures.FIGURE_FORMATS if f in wanted)


@dataclass(frozen=True)
class ReportOutput:
    """What :func:`build_report` wrote: the file asked for, the report's numbers, and notes for
    the user about the folder (damaged runs left out, a summary table rebuilt)."""

    path: Path
    data: dict[str, Any]
    notes: tuple[str, ...] = ()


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
    """``scale * value`` as a tuple of floats (a scalar, a list, the diagonal of a diagonal
    matrix, or the entries of any other array, row by row: per-marker noise rows); None when
    ``value`` is not numeric (or a square matrix is not diagonal)."""
    try:
        arr = np.asarray(value, dtype=float)
        factor = 1.0 if scale is None else float(scale)
    except (TypeError, ValueError):
        return None
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1]:
        if np.count_nonzero(arr - np.diag(np.diag(arr))):
            return None
        arr = np.diag(arr)
    return tuple(float(v) for v in factor * np.ravel(arr))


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
        describe=stats.describe(ok, planners, stats.described_metrics(ok)),
        nees=stats.nees_table(ok, planners),
        comparisons=stats.compare(ok, planners, stats.compared_metrics(ok)),
        preplanning=stats.preplanning_table(ok, planners),
        augmented=stats.augmented_table(ok, planners),
    )


def _read(path: Path, columns: Sequence[str] | None = None) -> pd.DataFrame | None:
    try:
        return pd.read_parquet(path, columns=None if columns is None else list(columns))
    except (OSError, ValueError):
        return None


def _write_figure(work: Path, stem: str, build: Callable[[float], figures.Plot], caption: str,
                  options: FigureOptions) -> render.FigureRef:
    """Build the figure at each width and write it in each format, its data as CSV once.

    Files: ``figures/<stem>.<fmt>`` at the first width, ``figures/<width>/<stem>.<fmt>`` at the
    others, ``figures/<stem>.csv``.
    """
    files: list[str] = []
    data: pd.DataFrame | None = None
    for k, width in enumerate(options.widths):
        plot = build(width.inches)
        folder = FIGURES_DIR if k == 0 else f"{FIGURES_DIR}/{width.label}"
        rels = [f"{folder}/{stem}.{fmt}" for fmt in options.written]  # png first
        figures.save_all(plot.figure, [work / rel for rel in rels])
        files.extend(rels)
        if data is None:
            data = plot.data
    csv = f"{FIGURES_DIR}/{stem}.csv"
    assert data is not None
    data.to_csv(work / csv, index=False)
    shown = f"{FIGURES_DIR}/{stem}.{options.shown}"
    return render.FigureRef(shown, caption, (*(f for f in files if f != shown), csv))


def _section_figures(res: results.Results, point: str | None, runs: pd.DataFrame,
                     planners: tuple[str, ...], scenario: Mapping[str, Any], seed: int,
                     work: Path, options: FigureOptions) -> tuple[render.FigureRef, ...]:
    """Fig. 1, λmin(P⁻¹)(t) of one seed and over the seeds, and the Fig. 2 box plots of one
    grid point."""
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
    markers = paper_fit.markers_at(
        np.asarray(_get(scenario, "markers.positions") or [], float).reshape(-1, 2),
        {"markers.position_scale": _get(scenario, "markers.position_scale") or 1.0})
    degree = int(_get(scenario, "path.degree") or 3)
    landmarks = any(figures.landmark_numbers(t.timeseries) for t in traces)
    refs = [_write_figure(
        work, f"fig1{suffix}",
        lambda w: figures.fig1(traces, markers, degree, w, f"seed {chosen}{where}"),
        f"Fig. 1{where}, seed {chosen}: trajectories per planner (true: black, estimate: grey, "
        "initial guess: dotted grey; in the planner's colour: the path at the start of motion "
        "(thin), the final B-spline (thick), the best local optimum at t0 where it was "
        "computed (dashed); " + ("known " if landmarks else "") + "markers: triangles"
        + ("; the estimated markers: their true position (black diamond), in the planner's "
           "colour the final estimate (cross) and its final 3σ ellipse (the filter's own P)"
           if landmarks else "")
        + "); the estimation errors and λmin(P⁻¹) over time, planners overlaid (consistent; "
        "the filter's own dotted where it differs)."
        + ("" if all(trace.plan is not None for trace in traces) else
           f" Seed {chosen} was not recorded (--record), so its planned paths are not drawn."),
        options)]
    if landmarks:
        refs.append(_write_figure(
            work, f"landmarks_seed{suffix}",
            lambda w: figures.landmark_figure(traces, w, f"seed {chosen}{where}"),
            f"The estimated markers at t_f{where}, seed {chosen}, each zoomed on its true "
            "position (black diamond; the seed's map, the same for every planner): per planner "
            "the final estimate (cross) and the 3σ ellipse of the filter's own final covariance "
            "(a consistent filter's ellipse holds the truth in about 99 % of the runs).",
            options))
    refs.append(_write_figure(
        work, f"lambda_min_seed{suffix}", lambda w: figures.lambda_seed_figure(traces, w),
        f"λmin(P⁻¹) over time{where}, seed {chosen}: every planner of the seed (the same "
        "initial path and noise streams), the consistent covariance; dotted: the filter's own "
        "where it differs.", options))
    ok = runs[runs["status"] == "ok"]
    band_runs = []
    for planner, k in zip(ok["planner"].astype(str), ok["seed"].astype(int), strict=True):
        ts = _read(res.run_path(planner, int(k), point) / results.TIMESERIES,
                   ("t", "info_lambda_min"))
        if ts is not None:
            band_runs.append((planner, int(k), ts))
    counts = pd.Series([p for p, _, _ in band_runs]).value_counts()
    if len(counts) and int(counts.max()) >= stats.MIN_GROUP:
        band = figures.lambda_band(band_runs)
        refs.append(_write_figure(
            work, f"lambda_min_band{suffix}",
            lambda w: figures.lambda_band_figure(band, planners, w),
            f"λmin(P⁻¹) over the normalised time t / t_f{where}: median (line) and "
            "interquartile range (band) over the ok runs of each planner (each run "
            "interpolated at τ·t_f, so τ = 1 is its final value).", options))
    boxes = ("(boxes: quartiles, whiskers 1.5 IQR; dots: runs; grey lines join the runs of one "
             "seed: the same initial path and noise for every planner)")
    for tag, metrics, what in (("fig2", ("cov_lambda_max", "cov_trace"), "consistent"),
                               ("fig2_actual", ("actual_cov_lambda_max", "actual_cov_trace"),
                                "actual")):
        refs.append(_write_figure(
            work, f"{tag}{suffix}",
            lambda w, m=metrics: figures.box_figure(ok, planners, m, w),  # type: ignore[misc]
            f"Fig. 2{where}: λmax(P(t_f)) and tr P(t_f) of the {what} covariance by planner over "
            f"the ok runs {boxes}.", options))
    if stats.has_landmarks(ok):
        refs.append(_write_figure(
            work, f"fig2_map{suffix}",
            lambda w: figures.box_figure(ok, planners, stats.LANDMARK_METRICS, w),
            f"The map block{where}: λmax of the estimated markers' block of the consistent and "
            "of the actual P(t_f), the mean area of their 3σ ellipses (consistent P) and the "
            "RMS of their position errors "
            f"at t_f, by planner over the ok runs {boxes}.", options))
    return tuple(refs)


def _trend_figures(ok: pd.DataFrame, planners: tuple[str, ...], params: tuple[str, ...],
                   work: Path, options: FigureOptions) -> tuple[render.FigureRef, ...]:
    """Per headline metric (and map-block metric, when markers are estimated) and swept
    parameter: the median and its bootstrap interval."""
    refs = []
    axes = params or ("point",)
    for metric in stats.compared_metrics(ok):
        for param in axes:
            others = tuple(p for p in axes if p != param)
            tag = "" if len(axes) == 1 else "_" + param.replace(".", "-")
            refs.append(_write_figure(
                work, f"trend_{metric}{tag}",
                lambda w, m=metric, p=param, o=others: figures.trend_figure(  # type: ignore[misc]
                    ok, planners, m, p, w, o),
                f"{stats.METRIC_LABELS[metric]} against {param}: the median over the ok runs "
                f"and its {stats.CI_LEVEL:.0%} percentile bootstrap interval "
                f"({stats.BOOTSTRAP_RESAMPLES} resamples, fixed seed), one line per planner.",
                options))
    return tuple(refs)


#: The status the report gives a finished run whose files do not read back (on disk the run
#: keeps its own; ``sensectl sweep`` runs it again).
DAMAGED = "damaged"


def _refresh_summary(root: Path) -> str | None:
    """Rebuild ``summary.parquet`` when it misses runs or does not read back (its writer was
    killed while rebuilding it, or it was damaged), unless another sensectl process writes the
    folder; a note for the user, or ``None`` when the table was current."""
    from sensectl.sweep.folder import FolderLock, FolderLockedError, remove_stale_temporaries

    if results.summary_is_current(root):
        return None
    if not list((root / results.RUNS).rglob(results.RUN_SUMMARY)):
        return None
    try:
        with FolderLock(root):
            remove_stale_temporaries(root)
            results.rebuild_summary(root)
    except FolderLockedError:
        return (f"{root} is being written by another sensectl process: the report covers the "
                "runs finished so far")
    except OSError:
        return None  # a folder we cannot write: the table is built in memory all the same
    return (f"{root / results.SUMMARY} did not match the runs' summary.json files (out of "
            "date or damaged): rebuilt from them")


def _run_key(root: Path, run: Path) -> dict[str, Any] | None:
    """``planner``, ``seed`` (and ``point``) of a run folder ``runs/[<point>/]<planner>/seed-k``."""
    parts = run.relative_to(root / results.RUNS).parts
    if len(parts) not in (2, 3) or not parts[-1].startswith("seed-"):
        return None
    try:
        seed = int(parts[-1].removeprefix("seed-"))
    except ValueError:
        return None
    key: dict[str, Any] = {"planner": parts[-2], "seed": seed}
    if len(parts) == 3:
        key["point"] = parts[0]
    return key


def _mark_damaged(res: results.Results) -> tuple[results.Results, tuple[str, ...]]:
    """Give every finished run whose files do not read back (``results.run_problem``) the status
    :data:`DAMAGED`, with the problem as its reason: the report lists it and leaves it out of the
    statistics and figures. Returns the results and one note per damaged run."""
    summary = res.summary.copy()
    notes = []
    for path in sorted((res.root / results.RUNS).rglob(results.RUN_SUMMARY)):
        problem = results.run_problem(path.parent)
        key = _run_key(res.root, path.parent)
        if problem is None or key is None:
            continue
        match = np.ones(len(summary), bool)
        for column, value in key.items():
            if column not in summary:
                match[:] = False
                break
            match &= (summary[column].astype(str) == str(value)).to_numpy()
        if match.any():
            for column, value in (("status", DAMAGED), ("reason", problem)):
                summary[column] = summary[column].astype(object) if column in summary else ""
                summary.loc[match, column] = value
        else:
            summary = pd.concat([summary, pd.DataFrame([{**key, "status": DAMAGED,
                                                         "reason": problem}])],
                                ignore_index=True)
        label = "/".join(str(key[c]) for c in ("point", "planner") if c in key)
        notes.append(f"{label}/seed-{key['seed']}: {problem}: left out of the report's "
                     "statistics (`sensectl sweep` with the same scenario runs it again)")
    return replace(res, summary=summary), tuple(notes)


def _load(root: Path) -> tuple[results.Results, tuple[str, ...]]:
    """The folder's results with damaged runs marked (:func:`_mark_damaged`), and the notes for
    the user; a stale ``summary.parquet`` is rebuilt first (:func:`_refresh_summary`). A folder
    holding a symbolic link that leads outside it, or names that would (a planner, point or
    seed of a summary, a run folder's name), is refused first
    (:func:`sensectl.safepath.check_results_folder`): nothing is read or written."""
    if not root.is_dir():
        raise ReportError(f"not a results folder: {root}")
    try:  # before anything is read or written: nothing in the folder may lead outside it
        safepath.check_results_folder(root)
    except safepath.UnsafeFolderError as exc:
        raise ReportError(str(exc)) from None
    refreshed = _refresh_summary(root)
    try:
        res, notes = _mark_damaged(results.load(root))
    except (OSError, ValueError) as exc:
        raise ReportError(f"cannot read results in {root}: {exc}") from exc
    if refreshed is not None:
        notes = (refreshed, *notes)
    if not res.manifest and (root / results.RUNS).is_dir():
        notes = (f"{root / results.MANIFEST} is missing or damaged: the report does not know "
                 "the scenario (its name, whether it is Table I's set-up, the swept "
                 "parameters)", *notes)
    if res.summary.empty:
        raise ReportError(f"no results in {root}")
    missing = [c for c in _REQUIRED if c not in res.summary.columns]
    if missing:
        raise ReportError(f"summary in {root} lacks columns {', '.join(missing)}")
    if (res.summary["status"].astype(str) == DAMAGED).all():
        raise ReportError(f"every run in {root} is damaged: {notes[-1]}")
    environments = numeric_environments(res)
    if len(environments) > 1:
        notes = (*notes, f"{root} mixes {len(environments)} numeric environments "
                 f"({', '.join(f'{n} run(s) in {i}' for i, n, _ in environments)}): their runs "
                 "may differ in the last digits (the report's first paragraph says how)")
    return res, notes


def _counts(summary: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Runs per (point,) planner and status, one column per status."""
    table = pd.crosstab([summary[k] for k in [*keys, "planner"]], summary["status"])
    present = [s for s in _STATUSES if s in table.columns]
    table = table[present + sorted(c for c in table.columns if c not in _STATUSES)]
    table.columns.name = None
    return table.reset_index()


def analyse(res: results.Results, work: Path, seed: int = 0,
            options: FigureOptions | None = None) -> render.ReportData:
    """Statistics and figures of a loaded results folder; figures are written below ``work``."""
    options = options or FigureOptions()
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
            figures=_section_figures(res, s.point, runs_at[s.point], planners,
                                     _with_values(scenario, s.values), seed, work, options)))
    trends: tuple[render.FigureRef, ...] = ()
    if grid:
        trends = _trend_figures(summary[summary["status"] == "ok"], planners, params, work,
                                options)
    name = str(scenario.get("name") or res.root.name)
    ok_runs = summary[summary["status"] == "ok"]
    fit, fit_figures, endpoints = _paper_fit(res, ok_runs, params, scenario, work, options)
    return render.ReportData(root=res.root, name=name, manifest=dict(res.manifest),
                             planners=planners, grid_params=params,
                             counts=_counts(summary, keys), not_ok=not_ok,
                             sections=tuple(final), stats=table, trends=trends,
                             ablation=ablation.ablation_table(ok_runs), paper_fit=fit,
                             paper_fit_figures=fit_figures, endpoint_study=endpoints,
                             environments=numeric_environments(res))


def numeric_environments(res: results.Results) -> tuple[tuple[str, int, str], ...]:
    """The runs' numeric environments: (id, runs, description), most runs first.

    The description is read from the ``summary.json`` of one run per environment (its
    ``numeric_environment``, :func:`sensectl.numeric_env.describe`).
    """
    summary = res.summary
    if NUMERIC_ENV not in summary.columns:
        return ()
    ids = summary[NUMERIC_ENV].dropna().astype(str)
    out = []
    for env_id, runs in ids.value_counts(sort=False).sort_index().items():
        row = summary.loc[ids.index[ids == env_id][0]]
        point = str(row["point"]) if "point" in summary.columns else None
        path = res.run_path(str(row["planner"]), int(row["seed"]), point) / results.RUN_SUMMARY
        try:
            doc = json.loads(path.read_text()).get(NUMERIC_ENVIRONMENT)
        except (OSError, ValueError, AttributeError):
            doc = None
        text = numeric_env.describe(doc) if isinstance(doc, dict) else str(env_id)
        out.append((str(env_id), int(runs), text))
    return tuple(sorted(out, key=lambda e: -e[1]))


def _paper_fit(
    res: results.Results, ok: pd.DataFrame, params: tuple[str, ...],
    scenario: Mapping[str, Any], work: Path, options: FigureOptions,
) -> tuple[pd.DataFrame, tuple[render.FigureRef, ...], pd.DataFrame]:
    """The paper-fit section's table, figure and endpoint study: for a grid over the paper's
    unstated assumptions (:func:`sensectl.report.paper_fit.is_assumption_study`) of a Table I
    set-up with CRE and OG runs (else empty)."""
    empty: tuple[pd.DataFrame, tuple[render.FigureRef, ...], pd.DataFrame] = (
        pd.DataFrame(), (), pd.DataFrame())
    if "point" not in ok or not paper_fit.is_assumption_study(params):
        return empty
    if not is_table1_like(scenario):
        return empty
    if not {"cre", "og"} <= set(ok["planner"]):
        return empty
    base = np.asarray(_get(scenario, "markers.positions") or [], float).reshape(-1, 2)
    fit = paper_fit.paper_fit_table(ok, params, base)
    traces = []
    for point in fit["point"].head(paper_fit.CLOSEST):
        runs = ok[ok["point"] == point]
        series = {}
        for planner in paper_fit.PLANNERS:
            sub = runs[runs["planner"] == planner].sort_values("seed", kind="stable")
            label = stats.median_row(sub, "info_lambda_min") if len(sub) else None
            if label is None:
                continue
            ts = _read(res.run_path(planner, int(sub.loc[label, "seed"]), str(point))
                       / results.TIMESERIES, ("x", "y"))
            if ts is not None:
                series[planner] = ts
        values = {p: _scalar(runs[p].iloc[0]) for p in params}
        traces.append((str(point), values, series))
    figure = _write_figure(
        work, "paper_fit_paths",
        lambda w: paper_fit.paths_figure(traces, base, w),
        f"The {paper_fit.CLOSEST} grid points closest to the paper's Table I: CRE's and OG's "
        "trajectories (the run of median λmin(P⁻¹)) and the paper's final positions (stars).",
        options)
    try:
        endpoints = paper_fit.endpoint_study(scenario)
    except Exception:  # noqa: BLE001 - an optional study must not cost the report
        endpoints = pd.DataFrame()
    return fit, (figure,), endpoints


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


def _write_tables(work: Path, blocks: Sequence[Block], name: str) -> list[str]:
    """``tables/<name>.tex`` for every named table, and ``tables/tables.tex`` inputting them."""
    folder = work / TABLES_DIR
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for tex in latex.export(blocks):
        (folder / f"{tex.name}.tex").write_text(tex.source, encoding="ascii")
        written.append(tex.name)
    preview = latex.preview_document(written, f"sensectl report: {name}")
    (folder / TABLES_PREVIEW).write_text(preview, encoding="ascii")
    return [f"{TABLES_DIR}/{n}.tex" for n in written]


def build_report(results_dir: Path, fmt: str = "md", *, seed: int = 0,
                 figure_formats: str | Sequence[str] = "png",
                 figure_width: str = "page") -> ReportOutput:
    """Write the report of ``results_dir`` (all files, every format) and return one of them.

    Parameters
    ----------
    results_dir : a folder written by ``sensectl run`` or ``sensectl sweep``
    fmt : "md", "html" or "json": which file ``ReportOutput.path`` names
    seed : the seed index drawn in Fig. 1 (the smallest one present if it is missing)
    figure_formats : figure formats, a comma-separated text or a sequence of "png", "pdf",
        "svg" (:class:`FigureOptions`)
    figure_width : "column" (3.5 in), "page" (7 in), a number of inches, or several
        comma-separated: the first is ``figures/``'s, each further one ``figures/<width>/``

    Returns
    -------
    ReportOutput
        ``path``: ``report/report.md``, ``report.html`` or ``report.json``; ``data``: every
        number of the report, JSON-able (NaN as None).

    Raises
    ------
    ReportError
        When the folder holds no results (or cannot be read), or an option is wrong.
    """
    if fmt not in FORMATS:
        raise ReportError(f"unknown format {fmt!r}: choose one of {', '.join(FORMATS)}")
    options = FigureOptions.parse(figure_formats, figure_width)
    root = Path(results_dir)
    res, notes = _load(root)
    target = root / results.REPORT
    try:
        work = Path(tempfile.mkdtemp(prefix=".report-", dir=root))
    except OSError as exc:
        raise ReportError(f"cannot write a report into {root}: {exc}") from exc
    try:
        os.chmod(work, root.stat().st_mode & 0o777)  # mkdtemp's 0700 would stick after the swap
        report = analyse(res, work, seed, options)
        report.stats.to_csv(work / STATS_CSV, index=False)
        blocks = render.document(report)
        (work / "report.md").write_text(render.to_markdown(blocks), encoding="utf-8")
        title = f"sensectl report: {report.name}"
        (work / "report.html").write_text(render.to_html(blocks, title, work), encoding="utf-8")
        tables = _write_tables(work, blocks, report.name)
        files: dict[str, Any] = {"md": target / "report.md", "html": target / "report.html",
                                 "json": target / "report.json", "stats": target / STATS_CSV,
                                 "tables": [target / t for t in tables],
                                 "tables_preview": target / TABLES_DIR / TABLES_PREVIEW}
        data = render.to_json(report, files)
        (work / "report.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n",
                                          encoding="utf-8")
        _swap_in(work, target)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return ReportOutput(path=files[fmt], data=data, notes=notes)

"""The report as a document: its content (:func:`document`), and Markdown, HTML and JSON forms.

The document is a flat list of blocks (:mod:`sensectl.report.blocks`: headings, paragraphs,
tables, images) built once from a :class:`ReportData`; :func:`to_markdown` and :func:`to_html`
only differ in syntax, so the two files always say the same thing, and
:mod:`sensectl.report.latex` writes the named tables. Numbers are formatted once, here
(:func:`num`, :func:`pval`), so every form has the same digits. The HTML is self-contained
(inline CSS, the figures embedded as base64 PNG or SVG, their other files linked) and fits a
1,400-pixel-wide window: wide tables wrap their headers and break a cell only between a number
and its interval. :func:`to_json` gives every number of the report with NaN as ``None``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sensectl.report import latex
from sensectl.report.blocks import Block, Heading, Image, Paragraph, Table, TexTable
from sensectl.report.stats import (
    AUGMENTED_METRICS,
    BOOTSTRAP_RESAMPLES,
    CI_LEVEL,
    DESCRIBE_METRICS,
    HEADLINE_METRICS,
    LANDMARK_METRICS,
    LOWER_IS_BETTER,
    METRIC_LABELS,
    MIN_GROUP,
    NEES_LEVEL,
    NEES_RUN_LEVEL,
    PAPER_TABLE1,
    STATE_DIM,
)

#: Significance level at which the comparison table names a winner (after Holm).
ALPHA = 0.05
#: Significant digits of numbers in tables.
DIGITS = 4

# ---------------------------------------------------------------------------------------------
# Report content


@dataclass(frozen=True)
class FigureRef:
    """A figure of the report: the file shown (PNG or SVG, relative to the report folder), its
    caption, and its other files (other formats and widths, the data as CSV)."""

    path: str
    caption: str
    files: tuple[str, ...] = ()


@dataclass(frozen=True)
class Section:
    """Everything reported for one grid point (or the whole folder without a grid)."""

    point: str | None
    values: dict[str, Any]
    table1: pd.DataFrame
    table1_like: bool
    describe: pd.DataFrame
    nees: pd.DataFrame
    comparisons: pd.DataFrame
    figures: tuple[FigureRef, ...] = ()
    preplanning: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: Per planner the pose block, the map block and the NEES over all n states
    #: (:func:`sensectl.report.stats.augmented_table`); empty when no marker is estimated.
    augmented: pd.DataFrame = field(default_factory=pd.DataFrame)


@dataclass(frozen=True)
class ReportData:
    """The analysed results folder: what :func:`document` and :func:`to_json` present."""

    root: Path
    name: str
    manifest: dict[str, Any]
    planners: tuple[str, ...]
    grid_params: tuple[str, ...]
    counts: pd.DataFrame
    not_ok: pd.DataFrame
    sections: tuple[Section, ...]
    stats: pd.DataFrame
    trends: tuple[FigureRef, ...] = field(default=())
    ablation: pd.DataFrame = field(default_factory=pd.DataFrame)
    paper_fit: pd.DataFrame = field(default_factory=pd.DataFrame)
    paper_fit_figures: tuple[FigureRef, ...] = field(default=())
    endpoint_study: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: The numeric environments the runs were computed in: (id, runs, description), most
    #: runs first (``numeric_env`` of each summary row; empty for a folder that predates it).
    environments: tuple[tuple[str, int, str], ...] = field(default=())

    @property
    def has_grid(self) -> bool:
        return any(s.point is not None for s in self.sections)


# ---------------------------------------------------------------------------------------------
# Formatting


def _missing(value: Any) -> bool:
    if value is None or value is pd.NA:
        return True
    return isinstance(value, float | np.floating) and not math.isfinite(float(value))


def num(value: Any, digits: int = DIGITS) -> str:
    """A number for a table: ``digits`` significant digits, ints as ints, missing as "–"."""
    if _missing(value):
        return "–"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return f"{float(value):.{digits}g}"
    return str(value)


def pval(value: Any) -> str:
    """A p-value: three significant digits."""
    return num(value, 3)


def _values_text(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {num(v)}" for k, v in values.items())


def _section_title(section: Section) -> str:
    if section.point is None:
        return "Results"
    return f"Grid point {section.point}: {_values_text(section.values)}"


# ---------------------------------------------------------------------------------------------
# Tables of the document


#: LaTeX names of the metrics (P mixes m² and rad²: its eigenvalues and trace have no unit).
METRIC_TEX: dict[str, str] = {
    "cov_lambda_max": r"$\lambda_{\max}(P(t_f))$, consistent",
    "cov_trace": r"$\mathrm{tr}\,P(t_f)$, consistent",
    "actual_cov_lambda_max": r"$\lambda_{\max}(P(t_f))$, actual",
    "actual_cov_trace": r"$\mathrm{tr}\,P(t_f)$, actual",
    "info_lambda_min": r"$\lambda_{\min}(P^{-1}(t_f))$, consistent",
    "nees": r"NEES$(t_f)$",
    "energy": r"energy [\si{\metre}]",
    "wall_s": r"wall time [\si{\second}]",
    "landmark_cov_lambda_max": r"$\lambda_{\max}(P_\mathrm{map}(t_f))$ [\si{\metre\squared}], "
                               "consistent",
    "actual_landmark_cov_lambda_max": r"$\lambda_{\max}(P_\mathrm{map}(t_f))$ "
                                      r"[\si{\metre\squared}], actual",
    "landmark_area_3sigma": r"mean $3\sigma$ ellipse area [\si{\metre\squared}]",
    "landmark_err_rms": r"landmark error, RMS [\si{\metre}]",
}
_NO_UNIT = ("$P$ mixes \\si{\\metre\\squared} and \\si{\\radian\\squared}: its eigenvalues and "
            "trace (and those of $P^{-1}$) carry no single unit")


def _selection(section: Section) -> str:
    """Which run each Table I row is: "cre: seed 2, the median ...; og: ..." ("" if none)."""
    sel = section.table1.get("selection")
    if sel is None:
        return ""
    return "; ".join(f"{p}: {s}" for p, s in zip(section.table1["planner"], sel, strict=True))


def _suffix(section: Section) -> str:
    """File-name suffix of a section's tables and figures: "" or "_<point>"."""
    return "" if section.point is None else f"_{section.point}"


def _table1(section: Section) -> Table:
    header = ("planner", "seed", "x [m]", "y [m]", "θ [rad]", "x̂ [m]", "ŷ [m]", "θ̂ [rad]",
              "e_x [1e-3 m]", "e_y [1e-3 m]", "e_θ [1e-3 rad]",
              "λmin(P⁻¹) consistent", "λmax(P⁻¹) consistent",
              "λmin(P⁻¹) filter", "λmax(P⁻¹) filter")
    state = ("x", "y", "theta", "x_hat", "y_hat", "theta_hat")
    errors = ("err_x", "err_y", "err_theta")
    info = ("info_lambda_min", "info_lambda_max", "filter_info_lambda_min",
            "filter_info_lambda_max")
    rows: list[tuple[str, ...]] = []
    for rec in section.table1.to_dict("records"):
        rows.append((str(rec["planner"]), num(rec.get("seed")),
                     *(num(rec.get(c)) for c in state),
                     *(num(1e3 * rec[c] if not _missing(rec.get(c)) else None) for c in errors),
                     *(num(rec.get(c)) for c in info)))
        paper = PAPER_TABLE1.get(str(rec["planner"])) if section.table1_like else None
        if paper is not None:
            rows.append((f"{rec['planner']} (paper)", "–",
                         *(num(paper[c]) for c in state),
                         *(num(1e3 * paper[c]) for c in errors),
                         num(paper["info_lambda_min"]), num(paper["info_lambda_max"]), "–", "–"))
    m, rad, mm, mrad = (r"[\si{\metre}]", r"[\si{\radian}]", r"[\si{\milli\metre}]",
                        r"[\si{\milli\radian}]")
    tex = TexTable(
        header=("planner", "seed", f"$x$ {m}", f"$y$ {m}", rf"$\theta$ {rad}",
                rf"$\hat{{x}}$ {m}", rf"$\hat{{y}}$ {m}", rf"$\hat{{\theta}}$ {rad}",
                f"$e_x$ {mm}", f"$e_y$ {mm}", rf"$e_\theta$ {mrad}",
                r"$\lambda_{\min}$", r"$\lambda_{\max}$", r"$\lambda_{\min}$",
                r"$\lambda_{\max}$"),
        groups=(("", 2), ("$q(t_f)$", 3), (r"$\hat{q}(t_f)$", 3),
                (r"$e(t_f) = \hat{q} - q$", 3), (r"$P^{-1}$, consistent", 2),
                (r"$P^{-1}$, filter", 2)),
        title=r"The state at $t_f$ and the eigenvalues of $P^{-1}(t_f)$ (the paper's Table I)",
        note="Each row is one run (" + latex.text(_selection(section)) + "); errors in "
        "thousandths as in the paper"
        + ("; rows marked (paper): the paper's Table I" if section.table1_like else "")
        + r"; $P^{-1}$ mixes \si{\per\metre\squared} and \si{\per\radian\squared}: its "
        "eigenvalues carry no single unit",
    )
    return Table(header, tuple(rows), name=f"table1{_suffix(section)}", tex=tex)


def _describe(section: Section) -> Table:
    header = ("planner", "n", *(METRIC_LABELS[m] for m in DESCRIBE_METRICS))
    rows = []
    for rec in section.describe.to_dict("records"):
        cells = [str(rec["planner"]), num(rec["n"])]
        for m in DESCRIBE_METRICS:
            med, lo, hi = rec[f"{m}_median"], rec[f"{m}_q25"], rec[f"{m}_q75"]
            cells.append("–" if _missing(med) else f"{num(med)} [{num(lo)}, {num(hi)}]")
        rows.append(tuple(cells))
    # LaTeX: one row per metric, one column per planner (a paper's table grows down, not
    # across), the quartiles under the median
    recs = section.describe.to_dict("records")

    def cell(rec: Mapping[Any, Any], m: str) -> str:
        med, lo, hi = rec[f"{m}_median"], rec[f"{m}_q25"], rec[f"{m}_q75"]
        if _missing(med):
            return "--"
        return latex.stacked([latex.text(num(med)), latex.text(f"[{num(lo)}, {num(hi)}]")])

    tex = TexTable(
        header=("metric", *(f"{latex.text(str(r['planner']))} ($n = {int(r['n'])}$)"
                            for r in recs)),
        rows=tuple((METRIC_TEX[m], *(cell(r, m) for r in recs)) for m in DESCRIBE_METRICS),
        note=r"Median and [\num{25} \%, \num{75} \%] over the ok runs; " + _NO_UNIT,
    )
    return Table(tuple(header), tuple(rows), "median [25 %, 75 %] over the ok runs",
                 name=f"medians{_suffix(section)}", tex=tex)


def _preplanning(section: Section) -> Table:
    header = ("planner", "n", "pre-planner", "J at t0: pre-plan", "J at t0: optimum",
              "gap 1 − J_pre/J_opt", "largest gap", "distinct local optima")
    rows = []
    for r in section.preplanning.to_dict("records"):
        gap = ("–" if _missing(r["gap_median"]) else
               f"{num(r['gap_median'])} [{num(r['gap_q25'])}, {num(r['gap_q75'])}]")
        distinct = ("–" if _missing(r["distinct_median"]) else
                    f"{num(r['distinct_median'])} [{num(r['distinct_min'])}, "
                    f"{num(r['distinct_max'])}]")
        rows.append((str(r["planner"]), num(r["n"]), str(r["preplanners"]),
                     num(r["preplan_value"]), num(r["optimum_value"]), gap,
                     num(r["gap_max"]), distinct))
    tex = TexTable(header=("planner", "$n$", "pre-planner", "$J(t_0)$, pre-plan",
                           "$J(t_0)$, optimum", r"gap $1 - J_\mathrm{pre}/J_\mathrm{opt}$",
                           "largest gap", "distinct local optima"))
    return Table(header, tuple(rows), "medians over the ok runs; the gap as median [25 %, 75 %]; "
                                      "distinct optima as median [min, max]",
                 name=f"preplanning{_suffix(section)}", tex=tex)


def _dims(frame: pd.DataFrame, column: str) -> list[int]:
    """The distinct state dimensions of a table's ``column`` (finite ones, ascending)."""
    if column not in frame:
        return []
    return sorted({int(d) for d in pd.to_numeric(frame[column], errors="coerce").dropna()})


def _dim_text(dims: Sequence[int]) -> str:
    """"3" for one state dimension, "d" (each row's own) for several."""
    return str(dims[0]) if len(dims) == 1 else "d"


def _nees(section: Section) -> Table:
    dims = _dims(section.nees, "dim")
    mixed = len(dims) > 1
    d = str(dims[0]) if len(dims) == 1 else (str(STATE_DIM) if not dims else "d")
    header = ("planner", "n", *(("state dim",) if mixed else ()), "mean NEES",
              f"{NEES_LEVEL:.0%} band of χ²({d}n)/n", "in band")
    rows = tuple(
        (str(r["planner"]), num(r["n"]), *((num(r["dim"]),) if mixed else ()),
         num(r["nees_mean"]),
         "–" if _missing(r["band_low"]) else f"[{num(r['band_low'])}, {num(r['band_high'])}]",
         num(r["within"]))
        for r in section.nees.to_dict("records")
    )
    return Table(header, rows, name=f"nees{_suffix(section)}")


#: The augmented-state table's blocks in LaTeX: (label row, metrics).
_BLOCKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (r"pose block $(x, y, \theta)$", ("cov_lambda_max", "info_lambda_min")),
    ("map block (the estimated markers)", LANDMARK_METRICS),
    ("the whole state", ("nees",)),
)
#: Header cells of the augmented-state table per metric (the block says which P).
_AUGMENTED_LABELS: dict[str, str] = {
    "cov_lambda_max": "pose: λmax(P(tf))",
    "info_lambda_min": "pose: λmin(P⁻¹(tf))",
    "landmark_cov_lambda_max": "map: λmax(P(tf)) [m²], consistent",
    "actual_landmark_cov_lambda_max": "map: λmax(P(tf)) [m²], actual",
    "landmark_area_3sigma": "map: mean 3σ ellipse area [m²]",
    "landmark_err_rms": "map: error RMS [m]",
}
_AUGMENTED_TEX: dict[str, str] = {
    "cov_lambda_max": r"$\lambda_{\max}(P(t_f))$",
    "info_lambda_min": r"$\lambda_{\min}(P^{-1}(t_f))$",
    "landmark_cov_lambda_max": r"$\lambda_{\max}(P(t_f))$ [\si{\metre\squared}]",
    "actual_landmark_cov_lambda_max": r"$\lambda_{\max}(P(t_f))$ [\si{\metre\squared}], "
                                      "actual",
    "landmark_area_3sigma": r"mean $3\sigma$ ellipse area [\si{\metre\squared}]",
    "landmark_err_rms": r"error, RMS [\si{\metre}]",
}


def _quartiles(rec: Mapping[Any, Any], m: str) -> str:
    med, lo, hi = rec[f"{m}_median"], rec[f"{m}_q25"], rec[f"{m}_q75"]
    return "–" if _missing(med) else f"{num(med)} [{num(lo)}, {num(hi)}]"


def _in_band(rec: Mapping[Any, Any]) -> str:
    """"3/4 (75 %)": runs whose NEES lies in their χ²(n) band, of those with a NEES."""
    if not rec["nees_runs"]:
        return "–"
    return f"{int(rec['nees_inside'])}/{int(rec['nees_runs'])} ({rec['nees_fraction']:.0%})"


def _augmented(section: Section) -> Table:
    """Per planner the pose block, the map block and the NEES over all n states."""
    frame = section.augmented
    dims = _dims(frame, "state_dim")
    d = _dim_text(dims)
    band = f"{NEES_RUN_LEVEL:.0%} band of χ²({d})"
    header = ("planner", "n", *(_AUGMENTED_LABELS[m] for m in AUGMENTED_METRICS[:-1]),
              f"NEES(tf) over n = {d}", band, "runs in band")
    rows = []
    for rec in frame.to_dict("records"):
        rows.append((str(rec["planner"]), num(rec["n"]),
                     *(_quartiles(rec, m) for m in AUGMENTED_METRICS),
                     "–" if _missing(rec["nees_band_low"]) else
                     f"[{num(rec['nees_band_low'])}, {num(rec['nees_band_high'])}]",
                     _in_band(rec)))
    # LaTeX: one row per metric and one column per planner (as the medians table), each block
    # a label row over its metrics
    recs = frame.to_dict("records")

    def cell(rec: Mapping[Any, Any], m: str) -> str:
        text = _quartiles(rec, m)
        if text == "–":
            return "--"
        med, _, rest = text.partition(" ")
        return latex.stacked([latex.text(med), latex.text(rest)])

    tex_rows: list[tuple[str, ...]] = []
    rules: list[int] = []
    for label, metrics in _BLOCKS:
        rules.append(len(tex_rows))
        tex_rows.append((label,))
        for m in metrics:
            name = (f"NEES$(t_f)$, $n = {d}$" if m == "nees" else _AUGMENTED_TEX[m])
            tex_rows.append((name, *(cell(r, m) for r in recs)))
    tex_rows.append((rf"runs in the \num{{{NEES_RUN_LEVEL * 100:g}}}\,\% band of $\chi^2({d})$",
                     *(latex.text(_in_band(r)) for r in recs)))
    tex = TexTable(
        header=("block, metric", *(f"{latex.text(str(r['planner']))} ($n = {int(r['n'])}$)"
                                   for r in recs)),
        rows=tuple(tex_rows), rules=tuple(rules),
        title="The augmented state: the pose block, the map block and the NEES",
        note=(r"Median and [\num{25} \%, \num{75} \%] over the ok runs; $P$ is the consistent "
              r"covariance, the pose block's eigenvalues mix \si{\metre\squared} and "
              r"\si{\radian\squared}; the map block's $\lambda_{\max}$ is of the estimated "
              r"markers' block of $P$ (actual: of the actual error covariance of the filter "
              r"used), the area the mean over them of $9\pi\sqrt{\det P_j}$; "
              r"the NEES is over all $n$ coordinates against the filter's own $P$, inside the "
              rf"central \num{{{NEES_RUN_LEVEL * 100:g}}}\,\% interval of $\chi^2(n)$ for "
              rf"about \num{{{NEES_RUN_LEVEL * 100:g}}}\,\% of the runs of a consistent filter"),
    )
    return Table(header, tuple(rows), "median [25 %, 75 %] over the ok runs",
                 name=f"augmented{_suffix(section)}", tex=tex)


def verdict(row: Mapping[Any, Any], alpha: float = ALPHA) -> str:
    """Which planner the Holm-adjusted rank-sum test favours at ``alpha``, or "–"."""
    p, c = row.get("ranksum_p_holm"), row.get("cles")
    if p is None or c is None or _missing(p) or _missing(c):
        return "–"
    if float(p) >= alpha or float(c) == 0.5:
        return "–"
    a_smaller = float(c) > 0.5
    lower_better = LOWER_IS_BETTER.get(str(row["metric"]), True)
    return f"{row['a'] if a_smaller == lower_better else row['b']} better"


def _comparisons(frame: pd.DataFrame, name: str = "") -> Table:
    header = ("metric", "a", "b", "n_a", "n_b", "median a", "median b",
              f"median a − b [{CI_LEVEL:.0%} CI]", "rank-sum z", "p", "p Holm",
              "CLES P(a<b)", "rank-biserial", "pairs", "signed-rank W", "p", "p Holm",
              f"Holm p < {ALPHA}")
    rows = []
    for r in frame.to_dict("records"):
        ci = "" if _missing(r["ci_low"]) else f" [{num(r['ci_low'])}, {num(r['ci_high'])}]"
        rows.append((str(r["metric"]), str(r["a"]), str(r["b"]), num(r["n_a"]), num(r["n_b"]),
                     num(r["median_a"]), num(r["median_b"]), num(r["median_diff"]) + ci,
                     num(r["ranksum_z"], 3), pval(r["ranksum_p"]), pval(r["ranksum_p_holm"]),
                     num(r["cles"], 3), num(r["rank_biserial"], 3), num(r["n_pairs"]),
                     num(r["signedrank_stat"]), pval(r["signedrank_p"]),
                     pval(r["signedrank_p_holm"]), verdict(r)))
    # LaTeX: what a paper quotes (p, Holm p, CLES, CI), each metric a label row over its pairs
    keep = (1, 2, 3, 4, 7, 9, 10, 11, 13, 15, 16, 17)
    tex_rows: list[tuple[str, ...]] = []
    rules: list[int] = []
    previous = None
    for row in rows:
        if row[0] != previous:
            rules.append(len(tex_rows))
            tex_rows.append((METRIC_TEX.get(row[0], latex.text(row[0])),))
            previous = row[0]
        tex_rows.append(tuple(latex.text(row[j].removesuffix(" better")) for j in keep))
    tex = TexTable(
        header=("$a$", "$b$", "$n_a$", "$n_b$",
                rf"median $a - b$ [\num{{{CI_LEVEL * 100:g}}}\,\% CI]", "$p$", "Holm $p$",
                "CLES", "pairs", "$p$", "Holm $p$", "better"),
        rows=tuple(tex_rows), rules=tuple(rules),
        groups=(("", 5), ("rank-sum", 2), ("", 1), ("signed-rank", 3), ("", 1)),
        note=("Two-sided Wilcoxon tests; Holm's correction over every row of the report's "
              "stats.csv per test kind; CLES $= P(a < b) + P(a = b)/2$; the interval is a "
              f"percentile bootstrap of the median difference (\\num{{{BOOTSTRAP_RESAMPLES}}} "
              "resamples, fixed seed); pairs: the seeds both planners finished ok; better: "
              f"the planner the Holm-adjusted rank-sum test favours at $p < \\num{{{ALPHA:g}}}$"),
    )
    return Table(header, tuple(rows), name=name, tex=tex)


def _frame_table(frame: pd.DataFrame, caption: str = "") -> Table:
    rows = tuple(tuple(num(v) for v in rec) for rec in frame.itertuples(index=False))
    return Table(tuple(str(c) for c in frame.columns), rows, caption)


def _metrics(data: ReportData) -> tuple[str, ...]:
    """The metrics compared between planners: the headline ones, and the map block's when some
    grid point estimated markers."""
    landmarks = any(not s.augmented.empty for s in data.sections)
    return (*HEADLINE_METRICS, *(LANDMARK_METRICS if landmarks else ()))


def _grid_overview(data: ReportData, metric: str) -> Table:
    """Per grid point: the swept values, each planner's median (n), each pair's Holm p."""
    pairs = [(a, b) for i, a in enumerate(data.planners) for b in data.planners[i + 1:]]
    header = ("point", *data.grid_params, *(f"{p} median (n)" for p in data.planners),
              *(f"{a} − {b} (p Holm)" for a, b in pairs))
    rows = []
    for section in data.sections:
        desc = section.describe.set_index("planner")
        comp = section.comparisons[section.comparisons["metric"] == metric]
        cells = [str(section.point), *(num(section.values.get(g)) for g in data.grid_params)]
        column = f"{metric}_median"
        for p in data.planners:
            median = desc.at[p, column] if column in desc else None  # no map at this point
            cells.append(f"{num(median)} ({num(desc.at[p, 'n'])})")
        for a, b in pairs:
            r = comp[(comp["a"] == a) & (comp["b"] == b)]
            if r.empty:
                cells.append("–")
            else:
                rec = r.iloc[0]
                cells.append(f"{num(rec['median_diff'])} ({pval(rec['ranksum_p_holm'])})")
        rows.append(tuple(cells))
    # LaTeX: the planners' medians per grid point (the pairs' tests: comparisons_<point>.tex)
    width = 1 + len(data.grid_params) + len(data.planners)
    tex = TexTable(
        header=tuple(latex.text(h) for h in header[:width]),
        rows=tuple(tuple(latex.text(c) for c in r[:width]) for r in rows),
        title=METRIC_TEX.get(metric, latex.text(metric)) + " per grid point",
        note=("Median over the ok runs per planner and grid point, their number in brackets; "
              "the tests between planners are in each point's comparisons table"),
    )
    return Table(header, tuple(rows), "median (n) per planner; median difference (Holm p) "
                 "per pair", name=f"grid_{metric}", tex=tex)


# ---------------------------------------------------------------------------------------------
# The document


def _plain(value: Any) -> str:
    """A scalar as written (full precision): strings bare, others as JSON (null, true, 0.1)."""
    return value if isinstance(value, str) else json.dumps(jsonable(value))


def flatten(tree: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """Dotted ``(key, value)`` rows of a nested mapping, values at full precision (lists of
    scalars joined by spaces, other lists as compact JSON)."""
    rows: list[tuple[str, str]] = []
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows.extend(flatten(value, f"{name}."))
        elif isinstance(value, list | tuple):
            if all(not isinstance(v, Mapping | list | tuple) for v in value):
                rows.append((name, " ".join(_plain(v) for v in value)))
            else:
                rows.append((name, json.dumps(jsonable(value), separators=(",", ":"))))
        else:
            rows.append((name, _plain(value)))
    return rows


def _provenance(data: ReportData) -> str:
    """One sentence from the manifest: version, commit, times, status (what is present)."""
    m = data.manifest
    found = m.get("git")
    git: Mapping[str, Any] = found if isinstance(found, Mapping) else {}
    parts = []
    if m.get("sensectl_version"):
        parts.append(f"sensectl {m['sensectl_version']}")
    if git.get("commit"):
        parts.append(f"commit {str(git['commit'])[:12]}" + (" (dirty)" if git.get("dirty")
                                                             else ""))
    if m.get("started"):
        parts.append(f"run {m['started']} to {m.get('finished') or '(unfinished)'}")
    if m.get("status"):
        parts.append(f"status {m['status']}")
    return ("Results: " + ", ".join(parts) + ".") if parts else ""


def environments_sentence(environments: Sequence[tuple[str, int, str]]) -> str:
    """What the runs' numeric environments say about their digits (one or several)."""
    if len(environments) == 1:
        return (f"Numeric environment: every run was computed in {environments[0][2]} "
                "(the same bits on every CPU with that fingerprint).")
    listed = "; ".join(f"{runs} run(s) in {text}" for _, runs, text in environments)
    return (f"This folder mixes {len(environments)} numeric environments ({listed}): runs "
            "computed in different ones may differ in the last digits (a mixed cluster, or a "
            "resume after an upgrade); the statistics are comparable, bit-identity is not.")


def _conventions(dims: Sequence[int] = (STATE_DIM,)) -> list[Block]:
    return [
        Heading("How to read the statistics", 2),
        Paragraph(
            "Only runs with status ok enter the statistics. Consistent covariance: the "
            "optimal-gain covariance that models the true actuation noise along the executed "
            "path (the Table I / Fig. 2 metric); actual covariance: the error covariance of the "
            "filter actually used (its own gains, the true noise); filter: the filter's own P "
            "(OG's ignores the actuation noise, as in the paper)."),
        Paragraph(
            "Rank-sum: the two-sided Wilcoxon rank-sum (Mann-Whitney U) test of the ok runs of "
            "a against those of b, the test the paper reports; z is scipy's rank-sum statistic "
            "of a (positive when a tends to be larger), p comes from scipy.stats.mannwhitneyu "
            "with method auto (exact for a group of at most 8 without ties). Signed-rank: the "
            "two-sided Wilcoxon signed-rank test on the seeds both planners finished ok (the "
            "same seed gives both the same initial random path and the same noise streams), "
            "zero differences dropped."),
        Paragraph(
            "Holm's step-down correction is applied to each test kind over the whole family: "
            "every (metric, a, b, point) row of stats.csv at once. "
            "CLES = P(a < b) + ½ P(a = b) over all pairs of runs; rank-biserial = 2 CLES − 1 = "
            "P(a < b) − P(a > b): both are positive when a tends to be smaller (better for the "
            "covariance metrics, worse for λmin(P⁻¹)). "
            f"The {CI_LEVEL:.0%} interval of the median difference is a percentile bootstrap "
            f"({BOOTSTRAP_RESAMPLES} independent resamples of each group, fixed seed). Groups "
            f"smaller than {MIN_GROUP} give no test, effect size or interval (–)."),
        Paragraph(_nees_convention(dims)),
    ]


def _nees_convention(dims: Sequence[int]) -> str:
    """The NEES paragraph of the conventions, for the state dimensions ``dims`` of the runs."""
    if list(dims) in ([], [STATE_DIM]):
        return (f"NEES: the normalised estimation error squared at t_f against the filter's own "
                f"P; for a consistent filter n · mean NEES follows χ²({STATE_DIM}n), so the mean "
                f"should lie in the {NEES_LEVEL:.0%} band of χ²({STATE_DIM}n)/n around "
                f"{STATE_DIM}.")
    d = _dim_text(dims)
    listed = ", ".join(str(k) for k in dims)
    return (f"NEES: the normalised estimation error squared at t_f over every coordinate of "
            f"the estimated state (the pose and the estimated markers: d = {listed} here) "
            f"against the filter's own P; for a consistent filter n · mean NEES follows "
            f"χ²({d}n), so the mean should lie in the {NEES_LEVEL:.0%} band of χ²({d}n)/n "
            f"around {d}, and a single run's NEES lies in the central {NEES_RUN_LEVEL:.0%} "
            f"interval of χ²({d}) with probability {NEES_RUN_LEVEL:.0%} (the augmented-state "
            "table counts the runs that do).")


def min_p_ranksum(n_a: int, n_b: int) -> float:
    """Smallest two-sided p of the exact rank-sum test with groups of n_a and n_b: 2 / C(n, n_a)."""
    return min(1.0, 2.0 / math.comb(n_a + n_b, n_a))


def min_p_signedrank(n_pairs: int) -> float:
    """Smallest two-sided p of the exact signed-rank test with n_pairs pairs: 2 / 2^n."""
    return min(1.0, 2.0 / 2.0**n_pairs)


def _min_p_note(section: Section) -> Paragraph | None:
    """Say when some comparison cannot reach p < ALPHA at all, whatever the data (exact tests)."""
    notes = []
    for r in section.comparisons.to_dict("records"):
        if r["n_a"] >= MIN_GROUP and r["n_b"] >= MIN_GROUP:
            p = min_p_ranksum(int(r["n_a"]), int(r["n_b"]))
            if p >= ALPHA:
                notes.append(f"rank-sum {r['a']}–{r['b']} (n = {r['n_a']}, {r['n_b']}): "
                             f"p ≥ {p:.3g}")
        if r["n_pairs"] >= MIN_GROUP:
            p = min_p_signedrank(int(r["n_pairs"]))
            if p >= ALPHA:
                notes.append(f"signed-rank {r['a']}–{r['b']} ({r['n_pairs']} pairs): "
                             f"p ≥ {p:.3g}")
    if not notes:
        return None
    unique = list(dict.fromkeys(notes))
    return Paragraph(
        "Too few runs for some tests to reach p < " + f"{ALPHA} whatever the data: "
        + "; ".join(unique) + f". A p-value ≥ {ALPHA} there says the sample is too small, not "
        "that the planners are alike; Holm's correction raises the bar further.")


def _section_blocks(section: Section, level: int) -> list[Block]:
    blocks: list[Block] = [Heading(_section_title(section), level)]
    n_ok = int(section.describe["n"].sum())
    if n_ok == 0:
        blocks.append(Paragraph("No ok run here: nothing to tabulate."))
    selection = _selection(section)
    blocks.append(Heading("Table I: the state at t_f and the eigenvalues of P⁻¹(t_f)", level + 1))
    note = ("Each planner's row is one run: " + selection + ". Errors e = q̂ − q (angle "
            "wrapped), in thousandths as in the paper.") if selection else ""
    if section.table1_like:
        note += (" The scenario matches the paper's Table I set-up, so the paper's values stand "
                 "beside ours (its λ columns most plausibly score the consistent covariance; its "
                 "e(t_f) disagrees with its own q − q̂).")
    blocks.append(Paragraph(note.strip()))
    blocks.append(_table1(section))
    blocks.append(Heading("Medians and interquartile ranges", level + 1))
    blocks.append(_describe(section))
    if not section.augmented.empty:
        blocks.append(Heading("The augmented state", level + 1))
        blocks.append(Paragraph(_augmented_note(section)))
        blocks.append(_augmented(section))
    if not section.preplanning.empty:
        blocks.append(Heading("Pre-planning and the offline optimum", level + 1))
        blocks.append(Paragraph(
            "J = the planner's own information measure at t0 (‖P⁻¹(t_f)‖_μ predicted from "
            "q̂(t0), P0). The pre-plan is the path the robot starts on; the optimum is the best "
            "path known at t0: the pre-planning NLP solved from the straight guess, the seed's "
            "random path and further random paths (optimum_starts), and the pre-plan itself. "
            "Paths within 1 cm are one local optimum."))
        blocks.append(_preplanning(section))
    blocks.append(Heading("NEES consistency", level + 1))
    blocks.append(_nees(section))
    blocks.append(Heading("Planner comparisons", level + 1))
    note_p = _min_p_note(section)
    if note_p is not None:
        blocks.append(note_p)
    blocks.append(_comparisons(section.comparisons, f"comparisons{_suffix(section)}"))
    if section.figures:
        blocks.append(Heading("Figures", level + 1))
        blocks.extend(Image(f.path, f.caption, f.files) for f in section.figures)
    return blocks


def _augmented_note(section: Section) -> str:
    """What the augmented-state table shows, and which planner makes which block certain."""
    d = _dim_text(_dims(section.augmented, "state_dim"))
    text = (f"The estimated state has n = {d} coordinates: the robot's pose (x, y, θ) and the "
            "estimated markers' positions (the map). Per planner the median [25 %, 75 %] over "
            "the ok runs of the pose block (λmax of the pose's block of the consistent P, λmin "
            "of the pose's marginal information), the map block (λmax of the markers' block of "
            "the consistent P and of the actual error covariance of the filter used, the mean "
            "area 9π√det P_j of the markers' 3σ ellipses, the RMS of their position errors) "
            "and the NEES over all n coordinates against the filter's own P, with the "
            f"central {NEES_RUN_LEVEL:.0%} interval of χ²({d}) and the runs inside it (about "
            f"{NEES_RUN_LEVEL:.0%} for a consistent filter).")
    best = []
    frame = section.augmented
    for metric in ("cov_lambda_max", "landmark_cov_lambda_max"):
        values = pd.to_numeric(frame[f"{metric}_median"], errors="coerce").to_numpy(
            dtype=float, na_value=np.nan)
        if np.isfinite(values).any():
            best.append(f"{'pose' if metric == 'cov_lambda_max' else 'map'}: "
                        f"{frame['planner'].iloc[int(np.nanargmin(values))]}")
    if best:
        text += (" Smallest median λmax(P), " + "; ".join(best)
                 + " (the planner comparisons below say whether the differences are "
                 "significant).")
    return text


def _ablation_blocks(table: pd.DataFrame) -> list[Block]:
    rows = tuple(
        (str(r["contrast"]), f"{r['a']} − {r['b']}", str(r["metric"]), num(r["n_pairs"]),
         num(r["median_diff"]),
         "–" if _missing(r["ci_low"]) else f"[{num(r['ci_low'])}, {num(r['ci_high'])}]",
         num(r["signedrank_p"]), num(r["signedrank_p_holm"]))
        for r in table.to_dict("records"))
    return [
        Heading("Ablation", 2),
        Paragraph(
            "Which effect carries CRE's advantage: each contrast pairs two arms' runs by seed "
            "(the same initial path and noise) and gives the median of the paired differences "
            "A − B, its percentile bootstrap interval (pairs resampled) and the two-sided "
            "Wilcoxon signed-rank p, Holm-adjusted over this table. CRE − CG: process noise in "
            "the objective; CG − OG (V-aware filter): information about the final state rather "
            "than the state at the planning time; OG − OG (V-aware): OG's V-blind filter; "
            "replan on − off: online re-planning. \"Actual\" scores the error of the filter "
            "actually used."),
        Table(("contrast", "A − B", "metric", "pairs", "median A − B", "95 % CI", "p",
               "Holm p"), rows, "paired by seed over the ok runs", name="ablation"),
    ]


def _closest_ends(fit: pd.DataFrame, params: Sequence[Any]) -> str:
    """A sentence naming the points whose paths end closest to the paper's q(t_f)."""
    best = fit.sort_values("endpoint_rms", na_position="last", kind="stable").head(3)
    parts = []
    for r in best.to_dict("records"):
        values = ", ".join(f"{str(p).rsplit('.', 1)[-1]} = {r[p]}" for p in params)
        parts.append(f"{r['point']} ({values}: {num(r['endpoint_rms'])} m)")
    return "Closest ends: " + "; ".join(parts) + "." if parts else "No point has ok runs."


def _paper_fit_blocks(data: ReportData) -> list[Block]:
    fit = data.paper_fit
    params = [c for c in fit.columns if "." in str(c)]
    header = ("point", *(p.split(".")[-1] for p in params), "λmin CRE", "λmax CRE", "λmin OG",
              "λmax OG", "CRE/OG λmin", "CRE to marker [m]", "OG to marker [m]",
              "log-distance", "end distance [m]", "end rank")
    rows = tuple(
        (str(r["point"]), *(str(r[p]) for p in params), num(r["cre_lambda_min"]),
         num(r["cre_lambda_max"]), num(r["og_lambda_min"]), num(r["og_lambda_max"]),
         num(r["ratio"]), num(r["cre_marker_distance"]), num(r["og_marker_distance"]),
         num(r["lambda_log_rms"]), num(r["endpoint_rms"]), num(r["endpoint_rank"]))
        for r in fit.to_dict("records"))
    paper = ("paper", *("–" for _ in params), num(PAPER_TABLE1["cre"]["info_lambda_min"]),
             num(PAPER_TABLE1["cre"]["info_lambda_max"]),
             num(PAPER_TABLE1["og"]["info_lambda_min"]),
             num(PAPER_TABLE1["og"]["info_lambda_max"]),
             num(PAPER_TABLE1["cre"]["info_lambda_min"] / PAPER_TABLE1["og"]["info_lambda_min"]),
             "–", "–", "0", "0", "–")
    blocks: list[Block] = [
        Heading("Paper fit: which assumptions reproduce Table I", 2),
        Paragraph(
            "Per grid point, the medians over the ok runs of λmin and λmax of P⁻¹(t_f) "
            "(consistent) for CRE and OG, their ratio, the median final distance of each "
            "planner to the nearest marker, and two distances to the paper's Table I: the "
            "log-distance, the root mean square of ln(ours / paper) over the four eigenvalues "
            "(0: a perfect match; ln 2 = 0.69: a factor of two on average), which ranks the "
            "points, and the end distance, the root mean square over the two planners of the "
            "distance between our median final position and the paper's q(t_f), which "
            "ranks them again (end rank 1: the closest end). Closest by the log-distance "
            "first; the paper's row last."),
        Table(header, (*rows, paper), "sorted by the log-distance", name="paper_fit"),
        Paragraph(_closest_ends(fit, params)),
    ]
    blocks.extend(Image(f.path, f.caption, f.files) for f in data.paper_fit_figures)
    study = data.endpoint_study
    if not study.empty:
        blocks.append(Heading("Paths that end where the paper's do", 3))
        blocks.append(Paragraph(
            "Under the folder's base assumptions (its scenario without the grid): the best J "
            "at t0 over the pre-planning NLP's local optima, and the best J of a path that ends "
            "at the paper's final position (the same NLP with the path's end fixed), from the "
            "same starts."))
        notes = sorted({str(n) for n in study.get("note", ()) if n})
        blocks.extend(Paragraph(f"Note: {n}.") for n in notes)
        blocks.append(Table(
            ("planner", "path ends at", "best J", "best J ending there", "ratio"),
            tuple((str(r["planner"]), str(r["ends_at"]), num(r["best_J"]),
                   num(r["best_J_ending_there"]), num(r["ratio"]))
                  for r in study.to_dict("records")), name="endpoints"))
    return blocks


def document(data: ReportData) -> list[Block]:
    """The report's blocks, in reading order."""
    blocks: list[Block] = [Heading(f"sensectl report: {data.name}", 1)]
    blocks.append(Paragraph(f"Results folder: {data.root}. Planners: {', '.join(data.planners)}."
                            + (f" Swept parameters: {', '.join(data.grid_params)}."
                               if data.grid_params else "")))
    blocks.append(Paragraph(_provenance(data)))
    if data.environments:
        blocks.append(Paragraph(environments_sentence(data.environments)))
    blocks.append(Heading("Runs", 2))
    blocks.append(_frame_table(data.counts, "runs per status"))
    if data.not_ok.empty:
        blocks.append(Paragraph("Every run ended ok."))
    else:
        blocks.append(Paragraph(f"{len(data.not_ok)} run(s) did not end ok and are left out of "
                                "every statistic:"))
        blocks.append(_frame_table(data.not_ok))
    blocks.extend(_conventions(sorted({d for s in data.sections for d in _dims(s.nees, "dim")})))
    if data.has_grid:
        blocks.append(Heading("Parameter grid", 2))
        blocks.append(Paragraph(
            "The paper conjectures that OG degrades as the actuation noise grows. Per grid "
            "point: each planner's median, and per pair the median difference with its "
            "Holm-adjusted rank-sum p in brackets."))
        for metric in _metrics(data):
            blocks.append(Heading(METRIC_LABELS[metric], 3))
            blocks.append(_grid_overview(data, metric))
        blocks.extend(Image(f.path, f.caption, f.files) for f in data.trends)
    if not data.ablation.empty:
        blocks.extend(_ablation_blocks(data.ablation))
    if not data.paper_fit.empty:
        blocks.extend(_paper_fit_blocks(data))
    for section in data.sections:
        blocks.extend(_section_blocks(section, 2))
    manifest = {k: v for k, v in data.manifest.items() if k != "scenario"}
    if manifest:
        blocks.append(Heading("Provenance (manifest.json)", 2))
        blocks.append(Table(("entry", "value"), tuple(flatten(manifest))))
    scenario = data.manifest.get("scenario")
    if isinstance(scenario, Mapping) and scenario:
        blocks.append(Heading("Scenario (resolved)", 2))
        blocks.append(Table(("parameter", "value"), tuple(flatten(scenario))))
    return blocks


# ---------------------------------------------------------------------------------------------
# Markdown


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: Iterable[Block]) -> str:
    """GitHub-flavoured Markdown; images link to their files (relative paths)."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"{'#' * b.level} {b.text}")
        elif isinstance(b, Paragraph):
            if b.text:
                out.append(b.text)
        elif isinstance(b, Table):
            lines = ["| " + " | ".join(_md_cell(h) for h in b.header) + " |",
                     "|" + "|".join("---" for _ in b.header) + "|"]
            lines.extend("| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows)
            if b.caption:
                lines.append("")
                lines.append(f"*{b.caption}*")
            out.append("\n".join(lines))
        else:
            files = _files_text(b, lambda label, rel: f"[{label}]({rel})")
            out.append(f"![{Path(b.path).stem}]({b.path})\n\n*{b.caption}*"
                       + (f"\n\n{files}" if files else ""))
    return "\n\n".join(out) + "\n"


def _files_text(image: Image, link: Callable[[str, str], str]) -> str:
    """"Files: pdf · svg · data (csv)" with each name a link (relative to the report folder)."""
    if not image.files:
        return ""
    links = []
    for rel in image.files:
        path = Path(rel)
        folder = path.parent.relative_to(Path(image.path).parent).as_posix()
        label = path.suffix.lstrip(".") if folder == "." else f"{folder}/{path.name}"
        links.append(link("data (csv)" if label == "csv" else label, rel))
    return "Files: " + " · ".join(links)


# ---------------------------------------------------------------------------------------------
# HTML

# The page is laid out for a 1400 px window: the tables wrap their headers (and long text) to
# fit it (tests/integration/test_report_browser.py checks that nothing scrolls sideways).
_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 1.5em auto;
       max-width: 1320px; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { border-bottom: 2px solid #444; } h2 { border-bottom: 1px solid #bbb; margin-top: 2em; }
p { max-width: 75em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.8em; max-width: 100%; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.4em; text-align: right; }
th { background: #f0f0f0; vertical-align: bottom; } td { vertical-align: top; }
.n { white-space: nowrap; }
td:first-child, th:first-child { text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
table.text td { overflow-wrap: anywhere; text-align: left; }
table.text td:first-child { white-space: nowrap; }
caption { caption-side: bottom; font-style: italic; text-align: left; padding-top: 0.3em; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-style: italic; font-size: 0.9em; max-width: 75em; }
.files { font-size: 0.85em; font-style: normal; }
"""
#: Tables whose cells are long text (the manifest, the scenario): they wrap, numbers do not.
TEXT_TABLE_HEADERS: tuple[tuple[str, ...], ...] = (("entry", "value"), ("parameter", "value"))
_MIME = {".png": "image/png", ".svg": "image/svg+xml"}


#: A number (or interval) of a cell: kept on one line; a cell wraps only between them.
_UNBREAKABLE = re.compile(r"\[[^\]]*\]|\([^)]*\)|[^\s\[(]+")


def _html_cell(text: str) -> str:
    """A cell's text, escaped, with each number and each bracketed interval unbreakable: a
    wide table wraps "0.041 [0.040, 0.042]" between the median and its interval, never inside
    one."""
    out, end = [], 0
    for match in _UNBREAKABLE.finditer(text):
        out.append(html.escape(text[end:match.start()]))
        piece = match.group()
        out.append(f'<span class="n">{html.escape(piece)}</span>' if " " in piece
                   else html.escape(piece))
        end = match.end()
    out.append(html.escape(text[end:]))
    return "".join(out)


def to_html(blocks: Iterable[Block], title: str, report_dir: Path) -> str:
    """A self-contained HTML page: inline CSS, images read from ``report_dir`` and embedded
    (PNG or SVG as base64); the figures' other files are linked (relative paths)."""
    esc = html.escape
    body: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f"<h{b.level}>{esc(b.text)}</h{b.level}>")
        elif isinstance(b, Paragraph):
            if b.text:
                body.append(f"<p>{esc(b.text)}</p>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{esc(h)}</th>" for h in b.header)
            rows = "".join("<tr>" + "".join(f"<td>{_html_cell(c)}</td>" for c in row) + "</tr>"
                           for row in b.rows)
            caption = f"<caption>{esc(b.caption)}</caption>" if b.caption else ""
            kind = ' class="text"' if b.header in TEXT_TABLE_HEADERS else ""
            body.append(f"<table{kind}>{caption}<thead><tr>{head}</tr></thead>"
                        f"<tbody>{rows}</tbody></table>")
        else:
            mime = _MIME[Path(b.path).suffix]
            data = base64.b64encode((report_dir / b.path).read_bytes()).decode("ascii")
            files = _files_text(b, lambda label, rel: f'<a href="{esc(rel)}">{esc(label)}</a>')
            files_html = f' <span class="files">{files}</span>' if files else ""
            body.append(f'<figure><img alt="{esc(b.caption)}" src="data:{mime};base64,{data}">'
                        f"<figcaption>{esc(b.caption)}{files_html}</figcaption></figure>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{esc(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")


# ---------------------------------------------------------------------------------------------
# JSON


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars as Python ones, non-finite floats and NA as ``None``."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, pd.DataFrame):
        return [jsonable(r) for r in value.to_dict("records")]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        value = value.item()
    if _missing(value):
        return None
    return value


def _section_json(section: Section) -> dict[str, Any]:
    paper = ({p: PAPER_TABLE1[p] for p in section.table1["planner"] if p in PAPER_TABLE1}
             if section.table1_like else None)
    return {
        "point": section.point,
        "values": section.values,
        "table1_like": section.table1_like,
        "table1": section.table1,
        "paper_table1": paper,
        "describe": section.describe,
        "nees": section.nees,
        "augmented": section.augmented,
        "preplanning": section.preplanning,
        "comparisons": section.comparisons,
        "figures": [f.path for f in section.figures],
        "figure_files": {f.path: list(f.files) for f in section.figures},
        "tables": [f"tables/{t.name}.tex" for t in _section_blocks(section, 2)
                   if isinstance(t, Table) and t.name],
    }


def to_json(data: ReportData, paths: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every number of the report as JSON-able data (no NaN: ``None``)."""
    out: dict[str, Any] = {
        "name": data.name,
        "results_dir": data.root,
        "planners": list(data.planners),
        "metrics": list(_metrics(data)),
        "grid_params": list(data.grid_params),
        "counts": data.counts,
        "not_ok": data.not_ok,
        "sections": [_section_json(s) for s in data.sections],
        "ablation": data.ablation,
        "paper_fit": data.paper_fit,
        "endpoint_study": data.endpoint_study,
        "trend_figures": [f.path for f in data.trends],
        "trend_figure_files": {f.path: list(f.files) for f in data.trends},
        "conventions": {
            "cles": "P(a < b) + 0.5 P(a = b)",
            "rank_biserial": "2 cles - 1 = P(a < b) - P(a > b)",
            "ranksum_z": "scipy.stats.ranksums statistic of a: positive when a tends larger",
            "ranksum_p": "scipy.stats.mannwhitneyu two-sided, method auto",
            "signedrank": "scipy.stats.wilcoxon two-sided on seeds both planners have ok",
            "holm_family": "each test kind over every (metric, a, b, point) row",
            "bootstrap": f"percentile, {BOOTSTRAP_RESAMPLES} resamples, SeedSequence(0)",
            "ci_level": CI_LEVEL,
            "nees_level": NEES_LEVEL,
            "nees_run_level": NEES_RUN_LEVEL,
            "alpha": ALPHA,
        },
        "manifest": data.manifest,
        "numeric_environments": [{"id": i, "runs": n, "description": text}
                                 for i, n, text in data.environments],
    }
    if paths is not None:
        out["files"] = dict(paths)
    return dict(jsonable(out))


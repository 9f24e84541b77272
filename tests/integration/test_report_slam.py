"""The report of an active-SLAM folder: the augmented-state table, the map block's comparisons,
the landmarks in Fig. 1, and nothing of it for a folder that estimates no marker.

The synthetic folder extends :mod:`test_report`'s (four planners, six seeds, the results
contract written with pandas) by three estimated markers of five (n = 9): the map block's summary
columns with CRE's the most certain, the NEES drawn from chi2(9), and per run a time series with
the markers' truth, estimates and filter covariances. One real folder (a small
``scenarios/active-slam.toml``, two seeds) checks the same on the simulator's own files.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from matplotlib.lines import Line2D
from scipy import stats as sps
from test_report import SEEDS, plan, scenario, summary_row, timeseries, write_results

from sensectl import palette, results
from sensectl.report import build_report, figures, stats
from sensectl.report.stats import (
    HEADLINE_METRICS,
    LANDMARK_METRICS,
    METRIC_LABELS,
    NEES_LEVEL,
    NEES_RUN_LEVEL,
    STATS_COLUMNS,
    holm,
)
from sensectl.runresult import timeseries_columns

ROOT = Path(__file__).resolve().parents[2]
PLANNERS = ("cre", "og", "cg", "random")
POSITIONS = [[0.0, 1.0], [0.0, -1.0], [-6.0, 2.5], [-3.0, -2.5], [2.0, 2.0]]
ESTIMATED = (2, 3, 4)  # 0-based marker indices
N_STATE = 3 + 2 * len(ESTIMATED)
#: The synthetic map block: CRE's the most certain (the levels of its λmax [m²]), OG's the worst.
MAP_LEVEL = {"cre": 0.004, "og": 0.02, "cg": 0.008, "random": 0.012}
#: stats.csv writes floats that round-trip (allow for the last digit).
CSV_RTOL = 1e-12
#: The 3σ ellipse drawn is a polygon of ELLIPSE_SAMPLES - 1 sides inscribed in the ellipse:
#: its area is the ellipse's times (m / 2π) sin(2π / m), exactly up to rounding.
AREA_RTOL = 1e-9
#: Figures of a section with estimated markers (no grid).
SLAM_FIGURES = ("fig1", "landmarks_seed", "lambda_min_seed", "lambda_min_band", "fig2",
                "fig2_actual", "fig2_map")


def marker_truth(seed: int) -> np.ndarray:
    """The seed's true positions of the estimated markers, shape (3, 2) [m]."""
    rng = np.random.default_rng(np.random.SeedSequence([11, seed]))
    return np.asarray(POSITIONS, float)[list(ESTIMATED)] + rng.normal(0.0, 0.3, (3, 2))


def slam_summary_row(planner: str, seed: int, rng: np.random.Generator) -> dict[str, Any]:
    row = summary_row(planner, seed, 1.0, rng)
    lam = MAP_LEVEL[planner] * float(np.exp(rng.normal(0.0, 0.1)))
    row.update(state_dim=N_STATE, nees=float(rng.chisquare(N_STATE)),
               landmark_cov_lambda_max=lam, filter_landmark_cov_lambda_max=lam,
               actual_landmark_cov_lambda_max=(20.0 if planner == "og" else 1.0) * lam,
               landmark_area_3sigma=9.0 * math.pi * 0.6 * lam,
               landmark_err_rms=math.sqrt(lam) * float(np.exp(rng.normal(0.0, 0.2))),
               landmark_err_max=2.0 * math.sqrt(lam))
    if row["status"] != "ok":
        row.update(landmark_cov_lambda_max=math.nan, nees=math.nan)
    return row


def slam_timeseries(seed: int, planner: str) -> pd.DataFrame:
    """:func:`test_report.timeseries` with the estimated markers' columns: the truth constant,
    the estimate converging to it, the covariance shrinking from the prior to a tilted ellipse
    (each marker and planner its own)."""
    base = timeseries(seed, planner)
    cols = timeseries_columns(5, ESTIMATED)
    out = base.reindex(columns=list(cols), fill_value=0.0)
    shrink = np.exp(-base["t"].to_numpy(float))
    truth = marker_truth(seed)
    for k, i in enumerate(ESTIMATED):
        j = i + 1
        scale = MAP_LEVEL[planner] * (1.0 + 0.3 * k)
        out[f"marker_{j}_x"] = truth[k, 0]
        out[f"marker_{j}_y"] = truth[k, 1]
        out[f"marker_{j}_x_hat"] = truth[k, 0] + (0.3 + 0.05 * k) * shrink + 0.02
        out[f"marker_{j}_y_hat"] = truth[k, 1] - 0.2 * shrink - 0.01 * k
        out[f"marker_{j}_P_xx"] = 1.0 * shrink + scale * 2.0
        out[f"marker_{j}_P_xy"] = 0.1 * shrink + scale * 0.7
        out[f"marker_{j}_P_yy"] = 1.0 * shrink + scale
    return out


def write_slam_results(root: Path) -> Path:
    rng = np.random.default_rng(np.random.SeedSequence(8))
    rows = []
    for planner in PLANNERS:
        for seed in SEEDS:
            row = slam_summary_row(planner, seed, rng)
            run = results.run_dir(root, planner, seed, None)
            results.atomic_write_parquet(run / results.TIMESERIES, slam_timeseries(seed, planner))
            results.atomic_write_parquet(run / results.PLAN, plan(planner))
            results.atomic_write_json(run / results.RUN_SUMMARY, row)
            rows.append(row)
    results.atomic_write_parquet(root / results.SUMMARY, pd.DataFrame(rows))
    scen = scenario(None, PLANNERS)
    scen["markers"] = {"positions": POSITIONS, "noise": [[0.01, 0.0025]] * 5, "scale": 1.0,
                       "model": "range_bearing",
                       "estimated": [i in ESTIMATED for i in range(5)], "prior": [1.0]}
    results.atomic_write_json(root / results.MANIFEST, {
        "schema_version": results.SCHEMA_VERSION, "sensectl_version": "0.1.0",
        "git": {"commit": "0" * 40, "dirty": False}, "scenario": scen})
    return root


@pytest.fixture(scope="module")
def slam(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """(results folder, ReportOutput of ``build_report(folder, "json")``)."""
    root = write_slam_results(tmp_path_factory.mktemp("slam"))
    return root, build_report(root, "json")


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """:mod:`test_report`'s folder: no estimated marker."""
    root = write_results(tmp_path_factory.mktemp("plain"), grid=False)
    return root, build_report(root, "json")


def _ok(root: Path) -> pd.DataFrame:
    summary = pd.read_parquet(root / results.SUMMARY)
    return summary[summary["status"] == "ok"]


def _stats_rows(root: Path) -> list[dict[str, str]]:
    with (root / "report" / "stats.csv").open() as fh:
        return list(csv.DictReader(fh))


def _section_text(md: str, heading: str) -> str:
    """The Markdown below ``### heading`` up to the next heading."""
    start = md.index(f"### {heading}\n")
    end = md.find("\n#", start + 4)
    return md[start:end if end >= 0 else len(md)]


# --- the augmented-state table ---------------------------------------------------------------


def test_augmented_table_gives_each_blocks_medians_and_the_nees_in_n_dimensions(slam) -> None:
    root, out = slam
    (section,) = out.data["sections"]
    table = {r["planner"]: r for r in section["augmented"]}
    assert list(table) == list(PLANNERS)
    ok = _ok(root)
    tail = (1.0 - NEES_RUN_LEVEL) / 2.0
    low, high = sps.chi2.ppf([tail, 1.0 - tail], N_STATE)
    for planner, row in table.items():
        runs = ok[ok["planner"] == planner]
        assert row["n"] == len(runs) and row["state_dim"] == N_STATE
        for metric in ("cov_lambda_max", "info_lambda_min", *LANDMARK_METRICS, "nees"):
            values = runs[metric].dropna().to_numpy(float)
            q25, med, q75 = np.quantile(values, [0.25, 0.5, 0.75])
            assert row[f"{metric}_median"] == pytest.approx(med, rel=1e-12), metric
            assert (row[f"{metric}_q25"], row[f"{metric}_q75"]) == pytest.approx((q25, q75))
        assert (row["nees_band_low"], row["nees_band_high"]) == pytest.approx((low, high))
        nees = runs["nees"].dropna().to_numpy(float)
        inside = int(((nees >= low) & (nees <= high)).sum())
        assert (row["nees_runs"], row["nees_inside"]) == (len(nees), inside)
        assert row["nees_fraction"] == pytest.approx(inside / len(nees))
    md = (root / "report" / "report.md").read_text()
    text = _section_text(md, "The augmented state")
    assert f"| NEES(tf) over n = {N_STATE} | {NEES_RUN_LEVEL:.0%} band of χ²({N_STATE}) |" in text
    assert "map: λmax(P(tf)) [m²], consistent" in text and "pose: λmin(P⁻¹(tf))" in text
    assert "Smallest median λmax(P), pose: " in text and "map: cre" in text
    cre = table["cre"]
    assert f"| {cre['nees_inside']}/{cre['nees_runs']} (" in text
    html = (root / "report" / "report.html").read_text()
    assert "<h3>The augmented state</h3>" in html
    tex = (root / "report" / "tables" / "augmented.tex").read_text()
    assert "map block (the estimated markers)" in tex and r"\chi^2(9)" in tex
    assert "augmented" in (root / "report" / "tables" / "tables.tex").read_text()


def test_nees_table_and_conventions_use_the_state_dimension(slam) -> None:
    root, out = slam
    (section,) = out.data["sections"]
    ok = _ok(root)
    tail = (1.0 - NEES_LEVEL) / 2.0
    for row in section["nees"]:
        n = int(ok[ok["planner"] == row["planner"]]["nees"].notna().sum())
        assert row["dim"] == N_STATE and row["n"] == n
        assert row["band_low"] == pytest.approx(sps.chi2.ppf(tail, N_STATE * n) / n)
        assert row["band_high"] == pytest.approx(sps.chi2.ppf(1.0 - tail, N_STATE * n) / n)
    md = (root / "report" / "report.md").read_text()
    assert f"| {NEES_LEVEL:.0%} band of χ²({N_STATE}n)/n |" in _section_text(md, "NEES consistency")
    assert f"follows χ²({N_STATE}n)" in md and "χ²(3n)" not in md


# --- comparisons -----------------------------------------------------------------------------


def test_map_block_is_compared_between_planners_paired_by_seed(slam) -> None:
    root, out = slam
    rows = _stats_rows(root)
    metrics = (*HEADLINE_METRICS, *LANDMARK_METRICS)
    pairs = len(PLANNERS) * (len(PLANNERS) - 1) // 2
    assert len(rows) == len(metrics) * pairs
    assert list(rows[0]) == list(STATS_COLUMNS)
    ok = _ok(root)
    for metric in (*LANDMARK_METRICS, "cov_lambda_max"):
        for other in PLANNERS[1:]:
            (row,) = [r for r in rows if (r["metric"], r["a"], r["b"]) == (metric, "cre", other)]
            paired = (ok[ok["planner"] == "cre"][["seed", metric]]
                      .merge(ok[ok["planner"] == other][["seed", metric]], on="seed")
                      .dropna())
            d = (paired[f"{metric}_x"] - paired[f"{metric}_y"]).to_numpy(float)
            want = sps.wilcoxon(d, zero_method="wilcox", alternative="two-sided", method="auto")
            assert int(row["n_pairs"]) == len(paired)
            assert float(row["signedrank_p"]) == pytest.approx(want.pvalue, rel=CSV_RTOL)
            assert float(row["signedrank_stat"]) == want.statistic
    # CRE's map is the most certain in every synthetic run: CLES 1 against OG
    (cre_og,) = [r for r in rows if (r["metric"], r["a"], r["b"])
                 == ("landmark_cov_lambda_max", "cre", "og")]
    assert float(cre_og["cles"]) == 1.0
    for test in ("ranksum", "signedrank"):  # Holm over every row, the map's among them
        raw = np.array([float(r[f"{test}_p"]) for r in rows])
        np.testing.assert_allclose([float(r[f"{test}_p_holm"]) for r in rows], holm(raw),
                                   rtol=CSV_RTOL)
    md = (root / "report" / "report.md").read_text()
    comparisons = _section_text(md, "Planner comparisons")
    for metric in LANDMARK_METRICS:
        for other in PLANNERS[1:]:
            assert f"| {metric} | cre | {other} |" in comparisons
    assert float(cre_og["median_diff"]) < 0.0 < float(cre_og["rank_biserial"])
    (section,) = out.data["sections"]
    assert {r["metric"] for r in section["comparisons"]} == set(metrics)
    tex = (root / "report" / "tables" / "comparisons.tex").read_text()
    assert r"$\lambda_{\max}(P_\mathrm{map}(t_f))$" in tex


# --- figures ---------------------------------------------------------------------------------


def _shoelace(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])))


def _polygon_factor() -> float:
    m = figures.ELLIPSE_SAMPLES - 1
    return m / (2.0 * math.pi) * math.sin(2.0 * math.pi / m)


def _check_landmark_rows(frame: pd.DataFrame, root: Path, planners: tuple[str, ...],
                         seed: int, numbers: tuple[int, ...]) -> None:
    """Every planner's true position, final estimate and 3σ ellipse of each estimated marker
    in a figure's data are those of its time series' last row (``fig1.csv``: series
    ``landmark_<i>_<role>``; ``landmarks_seed.csv``: column ``marker``, series ``<role>``)."""
    for planner in planners:
        ts = pd.read_parquet(results.run_dir(root, planner, seed, None) / results.TIMESERIES)
        last = ts.iloc[-1]
        for i in numbers:
            rows = frame[frame["planner"] == planner]
            if "marker" in rows:
                rows = rows[rows["marker"] == i]
                series = rows["series"]
            else:
                rows = rows[rows["series"].str.startswith(f"landmark_{i}_")]
                series = rows["series"].str.removeprefix(f"landmark_{i}_")
            truth, est, ring = (rows.loc[series == role, ["x", "y"]].to_numpy(float)
                                for role in ("true", "estimate", "ellipse"))
            np.testing.assert_allclose(truth, [[last[f"marker_{i}_x"], last[f"marker_{i}_y"]]])
            np.testing.assert_allclose(
                est, [[last[f"marker_{i}_x_hat"], last[f"marker_{i}_y_hat"]]])
            cov = np.array([[last[f"marker_{i}_P_xx"], last[f"marker_{i}_P_xy"]],
                            [last[f"marker_{i}_P_xy"], last[f"marker_{i}_P_yy"]]])
            assert len(ring) == figures.ELLIPSE_SAMPLES
            np.testing.assert_allclose(ring[0], ring[-1], atol=1e-12)  # closed
            np.testing.assert_allclose(ring[:-1].mean(axis=0), est[0], atol=1e-9)  # centred
            # on the 3σ ellipse: d' P^-1 d = 9 at every point, and its area 9π sqrt(det P)
            d = ring - est[0]
            np.testing.assert_allclose(np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d),
                                       figures.ELLIPSE_SIGMA**2, rtol=1e-9)
            area = figures.ELLIPSE_SIGMA**2 * math.pi * math.sqrt(np.linalg.det(cov))
            assert _shoelace(ring) == pytest.approx(area * _polygon_factor(), rel=AREA_RTOL)


def test_fig1_draws_each_landmark_with_its_final_3sigma_ellipse(slam) -> None:
    root, out = slam
    report = root / "report"
    assert {p.stem for p in (report / "figures").glob("*.png")} == set(SLAM_FIGURES)
    frame = pd.read_csv(report / "figures" / "fig1.csv")
    numbers = tuple(i + 1 for i in ESTIMATED)
    _check_landmark_rows(frame[frame["panel"] == "trajectory"], root, PLANNERS, 0, numbers)
    zoom = pd.read_csv(report / "figures" / "landmarks_seed.csv")
    assert set(zoom["marker"]) == set(numbers)
    _check_landmark_rows(zoom, root, PLANNERS, 0, numbers)
    md = (report / "report.md").read_text()
    assert "3σ ellipse (the filter's own P)" in md


def test_fig1_artists_known_markers_and_legend(slam) -> None:
    root, _ = slam
    traces = [figures.RunTrace(p, 0, pd.read_parquet(
        results.run_dir(root, p, 0, None) / results.TIMESERIES), plan(p)) for p in PLANNERS]
    plot = figures.fig1(traces, np.asarray(POSITIONS), 3, 7.0, "seed 0")
    axes = plot.figure.axes[:len(PLANNERS)]
    for ax, trace in zip(axes, traces, strict=True):
        triangles = [ln for ln in ax.lines if ln.get_marker() == "^"]
        (known,) = triangles  # the two anchors only: an estimated marker is drawn from its run
        np.testing.assert_array_equal(np.column_stack(known.get_data()), POSITIONS[:2])
        diamonds = [ln for ln in ax.lines if ln.get_marker() == "D"]
        crosses = [ln for ln in ax.lines if ln.get_marker() == "x"]
        rings = [ln for ln in ax.lines if len(ln.get_xdata()) == figures.ELLIPSE_SAMPLES]
        assert len(diamonds) == len(crosses) == len(rings) == len(ESTIMATED)
        colour = palette.planner_color(trace.planner)
        assert all(ln.get_color() == colour for ln in (*crosses, *rings))
    labels = [t.get_text() for legend in plot.figure.legends for t in legend.get_texts()]
    assert "estimated marker: true position" in labels and "known markers" in labels
    assert f"its final {figures.ELLIPSE_SIGMA:g}σ ellipse (filter)" in labels
    # without estimated markers: the legend and the markers as before
    plain = [figures.RunTrace(t.planner, 0, timeseries(0, t.planner), plan(t.planner))
             for t in traces]
    before = figures.fig1(plain, np.asarray(POSITIONS[:2]), 3, 7.0)
    labels = [t.get_text() for legend in before.figure.legends for t in legend.get_texts()]
    assert "markers" in labels and not any("estimated" in s for s in labels)
    assert not any(ln.get_marker() in ("D", "x") for ax in before.figure.axes for ln in ax.lines
                   if isinstance(ln, Line2D))


def test_ellipse_points_are_the_sigma_contour() -> None:
    cov = np.array([[0.04, 0.01], [0.01, 0.02]])
    ring = figures.ellipse_points([1.0, -2.0], cov, sigma=2.0, samples=9)
    d = ring - [1.0, -2.0]
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d), 4.0)
    np.testing.assert_allclose(ring[0], ring[-1], atol=1e-15)
    # a degenerate covariance (rounding below zero) collapses to a segment, not NaN
    flat = figures.ellipse_points([0.0, 0.0], [[1.0, 1.0], [1.0, 1.0 - 1e-17]])
    assert np.isfinite(flat).all()


# --- the statistics ---------------------------------------------------------------------------


def test_nees_checks_take_each_runs_state_dimension() -> None:
    values = [4.0, 12.0, np.nan, 30.0]
    dims = [3, 9, 9, 9]
    check = stats.nees_check(values, dims)
    tail = (1.0 - NEES_LEVEL) / 2.0
    assert check.n == 3 and check.mean == pytest.approx(46.0 / 3.0)
    assert (check.low, check.high) == pytest.approx(
        tuple(sps.chi2.ppf([tail, 1.0 - tail], 3 + 9 + 9) / 3))
    assert stats.nees_check(values[:2], 9) == stats.nees_check(values[:2], [9, 9])
    # per run: 4 in chi2(3)'s 95 % interval [0.216, 9.35], 12 in chi2(9)'s [2.70, 19.0], 30 not
    assert stats.nees_in_band(values, dims) == (2, 3)
    assert stats.nees_in_band([np.nan], [9]) == (0, 0)
    with pytest.raises(ValueError, match="shape"):
        stats.nees_in_band(values, dims[:2])


def test_landmarks_need_a_larger_state_and_a_finite_map_metric() -> None:
    frame = pd.DataFrame({"planner": ["cre", "og"], "seed": [0, 0], "state_dim": [9, 9],
                          "landmark_cov_lambda_max": [0.01, 0.02]})
    assert stats.has_landmarks(frame)
    assert stats.compared_metrics(frame) == (*HEADLINE_METRICS, *LANDMARK_METRICS)
    # a placeholder state_dim (0) or a folder that predates it: the pose's 3, no map
    assert not stats.has_landmarks(frame.assign(state_dim=0))
    assert not stats.has_landmarks(frame.drop(columns="state_dim"))
    assert not stats.has_landmarks(frame.assign(landmark_cov_lambda_max=np.nan))
    assert stats.compared_metrics(frame.assign(state_dim=3)) == HEADLINE_METRICS
    np.testing.assert_array_equal(stats.state_dims(frame.assign(state_dim=[np.nan, 0])), [3, 3])
    assert stats.augmented_table(frame.assign(state_dim=3), ("cre", "og")).empty


# --- a folder without estimated markers ------------------------------------------------------


def test_a_folder_without_estimated_markers_has_no_map_section(plain) -> None:
    root, out = plain
    report = root / "report"
    md = (report / "report.md").read_text()
    assert "The augmented state" not in md and "landmark" not in md
    assert "χ²(3n)/n" in md and "χ²(9" not in md
    (section,) = out.data["sections"]
    assert section["augmented"] == []
    assert all(r["dim"] == 3 for r in section["nees"])
    assert {r["metric"] for r in _stats_rows(root)} == set(HEADLINE_METRICS)
    assert not (report / "tables" / "augmented.tex").exists()
    stems = {p.stem for p in (report / "figures").glob("*.png")}
    assert "fig2_map" not in stems and "landmarks_seed" not in stems
    frame = pd.read_csv(report / "figures" / "fig1.csv")
    assert not frame["series"].str.startswith("landmark").any()
    json.dumps(out.data, allow_nan=False)


# --- a real folder ---------------------------------------------------------------------------

#: A small active-slam.toml (as tests/integration/test_active_slam.py's): coarser horizon and
#: step, law pre-planning; its numbers are not the study's.
_SMALL = {
    "horizon_steps": "40", "quadrature_nodes": "60", "preplan": '"law"',
    "preplan_iterations": "50", "period": "0.05", "dt": "0.05",
}


def _small_scenario(path: Path) -> Path:
    text = (ROOT / "scenarios" / "active-slam.toml").read_text()
    for key, value in _SMALL.items():
        text, n = re.subn(rf"(?m)^{key}\s*=\s*[^#\n]*", f"{key} = {value}  ", text)
        assert n == 1, key
    path.write_text(text)
    return path


def test_report_of_a_real_active_slam_sweep(tmp_path: Path) -> None:
    """The scenario's grid over the objective block, two seeds: every grid point gets the
    augmented-state table and the map block's tests, Fig. 1 the landmarks of the runs' files,
    the grid overview and the trends the map block's metrics."""
    from sensectl.scenario import load_scenario
    from sensectl.sweep import SweepRequest, run_sweep

    toml = _small_scenario(tmp_path / "active-slam-small.toml")
    outcome = run_sweep(load_scenario(toml), SweepRequest(
        out=tmp_path / "slam", seeds=(0, 1), jobs=1, record="first:1"))
    out = build_report(outcome.root, "json")
    root = outcome.root
    json.dumps(out.data, allow_nan=False)
    ok = _ok(root)
    rows = _stats_rows(root)
    sections = out.data["sections"]
    assert {s["point"] for s in sections} == set(ok["point"]) and len(sections) > 1
    md = (root / "report" / "report.md").read_text()
    assert md.count("### The augmented state") == len(sections)
    for section in sections:
        point = section["point"]
        runs = ok[ok["point"] == point]
        planners = tuple(dict.fromkeys(runs["planner"]))
        assert {r["planner"] for r in section["augmented"]} == set(planners)
        assert all(r["state_dim"] == N_STATE for r in section["augmented"])
        assert {r["metric"] for r in section["comparisons"]} >= set(LANDMARK_METRICS)
        assert {(r["a"], r["b"]) for r in rows if r["metric"] == "landmark_area_3sigma"
                and r["point"] == point} >= {("cre", p) for p in planners if p != "cre"}
        frame = pd.read_csv(root / "report" / "figures" / f"fig1_{point}.csv")
        for planner in planners:
            ts = pd.read_parquet(results.run_dir(root, planner, 0, point) / results.TIMESERIES)
            last = ts.iloc[-1]
            for i in (j + 1 for j in ESTIMATED):
                est = frame[(frame["planner"] == planner)
                            & (frame["series"] == f"landmark_{i}_estimate")]
                np.testing.assert_allclose(est[["x", "y"]].to_numpy(float),
                                           [[last[f"marker_{i}_x_hat"], last[f"marker_{i}_y_hat"]]])
    assert f"χ²({N_STATE}n)/n" in md and "## Parameter grid" in md
    tables = {p.name for p in (root / "report" / "tables").iterdir()}
    for metric in LANDMARK_METRICS:
        assert f"### {METRIC_LABELS[metric]}" in md and f"grid_{metric}.tex" in tables
        assert (root / "report" / "figures" / f"trend_{metric}.png").stat().st_size > 0

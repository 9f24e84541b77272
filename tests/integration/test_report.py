"""The report from a synthetic results folder written per the results contract.

The folder is made with pandas and :mod:`sensectl.results` (no simulator): three planners, six
seeds, one diverged and one timed-out run; once without and once with a one-parameter grid.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from sensectl import results
from sensectl.report import ReportError, build_report
from sensectl.report.stats import HEADLINE_METRICS, PAPER_TABLE1, STATS_COLUMNS, holm
from sensectl.runresult import SUMMARY_COLUMNS, plan_columns, timeseries_columns

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: stats.csv holds floats as pandas writes them (repr round-trips; allow for the last digit).
CSV_RTOL = 1e-12
#: Spline evaluation is a few flops per point: only rounding separates it from exact.
SPLINE_ATOL = 1e-12
#: A real figure with axes, lines and text is tens of kB; an empty canvas is a few kB.
MIN_PNG_BYTES = 10_000
PLANNERS = ("cre", "og", "random")
SEEDS = range(6)
SCALES = (0.3, 1.0, 3.0)
N_CTRL, DEGREE = 6, 3
#: Runs that do not end ok: (planner, seed) -> (status, reason).
NOT_OK = {("og", 4): ("diverged", "non-finite covariance at t = 3.2 s"),
          ("random", 5): ("timeout", "time cap 60 s reached")}
#: Figures and LaTeX tables of each grid point (suffix _<point> on a grid).
SECTION_FIGURES = ("fig1", "lambda_min_seed", "lambda_min_band", "fig2", "fig2_actual")
SECTION_TABLES = ("table1", "medians", "preplanning", "nees", "comparisons")
#: Medians of the synthetic cov_lambda_max per planner: CRE best, OG worst (as in Fig. 2).
LEVEL = {"cre": 0.02, "og": 0.08, "random": 0.05}


def scenario(sweep: dict[str, list[float]] | None,
             planners: tuple[str, ...] = PLANNERS) -> dict[str, Any]:
    """A resolved scenario with the paper's Table I set-up."""
    out: dict[str, Any] = {
        "name": "synthetic", "seed": 2018, "seeds": len(SEEDS), "planners": list(planners),
        "robot": {"wheel_radius": 0.1, "wheel_base": 0.5, "speed": 1.0},
        "markers": {"positions": [[0.0, 1.0], [0.0, -1.0]], "noise": [0.9, 0.9], "scale": 1.0},
        "actuation": {"noise": [0.9, 0.9], "scale": 1.0},
        "initial": {"state": [-10.0, 0.0, 0.0], "estimate": [-10.4, -0.5, -0.3],
                    "covariance": [0.16, 0.16, 0.16]},
        "path": {"control_points": N_CTRL, "degree": DEGREE, "energy": 15.46,
                 "energy_weight": [0.01, 0.01], "initial": "straight"},
        "simulation": {"dt": 0.01},
    }
    if sweep:
        out["sweep"] = sweep
    return out


def summary_row(planner: str, seed: int, scale: float, rng: np.random.Generator) -> dict:
    row: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS, 0.0)
    status, reason = NOT_OK.get((planner, seed), ("ok", ""))
    growth = scale if planner == "og" else 1.0  # OG degrades with the actuation noise
    lam_max = LEVEL.get(planner, 0.06) * growth * float(np.exp(rng.normal(0.0, 0.2)))
    row.update(planner=planner, seed=seed, status=status, reason=reason, t_final=10.9,
               energy=15.46, x=-2.5, y=-3.0, theta=-1.0, x_hat=-2.504, y_hat=-2.99,
               theta_hat=-1.001, err_x=-0.004, err_y=0.01, err_theta=-0.001,
               info_lambda_min=1.0 / lam_max, info_lambda_max=8.0 / lam_max,
               cov_lambda_max=lam_max, cov_trace=1.6 * lam_max,
               filter_info_lambda_min=1.0 / lam_max * (5.0 if planner == "og" else 1.0),
               filter_info_lambda_max=9.0 / lam_max, filter_cov_lambda_max=lam_max,
               filter_cov_trace=1.6 * lam_max, actual_cov_lambda_max=1.2 * lam_max,
               actual_cov_trace=2.0 * lam_max, nees=float(rng.chisquare(3)),
               iterations=1090, wall_s=float(1.0 + rng.random()), ms_per_iteration=1.0)
    if status != "ok":
        row.update(cov_lambda_max=math.nan, cov_trace=math.nan, nees=math.nan)
    return row


def timeseries(seed: int, planner: str) -> pd.DataFrame:
    cols = timeseries_columns(2)
    t = np.linspace(0.0, 5.0, 51)
    bend = {"cre": -0.4, "og": -0.2, "random": 0.1}.get(planner, -0.3)
    x, y = -10.0 + t, bend * t**2 / 5.0
    data = {c: np.zeros_like(t) for c in cols}
    data.update(t=t, s=t / 5.0, x=x, y=y, theta=np.arctan2(2 * bend * t / 5.0, 1.0),
                x_hat=x - 0.4 * np.exp(-t), y_hat=y - 0.5 * np.exp(-t), theta_hat=-0.3 * np.exp(-t),
                info_lambda_min=6.25 + (3.0 + seed) * t, info_lambda_max=6.25 + 20.0 * t,
                filter_info_lambda_min=6.25 + (3.0 + seed) * t * (3.0 if planner == "og" else 1.0),
                filter_info_lambda_max=6.25 + 30.0 * t)
    return pd.DataFrame(data, columns=list(cols))


def plan(planner: str) -> pd.DataFrame:
    cols = plan_columns(N_CTRL)
    t = np.array([0.0, 0.0, 0.0, 1.0, 2.0, 3.0])
    rows = []
    for k, tk in enumerate(t):
        ctrl_x = np.linspace(-10.0, -4.0, N_CTRL)
        ctrl_y = (0.0 if planner == "random" else 0.2 * k) * np.sin(np.linspace(0, np.pi, N_CTRL))
        row = dict.fromkeys(cols, 0.0)
        row.update(t=tk)
        row.update({f"ctrl_x_{j + 1}": ctrl_x[j] for j in range(N_CTRL)})
        row.update({f"ctrl_y_{j + 1}": ctrl_y[j] for j in range(N_CTRL)})
        rows.append(row)
    return pd.DataFrame(rows, columns=list(cols))


def write_results(root: Path, grid: bool, planners: tuple[str, ...] = PLANNERS,
                  scales: tuple[float, ...] = SCALES, param: str = "actuation.scale") -> Path:
    """A results folder per the contract; with ``grid``, ``param`` over ``scales`` (the
    synthetic runs follow the value as OG's growth factor whatever the parameter)."""
    rng = np.random.default_rng(np.random.SeedSequence(7))
    sweep = {param: list(scales)} if grid else None
    points = [(f"p{i:03d}", s) for i, s in enumerate(scales)] if grid else [(None, 1.0)]
    rows = []
    for point, scale in points:
        for planner in planners:
            for seed in SEEDS:
                row = summary_row(planner, seed, scale, rng)
                if point is not None:
                    row.update({"point": point, param: scale})
                run = results.run_dir(root, planner, seed, point)
                results.atomic_write_parquet(run / results.TIMESERIES, timeseries(seed, planner))
                results.atomic_write_parquet(run / results.PLAN, plan(planner))
                results.atomic_write_json(run / results.RUN_SUMMARY, row)
                rows.append(row)
    results.atomic_write_parquet(root / results.SUMMARY, pd.DataFrame(rows))
    results.atomic_write_json(root / results.MANIFEST, {
        "schema_version": results.SCHEMA_VERSION, "sensectl_version": "0.1.0",
        "git": {"commit": "0" * 40, "dirty": False}, "scenario": scenario(sweep, planners)})
    return root


def _build(tmp_path_factory: pytest.TempPathFactory, grid: bool):
    root = write_results(tmp_path_factory.mktemp("grid" if grid else "single"), grid)
    return grid, root, build_report(root, "json")


@pytest.fixture(scope="module")
def built_single(tmp_path_factory: pytest.TempPathFactory):
    return _build(tmp_path_factory, grid=False)


@pytest.fixture(scope="module")
def built_grid(tmp_path_factory: pytest.TempPathFactory):
    return _build(tmp_path_factory, grid=True)


@pytest.fixture(params=["single", "grid"])
def built(request: pytest.FixtureRequest):
    """(grid?, results folder, ReportOutput of ``build_report(folder, "json")``)."""
    return request.getfixturevalue(f"built_{request.param}")


def test_every_file_is_written(built) -> None:
    grid, root, out = built
    report = root / "report"
    for name in ("report.md", "report.html", "report.json", "stats.csv"):
        assert (report / name).stat().st_size > 0, name
    assert out.path == report / "report.json"
    assert json.loads(out.path.read_text()) == json.loads(json.dumps(out.data))
    pngs = sorted((report / "figures").glob("*.png"))
    suffixes = [f"_p{i:03d}" for i in range(len(SCALES))] if grid else [""]
    expected = {f"{stem}{s}.png" for stem in SECTION_FIGURES for s in suffixes}
    if grid:
        expected |= {f"trend_{m}.png" for m in HEADLINE_METRICS}
    assert {p.name for p in pngs} == expected
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == PNG_MAGIC, png.name
        assert len(data) > MIN_PNG_BYTES, png.name
        assert png.with_suffix(".csv").stat().st_size > 0, f"no data beside {png.name}"
    assert not list((report / "figures").glob("*.pdf")), "vector formats only when asked"
    tables = {p.name for p in (report / "tables").glob("*.tex")}
    expected_tables = {f"{t}{s}.tex" for t in SECTION_TABLES for s in suffixes} | {"tables.tex"}
    if grid:
        expected_tables |= {f"grid_{m}.tex" for m in HEADLINE_METRICS}
    assert tables == expected_tables
    assert not list(root.glob(".report-*")), "temporary folders left behind"


def test_markdown_links_every_figure_and_html_embeds_them(built) -> None:
    _, root, _ = built
    report = root / "report"
    md = (report / "report.md").read_text()
    html = (report / "report.html").read_text()
    pngs = sorted(p.relative_to(report).as_posix() for p in (report / "figures").glob("*.png"))
    for rel in pngs:
        assert f"]({rel})" in md
    assert html.count('src="data:image/png;base64,') == len(pngs)
    assert 'src="figures/' not in html and "<link" not in html


def test_failed_runs_are_listed_and_left_out(built) -> None:
    grid, root, out = built
    md = (root / "report" / "report.md").read_text()
    for (planner, seed), (status, reason) in NOT_OK.items():
        assert reason in md
        listed = [r for r in out.data["not_ok"] if r["planner"] == planner and r["seed"] == seed]
        assert len(listed) == (len(SCALES) if grid else 1)
        assert all(r["status"] == status and r["reason"] == reason for r in listed)
    for section in out.data["sections"]:
        n = {r["planner"]: r["n"] for r in section["describe"]}
        assert n == {"cre": len(SEEDS), "og": len(SEEDS) - 1, "random": len(SEEDS) - 1}


def test_stats_csv_has_one_row_per_metric_pair_point(built) -> None:
    grid, root, _ = built
    with (root / "report" / "stats.csv").open() as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        header = reader.fieldnames
    grid_cols = ["point", "actuation.scale"] if grid else []
    assert header == [*grid_cols, *STATS_COLUMNS]
    n_points = len(SCALES) if grid else 1
    assert len(rows) == len(HEADLINE_METRICS) * 3 * n_points
    # og has seed 4 missing, random seed 5: cre-og pairs on 5 seeds, og-random on 4.
    pairs = {(r["a"], r["b"]): int(r["n_pairs"]) for r in rows if r["metric"] == "cov_trace"}
    assert pairs == {("cre", "og"): 5, ("cre", "random"): 5, ("og", "random"): 4}
    # Holm over the whole family of each test kind: every row of the file at once
    for test in ("ranksum", "signedrank"):
        raw = np.array([float(r[f"{test}_p"]) for r in rows])
        adjusted = np.array([float(r[f"{test}_p_holm"]) for r in rows])
        np.testing.assert_allclose(adjusted, holm(raw), rtol=CSV_RTOL)


def test_json_carries_p_values_and_effect_sizes(built) -> None:
    grid, _, out = built
    json.dumps(out.data, allow_nan=False)  # no NaN anywhere
    rows = [r for s in out.data["sections"] for r in s["comparisons"]]
    assert rows and all(r["ranksum_p_holm"] is not None for r in rows)
    for key in ("ranksum_p", "ranksum_p_holm", "signedrank_p", "signedrank_p_holm", "cles",
                "rank_biserial", "ci_low", "ci_high"):
        assert all(isinstance(r[key], float) for r in rows), key
    # CRE's consistent lambda_max is about 4x smaller than OG's in every run: CLES = 1.
    cre_og = [r for r in rows if r["metric"] == "cov_lambda_max" and r["a"] == "cre"
              and r["b"] == "og"]
    if grid:
        cre_og = cre_og[1:]  # at actuation.scale 0.3 OG's growth factor overlaps CRE
    assert all(r["cles"] == 1.0 and r["rank_biserial"] == 1.0 for r in cre_og)
    assert all(r["median_diff"] < 0 for r in cre_og)


def test_paper_values_stand_beside_table1_like_points(built) -> None:
    grid, root, out = built
    like = {s["point"]: s["table1_like"] for s in out.data["sections"]}
    assert like == ({"p000": False, "p001": True, "p002": False} if grid else {None: True})
    md = (root / "report" / "report.md").read_text()
    assert md.count("| og (paper) |") == 1 and "| 62.6 | 566 |" in md
    for s in out.data["sections"]:
        if s["table1_like"]:
            assert s["paper_table1"]["og"]["info_lambda_min"] == 22.16


def test_rebuild_is_deterministic_and_replaces_the_folder(built_single, tmp_path: Path) -> None:
    _, root, _ = built_single
    copy = shutil.copytree(root, tmp_path / "copy")
    before = {p.relative_to(copy): p.read_bytes() for p in (copy / "report").rglob("*")
              if p.is_file()}
    stale = copy / "report" / "figures" / "stale.png"
    stale.write_bytes(b"old")
    out = build_report(copy, "html")
    after = {p.relative_to(copy): p.read_bytes() for p in (copy / "report").rglob("*")
             if p.is_file()}
    assert out.path == copy / "report" / "report.html"
    assert not stale.exists()
    assert set(before) == set(after)
    # byte-identical apart from the folder's own path, which the report names
    for rel, data in before.items():
        assert after[rel].replace(str(copy).encode(), str(root).encode()) == data, rel
    assert not list(copy.glob(".report-*")), "temporary folders left behind"


def test_folder_without_results_is_a_report_error(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="no results"):
        build_report(tmp_path)
    with pytest.raises(ReportError, match="not a results folder"):
        build_report(tmp_path / "missing")
    with pytest.raises(ReportError, match="unknown format"):
        build_report(tmp_path, "pdf")


def test_report_of_a_real_quick_sweep(tmp_path: Path) -> None:
    """End to end on the real simulator: scenarios/quick.toml, one seed, no recordings.

    One run per planner is also the tiny-n case on real data: every test and interval is
    undefined (None in JSON) and nothing crashes.
    """
    from sensectl.scenario import load_scenario
    from sensectl.sweep import SweepRequest, run_sweep

    quick = Path(__file__).resolve().parents[2] / "scenarios" / "quick.toml"
    outcome = run_sweep(load_scenario(quick),
                        SweepRequest(out=tmp_path / "quick", seeds=(0,), jobs=2, record=False))
    out = build_report(outcome.root, "json")
    report = outcome.root / "report"
    # one seed: no band over seeds
    assert {p.name for p in (report / "figures").glob("*.png")} == {
        "fig1.png", "lambda_min_seed.png", "fig2.png", "fig2_actual.png"}
    assert all(p.stat().st_size > MIN_PNG_BYTES for p in (report / "figures").glob("*.png"))
    json.dumps(out.data, allow_nan=False)
    (section,) = out.data["sections"]
    assert section["table1_like"] is False  # quick.toml's budget is 4, not the paper's 15.46
    ok = outcome.summary[outcome.summary["status"] == "ok"].set_index("planner")
    assert {r["planner"] for r in section["table1"]} == set(ok.index)
    for row in section["table1"]:
        assert row["info_lambda_min"] == ok.at[row["planner"], "info_lambda_min"]
        assert row["seed"] == 0
    assert len(section["comparisons"]) == len(HEADLINE_METRICS) * 3
    for row in section["comparisons"]:
        assert row["n_a"] == row["n_b"] == 1 and row["n_pairs"] == 1
        assert row["ranksum_p"] is None and row["signedrank_p"] is None and row["cles"] is None
        assert row["median_diff"] is not None


def test_plan_splines_are_clamped_b_splines_of_the_plan_rows() -> None:
    from sensectl.core.bspline import clamped_uniform_knots, greville
    from sensectl.report.figures import plan_splines, spline_curve

    roles = plan_splines(plan("cre"))
    assert list(roles) == ["initial", "start", "final"]
    assert plan_splines(plan("random")).keys() == {"initial"}  # never changes: drawn once
    ctrl = roles["final"]
    curve = spline_curve(ctrl, DEGREE)
    np.testing.assert_allclose(curve[[0, -1]], ctrl[[0, -1]], atol=SPLINE_ATOL)  # clamped ends
    # control points on a line at the Greville abscissae reproduce that line (linear precision)
    xi = greville(clamped_uniform_knots(N_CTRL, DEGREE), DEGREE)
    line = np.column_stack([-10.0 + 6.0 * xi, 2.0 * xi])
    pts = spline_curve(line, DEGREE, samples=7)
    s = np.linspace(0.0, 1.0, 7)
    np.testing.assert_allclose(pts, np.column_stack([-10.0 + 6.0 * s, 2.0 * s]), atol=SPLINE_ATOL)


def test_only_a_grid_over_unstated_assumptions_gets_the_paper_fit(built) -> None:
    """Fig. 2's grid over the noise scale is not an assumption study."""
    _, root, out = built
    assert "## Paper fit" not in (root / "report" / "report.md").read_text()
    assert not out.data["paper_fit"] and not out.data["endpoint_study"]


def test_grid_over_an_unstated_assumption_gets_the_paper_fit_section(tmp_path: Path) -> None:
    root = write_results(tmp_path / "fit", grid=True, scales=(0.05, 0.1, 0.2),
                         param="robot.wheel_radius", planners=("cre", "og"))
    out = build_report(root, "json")
    md = (root / "report" / "report.md").read_text()
    assert (root / "report" / "figures" / "paper_fit_paths.png").stat().st_size > MIN_PNG_BYTES
    for table in ("paper_fit", "endpoints"):
        assert (root / "report" / "tables" / f"{table}.tex").stat().st_size > 0
    fit = out.data["paper_fit"]
    assert {r["point"] for r in fit} == {"p000", "p001", "p002"}
    distances = [r["lambda_log_rms"] for r in fit]
    assert distances == sorted(distances), "closest to the paper first"
    # every synthetic run ends at (-2.5, -3.0)
    ends = [math.hypot(PAPER_TABLE1[p]["x"] + 2.5, PAPER_TABLE1[p]["y"] + 3.0)
            for p in ("cre", "og")]
    rms = math.sqrt((ends[0] ** 2 + ends[1] ** 2) / 2.0)
    assert all(r["endpoint_rms"] == pytest.approx(rms, rel=CSV_RTOL) for r in fit)
    assert "## Paper fit" in md and "| paper |" in md
    study = out.data["endpoint_study"]
    assert {(r["planner"], r["ends_at"]) for r in study} == {
        (a, f"the paper's {b} q(t_f)") for a in ("cre", "og") for b in ("cre", "og")}
    assert all(r["best_J_ending_there"] > 0 and r["best_J"] > 0 for r in study)
    assert all(r["ratio"] == r["best_J_ending_there"] / r["best_J"] for r in study)


def test_a_folder_with_cre_and_cg_gets_the_ablation_section(tmp_path: Path) -> None:
    root = write_results(tmp_path / "abl", grid=False, planners=("cre", "cg", "og"))
    out = build_report(root, "json")
    table = out.data["ablation"]
    assert {r["contrast"] for r in table} == {"process noise in the objective"}
    assert {r["metric"] for r in table} == {"λmin(P⁻¹(t_f)), consistent",
                                            "λmax(P(t_f)) [m², rad²], consistent"}
    assert all(r["n_pairs"] == len(SEEDS) for r in table)
    md = (root / "report" / "report.md").read_text()
    assert "## Ablation" in md and "| CRE − CG |" in md
    assert (root / "report" / "tables" / "ablation.tex").stat().st_size > 0
    assert not built_without_cg_has_ablation(tmp_path)


def built_without_cg_has_ablation(tmp_path: Path) -> bool:
    out = build_report(write_results(tmp_path / "no_cg", grid=False), "json")
    return bool(out.data["ablation"])


def test_the_paper_fit_ranks_the_points_by_their_ends_too() -> None:
    """Two rankings: the eigenvalues' log-distance orders the table, the end rank says whose
    paths end nearest the paper's q(t_f) (here the other point)."""
    from sensectl.report.paper_fit import paper_fit_table

    rows = []
    for point, scale, shift in (("p000", 2.0, 0.0), ("p001", 1.0, 5.0)):
        for planner in ("cre", "og"):
            paper = PAPER_TABLE1[planner]
            rows.append({"point": point, "planner": planner, "robot.wheel_radius": scale,
                         "info_lambda_min": scale * paper["info_lambda_min"],
                         "info_lambda_max": scale * paper["info_lambda_max"],
                         "x": paper["x"] + shift, "y": paper["y"]})
    fit = paper_fit_table(pd.DataFrame(rows), ("robot.wheel_radius",), np.array([[0.0, 1.0]]))
    assert list(fit["point"]) == ["p001", "p000"]  # p001's eigenvalues are the paper's
    assert dict(zip(fit["point"], fit["endpoint_rank"], strict=True)) == {"p000": 1.0,
                                                                         "p001": 2.0}
    assert fit.set_index("point").at["p001", "endpoint_rms"] == pytest.approx(5.0)

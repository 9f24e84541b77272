"""The report's paper outputs: figures in vector formats at a paper's widths with their data,
and the LaTeX tables (checked by a parser always, compiled when a LaTeX engine is installed).

The results folder is the synthetic one of ``test_report`` (Table I set-up, three planners, six
seeds, two runs not ok), reported once with every format at both named widths.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from matplotlib.text import Text
from test_report import PLANNERS, SEEDS, write_results

from sensectl import palette
from sensectl.report import FigureOptions, ReportError, build_report, figures, latex, stats
from sensectl.report.blocks import Table, TexTable

#: CSV floats round-trip through pandas' repr: allow the last digit.
CSV_RTOL = 1e-12
#: A LaTeX table may overflow its column by this much before it counts (TeX's own \hfuzz).
HFUZZ_PT = 0.1
#: Seconds a pdflatex run of every table may take (it takes ~0.5 s).
LATEX_TIMEOUT_S = 120
ALL_FORMATS = ("png", "pdf", "svg")
SECTION_FIGURES = ("fig1", "lambda_min_seed", "lambda_min_band", "fig2", "fig2_actual")


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """(results folder, report data) of ``--figures png,pdf,svg --figure-width column,page``."""
    root = write_results(tmp_path_factory.mktemp("paper"), grid=False)
    out = build_report(root, "json", figure_formats="png,pdf,svg", figure_width="column,page")
    return root, out.data


def _png_size(path: Path) -> tuple[int, int]:
    width, height = struct.unpack(">II", path.read_bytes()[16:24])
    return width, height


# --- figures ---------------------------------------------------------------------------------


def test_every_figure_in_every_format_at_both_widths(paper) -> None:
    root, data = paper
    fig_dir = root / "report" / "figures"
    for stem in SECTION_FIGURES:
        for folder, inches in ((fig_dir, 3.5), (fig_dir / "page", 7.0)):
            for fmt in ALL_FORMATS:
                assert (folder / f"{stem}.{fmt}").stat().st_size > 0, (folder, stem, fmt)
            width, _ = _png_size(folder / f"{stem}.png")
            assert width == round(inches * figures.DPI), (stem, folder)
            pdf = (folder / f"{stem}.pdf").read_bytes()
            box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
            assert box and float(box.group(1)) == pytest.approx(72 * inches), stem
            svg = (folder / f"{stem}.svg").read_text()
            assert re.search(rf'<svg[^>]* width="{72 * inches:g}pt"', svg), stem
        assert (fig_dir / f"{stem}.csv").exists()
        assert not (fig_dir / "page" / f"{stem}.csv").exists()  # the data once
    (section,) = data["sections"]
    shown = section["figures"]
    assert shown == [f"figures/{s}.png" for s in SECTION_FIGURES]
    assert "figures/page/fig1.pdf" in section["figure_files"]["figures/fig1.png"]


def test_vector_formats_embed_their_fonts(paper) -> None:
    root, _ = paper
    for pdf in (root / "report" / "figures").rglob("*.pdf"):
        data = pdf.read_bytes()
        assert b"/FontFile2" in data, f"{pdf.name}: no embedded TrueType font"
        assert b"/Subtype /Type3" not in data, f"{pdf.name}: Type 3 fonts (pdf.fonttype 3)"
        assert b"/CreationDate" not in data, f"{pdf.name}: dated (not reproducible)"
    for svg in (root / "report" / "figures").rglob("*.svg"):
        text = svg.read_text()
        assert "<text" not in text, f"{svg.name}: text left to the viewer's fonts"
        assert re.search(r'<path id="DejaVuSans(-Bold|-Oblique)?-[0-9a-f]+"', text), svg.name


def _sizes(plot: figures.Plot) -> set[float]:
    return {float(t.get_fontsize()) for t in plot.figure.findobj(Text) if t.get_text().strip()}


@pytest.mark.parametrize("width", [3.5, 7.0])
def test_text_has_the_same_point_sizes_at_every_width(width: float) -> None:
    frame = pd.DataFrame({"planner": np.repeat(PLANNERS, 4), "seed": np.tile(range(4), 3),
                          "cov_lambda_max": np.linspace(0.01, 0.2, 12),
                          "cov_trace": np.linspace(0.02, 0.3, 12)})
    allowed = {float(figures.RC[k]) for k in ("font.size", "xtick.labelsize", "legend.fontsize",
                                             "figure.titlesize")}
    box = figures.box_figure(frame, PLANNERS, ("cov_lambda_max", "cov_trace"), width)
    band = figures.lambda_band_figure(
        figures.lambda_band([(p, 0, pd.DataFrame({"t": [0.0, 1.0], "info_lambda_min": [1, 2]}))
                             for p in PLANNERS]), PLANNERS, width)
    for plot in (box, band):
        assert _sizes(plot) <= allowed
        assert plot.figure.get_size_inches()[0] == pytest.approx(width)


def test_each_figure_draws_its_planners_in_their_palette_colours(paper) -> None:
    frame = pd.DataFrame({"planner": ["cre", "og", "og_v"], "seed": [0, 0, 0],
                          "cov_lambda_max": [0.1, 0.2, 0.3], "cov_trace": [0.2, 0.3, 0.4]})
    plot = figures.box_figure(frame, ("cre", "og", "og_v"), ("cov_lambda_max",), 3.5)
    ax = plot.figure.axes[0]
    dots = [line for line in ax.lines if line.get_marker() == "o"]
    assert [line.get_color() for line in dots] == [
        palette.planner_color(p) for p in ("cre", "og", "og_v")]


def test_csv_beside_each_figure_holds_what_it_draws(paper) -> None:
    root, data = paper
    fig_dir = root / "report" / "figures"
    ok = pd.read_parquet(root / "summary.parquet").query("status == 'ok'")
    box = pd.read_csv(fig_dir / "fig2.csv")
    assert list(box.columns) == ["metric", "planner", "seed", "value"]
    for metric in ("cov_lambda_max", "cov_trace"):
        drawn = box[box["metric"] == metric].set_index(["planner", "seed"])["value"]
        want = ok.set_index(["planner", "seed"])[metric]
        pd.testing.assert_series_equal(drawn.sort_index(), want.sort_index(), check_names=False,
                                       rtol=CSV_RTOL)
    # the band's last point is the median over the runs of each one's final lambda_min
    band = pd.read_csv(fig_dir / "lambda_min_band.csv")
    for planner in PLANNERS:
        final = []
        for seed in ok.loc[ok["planner"] == planner, "seed"]:
            run = root / "runs" / planner / f"seed-{seed}" / "timeseries.parquet"
            final.append(pd.read_parquet(run)["info_lambda_min"].iloc[-1])
        last = band[(band["planner"] == planner) & (band["tau"] == 1.0)].iloc[0]
        assert last["n"] == len(final)
        assert last["median"] == pytest.approx(float(np.median(final)), rel=CSV_RTOL)
    seed_fig = pd.read_csv(fig_dir / "lambda_min_seed.csv")
    assert set(seed_fig["seed"]) == {0} and set(seed_fig["planner"]) == set(PLANNERS)
    fig1 = pd.read_csv(fig_dir / "fig1.csv")
    assert set(fig1["panel"]) == {"trajectory", "error", "lambda_min"}


def test_trend_data_are_medians_with_the_stats_bootstrap() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(11))
    rows = [{"planner": p, "actuation.scale": scale, "seed": k,
             "cov_trace": scale * (1.0 + i) * float(np.exp(rng.normal(0.0, 0.3)))}
            for i, p in enumerate(PLANNERS) for scale in (0.3, 1.0, 3.0) for k in range(8)]
    frame = pd.DataFrame(rows)
    plot = figures.trend_figure(frame, PLANNERS, "cov_trace", "actuation.scale", 3.5)
    table = plot.data
    assert len(table) == 3 * len(PLANNERS)
    for rec in table.to_dict("records"):
        runs = frame[(frame["planner"] == rec["planner"])
                     & (frame["actuation.scale"] == rec["actuation.scale"])]["cov_trace"]
        assert rec["n"] == len(runs) == 8
        assert rec["median"] == float(np.median(runs))
        assert (rec["ci_low"], rec["ci_high"]) == stats.bootstrap_median_ci(runs)
        assert rec["ci_low"] <= rec["median"] <= rec["ci_high"]
    # drawn: one error bar per planner and grid point, in the planner's colour
    (ax,) = [a for a in plot.figure.axes if a.get_visible()]
    colours = {line.get_color() for line in ax.lines}
    assert colours == {palette.planner_color(p) for p in PLANNERS}


def test_every_format_shares_the_png_layout_and_is_reproducible(tmp_path: Path) -> None:
    frame = pd.DataFrame({"planner": np.repeat(PLANNERS, 5), "seed": np.tile(range(5), 3),
                          "cov_lambda_max": np.linspace(0.01, 0.2, 15),
                          "cov_trace": np.linspace(0.02, 0.3, 15)})

    def build() -> figures.Plot:
        return figures.box_figure(frame, PLANNERS, ("cov_lambda_max", "cov_trace"), 3.5)

    figures.save(build().figure, tmp_path / "alone.png")  # as `--figures png` writes it
    outputs = []
    for k in range(2):  # as `--figures png,pdf,svg` writes them
        figures.save_all(build().figure, [tmp_path / f"{k}.{fmt}" for fmt in ALL_FORMATS])
        outputs.append({fmt: (tmp_path / f"{k}.{fmt}").read_bytes() for fmt in ALL_FORMATS})
    assert outputs[0] == outputs[1], "not reproducible"
    assert outputs[0]["png"] == (tmp_path / "alone.png").read_bytes(), "another layout"
    # without the PNG the layout is Agg's all the same: the SVG is the one written beside it
    figures.save_all(build().figure, [tmp_path / "v.pdf", tmp_path / "v.svg"])
    assert (tmp_path / "v.svg").read_bytes() == outputs[0]["svg"]
    assert (tmp_path / "v.pdf").read_bytes() == outputs[0]["pdf"]


def test_the_shown_format_is_png_else_svg() -> None:
    parse = FigureOptions.parse
    assert parse("png,pdf,svg").shown == "png"
    assert (parse("svg").shown, parse("svg").written) == ("svg", ("svg",))
    assert (parse("pdf").shown, parse("pdf").written) == ("png", ("png", "pdf"))  # shown: PNG
    assert parse("svg,pdf").written == ("pdf", "svg")
    assert [w.inches for w in parse("png", "column,page,4.5in").widths] == [3.5, 7.0, 4.5]


def test_bad_figure_options_are_report_errors(tmp_path: Path) -> None:
    root = write_results(tmp_path / "bad", grid=False)
    for formats, width, message in (("png,gif", "page", "figure formats"),
                                    ("png", "1", "between 2 and 20 inches"),
                                    ("png", "column,3.5", "repeat"),
                                    ("png", "half", r"column \(3.5 in\), page \(7 in\)")):
        with pytest.raises(ReportError, match=message):
            build_report(root, figure_formats=formats, figure_width=width)
    assert not (root / "report").exists(), "nothing written on a bad option"


# --- LaTeX tables ----------------------------------------------------------------------------

_TOKEN = re.compile(r"\\begin\{tabular\}|\\end\{tabular\}|\\\\|&|\\multicolumn\{(\d+)\}")


def check_table(source: str) -> list[list[str]]:
    """Parse one exported table and assert it is well formed; return its body rows' cells.

    Checks: ASCII only; balanced braces and math shifts; environments closed in order; the
    booktabs rules in order; every row of the outer tabular fills its columns (multicolumn
    spans counted); every ``\\num{}`` holds a number; no unescaped special character.
    """
    assert source.isascii(), "not ASCII"
    plain = re.sub(r"(?m)^%.*$", "", source)  # the comment line
    plain = plain.replace("\\\\", " ")  # row ends
    plain = re.sub(r"\\[{}$%&#_ ,]", "", plain)  # escaped specials, spaces
    depth = 0
    for ch in plain:
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0, "unbalanced braces"
    assert depth == 0, "unbalanced braces"
    assert plain.count("$") % 2 == 0, "unbalanced $"
    text = re.sub(r"\$[^$]*\$", "", plain)
    assert not re.search(r"[#%_^~]", text), "an unescaped special character in text"
    envs = []
    for kind, name in re.findall(r"\\(begin|end)\{([^}]*)\}", source):
        if kind == "begin":
            envs.append(name)
        else:
            assert envs and envs.pop() == name, f"\\end{{{name}}} closes the wrong environment"
    assert not envs
    for arg in re.findall(r"\\num\{([^}]*)\}", source):
        assert re.fullmatch(r"-?\d+(\.\d+)?(e[-+]?\d+)?", arg), f"\\num{{{arg}}}"
    spec = re.search(r"\\begin\{tabular\}\{@\{\}(l[rlc]*)@\{\}\}", source)
    assert spec, "no tabular column spec"
    ncols = len(spec.group(1))
    top, mid, bottom = (source.index(r) for r in (r"\toprule", r"\midrule", r"\bottomrule"))
    assert top < mid < bottom
    body = source[spec.end():source.rindex(r"\end{tabular}")]
    rows: list[list[str]] = []
    level, start = 0, 0
    cells: list[str] = []
    for m in _TOKEN.finditer(body):
        tok = m.group()
        if tok.startswith(r"\begin"):
            level += 1
        elif tok.startswith(r"\end"):
            level -= 1
        elif level == 0 and tok == "&":
            cells.append(body[start:m.start()])
            start = m.end()
        elif level == 0 and tok == "\\\\":
            cells.append(body[start:m.start()])
            start = m.end()
            width = sum(int(x.group(1)) if (x := re.search(r"\\multicolumn\{(\d+)\}", c))
                        else 1 for c in cells)
            assert width == ncols, f"a row spans {width} of {ncols} columns: {cells}"
            rows.append([re.sub(r"\\(toprule|midrule|cmidrule\(lr\)\{[\d-]+\})", "", c).strip()
                         for c in cells])
            cells = []
    assert level == 0 and not cells
    return rows


def _numbers(cell: str) -> list[str]:
    return re.findall(r"\\num\{([^}]*)\}", cell)


def _md_table(md: str, heading: str) -> list[list[str]]:
    """Body rows (cells) of the first Markdown table after the line starting with ``heading``."""
    table: list[str] = []
    for line in md[md.index(heading):].splitlines()[1:]:
        if line.startswith("|"):
            table.append(line)
        elif table:
            break
    return [[c.strip() for c in row.strip("| ").split(" | ")] for row in table[2:]]


def test_tables_are_booktabs_with_the_markdown_numbers(paper) -> None:
    root, data = paper
    tables = root / "report" / "tables"
    md = (root / "report" / "report.md").read_text()
    sources = {p.stem: p.read_text() for p in tables.glob("*.tex") if p.name != "tables.tex"}
    assert set(sources) == {"table1", "medians", "preplanning", "nees", "comparisons"}
    parsed = {name: check_table(src) for name, src in sources.items()}
    # Table I: our rows and the paper's, the same digits as the Markdown table
    md_rows = _md_table(md, "### Table I")
    tex_rows = parsed["table1"][2:]  # after the group row and the header
    assert [r[0] for r in tex_rows] == [r[0] for r in md_rows]
    assert any(r[0] == "og (paper)" for r in tex_rows)
    for md_row, tex_row in zip(md_rows, tex_rows, strict=True):
        want = [c for c in md_row[1:] if c != "–"]
        assert [n for c in tex_row[1:] for n in _numbers(c)] == want
    assert r"[\si{\milli\metre}]" in sources["table1"] and r"\cmidrule" in sources["table1"]
    # medians: metrics down, planners across, median and quartiles as in Markdown
    md_med = _md_table(md, "### Medians and interquartile ranges")
    tex_med = parsed["medians"][1:]
    for j, tex_row in enumerate(tex_med):
        for i, cell in enumerate(tex_row[1:]):
            med, lo, hi = _numbers(cell)
            assert md_med[i][2 + j] == f"{med} [{lo}, {hi}]"
    assert r"[\si{\metre}]" in sources["medians"] and r"[\si{\second}]" in sources["medians"]
    # comparisons: p, Holm p, CLES and the CI of each Markdown row
    md_cmp = _md_table(md, "### Planner comparisons")
    labels = [r[0] for r in parsed["comparisons"][2:] if len(r) == 1]  # a row per metric
    assert len(labels) == len(stats.HEADLINE_METRICS) and r"\lambda_{\max}" in labels[0]
    tex_cmp = [r for r in parsed["comparisons"][2:] if len(r) > 1]
    assert len(tex_cmp) == len(md_cmp) == 15
    for md_row, tex_row in zip(md_cmp, tex_cmp, strict=True):
        assert tex_row[:2] == md_row[1:3]  # a, b
        assert _numbers(tex_row[4]) == re.findall(r"-?[\d.]+(?:e[-+]\d+)?", md_row[7])  # CI
        assert [_numbers(tex_row[k]) for k in (5, 6, 7)] == [[md_row[k]] for k in (9, 10, 11)]
    assert "table*" in sources["comparisons"] and "booktabs" in sources["comparisons"]
    assert data["files"]["tables"][0].endswith("tables/table1.tex")


def test_any_table_block_exports_through_the_generic_conversion() -> None:
    block = Table(("arm", "Δλmin(P⁻¹) [95 % CI]", "p Holm"),
                  (("cre − cg_v", "1.5 [0.25, 2.5]", "0.0312"), ("og_v", "–", "1e-05")),
                  "paired by seed", name="ablation")
    source = latex.to_latex(block, "Ablation")
    rows = check_table(source)
    # the long header breaks over two lines, between the symbol and its bracket
    assert rows[0] == ["arm", latex.stacked([r"$\Delta \lambda_{\min}$($P^{-1}$)",
                                             r"[\num{95} \% CI]"]), "p Holm"]
    assert rows[1] == [r"cre $-$ cg\_v", r"\num{1.5} [\num{0.25}, \num{2.5}]", r"\num{0.0312}"]
    assert r"\caption{Ablation. Paired by seed.}" in source
    tex = TexTable(header=("a", "b"), groups=(("both", 3),))
    with pytest.raises(ValueError, match="groups"):
        latex.to_latex(Table(("a", "b"), (("1", "2"),), tex=tex), "t")


def test_the_parser_rejects_broken_tables() -> None:
    good = latex.to_latex(Table(("a", "λ"), (("1", "2"),), name="t"), "T")
    check_table(good)
    broken = {
        "a row end lost": good.replace(r" \\", "", 2),
        "an environment left open": good.replace(r"\end{table}", ""),
        "not a number": good.replace(r"\num{1}", r"\num{x}"),
        "an unescaped underscore": good.replace("a & ", "a_b & ", 1),
        "a brace left open": good.replace(r"\caption{T.}", r"\caption{T."),
        "a math shift lost": good.replace("$", "", 1),
        "not ASCII": good.replace("a & ", "å & ", 1),
    }
    for what, source in broken.items():
        assert source != good, what
        with pytest.raises(AssertionError):
            check_table(source)


#: What tables.tex needs from a TeX installation (Debian: texlive-latex-recommended for the
#: first three, texlive-science for siunitx).
LATEX_PACKAGES = ("booktabs.sty", "geometry.sty", "siunitx.sty")


def _latex_engine() -> tuple[str | None, list[str]]:
    """A LaTeX engine on PATH and the packages of :data:`LATEX_PACKAGES` it lacks."""
    engine = next((e for e in ("pdflatex", "lualatex", "xelatex") if shutil.which(e)), None)
    kpsewhich = shutil.which("kpsewhich")
    if engine is None or kpsewhich is None:
        return None, list(LATEX_PACKAGES)
    missing = [p for p in LATEX_PACKAGES
               if subprocess.run([kpsewhich, p], capture_output=True).returncode != 0]
    return engine, missing


def test_tables_compile_with_latex_and_fit_a_two_column_page(paper, tmp_path: Path) -> None:
    engine, missing = _latex_engine()
    if engine is None or missing:
        pytest.skip(f"no LaTeX engine with {', '.join(missing)} (pdflatex, lualatex or "
                    "xelatex): the parser checks above stand in; .ci/run installs texlive")
    root, _ = paper
    work = shutil.copytree(root / "report" / "tables", tmp_path / "tables")
    run = subprocess.run([engine, "-interaction=nonstopmode", "-halt-on-error", "tables.tex"],
                         cwd=work, capture_output=True, text=True, timeout=LATEX_TIMEOUT_S)
    log = (work / "tables.log").read_text(errors="replace")
    assert run.returncode == 0, log[-3000:]
    assert (work / "tables.pdf").stat().st_size > 0
    overfull = [float(x) for x in re.findall(r"Overfull \\hbox \(([\d.]+)pt too wide\)", log)]
    assert all(x <= HFUZZ_PT for x in overfull), f"tables wider than the page: {overfull}"
    assert "Missing character" not in log and "Undefined control sequence" not in log


@pytest.mark.slow
def test_reports_are_reproducible_in_every_format(paper, tmp_path: Path) -> None:
    root, _ = paper
    copy = shutil.copytree(root, tmp_path / "again")
    build_report(copy, "json", figure_formats="png,pdf,svg", figure_width="column,page")
    for path in (root / "report").rglob("*"):
        if path.is_file() and path.suffix in {".png", ".pdf", ".svg", ".csv", ".tex"}:
            again = copy / path.relative_to(root)
            assert again.read_bytes() == path.read_bytes(), path.relative_to(root)


def test_cli_report_takes_the_figure_options(tmp_path: Path) -> None:
    """``--figures svg --figure-width column``: SVG only, shown by the Markdown and the HTML."""
    from typer.testing import CliRunner

    from sensectl.cli import app

    root = write_results(tmp_path / "cli", grid=False)
    runner = CliRunner()
    result = runner.invoke(app, ["report", str(root), "--figures", "svg",
                                 "--figure-width", "column"])
    assert result.exit_code == 0, result.output
    report = root / "report"
    assert result.output.strip() == str(report / "report.md")
    assert not list(report.glob("figures/*.png")) and not (report / "figures" / "page").exists()
    assert "](figures/fig2.svg)" in (report / "report.md").read_text()
    page = (report / "report.html").read_text()
    assert page.count('src="data:image/svg+xml;base64,') == len(SECTION_FIGURES)
    assert '<svg' in (report / "figures" / "fig2.svg").read_text()[:400]
    for args, message in ((["--figures", "jpg"], "figure formats"),
                          (["--figure-width", "0.5"], "between 2 and 20")):
        bad = runner.invoke(app, ["report", str(root), *args])
        assert bad.exit_code == 2 and message in bad.output, bad.output
    assert len(SEEDS) >= 2  # the folder's seeds: the band over seeds is drawn

"""The HTML report in a real browser: headless Chromium at a 1,400-pixel-wide window.

A small script is added to a copy of the page; on ``load`` it measures the layout (the page's
scroll width, every element that scrolls or reaches past the window, every image's decoded
size) and writes the numbers into the DOM, which ``--dump-dom`` prints: no driver, no Node.
The report is the widest this repository writes: a grid with five planners (ten planner pairs in
every comparison and overview table); SVG figures are checked on a page of their own.
"""

from __future__ import annotations

import html
import json
import re
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from chromium import BASE_FLAGS, chromium, needs_chromium
from test_report import write_results

from sensectl.report import build_report, figures, render
from sensectl.report.blocks import Heading, Image

#: The window the report must fit without horizontal scrolling [CSS px].
WINDOW_WIDTH = 1400
#: Sub-pixel rounding of element boxes [CSS px].
LAYOUT_SLACK_PX = 1
#: Seconds Chromium may take (it takes ~1 s).
BROWSER_TIMEOUT_S = 90
#: Five planners: the four registered (``cg`` among them) and one unknown name.
PLANNERS = ("cre", "og", "random", "cg", "og_vaware")

_PROBE = """<script>
window.addEventListener("load", () => {
  const root = document.documentElement, limit = root.clientWidth;
  const scrolling = [], beyond = [];
  for (const el of document.body.querySelectorAll("*")) {
    const style = getComputedStyle(el);
    if (el.scrollWidth > el.clientWidth + SLACK && ["auto", "scroll"].includes(style.overflowX))
      scrolling.push(el.tagName + " " + el.scrollWidth + " > " + el.clientWidth);
    const box = el.getBoundingClientRect();
    if (box.width > 0 && box.right > limit + SLACK)
      beyond.push(el.tagName + " to " + Math.round(box.right) + ": " +
                  (el.textContent || "").slice(0, 60));
  }
  const out = {innerWidth: window.innerWidth, clientWidth: limit, scrollWidth: root.scrollWidth,
               scrolling: scrolling, beyond: beyond,
               images: Array.from(document.images, i => ({complete: i.complete,
                 width: i.naturalWidth, height: i.naturalHeight, src: i.src.slice(0, 30)}))};
  const pre = document.createElement("pre");
  pre.id = "sensectl-layout";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>""".replace("SLACK", str(LAYOUT_SLACK_PX))


def layout(page: Path, width: int = WINDOW_WIDTH) -> dict[str, Any]:
    """Open ``page`` (an HTML file) in headless Chromium at ``width`` px; return the probe's
    measurements (see :data:`_PROBE`)."""
    exe = chromium()
    assert exe is not None
    with tempfile.TemporaryDirectory(prefix="sensectl-chromium-") as tmp:
        probe = Path(tmp) / page.name
        probe.write_text(page.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"),
                         encoding="utf-8")
        run = subprocess.run(
            [exe, *BASE_FLAGS, "--disable-gpu", f"--user-data-dir={Path(tmp) / 'profile'}",
             f"--window-size={width},1000", "--virtual-time-budget=10000", "--dump-dom",
             probe.as_uri()],
            capture_output=True, text=True, timeout=BROWSER_TIMEOUT_S, check=False)
    found = re.search(r'<pre id="sensectl-layout">(.*?)</pre>', run.stdout, re.S)
    assert found, f"the probe did not run (exit {run.returncode}): {run.stderr[-2000:]}"
    return dict(json.loads(html.unescape(found.group(1))))


#: Grid points of the wide report (two: every table of a grid, fewer figures to draw).
SCALES = (0.3, 1.0)


@pytest.fixture(scope="module")
def wide_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_results(tmp_path_factory.mktemp("browser"), grid=True, planners=PLANNERS,
                         scales=SCALES)
    return build_report(root, "html").path


def _assert_fits(measured: dict[str, Any], images: int) -> None:
    assert measured["innerWidth"] == WINDOW_WIDTH
    assert measured["scrollWidth"] <= measured["clientWidth"], (
        f"the page scrolls sideways: {measured['scrollWidth']} px in a "
        f"{measured['clientWidth']} px window; wider than it: {measured['beyond'][:5]}")
    assert not measured["scrolling"], f"elements scroll sideways: {measured['scrolling'][:5]}"
    assert not measured["beyond"], f"elements reach past the window: {measured['beyond'][:5]}"
    assert len(measured["images"]) == images
    broken = [i for i in measured["images"] if not i["complete"] or i["width"] == 0]
    assert not broken, f"images that did not load: {broken}"


@needs_chromium
def test_html_report_fits_a_1400_px_window_and_every_image_loads(wide_report: Path) -> None:
    page = wide_report.read_text()
    images = page.count("<img ")
    assert images == len(SCALES) * 5 + 5  # five figures per grid point, five trends
    _assert_fits(layout(wide_report), images)


@needs_chromium
def test_svg_figures_load_too(tmp_path: Path) -> None:
    frame = pd.DataFrame({"planner": np.repeat(PLANNERS, 3), "seed": np.tile(range(3), 5),
                          "cov_lambda_max": np.linspace(0.01, 0.2, 15)})
    plot = figures.box_figure(frame, PLANNERS, ("cov_lambda_max",), 7.0)
    figures.save(plot.figure, tmp_path / "figures" / "box.svg")
    blocks = [Heading("svg", 1), Image("figures/box.svg", "a box plot", ("figures/box.csv",))]
    page = tmp_path / "page.html"
    page.write_text(render.to_html(blocks, "svg", tmp_path), encoding="utf-8")
    measured = layout(page)
    _assert_fits(measured, 1)
    assert measured["images"][0]["src"].startswith("data:image/svg+xml")
    assert measured["images"][0]["width"] == round(7.0 * 96)  # 7 in at CSS's 96 px per inch


@needs_chromium
def test_the_probe_sees_a_page_that_scrolls(tmp_path: Path) -> None:
    """The check can fail: a table too wide for the window, and a broken image."""
    page = tmp_path / "wide.html"
    cells = "".join(f"<td>{'x' * 30}&nbsp;{k}</td>" for k in range(60))
    page.write_text(f"<!DOCTYPE html><html><body><table><tr>{cells}</tr></table>"
                    '<img src="data:image/png;base64,AAAA"></body></html>')
    measured = layout(page)
    assert measured["scrollWidth"] > measured["clientWidth"]
    assert measured["beyond"]
    assert measured["images"][0]["width"] == 0

"""The planners' colours: fixed per registered planner, deterministic for any other name,
distinguishable under the three common colour-vision deficiencies, and the only source of the
report's and the recordings' planner colours.

Colour-vision deficiencies are simulated with Machado, Oliveira and Fernandes (2009), severity
1, in linear RGB; distances are CIE76 ΔE in CIELAB (D65).
"""

from __future__ import annotations

import ast
import itertools
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sensectl import palette
from sensectl.config import PLANNER_NAMES

PACKAGE = Path(__file__).resolve().parents[2] / "sensectl"
#: Smallest ΔE between two planner colours, under normal vision and each simulated deficiency.
#: ~2 is a just-noticeable difference; lines and dots of a figure need far more: Okabe-Ito's
#: hues give >= 16 here.
MIN_DELTA_E = 15.0
#: Smallest ΔE between a planner colour and the white of a figure (lines must stand out).
MIN_DELTA_E_WHITE = 25.0
#: Machado et al. (2009), severity 1.0: linear-RGB matrices.
CVD: dict[str, np.ndarray] = {
    "normal": np.eye(3),
    "protanopia": np.array([[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216],
                            [-0.003882, -0.048116, 1.051998]]),
    "deuteranopia": np.array([[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413],
                              [-0.011820, 0.042940, 0.968881]]),
    "tritanopia": np.array([[1.255528, -0.076749, -0.178779], [-0.078411, 0.930809, 0.147602],
                            [0.004733, 0.691367, 0.303900]]),
}


def _lab(rgb: tuple[int, int, int], matrix: np.ndarray) -> np.ndarray:
    c = np.asarray(rgb, float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    lin = np.clip(matrix @ lin, 0.0, 1.0)
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                    [0.0193, 0.1192, 0.9505]]) @ lin / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > 216 / 24389, np.cbrt(xyz), (24389 / 27 * xyz + 16) / 116)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def test_every_registered_planner_has_a_fixed_colour() -> None:
    missing = [p for p in PLANNER_NAMES if p not in palette.PLANNER_COLORS]
    assert not missing, (f"planners {missing} have no colour: add them to "
                         f"sensectl/palette.py PLANNER_COLORS (free hues: SPARE_COLORS)")
    colors = [palette.planner_color(p) for p in PLANNER_NAMES]
    assert len(set(colors)) == len(colors)
    assert palette.planner_color("cre") == palette.OKABE_ITO["bluish_green"]  # the paper's


def test_known_and_spare_colours_differ_under_colour_vision_deficiencies() -> None:
    colors = {**palette.PLANNER_COLORS, **{f"spare{i}": c
                                           for i, c in enumerate(palette.SPARE_COLORS)}}
    assert len(set(colors.values())) == len(colors)
    for name, matrix in CVD.items():
        labs = {p: _lab(palette.rgb(c), matrix) for p, c in colors.items()}
        for a, b in itertools.combinations(labs, 2):
            d = float(np.linalg.norm(labs[a] - labs[b]))
            assert d >= MIN_DELTA_E, f"{a} and {b} under {name}: ΔE {d:.1f}"
        white = _lab((255, 255, 255), matrix)
        for p, lab in labs.items():
            assert float(np.linalg.norm(lab - white)) >= MIN_DELTA_E_WHITE, (p, name)


def test_unknown_names_get_a_deterministic_colour_apart_from_the_known_ones() -> None:
    names = ["og_v", "cg_fast", "planner-7", "x"]
    colors = {n: palette.planner_color(n) for n in names}
    assert all(re.fullmatch(r"#[0-9A-F]{6}", c) for c in colors.values())
    assert all(c in palette.UNKNOWN_COLORS for c in colors.values())
    assert not set(palette.UNKNOWN_COLORS) & set(palette.PLANNER_COLORS.values())
    # the same in a fresh interpreter (no salted hash())
    code = ("from sensectl import palette; "
            f"print(','.join(palette.planner_color(n) for n in {names!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"PYTHONHASHSEED": "12345"}).stdout.strip()
    assert out.split(",") == [colors[n] for n in names]
    # the hash spreads names over the unknown colours
    many = {palette.planner_color(f"planner{i}") for i in range(50)}
    assert many == set(palette.UNKNOWN_COLORS)


def test_rgb_round_trip() -> None:
    assert palette.rgb("#D55E00") == (213, 94, 0)
    assert palette.planner_rgb("og") == (213, 94, 0)
    with pytest.raises(ValueError, match="RRGGBB"):
        palette.rgb("red")


def _colour_literals(path: Path) -> list[str]:
    """Colour-looking literals of a module: "#RRGGBB", "tab:..." and RGB triples of ints."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if re.fullmatch(r"#[0-9A-Fa-f]{6}|tab:\w+", node.value):
                found.append(node.value)
        elif isinstance(node, ast.Tuple) and len(node.elts) == 3 and all(
                isinstance(e, ast.Constant) and isinstance(e.value, int) and 0 <= e.value <= 255
                for e in node.elts):
            found.append(str(tuple(e.value for e in node.elts)))  # type: ignore[attr-defined]
    return found


@pytest.mark.parametrize("module", ["report/figures.py", "recording/rerun.py",
                                    "recording/mcap.py"])
def test_figures_and_recordings_take_their_colours_from_the_palette(module: str) -> None:
    path = PACKAGE / module
    assert "from sensectl import palette" in path.read_text()
    assert _colour_literals(path) == [], f"{module} defines colours of its own"

"""The colours of sensectl: one fixed colour per planner, shared by every report figure and every
recording (Rerun and Foxglove), and the colours of what the figures and recordings draw besides.

Planners take the hues of Okabe and Ito's colour-blind-safe palette (Okabe & Ito, "Color
Universal Design", 2008), matched to the paper's Fig. 2 where it has one (CRE green, OG red,
random blue). A registered planner has its entry in :data:`PLANNER_COLORS` (a test checks every
name of ``config.PLANNER_NAMES`` has one); the next planners to be registered take the hues left
in :data:`SPARE_COLORS`. Any other name gets a deterministic colour from
:data:`UNKNOWN_COLORS` (a hash of the name, stable across processes and machines), so a folder
written by a newer sensectl still draws.

The roles (truth, estimate, markers, ...) avoid the planners' hues: neutrals, plus Okabe-Ito's
gold in the recordings. The figures are drawn on white (``FIGURE_*``), the recordings on the
viewers' dark or light background (``RECORDING_*``, RGB 0-255).
"""

from __future__ import annotations

import hashlib

__all__ = [
    "LANDMARK_COLORS",
    "OKABE_ITO",
    "PLANNER_COLORS",
    "SPARE_COLORS",
    "UNKNOWN_COLORS",
    "planner_color",
    "planner_rgb",
    "rgb",
]

RGB = tuple[int, int, int]

#: Okabe & Ito's eight colours, as hex.
OKABE_ITO: dict[str, str] = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
}

#: The colour of every registered planner (``config.PLANNER_NAMES``).
PLANNER_COLORS: dict[str, str] = {
    "cre": OKABE_ITO["bluish_green"],  # the paper's Fig. 2: CRE green
    "og": OKABE_ITO["vermillion"],  # OG red
    "random": OKABE_ITO["blue"],  # random blue
    "cg": OKABE_ITO["reddish_purple"],  # constructibility Gramian
}
#: Okabe-Ito hues no planner has yet, for the next ones registered (orange first: an OG variant).
SPARE_COLORS: tuple[str, ...] = (OKABE_ITO["orange"], OKABE_ITO["sky_blue"])
#: Colours of names that are not registered: Paul Tol's "muted" colours that stay clear of the
#: hues above (indigo, wine, olive, rose, sand), picked by a hash of the name.
UNKNOWN_COLORS: tuple[str, ...] = ("#332288", "#882255", "#999933", "#CC6677", "#DDCC77")

# --- roles in the report's figures (white background) ------------------------------------------
#: The true trajectory (the paper's thick black line).
FIGURE_TRUTH = "#000000"
#: The estimated trajectory.
FIGURE_ESTIMATE = "#6E6E6E"
#: The initial guess and other context lines.
FIGURE_CONTEXT = "#A8A8A8"
#: The markers.
FIGURE_MARKER = "#333333"
#: The lines pairing the runs of one seed across planners (Fig. 2).
FIGURE_PAIRING = "#9A9A9A"
#: Grid lines, zero lines, box-plot medians.
FIGURE_GRID = "#CCCCCC"
FIGURE_ZERO = "#888888"
FIGURE_MEDIAN = "#000000"
#: Legend entries of what each planner draws in its own colour.
FIGURE_ANY_PLANNER = "#444444"

# --- roles in the recordings, RGB 0-255 ---------------------------------------------------------
# Legible on both themes of the viewers: Rerun's native viewer and Foxglove open dark, Rerun's
# web viewer follows the browser's setting (light in a headless Chromium). Mid greys and a dark
# gold keep a contrast of at least 2:1 on white and 3:1 on the dark background.
#: The true pose and trail; the consistent covariance's curves (it models the true noise).
RECORDING_TRUTH: RGB = (150, 150, 150)
#: The estimated pose and trail, the 3-sigma ellipse, the filter's own curves (Okabe-Ito's
#: yellow darkened to gold: the pure yellow vanishes on white).
RECORDING_ESTIMATE: RGB = (214, 178, 0)
#: The markers.
RECORDING_MARKER: RGB = (120, 120, 120)
#: The initial guess, the energy budget.
RECORDING_GREY: RGB = (100, 100, 100)
#: The error components x, y, theta (their own plot, where no planner colour appears).
RECORDING_ERRORS: tuple[RGB, RGB, RGB] = ((227, 119, 194), (23, 190, 207), (188, 189, 34))


def rgb(color: str) -> RGB:
    """``"#RRGGBB"`` as integers 0-255."""
    text = color.lstrip("#")
    if len(text) != 6:
        raise ValueError(f"not a #RRGGBB colour: {color!r}")
    return int(text[0:2], 16), int(text[2:4], 16), int(text[4:6], 16)


def planner_color(planner: str) -> str:
    """The planner's colour as ``"#RRGGBB"``: its fixed one, else a hash-picked unknown one."""
    fixed = PLANNER_COLORS.get(planner)
    if fixed is not None:
        return fixed
    digest = hashlib.blake2b(planner.encode("utf-8"), digest_size=8).digest()
    return UNKNOWN_COLORS[int.from_bytes(digest, "big") % len(UNKNOWN_COLORS)]


def planner_rgb(planner: str) -> RGB:
    """:func:`planner_color` as integers 0-255."""
    return rgb(planner_color(planner))


#: The colours (RGB 0-255) of the estimated landmarks in one run's recordings, the j-th
#: estimated marker taking the j-th (cycling): its true position, estimate, ellipse and plots.
#: Clear of the planners' hues (:data:`PLANNER_COLORS`, whose colour is the
#: plan's), the estimate's gold and the markers' grey, legible on a dark and a light background
#: (a contrast of at least 2:1 on white, 4:1 on black): tab10's cyan, purple, pink and olive.
LANDMARK_COLORS: tuple[tuple[int, int, int], ...] = (
    (23, 190, 207), (148, 103, 189), (227, 119, 194), (188, 189, 34),
)

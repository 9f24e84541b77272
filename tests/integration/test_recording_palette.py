"""The recordings draw each planner in its palette colour (the report's), read back with the
SDKs' own readers: Rerun's packed RGBA of the plan and the planner's prediction, Foxglove's line
colours of the planned and the final path.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from test_recording import _read_mcap, _read_rrd, synthetic_result

from sensectl import palette
from sensectl.recording.mcap import write_mcap
from sensectl.recording.rerun import write_rrd

#: Foxglove stores colours as float32 channels in [0, 1].
COLOR_ATOL = 1e-6
#: Steps of the synthetic runs (short: only the colours are read).
STEPS = 200


def _rgba(rgb: tuple[int, int, int], alpha: int = 255) -> int:
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | alpha


def _static_colors(batches: list, column: str) -> list[int]:
    return [c for b in batches if column in b.schema.names
            for row in b.column(column).to_pylist() for c in row]


@pytest.mark.parametrize("planner", ["cre", "og", "og_unregistered"])
def test_recordings_draw_the_planner_in_its_palette_colour(tmp_path: Path, planner: str) -> None:
    result = synthetic_result(n_steps=STEPS, planner=planner)
    rgb = palette.planner_rgb(planner)
    write_rrd(result, tmp_path / "r.rrd", {"scenario": "colours"})
    data = _read_rrd(tmp_path / "r.rrd")
    # the plan's path and (translucent) control polygon; the preplanned and the final path
    plan = _static_colors(data["/map/plan"], "LineStrips2D:colors")
    assert plan == [_rgba(rgb), _rgba(rgb, 110)]
    assert _static_colors(data["/map/plan"], "Points2D:colors") == [_rgba(rgb)]
    paths = _static_colors(data["/map/paths"], "LineStrips2D:colors")
    assert paths[1:] == [_rgba(rgb, 140), _rgba(rgb)]
    predicted = data.get("/plots/info_lambda_min/predicted")
    if predicted is not None:
        assert _static_colors(predicted, "SeriesLines:colors") == [_rgba(rgb)]
    energy = _static_colors(data["/plots/energy/spent"], "SeriesLines:colors")
    assert energy == [_rgba(rgb), _rgba(palette.RECORDING_GREY)]  # spent, the budget
    truth = _static_colors(data["/map/truth"], "LineStrips2D:colors")
    assert truth == [_rgba(palette.RECORDING_TRUTH)] and truth != [_rgba(rgb)]

    write_mcap(result, tmp_path / "r.mcap", {"scenario": "colours"})
    _, messages, _ = _read_mcap(tmp_path / "r.mcap")
    (_, scene_map), = messages["/map"]
    entities = {e.id: e for e in scene_map.entities}
    for name in ("path/final", "path/preplanned"):
        color = entities[name].lines[0].color
        assert (color.r, color.g, color.b) == pytest.approx([c / 255 for c in rgb],
                                                            abs=COLOR_ATOL), name
    _, first_scene = messages["/scene"][0]
    spline = next(e for e in first_scene.entities if e.id == "plan/spline")
    assert spline.lines[0].color.r == pytest.approx(rgb[0] / 255, abs=COLOR_ATOL)

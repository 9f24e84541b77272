"""The range-bearing sensor: a compound of two rows per marker (range, and the world-frame or
robot-frame bearing), its noise the diagonal of the marker's 2 x 2 block of R. The scenario
takes it by name with a noise pair, the problem expands it into rows, a noise entry of the
wrong shape is one line naming the field, and a closed-loop run measures four rows of two
markers."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sensectl import simulate
from sensectl.core import sensors
from sensectl.planners import PlanningProblem
from sensectl.scenario import ScenarioError, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
NOISE = [[0.01, 0.0025], [0.02, 0.005]]  # [m^2 s, rad^2 s] per marker


def table1(**markers: Any) -> dict[str, Any]:
    with (SCENARIOS / "table1.toml").open("rb") as fh:
        data = tomllib.load(fh)
    data["markers"].update(markers)
    return data


def problems_of(data: dict[str, Any]) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value.problems


def test_expand_gives_consecutive_rows_per_marker() -> None:
    codes, owner = sensors.expand(["squared_range", "range_bearing", "range_relative_bearing"])
    names = [sensors.NAMES[c] for c in codes]
    assert names == ["squared_range", "range", "bearing", "range", "relative_bearing"]
    assert owner.tolist() == [0, 1, 1, 2, 2]
    assert set(sensors.COMPOUND) <= set(sensors.SENSOR_NAMES)


@pytest.mark.parametrize(("sensor", "azimuth"), [("range_bearing", "bearing"),
                                                 ("range_relative_bearing", "relative_bearing")])
def test_the_problem_measures_each_marker_by_two_rows(sensor: str, azimuth: str) -> None:
    config = parse_scenario(table1(model=sensor, noise=NOISE)).to_config()
    problem = PlanningProblem.from_config(config)
    positions = np.asarray(config.sensing.markers)
    np.testing.assert_array_equal(problem.markers, positions[[0, 0, 1, 1]])
    assert [sensors.NAMES[c] for c in problem.information.models] == ["range", azimuth] * 2
    np.testing.assert_array_equal(problem.R, np.diag(np.ravel(NOISE)))


def test_noise_scale_applies_to_both_rows() -> None:
    config = parse_scenario(table1(model="range_bearing", noise=NOISE, scale=2.0)).to_config()
    assert config.sensing.measurement_noise == ((0.02, 0.005), (0.04, 0.01))


@pytest.mark.parametrize(("markers", "expected"), [
    ({"model": "range_bearing", "noise": [0.9, 0.9]},
     ["markers.noise[0]: a 'range_bearing' marker takes 2 intensities, one per row (range, "
      "bearing), got one number",
      "markers.noise[1]: a 'range_bearing' marker takes 2 intensities, one per row (range, "
      "bearing), got one number"]),
    ({"model": "range_bearing", "noise": [[0.01, 0.0025, 0.1], [0.01, 0.0025]]},
     ["markers.noise[0]: a 'range_bearing' marker takes 2 intensities, one per row (range, "
      "bearing), got 3"]),
    ({"models": ["range", "range_bearing"], "noise": [[0.01, 0.0025], [0.01, 0.0025]]},
     ["markers.noise[0]: a 'range' marker takes one intensity, got a list of 2"]),
    ({"model": "range_azimuth"}, None),
])
def test_a_noise_entry_of_the_wrong_shape_is_one_line_naming_it(
    markers: dict[str, Any], expected: list[str] | None,
) -> None:
    problems = problems_of(table1(**markers))
    if expected is None:  # an unknown sensor names the compound ones among the choices
        assert len(problems) == 1 and "'range_bearing'" in problems[0], problems
        assert problems[0].startswith("markers.model:"), problems
    else:
        assert problems == expected


def test_a_closed_loop_run_measures_four_rows_of_two_markers() -> None:
    data = table1(model="range_bearing", noise=NOISE)
    data["simulation"]["time_cap"] = 2.0  # two seconds of the loop are enough here
    config = parse_scenario(data).to_config()
    result = simulate.run(config, "cre", 0)
    assert result.summary["status"] in ("ok", "timeout"), result.summary
    assert [c for c in result.timeseries if c.startswith("z_")] == ["z_1", "z_2", "z_3", "z_4"]
    assert result.markers.shape == (2, 2)  # the recordings draw the markers, not the rows
    bearings = np.stack([result.timeseries["z_2"], result.timeseries["z_4"]])[:, 1:]  # t0: none
    assert np.all(np.abs(bearings) <= np.pi)  # the bearing rows are angles, wrapped
    assert np.isfinite(result.summary["info_lambda_min"])

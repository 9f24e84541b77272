"""Scenario layer: shipped files round-trip, grid, digest, and one precise line per mistake."""

from __future__ import annotations

import ast
import copy
import dataclasses
import hashlib
import importlib
import json
import pickle
import tomllib
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from sensectl import scenario as scenario_module
from sensectl.config import DEFAULT_PLANNERS, PLANNER_NAMES, RunConfig
from sensectl.scenario import (
    Scenario,
    ScenarioError,
    legacy_digest,
    load_scenario,
    parse_scenario,
    scenario_digest,
    scenario_json_schema,
)

#: Scaled noise (scale * noise) is one float product: a few ulps.
RTOL = 1e-12
#: noise-sweep.toml writes 1/9 and 1/3 to 6 significant digits (0.111111, 0.333333).
SIX_DIGITS_RTOL = 1e-5

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
SHIPPED = ("table1", "fig2", "quick", "noise-sweep", "ablation", "sensors", "criteria",
           "paper-assumptions", "active-slam", "paper-noise")


def table1_dict() -> dict[str, Any]:
    """A fresh, mutable copy of scenarios/table1.toml as parsed TOML."""
    with (SCENARIOS / "table1.toml").open("rb") as fh:
        return tomllib.load(fh)


def problems_of(data: dict[str, Any]) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value.problems


def with_values(settings: dict[str, Any]) -> dict[str, Any]:
    """table1 with each `section.field` (or top-level field) of settings set to its value."""
    data = table1_dict()
    for path, value in settings.items():
        *sections, leaf = path.split(".")
        node = data
        for section in sections:
            node = node.setdefault(section, {})
        node[leaf] = value
    return data


def with_value(path: str, value: Any) -> dict[str, Any]:
    return with_values({path: value})


# ---- shipped scenarios --------------------------------------------------------------------


def test_every_shipped_scenario_is_tested() -> None:
    assert sorted(p.stem for p in SCENARIOS.glob("*.toml")) == sorted(SHIPPED)


@pytest.mark.parametrize("stem", SHIPPED)
def test_shipped_scenario_round_trips(stem: str) -> None:
    scenario = load_scenario(SCENARIOS / f"{stem}.toml")
    assert scenario.name == stem
    resolved = scenario.resolved()
    text = json.dumps(resolved, allow_nan=False)  # JSON-able, finite
    again = parse_scenario(json.loads(text))
    assert again == scenario
    assert again.digest() == scenario.digest()
    assert load_scenario(SCENARIOS / f"{stem}.toml").digest() == scenario.digest()


@pytest.mark.parametrize("stem", SHIPPED)
def test_shipped_scenario_writes_every_field_out(stem: str) -> None:
    """'Every assumed parameter written out': the file holds every resolved section field."""
    with (SCENARIOS / f"{stem}.toml").open("rb") as fh:
        raw = tomllib.load(fh)
    resolved = load_scenario(SCENARIOS / f"{stem}.toml").resolved()
    for section, fields in resolved.items():
        if isinstance(fields, dict) and section != "sweep":
            assert set(raw[section]) == set(fields), section


def test_table1_matches_paper_and_config_defaults() -> None:
    scenario = load_scenario(SCENARIOS / "table1.toml")
    config = scenario.to_config()
    # the config.py defaults *are* Table I plus the assumptions; the scenario also asks for the
    # offline optimum (8 starts), which the defaults leave off
    assert config.planner.optimum_starts == 8
    assert dataclasses.replace(
        config, planner=dataclasses.replace(config.planner, optimum_starts=0)
    ) == RunConfig()
    assert config.seed == 2018
    assert config.initial.state == (-10.0, 0.0, 0.0)
    assert config.initial.estimate == (-10.4, -0.5, -0.3)
    assert config.initial.covariance == (0.16, 0.16, 0.16)
    assert config.sensing.markers == ((0.0, 1.0), (0.0, -1.0))
    assert config.sensing.measurement_noise == (0.9, 0.9)
    assert config.sensing.actuation_noise == (0.9, 0.9)
    assert (config.path.control_points, config.path.degree) == (6, 3)
    assert config.path.energy == 15.46
    assert config.path.initial == "straight"
    assert config.planner.schatten_mu == -10.0
    assert config.simulation.dt == 0.01
    assert scenario.seeds == 1
    assert scenario.planners == ["cre", "og", "random"]


def test_fig2_differs_from_table1_only_in_name_seeds_and_initial_guess() -> None:
    table1 = load_scenario(SCENARIOS / "table1.toml").resolved()
    fig2 = load_scenario(SCENARIOS / "fig2.toml").resolved()
    assert (fig2["name"], fig2["seeds"], fig2["path"]["initial"]) == ("fig2", 40, "random")
    for key in ("name", "seeds"):
        del table1[key], fig2[key]
    del table1["path"]["initial"], fig2["path"]["initial"]
    assert fig2 == table1


def test_quick_is_small() -> None:
    quick = load_scenario(SCENARIOS / "quick.toml")
    config = quick.to_config()
    assert config.path.energy == 4.0
    assert (config.planner.horizon_steps, config.planner.quadrature_nodes) == (60, 60)
    assert config.planner.preplan_iterations <= 200
    assert (config.simulation.dt, config.planner.period) == (0.02, 0.02)
    assert config.simulation.time_cap == 20.0
    assert quick.seeds == 3
    assert config.sensing == RunConfig().sensing  # same robot noise as table1


def test_noise_sweep_grid_scales_v() -> None:
    sweep = load_scenario(SCENARIOS / "noise-sweep.toml")
    assert sweep.seeds == 20
    assert sweep.path.initial == "random"
    points = sweep.grid_points()
    assert [label for label, _, _ in points] == ["p000", "p001", "p002", "p003"]
    v_diag = [point.to_config().sensing.actuation_noise for _, _, point in points]
    expected = [0.1, 0.3, 0.9, 2.7]
    for (v_r, v_l), v in zip(v_diag, expected, strict=True):
        assert v_r == v_l == pytest.approx(v, rel=SIX_DIGITS_RTOL)
    assert points[2][2].to_config().sensing.actuation_noise[0] == pytest.approx(0.9, rel=RTOL)


# ---- defaults, to_config ------------------------------------------------------------------


def test_defaults_equal_config_dataclass_defaults() -> None:
    scenario = parse_scenario({"name": "defaults"})
    assert scenario.to_config() == RunConfig()
    assert scenario.seeds == 1
    assert scenario.planners == list(DEFAULT_PLANNERS)  # the paper's three
    assert scenario.sweep == {}


def test_to_config_applies_noise_scales() -> None:
    data = with_value("markers.scale", 2.0)
    data["markers"]["noise"] = [0.5, 0.25]
    data["actuation"].update(noise=[0.3, 0.6], scale=0.5)
    config = parse_scenario(data).to_config()
    assert config.sensing.measurement_noise == pytest.approx((1.0, 0.5), rel=RTOL)
    assert config.sensing.actuation_noise == pytest.approx((0.15, 0.3), rel=RTOL)
    assert all(isinstance(x, float) for x in config.sensing.actuation_noise)


def test_ints_are_accepted_for_floats_and_stored_as_floats() -> None:
    scenario = parse_scenario(with_value("robot.speed", 2))
    assert scenario.robot.speed == 2.0 and isinstance(scenario.robot.speed, float)
    assert scenario.digest() == parse_scenario(with_value("robot.speed", 2.0)).digest()


def test_missing_sections_take_defaults() -> None:
    data = table1_dict()
    for section in ("robot", "markers", "actuation", "initial", "path", "planner", "simulation"):
        del data[section]
    assert parse_scenario(data).to_config() == RunConfig()


def test_scenario_is_frozen() -> None:
    scenario = parse_scenario(table1_dict())
    with pytest.raises(ValueError):
        scenario.seed = 3
    with pytest.raises(ValueError):
        scenario.robot.speed = 3.0


# ---- digest -------------------------------------------------------------------------------


def test_digest_is_sha256_hex_and_ignores_seeds_and_planners() -> None:
    base = parse_scenario(table1_dict())
    digest = base.digest()
    assert len(digest) == 64 and int(digest, 16) >= 0
    assert base.with_overrides({"seeds": 40}).digest() == digest
    assert base.with_overrides({"planners": ["og"]}).digest() == digest


@pytest.mark.parametrize(
    "overrides",
    [{"actuation.scale": 1.0000001}, {"seed": 2019}, {"name": "other"},
     {"planner.og_models_actuation_noise": True}, {"sweep": {"actuation.scale": [1.0]}}],
    ids=lambda o: next(iter(o)),
)
def test_digest_is_sensitive_to_everything_else(overrides: dict[str, Any]) -> None:
    base = parse_scenario(table1_dict())
    assert base.with_overrides(overrides).digest() != base.digest()


def _upgraded(doc: dict[str, Any], value: Any) -> dict[str, Any]:
    """``doc`` as a later sensectl resolves it: with a new [robot] field, a new section and a
    new top-level field, each at ``value``."""
    doc = copy.deepcopy(doc)
    doc["robot"]["new_field"] = value
    doc["new_section"] = {"new_field": value}
    doc["new_top_level"] = value
    return doc


def test_a_parameter_added_with_its_default_keeps_every_digest() -> None:
    """An upgrade that adds parameters with defaults (which reproduce the behaviour before them)
    keeps the digest of a folder written before: hashed with and without the default-valued
    entries, in both the scenario and the defaults, the digest is the same. Set to another
    value, the new parameter changes it. (The full-resolved rule, version 1, failed this.)"""
    for stem in SHIPPED:
        base = load_scenario(SCENARIOS / f"{stem}.toml")
        doc, defaults = base.resolved(), scenario_module._default_document()
        upgraded_defaults = _upgraded(defaults, 0.25)
        assert scenario_digest(_upgraded(doc, 0.25), upgraded_defaults) == base.digest(), stem
        assert scenario_digest(_upgraded(doc, 0.5), upgraded_defaults) != base.digest(), stem
        assert legacy_digest(_upgraded(doc, 0.25)) != base.legacy_digest(), stem


def test_a_value_written_equal_to_its_default_is_the_same_scenario() -> None:
    defaults = RunConfig()
    omitted = parse_scenario({"name": "s"})
    explicit = parse_scenario({"name": "s", "seed": defaults.seed,
                               "robot": {"speed": defaults.robot.speed},
                               "planner": {"gain_coherency": defaults.planner.gain_coherency},
                               "sweep": {}})
    assert explicit.digest() == omitted.digest()
    assert explicit.legacy_digest() == omitted.legacy_digest()
    moved = parse_scenario({"name": "s", "robot": {"speed": 2.0 * defaults.robot.speed}})
    assert moved.digest() != omitted.digest()
    # the name always counts, default-valued or not
    assert parse_scenario({"name": "t"}).digest() != omitted.digest()


def test_a_digest_version_bump_changes_every_digest(monkeypatch: pytest.MonkeyPatch) -> None:
    """The way out for a default that changes meaning: the version enters the hash."""
    digests = {stem: load_scenario(SCENARIOS / f"{stem}.toml").digest() for stem in SHIPPED}
    monkeypatch.setattr(scenario_module, "DIGEST_VERSION", scenario_module.DIGEST_VERSION + 1)
    for stem, digest in digests.items():
        assert load_scenario(SCENARIOS / f"{stem}.toml").digest() != digest, stem


def _version_1_digest(scenario: Scenario) -> str:
    """Scenario.digest as it was before DIGEST_VERSION 2 (sensectl <= 4d83e37), verbatim."""
    doc = scenario.resolved()
    del doc["seeds"], doc["planners"]
    doc["simulation"].pop("record", None)
    doc["sweep"] = [[key, values] for key, values in doc["sweep"].items()]
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


@pytest.mark.parametrize("stem", SHIPPED)
def test_the_legacy_digest_is_the_one_older_folders_hold(stem: str) -> None:
    scenario = load_scenario(SCENARIOS / f"{stem}.toml")
    assert scenario.legacy_digest() == _version_1_digest(scenario)
    assert scenario.digest() != scenario.legacy_digest()


def test_digest_depends_on_sweep_key_order_because_labels_do() -> None:
    a = parse_scenario(with_value("sweep", {"actuation.scale": [1.0, 2.0],
                                            "markers.scale": [1.0, 2.0]}))
    b = parse_scenario(with_value("sweep", {"markers.scale": [1.0, 2.0],
                                            "actuation.scale": [1.0, 2.0]}))
    assert a.grid_points()[1][1] != b.grid_points()[1][1]
    assert a.digest() != b.digest()


# ---- grid ---------------------------------------------------------------------------------


def test_grid_points_two_by_two() -> None:
    data = with_value("sweep", {"actuation.scale": [0.5, 2], "simulation.dt": [0.01, 0.005]})
    scenario = parse_scenario(data)
    points = scenario.grid_points()
    assert [label for label, _, _ in points] == ["p000", "p001", "p002", "p003"]
    assert [values for _, values, _ in points] == [
        {"actuation.scale": 0.5, "simulation.dt": 0.01},
        {"actuation.scale": 0.5, "simulation.dt": 0.005},
        {"actuation.scale": 2.0, "simulation.dt": 0.01},
        {"actuation.scale": 2.0, "simulation.dt": 0.005},
    ]
    for _, values, point in points:
        assert point.actuation.scale == values["actuation.scale"]
        assert point.simulation.dt == values["simulation.dt"]
        assert point.sweep == {}
        assert point.name == scenario.name and point.seed == scenario.seed
    assert scenario.actuation.scale == 1.0  # the base is untouched


def test_no_sweep_gives_no_grid_points() -> None:
    assert parse_scenario(table1_dict()).grid_points() == []


def test_grid_labels_widen_to_stay_sortable() -> None:
    values = [0.001 * (k + 1) for k in range(40)]
    scenario = parse_scenario(with_value("sweep", {"actuation.scale": values,
                                                   "markers.scale": values[:30]}))
    labels = [label for label, _, _ in scenario.grid_points()]
    assert labels[0] == "p0000" and labels[-1] == "p1199"
    assert labels == sorted(labels)


# ---- with_overrides -----------------------------------------------------------------------


def test_with_overrides_applies_and_revalidates() -> None:
    base = parse_scenario(table1_dict())
    changed = base.with_overrides({"path.energy": 5, "seeds": 2})
    assert (changed.path.energy, changed.seeds) == (5.0, 2)
    assert base.path.energy == 15.46
    with pytest.raises(ScenarioError) as info:
        base.with_overrides({"path.energy": -1})
    assert info.value.problems == ["path.energy: must be > 0"]
    with pytest.raises(ScenarioError) as info:
        base.with_overrides({"path.enrgy": 1, "nope": 2})
    assert info.value.problems == ["path.enrgy: unknown parameter", "nope: unknown parameter"]


# ---- one precise line per mistake ---------------------------------------------------------

MISTAKES: list[tuple[str, str | dict[str, Any], Any, list[str]]] = [
    # (id, dotted path to set in table1 (or a dict of them, value None), value, expected problems)
    ("wrong-type", "robot.speed", "fast", ["robot.speed: expected a number, got 'fast'"]),
    ("bool-for-float", "robot.speed", True, ["robot.speed: expected a number, got true"]),
    ("float-for-int", "path.control_points", 6.5,
     ["path.control_points: expected an integer, got 6.5"]),
    ("bool-for-int", "seeds", False, ["seeds: expected an integer, got false"]),
    ("nan", "robot.wheel_base", float("nan"), ["robot.wheel_base: must be finite, got nan"]),
    ("inf", "path.energy", float("inf"), ["path.energy: must be finite, got inf"]),
    ("nan-in-list", "initial.state", [-10.0, float("nan"), 0.0],
     ["initial.state[1]: must be finite, got nan"]),
    ("negative-noise", "markers.noise", [0.9, -0.9], ["markers.noise[1]: must be > 0"]),
    ("negative-actuation-noise", "actuation.noise", [-1, 0.9],
     ["actuation.noise[0]: must be >= 0"]),
    ("zero-covariance", "initial.covariance", [0.16, 0, 0.16],
     ["initial.covariance[1]: must be > 0"]),
    ("short-list", "initial.state", [-10.0, 0.0], ["initial.state: expected 3 values, got 2"]),
    ("long-list", "path.energy_weight", [0.01, 0.01, 0.01],
     ["path.energy_weight: expected 2 values, got 3"]),
    ("not-a-list", "initial.estimate", 1.0, ["initial.estimate: expected a list, got 1.0"]),
    ("marker-not-a-pair", "markers.positions", [[0.0, 1.0], [0.0]],
     ["markers.positions[1]: expected 2 values, got 1"]),
    ("no-markers", "markers.positions", [], ["markers.positions: must not be empty"]),
    ("coinciding-markers", "markers.positions", [[0.0, 1.0], [0.0, 1.0 + 1e-12]],
     ["markers.positions: entries [0] and [1] coincide (closer than 1e-09 m)"]),
    ("bad-noise-of-only-marker", {"markers.positions": [[0.0, 1.0]], "markers.noise": [-0.9]},
     None, ["markers.noise[0]: must be > 0"]),
    ("bad-position-of-only-marker", {"markers.positions": [["x", 1.0]], "markers.noise": [0.9]},
     None, ["markers.positions[0][0]: expected a number, got 'x'"]),
    ("noise-per-marker", "markers.noise", [0.9, 0.9, 0.9],
     ["markers.noise: expected 2 values (one per marker), got 3"]),
    ("zero-scale", "actuation.scale", 0, ["actuation.scale: must be > 0"]),
    ("zero-energy", "path.energy", 0.0, ["path.energy: must be > 0"]),
    ("negative-energy", "path.energy", -15.46, ["path.energy: must be > 0"]),
    ("zero-dt", "simulation.dt", 0.0, ["simulation.dt: must be > 0"]),
    ("negative-dt", "simulation.dt", -0.01, ["simulation.dt: must be > 0"]),
    ("period-not-multiple", "planner.period", 0.015,
     ["planner.period: must be a positive integer multiple of simulation.dt (0.01 s), "
      "got 0.015 s"]),
    ("period-below-dt", "planner.period", 0.005,
     ["planner.period: must be a positive integer multiple of simulation.dt (0.01 s), "
      "got 0.005 s"]),
    ("degree-2", "path.degree", 2, ["path.degree: must be >= 3"]),
    ("degree-6", "path.degree", 6, ["path.degree: must be <= 5"]),
    ("too-few-control-points", "path.control_points", 3, ["path.control_points: must be >= 4"]),
    ("control-points-below-degree", {"path.degree": 5, "path.control_points": 5}, None,
     ["path.control_points: must be >= degree + 1 = 6, got 5"]),
    ("mu-above-zero", "planner.schatten_mu", 0.5, ["planner.schatten_mu: must be <= 0"]),
    ("negative-gain", "planner.gain_energy", -1, ["planner.gain_energy: must be >= 0"]),
    ("horizon-too-coarse", "planner.horizon_steps", 9, ["planner.horizon_steps: must be >= 10"]),
    ("delta-max-below-min", "planner.delta_max", 0.5,
     ["planner.delta_max: must be > delta_min (0.5), got 0.5"]),
    ("bad-prediction", "planner.prediction", "future",
     ["planner.prediction: must be 'propagated' or 'sum', got 'future'"]),
    ("bad-initial-guess", "path.initial", "spiral",
     ["path.initial: must be 'straight' or 'random', got 'spiral'"]),
    ("int-for-bool", "planner.og_models_actuation_noise", 1,
     ["planner.og_models_actuation_noise: expected true or false, got 1"]),
    ("negative-seed", "seed", -1, ["seed: must be >= 0"]),
    ("zero-seeds", "seeds", 0, ["seeds: must be >= 1"]),
    ("unknown-planner", "planners", ["cre", "ekf"],
     ["planners[1]: unknown planner 'ekf' (known: 'cre', 'cg', 'og', 'random')"]),
    ("duplicate-planner", "planners", ["og", "cre", "og"], ["planners[2]: duplicate planner 'og'"]),
    ("no-planners", "planners", [], ["planners: must not be empty"]),
    ("name-with-space", "name", "table 1",
     ["name: must use only letters, digits, '_', '.', '-' and not start with '.' (it names the "
      "results folder), got 'table 1'"]),
    ("name-dots", "name", "..",
     ["name: must use only letters, digits, '_', '.', '-' and not start with '.' (it names the "
      "results folder), got '..'"]),
    ("empty-name", "name", "", ["name: must not be empty"]),
    ("section-not-a-table", "robot", 3, ["robot: expected a table, got 3"]),
    ("unknown-top-level-key", "colour", "red", ["colour: unknown key"]),
    ("unknown-nested-key", "robot.colour", "red", ["robot.colour: unknown key"]),
    ("unknown-nested-table", "planner.extra", {"a": 1}, ["planner.extra: unknown key"]),
    ("sweep-unknown-key", "sweep", {"actuation.scal": [1.0]},
     ['sweep."actuation.scal": unknown parameter (expected a dotted path such as '
      "actuation.scale)"]),
    ("sweep-reserved-key", "sweep", {"seed": [1, 2]},
     ["sweep.seed: cannot be swept (it names the run, its seeds or its planners)"]),
    ("sweep-list-field", "sweep", {"markers.positions": [[[0, 1]]]},
     ['sweep."markers.positions": is a list; only scalar parameters can be swept']),
    ("sweep-empty-list", "sweep", {"actuation.scale": []},
     ['sweep."actuation.scale": must not be empty']),
    ("sweep-not-a-list", "sweep", {"actuation.scale": 0.3},
     ['sweep."actuation.scale": expected a list, got 0.3']),
    ("sweep-bad-value", "sweep", {"actuation.scale": [1.0, -3.0]},
     ['sweep."actuation.scale"[1]: must be > 0']),
    ("sweep-wrong-type", "sweep", {"path.degree": [3, "four"]},
     ["sweep.\"path.degree\"[1]: expected an integer, got 'four'"]),
    ("sweep-duplicate-value", "sweep", {"actuation.scale": [1, 1.0]},
     ['sweep."actuation.scale": duplicate value 1.0']),
    ("estimated-wrong-length", {"markers.estimated": [True], "markers.prior": [1.0]}, None,
     ["markers.estimated: expected 2 flags (one per marker) or none, got 1"]),
    ("estimated-not-a-flag", "markers.estimated", [1, 0],
     ["markers.estimated[0]: expected true or false, got 1",
      "markers.estimated[1]: expected true or false, got 0"]),
    ("estimated-without-prior", "markers.estimated", [True, False],
     ["markers.prior: required when a marker is estimated: the prior variance [m^2] of its "
      "coordinates"]),
    ("prior-not-positive", {"markers.estimated": [True, False], "markers.prior": [0.5, 0.0]},
     None, ["markers.prior[1]: must be > 0"]),
    ("prior-wrong-length", {"markers.estimated": [True, False], "markers.prior": [1, 1, 1]},
     None, ["markers.prior: expected one value or 2 (one per marker), got 3"]),
    ("objective-empty-block", "planner.objective", "landmarks",
     ["planner.objective: 'landmarks' measures the estimated markers, but markers.estimated "
      "flags none"]),
    ("objective-unknown", "planner.objective", "map",
     ["planner.objective: must be 'robot', 'landmarks', 'calibration' or 'full', got 'map'"]),
    ("sweep-bad-grid-point", "sweep", {"planner.period": [0.01, 0.015]},
     ["sweep: grid point p001 (planner.period=0.015): planner.period: must be a positive "
      "integer multiple of simulation.dt (0.01 s), got 0.015 s"]),
]


@pytest.mark.parametrize(("path", "value", "expected"),
                         [m[1:] for m in MISTAKES], ids=[m[0] for m in MISTAKES])
def test_mistake_gives_one_precise_line(
    path: str | dict[str, Any], value: Any, expected: list[str]
) -> None:
    data = with_values(path) if isinstance(path, dict) else with_value(path, value)
    assert problems_of(data) == expected


def test_the_augmented_state_can_be_swept() -> None:
    """A sweep over the prior's scale and the objective: each grid point's configuration has
    its values (the prior a list, so its scale is what is swept)."""
    data = load_scenario(SCENARIOS / "active-slam.toml").resolved()
    data["sweep"] = {"markers.prior_scale": [0.25, 1.0], "planner.objective": ["robot", "full"]}
    points = parse_scenario(data).grid_points()
    configs = [point.to_config() for _, _, point in points]
    assert [c.sensing.prior[2] for c in configs] == [0.25, 0.25, 1.0, 1.0]
    assert [c.planner.objective for c in configs] == ["robot", "full", "robot", "full"]
    assert {c.sensing.landmarks for c in configs} == {(2, 3, 4)}


def test_valid_edge_values_pass() -> None:
    """The boundaries just inside every rule above are accepted."""
    for path, value in [("planner.period", 0.03),  # 0.03 / 0.01 = 2.9999999999999996
                        ("planner.period", 0.07), ("path.degree", 5),
                        ("planner.gain_energy", 0), ("path.control_points", 4),
                        ("markers.positions", [[0.0, 1.0], [0.0, 1.0 + 1e-6]])]:
        data = with_value(path, value)
        if path == "path.degree":
            data["path"]["control_points"] = 6
        if path == "path.control_points":
            data["path"]["degree"] = 3
        parse_scenario(data)


def test_every_problem_is_reported_at_once() -> None:
    data = with_value("robot.speed", -1)
    data["simulation"]["dt"] = "fast"
    data["planner"]["typo"] = 1
    assert problems_of(data) == ["robot.speed: must be > 0", "planner.typo: unknown key",
                                 "simulation.dt: expected a number, got 'fast'"]


def test_grid_interaction_is_checked_per_point() -> None:
    """dt and period swept together: a point valid alone may be invalid in combination."""
    ok = with_value("sweep", {"simulation.dt": [0.02], "planner.period": [0.02, 0.04]})
    assert len(parse_scenario(ok).grid_points()) == 2
    bad = with_value("sweep", {"simulation.dt": [0.01, 0.02], "planner.period": [0.01]})
    assert problems_of(bad) == [
        "sweep: grid point p001 (simulation.dt=0.02, planner.period=0.01): planner.period: "
        "must be a positive integer multiple of simulation.dt (0.02 s), got 0.01 s"]


@pytest.mark.parametrize(
    ("data", "expected"),
    [({"name": "t", 3: 4}, ["keys must be strings, got 3"]),
     ({"name": "t", "robot": {3: 4}}, ["robot: keys must be strings, got 3"]),
     ({"name": "t", "sweep": {1: [1.0]}}, ["sweep: keys must be strings, got 1"]),
     ({"name": "t", "simulation": {"dt": 5e-324}, "planner": {"period": 1e300}},
      ["planner.period: must be a positive integer multiple of simulation.dt (5e-324 s), "
       "got 1e+300 s"])],
    ids=["top-level", "nested", "sweep", "overflowing-ratio"],
)
def test_python_only_oddities_give_problems_not_crashes(
    data: dict[Any, Any], expected: list[str]
) -> None:
    assert problems_of(data) == expected


def test_name_is_required() -> None:
    data = table1_dict()
    del data["name"]
    assert problems_of(data) == ["name: required"]


def test_parse_rejects_a_non_table() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario([1, 2], source="x")  # type: ignore[arg-type]
    assert info.value.problems == ["x: expected a table of scenario fields, got a list of 2"]


def test_error_text_and_pickling() -> None:
    data = with_value("robot.speed", 0)
    data["path"]["energy"] = 0
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source="f.toml")
    exc = info.value
    assert str(exc) == "robot.speed: must be > 0\npath.energy: must be > 0"
    assert exc.source == "f.toml"
    again = pickle.loads(pickle.dumps(exc))
    assert (again.problems, again.source, str(again)) == (exc.problems, exc.source, str(exc))


# ---- files --------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.problems == [f"{path}: file not found"]


def test_directory_is_not_a_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path)
    assert info.value.problems == [f"{tmp_path}: is a directory, not a scenario file"]


@pytest.mark.parametrize("text", ["", "   \n\n", "# only a comment\n"], ids=["empty", "blank",
                                                                            "comments"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    path = tmp_path / "empty.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.problems == [
        f'{path}: empty scenario file (at least `name = "..."` is needed)']


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.problems == [f"{path}: not UTF-8 text (bad byte at offset 11)"]


@pytest.mark.parametrize(
    ("text", "where"),
    [('name = "x"\n[robot]\nspeed = \n', "line 3, column 9"),
     ('name = "x"\n[robot\n', "line 2, column 7"),
     ('name = "x"\nname = "y"\n', "line 2, column 11"),
     ('name = "x"\nseeds = [1,', "line 2, column 12")],
    ids=["no-value", "unclosed-table", "duplicate-key", "end-of-document"],
)
def test_not_toml_names_line_and_column(tmp_path: Path, text: str, where: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    [line] = info.value.problems
    assert line.startswith(f"{path}: not valid TOML at {where}: ")


def test_load_validates_like_parse(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('name = "s"\n[path]\nenergy = nan\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.problems == ["path.energy: must be finite, got nan"]
    assert info.value.source == str(path)
    path.write_text('name = "s"\n[sweep]\n"actuation.scale" = [0.5, 1]\n')
    assert load_scenario(path).sweep == {"actuation.scale": [0.5, 1.0]}


def test_sweep_values_are_normalised_to_their_field_type() -> None:
    """An int in a float sweep is stored as a float, so [1, 3] and [1.0, 3.0] are one scenario."""
    ints = parse_scenario(with_value("sweep", {"actuation.scale": [1, 3]}))
    floats = parse_scenario(with_value("sweep", {"actuation.scale": [1.0, 3.0]}))
    assert all(isinstance(v, float) for v in ints.sweep["actuation.scale"])
    assert json.dumps(ints.resolved()) == json.dumps(floats.resolved())
    assert ints.digest() == floats.digest()


# ---- schema, docs, layering ---------------------------------------------------------------


def test_json_schema_is_json_with_every_section() -> None:
    schema = json.loads(json.dumps(scenario_json_schema()))
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    props = schema["properties"]
    assert set(props) == set(Scenario.model_fields)
    assert schema["required"] == ["name"]
    defs = schema["$defs"]
    for section in ("robot", "markers", "actuation", "initial", "path", "planner", "simulation"):
        ref = props[section]["$ref"].rsplit("/", 1)[-1]
        assert defs[ref]["additionalProperties"] is False
        section_model = Scenario.model_fields[section].annotation
        assert isinstance(section_model, type) and issubclass(section_model, BaseModel)
        assert set(defs[ref]["properties"]) == set(section_model.model_fields)
    assert defs["PathSection"]["properties"]["degree"]["minimum"] == 3
    assert props["planners"]["items"]["enum"] == list(PLANNER_NAMES)


def test_every_field_has_a_description() -> None:
    schema = scenario_json_schema()
    missing = [name for name, prop in schema["properties"].items() if not prop.get("description")]
    for model_name, model in schema["$defs"].items():
        assert model.get("description"), model_name
        missing += [f"{model_name}.{name}" for name, prop in model["properties"].items()
                    if not prop.get("description")]
    assert missing == []


#: What each scenario module imports from sensectl (as its docstring says): config, and the
#: scenario modules below it; the sections also the sensor registry (inside the validator of a
#: sensor-model field, so a scenario that names none does not load the compiled core); the
#: scenario model also the name rule (safepath, standard library only).
SCENARIO_IMPORTS = {
    "sensectl.scenario_errors": set(),
    "sensectl.scenario_sections": {"sensectl.config", "sensectl.scenario_errors",
                                   "sensectl.core.sensors"},
    "sensectl.scenario_grid": {"sensectl.scenario_errors", "sensectl.scenario_sections"},
    "sensectl.scenario": {"sensectl.config", "sensectl.safepath", "sensectl.scenario_errors",
                          "sensectl.scenario_sections", "sensectl.scenario_grid"},
}


@pytest.mark.parametrize("name", sorted(SCENARIO_IMPORTS))
def test_layering_scenario_imports_only_config_from_sensectl(name: str) -> None:
    module = importlib.import_module(name)
    tree = ast.parse(Path(module.__file__).read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imported |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for alias in node.names}
    assert {m for m in imported if m and m.startswith("sensectl")} == SCENARIO_IMPORTS[name]


def test_table1_dict_helper_is_independent() -> None:
    """Mutating one copy must not leak into the next test's copy."""
    a = table1_dict()
    a["robot"]["speed"] = -1
    assert table1_dict() == copy.deepcopy(table1_dict()) != a

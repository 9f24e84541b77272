"""The scenario sections and the run configuration hold each parameter once, in step.

Adding a parameter means one field in a ``sensectl.config`` dataclass (the runtime value and its
default) and one in the scenario section of the same name (validation, units, description, the
default read from the dataclass); ``Scenario.to_config`` copies by name. These checks fail when
one side is added without the other, and when a field of any section, ``[markers]`` and
``[actuation]`` included (they make the derived sensing configuration), does not reach the run
configuration.
"""

from __future__ import annotations

import dataclasses
import typing

import pytest
from pydantic import BaseModel

from sensectl.config import RunConfig
from sensectl.core import sensors
from sensectl.scenario import (
    _SECTIONS,
    CONFIG_SECTIONS,
    Scenario,
    ScenarioError,
    parse_scenario,
)
from sensectl.scenario_sections import SensorModel

#: The sensor registry's model names (what a sensor-model field accepts).
SENSOR_NAMES: tuple[str, ...] = sensors.NAMES


@pytest.mark.parametrize("section", sorted(CONFIG_SECTIONS))
def test_section_and_config_have_the_same_fields(section: str) -> None:
    model = _SECTIONS[section]
    config_fields = {f.name for f in dataclasses.fields(CONFIG_SECTIONS[section])}
    assert set(model.model_fields) == config_fields


@pytest.mark.parametrize("section", sorted(CONFIG_SECTIONS))
def test_section_defaults_are_the_config_defaults(section: str) -> None:
    model = _SECTIONS[section]
    default = getattr(RunConfig(), section)
    for name, info in model.model_fields.items():
        value = info.get_default(call_default_factory=True)
        value = tuple(value) if isinstance(value, list) else value
        assert value == getattr(default, name), f"{section}.{name}"


def test_a_scenario_of_defaults_is_the_default_config() -> None:
    assert parse_scenario({"name": "defaults"}).to_config() == RunConfig()


#: Where each field of the sections that ``Scenario.to_config`` does not copy by name lands: the
#: sensing configuration (``R = markers.scale * diag(markers.noise)``, the positions scaled by
#: ``markers.position_scale``, ``V = actuation.scale * diag(actuation.noise)``).
DERIVED: dict[str, dict[str, set[str]]] = {
    "markers": {
        "positions": {"sensing.markers"},
        "position_scale": {"sensing.markers"},
        "model": {"sensing.models"},
        "models": {"sensing.models"},
        "noise": {"sensing.measurement_noise"},
        "scale": {"sensing.measurement_noise"},
        "keep_out": {"sensing.keep_out"},
        "estimated": {"sensing.estimated"},
        "prior": {"sensing.prior"},
        "prior_scale": {"sensing.prior"},
        "noise_growth": {"sensing.noise_growth"},
    },
    "actuation": {
        "noise": {"sensing.actuation_noise"},
        "scale": {"sensing.actuation_noise"},
    },
}
FIELDS = [(section, name) for section in sorted(_SECTIONS)
          for name in _SECTIONS[section].model_fields]


def test_every_section_is_copied_or_derived() -> None:
    """Each section is copied by name or listed in :data:`DERIVED`, with all of its fields (a
    field added to ``[markers]`` or ``[actuation]`` must say where it lands)."""
    assert set(_SECTIONS) == set(CONFIG_SECTIONS) | set(DERIVED)
    assert not set(CONFIG_SECTIONS) & set(DERIVED)
    for section, fields in DERIVED.items():
        assert set(fields) == set(_SECTIONS[section].model_fields), section


@pytest.mark.parametrize(("section", "name"), FIELDS, ids=[f"{s}.{n}" for s, n in FIELDS])
def test_every_field_reaches_the_config(section: str, name: str) -> None:
    """A changed value in any field of any section changes the run configuration, there and
    only there: the config field of the same name, or the sensing fields of :data:`DERIVED`."""
    base = parse_scenario({"name": "x", "markers": {"prior": [0.5]}})  # lets a marker be estimated
    scenario, _ = _changed(base, section, name)
    expected = DERIVED[section][name] if section in DERIVED else {f"{section}.{name}"}
    assert _differences(base.to_config(), scenario.to_config()) == expected


@pytest.mark.parametrize("section", sorted(CONFIG_SECTIONS))
def test_every_field_is_copied(section: str) -> None:
    """A changed value in any field of the section reaches the config field of the same name."""
    base = parse_scenario({"name": "x"})
    for name in _SECTIONS[section].model_fields:
        scenario, changed = _changed(base, section, name)
        assert getattr(getattr(scenario.to_config(), section), name) == _as_config(changed), name


def _changed(base: Scenario, section: str, name: str) -> tuple[Scenario, object]:
    """``base`` with another valid value of ``section.name``, and that value."""
    info = _SECTIONS[section].model_fields[name]
    value = getattr(getattr(base, section), name)
    for changed in _other_values(value, info.annotation):
        try:
            return base.with_overrides({f"{section}.{name}": changed}), changed
        except ScenarioError:
            continue  # a rule refuses it (dt doubled, a list of the wrong length): the next
    raise AssertionError(f"{section}.{name}: no other valid value tried")


def _other_values(value: object, annotation: object) -> list[object]:
    """Values other than ``value`` to try, in order: doubled, then halved; for an empty tuple
    of choices (``markers.models``), 1 to 4 of a choice other than the first (the default)."""
    if isinstance(value, tuple) and not value:
        element = typing.get_args(annotation)[0]
        choice = _choices(element)[-1]
        return [[choice] * k for k in range(1, 5)]
    if typing.get_origin(annotation) is typing.Literal:  # every other option, in order
        return [c for c in typing.get_args(annotation) if c != value]
    return [_another_value(value, annotation, factor) for factor in (2.0, 0.5)]


def _choices(annotation: object) -> tuple[object, ...]:
    """The options of a Literal, or the registry's names for a sensor model (a string that the
    sensor registry validates)."""
    if annotation is SensorModel:
        return SENSOR_NAMES
    if typing.get_origin(annotation) is typing.Annotated and typing.get_args(annotation)[0] is bool:
        return (False, True)  # a flag (markers.estimated)
    return typing.get_args(annotation)


def _differences(a: RunConfig, b: RunConfig) -> set[str]:
    """The fields (``section.field``, or ``field`` at the top) in which two configs differ."""
    out = set()
    for top in dataclasses.fields(a):
        x, y = getattr(a, top.name), getattr(b, top.name)
        if dataclasses.is_dataclass(x):
            out |= {f"{top.name}.{f.name}" for f in dataclasses.fields(x)
                    if getattr(x, f.name) != getattr(y, f.name)}
        elif x != y:
            out.add(top.name)
    return out


def _another_value(value: object, annotation: object, factor: float) -> object:
    """A value other than ``value``: numbers scaled by ``factor`` (or shifted), flags flipped,
    another choice of a Literal."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, BaseModel):  # a nested table (markers.noise_growth): every field
        return {k: _another_value(v, None, factor) for k, v in value.model_dump().items()}
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value * factor if value else 0.25
    if isinstance(value, tuple):
        return [_another_value(v, None, factor) for v in value]
    if isinstance(value, str) and value in SENSOR_NAMES:  # a sensor model: another one
        return next(c for c in SENSOR_NAMES if c != value)
    if isinstance(value, str) and typing.get_args(annotation):  # a Literal: another option
        return next(c for c in typing.get_args(annotation) if c != value)
    if isinstance(value, str):  # a free-form choice (simulation.record)
        return "none" if value != "none" else "all"
    raise AssertionError(f"no other value for {value!r}")


def _as_config(value: object) -> object:
    return tuple(value) if isinstance(value, list) else value


def test_the_planner_registry_is_what_scenarios_accept() -> None:
    """``config.PLANNER_NAMES`` (what scenario files may name, without importing the compiled
    planners) and the registry ``planners.PLANNERS`` list the same planners, in order."""
    from sensectl.config import PLANNER_NAMES
    from sensectl.planners import PLANNERS

    assert tuple(PLANNERS) == PLANNER_NAMES


def test_the_sensor_models_are_what_scenarios_accept() -> None:
    """The registry is the one list: the schema offers its names (the row models and the
    compound sensors, with their units), a scenario may name each of them (a compound one with
    a noise pair per marker), and any other name is refused naming them all."""
    import pydantic

    from sensectl.core.sensors import COMPOUND, MODELS, SENSOR_NAMES
    from sensectl.scenario_sections import MarkersSection

    schema = MarkersSection.model_json_schema()["properties"]
    assert schema["model"]["enum"] == list(SENSOR_NAMES)
    assert schema["models"]["items"]["enum"] == list(SENSOR_NAMES)
    assert all(f"'{m.NAME}' (R in {m.NOISE_UNITS})" in schema["model"]["description"]
               for m in MODELS)
    assert all(f"'{name}' (a " in schema["model"]["description"] for name in COMPOUND)
    for name in SENSOR_NAMES:
        noise = [[0.1, 0.01]] * 2 if name in COMPOUND else [0.9, 0.9]
        assert MarkersSection(model=name, noise=noise).model == name
    try:
        MarkersSection(model="sonar")
    except pydantic.ValidationError as exc:
        (error,) = exc.errors()
        assert error["type"] == "literal_error"
        assert all(repr(name) in error["msg"] for name in SENSOR_NAMES)
    else:
        raise AssertionError("an unknown sensor model was accepted")

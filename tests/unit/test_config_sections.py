"""The scenario sections and the run configuration hold each parameter once, in step.

Adding a parameter means one field in a ``sensectl.config`` dataclass (the runtime value and its
default) and one in the scenario section of the same name (validation, units, description, the
default read from the dataclass); ``Scenario.to_config`` copies by name. These checks fail when
one side is added without the other.
"""

from __future__ import annotations

import dataclasses
import typing

import pytest

from sensectl.config import RunConfig
from sensectl.scenario import _SECTIONS, CONFIG_SECTIONS, ScenarioError, parse_scenario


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


@pytest.mark.parametrize("section", sorted(CONFIG_SECTIONS))
def test_every_field_is_copied(section: str) -> None:
    """A changed value in any field of the section reaches the config field of the same name."""
    base = parse_scenario({"name": "x"})
    checked = 0
    fields = _SECTIONS[section].model_fields
    for name, info in fields.items():
        value = getattr(getattr(base, section), name)
        for factor in (2.0, 0.5):  # doubled, or halved where a rule refuses the double (dt)
            changed = _another_value(value, info.annotation, factor)
            try:
                scenario = base.with_overrides({f"{section}.{name}": changed})
                break
            except ScenarioError:
                continue
        else:
            raise AssertionError(f"{section}.{name}: no other valid value tried")
        assert getattr(getattr(scenario.to_config(), section), name) == _as_config(changed), name
        checked += 1
    assert checked == len(fields)


def _another_value(value: object, annotation: object, factor: float) -> object:
    """A value other than ``value``: numbers scaled by ``factor`` (or shifted), flags flipped,
    another choice of a Literal."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value * factor if value else 0.25
    if isinstance(value, tuple):
        return [_another_value(v, None, factor) for v in value]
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
    from sensectl.config import SENSOR_MODELS
    from sensectl.core.sensors import NAMES

    assert NAMES == SENSOR_MODELS

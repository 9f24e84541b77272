"""Scenario files: the validated :class:`Scenario`, loaded from TOML and turned into a RunConfig.

A scenario is a TOML file with top-level ``name``, ``seed``, ``seeds``, ``planners``, the sections
``[robot] [markers] [actuation] [initial] [path] [planner] [simulation]``
(:mod:`sensectl.scenario_sections`) and an optional ``[sweep]`` grid
(:mod:`sensectl.scenario_grid`); only ``name`` is required, unknown keys anywhere are not
allowed. This module holds the :class:`Scenario` model (its cross-field rules,
:meth:`~Scenario.to_config`, the grid points, overrides and the digest) and the entry points
:func:`load_scenario`, :func:`parse_scenario` and :func:`scenario_json_schema`; validation
happens here, at the edge, and only here, raising :class:`ScenarioError` with one line per
problem (:mod:`sensectl.scenario_errors`), e.g. ``markers.noise[1]: must be > 0``. It
re-exports the section models, ``CONFIG_SECTIONS`` and ``ScenarioError``, so callers import
from here alone. The ``name`` becomes a folder (``results/<name>``), so it follows
:data:`sensectl.safepath.NAME` (letters, digits, ``_ . -``, not starting with ``.``: no path
separator, ``..``, absolute path or control character can take a run outside ``--out``).
Layering: this module imports :mod:`sensectl.config`, :mod:`sensectl.safepath` and the three
``sensectl.scenario_*`` modules (and pydantic, tomllib), nothing else from sensectl.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from sensectl.config import DEFAULT_PLANNERS, PLANNER_NAMES, RunConfig, SensingConfig
from sensectl.safepath import NAME_PATTERN, NAME_RULE, name_problem
from sensectl.scenario_errors import (
    Loc,
    ScenarioError,
    _error_problems,
    _lines,
    _num,
    _rules_error,
    _show,
)
from sensectl.scenario_grid import SWEEPABLE_NESTED, check_sweep, grid, point_data
from sensectl.scenario_sections import (
    _DEFAULTS,
    _SECTIONS,
    CONFIG_SECTIONS,
    ActuationSection,
    InitialSection,
    Integer,
    MarkersSection,
    PathSection,
    PlannerSection,
    RobotSection,
    SimulationSection,
    _copy_section,
)

__all__ = [
    "CONFIG_SECTIONS",
    "ActuationSection",
    "InitialSection",
    "MarkersSection",
    "PathSection",
    "PlannerSection",
    "RobotSection",
    "Scenario",
    "ScenarioError",
    "SimulationSection",
    "load_scenario",
    "parse_scenario",
    "scenario_json_schema",
]

#: The digest rule's version (:func:`scenario_digest`). It is hashed with the values, so a bump
#: changes every digest: bump it when a default changes what it means (a folder written under
#: the old default must not resume silently), unless the changed parameter takes a new name.
#: Version 1 hashed every resolved value, defaults included (:func:`legacy_digest`).
DIGEST_VERSION = 2
#: What the digest leaves out: what is run, not how many or by which planners, nor what is
#: recorded (``seeds``, ``planners`` and ``simulation.record``).
_NOT_DIGESTED = (("seeds",), ("planners",), ("simulation", "record"))

#: Relative tolerance of "planner.period is an integer multiple of simulation.dt": decimal
#: periods such as 0.03 / 0.01 = 2.9999999999999996 must pass, 0.015 / 0.01 must not.
PERIOD_MULTIPLE_RTOL = 1e-9


class Scenario(BaseModel):
    """A validated scenario: one base run configuration, its seeds, planners and sweep grid.

    ``seed`` is the base entropy of every random stream; seed indices 0 .. ``seeds`` - 1 are run
    for each planner in ``planners``. ``sweep`` maps dotted paths of scalar fields to lists of
    values; the grid is their cartesian product in file order (:meth:`grid_points`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Strict()] = Field(
        description="Scenario name, used as the results folder: letters, digits, '_', '.', "
                    "'-', not starting with '.'. Required.",
        json_schema_extra={"pattern": f"^{NAME_PATTERN}$"})
    seed: Integer = Field(
        default=_DEFAULTS.seed, ge=0,
        description="Base entropy of every random stream (integer >= 0).")
    seeds: Integer = Field(
        default=1, ge=1,
        description="Number of seed indices 0 .. seeds-1 a sweep runs (integer >= 1).")
    planners: Annotated[list[Annotated[str, Strict()]], Field(min_length=1)] = Field(
        default_factory=lambda: list(DEFAULT_PLANNERS),
        description=f"Planners to run, no duplicates; a non-empty subset of {list(PLANNER_NAMES)} "
                    f"(default: the paper's {list(DEFAULT_PLANNERS)}).",
        json_schema_extra={"items": {"type": "string", "enum": list(PLANNER_NAMES)},
                           "uniqueItems": True})
    robot: RobotSection = Field(
        default_factory=RobotSection,
        description="[robot] the unicycle: wheel radius [m], wheel base [m], speed [m/s].")
    markers: MarkersSection = Field(
        default_factory=MarkersSection,
        description="[markers] marker positions [m] and R = scale * diag(noise) [m^4 s].")
    actuation: ActuationSection = Field(
        default_factory=ActuationSection,
        description="[actuation] V = scale * diag(noise) on (omega_R, omega_L) [rad^2/s].")
    initial: InitialSection = Field(
        default_factory=InitialSection,
        description="[initial] q(t0), q_hat(t0) [m, m, rad] and diag P0 [m^2, m^2, rad^2].")
    path: PathSection = Field(
        default_factory=PathSection,
        description="[path] B-spline (control points, degree), energy budget and initial guess.")
    planner: PlannerSection = Field(
        default_factory=PlannerSection,
        description="[planner] gains, update period [s], integration and regularity settings.")
    simulation: SimulationSection = Field(
        default_factory=SimulationSection,
        description="[simulation] step dt [s] and time cap [s].")
    sweep: dict[str, list[Any]] = Field(
        default_factory=dict,
        description="Grid over scalar parameters: dotted path (quoted in TOML, e.g. "
                    "\"actuation.scale\") -> non-empty list of values. The grid is the "
                    "cartesian product in file order; points are named p000, p001, ...",
        json_schema_extra={"additionalProperties": {
            "type": "array", "minItems": 1,
            "items": {"type": ["number", "integer", "string", "boolean"]}}})

    # ---- field rules ------------------------------------------------------------------------

    @field_validator("name")
    @classmethod
    def _check_name(cls, name: str) -> str:
        """:data:`sensectl.safepath.NAME`: the name is a folder below ``results/``; a path
        separator, ``..``, an absolute path, a NUL or other control character or a leading dot
        is refused, naming the field."""
        if not name:
            raise PydanticCustomError("bad_name", "must not be empty")
        if name_problem(name) is not None:
            raise PydanticCustomError(
                "bad_name", "must use {rule} (it names the results folder), got {got}",
                {"rule": NAME_RULE, "got": repr(name)})
        return name

    @field_validator("planners")
    @classmethod
    def _check_planners(cls, planners: list[str]) -> list[str]:
        problems: list[tuple[Loc, str]] = []
        known = ", ".join(repr(p) for p in PLANNER_NAMES)
        for i, planner in enumerate(planners):
            if planner not in PLANNER_NAMES:
                problems.append(((i,), f"unknown planner {planner!r} (known: {known})"))
            elif planner in planners[:i]:
                problems.append(((i,), f"duplicate planner {planner!r}"))
        if problems:
            raise _rules_error(problems)
        return planners

    @field_validator("sweep")
    @classmethod
    def _check_sweep(cls, sweep: dict[str, list[Any]]) -> dict[str, list[Any]]:
        """Each key a sweepable path, each value valid for its field (normalised: 1 -> 1.0)."""
        return check_sweep(sweep)

    # ---- cross-section rules, then the grid -------------------------------------------------

    @model_validator(mode="after")
    def _check_scenario(self) -> Self:
        dt, period = self.simulation.dt, self.planner.period
        ratio = period / dt
        k = round(ratio) if math.isfinite(ratio) else 0
        if k < 1 or abs(ratio - k) > PERIOD_MULTIPLE_RTOL * ratio:
            raise _rules_error([(("planner", "period"),
                                 f"must be a positive integer multiple of simulation.dt "
                                 f"({_num(dt)} s), got {_num(period)} s")])
        self._check_objective()
        for label, values in grid(self.sweep):
            try:
                self._point(values)
            except ScenarioError as exc:
                where = ", ".join(f"{k}={_show(v)}" for k, v in values.items())
                raise _rules_error([(("sweep",), f"grid point {label} ({where}): {line}")
                                    for line in exc.problems]) from None
        return self

    def _check_objective(self) -> None:
        """``planner.objective`` names a block the state has."""
        objective = self.planner.objective
        if objective == "landmarks" and not any(self.markers.estimated):
            raise _rules_error([(("planner", "objective"),
                                 "'landmarks' measures the estimated markers, but "
                                 "markers.estimated flags none")])
        if objective == "calibration":
            raise _rules_error([(("planner", "objective"),
                                 "'calibration' measures estimated robot parameters, which "
                                 "this version cannot estimate yet (use 'robot', 'landmarks' "
                                 "or 'full')")])

    # ---- public API -------------------------------------------------------------------------

    def to_config(self) -> RunConfig:
        """The base run's frozen configuration (the ``[sweep]`` grid is not applied).

        The sections ``[robot] [initial] [path] [planner] [simulation]`` map field by field onto
        the dataclasses of the same names in :mod:`sensectl.config` (a conformance test keeps
        the two in step); ``[markers]`` and ``[actuation]`` make the sensing configuration:
        R = markers.scale * diag(markers.noise), V = actuation.scale * diag(actuation.noise).
        """
        m, a = self.markers, self.actuation
        return RunConfig(
            seed=self.seed,
            sensing=SensingConfig(
                markers=tuple((m.position_scale * x, m.position_scale * y)
                              for x, y in m.positions),
                models=m.resolved_models(),
                keep_out=m.keep_out,
                measurement_noise=tuple(tuple(m.scale * x for x in n) if isinstance(n, tuple)
                                        else m.scale * n for n in m.noise),
                actuation_noise=(a.scale * a.noise[0], a.scale * a.noise[1]),
                estimated=tuple(m.estimated), prior=m.resolved_priors(),
                noise_growth=(m.noise_growth.distance, m.noise_growth.exponent)),
            **{name: _copy_section(getattr(self, name), config_type)
               for name, config_type in CONFIG_SECTIONS.items()},
        )

    def grid_points(self) -> list[tuple[str, dict[str, Any], Scenario]]:
        """``[(label, {path: value}, scenario at that point), ...]`` in grid order.

        Labels are ``p000``, ``p001``, ... (wider when the grid has over 1000 points); the last
        key varies fastest. Each point's scenario has an empty ``sweep``. No sweep: ``[]``.
        """
        return [(label, values, self._point(values)) for label, values in grid(self.sweep)]

    def with_overrides(self, overrides: Mapping[str, Any]) -> Scenario:
        """A copy with ``{"section.field": value, "top_level_field": value}`` applied.

        The result is validated fully; any problem (including an unknown path) raises
        :class:`ScenarioError`.
        """
        data = self.resolved()
        unknown: list[str] = []
        for path, value in overrides.items():
            parts = path.split(".")
            if len(parts) == 1 and parts[0] in type(self).model_fields:
                data[parts[0]] = value
            elif (len(parts) == 2 and parts[0] in _SECTIONS
                  and parts[1] in _SECTIONS[parts[0]].model_fields):
                data[parts[0]][parts[1]] = value
            elif len(parts) == 3 and path in SWEEPABLE_NESTED:
                data[parts[0]][parts[1]][parts[2]] = value
            else:
                unknown.append(f"{path}: unknown parameter")
        if unknown:
            raise ScenarioError(unknown, source="overrides")
        return parse_scenario(data, source="overrides")

    def resolved(self) -> dict[str, Any]:
        """JSON-able dict with every default filled in (what ``manifest.json`` stores)."""
        return self.model_dump(mode="json")

    def digest(self) -> str:
        """The key under which a results folder holds this scenario (resume or refusal): the
        sha256 hex of the values that differ from this version's defaults
        (:func:`scenario_digest`), so that a sensectl that adds a parameter with a default keeps
        every existing folder's digest, and a value written out equal to its default is the
        same scenario as one left out."""
        return scenario_digest(self.resolved(), _default_document())

    def legacy_digest(self) -> str:
        """The digest by rule version 1 (every resolved value, defaults included), which folders
        written before version 2 hold: a sweep resumes such a folder too and rewrites its
        manifest with :meth:`digest` (:func:`legacy_digest`)."""
        return legacy_digest(self.resolved())

    # ---- helpers ----------------------------------------------------------------------------

    def _point(self, values: Mapping[str, Any]) -> Scenario:
        return parse_scenario(point_data(self.resolved(), values), source="sweep point")


# --------------------------------------------------------------------------------------------
# The digest
# --------------------------------------------------------------------------------------------


def scenario_digest(resolved: Mapping[str, Any], defaults: Mapping[str, Any]) -> str:
    """sha256 hex of a resolved scenario's departures from ``defaults`` (the resolved scenario
    of defaults alone, from the same version), rule :data:`DIGEST_VERSION`.

    What enters: ``name`` always (it has no default); every other top-level value and every
    section field whose canonical JSON differs from its default's (so ``-0.0`` is not ``0.0``,
    and a section all at its defaults leaves no trace); never ``seeds``, ``planners`` or
    ``simulation.record``. The sweep enters as a list of [key, values] pairs, in file order
    (the order defines the grid and so the point labels); other keys are sorted.

    The contract that makes this safe across versions: a new parameter's default reproduces
    the behaviour before it, so a folder written before it existed holds the same scenario
    (its digest does not change); a default that changes what it means must come with a new
    parameter name or a bump of :data:`DIGEST_VERSION`, or a folder run under the old default
    would resume under the new one.
    """
    doc, base = _digestible(resolved), _digestible(defaults)
    kept: dict[str, Any] = {"digest_version": DIGEST_VERSION, "name": doc.pop("name")}
    for key, value in doc.items():
        default = base.get(key)
        if isinstance(value, dict) and isinstance(default, dict):
            fields = {k: v for k, v in value.items()
                      if k not in default or _canonical(v) != _canonical(default[k])}
            if fields:
                kept[key] = fields
        elif key not in base or _canonical(value) != _canonical(default):
            kept[key] = value
    return _sha256(kept)


def legacy_digest(resolved: Mapping[str, Any]) -> str:
    """sha256 hex of every value of a resolved scenario, defaults included (rule version 1,
    before :data:`DIGEST_VERSION` 2): what the manifests of older folders hold."""
    return _sha256(_digestible(resolved))


def _digestible(resolved: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``resolved`` without what the digest leaves out, the sweep as [key, values]
    pairs (its order is the grid's)."""
    doc = json.loads(json.dumps(resolved))
    for path in _NOT_DIGESTED:
        *sections, key = path
        table = doc
        for section in sections:
            table = table.get(section, {})
        table.pop(key, None)
    doc["sweep"] = [[key, values] for key, values in doc.get("sweep", {}).items()]
    return dict(doc)


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def _sha256(doc: Mapping[str, Any]) -> str:
    return hashlib.sha256(_canonical(doc).encode("utf-8")).hexdigest()


@functools.cache
def _defaults_json() -> str:
    return json.dumps(Scenario(name="defaults").resolved())


def _default_document() -> dict[str, Any]:
    """The resolved scenario of defaults alone (a fresh copy; its ``name`` is a placeholder,
    never compared)."""
    doc: dict[str, Any] = json.loads(_defaults_json())
    return doc


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------

_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")
_TOML_END = re.compile(r"\s*\(at end of document\)$")


def _toml_problem(source: str, text: str, exc: tomllib.TOMLDecodeError) -> str:
    message = str(exc)
    lineno = getattr(exc, "lineno", None)  # Python >= 3.14 has the attributes
    colno = getattr(exc, "colno", None)
    if (match := _TOML_POSITION.search(message)) is not None:
        lineno, colno = int(match.group(1)), int(match.group(2))
        message = message[: match.start()]
    elif (match := _TOML_END.search(message)) is not None:
        lines = text.split("\n")
        lineno, colno = len(lines), len(lines[-1]) + 1
        message = message[: match.start()] + " at end of document"
    if lineno is None:
        return f"{source}: not valid TOML: {message}"
    return f"{source}: not valid TOML at line {lineno}, column {colno}: {message}"


def load_scenario(path: str | Path) -> Scenario:
    """Read, parse and validate a scenario TOML file.

    Raises :class:`ScenarioError` if the file is missing, unreadable, not UTF-8, empty (or only
    comments), not TOML (the line and column are given) or fails validation.
    """
    file = Path(path)
    source = str(file)
    try:
        raw = file.read_bytes()
    except FileNotFoundError:
        raise ScenarioError([f"{source}: file not found"], source) from None
    except IsADirectoryError:
        raise ScenarioError([f"{source}: is a directory, not a scenario file"], source) from None
    except OSError as exc:
        raise ScenarioError([f"{source}: cannot read ({exc.strerror or exc})"], source) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError([f"{source}: not UTF-8 text (bad byte at offset {exc.start})"],
                            source) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([_toml_problem(source, text, exc)], source) from None
    if not data:
        raise ScenarioError([f"{source}: empty scenario file (at least `name = \"...\"` is "
                             f"needed)"], source)
    return parse_scenario(data, source)


def parse_scenario(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a scenario given as a dict (e.g. parsed TOML or a ``resolved()`` manifest).

    Raises :class:`ScenarioError` with one line per problem.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError([f"{source}: expected a table of scenario fields, got "
                             f"{_show(data)}"], source)
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_lines(_error_problems(exc)), source) from None


def scenario_json_schema() -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a scenario file, as a JSON-able dict."""
    schema = Scenario.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}

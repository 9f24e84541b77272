"""Scenario files: pydantic models of the user's TOML, validated once, turned into a RunConfig.

A scenario is a TOML file with top-level ``name``, ``seed``, ``seeds``, ``planners``, the sections
``[robot] [markers] [actuation] [initial] [path] [planner] [simulation]`` and an optional
``[sweep]`` grid. Every field has a default equal to the :mod:`sensectl.config` dataclass
default (only ``name`` is required), so a missing section is fine; unknown keys anywhere are not.

Validation happens here, at the edge, and only here: :func:`load_scenario` and
:func:`parse_scenario` raise :class:`ScenarioError` with one short line per problem, each starting
with the dotted path of the field, e.g. ``markers.noise[1]: must be > 0``. Keys that contain dots
(the ``[sweep]`` parameters) are quoted as in TOML: ``sweep."actuation.scale"[2]: must be > 0``.

Units are SI, angles in radians, time in seconds; state order (x, y, theta), input order
(omega_R, omega_L). R and V are continuous-time intensities (``docs/method.md``, "Noise
conventions").

Layering: this module imports :mod:`sensectl.config` (and pydantic, tomllib), nothing else from
sensectl.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Self, TypeVar, cast, get_origin

from pydantic import (
    AllowInfNan,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from sensectl.config import (
    DEFAULT_PLANNERS,
    PLANNER_NAMES,
    InitialConfig,
    PathConfig,
    PlannerConfig,
    RobotConfig,
    RunConfig,
    SensingConfig,
    SimulationConfig,
    parse_record,
)

__all__ = [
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

#: Two markers closer than this [m] coincide: their rows of H would be (numerically) equal.
MARKER_MIN_DISTANCE = 1e-9
#: Relative tolerance of "planner.period is an integer multiple of simulation.dt": decimal
#: periods such as 0.03 / 0.01 = 2.9999999999999996 must pass, 0.015 / 0.01 must not.
PERIOD_MULTIPLE_RTOL = 1e-9

_DEFAULTS = RunConfig()
_C = TypeVar("_C")

# --------------------------------------------------------------------------------------------
# Problems: one (location, message) pair per problem, formatted as "dotted.path[i]: message".
# --------------------------------------------------------------------------------------------

Loc = tuple[str | int, ...]

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class ScenarioError(Exception):
    """A scenario that cannot be used; ``problems`` holds one line per problem.

    Each line starts with the dotted path of the offending field (``path.energy: must be > 0``);
    problems with the file itself (missing, unreadable, empty, not TOML) start with the file
    path instead. ``str(exc)`` is the lines joined by newlines; ``source`` names the file or
    ``"<dict>"``.
    """

    problems: list[str]
    source: str

    def __init__(self, problems: Sequence[str], source: str = "<dict>") -> None:
        self.problems = list(problems)
        self.source = source
        super().__init__("\n".join(self.problems))

    def __str__(self) -> str:
        return "\n".join(self.problems)

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across process pools
        return (type(self), (self.problems, self.source))


def _format_loc(loc: Loc) -> str:
    """``('markers', 'positions', 1)`` -> ``markers.positions[1]``; dotted keys are quoted."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            key = part if _IDENTIFIER.fullmatch(part) else json.dumps(part)
            out += f".{key}" if out else key
    return out


def _line(loc: Loc, message: str) -> str:
    path = _format_loc(loc)
    return f"{path}: {message}" if path else message


def _num(value: Any) -> str:
    """A bound or value as a human writes it: 0.0 -> '0', 1e-09 -> '1e-09'."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return str(value)


def _show(value: Any) -> str:
    """What the user wrote, in TOML spelling, short."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _rules_error(problems: Sequence[tuple[Loc, str]]) -> PydanticCustomError:
    """Cross-field problems of one validator, with locations relative to where it runs."""
    summary = "; ".join(_line(loc, msg) for loc, msg in problems)
    return PydanticCustomError("scenario_rules", "{summary}", {"summary": summary,
                                                               "problems": list(problems)})


def _length_error_is_spurious(error: Mapping[str, Any]) -> bool:
    """pydantic adds a length error when an *item* fails; drop it if the raw length was fine."""
    raw = error.get("input")
    ctx = error.get("ctx") or {}
    if not isinstance(raw, list | tuple):
        return False
    return int(ctx.get("min_length", 0)) <= len(raw) <= int(ctx.get("max_length", len(raw)))


def _error_problems(exc: ValidationError, prefix: Loc = ()) -> list[tuple[Loc, str]]:
    """Turn a pydantic ValidationError into short (location, message) pairs."""
    out: list[tuple[Loc, str]] = []
    for error in exc.errors(include_url=False):
        loc: Loc = prefix + tuple(error["loc"])
        kind = error["type"]
        ctx = error.get("ctx") or {}
        got = _show(error.get("input"))
        message: str
        if kind == "scenario_rules":
            out.extend((loc + tuple(sub), msg) for sub, msg in ctx["problems"])
            continue
        if kind in ("too_short", "too_long") and _length_error_is_spurious(error):
            continue
        if kind == "invalid_key" or (loc and loc[-1] == "[key]"):
            # a non-string key (only possible from Python dicts): name the table holding it
            table = loc[:-2] if loc and loc[-1] == "[key]" else loc[:-1]
            out.append((table, f"keys must be strings, got {got}"))
            continue
        if kind == "missing":
            message = "required"
        elif kind == "extra_forbidden":
            message = "unknown key"
        elif kind in ("float_type", "float_parsing"):
            message = f"expected a number, got {got}"
        elif kind in ("int_type", "int_parsing", "int_from_float"):
            message = f"expected an integer, got {got}"
        elif kind in ("bool_type", "bool_parsing"):
            message = f"expected true or false, got {got}"
        elif kind == "string_type":
            message = f"expected a string, got {got}"
        elif kind == "finite_number":
            message = f"must be finite, got {got}"
        elif kind == "greater_than":
            message = f"must be > {_num(ctx['gt'])}"
        elif kind == "greater_than_equal":
            message = f"must be >= {_num(ctx['ge'])}"
        elif kind == "less_than":
            message = f"must be < {_num(ctx['lt'])}"
        elif kind == "less_than_equal":
            message = f"must be <= {_num(ctx['le'])}"
        elif kind == "too_short":
            n = int(ctx["min_length"])
            message = "must not be empty" if n == 1 else f"expected at least {n} values, got {got}"
        elif kind == "too_long":
            message = f"expected at most {ctx['max_length']} values, got {got}"
        elif kind in ("list_type", "tuple_type"):
            message = f"expected a list, got {got}"
        elif kind in ("dict_type", "model_type", "model_attributes_type"):
            message = f"expected a table, got {got}"
        elif kind == "literal_error":
            message = f"must be {ctx['expected']}, got {got}"
        else:  # our own PydanticCustomErrors carry a finished message
            message = str(error["msg"])
        out.append((loc, message))
    return out


def _lines(problems: Sequence[tuple[Loc, str]]) -> list[str]:
    lines = [_line(loc, msg) for loc, msg in problems]
    return list(dict.fromkeys(lines))  # dedupe, keep order


# --------------------------------------------------------------------------------------------
# Field types. Strict scalars: an int where a float is expected is fine, a bool or a string is
# not; NaN and inf are rejected everywhere.
# --------------------------------------------------------------------------------------------

Real = Annotated[float, Strict(), AllowInfNan(False)]
PositiveReal = Annotated[Real, Field(gt=0)]
NonNegativeReal = Annotated[Real, Field(ge=0)]
Integer = Annotated[int, Strict()]
Flag = Annotated[bool, Strict()]


def _exact_length(n: int) -> BeforeValidator:
    """Reject a list of the wrong length with one message (not one 'missing' per item)."""

    def check(value: Any) -> Any:
        if isinstance(value, list | tuple) and len(value) != n:
            raise PydanticCustomError("wrong_length", "expected {n} values, got {m}",
                                      {"n": n, "m": len(value)})
        return value

    return BeforeValidator(check)


Vec2 = Annotated[tuple[Real, Real], _exact_length(2)]
Vec3 = Annotated[tuple[Real, Real, Real], _exact_length(3)]
PositiveVec2 = Annotated[tuple[PositiveReal, PositiveReal], _exact_length(2)]
NonNegativeVec2 = Annotated[tuple[NonNegativeReal, NonNegativeReal], _exact_length(2)]
PositiveVec3 = Annotated[tuple[PositiveReal, PositiveReal, PositiveReal], _exact_length(3)]

_SECTION_CONFIG = ConfigDict(extra="forbid", frozen=True)


class RobotSection(BaseModel):
    """``[robot]``: the differential-drive unicycle of Sec. V (lengths [m], speed [m/s]).

    The paper leaves r and b open; r = 0.1 m, b = 0.5 m give Table I magnitudes
    (``docs/method.md``, "Assumptions the paper leaves open").
    """

    model_config = _SECTION_CONFIG

    wheel_radius: PositiveReal = Field(
        default=_DEFAULTS.robot.wheel_radius,
        description="Wheel radius r [m] (> 0). Not stated in the paper; 0.1 m assumed.")
    wheel_base: PositiveReal = Field(
        default=_DEFAULTS.robot.wheel_base,
        description="Distance b between the wheel centres [m] (> 0). Not stated; 0.5 m assumed.")
    speed: PositiveReal = Field(
        default=_DEFAULTS.robot.speed,
        description="Constant forward speed v of the timing law [m/s] (> 0); the paper uses 1.")


class MarkersSection(BaseModel):
    """``[markers]``: fixed markers and how each is measured.

    Marker j at (x_j, y_j) [m] gives z_j = h(q; m_j) + nu_j with the marker's sensor model:
    ``squared_range`` (x - x_j)^2 + (y - y_j)^2 (eq. 20, the paper's), ``range`` the distance,
    ``bearing`` the world-frame azimuth atan2(y_j - y, x_j - x), ``relative_bearing`` that
    azimuth minus theta (in the robot's frame). The measurement noise intensity is
    R = scale * diag(noise) (continuous time: a step of dt draws covariance R / dt), each entry
    in its model's units: m^4 s (squared range), m^2 s (range), rad^2 s (bearings).
    """

    model_config = _SECTION_CONFIG

    positions: Annotated[tuple[Vec2, ...], Field(min_length=1)] = Field(
        default=_DEFAULTS.sensing.markers,
        description="Marker positions [[x, y], ...] [m]; at least one, no two coinciding. The "
                    "paper puts two at (0, +d) and (0, -d) without giving d; d = 1 m assumed.")
    model: Literal["squared_range", "range", "bearing", "relative_bearing"] = Field(
        default="squared_range",
        description="Sensor model of every marker: 'squared_range' (the paper's, eq. 20; R in "
                    "m^4 s), 'range' (m^2 s), 'bearing' (world-frame azimuth, rad^2 s) or "
                    "'relative_bearing' (azimuth in the robot's frame, rad^2 s).")
    models: tuple[Literal["squared_range", "range", "bearing", "relative_bearing"], ...] = Field(
        default=(),
        description="Per-marker sensor models, one per position (mixed suites); empty: every "
                    "marker has `model`.")
    noise: Annotated[tuple[PositiveReal, ...], Field(min_length=1)] = Field(
        default=_DEFAULTS.sensing.measurement_noise,
        description="Diagonal of R before scaling, one intensity per marker (> 0), in its "
                    "model's units (m^4 s for a squared range). Table I: R = 0.9 I.")
    scale: PositiveReal = Field(
        default=1.0,
        description="Factor multiplying every entry of noise (> 0, dimensionless): "
                    "R = scale * diag(noise). Handy to sweep.")
    position_scale: PositiveReal = Field(
        default=1.0,
        description="Factor multiplying every marker position (> 0, dimensionless): the "
                    "layout scaled about the origin, e.g. the spacing d of the paper's markers "
                    "at (0, +-d). Handy to sweep.")
    keep_out: NonNegativeReal = Field(
        default=_DEFAULTS.sensing.keep_out,
        description="Radius [m] (>= 0) the pre-planning NLP keeps the path away from every "
                    "marker whose measurement is singular there (range, bearing, relative "
                    "bearing; not the squared range): their information grows without bound "
                    "at the marker. 0 turns it off.")

    def resolved_models(self) -> tuple[str, ...]:
        """Each marker's model: ``models``, or ``model`` for every marker."""
        return tuple(self.models) if self.models else (self.model,) * len(self.positions)

    @model_validator(mode="after")
    def _check_markers(self) -> Self:
        problems: list[tuple[Loc, str]] = []
        if len(self.noise) != len(self.positions):
            problems.append((("noise",), f"expected {len(self.positions)} values (one per "
                                         f"marker), got {len(self.noise)}"))
        if self.models and len(self.models) != len(self.positions):
            problems.append((("models",), f"expected {len(self.positions)} values (one per "
                                          f"marker) or none, got {len(self.models)}"))
        for i, j in itertools.combinations(range(len(self.positions)), 2):
            (xi, yi), (xj, yj) = self.positions[i], self.positions[j]
            if math.hypot(xi - xj, yi - yj) < MARKER_MIN_DISTANCE:
                problems.append((("positions",), f"entries [{i}] and [{j}] coincide (closer "
                                                 f"than {MARKER_MIN_DISTANCE:g} m)"))
        if problems:
            raise _rules_error(problems)
        return self


class ActuationSection(BaseModel):
    """``[actuation]``: noise on the wheel speeds (omega_R, omega_L).

    V = scale * diag(noise) [rad^2/s], a continuous-time intensity, positive semi-definite:
    an entry may be 0 (no noise on that wheel; V = 0 makes the robot noise-free, and then CG's
    and CRE's predictions coincide). OG's filter ignores V by the planner's choice, not here.
    """

    model_config = _SECTION_CONFIG

    noise: NonNegativeVec2 = Field(
        default=_DEFAULTS.sensing.actuation_noise,
        description="Diagonal of V before scaling, on (omega_R, omega_L) [rad^2/s] (>= 0). "
                    "Table I: V = 0.9 I.")
    scale: PositiveReal = Field(
        default=1.0,
        description="Factor multiplying noise (> 0, dimensionless): V = scale * diag(noise).")


class InitialSection(BaseModel):
    """``[initial]``: true start q(t0), the filter's estimate q_hat(t0) and diag P0.

    States are (x [m], y [m], theta [rad]); covariance entries are [m^2, m^2, rad^2].
    """

    model_config = _SECTION_CONFIG

    state: Vec3 = Field(
        default=_DEFAULTS.initial.state,
        description="True initial state q(t0) = (x [m], y [m], theta [rad]).")
    estimate: Vec3 = Field(
        default=_DEFAULTS.initial.estimate,
        description="Initial estimate q_hat(t0) = (x [m], y [m], theta [rad]) of the EKF.")
    covariance: PositiveVec3 = Field(
        default=_DEFAULTS.initial.covariance,
        description="Diagonal of the initial covariance P0 [m^2, m^2, rad^2] (> 0).")


class PathSection(BaseModel):
    """``[path]``: the clamped B-spline of the flat outputs (x, y) and its energy budget.

    ``degree`` must be >= 3: the unicycle's flatness map gives theta from gamma' and omega
    (hence the wheel speeds u and the energy integrand) from gamma''. A clamped spline of
    degree alpha with simple knots is C^(alpha-1), so only alpha >= 3 keeps gamma'' and the
    inputs continuous along the path; alpha <= 5 keeps the basis well conditioned. The
    energy E = integral of sqrt(u^T M u) dt is in [m] with M = r^2 I (rim speeds).
    """

    model_config = _SECTION_CONFIG

    control_points: Integer = Field(
        default=_DEFAULTS.path.control_points, ge=4,
        description="Number N of control points (integer >= 4 and >= degree + 1). Table I: 6.")
    degree: Integer = Field(
        default=_DEFAULTS.path.degree, ge=3, le=5,
        description="B-spline degree alpha (integer 3..5; >= 3 so that gamma'' and the wheel "
                    "speeds are continuous). Table I: 3.")
    energy: PositiveReal = Field(
        default=_DEFAULTS.path.energy,
        description="Energy budget E_bar of eq. (6) [m with M = r^2 I] (> 0). Sec. V: 15.46.")
    energy_weight: PositiveVec2 = Field(
        default=_DEFAULTS.path.energy_weight,
        description="Diagonal of the energy weight M on (omega_R, omega_L) [m^2/rad^2] (> 0). "
                    "Not stated; M = r^2 I assumed (energy in rim speeds).")
    energy_units: Literal["weights", "rim", "wheel"] = Field(
        default=_DEFAULTS.path.energy_units,
        description="The energy weight M of eq. (6): 'weights' (diag energy_weight, as given), "
                    "'rim' (M = r^2 I: energy in rim travel [m], with the robot's wheel radius "
                    "r) or 'wheel' (M = I: in wheel rotation [rad]). Lets a sweep over "
                    "robot.wheel_radius keep either reading.")
    initial: Literal["straight", "random"] = Field(
        default=_DEFAULTS.path.initial,
        description="Initial guess of the optimising planners: 'straight' (along q_hat(t0)'s "
                    "heading, scaled to the budget) or 'random' (the seed's random path).")
    random_turn_std: PositiveReal = Field(
        default=_DEFAULTS.path.random_turn_std,
        description="Std of the heading change between consecutive random control points [rad] "
                    "(> 0).")
    random_turn_max: PositiveReal = Field(
        default=_DEFAULTS.path.random_turn_max,
        description="Clip of that heading change [rad] (> 0), so random paths have no cusps.")

    @model_validator(mode="after")
    def _check_path(self) -> Self:
        if self.control_points < self.degree + 1:
            raise _rules_error([(("control_points",), f"must be >= degree + 1 = "
                                                      f"{self.degree + 1}, got "
                                                      f"{self.control_points}")])
        return self


class PlannerSection(BaseModel):
    """``[planner]``: the gradient task law of Sec. IV and its numerics (PlannerConfig).

    Gains are [1/s] (K4 [m^2/s]); the update period [s] must be a positive integer multiple of
    ``simulation.dt``; the regularity thresholds are speeds along s, |gamma'(s)| [m].
    """

    model_config = _SECTION_CONFIG

    schatten_mu: Real = Field(
        default=_DEFAULTS.planner.schatten_mu, le=0,
        description="The information criterion, Kiefer's phi_p family through the Schatten "
                    "exponent mu of eq. (9) (<= 0): ||P^-1||_mu = (sum lambda_i^mu)^(1/mu). "
                    "mu -> -inf is E-optimal (lambda_min; the paper asks mu << -1), mu = -1 "
                    "A-optimal (1 / tr P), mu = 0 D-optimal (det(P^-1)^(1/3), the geometric "
                    "mean of the eigenvalues). Not stated; -10 assumed.")
    period: PositiveReal = Field(
        default=_DEFAULTS.planner.period,
        description="Time between planner updates [s] (> 0, an integer multiple of "
                    "simulation.dt); the control points are integrated with this step.")
    horizon_steps: Integer = Field(
        default=_DEFAULTS.planner.horizon_steps, ge=10,
        description="Fixed RK4 steps of eq. (7) over the remaining horizon [s_t, 1] "
                    "(integer >= 10).")
    quadrature_nodes: Integer = Field(
        default=_DEFAULTS.planner.quadrature_nodes, ge=10,
        description="Nodes of the energy and regularity integrals over [s_t, 1] "
                    "(integer >= 10).")
    gain_coherency: NonNegativeReal = Field(
        default=_DEFAULTS.planner.gain_coherency,
        description="State-coherency gain K1 [1/s] (>= 0); keep K1 * period well under 1.")
    gain_regularity: NonNegativeReal = Field(
        default=_DEFAULTS.planner.gain_regularity,
        description="Flatness-regularity gain K2 [1/s] (>= 0).")
    gain_energy: NonNegativeReal = Field(
        default=_DEFAULTS.planner.gain_energy,
        description="Energy-constraint gain K3 (lambda_3) [1/s] (>= 0).")
    gain_information: NonNegativeReal = Field(
        default=_DEFAULTS.planner.gain_information,
        description="Information gain K4 [m^2/s] (>= 0): speed of ascent along "
                    "grad log ||P^-1||_mu.")
    step_cap: PositiveReal = Field(
        default=_DEFAULTS.planner.step_cap,
        description="Largest control-point displacement of the information task per update "
                    "[m] (> 0).")
    regularity_speed_cap: PositiveReal = Field(
        default=_DEFAULTS.planner.regularity_speed_cap,
        description="Saturation of the regularity task's rate [m/s] (> 0): it asks for "
                    "-min(K2 U, c |grad U|), so that alone it moves the control points at most "
                    "c m/s (U grows without bound as |gamma'| nears delta_min).")
    delta_min: NonNegativeReal = Field(
        default=_DEFAULTS.planner.delta_min,
        description="Regularity: |gamma'(s)| may never reach this [m] (>= 0).")
    delta_max: PositiveReal = Field(
        default=_DEFAULTS.planner.delta_max,
        description="Regularity: the potential vanishes above this |gamma'(s)| [m] "
                    "(> delta_min).")
    preplan: Literal["nlp", "law"] = Field(
        default=_DEFAULTS.planner.preplan,
        description="Pre-planning from q_hat(t0) before the robot moves: 'nlp' (the planner's "
                    "measure maximised by SLSQP under coherency, energy and regularity; the law "
                    "as fallback) or 'law' (preplan_iterations updates of the task law). The "
                    "random planner is always pre-planned by the law.")
    preplan_iterations: Integer = Field(
        default=_DEFAULTS.planner.preplan_iterations, ge=0,
        description="Task-law iterations from q_hat(t0) of the 'law' pre-planner, and of the "
                    "NLP's fallback (integer >= 0).")
    preplan_straight_start: Flag = Field(
        default=_DEFAULTS.planner.preplan_straight_start,
        description="Whether the 'nlp' pre-planner also solves from the straight guess when "
                    "the initial guess is another (the better local optimum is kept).")
    nlp_max_iterations: Integer = Field(
        default=_DEFAULTS.planner.nlp_max_iterations, ge=1,
        description="Most SLSQP iterations of one NLP solve (integer >= 1).")
    nlp_tolerance: PositiveReal = Field(
        default=_DEFAULTS.planner.nlp_tolerance, lt=1,
        description="SLSQP's ftol on -log J (0 < value < 1).")
    nlp_regularity_samples: Integer = Field(
        default=_DEFAULTS.planner.nlp_regularity_samples, ge=2,
        description="Points of [0, 1] where the NLP imposes |gamma'(s)| >= delta_max "
                    "(integer >= 2).")
    optimum_starts: Integer = Field(
        default=_DEFAULTS.planner.optimum_starts, ge=0,
        description="Starts of the multi-start NLP that bounds the pre-plan (the offline "
                    "optimum): the straight guess, the seed's random path and further random "
                    "paths (integer >= 0; 0 turns it off, 1 uses the straight guess only). Not "
                    "for the random planner.")
    replan: Flag = Field(
        default=_DEFAULTS.planner.replan,
        description="Re-plan online (true, the paper: the task law every period) or execute "
                    "the pre-planned path open loop on the plan (false; the EKF still runs). "
                    "For the random planner, false follows the seed's random path as drawn and "
                    "scaled, without the law.")
    og_models_actuation_noise: Flag = Field(
        default=_DEFAULTS.planner.og_models_actuation_noise,
        description="Whether OG's EKF uses V (true) or V = 0 (false, as in the paper).")
    prediction: Literal["propagated", "sum"] = Field(
        default=_DEFAULTS.planner.prediction,
        description="CRE's predicted information: 'propagated' (eq. 7 from the filter's P^-1, "
                    "the default) or 'sum' (Problem 2's literal memory + future sum).")

    @model_validator(mode="after")
    def _check_planner(self) -> Self:
        if self.delta_max <= self.delta_min:
            raise _rules_error([(("delta_max",), f"must be > delta_min "
                                                 f"({_num(self.delta_min)}), got "
                                                 f"{_num(self.delta_max)}")])
        return self


class SimulationSection(BaseModel):
    """``[simulation]``: the closed-loop integration step and time cap [s]."""

    model_config = _SECTION_CONFIG

    dt: PositiveReal = Field(
        default=_DEFAULTS.simulation.dt,
        description="Simulation and EKF step [s] (> 0); noise is drawn with covariance "
                    "R / dt and V / dt.")
    time_cap: PositiveReal = Field(
        default=_DEFAULTS.simulation.time_cap,
        description="Cap on simulated time [s] (> 0): a run still moving then ends with "
                    "status 'timeout'.")
    noise: Literal["intensity", "per_step"] = Field(
        default=_DEFAULTS.simulation.noise,
        description="How markers.noise (R) and actuation.noise (V) are read: 'intensity' "
                    "(continuous-time intensities: a step of dt draws covariance R / dt and "
                    "V / dt; the only reading under which the EKF matches eq. 7 as dt -> 0) or "
                    "'per_step' (the covariances of one sample: a step draws R and V, and the "
                    "planner's continuous model uses R dt and V dt). The paper does not say.")
    record: str = Field(
        default=_DEFAULTS.simulation.record,
        description="Which runs write recording.rrd and recording.mcap: 'all', 'none' or "
                    "'first:K' (every planner and grid point of the K lowest seed indices a "
                    "command runs; `sensectl run` runs one seed, so any K >= 1 records it). "
                    "Every run keeps its tables. `--record` / `--no-record` override it. Not "
                    "a parameter of the runs: it is left out of the scenario digest (a folder "
                    "resumes under another choice) and cannot be swept.")

    @field_validator("record")
    @classmethod
    def _check_record(cls, value: str) -> str:
        try:
            parse_record(value)
        except ValueError as exc:
            raise PydanticCustomError("bad_record", str(exc)) from None
        return value.strip().lower()


_SECTIONS: dict[str, type[BaseModel]] = {
    "robot": RobotSection,
    "markers": MarkersSection,
    "actuation": ActuationSection,
    "initial": InitialSection,
    "path": PathSection,
    "planner": PlannerSection,
    "simulation": SimulationSection,
}
#: Scenario sections copied field by field onto the RunConfig dataclass of the same name.
CONFIG_SECTIONS: dict[str, type[Any]] = {
    "robot": RobotConfig,
    "initial": InitialConfig,
    "path": PathConfig,
    "planner": PlannerConfig,
    "simulation": SimulationConfig,
}


def _copy_section(section: BaseModel, config_type: type[_C]) -> _C:
    """The config dataclass with every field taken from the validated section of the same
    name (lists become tuples: the configs are frozen and hashable)."""
    values = {
        name: tuple(v) if isinstance(v := getattr(section, name), list) else v
        for name in (f.name for f in dataclasses.fields(cast(Any, config_type)))
    }
    return config_type(**values)


#: Top-level fields a sweep may not vary: they name the run, its seeds and planners, or the grid.
_UNSWEEPABLE = ("name", "seed", "seeds", "planners", "sweep", "simulation.record")


def _scalar_adapters() -> tuple[dict[str, TypeAdapter[Any]], frozenset[str]]:
    """Validators of every sweepable dotted path, and the set of list-valued paths."""
    scalars: dict[str, TypeAdapter[Any]] = {}
    lists: set[str] = set()
    for section, model in _SECTIONS.items():
        for field_name, info in model.model_fields.items():
            path = f"{section}.{field_name}"
            if path in _UNSWEEPABLE:
                continue
            if get_origin(info.annotation) in (tuple, list):
                lists.add(path)
            else:
                annotation: Any = info.annotation
                if info.metadata:  # the field's constraints (Strict, Gt, ...) travel along
                    annotation = cast(Any, Annotated)[(annotation, *info.metadata)]
                scalars[path] = TypeAdapter(annotation)
    return scalars, frozenset(lists)


_NAME = re.compile(r"[A-Za-z0-9_.-]+")


class Scenario(BaseModel):
    """A validated scenario: one base run configuration, its seeds, planners and sweep grid.

    ``seed`` is the base entropy of every random stream; seed indices 0 .. ``seeds`` - 1 are run
    for each planner in ``planners``. ``sweep`` maps dotted paths of scalar fields to lists of
    values; the grid is their cartesian product in file order (:meth:`grid_points`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Strict()] = Field(
        description="Scenario name, used as the results folder: letters, digits, '_', '.', "
                    "'-' (not only dots). Required.")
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
        if not name:
            raise PydanticCustomError("bad_name", "must not be empty")
        if not _NAME.fullmatch(name) or set(name) == {"."}:
            raise PydanticCustomError(
                "bad_name", "must use only letters, digits, '_', '.', '-' and not be only "
                            "dots (it names the results folder), got {got}", {"got": repr(name)})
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
        problems: list[tuple[Loc, str]] = []
        normalised: dict[str, list[Any]] = {}
        for key, values in sweep.items():
            adapter = _SCALAR_ADAPTERS.get(key)
            if adapter is None:
                if key in _UNSWEEPABLE:
                    reason = ("cannot be swept (it chooses what is recorded, not what is run)"
                              if key == "simulation.record" else
                              "cannot be swept (it names the run, its seeds or its planners)")
                elif key in _LIST_PATHS:
                    reason = "is a list; only scalar parameters can be swept"
                else:
                    reason = "unknown parameter (expected a dotted path such as actuation.scale)"
                problems.append(((key,), reason))
                continue
            if not values:
                problems.append(((key,), "must not be empty"))
                continue
            out: list[Any] = []
            for j, value in enumerate(values):
                try:
                    out.append(adapter.validate_python(value))
                except ValidationError as exc:
                    problems.extend(_error_problems(exc, (key, j)))
            for j, value in enumerate(out):
                if value in out[:j]:
                    problems.append(((key,), f"duplicate value {_show(value)}"))
                    break
            normalised[key] = out
        if problems:
            raise _rules_error(problems)
        return normalised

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
        for label, values in self._grid():
            try:
                self._point(values)
            except ScenarioError as exc:
                where = ", ".join(f"{k}={_show(v)}" for k, v in values.items())
                raise _rules_error([(("sweep",), f"grid point {label} ({where}): {line}")
                                    for line in exc.problems]) from None
        return self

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
                measurement_noise=tuple(m.scale * n for n in m.noise),
                actuation_noise=(a.scale * a.noise[0], a.scale * a.noise[1])),
            **{name: _copy_section(getattr(self, name), config_type)
               for name, config_type in CONFIG_SECTIONS.items()},
        )

    def grid_points(self) -> list[tuple[str, dict[str, Any], Scenario]]:
        """``[(label, {path: value}, scenario at that point), ...]`` in grid order.

        Labels are ``p000``, ``p001``, ... (wider when the grid has over 1000 points); the last
        key varies fastest. Each point's scenario has an empty ``sweep``. No sweep: ``[]``.
        """
        return [(label, values, self._point(values)) for label, values in self._grid()]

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
            else:
                unknown.append(f"{path}: unknown parameter")
        if unknown:
            raise ScenarioError(unknown, source="overrides")
        return parse_scenario(data, source="overrides")

    def resolved(self) -> dict[str, Any]:
        """JSON-able dict with every default filled in (what ``manifest.json`` stores)."""
        return self.model_dump(mode="json")

    def digest(self) -> str:
        """sha256 hex of the canonical JSON of :meth:`resolved` without ``seeds``/``planners``
        (and ``simulation.record``, which chooses what is written, not what is run).

        Keys are sorted, except the sweep's, whose order defines the grid (and so the point
        labels): it enters as a list of [key, values] pairs.
        """
        doc = self.resolved()
        del doc["seeds"], doc["planners"]
        doc["simulation"].pop("record", None)  # what is recorded, not what is run
        doc["sweep"] = [[key, values] for key, values in doc["sweep"].items()]
        blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                          allow_nan=False)
        return hashlib.sha256(blob.encode("utf-8")).hexdigest()

    # ---- helpers ----------------------------------------------------------------------------

    def _grid(self) -> list[tuple[str, dict[str, Any]]]:
        if not self.sweep:
            return []
        keys = list(self.sweep)
        combos = list(itertools.product(*self.sweep.values()))
        width = max(3, len(str(len(combos) - 1)))
        return [(f"p{i:0{width}d}", dict(zip(keys, combo, strict=True)))
                for i, combo in enumerate(combos)]

    def _point(self, values: Mapping[str, Any]) -> Scenario:
        data = self.resolved()
        data["sweep"] = {}
        for path, value in values.items():
            section, field_name = path.split(".")
            data[section][field_name] = value
        return parse_scenario(data, source="sweep point")


_SCALAR_ADAPTERS, _LIST_PATHS = _scalar_adapters()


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

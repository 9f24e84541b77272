"""The sections of a scenario file: one frozen pydantic model per ``[table]``.

``[robot] [markers] [actuation] [initial] [path] [planner] [simulation]``, built from strict
field types (an int where a float is expected is fine, a bool or a string is not; NaN and inf
are rejected), each field defaulting to the :mod:`sensectl.config` dataclass default; also
``CONFIG_SECTIONS`` and :func:`_copy_section`, which copy five of them field by field onto
the ``RunConfig`` dataclasses of the same names. Units are SI, angles in radians, time in
seconds; state order (x, y, theta), input order (omega_R, omega_L); R and V are
continuous-time intensities (``docs/method.md``, "Noise conventions"). Layering: this module
imports :mod:`sensectl.config` and :mod:`sensectl.scenario_errors` (and pydantic); the sensor
registry (:data:`sensectl.core.sensors.MODELS`, which loads the compiled core) only when a
scenario names a sensor model or the schema is printed, so validating a scenario stays light.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Annotated, Any, Literal, Self, TypeVar, cast

from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from sensectl.config import (
    InitialConfig,
    PathConfig,
    PlannerConfig,
    RobotConfig,
    RunConfig,
    SimulationConfig,
    parse_record,
)
from sensectl.scenario_errors import UNION_TAGS as NOISE_TAGS
from sensectl.scenario_errors import Loc, _num, _rules_error


def _sensor_model(value: str) -> str:
    """A sensor's name: one of the registry's row models (:data:`sensectl.core.sensors.NAMES`)
    or compound sensors (:data:`~sensectl.core.sensors.COMPOUND`)."""
    from sensectl.core.sensors import SENSOR_NAMES  # the registry, loaded when a model is named

    if value not in SENSOR_NAMES:
        *head, last = (repr(n) for n in SENSOR_NAMES)
        raise PydanticCustomError("literal_error", "Input should be {expected}",
                                  {"expected": f"{', '.join(head)} or {last}" if head else last})
    return value


def _sensor_models_schema(schema: dict[str, Any]) -> None:
    """The schema of a sensor-model field: the registry's names as its ``enum``, and each
    model's noise units in its description (read when the schema is printed)."""
    from sensectl.core.sensors import COMPOUND, MODELS, NAMES, SENSOR_NAMES

    target = schema.get("items", schema) if schema.get("type") == "array" else schema
    target["enum"] = list(SENSOR_NAMES)
    units = [f"'{m.NAME}' (R in {m.NOISE_UNITS})" for m in MODELS]
    units += [f"'{name}' (a {rows[0]} row and a {rows[1]} row per marker; its noise a pair "
              f"[{MODELS[NAMES.index(rows[0])].NOISE_UNITS}, "
              f"{MODELS[NAMES.index(rows[1])].NOISE_UNITS}])" for name, rows in COMPOUND.items()]
    schema["description"] = f"{schema.get('description', '')} Models: {', '.join(units)}.".strip()


#: A sensor model's name, validated against the registry.
SensorModel = Annotated[str, Strict(), AfterValidator(_sensor_model)]

#: Two markers closer than this [m] coincide: their rows of H would be (numerically) equal.
MARKER_MIN_DISTANCE = 1e-9

_DEFAULTS = RunConfig()
_C = TypeVar("_C")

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


def _noise_kind(value: Any) -> str:
    """Which kind of noise entry ``value`` is: a list (one intensity per row of a compound
    sensor) or a number (one row)."""
    return NOISE_TAGS[1] if isinstance(value, list | tuple) else NOISE_TAGS[0]


#: One marker's measurement-noise entry: a number, or one per row of a compound sensor (its
#: shape checked against the marker's sensor by ``MarkersSection``). The union is decided by the
#: input's type, so a bad number is one error, not one per branch; the tags are dropped from
#: error locations (:data:`sensectl.scenario_errors.UNION_TAGS`).
NoiseEntry = Annotated[
    Annotated[PositiveReal, Tag(NOISE_TAGS[0])]
    | Annotated[tuple[PositiveReal, ...], Field(min_length=2), Tag(NOISE_TAGS[1])],
    Discriminator(_noise_kind),
]


class NoiseGrowth(BaseModel):
    """``[markers] noise_growth = {distance = d0, exponent = k}``: measurement noise that grows
    with the distance d to the marker, R(q) = R (1 + d^2 / d0^2)^k (every row of every marker;
    a range-bearing marker's two rows alike)."""

    model_config = _SECTION_CONFIG

    distance: PositiveReal = Field(
        default=_DEFAULTS.sensing.noise_growth[0],
        description="d0 [m] (> 0): the distance at which the noise intensity has grown by "
                    "2^k.")
    exponent: NonNegativeReal = Field(
        default=_DEFAULTS.sensing.noise_growth[1],
        description="k (>= 0, dimensionless): 0 is constant noise (the paper's), 1 an "
                    "intensity growing as d^2 far away (a standard deviation growing as d).")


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
    model: SensorModel = Field(
        default="squared_range",
        description="Sensor model of every marker (sensectl.core.sensors): 'squared_range' is "
                    "the paper's (eq. 20), 'bearing' the world-frame azimuth, "
                    "'relative_bearing' the azimuth in the robot's frame.",
        json_schema_extra=_sensor_models_schema)
    models: tuple[SensorModel, ...] = Field(
        default=(),
        description="Per-marker sensor models, one per position (mixed suites); empty: every "
                    "marker has `model`.",
        json_schema_extra=_sensor_models_schema)
    noise: Annotated[tuple[NoiseEntry, ...], Field(min_length=1)] = Field(
        default=_DEFAULTS.sensing.measurement_noise,
        description="Diagonal of R before scaling, one intensity per marker (> 0), in its "
                    "model's units (m^4 s for a squared range); for a range-bearing marker a "
                    "pair [range, bearing] (m^2 s, rad^2 s), the diagonal of its 2 x 2 block "
                    "(the two rows' noises are independent). Table I: R = 0.9 I.")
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
        description="Radius [m] (>= 0) the pre-planning NLP (a constraint) and the online "
                    "law (a barrier in the regularity task) keep the path away from every "
                    "marker whose measurement is singular there (range, bearing, relative "
                    "bearing; not the squared range): their information grows without bound "
                    "at the marker. 0 turns it off.")
    estimated: tuple[Flag, ...] = Field(
        default=(),
        description="Per marker, whether its position is estimated with the pose (a landmark "
                    "of the state, active SLAM): [true, false, ...], one flag per position; "
                    "empty: every position is known (the paper's). An estimated marker starts "
                    "at its position with the prior variance `prior` on each coordinate; its "
                    "true position is drawn around it per seed (the seed's stream 4). It is "
                    "static: no process noise.")
    prior: tuple[PositiveReal, ...] = Field(
        default=(),
        description="Prior variance [m^2] (> 0) of each coordinate of an estimated marker's "
                    "position: one value for all, or one per marker (a known marker's entry "
                    "is not used). Required when a marker is estimated.")
    noise_growth: NoiseGrowth = Field(
        default_factory=NoiseGrowth,
        description="Noise that grows with the distance d to the marker: R(q) = R (1 + d^2 / "
                    "d0^2)^k, {distance = d0 [m], exponent = k}; the EKF, the simulated "
                    "measurements and every planner's measure use R(q). k = 0 (the default): "
                    "constant noise, the paper's.")
    prior_scale: PositiveReal = Field(
        default=1.0,
        description="Factor multiplying every prior variance (> 0, dimensionless). Handy to "
                    "sweep.")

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
        elif len(self.noise) == len(self.positions):
            problems += _noise_shape_problems(self.resolved_models(), self.noise)
        problems += self._landmark_problems()
        for i, j in itertools.combinations(range(len(self.positions)), 2):
            (xi, yi), (xj, yj) = self.positions[i], self.positions[j]
            if math.hypot(xi - xj, yi - yj) < MARKER_MIN_DISTANCE:
                problems.append((("positions",), f"entries [{i}] and [{j}] coincide (closer "
                                                 f"than {MARKER_MIN_DISTANCE:g} m)"))
        if problems:
            raise _rules_error(problems)
        return self


    def _landmark_problems(self) -> list[tuple[Loc, str]]:
        """``estimated``: none or one flag per marker; ``prior``: one value or one per marker,
        given when a marker is estimated."""
        m = len(self.positions)
        problems: list[tuple[Loc, str]] = []
        if self.estimated and len(self.estimated) != m:
            problems.append((("estimated",), f"expected {m} flags (one per marker) or none, "
                                             f"got {len(self.estimated)}"))
        if self.prior and len(self.prior) not in (1, m):
            problems.append((("prior",), f"expected one value or {m} (one per marker), got "
                                         f"{len(self.prior)}"))
        if any(self.estimated) and not self.prior:
            problems.append((("prior",), "required when a marker is estimated: the prior "
                                         "variance [m^2] of its coordinates"))
        return problems

    def resolved_priors(self) -> tuple[float, ...]:
        """The prior variance of each marker (``prior`` broadcast, times ``prior_scale``; ()
        when none is given)."""
        prior = tuple(self.prior_scale * p for p in self.prior)
        return prior * len(self.positions) if len(prior) == 1 else prior


def _noise_shape_problems(sensors: tuple[str, ...],
                          noise: tuple[float | tuple[float, ...], ...]) -> list[tuple[Loc, str]]:
    """One problem per marker whose noise entry does not fit its sensor: a number for a
    one-row model, one intensity per row (a list) for a compound sensor."""
    from sensectl.core.sensors import row_models

    problems: list[tuple[Loc, str]] = []
    for j, (sensor, entry) in enumerate(zip(sensors, noise, strict=True)):
        rows = row_models(sensor)
        if len(rows) == 1 and isinstance(entry, tuple):
            problems.append((("noise", j), f"a '{sensor}' marker takes one intensity, got a "
                                           f"list of {len(entry)}"))
        elif len(rows) > 1 and not isinstance(entry, tuple):
            problems.append((("noise", j), f"a '{sensor}' marker takes {len(rows)} intensities, "
                                           f"one per row ({', '.join(rows)}), got one number"))
        elif len(rows) > 1 and isinstance(entry, tuple) and len(entry) != len(rows):
            problems.append((("noise", j), f"a '{sensor}' marker takes {len(rows)} intensities, "
                                           f"one per row ({', '.join(rows)}), got {len(entry)}"))
    return problems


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

    objective: Literal["robot", "landmarks", "calibration", "full"] = Field(
        default=_DEFAULTS.planner.objective,
        description="The block of the state the information measure makes certain: its "
                    "criterion is taken of the block's marginal information, the inverse of "
                    "its block of P = Y^-1 (the Schur complement of Y). 'robot' the pose "
                    "(x, y, theta; the paper's), 'landmarks' the estimated markers' positions, "
                    "'full' the whole state. Units: positions are in m and the heading in "
                    "rad, weighed 1 m : 1 rad as the paper's lambda_min of the 3 x 3 "
                    "information already does; "
                    "landmark positions are in m like the robot's, so 'full' mixes no new unit "
                    "(docs/method.md, 'The augmented state'). 'calibration' is refused until "
                    "robot parameters can be estimated.")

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
        description="Which runs keep their record (recording.rrd, recording.mcap and the plan "
                    "history plan.parquet): 'all', 'none' or 'first:K' (every planner and grid "
                    "point of the K lowest seed indices a command runs; `sensectl run` runs one "
                    "seed, so any K >= 1 records it). Every run keeps its summary and time "
                    "series. `--record` / `--no-record` override it. Not "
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


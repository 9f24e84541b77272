"""Plain, immutable run configuration: what one closed-loop run needs, nothing else.

The pydantic scenario models (``sensectl.scenario``) validate user input and build a
:class:`RunConfig`; everything below the orchestration layer takes this frozen dataclass, so the
simulation never imports pydantic or reads files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from sensectl.planner_registry import PLANNERS

#: The planners a scenario may name: the registry's (:mod:`sensectl.planner_registry`).
PLANNER_NAMES: tuple[str, ...] = tuple(PLANNERS)
#: The paper's three, what a scenario runs when it names none.
DEFAULT_PLANNERS = ("cre", "og", "random")
#: Which runs of a command write recordings (``[simulation] record``, ``--record``) when the
#: scenario does not say: the first 3 seeds, every planner and grid point of them (a 10,000-run
#: study of 100 seeds records 3 % of its runs; every run keeps its tables).
DEFAULT_RECORD = "first:3"


def parse_record(value: str) -> int | None:
    """How many seeds a record choice records: ``"all"`` -> ``None`` (every seed), ``"none"``
    -> 0, ``"first:K"`` -> K (the K lowest seed indices a command runs; K >= 0).

    Raises
    ------
    ValueError
        Any other text; the message lists the accepted forms.
    """
    text = value.strip().lower()
    if text == "all":
        return None
    if text == "none":
        return 0
    head, sep, tail = text.partition(":")
    if head == "first" and sep and tail.isdigit():
        return int(tail)
    raise ValueError(f"must be 'all', 'none' or 'first:K' with K a whole number >= 0 "
                     f"(the K lowest seed indices are recorded), got {value!r}")


@dataclass(frozen=True)
class RobotConfig:
    """Differential-drive unicycle (Sec. V)."""

    wheel_radius: float = 0.1  # r [m]
    wheel_base: float = 0.5  # b [m]
    speed: float = 1.0  # constant forward speed v [m/s] of the timing law


@dataclass(frozen=True)
class SensingConfig:
    """The markers, how each is measured, and the two noise intensities.

    ``models`` names each marker's sensor (``sensectl.core.sensors.SENSOR_NAMES``; the paper's
    is the squared distance, eq. 20); ``measurement_noise`` is the diagonal of R (one
    continuous-time intensity per marker, in its model's units: m^4 s for a squared range;
    a tuple, one per row, for a compound sensor such as ``range_bearing``);
    ``actuation_noise`` the diagonal of V on (omega_R, omega_L) [rad^2/s].
    """

    markers: tuple[tuple[float, float], ...] = ((0.0, 1.0), (0.0, -1.0))
    models: tuple[str, ...] = ("squared_range", "squared_range")
    measurement_noise: tuple[float | tuple[float, ...], ...] = (0.9, 0.9)
    keep_out: float = 0.5  # [m] pre-planner and law keep paths this far from range/bearing markers
    actuation_noise: tuple[float, float] = (0.9, 0.9)
    # per marker: its position is estimated with the pose (a landmark of the state); () none
    estimated: tuple[bool, ...] = ()
    # per marker [m^2]: the prior variance of each coordinate of an estimated marker
    prior: tuple[float, ...] = ()
    # (d0 [m], k): every row's noise grows with the distance d to its marker,
    # R(q) = R (1 + d^2 / d0^2)^k; k = 0 is constant noise (the paper's)
    noise_growth: tuple[float, float] = (1.0, 0.0)

    @property
    def landmarks(self) -> tuple[int, ...]:
        """The estimated markers' indices, in the state's order (slot j is the j-th)."""
        return tuple(i for i, flag in enumerate(self.estimated) if flag)


@dataclass(frozen=True)
class InitialConfig:
    state: tuple[float, float, float] = (-10.0, 0.0, 0.0)  # q(t0)
    estimate: tuple[float, float, float] = (-10.4, -0.5, -0.3)  # q_hat(t0)
    covariance: tuple[float, float, float] = (0.16, 0.16, 0.16)  # diag P0


@dataclass(frozen=True)
class PathConfig:
    control_points: int = 6  # N
    degree: int = 3  # alpha
    energy: float = 15.46  # E_bar, eq. (6)
    energy_weight: tuple[float, float] = (0.01, 0.01)  # diag M (= r^2 I: rim speeds)
    # M as given by energy_weight ("weights"), or r^2 I ("rim": energy in rim travel [m]) or I
    # ("wheel": in wheel rotation [rad]) whatever the wheel radius
    energy_units: Literal["weights", "rim", "wheel"] = "weights"
    initial: Literal["straight", "random"] = "straight"  # the optimising planners' first guess
    random_turn_std: float = 0.6  # [rad] std of the heading change between random control points
    random_turn_max: float = 1.2  # [rad] clip of that heading change (no cusps)


@dataclass(frozen=True)
class PlannerConfig:
    schatten_mu: float = -10.0  # mu of eq. (9)
    period: float = 0.01  # [s] between planner updates (x_c integrated with this step)
    horizon_steps: int = 200  # fixed RK4 steps over the remaining horizon [s_t, 1]
    quadrature_nodes: int = 200  # nodes of the energy / regularity integrals over [s_t, 1]
    gain_coherency: float = 25.0  # K1 [1/s]
    gain_regularity: float = 25.0  # K2 [1/s]
    gain_energy: float = 25.0  # K3 (lambda_3) [1/s]
    gain_information: float = 50.0  # K4 [m^2/s]: speed of ascent along grad log ||P^-1||_mu
    step_cap: float = 0.05  # [m] max control-point displacement of the information task per update
    # [m/s] the regularity task's rate is saturated so that, alone, it moves the control points
    # at most this fast: -min(K2 U, c |grad U|) (U grows without bound near delta_min)
    regularity_speed_cap: float = 5.0
    delta_min: float = 0.5  # regularity: |gamma'(s)| may never reach this [m]
    delta_max: float = 2.0  # regularity: the potential vanishes above this [m]
    # pre-planning from q_hat(t0) before the robot moves: "nlp" (SLSQP on the planner's own
    # measure, the law as fallback) or "law" (preplan_iterations updates of the task law)
    preplan: Literal["nlp", "law"] = "nlp"
    preplan_iterations: int = 3000  # task-law iterations of the "law" pre-planner (and fallback)
    preplan_straight_start: bool = True  # the NLP also starts from the straight guess
    nlp_max_iterations: int = 300  # SLSQP iterations at most
    nlp_tolerance: float = 1e-9  # SLSQP's ftol (on -log J)
    nlp_regularity_samples: int = 200  # points of [0, 1] where |gamma'| >= delta_max is imposed
    optimum_starts: int = 0  # multi-start NLP for the offline optimum (0: off)
    og_models_actuation_noise: bool = False  # OG's EKF uses V (True) or V = 0 (False, the paper)
    replan: bool = True  # re-plan online (the paper); False executes the pre-planned path
    # "propagated" (eq. 7 from the filter's P^-1) | "sum" (Problem 2's literal sum)
    prediction: Literal["propagated", "sum"] = "propagated"
    # the block of the state the measure makes certain (its marginal information): "robot"
    # (the pose, the paper's), "landmarks" (the estimated markers), "full" (the whole state)
    objective: Literal["robot", "landmarks", "calibration", "full"] = "robot"


@dataclass(frozen=True)
class SimulationConfig:
    dt: float = 0.01  # [s] simulation and EKF step
    time_cap: float = 60.0  # [s] a run still moving then ends with status "timeout"
    # how R and V are read: "intensity" (continuous time: a step of dt draws R/dt, V/dt) or
    # "per_step" (the covariances of one sample: the continuous model uses R dt and V dt)
    noise: Literal["intensity", "per_step"] = "intensity"
    # which runs write recording.rrd / recording.mcap: "all", "none" or "first:K" (the K lowest
    # seed indices); not a parameter of the run (no number depends on it, not in the digest)
    record: str = DEFAULT_RECORD


@dataclass(frozen=True)
class RunConfig:
    """Everything one (planner, seed) run depends on besides those two."""

    seed: int = 2018  # base entropy of every random stream
    robot: RobotConfig = field(default_factory=RobotConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    path: PathConfig = field(default_factory=PathConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)

"""The planning problem of one run: its matrices and the specs the compiled kernels read."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sensectl.config import PlannerConfig, RunConfig
from sensectl.core import bspline, kernels, sensors, unicycle
from sensectl.core.kernels.state import StateSpec, row_slots
from sensectl.core.kernels.state import state_size as kernels_state_size
from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]


@dataclass(frozen=True, kw_only=True)
class ProblemData:
    """The matrices a planning problem is assembled from (any symmetric positive-definite R, V
    and M).

    markers (m, 2) [m]; R (m, m) the measurement-noise intensity; models (m,) the markers'
    sensor models (codes of ``sensectl.core.sensors.NAMES``; None: squared ranges); keep_out
    [m] the radius around markers singular at their position that the pre-planner's constraint
    and the law's keep-out barrier (``LawSettings.avoid``) keep; V (2, 2) the actuation-noise
    intensity; T (2, 2) the wheel matrix; M (2, 2) the energy weight; speed v [m/s];
    energy_budget E_bar; slots (m,) each row's landmark slot (-1 a known marker; None: no
    marker is estimated, n = 3) and block, the states the measure makes certain
    (:func:`objective_block`; None: the pose's); growth (m, 2) each row's noise growth
    (d0 [m], k), R_a(q) = R_a (1 + d_a^2 / d0^2)^k (None: constant noise).
    """

    markers: FloatArray
    R: FloatArray
    V: FloatArray
    T: FloatArray
    M: FloatArray
    speed: float
    energy_budget: float
    models: IntArray | None = None
    keep_out: float = 0.0
    slots: IntArray | None = None
    block: IntArray | None = None
    growth: FloatArray | None = None


def objective_block(objective: str, n: int) -> IntArray:
    """The sorted state indices of the block an objective measures: the pose (0, 1, 2) for
    "robot", the landmarks (3 .. n - 1) for "landmarks", all n for "full"."""
    first, stop = {"robot": (0, 3), "landmarks": (3, n), "full": (0, n)}[objective]
    return np.arange(first, stop, dtype=np.int64)


@dataclass(frozen=True)
class PlanningProblem:
    """The fixed data of one run's planning problem (built once from a :class:`RunConfig`).

    ``spline``, ``information`` and ``law`` are what the compiled kernels read
    (:mod:`sensectl.core.kernels.specs`); ``packed`` holds them as the plain tuples the kernels
    are called with (cheaper to dispatch than NamedTuples).
    """

    spline: kernels.SplineSpec
    information: kernels.InformationSpec
    law: kernels.LawSettings
    n_ctrl: int
    R: FloatArray  # (m, m) measurement-noise intensity
    V: FloatArray  # (2, 2) actuation-noise intensity
    T: FloatArray  # (2, 2) wheel matrix
    nodes_per_span: int
    cfg: PlannerConfig
    packed: PackedSpecs
    keep_out: float = 0.0  # [m] pre-planning and the law keep paths this far from range/bearing
    # the augmented state's spec (estimated markers' slots, the measured block), None: n = 3
    state: StateSpec | None = None

    @property
    def n(self) -> int:
        """The state's dimension: 3 + 2 (estimated markers)."""
        return 3 if self.state is None else kernels_state_size(self.state.slots)

    def at(self, mean: FloatArray) -> PlanningProblem:
        """This problem with each estimated marker's row at its current estimate ``mean`` (n,)
        (mean[3 + 2j : 5 + 2j] for slot j): the markers the measures see along the run, and the
        keep-out barrier around them. The problem itself without estimated markers."""
        if self.state is None:
            return self
        slots = self.state.slots
        markers = self.markers.copy()
        for row, slot in enumerate(slots.tolist()):
            if slot >= 0:
                markers[row] = mean[3 + 2 * slot : 5 + 2 * slot]
        information = self.information._replace(markers=markers)
        law = self.law
        if self.keep_out > 0.0:
            law = law._replace(avoid=sensors.singular_markers(markers, information.models))
        return replace(self, information=information, law=law,
                       packed=PackedSpecs(self.packed.spline, tuple(information), tuple(law),
                                          self.packed.state))

    @property
    def knots(self) -> FloatArray:
        return self.spline.knots

    @property
    def degree(self) -> int:
        return self.spline.degree

    @property
    def markers(self) -> FloatArray:  # (m, 2)
        return self.information.markers

    @property
    def R_inv(self) -> FloatArray:
        return self.information.R_inv

    @property
    def W(self) -> FloatArray:  # T V T^T
        return self.information.W

    @property
    def speed(self) -> float:
        return self.information.speed

    @property
    def T_inv(self) -> FloatArray:
        return self.law.T_inv

    @property
    def M(self) -> FloatArray:  # (2, 2) energy weight
        return self.law.M

    @property
    def energy_budget(self) -> float:
        return self.law.energy_budget

    @staticmethod
    def from_config(config: RunConfig) -> PlanningProblem:
        """The problem of a run configuration: R = diag, V = diag, M = diag, T from r and b.

        Its ``markers`` are the measurement rows' (:func:`sensectl.core.sensors.expand`): a
        range-bearing marker is two rows at its position, its noise pair R's two entries.

        The noise matrices are the continuous-time intensities: with ``[simulation] noise =
        "per_step"`` the given R and V are one sample's covariances at step dt, so the
        intensities are R dt and V dt. M follows ``[path] energy_units``.
        """
        path = config.path
        per_step = config.simulation.dt if config.simulation.noise == "per_step" else 1.0
        r = config.robot.wheel_radius
        weights = {"weights": path.energy_weight, "rim": (r * r, r * r), "wheel": (1.0, 1.0)}
        row_codes, owner = sensors.expand(config.sensing.models)  # a row per measurement
        landmarks = np.asarray(config.sensing.landmarks, dtype=np.int64)
        slots = row_slots(owner, landmarks) if landmarks.size else None
        noise = np.concatenate([np.atleast_1d(np.asarray(v, dtype=float))
                                for v in config.sensing.measurement_noise])
        data = ProblemData(
            markers=np.asarray(config.sensing.markers, dtype=float).reshape(-1, 2)[owner],
            models=row_codes,
            keep_out=float(config.sensing.keep_out),
            R=per_step * np.diag(noise),
            V=per_step * np.diag(np.asarray(config.sensing.actuation_noise, dtype=float)),
            T=unicycle.wheel_matrix(config.robot.wheel_radius, config.robot.wheel_base),
            M=np.diag(np.asarray(weights[path.energy_units], dtype=float)),
            speed=float(config.robot.speed),
            energy_budget=float(path.energy),
            slots=slots,
            block=(None if slots is None else objective_block(
                config.planner.objective, 3 + 2 * landmarks.size)),
            growth=np.tile(np.asarray(config.sensing.noise_growth, dtype=float),
                           (row_codes.size, 1)),
        )
        return PlanningProblem.assemble(data, n_ctrl=path.control_points, degree=path.degree,
                                        cfg=config.planner)

    def data(self) -> ProblemData:
        """The matrices this problem was assembled from (to assemble a variant of it)."""
        return ProblemData(markers=self.markers, models=self.information.models,
                           keep_out=self.keep_out, R=self.R, V=self.V, T=self.T, M=self.M,
                           speed=self.speed, energy_budget=self.energy_budget,
                           slots=None if self.state is None else self.state.slots,
                           block=None if self.state is None else self.state.block,
                           growth=self.information.growth)

    @staticmethod
    def assemble(data: ProblemData, *, n_ctrl: int, degree: int,
                 cfg: PlannerConfig) -> PlanningProblem:
        """The problem from its matrices (``data``) on the clamped uniform knots of ``n_ctrl``
        control points of ``degree``, with the planner's settings ``cfg``."""
        markers, models, R, V, T = data.markers, data.models, data.R, data.V, data.T
        keep_out = data.keep_out
        _check_rows(data)
        knots = bspline.clamped_uniform_knots(n_ctrl, degree)
        nodes_per_span = max(4, -(-cfg.quadrature_nodes // (n_ctrl - degree)))
        gl_x, gl_w = kernels.gauss_legendre(nodes_per_span)
        spline = kernels.SplineSpec(knots, degree)
        information = kernels.InformationSpec(
            markers=markers,
            models=(np.zeros(markers.shape[0], dtype=np.int64) if models is None
                    else np.ascontiguousarray(models, dtype=np.int64)),
            R_inv=np.asarray(np.linalg.solve(R, np.eye(R.shape[0])), dtype=np.float64),
            W=T @ V @ T.T,
            speed=float(data.speed),
            n_steps=cfg.horizon_steps,
            mu=float(cfg.schatten_mu),
            growth=(np.tile([1.0, 0.0], (markers.shape[0], 1)) if data.growth is None
                    else np.ascontiguousarray(data.growth, dtype=np.float64).reshape(-1, 2)),
        )
        law = kernels.LawSettings(
            T_inv=np.asarray(np.linalg.solve(T, np.eye(2)), dtype=np.float64),
            M=data.M,
            gl_x=gl_x,
            gl_w=gl_w,
            energy_budget=float(data.energy_budget),
            keep_out=float(keep_out),
            avoid=(sensors.singular_markers(information.markers, information.models)
                   if keep_out > 0.0 else np.zeros((0, 2))),
            **{name: float(getattr(cfg, name)) for name in _LAW_PLANNER_FIELDS},
        )
        state = (None if data.slots is None else StateSpec(
            np.ascontiguousarray(data.slots, dtype=np.int64),
            np.ascontiguousarray(data.block if data.block is not None
                                 else objective_block("robot", 3),
                                 dtype=np.int64)))
        return PlanningProblem(
            spline=spline,
            information=information,
            law=law,
            n_ctrl=n_ctrl,
            R=R,
            V=V,
            T=T,
            nodes_per_span=nodes_per_span,
            cfg=cfg,
            keep_out=keep_out,
            packed=PackedSpecs(tuple(spline), tuple(information), tuple(law),
                               None if state is None else tuple(state)),
            state=state,
        )


def _check_rows(data: ProblemData) -> None:
    """Every per-row array has one entry per measurement row (m = markers' rows): the compiled
    kernels index them by row without bounds checks, so a stale one (e.g. ``growth`` kept by
    ``dataclasses.replace`` with other markers) would read past its end."""
    m = np.asarray(data.markers).reshape(-1, 2).shape[0]
    shapes = {"models": None if data.models is None else np.shape(data.models),
              "R": np.shape(data.R), "slots": None if data.slots is None else np.shape(data.slots),
              "growth": None if data.growth is None else np.shape(data.growth)}
    expected = {"models": (m,), "R": (m, m), "slots": (m,), "growth": (m, 2)}
    for name, shape in shapes.items():
        if shape is not None and shape != expected[name]:
            raise ValueError(f"ProblemData.{name} has shape {shape}, expected {expected[name]} "
                             f"for {m} measurement rows")


@dataclass(frozen=True)
class PackedSpecs:
    """The specs of a :class:`PlanningProblem` as plain tuples, as the kernels are called."""

    spline: tuple[Any, ...]
    information: tuple[Any, ...]
    law: tuple[Any, ...]
    state: tuple[Any, ...] | None = None


#: Fields of :class:`~sensectl.core.kernels.LawSettings` taken by name from PlannerConfig.
_LAW_PLANNER_FIELDS = tuple(
    name for name in kernels.LawSettings._fields if name in PlannerConfig.__dataclass_fields__
)

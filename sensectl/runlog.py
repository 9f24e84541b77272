"""The log of one closed-loop run: its rows as they happen, then its tables and its summary.

:class:`RunLog` owns what a run records (one row per simulation step, one per planner update,
the update count and the time spent planning) and turns the rows into the columns of the results
contract (:mod:`sensectl.runresult`): ``timeseries`` and ``plan`` tables and the ``summary`` row.
Rows are gathered by reference (no array appended is ever modified afterwards) and stacked into
columns once, at the end of the run.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from sensectl.core.angles import wrap
from sensectl.core.ekf import Belief
from sensectl.core.types import FloatArray
from sensectl.runresult import (
    BELIEF_COLUMNS,
    COV_COLUMNS,
    LANDMARK_COLUMNS,
    SUMMARY_COLUMNS,
    plan_columns,
    timeseries_columns,
)

#: (row, column) of each unique covariance entry, in the order of ``COV_COLUMNS``.
_COV_ENTRIES: dict[str, tuple[int, int]] = dict(
    zip(COV_COLUMNS, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)), strict=True)
)
#: 9 pi: the area of a landmark's 3-sigma ellipse is 9 pi sqrt(det P_j).
_AREA_3SIGMA = 9.0 * math.pi


class _Rows:
    """Rows of named fields; :meth:`stacked` turns a field into an array."""

    def __init__(self, *fields: str) -> None:
        self._lists: dict[str, list[Any]] = {name: [] for name in fields}
        self._order = tuple(self._lists.values())

    def add(self, *values: Any) -> None:
        for column, value in zip(self._order, values, strict=True):
            column.append(value)

    def __len__(self) -> int:
        return len(self._order[0])

    def stacked(self, name: str) -> FloatArray:
        """Field ``name`` over the rows, shape (rows, *field shape)."""
        return np.asarray(self._lists[name], dtype=float)


class RunLog:
    """What one run records, and the tables and summary made of it.

    ``updates`` counts every planner update that ran (one that diverged included);
    ``planner_seconds`` is the wall time spent in them. ``landmarks`` (k,) are the estimated
    markers (0-based marker indices, in the state's slot order) and ``truth`` (k, 2) their true
    positions: the state is then n = 3 + 2k, the belief and covariances of a row (n,), (n, n).
    """

    def __init__(self, n_markers: int, n_ctrl: int, landmarks: tuple[int, ...] = (),
                 truth: FloatArray | None = None) -> None:
        self.n_markers = n_markers
        self.n_ctrl = n_ctrl
        self.landmarks = tuple(landmarks)
        self.truth = np.zeros((0, 2)) if truth is None else np.asarray(truth, dtype=float)
        self.n = 3 + 2 * len(self.landmarks)
        self.updates = 0
        self.ascent_suspended = 0  # updates without task 4: an estimated marker on the plan
        self.planner_seconds = 0.0
        self._plan = _Rows("t", "ctrl", "cost", "energy_left", "matrix")
        self._steps = _Rows(
            "t", "s", "q", "mean", "cov", "P_cons", "P_act", "coherency", "z", "u", "energy"
        )

    def plan_row(
        self, t: float, ctrl_before: FloatArray, cost: float, energy_left: float,
        matrix: FloatArray | None,
    ) -> None:  # fmt: skip
        """One planner update at time ``t``: the control points it started from and task 4's
        measure (``cost`` NaN and ``matrix`` None for the random planner). The belief it used
        is the step row's of the same ``t`` (not repeated)."""
        self._plan.add(t, ctrl_before, cost, energy_left,
                       np.full((self.n, self.n), math.nan) if matrix is None else matrix)

    def step_row(self, step: StepView) -> None:
        """One simulation step (row 0 is t0): truth, the three covariances, the coherency
        error (3,), the measurements (m,), the wheel speeds (2,) and the energy spent."""
        self._steps.add(step.t, step.s, step.q, step.belief.mean, step.belief.cov, step.P_cons,
                        step.P_act, step.coherency, step.z, step.u, step.energy_spent)

    # ---- tables ----------------------------------------------------------------------------

    def timeseries(self) -> dict[str, FloatArray]:
        """Columns of ``timeseries.parquet`` (keys ``runresult.timeseries_columns``)."""
        log, n, d = self._steps, len(self._steps), self.n
        q = log.stacked("q").reshape(n, 3)
        mean_n = log.stacked("mean").reshape(n, d)
        cov_n = log.stacked("cov").reshape(n, d, d)
        mean, cov = mean_n[:, :3], cov_n[:, :3, :3]  # the pose's: the columns' meaning at any n
        lam_f = np.linalg.eigvalsh(cov)  # ascending, (n, 3)
        lam_c = np.linalg.eigvalsh(log.stacked("P_cons").reshape(n, d, d)[:, :3, :3])
        lam_a = np.linalg.eigvalsh(log.stacked("P_act").reshape(n, d, d)[:, :3, :3])
        coh = log.stacked("coherency").reshape(n, 3)
        z = log.stacked("z").reshape(n, self.n_markers)
        u = log.stacked("u").reshape(n, 2)
        out = {
            "t": log.stacked("t"),
            "s": log.stacked("s"),
            "x": q[:, 0],
            "y": q[:, 1],
            "theta": q[:, 2],
            **_belief_columns(mean, cov),
            "info_lambda_min": 1.0 / lam_c[:, 2],
            "info_lambda_max": 1.0 / lam_c[:, 0],
            "filter_info_lambda_min": 1.0 / lam_f[:, 2],
            "filter_info_lambda_max": 1.0 / lam_f[:, 0],
            "actual_cov_lambda_max": lam_a[:, 2],
            "coherency_pos": np.hypot(coh[:, 0], coh[:, 1]),
            "coherency_theta": coh[:, 2],
            **{f"z_{i + 1}": z[:, i] for i in range(self.n_markers)},
            "omega_R": u[:, 0],
            "omega_L": u[:, 1],
            "energy": log.stacked("energy"),
            **self._landmark_columns(n, mean_n, cov_n),
        }
        names = timeseries_columns(self.n_markers, self.landmarks)
        return {name: np.ascontiguousarray(out[name]) for name in names}

    def _landmark_columns(self, n: int, mean: FloatArray, cov: FloatArray
                          ) -> dict[str, FloatArray]:
        """Each estimated marker's truth, estimate and covariance over the ``n`` rows
        (:data:`~sensectl.runresult.LANDMARK_COLUMNS`)."""
        out: dict[str, FloatArray] = {}
        for j, marker in enumerate(self.landmarks):
            a = 3 + 2 * j
            values = (np.full(n, self.truth[j, 0]), np.full(n, self.truth[j, 1]),
                      mean[:, a], mean[:, a + 1], cov[:, a, a], cov[:, a, a + 1],
                      cov[:, a + 1, a + 1])
            for name, column in zip(LANDMARK_COLUMNS, values, strict=True):
                out[name.format(i=marker + 1)] = column
        return out

    def plan(self) -> dict[str, FloatArray]:
        """Columns of ``plan.parquet`` (keys :func:`~sensectl.runresult.plan_columns`); the
        predicted eigenvalues are the pose's marginal information's (the matrix itself at
        n = 3)."""
        log, n, n_ctrl = self._plan, len(self._plan), self.n_ctrl
        ctrl = log.stacked("ctrl").reshape(n, n_ctrl, 2)
        stack = log.stacked("matrix").reshape(n, self.n, self.n)
        lam = np.full((n, 3), math.nan)
        known = np.isfinite(stack).all(axis=(1, 2))
        if known.any():
            lam[known] = np.linalg.eigvalsh(_pose_information(stack[known]))
        out = {
            "t": log.stacked("t"),
            **{f"ctrl_x_{j + 1}": ctrl[:, j, 0] for j in range(n_ctrl)},
            **{f"ctrl_y_{j + 1}": ctrl[:, j, 1] for j in range(n_ctrl)},
            "pred_lambda_min": lam[:, 0],
            "pred_lambda_max": lam[:, 2],
            "cost": log.stacked("cost"),
            "energy_left": log.stacked("energy_left"),
        }
        return {name: np.ascontiguousarray(out[name]) for name in plan_columns(n_ctrl)}


def _belief_columns(mean: FloatArray, cov: FloatArray) -> dict[str, FloatArray]:
    """The :data:`BELIEF_COLUMNS` from means (n, 3) and covariances (n, 3, 3)."""
    entries = [
        mean[:, 0],
        mean[:, 1],
        mean[:, 2],
        *(cov[:, a, b] for a, b in _COV_ENTRIES.values()),
    ]
    return {
        name: np.ascontiguousarray(col) for name, col in zip(BELIEF_COLUMNS, entries, strict=True)
    }


def _pose_information(M: FloatArray) -> FloatArray:
    """The pose's marginal information ((P_pp)^-1, P = M^-1) of information matrices M
    (..., n, n), shape (..., 3, 3); M itself when n = 3."""
    if M.shape[-1] == 3:
        return M
    return np.asarray(np.linalg.inv(np.linalg.inv(M)[..., :3, :3]), dtype=np.float64)


def _finite(*arrays: FloatArray) -> bool:
    """All entries finite (a sum is NaN or infinite as soon as one entry is)."""
    return math.isfinite(sum(float(a.sum()) for a in arrays))


class StepView(Protocol):
    """What a time-series row reads of the loop's state (``simulate.LoopState`` is one)."""

    @property
    def t(self) -> float: ...
    @property
    def s(self) -> float: ...
    @property
    def q(self) -> FloatArray: ...  # (3,) the true pose
    @property
    def belief(self) -> Belief: ...  # over n states
    @property
    def P_cons(self) -> FloatArray: ...  # (n, n)
    @property
    def P_act(self) -> FloatArray: ...  # (n, n)
    @property
    def coherency(self) -> FloatArray: ...  # (3,)
    @property
    def z(self) -> FloatArray: ...  # (m,)
    @property
    def u(self) -> FloatArray: ...  # (2,)
    @property
    def energy_spent(self) -> float: ...


class RunEnd(NamedTuple):
    """How a run ended and where: its identity, status and the loop's final state."""

    planner: str
    seed: int
    status: str  # ok, timeout or diverged
    reason: str  # why it did not end ok ("" when it did)
    t: float  # [s] the final time
    energy_spent: float
    q_true: FloatArray  # (3,) the true pose
    belief: Belief  # the filter's final estimate (n,) and covariance (n, n)
    P_cons: FloatArray  # (n, n) the consistent covariance at t_f
    P_act: FloatArray  # (n, n) the actual covariance at t_f
    min_speed_ratio: float  # min |gamma'| over delta_min
    landmarks: FloatArray = np.zeros((0, 2))  # (k, 2) the estimated markers' true positions


class PreplanEnd(NamedTuple):
    """What pre-planning gave: the method and its note, J of the path the robot starts on, and
    the offline optimum's J and number of distinct optima (NaN when not asked for)."""

    method: str = ""
    note: str = ""
    value: float = math.nan
    optimum_value: float = math.nan
    optimum_distinct: float = math.nan


def summary_row(
    end: RunEnd, preplan: PreplanEnd, timeseries: dict[str, FloatArray],
    scored: NDArray[np.bool_], log: RunLog, wall: float,
) -> dict[str, Any]:
    """The run's summary row (keys :data:`~sensectl.runresult.SUMMARY_COLUMNS`, NaN where
    undefined), built once: final truth, estimate, error (angle wrapped), the three covariances
    at t_f (the pose's blocks), NEES over all n states (chi^2(n) for a consistent filter), the
    estimated markers' errors and uncertainty (NaN without any), the coherency error over the
    time-series rows ``scored`` (bool, per row), the pre-planning columns (``preplan_gap`` =
    1 - J / J_opt), the planner's updates and time (``log``) and the run's wall time."""
    planner, seed, status, reason = end.planner, end.seed, end.status, end.reason
    t, energy_spent, q_true, belief = end.t, end.energy_spent, end.q_true, end.belief
    P_cons, P_act, min_speed_ratio = end.P_cons, end.P_act, end.min_speed_ratio
    updates, planner_seconds = log.updates, log.planner_seconds
    nan = math.nan
    row: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS, nan)
    row.update(
        planner=planner,
        seed=int(seed),
        status=status,
        reason=reason,
        t_final=t,
        energy=energy_spent,
        iterations=int(updates),
        ascent_suspended=int(log.ascent_suspended),
        wall_s=wall,
        ms_per_iteration=1e3 * planner_seconds / updates if updates else nan,
        min_speed_ratio=min_speed_ratio if math.isfinite(min_speed_ratio) else nan,
    )
    n = belief.mean.shape[0]
    err_n = belief.mean - np.concatenate([q_true, end.landmarks.ravel()])
    err_n[2] = float(wrap(err_n[2]))
    err = err_n[:3]
    row.update(
        x=q_true[0],
        y=q_true[1],
        theta=q_true[2],
        x_hat=belief.mean[0],
        y_hat=belief.mean[1],
        theta_hat=belief.mean[2],
        err_x=err[0],
        err_y=err[1],
        err_theta=err[2],
    )
    row["state_dim"] = n
    if _finite(P_cons, belief.cov, P_act):
        # the pose's block of each covariance: the columns mean the same at any n
        pose_c, pose_f, pose_a = P_cons[:3, :3], belief.cov[:3, :3], P_act[:3, :3]
        lam_c = np.linalg.eigvalsh(pose_c)
        lam_f = np.linalg.eigvalsh(pose_f)
        lam_a = np.linalg.eigvalsh(pose_a)
        row.update(
            info_lambda_min=1.0 / lam_c[-1],
            info_lambda_max=1.0 / lam_c[0],
            cov_lambda_max=lam_c[-1],
            cov_trace=float(np.trace(pose_c)),
            filter_info_lambda_min=1.0 / lam_f[-1],
            filter_info_lambda_max=1.0 / lam_f[0],
            filter_cov_lambda_max=lam_f[-1],
            filter_cov_trace=float(np.trace(pose_f)),
            actual_cov_lambda_max=lam_a[-1],
            actual_cov_trace=float(np.trace(pose_a)),
            nees=float(err_n @ np.linalg.solve(belief.cov, err_n)),
        )
        if n > 3:
            row.update(_landmark_summary(err_n[3:].reshape(-1, 2), P_cons, belief.cov, P_act))
    row.update(
        preplan=preplan.method,
        preplan_note=preplan.note,
        preplan_value=preplan.value,
        optimum_value=preplan.optimum_value,
        preplan_gap=1.0 - preplan.value / preplan.optimum_value,
        optimum_distinct=preplan.optimum_distinct,
    )
    if scored.any():
        pos = np.asarray(timeseries["coherency_pos"])[scored]
        ang = np.asarray(timeseries["coherency_theta"])[scored]
        row["coherency_rms"] = float(np.sqrt(np.mean(pos**2)))
        row["coherency_max"] = float(np.max(pos))
        row["coherency_theta_max"] = float(np.max(np.abs(ang)))
    return {k: _plain(v) for k, v in row.items()}


def _landmark_summary(err: FloatArray, P_cons: FloatArray, P_filter: FloatArray,
                      P_act: FloatArray) -> dict[str, float]:
    """The estimated markers' summary columns from their errors (k, 2) and the three (n, n)
    covariances: the RMS and largest position error [m], the largest eigenvalue of the
    landmarks' block of each covariance [m^2] (their marginal uncertainty), and the mean area
    of the landmarks' 3-sigma ellipses 9 pi sqrt(det P_j) [m^2] (consistent covariance)."""
    distance = np.hypot(err[:, 0], err[:, 1])
    blocks = [P_cons[3 + 2 * j : 5 + 2 * j, 3 + 2 * j : 5 + 2 * j] for j in range(err.shape[0])]
    areas = [_AREA_3SIGMA * math.sqrt(max(float(np.linalg.det(b)), 0.0)) for b in blocks]
    return {
        "landmark_err_rms": float(np.sqrt(np.mean(distance**2))),
        "landmark_err_max": float(np.max(distance)),
        "landmark_cov_lambda_max": float(np.linalg.eigvalsh(P_cons[3:, 3:])[-1]),
        "landmark_area_3sigma": float(np.mean(areas)),
        "filter_landmark_cov_lambda_max": float(np.linalg.eigvalsh(P_filter[3:, 3:])[-1]),
        "actual_landmark_cov_lambda_max": float(np.linalg.eigvalsh(P_act[3:, 3:])[-1]),
    }


def _plain(value: Any) -> Any:
    """A summary value as a plain Python value: numpy floats as floats, every NaN as the one
    ``math.nan`` (so that two rows of the same run compare equal, NaN and all)."""
    if isinstance(value, float | np.floating):
        return math.nan if math.isnan(value) else float(value)
    return value

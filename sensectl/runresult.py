"""What one closed-loop run returns: tidy columns, no files (the results contract's rows).

``sensectl.simulate.run`` produces a :class:`RunResult`; the orchestration layer writes it
(``summary.json``, ``timeseries.parquet``, ``plan.parquet``) and the recorders draw it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Columns of one summary row (``summary.json`` / ``summary.parquet``), in order.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "planner",
    "seed",
    "status",
    "reason",
    "t_final",
    "energy",
    "x",
    "y",
    "theta",
    "x_hat",
    "y_hat",
    "theta_hat",
    "err_x",
    "err_y",
    "err_theta",
    "info_lambda_min",
    "info_lambda_max",
    "cov_lambda_max",
    "cov_trace",
    "filter_info_lambda_min",
    "filter_info_lambda_max",
    "filter_cov_lambda_max",
    "filter_cov_trace",
    "actual_cov_lambda_max",
    "actual_cov_trace",
    "nees",
    "state_dim",
    "landmark_err_rms",
    "landmark_err_max",
    "landmark_cov_lambda_max",
    "landmark_area_3sigma",
    "filter_landmark_cov_lambda_max",
    "actual_landmark_cov_lambda_max",
    "coherency_rms",
    "coherency_max",
    "coherency_theta_max",
    "min_speed_ratio",
    "preplan",
    "preplan_note",
    "preplan_value",
    "optimum_value",
    "preplan_gap",
    "optimum_distinct",
    "iterations",
    "ascent_suspended",
    "wall_s",
    "ms_per_iteration",
)

#: The filter covariance's six unique entries, as they are named in every table.
COV_COLUMNS: tuple[str, ...] = ("P_xx", "P_xy", "P_xtheta", "P_yy", "P_ytheta", "P_thetatheta")
#: The filter belief: its mean and covariance (time series and plan rows share these names).
BELIEF_COLUMNS: tuple[str, ...] = ("x_hat", "y_hat", "theta_hat", *COV_COLUMNS)

#: Columns of ``timeseries.parquet`` before the per-marker ``z_1 .. z_m``.
TIMESERIES_BASE: tuple[str, ...] = (
    "t",
    "s",
    "x",
    "y",
    "theta",
    *BELIEF_COLUMNS,
    "info_lambda_min",
    "info_lambda_max",
    "filter_info_lambda_min",
    "filter_info_lambda_max",
    "actual_cov_lambda_max",
    "coherency_pos",
    "coherency_theta",
)
#: Columns after ``z_1 .. z_m``.
TIMESERIES_TAIL: tuple[str, ...] = ("omega_R", "omega_L", "energy")

#: Columns of ``plan.parquet`` besides ``ctrl_x_1 .. ctrl_x_N, ctrl_y_1 .. ctrl_y_N``. A plan
#: row's path coordinate and belief are not repeated: they are those of the time-series row of
#: the same ``t`` (the step the update happened in; pre-planning rows, at t = 0, that of row 0).
PLAN_HEAD: tuple[str, ...] = ("t",)
PLAN_TAIL: tuple[str, ...] = (
    "pred_lambda_min",
    "pred_lambda_max",
    "cost",
    "energy_left",
)

#: The summary column naming the numeric environment a run was computed in (the ``id`` of
#: :func:`sensectl.numeric_env.fingerprint`, stamped by the worker that ran it).
NUMERIC_ENV = "numeric_env"
#: The ``summary.json`` (and manifest) key of the whole fingerprint (not a table column).
NUMERIC_ENVIRONMENT = "numeric_environment"

#: Columns that measure time: excluded from "identical results" comparisons.
TIMING_COLUMNS: tuple[str, ...] = ("wall_s", "ms_per_iteration")


#: An estimated marker's columns of ``timeseries.parquet`` (after the tail), ``{i}`` its
#: 1-based marker number: its true position, the filter's estimate and the filter's covariance.
LANDMARK_COLUMNS: tuple[str, ...] = (
    "marker_{i}_x", "marker_{i}_y", "marker_{i}_x_hat", "marker_{i}_y_hat",
    "marker_{i}_P_xx", "marker_{i}_P_xy", "marker_{i}_P_yy",
)


def landmark_numbers(columns: Iterable[Any]) -> tuple[int, ...]:
    """The 1-based numbers of the estimated markers among a time series' column names
    ``columns`` (those with every column of :data:`LANDMARK_COLUMNS`), increasing; empty for a
    run without estimated markers."""
    names = {str(c) for c in columns}
    found = {int(m.group(1)) for name in names if (m := _LANDMARK_KEY.fullmatch(name))}
    return tuple(sorted(i for i in found if all(c.format(i=i) in names for c in LANDMARK_COLUMNS)))


_LANDMARK_KEY = re.compile(r"marker_(\d+)_x_hat")


def timeseries_columns(n_markers: int, landmarks: tuple[int, ...] = ()) -> tuple[str, ...]:
    """The time series' columns for ``n_markers`` measurement rows and the estimated markers
    ``landmarks`` (0-based marker indices, :data:`LANDMARK_COLUMNS` for each)."""
    extra = tuple(name.format(i=i + 1) for i in landmarks for name in LANDMARK_COLUMNS)
    return (TIMESERIES_BASE + tuple(f"z_{i + 1}" for i in range(n_markers)) + TIMESERIES_TAIL
            + extra)


def plan_columns(n_ctrl: int) -> tuple[str, ...]:
    ctrl = tuple(f"ctrl_x_{j + 1}" for j in range(n_ctrl)) + tuple(
        f"ctrl_y_{j + 1}" for j in range(n_ctrl)
    )
    return PLAN_HEAD + ctrl + PLAN_TAIL


@dataclass(frozen=True)
class RunResult:
    """One (planner, seed) run.

    Attributes
    ----------
    summary : dict
        One row, keys :data:`SUMMARY_COLUMNS` (floats in SI units, NaN where undefined).
    timeseries : dict[str, ndarray]
        One entry per simulation step (row 0 is t0), keys :func:`timeseries_columns`.
    plan : dict[str, ndarray]
        One entry per planner update (pre-planning iterations included, at t = 0), keys
        :func:`plan_columns`.
    markers : ndarray, shape (m, 2)
    knots : ndarray, shape (N + degree + 1,)
        Clamped knot vector of the path on s in [0, 1].
    degree : int
    initial_ctrl : ndarray, shape (N, 2)
        Control points of the initial guess (before pre-planning).
    preplanned_ctrl : ndarray, shape (N, 2)
        Control points when the robot starts moving.
    final_ctrl : ndarray, shape (N, 2)
        Control points at the end of the run.
    energy_budget : float
    optimum : dict[str, ndarray] or None
        The offline optimum's table (``optimum.parquet``: one row per start) when asked for.
    optimum_ctrl : ndarray, shape (N, 2), or None
        The best path known at t0 (the offline optimum's).
    """

    summary: dict[str, Any]
    timeseries: dict[str, np.ndarray]
    plan: dict[str, np.ndarray]
    markers: np.ndarray
    knots: np.ndarray
    degree: int
    initial_ctrl: np.ndarray
    preplanned_ctrl: np.ndarray
    final_ctrl: np.ndarray
    energy_budget: float
    optimum: dict[str, np.ndarray] | None = None
    optimum_ctrl: np.ndarray | None = None

"""One closed-loop run: the true robot, the EKF, and the planner reshaping the path online.

Per simulation step of length dt (the last one shortened so that the path ends exactly at s = 1):

1. the commanded wheel speeds u come from the current spline at s (flatness, constant speed v);
2. the true robot moves with u + w, w ~ N(0, V/dt) held over the step (an exact arc);
3. the EKF predicts with u (the OG planner's filter with V = 0 unless configured otherwise);
4. the markers measure squared distances with noise N(0, R/dt); the EKF updates;
5. s advances by the timing law ds/dt = v / |gamma'(s)| (midpoint rule);
6. every planner period the control points move one step of the task law (``planners.law_step``),
   until less than ``FINAL_PLAN_FRACTION`` of the budget is left (the plan is then final).

Items 1-5 are one compiled call, :func:`sensectl.core.loop_step.step`.

Before the robot moves, the planner iterates the law from q_hat(t0) (pre-planning,
``planners.preplan``). Besides the
filter's own covariance, two covariances are propagated on the same linearisation: the
*consistent* one (optimal gain, true V) and the *actual* one (the filter's gains, true V).

Random streams derive from ``SeedSequence(entropy=config.seed, spawn_key=(seed, purpose))``:
purpose 0 the initial random path, 1 the actuation noise, 2 the measurement noise. The planner
never enters the key, so every planner of a seed sees the same path guess and the same noise.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sensectl.config import RunConfig
from sensectl.core import ekf, kernels, loop_step, unicycle
from sensectl.core.ekf import Belief
from sensectl.initial_paths import random_path, straight_path
from sensectl.planners import PlanningProblem, law_step, make_planner, preplan
from sensectl.runresult import (
    BELIEF_COLUMNS,
    COV_COLUMNS,
    SUMMARY_COLUMNS,
    RunResult,
    plan_columns,
    timeseries_columns,
)

FloatArray = NDArray[np.float64]

PURPOSE_PATH, PURPOSE_ACTUATION, PURPOSE_MEASUREMENT = 0, 1, 2

#: The plan is final once less than this fraction of the energy budget is left (the last ~0.5 s
#: of a Table I run): the robot then finishes the frozen path on its feedforward inputs.
#: Re-planning a path that short lets the coherency task kink it (an estimate correction of a few
#: centiradians needs a sharp turn over a few centimetres): steps no longer resolve the turn, the
#: spent energy exceeds the planned one, and once the budget is negative the energy task is
#: infeasible. With the final plan frozen, spent and planned energy agree to ~0.2 %.
FINAL_PLAN_FRACTION = 0.05


class Diverged(Exception):
    """A run left the domain where its numbers mean something (reason in the message)."""


def warm_up() -> None:
    """Touch every compiled function of a run (one tiny run per planner, ~0.3 s from numba's
    on-disk cache; the full compile on a fresh install), so later runs start at full speed."""
    config = RunConfig()
    tiny = replace(
        config,
        planner=replace(config.planner, preplan_iterations=1),
        simulation=replace(config.simulation, time_cap=0.03),
    )
    for planner in ("cre", "og", "random"):
        run(tiny, planner, 0)


def streams(entropy: int, seed: int) -> tuple[np.random.Generator, ...]:
    """The run's three generators: initial path, actuation noise, measurement noise."""
    return tuple(
        np.random.default_rng(np.random.SeedSequence(entropy=entropy, spawn_key=(seed, purpose)))
        for purpose in (PURPOSE_PATH, PURPOSE_ACTUATION, PURPOSE_MEASUREMENT)
    )


def _finite(*arrays: Any) -> bool:
    """All entries finite (a sum is NaN or infinite as soon as one entry is)."""
    return math.isfinite(sum(float(a.sum()) for a in arrays))


def run(config: RunConfig, planner: str, seed: int) -> RunResult:
    """Simulate one (planner, seed) run of the scenario described by ``config``.

    Never raises for numerical trouble: a non-finite number or a singular path ends the run with
    status ``diverged`` and a reason; the time cap with ``timeout``.
    """
    wall0 = time.perf_counter()
    problem = PlanningProblem.from_config(config)
    plan_obj = make_planner(planner)
    cfg = config.planner
    dt = config.simulation.dt
    steps_per_update = max(1, int(round(cfg.period / dt)))
    rng_path, rng_act, rng_meas = streams(config.seed, seed)

    q_true = np.asarray(config.initial.state, dtype=float)
    q_hat0 = np.asarray(config.initial.estimate, dtype=float)
    P0 = np.diag(np.asarray(config.initial.covariance, dtype=float))
    V_true = problem.V
    V_filter = V_true if plan_obj.filter_models_actuation_noise(cfg) else np.zeros((2, 2))
    R_chol: FloatArray = np.asarray(np.linalg.cholesky(problem.R), dtype=np.float64)
    V_chol: FloatArray = np.asarray(np.linalg.cholesky(V_true), dtype=np.float64)
    n_markers = problem.markers.shape[0]
    speed = float(config.robot.speed)

    # Every planner draws the seed's random path, so the streams stay aligned across planners.
    ctrl_random = random_path(
        q_hat0, config.path, problem.knots, problem.T_inv, problem.M, rng_path
    )
    if planner == "random" or config.path.initial == "random":
        ctrl = ctrl_random
    else:
        ctrl = straight_path(q_hat0, config.path, problem.knots, problem.T_inv, problem.M)
    initial_ctrl = ctrl.copy()

    belief = Belief(q_hat0.copy(), P0.copy())
    P_cons = P0.copy()
    P_act = P0.copy()
    # rows are gathered by reference (no array appended is ever modified afterwards) and
    # stacked into columns once, at the end of the run
    plan_log = _Log("t", "s", "ctrl", "mean", "cov", "cost", "energy_left", "matrix")
    step_log = _Log(
        "t", "s", "q", "mean", "cov", "P_cons", "P_act", "coherency", "z", "u", "energy"
    )
    no_matrix = np.full((3, 3), math.nan)
    planner_time = 0.0
    iterations = 0
    t = 0.0
    s = 0.0
    energy_spent = 0.0
    status, reason = "ok", ""
    last_u = np.zeros(2)
    last_z = np.full(n_markers, math.nan)
    last_coh = np.zeros(3)
    min_speed = math.inf

    def record_plan(ctrl_before: FloatArray, cost: float, matrix: FloatArray) -> None:
        """One plan row: the control points an update started from and task 4's measure."""
        plan_log.add(
            t, s, ctrl_before, belief.mean, belief.cov, cost,
            problem.energy_budget - energy_spent, matrix,
        )  # fmt: skip

    def planner_update(info: FloatArray) -> None:
        nonlocal ctrl, planner_time, iterations, last_coh
        tic = time.perf_counter()
        step = law_step(problem, plan_obj, ctrl, s, belief.mean, info, energy_spent)
        planner_time += time.perf_counter() - tic
        iterations += 1
        if not loop_step.finite(step.ctrl):
            raise Diverged("non-finite control points")
        objective = step.objective
        if objective is None:
            record_plan(ctrl, math.nan, no_matrix)
        else:
            record_plan(ctrl, objective.value, objective.matrix)
        last_coh = step.coherency_error
        ctrl = step.ctrl

    def record_step() -> None:
        step_log.add(
            t, s, q_true, belief.mean, belief.cov, P_cons, P_act, last_coh, last_z, last_u,
            energy_spent,
        )  # fmt: skip

    preplanned_ctrl = initial_ctrl  # replaced when pre-planning completes
    try:
        # pre-planning: the belief, s and the energy spent do not change while it runs
        tic = time.perf_counter()
        pre = preplan(
            problem, plan_obj, ctrl, belief.mean, ekf.information(belief.cov),
            cfg.preplan_iterations,
        )  # fmt: skip
        planner_time += time.perf_counter() - tic
        iterations += pre.done + int(pre.diverged)
        for k in range(pre.done):
            record_plan(pre.ctrls[k], pre.values[k], pre.matrices[k])
        if pre.diverged:
            raise Diverged("non-finite control points")
        ctrl = np.ascontiguousarray(pre.ctrls[pre.done])
        if pre.done:
            last_coh = pre.coherency_error
        preplanned_ctrl = ctrl.copy()
        record_step()
        k = 0
        while s < 1.0:
            if t >= config.simulation.time_cap - 1e-12:
                status, reason = (
                    "timeout",
                    f"time cap {config.simulation.time_cap:g} s reached at s = {s:.4f}",
                )
                break
            (
                code, s_next, h, speed_s, d_energy, u, z,
                q_next, mean_next, P_next, P_cons_next, P_act_next,
            ) = loop_step.step(
                ctrl, problem.knots, problem.degree, s, speed, dt, problem.T, problem.T_inv,
                problem.M, problem.markers, problem.R, R_chol, V_true, V_chol, V_filter,
                q_true, belief.mean, belief.cov, P_cons, P_act,
                rng_act.standard_normal((2,)), rng_meas.standard_normal((n_markers,)),
            )  # fmt: skip
            min_speed = min(min_speed, speed_s)
            if code == loop_step.SINGULAR_PATH:
                raise Diverged(f"singular path: |gamma'(s)| = {speed_s:.3g} at s = {s:.4f}")
            if code == loop_step.NOT_POSITIVE_DEFINITE:
                raise Diverged(f"innovation covariance not positive definite at t = {t:.3f} s")
            q_true, belief, P_cons, P_act = (
                q_next,
                Belief(mean_next, P_next),
                P_cons_next,
                P_act_next,
            )
            energy_spent += d_energy
            s = s_next
            t += h
            k += 1
            last_u, last_z = u, z
            if code == loop_step.NOT_FINITE:
                raise Diverged(f"non-finite state or covariance at t = {t:.3f} s")
            final = (
                problem.energy_budget - energy_spent <= FINAL_PLAN_FRACTION * problem.energy_budget
            )
            if s < 1.0 and k % steps_per_update == 0 and not final:
                planner_update(ekf.information(belief.cov))
            else:
                q_gamma, _ = kernels.coherency(ctrl, problem.knots, problem.degree, s)
                last_coh = q_gamma - belief.mean
                last_coh[2] = float(unicycle.wrap_angle(last_coh[2]))
            record_step()
    except Diverged as exc:
        status, reason = "diverged", str(exc)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        status, reason = "diverged", f"{type(exc).__name__}: {exc}"

    timeseries = _timeseries_columns(step_log, n_markers)
    plan = _plan_columns(plan_log, problem.n_ctrl)
    wall = time.perf_counter() - wall0
    summary = _summary(
        planner,
        seed,
        status,
        reason,
        t,
        energy_spent,
        q_true,
        belief,
        P_cons,
        P_act,
        timeseries,
        min_speed / cfg.delta_min,
        problem.energy_budget,
        iterations,
        wall,
        planner_time,
    )
    return RunResult(
        summary=summary,
        timeseries=timeseries,
        plan=plan,
        markers=problem.markers.copy(),
        knots=problem.knots.copy(),
        degree=problem.degree,
        initial_ctrl=initial_ctrl,
        preplanned_ctrl=preplanned_ctrl,
        final_ctrl=ctrl.copy(),
        energy_budget=problem.energy_budget,
    )


class _Log:
    """Rows of named fields gathered during a run; :meth:`stacked` turns a field into an array."""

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


def _timeseries_columns(log: _Log, n_markers: int) -> dict[str, FloatArray]:
    """Columns of ``timeseries.parquet`` (keys :func:`timeseries_columns`) from the step log."""
    n = len(log)
    q = log.stacked("q").reshape(n, 3)
    mean = log.stacked("mean").reshape(n, 3)
    cov = log.stacked("cov").reshape(n, 3, 3)
    lam_f = np.linalg.eigvalsh(cov)  # ascending, (n, 3)
    lam_c = np.linalg.eigvalsh(log.stacked("P_cons").reshape(n, 3, 3))
    lam_a = np.linalg.eigvalsh(log.stacked("P_act").reshape(n, 3, 3))
    coh = log.stacked("coherency").reshape(n, 3)
    z = log.stacked("z").reshape(n, n_markers)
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
        **{f"z_{i + 1}": z[:, i] for i in range(n_markers)},
        "omega_R": u[:, 0],
        "omega_L": u[:, 1],
        "energy": log.stacked("energy"),
    }
    return {name: np.ascontiguousarray(out[name]) for name in timeseries_columns(n_markers)}


def _plan_columns(log: _Log, n_ctrl: int) -> dict[str, FloatArray]:
    """Columns of ``plan.parquet`` (keys :func:`plan_columns`) from the planner-update log."""
    n = len(log)
    ctrl = log.stacked("ctrl").reshape(n, n_ctrl, 2)
    stack = log.stacked("matrix").reshape(n, 3, 3)
    lam = np.full((n, 3), math.nan)
    known = np.isfinite(stack).all(axis=(1, 2))
    if known.any():
        lam[known] = np.linalg.eigvalsh(stack[known])
    out = {
        "t": log.stacked("t"),
        "s": log.stacked("s"),
        **{f"ctrl_x_{j + 1}": ctrl[:, j, 0] for j in range(n_ctrl)},
        **{f"ctrl_y_{j + 1}": ctrl[:, j, 1] for j in range(n_ctrl)},
        **_belief_columns(log.stacked("mean").reshape(n, 3), log.stacked("cov").reshape(n, 3, 3)),
        "pred_lambda_min": lam[:, 0],
        "pred_lambda_max": lam[:, 2],
        "cost": log.stacked("cost"),
        "energy_left": log.stacked("energy_left"),
    }
    return {name: np.ascontiguousarray(out[name]) for name in plan_columns(n_ctrl)}


def _summary(
    planner: str,
    seed: int,
    status: str,
    reason: str,
    t: float,
    energy_spent: float,
    q_true: FloatArray,
    belief: Belief,
    P_cons: FloatArray,
    P_act: FloatArray,
    ts: dict[str, FloatArray],
    min_speed_ratio: float,
    energy_budget: float,
    iterations: int,
    wall: float,
    planner_time: float,
) -> dict[str, Any]:
    nan = math.nan
    row: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS, nan)
    row.update(
        planner=planner,
        seed=int(seed),
        status=status,
        reason=reason,
        t_final=t,
        energy=energy_spent,
        iterations=int(iterations),
        wall_s=wall,
        ms_per_iteration=1e3 * planner_time / iterations if iterations else nan,
        min_speed_ratio=min_speed_ratio if math.isfinite(min_speed_ratio) else nan,
    )
    err = belief.mean - q_true
    err[2] = float(unicycle.wrap_angle(err[2]))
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
    if _finite(P_cons, belief.cov, P_act):
        lam_c = np.linalg.eigvalsh(P_cons)
        lam_f = np.linalg.eigvalsh(belief.cov)
        lam_a = np.linalg.eigvalsh(P_act)
        row.update(
            info_lambda_min=1.0 / lam_c[-1],
            info_lambda_max=1.0 / lam_c[0],
            cov_lambda_max=lam_c[-1],
            cov_trace=float(np.trace(P_cons)),
            filter_info_lambda_min=1.0 / lam_f[-1],
            filter_info_lambda_max=1.0 / lam_f[0],
            filter_cov_lambda_max=lam_f[-1],
            filter_cov_trace=float(np.trace(belief.cov)),
            actual_cov_lambda_max=lam_a[-1],
            actual_cov_trace=float(np.trace(P_act)),
            nees=float(err @ np.linalg.solve(belief.cov, err)),
        )
    # the coherency task runs from the first second (after the initial correction) until the
    # plan is final; while the path is frozen nothing re-anchors it, so that phase is not scored
    replanning = ts["energy"] < (1.0 - FINAL_PLAN_FRACTION) * energy_budget
    after = (ts["t"] > 1.0) & replanning
    if after.any():
        pos = np.asarray(ts["coherency_pos"])[after]
        ang = np.asarray(ts["coherency_theta"])[after]
        row["coherency_rms"] = float(np.sqrt(np.mean(pos**2)))
        row["coherency_max"] = float(np.max(pos))
        row["coherency_theta_max"] = float(np.max(np.abs(ang)))
    return {
        k: (float(v) if isinstance(v, np.floating) else v)
        for k, v in row.items()
        if k in SUMMARY_COLUMNS
    }


#: (row, column) of each unique covariance entry, in the order of ``COV_COLUMNS``.
_COV_ENTRIES: dict[str, tuple[int, int]] = dict(
    zip(COV_COLUMNS, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)), strict=True)
)

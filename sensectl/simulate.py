"""One closed-loop run: the true robot, the EKF, and the planner reshaping the path online.

Per simulation step of length dt (the last one shortened so that the path ends exactly at s = 1):

1. the commanded wheel speeds u come from the current spline at s (flatness, constant speed v);
2. the true robot moves with u + w, w ~ N(0, V/dt) held over the step (an exact arc);
3. the EKF predicts with u (the OG planner's filter with V = 0 unless configured otherwise);
4. the markers measure squared distances with noise N(0, R/dt); the EKF updates;
5. s advances by the timing law ds/dt = v / |gamma'(s)| (midpoint rule);
6. every planner period the control points move one step of the task law (``planners.law_step``),
   until less than ``FINAL_PLAN_FRACTION`` of the budget is left (the plan is then final).

Before the robot moves, the planner iterates the law from q_hat(t0) (pre-planning). Besides the
filter's own covariance, two covariances are propagated on the same linearisation: the
*consistent* one (optimal gain, true V) and the *actual* one (the filter's gains, true V).

Random streams derive from ``SeedSequence(entropy=config.seed, spawn_key=(seed, purpose))``:
purpose 0 the initial random path, 1 the actuation noise, 2 the measurement noise. The planner
never enters the key, so every planner of a seed sees the same path guess and the same noise.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sensectl.config import RunConfig
from sensectl.core import bspline, ekf, kernels, unicycle
from sensectl.core import markers as mk
from sensectl.core.ekf import Belief
from sensectl.initial_paths import random_path, straight_path
from sensectl.planners import LawStep, PlanningProblem, law_step, make_planner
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


def streams(entropy: int, seed: int) -> tuple[np.random.Generator, ...]:
    """The run's three generators: initial path, actuation noise, measurement noise."""
    return tuple(
        np.random.default_rng(np.random.SeedSequence(entropy=entropy, spawn_key=(seed, purpose)))
        for purpose in (PURPOSE_PATH, PURPOSE_ACTUATION, PURPOSE_MEASUREMENT)
    )


def _finite(*arrays: Any) -> bool:
    """All entries finite (a sum is NaN or infinite as soon as one entry is)."""
    return math.isfinite(sum(float(a.sum()) for a in arrays))


def _path_point(problem: PlanningProblem, ctrl: FloatArray, s: float) -> FloatArray:
    """(gamma, gamma', gamma'') at s, shape (3, 2)."""
    span, ders = bspline.basis_derivatives(problem.knots, problem.degree, s, 2)
    local = ctrl[span - problem.degree : span + 1]
    return np.asarray(ders @ local)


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
    R_chol = np.linalg.cholesky(problem.R)
    V_chol = np.linalg.cholesky(V_true)
    n_markers = problem.markers.shape[0]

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
    ts_cols = timeseries_columns(n_markers)
    plan_cols = plan_columns(problem.n_ctrl)
    # rows are gathered as small arrays and turned into columns once, at the end of the run
    plan_rows: list[FloatArray] = []
    plan_matrices: list[FloatArray] = []
    ts_rows: list[FloatArray] = []
    ts_covs: list[FloatArray] = []  # (filter, consistent, actual) per step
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

    def record_plan(step: LawStep, ctrl_before: FloatArray) -> None:
        cost = math.nan if step.objective is None else step.objective.value
        plan_rows.append(
            np.concatenate(
                [
                    (t, s),
                    ctrl_before[:, 0],
                    ctrl_before[:, 1],
                    belief.mean,
                    belief.cov[_COV_ROWS, _COV_COLS],
                    (cost, problem.energy_budget - energy_spent),
                ]
            )
        )
        plan_matrices.append(no_matrix if step.objective is None else step.objective.matrix)

    def planner_update() -> None:
        nonlocal ctrl, planner_time, iterations, last_coh
        tic = time.perf_counter()
        step = law_step(
            problem, plan_obj, ctrl, s, belief.mean, ekf.information(belief.cov), energy_spent
        )
        planner_time += time.perf_counter() - tic
        iterations += 1
        if not _finite(step.ctrl):
            raise Diverged("non-finite control points")
        record_plan(step, ctrl)
        last_coh = step.coherency_error
        ctrl = step.ctrl

    def record_step() -> None:
        ts_rows.append(
            np.concatenate(
                [
                    (t, s),
                    q_true,
                    belief.mean,
                    belief.cov[_COV_ROWS, _COV_COLS],
                    (math.hypot(last_coh[0], last_coh[1]), last_coh[2]),
                    last_z,
                    last_u,
                    (energy_spent,),
                ]
            )
        )
        ts_covs.append(np.stack([belief.cov, P_cons, P_act]))

    preplanned_ctrl = initial_ctrl  # replaced when pre-planning completes
    try:
        for _ in range(cfg.preplan_iterations):
            planner_update()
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
            pt = _path_point(problem, ctrl, s)
            speed_s = float(np.hypot(*pt[1]))
            min_speed = min(min_speed, speed_s)
            if not speed_s > 1e-9:
                raise Diverged(f"singular path: |gamma'(s)| = {speed_s:.3g} at s = {s:.4f}")
            u = unicycle.flat_inputs(pt[1], pt[2], config.robot.speed, problem.T)
            # timing law, midpoint rule; the last step is shortened to end at s = 1
            s_mid = min(1.0, s + 0.5 * dt * config.robot.speed / speed_s)
            speed_mid = float(np.hypot(*_path_point(problem, ctrl, s_mid)[1]))
            ds = dt * config.robot.speed / speed_mid
            h = dt
            if s + ds >= 1.0:
                h = (1.0 - s) * speed_mid / config.robot.speed
                ds = 1.0 - s
            w = V_chol @ rng_act.standard_normal(2) / math.sqrt(h)
            nu = R_chol @ rng_meas.standard_normal(n_markers) / math.sqrt(h)
            R_step = problem.R / h
            q_true, _ = unicycle.step(q_true, u + w, h, problem.T)
            q_true[2] = float(unicycle.wrap_angle(q_true[2]))
            Q_true = ekf.process_noise(belief.mean, problem.T, V_true, h)
            belief, F, _ = ekf.predict(belief, u, h, problem.T, V_filter)
            P_cons = ekf.covariance_predict(P_cons, F, Q_true)
            P_act = ekf.covariance_predict(P_act, F, Q_true)
            z = mk.measure(q_true, problem.markers) + nu
            belief, H, K = ekf.update(belief, z, problem.markers, R_step)
            P_cons = ekf.joseph_update(P_cons, H, R_step, ekf.kalman_gain(P_cons, H, R_step))
            P_act = ekf.joseph_update(P_act, H, R_step, K)
            energy_spent += float(np.sqrt(u @ problem.M @ u)) * h
            s = min(1.0, s + ds)
            t += h
            k += 1
            last_u, last_z = u, z
            if not _finite(q_true, belief.mean, belief.cov, P_cons, P_act):
                raise Diverged(f"non-finite state or covariance at t = {t:.3f} s")
            final = (
                problem.energy_budget - energy_spent <= FINAL_PLAN_FRACTION * problem.energy_budget
            )
            if s < 1.0 and k % steps_per_update == 0 and not final:
                planner_update()
            else:
                q_gamma, _ = kernels.coherency(ctrl, problem.knots, problem.degree, s)
                last_coh = q_gamma - belief.mean
                last_coh[2] = float(unicycle.wrap_angle(last_coh[2]))
            record_step()
    except Diverged as exc:
        status, reason = "diverged", str(exc)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        status, reason = "diverged", f"{type(exc).__name__}: {exc}"

    timeseries = _timeseries_columns(ts_cols, ts_rows, ts_covs, n_markers)
    plan = _plan_columns(plan_cols, plan_rows, plan_matrices, problem.n_ctrl)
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


def _timeseries_columns(
    names: tuple[str, ...],
    rows: list[FloatArray],
    covs: list[FloatArray],
    n_markers: int,
) -> dict[str, FloatArray]:
    """Columns of ``timeseries.parquet`` from the per-step rows and covariance stacks."""
    n = len(rows)
    lam = np.linalg.eigvalsh(np.asarray(covs, dtype=float).reshape(n, 3, 3, 3))  # (n, 3, 3)
    raw = [
        "t",
        "s",
        "x",
        "y",
        "theta",
        *BELIEF_COLUMNS,
        "coherency_pos",
        "coherency_theta",
        *(f"z_{i + 1}" for i in range(n_markers)),
        "omega_R",
        "omega_L",
        "energy",
    ]
    table = np.asarray(rows, dtype=float).reshape(n, len(raw))  # the layout of record_step
    out = {name: np.ascontiguousarray(table[:, j]) for j, name in enumerate(raw)}
    out["filter_info_lambda_min"] = 1.0 / lam[:, 0, 2]
    out["filter_info_lambda_max"] = 1.0 / lam[:, 0, 0]
    out["info_lambda_min"] = 1.0 / lam[:, 1, 2]
    out["info_lambda_max"] = 1.0 / lam[:, 1, 0]
    out["actual_cov_lambda_max"] = np.ascontiguousarray(lam[:, 2, 2])
    return {name: out[name] for name in names}


def _plan_columns(
    names: tuple[str, ...],
    rows: list[FloatArray],
    matrices: list[FloatArray],
    n_ctrl: int,
) -> dict[str, FloatArray]:
    """Columns of ``plan.parquet`` from the per-update rows and the planners' matrices."""
    n = len(rows)
    raw = [
        "t",
        "s",
        *(f"ctrl_x_{j + 1}" for j in range(n_ctrl)),
        *(f"ctrl_y_{j + 1}" for j in range(n_ctrl)),
        *BELIEF_COLUMNS,
        "cost",
        "energy_left",
    ]
    table = np.asarray(rows, dtype=float).reshape(n, len(raw))  # the layout of record_plan
    out = {name: np.ascontiguousarray(table[:, j]) for j, name in enumerate(raw)}
    stack = np.asarray(matrices, dtype=float).reshape(n, 3, 3)
    lam = np.full((n, 3), math.nan)
    known = np.isfinite(stack).all(axis=(1, 2))
    if known.any():
        lam[known] = np.linalg.eigvalsh(stack[known])
    out["pred_lambda_min"] = np.ascontiguousarray(lam[:, 0])
    out["pred_lambda_max"] = np.ascontiguousarray(lam[:, 2])
    return {name: out[name] for name in names}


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
_COV_ROWS = np.array([a for a, _ in _COV_ENTRIES.values()])
_COV_COLS = np.array([b for _, b in _COV_ENTRIES.values()])

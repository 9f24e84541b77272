"""One closed-loop run: the true robot, the EKF, and the planner reshaping the path online.

Per simulation step of length dt (the last one shortened so that the path ends exactly at s = 1):

1. the commanded wheel speeds u come from the current spline at s (flatness, constant speed v);
2. the true robot moves with u + w, w ~ N(0, V/h) held over the step of length h (an exact arc);
3. the EKF predicts with u (the OG planner's filter with V = 0 unless configured otherwise);
4. each marker is measured by its sensor model (:mod:`sensectl.core.sensors`; the paper's
   squared distance by default) with noise N(0, R/h); the EKF updates;
5. s advances by the timing law ds/dt = v / |gamma'(s)| (midpoint rule);
6. every planner period the control points move one step of the task law
   (:func:`sensectl.planners.law_step`), until less than ``FINAL_PLAN_FRACTION`` of the budget
   is left (the plan is then final); with ``[planner] replan = false`` never (the pre-planned
   path is executed open loop on the plan).

Items 1-5 are one compiled call, :func:`sensectl.core.loop_step.step` (the paper's state), or
:func:`sensectl.core.loop_step_n.step_n` over the augmented state q = (x, y, theta, l_1 .. l_k)
when ``[markers] estimated`` flags k markers (static landmarks: the belief, the three
covariances and NEES over n = 3 + 2k states; the planners measure the ``[planner] objective``'s
block at the landmarks' current estimates, :meth:`PlanningProblem.at`). The loop's state between
two steps is a :class:`LoopState`; :func:`advance` takes one and returns the next; the
:class:`~sensectl.runlog.RunLog` records the rows.

Before the robot moves, the path is pre-planned from q_hat(t0)
(:func:`sensectl.preplanning.preplan`: by default the planner's own measure maximised by the NLP
of :mod:`sensectl.preplanning.nlp`; with ``[planner] preplan = "law"``, as the NLP's fallback
and for the random planner, the law's updates at s = 0 of :mod:`sensectl.preplanning.law`);
with ``[planner] optimum_starts`` the offline optimum of :mod:`sensectl.preplanning.optimum`
bounds it. Besides the filter's own covariance, two covariances are propagated on the same
linearisation: the *consistent* one (optimal gain, true V) and the *actual* one (the filter's
gains, true V).

Random streams derive from ``SeedSequence(entropy=config.seed, spawn_key=(seed, purpose))``:
purpose 0 the initial random path, 1 the actuation noise, 2 the measurement noise, 3 the
further random starts of the offline optimum (drawn only when it is asked for), 4 the estimated
markers' true positions (drawn only when a marker is estimated), all from
:func:`sensectl.seeds.stream`. The planner never enters the key, so every planner of a seed
sees the same path guess and the same noise.

Status: ``ok``, ``timeout`` (the time cap) or ``diverged`` (numerical trouble: a non-finite
number, a singular path, an innovation covariance that is not positive definite, a singular
matrix); the reason says which. Any other exception is a bug and propagates (the sweep's worker
writes it as ``failed`` with its type and message).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from sensectl.config import RunConfig
from sensectl.core import bspline, ekf, kernels, loop_step, loop_step_n, sensors
from sensectl.core.angles import wrap
from sensectl.core.ekf import Belief
from sensectl.core.types import FloatArray
from sensectl.initial_paths import InfeasibleBudget, random_path, straight_path
from sensectl.planners import PLANNERS, Planner, PlanningProblem, law_step, make_planner
from sensectl.preplanning import Preplan, preplan
from sensectl.preplanning.optimum import Optimum, offline_optimum, starts
from sensectl.runlog import PreplanEnd, RunEnd, RunLog, summary_row
from sensectl.runresult import RunResult
from sensectl.seeds import PURPOSE_OPTIMUM, PURPOSE_TRUTH, stream, streams

#: The plan is final once less than this fraction of the energy budget is left (the last ~0.5 s
#: of a Table I run): the robot then finishes the frozen path on its feedforward inputs.
#: Re-planning a path that short lets the coherency task kink it (an estimate correction of a few
#: centiradians needs a sharp turn over a few centimetres): steps no longer resolve the turn, the
#: spent energy exceeds the planned one, and once the budget is negative the energy task is
#: infeasible. With the final plan frozen, spent and planned energy agree to ~0.2 %.
FINAL_PLAN_FRACTION = 0.05
#: The coherency error is scored after this time [s] (the initial correction of e(t0) is over).
COHERENCY_SCORED_AFTER = 1.0


def warm_up() -> None:
    """Touch every compiled function of a run (one tiny run per planner, ~0.3 s from numba's
    on-disk cache; the full compile on a fresh install), so later runs start at full speed."""
    config = RunConfig()
    tiny = replace(
        config,
        planner=replace(config.planner, preplan_iterations=1),
        simulation=replace(config.simulation, time_cap=0.03),
    )
    for planner in PLANNERS:
        run(tiny, planner, 0)


@dataclass(frozen=True)
class Loop:
    """What stays fixed during one run: the problem, the planner and the noise factors."""

    config: RunConfig
    problem: PlanningProblem
    planner: Planner
    V_filter: FloatArray  # (2, 2) the actuation noise the planner's filter assumes
    R_chol: FloatArray  # (m, m) lower Cholesky factor of R
    V_chol: FloatArray  # (2, 2) lower Cholesky factor of the true V
    steps_per_update: int  # simulation steps per planner period
    step_spec: loop_step.StepSpec  # what the compiled step reads of all the above
    # (k, 2) the estimated markers' true positions (:func:`true_landmarks`), in slot order
    landmarks: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))

    @staticmethod
    def of(config: RunConfig, planner: str, landmarks: FloatArray | None = None) -> Loop:
        """The loop of ``planner`` on ``config``; ``landmarks`` the estimated markers' truth
        (default: at their nominal positions)."""
        problem = PlanningProblem.from_config(config)
        if landmarks is None:
            landmarks = _nominal_landmarks(config)
        plan_obj = make_planner(planner)
        cfg = config.planner
        V_filter = problem.V if plan_obj.filter_models_actuation_noise(cfg) else np.zeros((2, 2))
        R_chol = np.asarray(np.linalg.cholesky(problem.R), dtype=np.float64)
        V_chol = _factor(problem.V)
        return Loop(
            config=config,
            problem=problem,
            planner=plan_obj,
            V_filter=V_filter,
            R_chol=R_chol,
            V_chol=V_chol,
            steps_per_update=max(1, int(round(cfg.period / config.simulation.dt))),
            step_spec=loop_step.StepSpec(
                knots=problem.knots, degree=problem.degree, speed=problem.speed,
                dt=config.simulation.dt, T=problem.T, T_inv=problem.T_inv, M=problem.M,
                markers=problem.markers, models=problem.information.models, R=problem.R,
                R_chol=R_chol, V=problem.V, V_chol=V_chol, V_filter=V_filter,
                growth=problem.information.growth,
            ),
            landmarks=np.ascontiguousarray(landmarks, dtype=np.float64).reshape(-1, 2),
        )


def _nominal_landmarks(config: RunConfig) -> FloatArray:
    """The estimated markers' nominal positions (k, 2), in slot order."""
    markers = np.asarray(config.sensing.markers, dtype=np.float64).reshape(-1, 2)
    return markers[list(config.sensing.landmarks)].reshape(-1, 2)


def true_landmarks(config: RunConfig, seed: int) -> FloatArray:
    """The estimated markers' true positions (k, 2) of seed index ``seed``: each drawn around
    its nominal position with its prior, l_j ~ N(m_j, prior_j I_2), from the seed's stream of
    ``PURPOSE_TRUTH`` (drawn only when a marker is estimated, so no other stream moves, and
    without the planner, so every planner of a seed meets the same map)."""
    nominal = _nominal_landmarks(config)
    if not nominal.size:
        return nominal
    prior = np.asarray(config.sensing.prior, dtype=np.float64)[list(config.sensing.landmarks)]
    xi = stream(config.seed, seed, PURPOSE_TRUTH).standard_normal(nominal.shape)
    return np.asarray(nominal + np.sqrt(prior)[:, None] * xi, dtype=np.float64)


def _factor(V: FloatArray) -> FloatArray:
    """A factor F with F F^T = V (2, 2): the lower Cholesky factor when V is positive definite,
    else from V's eigen-decomposition (V positive semi-definite, e.g. noise-free wheels)."""
    try:
        return np.asarray(np.linalg.cholesky(V), dtype=np.float64)
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(V)
        return np.asarray(vec * np.sqrt(np.clip(lam, 0.0, None)), dtype=np.float64)


class LoopState(NamedTuple):
    """The closed loop between two simulation steps."""

    t: float  # [s]
    s: float  # path parameter in [0, 1]
    k: int  # simulation steps taken
    q: FloatArray  # (3,) the true pose (estimated markers' truth: ``Loop.landmarks``)
    belief: Belief  # the planner's filter, over n = 3 + 2k states
    P_cons: FloatArray  # (n, n) the consistent covariance
    P_act: FloatArray  # (n, n) the actual error covariance of the filter used
    ctrl: FloatArray  # (N, 2) the current plan
    energy_spent: float  # E(s_0, s_t) (eq. 6)
    u: FloatArray  # (2,) the last commanded wheel speeds
    z: FloatArray  # (m,) the last measurements
    coherency: FloatArray  # (3,) q_gamma(s_t) - q_hat, heading wrapped
    min_speed: float  # min |gamma'(s)| so far
    last_move: float = 0.0  # [m] the largest control-point move of the last planner update
    last_regularity: float = 0.0  # U (eqs. 15-16) before the last planner update


class Advance(NamedTuple):
    """What :func:`advance` did: the next state, or why the run diverged."""

    state: LoopState
    diverged: str = ""  # the reason, or "" (with a reason, ``state`` is the one to report)


def advance(
    loop: Loop, state: LoopState, xi_w: FloatArray, xi_z: FloatArray, log: RunLog
) -> Advance:
    """One simulation step from ``state`` (items 1-6 of the module docstring).

    ``xi_w`` (2,) and ``xi_z`` (m,) are the step's standard normal draws. A planner update is
    recorded in ``log`` as it happens; the step's own row is the caller's to record.
    """
    problem = loop.problem
    start = loop_step.StepState(state.s, state.q, state.belief.mean, state.belief.cov,
                                state.P_cons, state.P_act)
    if problem.state is None:
        code, h, speed_s, d_energy, u, z, after = loop_step.step(
            state.ctrl, loop.step_spec, start, xi_w, xi_z
        )
    else:
        code, h, speed_s, d_energy, u, z, after = loop_step_n.step_n(
            state.ctrl, loop.step_spec, start, problem.state.slots, loop.landmarks, xi_w, xi_z
        )
    min_speed = min(state.min_speed, speed_s)
    if code == loop_step.SINGULAR_PATH:
        return Advance(
            state._replace(min_speed=min_speed),
            f"singular path: |gamma'(s)| = {speed_s:.3g} at s = {state.s:.4f}",
        )
    if code == loop_step.SINGULAR_MEASUREMENT:
        return Advance(
            state._replace(min_speed=min_speed),
            f"singular measurement at t = {state.t:.3f} s: the robot or its estimate at a "
            "marker it ranges or takes the bearing of",
        )
    if code == loop_step.NOT_POSITIVE_DEFINITE:
        return Advance(
            state._replace(min_speed=min_speed),
            f"innovation covariance not positive definite at t = {state.t:.3f} s",
        )
    moved = state._replace(
        t=state.t + h,
        s=after.s,
        k=state.k + 1,
        q=after.q_true,
        belief=Belief(after.mean, after.P),
        P_cons=after.P_cons,
        P_act=after.P_act,
        energy_spent=state.energy_spent + d_energy,
        u=u,
        z=z,
        min_speed=min_speed,
    )
    if code == loop_step.NOT_FINITE:
        return Advance(moved, f"non-finite state or covariance at t = {moved.t:.3f} s")
    budget = problem.energy_budget
    final = budget - moved.energy_spent <= FINAL_PLAN_FRACTION * budget
    replan = loop.config.planner.replan
    if replan and moved.s < 1.0 and moved.k % loop.steps_per_update == 0 and not final:
        return _replan(loop, moved, log)
    q_gamma, _ = kernels.coherency(moved.ctrl, problem.knots, problem.degree, moved.s)
    coherency = q_gamma - moved.belief.mean[:3]
    coherency[2] = float(wrap(coherency[2]))
    return Advance(moved._replace(coherency=coherency))


def _replan(loop: Loop, state: LoopState, log: RunLog) -> Advance:
    """One update of the task law at ``state`` (recorded in ``log``)."""
    problem = loop.problem
    tic = time.perf_counter()
    info = ekf.information(state.belief.cov)
    try:
        step = law_step(problem, loop.planner, state.ctrl, state.s, state.belief.mean, info,
                        state.energy_spent)
    except np.linalg.LinAlgError:  # the predicted information is not finite
        placed = problem.at(state.belief.mean)
        near = _marker_in_reach(placed, state)
        if near is None or problem.state is None or problem.state.slots[near.row] < 0:
            log.updates += 1
            return Advance(state, f"the planner's predicted information is not finite at "
                                  f"t = {state.t:.3f} s ({_singularity(placed, state)})")
        # an estimated marker's estimate moved onto the plan (no planner could foresee it):
        # no information task this update; the keep-out barrier moves the path off it
        step = law_step(problem, loop.planner, state.ctrl, state.s, state.belief.mean, info,
                        state.energy_spent, measure=False)
        log.ascent_suspended += 1
    log.planner_seconds += time.perf_counter() - tic
    log.updates += 1
    if not loop_step.finite(step.ctrl):
        return Advance(state, "non-finite control points")
    objective = step.objective
    log.plan_row(
        state.t, state.ctrl,
        math.nan if objective is None else objective.value,
        problem.energy_budget - state.energy_spent,
        None if objective is None else objective.matrix,
    )  # fmt: skip
    move = float(np.max(np.hypot(*(step.ctrl - state.ctrl).T)))
    return Advance(state._replace(ctrl=step.ctrl, coherency=step.coherency_error,
                                  last_move=move, last_regularity=step.regularity))


#: Points of the remaining path [s_t, 1] where :func:`_singularity` looks for the cause.
DIAGNOSIS_SAMPLES = 400
#: [m] A planner update that moved a control point farther than this jumped (ordinary updates
#: move them by at most a few centimetres).
JUMP = 1.0


class MarkerInReach(NamedTuple):
    """A marker whose measurement is singular at its position, within reach of the plan."""

    gap: float  # [m] the plan's closest approach
    row: int  # its (first) measurement row
    marker: int  # its number, 1-based
    s: float  # where on the plan


def _marker_in_reach(problem: PlanningProblem, state: LoopState) -> MarkerInReach | None:
    """The singular marker closest to the remaining plan when it is within ``keep_out`` (or
    delta_min) of it, else None."""
    markers = problem.markers
    singular = sensors.singular_mask(problem.information.models)
    if not singular.any():
        return None
    s = np.linspace(state.s, 1.0, DIAGNOSIS_SAMPLES)
    points = bspline.evaluate(state.ctrl, problem.knots, problem.degree, s)
    gaps = np.hypot(points[:, None, 0] - markers[None, singular, 0],
                    points[:, None, 1] - markers[None, singular, 1])
    i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    if not gaps[i, j] < max(problem.keep_out, problem.law.delta_min):
        return None
    row = int(np.flatnonzero(singular)[j])
    # the rows of one marker are consecutive and no two markers coincide
    owner = np.cumsum(np.r_[True, np.any(np.diff(markers, axis=0) != 0.0, axis=1)])
    return MarkerInReach(float(gaps[i, j]), row, int(owner[row]), float(s[i]))


def _singularity(problem: PlanningProblem, state: LoopState) -> str:
    """The likely cause of a non-finite prediction along the remaining plan, in words: a
    marker whose model is singular there within ``keep_out`` of the path, else the path's
    speed |gamma'(s)| falling below delta_min (eqs. 15-16: the flat outputs' heading and the
    wheel speeds are undefined where gamma' = 0), else a jump of the last update (an explicit
    step of the regularity task, -K_2 U, overshoots when U is large), else unknown."""
    near = _marker_in_reach(problem, state)
    if near is not None:
        return (f"the plan passes {near.gap:.3f} m from marker {near.marker}, whose "
                f"measurement is singular there, near s = {near.s:.3f}")
    s = np.linspace(state.s, 1.0, DIAGNOSIS_SAMPLES)
    speed = np.hypot(*bspline.evaluate(state.ctrl, problem.knots, problem.degree, s, 1).T)
    slowest = int(np.argmin(speed))
    if speed[slowest] < problem.law.delta_min:
        return (f"the plan's speed |gamma'(s)| falls to {speed[slowest]:.3g} near "
                f"s = {s[slowest]:.3f}, "
                f"below delta_min = {problem.law.delta_min:g}, where the heading is undefined")
    if state.last_move > JUMP:
        return (f"the last planner update moved a control point by {state.last_move:.3g} m; "
                f"the regularity potential was U = {state.last_regularity:.3g} (eqs. 15-16): "
                "the path's speed neared delta_min and one explicit step of -K_2 U overshot")
    return "no marker within reach and |gamma'(s)| >= delta_min along the remaining plan"


def _record(log: RunLog, state: LoopState) -> None:
    log.step_row(state)


def run(config: RunConfig, planner: str, seed: int) -> RunResult:
    """Simulate one (planner, seed) run of the scenario described by ``config``.

    Numerical trouble ends the run with status ``diverged`` and a reason, the time cap with
    ``timeout``; other exceptions propagate (module docstring).
    """
    wall0 = time.perf_counter()
    loop = Loop.of(config, planner, true_landmarks(config, seed))
    problem = loop.problem
    rng_path, rng_act, rng_meas = streams(config.seed, seed)
    log = RunLog(problem.markers.shape[0], problem.n_ctrl, config.sensing.landmarks,
                 loop.landmarks)
    straight, ctrl_random, initial_ctrl = _initial_guesses(loop, rng_path)
    state = _initial_state(config, initial_ctrl, problem.markers.shape[0], loop.landmarks)
    status, reason = "ok", ""
    preplanned_ctrl = initial_ctrl.copy()  # replaced when pre-planning completes
    method, note, preplan_value, optimum = "", "", math.nan, None
    try:
        state0 = state
        (state, reason), pre = _preplan(loop, state, log, straight)
        method, note = pre.method, pre.note
        if reason:
            status = "diverged"
        else:
            preplanned_ctrl = state.ctrl.copy()
            preplan_value, optimum = _optimum(
                loop, config, seed, straight, ctrl_random, state0, preplanned_ctrl
            )
            _record(log, state)
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        status, reason = "diverged", _numerical_reason(exc, state.t)
    if status == "ok":
        state, status, reason = _drive(loop, state, log, rng_act, rng_meas)

    timeseries = log.timeseries()
    replanning = timeseries["energy"] < (1.0 - FINAL_PLAN_FRACTION) * problem.energy_budget
    end = RunEnd(planner, seed, status, reason, state.t, state.energy_spent, state.q,
                 state.belief, state.P_cons, state.P_act,
                 state.min_speed / config.planner.delta_min, loop.landmarks)
    pre_end = PreplanEnd(method, note, preplan_value,
                         optimum.value if optimum else math.nan,
                         optimum.distinct if optimum else math.nan)
    # the coherency task runs from the first second (after the initial correction) until the
    # plan is final; while the path is frozen nothing re-anchors it: not scored
    scored = (timeseries["t"] > COHERENCY_SCORED_AFTER) & replanning
    summary = summary_row(end, pre_end, timeseries, scored, log, time.perf_counter() - wall0)
    return RunResult(
        summary=summary,
        timeseries=timeseries,
        plan=log.plan(),
        markers=np.asarray(config.sensing.markers, dtype=np.float64).reshape(-1, 2),
        knots=problem.knots.copy(),
        degree=problem.degree,
        initial_ctrl=initial_ctrl,
        preplanned_ctrl=preplanned_ctrl,
        final_ctrl=state.ctrl.copy(),
        energy_budget=problem.energy_budget,
        optimum=optimum.table if optimum else None,
        optimum_ctrl=optimum.ctrl.copy() if optimum else None,
    )


def _initial_guesses(
    loop: Loop, rng_path: np.random.Generator
) -> tuple[FloatArray, FloatArray | None, FloatArray]:
    """The straight guess, the seed's random path (``None`` when the budget cannot pay for it
    and the planner does not use it) and the planner's initial guess, each (N, 2).

    Every planner draws the seed's random path, so the streams stay aligned across planners;
    a random path the budget cannot pay for ends only the runs that use it
    (:class:`~sensectl.initial_paths.InfeasibleBudget` propagates there)."""
    config, problem = loop.config, loop.problem
    q_hat0 = np.asarray(config.initial.estimate, dtype=float)
    uses_random = loop.planner.initial_path(config.path) == "random"
    ctrl_random: FloatArray | None
    try:
        ctrl_random = random_path(
            q_hat0, config.path, problem.knots, problem.T_inv, problem.M, rng_path
        )
    except InfeasibleBudget:
        if uses_random:
            raise
        ctrl_random = None
    straight = straight_path(q_hat0, config.path, problem.knots, problem.T_inv, problem.M)
    if uses_random:
        assert ctrl_random is not None
        return straight, ctrl_random, ctrl_random
    return straight, ctrl_random, straight


def _initial_state(config: RunConfig, ctrl: FloatArray, n_markers: int,
                   landmarks: FloatArray) -> LoopState:
    """The loop at t0: the true pose, the belief (q_hat0, P0) in all three covariances, the
    initial guess ``ctrl`` (N, 2, copied). With k estimated markers (``landmarks`` (k, 2), their
    truth) the belief is over n = 3 + 2k states: each landmark at its nominal position with its
    prior variance on each coordinate, P0 = blockdiag(diag(covariance), prior_j I_2)."""
    sensing = config.sensing
    nominal = _nominal_landmarks(config)
    q_hat0 = np.concatenate([np.asarray(config.initial.estimate, dtype=float), nominal.ravel()])
    priors = [sensing.prior[i] for i in sensing.landmarks for _ in range(2)]
    assert len(priors) == 2 * landmarks.shape[0]  # the truth has one row per landmark
    P0 = np.diag(np.asarray([*config.initial.covariance, *priors], dtype=float))
    return LoopState(
        t=0.0, s=0.0, k=0, q=np.asarray(config.initial.state, dtype=float),
        belief=Belief(q_hat0.copy(), P0.copy()), P_cons=P0.copy(), P_act=P0.copy(),
        ctrl=ctrl.copy(), energy_spent=0.0, u=np.zeros(2),
        z=np.full(n_markers, math.nan), coherency=np.zeros(3), min_speed=math.inf,
    )  # fmt: skip


def _drive(
    loop: Loop, state: LoopState, log: RunLog, rng_act: np.random.Generator,
    rng_meas: np.random.Generator,
) -> tuple[LoopState, str, str]:
    """The robot on its way, from the pre-planned ``state`` to s = 1: one :func:`advance` per
    step, each row recorded in ``log``. Returns the last state, the status (``ok``,
    ``timeout``, ``diverged``) and the reason ("" when ok)."""
    time_cap = loop.config.simulation.time_cap
    n_markers = loop.problem.markers.shape[0]
    try:
        while state.s < 1.0:
            if state.t >= time_cap - 1e-12:
                return state, "timeout", f"time cap {time_cap:g} s reached at s = {state.s:.4f}"
            state, reason = advance(
                loop, state, rng_act.standard_normal((2,)),
                rng_meas.standard_normal((n_markers,)), log,
            )  # fmt: skip
            if reason:
                return state, "diverged", reason
            _record(log, state)
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        return state, "diverged", _numerical_reason(exc, state.t)
    return state, "ok", ""


def _numerical_reason(exc: Exception, t: float) -> str:
    """Why a run diverged on a linear-algebra or floating-point error at time ``t``."""
    return (
        f"{type(exc).__name__} at t = {t:.3f} s ({exc}): a matrix of the run is not finite or "
        "singular (e.g. the planner's predicted information: eq. (7)'s fixed-step RK4 is "
        "unstable for a large heading noise, raise planner.horizon_steps)"
    )


def _preplan(
    loop: Loop, state: LoopState, log: RunLog, straight: FloatArray
) -> tuple[Advance, Preplan]:
    """Pre-planning before the robot moves (the belief, s and the energy spent do not change
    meanwhile), every iterate recorded in ``log``; ``straight`` is the straight guess."""
    problem = loop.problem
    tic = time.perf_counter()
    info = ekf.information(state.belief.cov)
    if not loop.config.planner.replan and not loop.planner.has_measure:
        # without re-planning, a planner without a measure follows its guess as drawn
        return Advance(state), Preplan(0, False, state.ctrl[None], np.empty(0),
                                       np.empty((0, *info.shape)), np.zeros(3), method="none")
    pre = preplan(problem, loop.planner, state.ctrl, state.belief.mean[:3], info, straight)
    log.planner_seconds += time.perf_counter() - tic
    log.updates += pre.done + int(pre.diverged)
    energy_left = problem.energy_budget - state.energy_spent
    for k in range(pre.done):
        log.plan_row(state.t, pre.ctrls[k], pre.values[k], energy_left, pre.matrices[k])
    if pre.diverged:
        return Advance(state, "non-finite control points"), pre
    if not pre.done:
        return Advance(state), pre
    return Advance(state._replace(ctrl=pre.result, coherency=pre.coherency_error)), pre


def _optimum(
    loop: Loop, config: RunConfig, seed: int, straight: FloatArray,
    ctrl_random: FloatArray | None, state0: LoopState, preplanned: FloatArray,
) -> tuple[float, Optimum | None]:
    """J at t0 of the path the robot starts on, and the offline optimum when it is asked for
    (both for planners with an information measure only)."""
    problem, planner = loop.problem, loop.planner
    if not planner.has_measure:
        return math.nan, None
    info = ekf.information(state0.belief.cov)
    objective = planner.objective(problem, preplanned, 0.0, info)
    assert objective is not None  # a planner with a measure has an objective
    count = config.planner.optimum_starts
    if count <= 0:
        return objective.value, None
    rng = stream(config.seed, seed, PURPOSE_OPTIMUM)
    paths = starts(config, problem, straight, ctrl_random, rng, count)
    optimum = offline_optimum(
        problem, planner, state0.belief.mean[:3], info, paths, preplanned, objective.value
    )
    return objective.value, optimum

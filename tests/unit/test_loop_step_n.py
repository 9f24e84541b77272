"""The compiled closed-loop step over the augmented state (``loop_step_n.step_n``).

With no estimated landmark it is ``loop_step.step``; with some it equals the readable
composition of :mod:`sensectl.core.augmented_ekf` (predict, update), ``unicycle`` (the true
arc) and ``markers`` (the true measurement), written once here as :func:`reference_step_n`, over
random states, paths, models (a compound range-bearing sensor among them) and noise draws. Then
what the augmented state promises: the true landmarks stay, the estimated ones move only in the
update, angle rows wrap, and a range at its landmark's estimate is singular.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.core import augmented_ekf as aug
from sensectl.core import bspline, ekf, loop_step, loop_step_n, sensors, unicycle
from sensectl.core import markers as mk
from sensectl.core.angles import wrap
from sensectl.core.ekf import Belief
from sensectl.planners import PlanningProblem

ATOL_SAME = 1e-12  # k = 0: the same arithmetic as loop_step.step
RTOL_SAME = 1e-12
ATOL = 1e-10  # against the numpy composition: the same algebra in another order
RTOL = 1e-10
PRIOR = 0.05  # [m^2] on each landmark coordinate
NO_INFORMATION = 1e30  # an R so large that the update changes nothing

Array = np.ndarray[Any, np.dtype[np.float64]]

CONFIG = RunConfig()
PROBLEM = PlanningProblem.from_config(CONFIG)
#: The default problem's step, as ``simulate.Loop.of(RunConfig(), "cre").step_spec`` builds it
#: (built here so that this test does not depend on the loop around the step).
SPEC = loop_step.StepSpec(
    knots=PROBLEM.knots, degree=PROBLEM.degree, speed=PROBLEM.speed, dt=CONFIG.simulation.dt,
    T=PROBLEM.T, T_inv=PROBLEM.T_inv, M=PROBLEM.M, markers=PROBLEM.markers,
    models=PROBLEM.information.models, R=PROBLEM.R, R_chol=np.linalg.cholesky(PROBLEM.R),
    V=PROBLEM.V, V_chol=np.linalg.cholesky(PROBLEM.V), V_filter=PROBLEM.V,
    growth=PROBLEM.information.growth,
)
KNOTS, DEGREE = SPEC.knots, SPEC.degree
#: Table I's two markers (known) and two more, estimated (slots 0 and 1).
EXTRA = np.array([[-6.0, 2.0], [-3.0, -3.5]])


def random_spd(rng: np.random.Generator, n: int, scale: float) -> Array:
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + 0.1 * np.eye(n))


def random_ctrl(rng: np.random.Generator) -> Array:
    """A wiggly line of random heading and length through about the origin (N, 2)."""
    xi = bspline.greville(KNOTS, DEGREE)
    heading = rng.uniform(-np.pi, np.pi)
    length = rng.uniform(3.0, 12.0)
    line = np.stack([length * (xi - 0.5) * np.cos(heading),
                     length * (xi - 0.5) * np.sin(heading)], axis=1)
    return np.ascontiguousarray(line + rng.normal(0.0, 0.4, line.shape))


def random_case(
    rng: np.random.Generator, marker_sensors: list[str], estimated: list[bool],
    markers: Array | None = None,
) -> dict[str, Any]:
    """A step's inputs: markers measured by ``marker_sensors`` (one sensor each, compound ones
    expanded into rows), those flagged ``estimated`` in the state (their nominal position NaN:
    the step must not read it), the filter's landmark estimates off the truth by the prior."""
    n_markers = len(marker_sensors)
    if markers is None:
        markers = rng.uniform(-4.0, 4.0, (n_markers, 2))
    marker_slot = np.full(n_markers, -1, dtype=np.int64)
    marker_slot[np.array(estimated, dtype=bool)] = np.arange(sum(estimated))
    codes, owner = sensors.expand(marker_sensors)
    slots = np.ascontiguousarray(marker_slot[owner])
    landmarks = np.ascontiguousarray(markers[np.array(estimated, dtype=bool)].reshape(-1, 2))
    k = landmarks.shape[0]
    n = 3 + 2 * k
    rows = np.ascontiguousarray(markers[owner])
    rows[slots >= 0] = np.nan
    m = codes.shape[0]
    R = np.diag(rng.uniform(0.1, 2.0, m))
    V = np.diag(rng.uniform(0.1, 2.0, 2))
    ctrl = random_ctrl(rng)
    s = float(rng.choice([rng.uniform(0.0, 0.98), rng.uniform(0.998, 0.99999)]))
    g = bspline.evaluate(ctrl, KNOTS, DEGREE, np.array([s]), 0)[0]
    q_true = np.array([g[0], g[1], rng.uniform(-np.pi, np.pi)])
    mean = np.concatenate([q_true + rng.normal(0.0, 0.3, 3),
                           landmarks.ravel() + rng.normal(0.0, math.sqrt(PRIOR), 2 * k)])
    mean[2] = float(wrap(mean[2]))
    P = np.zeros((n, n))
    P[:3, :3] = random_spd(rng, 3, 0.1)
    P[3:, 3:] = PRIOR * np.eye(2 * k)
    P += random_spd(rng, n, 0.002)  # some correlation between every pair of entries
    spec = SPEC._replace(
        markers=rows, models=codes, R=R, R_chol=np.linalg.cholesky(R), V=V,
        V_chol=np.linalg.cholesky(V), V_filter=V if rng.random() < 0.5 else np.zeros((2, 2)),
        speed=float(rng.uniform(0.3, 2.0)), dt=float(rng.choice([0.005, 0.01, 0.02])),
        growth=np.tile([1.0, 0.0], (m, 1)),
    )
    return {
        "ctrl": ctrl, "spec": spec, "slots": slots, "landmarks": landmarks,
        "state": loop_step.StepState(s, q_true, mean, P, random_spd(rng, n, 0.1),
                                     random_spd(rng, n, 0.1)),
        "xi_w": rng.standard_normal(2), "xi_z": rng.standard_normal(m),
    }


def run(case: dict[str, Any]) -> loop_step.StepResult:
    return loop_step_n.step_n(case["ctrl"], case["spec"], case["state"], case["slots"],
                              case["landmarks"], case["xi_w"], case["xi_z"])


def true_markers(case: dict[str, Any]) -> Array:
    """The rows' true markers (m, 2): the nominal ones and the true landmarks."""
    placed = case["spec"].markers.copy()
    for row, slot in enumerate(case["slots"]):
        if slot >= 0:
            placed[row] = case["landmarks"][slot]
    return np.asarray(placed)


def reference_step_n(case: dict[str, Any]) -> dict[str, Any]:
    """One step from the numpy pieces: the timing of ``test_loop_step.reference_step``, the
    truth on ``unicycle``'s arc measured by ``markers`` at the true landmarks, and
    ``augmented_ekf`` predict / update (the consistent and actual covariances on its F and H)."""
    spec, st, slots = case["spec"], case["state"], tuple(int(j) for j in case["slots"])
    ctrl, T, models = case["ctrl"], spec.T, spec.models

    def point(x: float) -> Array:
        span, ders = bspline.basis_derivatives(KNOTS, DEGREE, x, 2)
        return np.asarray(ders @ ctrl[span - DEGREE : span + 1])

    pt = point(st.s)
    u = unicycle.flat_inputs(pt[1], pt[2], spec.speed, T)
    speed_s = float(np.hypot(*pt[1]))
    s_mid = min(1.0, st.s + 0.5 * spec.dt * spec.speed / speed_s)
    speed_mid = float(np.hypot(*point(s_mid)[1]))
    ds = spec.dt * spec.speed / speed_mid
    h = spec.dt
    if st.s + ds >= 1.0:
        h = (1.0 - st.s) * speed_mid / spec.speed
        ds = 1.0 - st.s
    w = np.linalg.cholesky(spec.V) @ case["xi_w"] / math.sqrt(h)
    nu = np.linalg.cholesky(spec.R) @ case["xi_z"] / math.sqrt(h)
    R_step = spec.R / h
    q_next, _ = unicycle.step(st.q_true, u + w, h, T)
    q_next[2] = float(wrap(q_next[2]))
    n = st.mean.shape[0]
    Q_true = np.zeros((n, n))
    Q_true[:3, :3] = ekf.process_noise(st.mean[:3], T, spec.V, h)
    belief, F, _ = aug.predict(Belief(st.mean, st.P), u, h, T, spec.V_filter)
    P_cons = ekf.covariance_predict(st.P_cons, F, Q_true)
    P_act = ekf.covariance_predict(st.P_act, F, Q_true)
    z = mk.measure(q_next, true_markers(case), models) + nu
    z = np.array([float(wrap(v)) if sensors.ANGLES[c] else v
                  for v, c in zip(z, models, strict=True)])
    mean_pred = belief.mean
    placed = aug.state_markers(mean_pred, spec.markers, slots)
    innovation = mk.innovation(z, mean_pred[:3], placed, models)
    belief, H, K = aug.update(belief, z, spec.markers, R_step, slots, models)
    P_cons = ekf.joseph_update(P_cons, H, R_step, ekf.kalman_gain(P_cons, H, R_step))
    P_act = ekf.joseph_update(P_act, H, R_step, K)
    return {
        "s": min(1.0, st.s + ds), "h": h, "speed_s": speed_s,
        "energy": float(np.sqrt(u @ spec.M @ u)) * h, "u": u, "z": z, "q": q_next,
        "mean": belief.mean, "P": belief.cov, "P_cons": P_cons, "P_act": P_act,
        "mean_pred": mean_pred, "nu": nu, "H": H, "innovation": innovation,
    }


def outputs(result: loop_step.StepResult) -> dict[str, Any]:
    after = result.state
    return {"s": after.s, "h": result.h, "speed_s": result.speed_s, "energy": result.energy,
            "u": result.u, "z": result.z, "q": after.q_true, "mean": after.mean, "P": after.P,
            "P_cons": after.P_cons, "P_act": after.P_act}


ROW_MODELS = list(sensors.NAMES)
SENSORS = list(sensors.SENSOR_NAMES)


@pytest.mark.parametrize("seed", range(4))
def test_without_landmarks_it_is_loop_step(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    for _ in range(15):
        n_markers = int(rng.integers(1, 5))
        case = random_case(rng, list(rng.choice(ROW_MODELS, n_markers)), [False] * n_markers)
        assert case["state"].mean.shape == (3,) and case["landmarks"].shape == (0, 2)
        got = run(case)
        want = loop_step.step(case["ctrl"], case["spec"], case["state"], case["xi_w"],
                              case["xi_z"])
        assert got.status == want.status == loop_step.OK
        for name, value in outputs(want).items():
            np.testing.assert_allclose(outputs(got)[name], value, rtol=RTOL_SAME,
                                       atol=ATOL_SAME, err_msg=name)


def test_without_landmarks_on_the_default_problem() -> None:
    """The loop's own step_spec and problem (Table I), along the straight path of its start."""
    rng = np.random.default_rng(5)
    ctrl = np.array([[-10.0, 0.0], [-6.0, 0.3], [-2.0, -0.2], [2.0, 0.25], [6.0, -0.3],
                     [10.0, 0.0]])
    for _ in range(10):
        s = float(rng.uniform(0.0, 0.99))
        g = bspline.evaluate(ctrl, KNOTS, DEGREE, np.array([s]), 0)[0]
        q = np.array([g[0], g[1], rng.normal(0.0, 0.1)])
        state = loop_step.StepState(s, q, q + rng.normal(0.0, 0.1, 3), random_spd(rng, 3, 0.05),
                                    random_spd(rng, 3, 0.05), random_spd(rng, 3, 0.05))
        xi_w, xi_z = rng.standard_normal(2), rng.standard_normal(2)
        got = loop_step_n.step_n(ctrl, SPEC, state, np.full(2, -1, dtype=np.int64),
                                 np.zeros((0, 2)), xi_w, xi_z)
        want = loop_step.step(ctrl, SPEC, state, xi_w, xi_z)
        assert got.status == want.status == loop_step.OK
        for name, value in outputs(want).items():
            np.testing.assert_allclose(outputs(got)[name], value, rtol=RTOL_SAME,
                                       atol=ATOL_SAME, err_msg=name)


def check_against_reference(case: dict[str, Any]) -> None:
    result = run(case)
    ref = reference_step_n(case)
    assert result.status == loop_step.OK
    for name, value in outputs(result).items():
        np.testing.assert_allclose(value, ref[name], rtol=RTOL, atol=ATOL, err_msg=name)
    after = result.state
    assert -np.pi < after.q_true[2] <= np.pi and -np.pi < after.mean[2] <= np.pi
    for P in (after.P, after.P_cons, after.P_act):
        np.testing.assert_array_equal(P, P.T)
    # the measurement of the step at the reference's truth and prediction: z, the innovation
    # and H, its landmark columns minus its position columns
    ok, z, innovation, H = loop_step_n.measure_n(
        case["spec"].models, *loop_step_n.row_markers(case["spec"].markers, case["slots"],
                                                      case["landmarks"], ref["mean_pred"]),
        case["slots"], ref["q"], ref["mean_pred"], ref["nu"])
    assert ok
    np.testing.assert_allclose(z, ref["z"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(innovation, ref["innovation"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(H, ref["H"], rtol=RTOL, atol=ATOL)
    for row, slot in enumerate(case["slots"]):
        cols = slice(3 + 2 * slot, 5 + 2 * slot)
        if slot >= 0:
            np.testing.assert_array_equal(H[row, cols], -H[row, :2])
            assert np.count_nonzero(H[row, 3:]) == np.count_nonzero(H[row, :2])
        else:
            assert not H[row, 3:].any()


def test_default_problem_with_two_estimated_landmarks() -> None:
    """Table I's two markers known and two more estimated (n = 7), squared ranges."""
    rng = np.random.default_rng(11)
    markers = np.vstack([PROBLEM.markers, EXTRA])
    for _ in range(20):
        case = random_case(rng, ["squared_range"] * 4, [False, False, True, True], markers)
        assert case["state"].mean.shape == (7,)
        check_against_reference(case)


@pytest.mark.parametrize("seed", range(3))
def test_random_models_and_landmarks_equal_the_reference(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    for _ in range(20):
        n_markers = int(rng.integers(1, 6))
        estimated = list(rng.random(n_markers) < 0.6)
        check_against_reference(random_case(rng, list(rng.choice(SENSORS, n_markers)),
                                            estimated))


def test_range_bearing_landmarks_equal_the_reference() -> None:
    """Compound sensors: each estimated marker gives two rows sharing its slot (n = 7)."""
    rng = np.random.default_rng(12)
    marker_sensors = ["range_bearing", "squared_range", "range_bearing",
                      "range_relative_bearing"]
    for _ in range(20):
        case = random_case(rng, marker_sensors, [True, False, False, True])
        np.testing.assert_array_equal(case["slots"], [0, 0, -1, -1, -1, 1, 1])
        check_against_reference(case)


def test_the_true_landmarks_stay() -> None:
    """Over a run of steps the landmarks (input) are untouched and every landmark row measures
    the true pose against them."""
    rng = np.random.default_rng(13)
    case = random_case(rng, ["range_bearing", "range", "squared_range"], [True, False, True])
    case["state"] = case["state"]._replace(s=0.1)
    landmarks = case["landmarks"].copy()
    for _ in range(30):
        case["xi_w"], case["xi_z"] = rng.standard_normal(2), rng.standard_normal(4)
        result = run(case)
        assert result.status == loop_step.OK
        ref = reference_step_n(case)
        h_true = mk.measure(result.state.q_true, true_markers(case), case["spec"].models)
        want = [float(wrap(v)) if sensors.ANGLES[c] else v for v, c in
                zip(h_true + ref["nu"], case["spec"].models, strict=True)]
        np.testing.assert_allclose(result.z, want, rtol=RTOL, atol=ATOL)
        case["state"] = result.state
    np.testing.assert_array_equal(case["landmarks"], landmarks)


def test_landmark_estimates_move_only_in_the_update() -> None:
    """Without information (R huge, no measurement noise) the pose moves on the arc and the
    landmark entries of the mean and their covariance stay; with it they move (the update)."""
    rng = np.random.default_rng(14)
    case = random_case(rng, ["range", "bearing", "squared_range"], [True, True, False])
    start = case["state"]
    with_information = run(case).state
    m = case["spec"].models.shape[0]
    R = NO_INFORMATION * np.eye(m)
    case["spec"] = case["spec"]._replace(R=R, R_chol=np.linalg.cholesky(R))
    case["xi_z"] = np.zeros(m)
    result = run(case)
    assert result.status == loop_step.OK
    after = result.state
    np.testing.assert_allclose(after.mean[3:], start.mean[3:], rtol=0.0, atol=ATOL)
    np.testing.assert_allclose(after.P[3:, 3:], start.P[3:, 3:], rtol=0.0, atol=ATOL)
    pose, _ = unicycle.step(start.mean[:3], result.u, result.h, case["spec"].T)
    pose[2] = float(wrap(pose[2]))
    np.testing.assert_allclose(after.mean[:3], pose, rtol=0.0, atol=ATOL)
    assert np.abs(with_information.mean[3:] - start.mean[3:]).max() > 1e-6


def test_an_angle_row_wraps() -> None:
    """A bearing to an estimated landmark just behind the robot, its true bearing above the cut
    at pi and its estimate's below: z is wrapped into (-pi, pi] and so is the innovation (a
    small update, the reference's)."""
    rng = np.random.default_rng(15)
    case = random_case(rng, ["bearing", "squared_range"], [True, False])
    st = case["state"]._replace(s=0.3)  # a full step: h = dt
    dt = case["spec"].dt * case["spec"].speed  # a bound on how far the robot moves
    landmark = st.q_true[:2] + np.array([-5.0, 50.0 * dt])  # bearing about pi - 10 dt
    mean = st.mean.copy()
    mean[3:5] = mean[:2] + np.array([-5.0, -50.0 * dt])
    case["landmarks"] = landmark[None, :].copy()
    case["state"] = st._replace(mean=mean)
    R = np.diag([1e-3, 0.9])
    case["spec"] = case["spec"]._replace(R=R, R_chol=np.linalg.cholesky(R))
    root_h = math.sqrt(case["spec"].dt)
    case["xi_z"] = np.array([0.5 / math.sqrt(1e-3) * root_h, 0.0])  # z_0 = h_0 + 0.5
    result = run(case)
    assert result.status == loop_step.OK
    ref = reference_step_n(case)
    h_true = mk.measure(result.state.q_true, true_markers(case), case["spec"].models)[0]
    assert h_true > np.pi - 0.5  # the noise takes z across the cut
    assert -np.pi < result.z[0] < 0.0
    assert result.z[0] == pytest.approx(float(wrap(h_true + 0.5)), abs=ATOL)
    assert abs(ref["innovation"][0]) < 1.0  # wrapped: not about 2 pi
    _, _, innovation, _ = loop_step_n.measure_n(
        case["spec"].models, *loop_step_n.row_markers(case["spec"].markers, case["slots"],
                                                      case["landmarks"], ref["mean_pred"]),
        case["slots"], ref["q"], ref["mean_pred"], ref["nu"])
    assert innovation[0] == pytest.approx(ref["innovation"][0], abs=ATOL)
    np.testing.assert_allclose(result.state.mean, ref["mean"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(result.state.P, ref["P"], rtol=RTOL, atol=ATOL)


def test_a_range_at_its_landmark_estimate_is_singular() -> None:
    rng = np.random.default_rng(16)
    case = random_case(rng, ["squared_range", "range"], [False, True])
    first = run(case)
    assert first.status == loop_step.OK
    st = case["state"]
    pose, _ = unicycle.step(st.mean[:3], first.u, first.h, case["spec"].T)
    mean = st.mean.copy()
    mean[3:5] = pose[:2]  # the predicted robot stands at the landmark's estimate
    case["state"] = st._replace(mean=mean)
    result = run(case)
    assert result.status == loop_step.SINGULAR_MEASUREMENT
    assert result.state.s == st.s
    np.testing.assert_array_equal(result.state.mean, mean)
    np.testing.assert_array_equal(result.state.P, st.P)
    assert np.isnan(result.z[1])
    # and the truth at the true landmark
    case["state"] = st
    case["landmarks"] = first.state.q_true[None, :2].copy()
    assert run(case).status == loop_step.SINGULAR_MEASUREMENT


def test_inconsistent_slots_raise() -> None:
    case = random_case(np.random.default_rng(17), ["range", "range"], [False, True])
    case["slots"] = np.array([-1, 1], dtype=np.int64)  # no landmark 1
    with pytest.raises(ValueError, match="slot"):
        run(case)
    case["slots"] = np.array([-1], dtype=np.int64)
    with pytest.raises(ValueError, match="one entry per"):
        run(case)


def test_step_n_does_not_modify_its_inputs() -> None:
    case = random_case(np.random.default_rng(18), ["range_bearing", "bearing"], [True, True])
    arrays = [case["ctrl"], case["slots"], case["landmarks"], case["xi_w"], case["xi_z"],
              *case["state"][1:], *[v for v in case["spec"] if isinstance(v, np.ndarray)]]
    before = [a.copy() for a in arrays]
    run(case)
    for a, b in zip(arrays, before, strict=True):
        np.testing.assert_array_equal(a, b)

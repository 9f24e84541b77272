"""The compiled closed-loop step equals the readable composition of the core's pure functions.

``loop_step.step`` replaces, in ``simulate.run``, a sequence of calls to ``bspline``,
``unicycle``, ``markers`` and ``ekf``; :func:`reference_step` is that sequence, written once
here, and every output of the kernel is compared with it over many random states, paths, marker
sets and noise draws, including the shortened last step and the failure statuses.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from sensectl.core import bspline, ekf, loop_step, sensors, unicycle
from sensectl.core import markers as mk
from sensectl.core.angles import wrap
from sensectl.core.ekf import Belief

RTOL = 1e-10  # the same arithmetic in a different order
ATOL = 1e-12

T = unicycle.wheel_matrix(0.1, 0.5)
T_INV = np.linalg.inv(T)
M = 0.01 * np.eye(2)
N_CTRL, DEGREE = 6, 3
KNOTS = bspline.clamped_uniform_knots(N_CTRL, DEGREE)


def reference_step(
    ctrl: np.ndarray,
    s: float,
    speed: float,
    dt: float,
    markers: np.ndarray,
    models: np.ndarray,
    R: np.ndarray,
    V: np.ndarray,
    V_filter: np.ndarray,
    q_true: np.ndarray,
    belief: Belief,
    P_cons: np.ndarray,
    P_act: np.ndarray,
    xi_w: np.ndarray,
    xi_z: np.ndarray,
    growth: np.ndarray | None = None,
) -> dict[str, Any]:
    """One step from the core's numpy functions (the loop of ``simulate.run`` before it was
    compiled); with ``growth`` (m, 2) of (d0, k) per marker, R(q) = S(q) R S(q), S =
    diag((1 + d^2 / d0^2)^(k/2)): the truth draws R(q_true) / h, the filter uses R(q_hat) / h
    at its prediction."""

    def point(x: float) -> np.ndarray:
        span, ders = bspline.basis_derivatives(KNOTS, DEGREE, x, 2)
        return np.asarray(ders @ ctrl[span - DEGREE : span + 1])

    pt = point(s)
    speed_s = float(np.hypot(*pt[1]))
    u = unicycle.flat_inputs(pt[1], pt[2], speed, T)
    s_mid = min(1.0, s + 0.5 * dt * speed / speed_s)
    speed_mid = float(np.hypot(*point(s_mid)[1]))
    ds = dt * speed / speed_mid
    h = dt
    if s + ds >= 1.0:
        h = (1.0 - s) * speed_mid / speed
        ds = 1.0 - s
    w = np.linalg.cholesky(V) @ xi_w / math.sqrt(h)
    nu = np.linalg.cholesky(R) @ xi_z / math.sqrt(h)
    R_step = R / h
    q_next, _ = unicycle.step(q_true, u + w, h, T)
    q_next[2] = float(wrap(q_next[2]))
    Q_true = ekf.process_noise(belief.mean, T, V, h)
    belief, F, _ = ekf.predict(belief, u, h, T, V_filter)
    if growth is not None:
        def scale(q: np.ndarray) -> np.ndarray:
            d2 = np.sum((q[None, :2] - markers) ** 2, axis=1)
            return np.asarray((1.0 + d2 / growth[:, 0] ** 2) ** (0.5 * growth[:, 1]))

        nu = scale(q_next) * nu
        R_step = np.outer(scale(belief.mean), scale(belief.mean)) * R_step
    P_cons = ekf.covariance_predict(P_cons, F, Q_true)
    P_act = ekf.covariance_predict(P_act, F, Q_true)
    z = mk.measure(q_next, markers, models) + nu
    z = np.array([float(wrap(v)) if sensors.ANGLES[c] else v for v, c in zip(z, models,
                                                                              strict=True)])
    belief, H, K = ekf.update(belief, z, markers, R_step, models)
    P_cons = ekf.joseph_update(P_cons, H, R_step, ekf.kalman_gain(P_cons, H, R_step))
    P_act = ekf.joseph_update(P_act, H, R_step, K)
    return {
        "s": min(1.0, s + ds),
        "h": h,
        "speed_s": speed_s,
        "energy": float(np.sqrt(u @ M @ u)) * h,
        "u": u,
        "z": z,
        "q": q_next,
        "mean": belief.mean,
        "P": belief.cov,
        "P_cons": P_cons,
        "P_act": P_act,
    }


def random_spd(rng: np.random.Generator, scale: float) -> np.ndarray:
    A = rng.normal(size=(3, 3))
    return scale * (A @ A.T + 0.1 * np.eye(3))


def random_case(rng: np.random.Generator, n_markers: int) -> dict[str, Any]:
    xi = bspline.greville(KNOTS, DEGREE)
    heading = rng.uniform(-np.pi, np.pi)
    length = rng.uniform(3.0, 12.0)
    line = np.stack([length * xi * np.cos(heading), length * xi * np.sin(heading)], axis=1)
    ctrl = line + rng.normal(0.0, 0.4, line.shape)
    s = float(rng.choice([rng.uniform(0.0, 0.98), rng.uniform(0.998, 0.99999)]))
    g = bspline.evaluate(ctrl, KNOTS, DEGREE, np.array([s]), 0)[0]
    q_true = np.array([g[0], g[1], rng.uniform(-np.pi, np.pi)])
    mean = q_true + rng.normal(0.0, 0.3, 3)
    mean[2] = float(wrap(mean[2]))
    R = np.diag(rng.uniform(0.1, 2.0, n_markers))
    V = np.diag(rng.uniform(0.1, 2.0, 2))
    return {
        "ctrl": ctrl,
        "s": s,
        "speed": float(rng.uniform(0.3, 2.0)),
        "dt": float(rng.choice([0.005, 0.01, 0.02])),
        "markers": rng.uniform(-3.0, 3.0, (n_markers, 2)),
        "models": rng.integers(0, len(sensors.NAMES), n_markers),
        "R": R,
        "V": V,
        "V_filter": V if rng.random() < 0.5 else np.zeros((2, 2)),
        "q_true": q_true,
        "belief": Belief(mean, random_spd(rng, 0.1)),
        "P_cons": random_spd(rng, 0.1),
        "P_act": random_spd(rng, 0.1),
        "xi_w": rng.standard_normal(2),
        "xi_z": rng.standard_normal(n_markers),
        "growth": np.column_stack([rng.uniform(0.5, 3.0, n_markers),
                                   rng.choice([0.0, 0.5, 1.0, 2.0], n_markers)]),
    }


def compiled_step(case: dict[str, Any]) -> tuple[Any, ...]:
    """The compiled step of ``case``, flattened: status, s, h, |gamma'|, energy, u, z, q,
    mean, P, P_cons, P_act."""
    spec = loop_step.StepSpec(
        knots=KNOTS, degree=DEGREE, speed=case["speed"], dt=case["dt"], T=T, T_inv=T_INV, M=M,
        markers=case["markers"], models=case["models"], R=case["R"],
        R_chol=np.linalg.cholesky(case["R"]), V=case["V"], V_chol=np.linalg.cholesky(case["V"]),
        V_filter=case["V_filter"], growth=case["growth"],
    )
    start = loop_step.StepState(case["s"], case["q_true"], case["belief"].mean,
                                case["belief"].cov, case["P_cons"], case["P_act"])
    result = loop_step.step(case["ctrl"], spec, start, case["xi_w"], case["xi_z"])
    after = result.state
    return (result.status, after.s, result.h, result.speed_s, result.energy, result.u,
            result.z, *after[1:])


@pytest.mark.parametrize("n_markers", [1, 2, 3, 5])
def test_step_equals_reference_composition(n_markers: int) -> None:
    rng = np.random.default_rng(100 + n_markers)
    for _ in range(60):
        case = random_case(rng, n_markers)
        ref = reference_step(**case)
        status, s, h, speed_s, energy, u, z, q, mean, P, P_cons, P_act = compiled_step(case)
        assert status == loop_step.OK
        for name, value in (("s", s), ("h", h), ("speed_s", speed_s), ("energy", energy)):
            assert value == pytest.approx(ref[name], rel=RTOL, abs=ATOL), name
        for name, arr in (("u", u), ("z", z), ("q", q), ("mean", mean), ("P", P),
                          ("P_cons", P_cons), ("P_act", P_act)):  # fmt: skip
            np.testing.assert_allclose(arr, ref[name], rtol=RTOL, atol=ATOL, err_msg=name)
        assert -np.pi < q[2] <= np.pi and -np.pi < mean[2] <= np.pi
        np.testing.assert_array_equal(P, P.T)


def test_last_step_is_shortened_to_end_at_one() -> None:
    rng = np.random.default_rng(7)
    case = random_case(rng, 2)
    case["s"] = 1.0 - 1e-5
    _, s, h, *_ = compiled_step(case)
    assert s == 1.0
    assert 0.0 < h < case["dt"]
    assert h == pytest.approx(reference_step(**case)["h"], rel=RTOL)


def test_step_does_not_modify_its_inputs() -> None:
    case = random_case(np.random.default_rng(8), 2)
    before = {k: np.copy(v) for k, v in case.items() if isinstance(v, np.ndarray)}
    before_cov = case["belief"].cov.copy()
    compiled_step(case)
    for k, v in before.items():
        np.testing.assert_array_equal(case[k], v, err_msg=k)
    np.testing.assert_array_equal(case["belief"].cov, before_cov)


def test_singular_path_is_reported_not_raised() -> None:
    case = random_case(np.random.default_rng(9), 2)
    case["ctrl"] = np.zeros((N_CTRL, 2))  # |gamma'| = 0 everywhere
    status, s, *_ = compiled_step(case)
    assert status == loop_step.SINGULAR_PATH
    assert s == case["s"]


def test_indefinite_covariance_is_reported() -> None:
    case = random_case(np.random.default_rng(10), 2)
    case["belief"] = Belief(case["belief"].mean, -1e6 * np.eye(3))
    assert compiled_step(case)[0] == loop_step.NOT_POSITIVE_DEFINITE


def test_non_finite_result_is_reported() -> None:
    case = random_case(np.random.default_rng(11), 2)
    case["P_act"] = np.full((3, 3), np.nan)
    assert compiled_step(case)[0] == loop_step.NOT_FINITE


def test_finite() -> None:
    assert loop_step.finite(np.ones((3, 3)))
    assert not loop_step.finite(np.array([1.0, np.inf]))
    assert not loop_step.finite(np.array([[np.nan]]))

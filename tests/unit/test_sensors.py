"""Sensor models and information criteria: every model's compiled row against its numpy
reference and against central differences; the assembled information and its derivatives; the
information kernels of every planner with every model (and a mixed suite) against the numpy
references and central differences; the criteria of Kiefer's family, D-optimal included."""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.core import information, kernels, sensors
from sensectl.core.angles import wrap
from sensectl.initial_paths import straight_path
from sensectl.planners import PlanningProblem, ProblemData, from_params, make_planner, to_params

RTOL_REF = 1e-10  # compiled vs numpy reference: the same formulas, rounding apart
RTOL_FD = 1e-6  # central differences of smooth functions
FD_STEP = 1e-6
FD_STEP_ILL = 1e-4  # [m] for the planners' costs (see the test)
ATOL_ROW = 1e-12  # compiled row vs reference row, O(1) numbers
MODELS = sensors.NAMES
MARKERS = np.array([[0.0, 1.0], [0.0, -1.0], [-4.0, 2.5]])

Array = np.ndarray[Any, np.dtype[np.float64]]


@nb.njit(cache=True)
def _row(code: int, q: Array, marker: Array) -> tuple[Any, ...]:
    return sensors.measurement_row(code, q[0], q[1], q[2], marker[0], marker[1])


@nb.njit(cache=True)
def _information(
    q: Array, markers: Array, models: Any, R_inv: Array, variant: int = sensors.PAIRS
) -> tuple[bool, Array]:
    out = np.empty((4, 6))
    constant = np.zeros((markers.shape[0], 2))
    constant[:, 0] = 1.0  # (d0, k) = (1, 0): no growth
    ok = sensors.information(q[0], q[1], q[2], markers, models, R_inv, variant,
                             np.empty((markers.shape[0], 3)), np.empty((markers.shape[0], 3, 3)),
                             out, constant)
    return ok, out


def _poses() -> list[Array]:
    rng = np.random.default_rng(0)
    return [np.array([rng.uniform(-6, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)])
            for _ in range(6)]


def _unique(S: Array) -> Array:
    return np.array([S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]])


@pytest.mark.parametrize("model", MODELS)
def test_compiled_row_equals_the_reference_and_its_derivatives(model: str) -> None:
    code = MODELS.index(model)
    for q in _poses():
        for marker in MARKERS:
            ok, h, *rest = _row(code, q, marker)
            H, dH = np.array(rest[:3]), np.array(rest[3:]).reshape(3, 3)
            ref_h, ref_H, ref_dH = sensors.MODELS[code].reference(q, marker[None])
            assert ok
            assert float(wrap(h - ref_h[0])) == pytest.approx(0.0, abs=ATOL_ROW)
            np.testing.assert_allclose(H, ref_H[0], atol=ATOL_ROW)
            np.testing.assert_allclose(dH, ref_dH[0], atol=ATOL_ROW)
            for k in range(3):  # H = dh/dq and dH/dq by central differences
                e = np.zeros(3)
                e[k] = FD_STEP
                hi, lo = _row(code, q + e, marker), _row(code, q - e, marker)
                dh = float(wrap(hi[1] - lo[1])) / (2 * FD_STEP)
                assert dh == pytest.approx(H[k], rel=RTOL_FD, abs=RTOL_FD)
                dcol = (np.array(hi[2:5]) - np.array(lo[2:5])) / (2 * FD_STEP)
                np.testing.assert_allclose(dcol, dH[:, k], rtol=RTOL_FD, atol=RTOL_FD)


@pytest.mark.parametrize("model", MODELS)
def test_each_declared_flag_matches_what_the_model_computes(model: str) -> None:
    """A model module declares its flags (``ANGLE``, ``DEPENDS_ON_HEADING``,
    ``SINGULAR_AT_MARKER``); the kernels read them through the registry. Each must be true of
    the rows the module computes, and the compiled flags must be the declared ones."""
    code = MODELS.index(model)
    module = sensors.MODELS[code]
    assert module.NAME == model and sensors.NAMES[code] == model
    assert sensors.is_angle(code) == module.ANGLE == sensors.ANGLES[code]
    assert sensors.depends_on_heading(code) == module.DEPENDS_ON_HEADING == sensors.HEADING[code]
    assert sensors.singular_at_marker(code) == module.SINGULAR_AT_MARKER
    marker = MARKERS[0]
    # an angle jumps by 2 pi across its branch cut (the marker due west of the robot)
    east = marker + np.array([1.0, 0.0])
    above, below = (_row(code, np.array([*east[:1], east[1] + d, 0.0]), marker)[1]
                    for d in (1e-9, -1e-9))
    assert (abs(above - below) > math.pi) == module.ANGLE
    # the heading: H_theta is non-zero somewhere iff the model depends on it
    heading = [abs(_row(code, q, m)[4]) for q in _poses() for m in MARKERS]
    assert (max(heading) > 0.0) == module.DEPENDS_ON_HEADING
    # singular at the marker: undefined there, and H or dH/dq unbounded as the robot nears it
    at = np.array([marker[0], marker[1], 0.3])
    near = _row(code, at + np.array([1e-4, 0.0, 0.0]), marker)  # above any floor of the row
    assert (not _row(code, at, marker)[0]) == module.SINGULAR_AT_MARKER
    assert (max(abs(v) for v in near[2:]) > 1e3) == module.SINGULAR_AT_MARKER


def test_ranges_and_bearings_are_singular_at_the_marker() -> None:
    q = np.array([0.0, 1.0, 0.3])
    for model in ("range", "bearing", "relative_bearing"):
        assert not _row(MODELS.index(model), q, MARKERS[0])[0]
    assert _row(MODELS.index("squared_range"), q, MARKERS[0])[0]


@pytest.mark.parametrize("models", [(m, m, m) for m in MODELS] + [(0, 2, 3)],
                         ids=[*MODELS, "mixed"])
def test_information_and_its_derivatives(models: tuple[Any, ...]) -> None:
    codes = np.array([m if isinstance(m, int) else MODELS.index(m) for m in models])
    R_inv = np.linalg.inv(np.array([[0.9, 0.2, 0.1], [0.2, 0.7, 0.0], [0.1, 0.0, 1.1]]))
    for q in _poses():
        ok, out = _information(q, MARKERS, codes, R_inv)
        assert ok
        _, H, _ = sensors.reference_rows(q, MARKERS, codes)
        np.testing.assert_allclose(out[0], _unique(H.T @ R_inv @ H), rtol=RTOL_REF, atol=1e-12)
        for k in range(3):
            e = np.zeros(3)
            e[k] = FD_STEP
            fd = (_information(q + e, MARKERS, codes, R_inv)[1][0]
                  - _information(q - e, MARKERS, codes, R_inv)[1][0]) / (2 * FD_STEP)
            np.testing.assert_allclose(out[1 + k], fd, rtol=RTOL_FD, atol=RTOL_FD)
        # the shortcuts equal the pairwise sum on a diagonal R^-1
        D = np.diag(np.diag(R_inv))
        pairs = _information(q, MARKERS, codes, D, sensors.PAIRS)[1]
        for variant in (sensors.DIAGONAL, sensors.DIAGONAL_POSITION):
            if variant == sensors.DIAGONAL_POSITION and sensors.assembly(codes, D) != variant:
                continue  # the position block only holds without heading dependence
            np.testing.assert_allclose(_information(q, MARKERS, codes, D, variant)[1], pairs,
                                       rtol=RTOL_REF, atol=1e-14)


def test_relative_bearing_informs_the_heading_and_the_others_do_not() -> None:
    R_inv = np.eye(3)
    for model in MODELS:
        codes = np.full(3, MODELS.index(model))
        _, out = _information(np.array([-3.0, 0.5, 0.2]), MARKERS, codes, R_inv)
        heading = out[0, 5]  # I_22
        assert (heading > 0.0) == (model == "relative_bearing")


def _problem(model: str | None, mixed: bool = False) -> PlanningProblem:
    base = PlanningProblem.from_config(RunConfig())
    codes = (np.array([0, 2, 3]) if mixed
             else np.full(3, MODELS.index(model or "squared_range")))
    data = ProblemData(
        markers=MARKERS, models=codes,
        R=np.array([[0.9, 0.2, 0.1], [0.2, 0.7, 0.0], [0.1, 0.0, 1.1]]),
        V=np.array([[0.9, 0.3], [0.3, 0.5]]), T=base.T, M=base.M, speed=0.8,
        energy_budget=base.energy_budget,
    )
    return PlanningProblem.assemble(data, n_ctrl=base.n_ctrl, degree=base.degree, cfg=base.cfg)


def _path(problem: PlanningProblem) -> Array:
    config = RunConfig()
    line = straight_path(np.asarray(config.initial.estimate), config.path, problem.knots,
                         problem.T_inv, problem.M)
    return np.asarray(line + np.random.default_rng(7).normal(0.0, 0.4, line.shape))


PLANNER_CASES = [(p, m, False) for p in ("cre", "cg", "og") for m in MODELS] + [
    (p, "mixed", True) for p in ("cre", "cg", "og")]


@pytest.mark.parametrize(("planner", "model", "mixed"), PLANNER_CASES,
                         ids=[f"{p}-{m}" for p, m, _ in PLANNER_CASES])
def test_kernels_match_reference_and_central_differences(
    planner: str, model: str, mixed: bool
) -> None:
    problem = _problem(None if mixed else model, mixed)
    ctrl = _path(problem)
    info = np.eye(3) * 6.0 + 0.5
    s_t = 0.37
    obj = make_planner(planner).objective(problem, ctrl, s_t, info)
    codes = tuple(int(c) for c in problem.information.models)
    W = np.zeros((2, 2)) if planner == "cg" else problem.W
    ref_model = information.PathModel(problem.markers, problem.R_inv, W, problem.speed, codes)
    n_steps, mu = problem.cfg.horizon_steps, problem.cfg.schatten_mu
    if planner == "og":
        G, dG = information.observability_gramian(ctrl, problem.knots, problem.degree, s_t,
                                                  ref_model, n_steps)
        ref_value, ref_grad = information.schatten_gradient(G + info, dG, mu)
    else:
        Y, dY = information.cre_information(ctrl, problem.knots, problem.degree, s_t, info,
                                            ref_model, n_steps)
        ref_value, ref_grad = information.schatten_gradient(Y, dY, mu)
    assert obj is not None
    assert obj.value == pytest.approx(ref_value, rel=RTOL_REF)
    scale = float(np.abs(ref_grad).max())
    assert float(np.abs(obj.gradient - ref_grad).max()) <= RTOL_REF * scale
    p = to_params(ctrl)
    # the information matrices are ill-conditioned (lambda_max / lambda_min up to ~1e4 with
    # bearings or OG's Gramian): rounding of J is ~eps lambda_max, so a 1e-6 step would leave
    # central differences ~1e-6 off; 1e-4 balances it against the truncation error
    step = FD_STEP_ILL
    fd = np.empty_like(p)
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = step
        hi = make_planner(planner).objective(problem, from_params(p + e), s_t, info)
        lo = make_planner(planner).objective(problem, from_params(p - e), s_t, info)
        assert hi is not None and lo is not None
        fd[i] = (hi.value - lo.value) / (2 * step)
    assert float(np.abs(obj.gradient - fd).max()) <= RTOL_FD * float(np.abs(fd).max())


@pytest.mark.parametrize("mu", [-10.0, -3.0, -1.0, -0.5, 0.0])
def test_criteria_of_the_family_and_their_gradients(mu: float) -> None:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    M = A @ A.T + 2.0 * np.eye(3)
    dM = np.stack([(B + B.T) / 2 for B in rng.normal(size=(4, 3, 3))])
    lam = np.linalg.eigvalsh(M)
    value = information.schatten(M, mu)
    if mu == 0.0:
        assert value == pytest.approx(np.linalg.det(M) ** (1 / 3), rel=1e-12)
    elif mu == -1.0:
        assert value == pytest.approx(1.0 / np.trace(np.linalg.inv(M)), rel=1e-12)
    else:
        assert value == pytest.approx(np.sum(lam**mu) ** (1 / mu), rel=1e-12)
    ref_value, ref_grad = information.schatten_gradient(M, dM, mu)
    assert ref_value == pytest.approx(value, rel=1e-14)
    for k in range(dM.shape[0]):
        fd = (information.schatten(M + FD_STEP * dM[k], mu)
              - information.schatten(M - FD_STEP * dM[k], mu)) / (2 * FD_STEP)
        assert ref_grad[k] == pytest.approx(fd, rel=RTOL_FD)
    compiled_value, L = kernels.schatten.schatten_cotangent(M, mu)
    assert compiled_value == pytest.approx(value, rel=RTOL_REF)
    np.testing.assert_allclose(np.einsum("ij,kij->k", L, dM), ref_grad, rtol=RTOL_REF)


def test_a_d_optimal_planner_runs_end_to_end() -> None:
    from dataclasses import replace
    from pathlib import Path

    from sensectl import simulate
    from sensectl.scenario import load_scenario

    quick = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "quick.toml")
    config = quick.to_config()
    config = replace(config, planner=replace(config.planner, schatten_mu=0.0))
    result = simulate.run(config, "cre", 0)
    assert result.summary["status"] == "ok"
    plan = result.plan
    cost = plan["cost"][0]
    lam = np.array([plan["pred_lambda_min"][0], plan["pred_lambda_max"][0]])
    assert lam[0] <= cost <= lam[1]  # a geometric mean lies between the extreme eigenvalues
    assert math.isfinite(result.summary["preplan_value"])

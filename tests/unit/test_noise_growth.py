"""Measurement noise that grows with the distance to the marker, R(q) = R (1 + d^2 / d0^2)^k.

The information kernels see it as whitened rows H / s, s = (1 + d^2 / d0^2)^(k/2): checked
against the numpy reference (``sensors.reference_rows`` with growth), against H^T R(q)^-1 H
formed directly, and against central differences; the compiled CRE, CG and OG kernels (the
paper's n = 3 and the augmented state's) against their references (1e-10) and central
differences, for every sensor model; k = 0 is the constant noise bit for bit. The closed loop's
use of R(q) is tested with the compiled step (``test_loop_step.py``: random growth per case).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from sensectl.config import RunConfig
from sensectl.core import bspline, information, kernels, sensors
from sensectl.core.kernels.gramian_n import og_cost_grad_n
from sensectl.core.kernels.riccati_n import cre_cost_grad_n
from sensectl.core.kernels.state import StateSpec, row_slots
from sensectl.planners import PlanningProblem, ProblemData, from_params, to_params

RTOL_ROW = 1e-12  # the compiled whitened row vs its numpy reference (the same formulas)
RTOL_FD_ROW = 1e-7  # the whitened row's derivative vs central differences (FD_STEP_ROW)
FD_STEP_ROW = 1e-6  # [m]
RTOL_REF = 1e-10  # kernels vs the forward-sensitivity reference: rounding only
RTOL_FD = 1e-6  # kernel gradients vs central differences of their costs
FD_STEP = 1e-6  # [m] on one control-point coordinate
FD_STEP_OG = 1e-4  # OG's matrix spans ~1e3 in eigenvalues (test_kernels.py)
N_STEPS = 40
MU = -10.0
S_T = 0.21
MARKERS = np.array([[0.0, 1.0], [0.0, -1.0], [-4.0, 2.5]])
GROWTH = np.array([[1.5, 1.0], [3.0, 2.0], [0.7, 0.5]])  # (d0 [m], k) per row
MODELS = sensors.NAMES

Array = np.ndarray[Any, np.dtype[np.float64]]


def codes(model: str) -> Array:
    return np.full(MARKERS.shape[0], sensors.NAMES.index(model), dtype=np.int64)


def make_problem(model: str, growth: Array | None = GROWTH) -> PlanningProblem:
    base = PlanningProblem.from_config(RunConfig())
    data = ProblemData(markers=MARKERS, models=codes(model), R=np.diag([0.9, 0.5, 1.2]),
                       V=base.V, T=base.T, M=base.M, speed=1.0,
                       energy_budget=base.energy_budget, growth=growth)
    return PlanningProblem.assemble(data, n_ctrl=6, degree=3, cfg=base.cfg)


def path(problem: PlanningProblem) -> Array:
    """A bent path from (-10.4, -0.5), clear of every marker."""
    xi = bspline.greville(problem.knots, problem.degree)
    heading = -0.3 + 0.7 * np.sin(np.pi * xi)
    line = np.stack([-10.4 + 10.9 * xi * np.cos(heading), -0.5 + 10.9 * xi * np.sin(heading)],
                    axis=1)
    return np.ascontiguousarray(line + np.random.default_rng(4).normal(0.0, 0.2, line.shape))


def model_of(problem: PlanningProblem, W: Array | None = None,
             slots: tuple[int, ...] = ()) -> information.PathModel:
    return information.PathModel(problem.markers, problem.R_inv,
                                 problem.W if W is None else W, problem.speed,
                                 tuple(int(c) for c in problem.information.models), slots,
                                 problem.information.growth)


def assert_rel(actual: Any, expected: Any, rtol: float) -> None:
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = float(np.abs(expected).max())
    assert scale > 0.0, "an identically zero reference checks nothing"
    assert float(np.abs(actual - expected).max()) <= rtol * scale


def central_difference(fun: Any, ctrl: Array, step: float) -> Array:
    p = to_params(ctrl)
    out = []
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = step
        out.append((fun(from_params(p + e)) - fun(from_params(p - e))) / (2.0 * step))
    return np.array(out)


@pytest.mark.parametrize("model", MODELS)
def test_the_whitened_row_is_its_reference_and_its_derivative(model: str) -> None:
    """grown_row against reference_rows with growth; its dH/dq against central differences of
    its H; and H^T R^-1 H of the whitened rows is H^T R(q)^-1 H formed directly."""
    rng = np.random.default_rng(1)
    code = sensors.NAMES.index(model)
    for _ in range(10):
        q = np.array([rng.uniform(-6, 4), rng.uniform(-4, 4), rng.uniform(-np.pi, np.pi)])
        _, H, dH = sensors.reference_rows(q, MARKERS, [code] * 3, GROWTH)
        _, H0, _ = sensors.reference_rows(q, MARKERS, [code] * 3)
        for a in range(3):
            row = sensors.grown_row(code, q[0], q[1], q[2], MARKERS[a, 0], MARKERS[a, 1],
                                    GROWTH[a, 0], GROWTH[a, 1])
            assert row[0]
            assert_rel(row[2:5], H[a], RTOL_ROW)
            assert_rel(np.reshape(row[5:], (3, 3)), dH[a], RTOL_ROW)
            for j in range(3):
                e = np.zeros(3)
                e[j] = FD_STEP_ROW
                hi = sensors.reference_rows(q + e, MARKERS, [code] * 3, GROWTH)[1][a]
                lo = sensors.reference_rows(q - e, MARKERS, [code] * 3, GROWTH)[1][a]
                fd = (hi - lo) / (2.0 * FD_STEP_ROW)
                if np.abs(dH[a][:, j]).max() > 0.0:
                    assert_rel(dH[a][:, j], fd, RTOL_FD_ROW)
        d2 = np.sum((q[None, :2] - MARKERS) ** 2, axis=1)
        R = np.diag([0.9, 0.5, 1.2]) * (1.0 + d2 / GROWTH[:, 0] ** 2) ** GROWTH[:, 1]
        assert_rel(H.T @ np.linalg.inv(np.diag([0.9, 0.5, 1.2])) @ H,
                   H0.T @ np.linalg.inv(R) @ H0, RTOL_ROW)


def test_no_growth_is_the_constant_noise_bit_for_bit() -> None:
    """k = 0 returns the row itself, and a kernel with zero exponents is the kernel without."""
    for code in range(len(sensors.NAMES)):
        assert (sensors.grown_row(code, -3.0, 0.5, 0.2, 0.0, 1.0, 2.0, 0.0)
                == sensors.measurement_row(code, -3.0, 0.5, 0.2, 0.0, 1.0))
    flat = make_problem("range", np.tile([2.0, 0.0], (3, 1)))
    plain = make_problem("range", None)
    ctrl = path(flat)
    Y0 = np.eye(3) * 6.0
    a = kernels.cre_cost_grad(ctrl, flat.packed.spline, S_T, Y0, np.zeros((3, 3)),
                              flat.packed.information)
    b = kernels.cre_cost_grad(ctrl, plain.packed.spline, S_T, Y0, np.zeros((3, 3)),
                              plain.packed.information)
    assert a[0] == b[0]
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("measure", ["cre", "cg", "og"])
@pytest.mark.parametrize("model", MODELS)
def test_the_papers_kernels_with_growth_match_the_reference(model: str, measure: str) -> None:
    problem = make_problem(model)
    ctrl = path(problem)
    Y0 = np.eye(3) * 6.0 + 0.5
    W = np.zeros((2, 2)) if measure == "cg" else problem.W
    info = problem.information._replace(n_steps=N_STEPS, mu=MU, W=W)
    ref_model = model_of(problem, W)
    if measure == "og":
        value, grad, M = kernels.og_cost_grad(ctrl, problem.spline, S_T, Y0, info)
        G, dG = information.observability_gramian(ctrl, problem.knots, problem.degree, S_T,
                                                  ref_model, N_STEPS)
        ref_M, ref_dM = G + Y0, dG
    else:
        value, grad, M = kernels.cre_cost_grad(ctrl, problem.spline, S_T, Y0,
                                               np.zeros((3, 3)), info)
        ref_M, ref_dM = information.cre_information(ctrl, problem.knots, problem.degree, S_T,
                                                    Y0, ref_model, N_STEPS)
    ref_value, ref_grad = information.schatten_gradient(ref_M, ref_dM, MU)
    assert value == pytest.approx(ref_value, rel=RTOL_REF)
    assert_rel(grad, ref_grad, RTOL_REF)
    assert_rel(M, ref_M, RTOL_REF)
    # growth changes the measure: the same path, without it, is another number
    plain = make_problem(model, None).information._replace(n_steps=N_STEPS, mu=MU, W=W)
    other = (kernels.og_cost_grad(ctrl, problem.spline, S_T, Y0, plain)[0] if measure == "og"
             else kernels.cre_cost_grad(ctrl, problem.spline, S_T, Y0, np.zeros((3, 3)),
                                        plain)[0])
    assert abs(other - value) > 1e-3 * abs(value)


@pytest.mark.parametrize("measure", ["cre", "og"])
@pytest.mark.parametrize("model", ["squared_range", "range"])
def test_the_papers_kernels_with_growth_match_central_differences(model: str,
                                                                  measure: str) -> None:
    problem = make_problem(model)
    ctrl = path(problem)
    Y0 = np.eye(3) * 6.0 + 0.5
    info = problem.information._replace(n_steps=N_STEPS, mu=MU)

    def run(c: Array) -> tuple[float, Array, Array]:
        if measure == "og":
            return kernels.og_cost_grad(c, problem.spline, S_T, Y0, info)
        return kernels.cre_cost_grad(c, problem.spline, S_T, Y0, np.zeros((3, 3)), info)

    step = FD_STEP_OG if measure == "og" else FD_STEP
    assert_rel(run(ctrl)[1], central_difference(lambda c: run(c)[0], ctrl, step), RTOL_FD)


@pytest.mark.parametrize("measure", ["cre", "og"])
@pytest.mark.parametrize("model", MODELS)
def test_the_augmented_kernels_with_growth_match_the_reference(model: str,
                                                               measure: str) -> None:
    """Marker 2 estimated (n = 5): its rows' growth is the distance to its estimate, and the
    landmark's columns stay minus the position columns of the whitened row."""
    problem = make_problem(model)
    ctrl = path(problem)
    slots = row_slots(np.arange(3), np.array([2]))
    state = tuple(StateSpec(slots, np.arange(5, dtype=np.int64)))
    A = np.random.default_rng(3).normal(0.0, 1.0, (5, 5))
    Y0 = A @ A.T + 6.0 * np.eye(5)
    info = tuple(problem.information._replace(n_steps=N_STEPS, mu=MU))
    ref_model = model_of(problem, slots=tuple(int(s) for s in slots))
    if measure == "og":
        value, grad, M = og_cost_grad_n(ctrl, problem.packed.spline, S_T, Y0, info, state)
        G, dG = information.observability_gramian(ctrl, problem.knots, problem.degree, S_T,
                                                  ref_model, N_STEPS)
        ref_M, ref_dM = G + Y0, dG
    else:
        value, grad, M = cre_cost_grad_n(ctrl, problem.packed.spline, S_T, Y0,
                                         np.zeros((5, 5)), info, state)
        ref_M, ref_dM = information.cre_information(ctrl, problem.knots, problem.degree, S_T,
                                                    Y0, ref_model, N_STEPS)
    ref_value, ref_grad = information.schatten_gradient(ref_M, ref_dM, MU)
    assert value == pytest.approx(ref_value, rel=RTOL_REF)
    assert_rel(grad, ref_grad, RTOL_REF)
    assert_rel(M, ref_M, RTOL_REF)


def test_a_per_row_array_of_the_wrong_length_is_refused() -> None:
    """The kernels read growth (and models, R, slots) by row without bounds checks: a problem
    assembled with a stale one (dataclasses.replace with other markers) is a ValueError."""
    problem = make_problem("range")
    data = problem.data()
    more = np.vstack([MARKERS, [[5.0, 5.0]]])
    with pytest.raises(ValueError, match="ProblemData.growth has shape"):
        PlanningProblem.assemble(
            dataclasses.replace(data, markers=more, models=np.zeros(4, dtype=np.int64),
                                R=np.eye(4)),
            n_ctrl=6, degree=3, cfg=problem.cfg)
    fixed = PlanningProblem.assemble(
        dataclasses.replace(data, markers=more, models=np.zeros(4, dtype=np.int64),
                            R=np.eye(4), growth=None), n_ctrl=6, degree=3, cfg=problem.cfg)
    assert fixed.information.growth.shape == (4, 2)

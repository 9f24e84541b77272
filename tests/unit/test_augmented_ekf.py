"""The EKF over the augmented state (pose + estimated landmarks): at k = 0 it is the pose EKF;
along a fixed noise-free path its information converges to eq. (7) over the whole state as
dt -> 0; over many seeds its NEES lies in the chi^2(n) band, and a filter that takes the
landmarks as known does not (so the band check can fail)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy import stats

from sensectl.config import RunConfig
from sensectl.core import augmented_ekf as aug
from sensectl.core import bspline, ekf, information, unicycle
from sensectl.core import markers as mk
from sensectl.core.ekf import Belief
from sensectl.planners import PlanningProblem

ATOL_ALGEBRA = 1e-12  # identical algebra up to rounding
RTOL_RICCATI = 0.01  # at dt = 0.01, as for the pose EKF (test_ekf)
NEES_LEVEL = 1e-3  # two-sided: the mean NEES over the seeds outside its 99.9 % band fails
N_SEEDS = 60
NEES_DT = 0.05  # [s] the NEES runs' step (coarser than a run's: 60 seeds in a few seconds)
PRIOR = 0.05  # [m^2] on each landmark coordinate (0.22 m; see test_nees_over_many_seeds)
P0_POSE = np.diag([0.04, 0.04, 0.01])

Array = np.ndarray[Any, np.dtype[np.float64]]

PROBLEM = PlanningProblem.from_config(RunConfig())
#: Table I's two markers (known anchors) and two more whose positions are estimated.
MARKERS = np.vstack([PROBLEM.markers, [[-6.0, 2.0], [-3.0, -3.5]]])
LANDMARKS = (2, 3)
SLOTS = (-1, -1, 0, 1)  # each marker's (its one row's) landmark slot
N = aug.state_size(SLOTS)
R = 0.9 * np.eye(MARKERS.shape[0])
KNOTS = bspline.clamped_uniform_knots(6, 3)
CTRL = np.array([[-10.0, 0.0], [-8.0, 0.5], [-6.0, -1.0], [-4.0, -2.5], [-3.0, -4.0],
                 [-2.5, -5.0]])


def point(s: float) -> Array:
    """(gamma, gamma', gamma'') at s, (3, 2)."""
    return np.vstack([bspline.evaluate(CTRL, KNOTS, 3, np.array([s]), k)[0] for k in range(3)])


def prior_cov() -> Array:
    P0 = np.zeros((N, N))
    P0[:3, :3] = P0_POSE
    P0[3:, 3:] = PRIOR * np.eye(N - 3)
    return P0


def test_without_landmarks_it_is_the_pose_ekf() -> None:
    rng = np.random.default_rng(4)
    belief = Belief(np.array([-3.0, 0.5, 0.3]), P0_POSE.copy())
    u = np.array([4.0, 3.0])
    a, F, Q = aug.predict(belief, u, 0.01, PROBLEM.T, PROBLEM.V)
    b, F3, Q3 = ekf.predict(belief, u, 0.01, PROBLEM.T, PROBLEM.V)
    for x, y in ((a.mean, b.mean), (a.cov, b.cov), (F, F3), (Q, Q3)):
        np.testing.assert_allclose(x, y, atol=ATOL_ALGEBRA)
    z = mk.measure(a.mean, PROBLEM.markers) + rng.normal(0.0, 0.1, 2)
    a2, H, K = aug.update(a, z, PROBLEM.markers, PROBLEM.R, (-1, -1))
    b2, H3, K3 = ekf.update(b, z, PROBLEM.markers, PROBLEM.R)
    for x, y in ((a2.mean, b2.mean), (a2.cov, b2.cov), (H, H3), (K, K3)):
        np.testing.assert_allclose(x, y, atol=ATOL_ALGEBRA)


def test_a_landmarks_columns_are_minus_its_position_columns() -> None:
    mean = np.array([-3.0, 0.5, 0.3, -6.2, 2.1, -2.9, -3.4])
    H = aug.jacobian_H(mean, MARKERS, SLOTS)
    placed = aug.state_markers(mean, MARKERS, SLOTS)
    np.testing.assert_allclose(placed[2], mean[3:5])
    np.testing.assert_allclose(H[:, :3], mk.jacobian_H(mean[:3], placed), atol=ATOL_ALGEBRA)
    step = 1e-6
    for col in range(3, N):  # dh/dl by central differences of h in the landmark's estimate
        e = np.zeros(N)
        e[col] = step
        hi = mk.measure(mean[:3], aug.state_markers(mean + e, MARKERS, SLOTS))
        lo = mk.measure(mean[:3], aug.state_markers(mean - e, MARKERS, SLOTS))
        np.testing.assert_allclose(H[:, col], (hi - lo) / (2 * step), rtol=1e-7, atol=1e-7)


def _information_along_path(dt: float) -> tuple[Array, Array]:
    """The EKF's P^-1 at the end of the fixed path (v = 1, noise-free measurements of the true
    markers, the mean reset onto the path and the landmarks' truth) and eq. (7) over the
    whole state by an adaptive integrator."""
    T, V = PROBLEM.T, PROBLEM.V
    g = point(0.0)
    truth_l = MARKERS[list(LANDMARKS)].ravel()
    belief = Belief(np.concatenate([unicycle.flat_state(g[0], g[1]), truth_l]), prior_cov())
    s = 0.0
    while True:
        g = point(s)
        g_mid = point(min(1.0, s + 0.5 * dt / float(np.hypot(*g[1]))))
        ds = dt / float(np.hypot(*g_mid[1]))
        h = dt
        if s + ds >= 1.0:
            h, ds = (1.0 - s) * float(np.hypot(*g_mid[1])), 1.0 - s
        u = unicycle.flat_inputs(g[1], g[2], 1.0, T)
        belief, _, _ = aug.predict(belief, u, h, T, V)
        s += ds
        g = point(s)
        belief = Belief(np.concatenate([unicycle.flat_state(g[0], g[1]), truth_l]), belief.cov)
        z = mk.measure(belief.mean[:3], MARKERS)
        belief, _, _ = aug.update(belief, z, MARKERS, R / h, SLOTS)
        if s >= 1.0:
            break
    model = information.PathModel(markers=MARKERS, R_inv=np.linalg.inv(R), W=T @ V @ T.T,
                                  speed=1.0, slots=SLOTS)
    ref = information.cre_information_ivp(CTRL, KNOTS, 3, 0.0, np.linalg.inv(prior_cov()), model)
    return np.linalg.inv(belief.cov), ref


def test_its_information_along_a_fixed_path_converges_to_eq_7_over_the_whole_state() -> None:
    errors = []
    for dt in (0.02, 0.01):
        Y, ref = _information_along_path(dt)
        lam, lam_ref = np.linalg.eigvalsh(Y), np.linalg.eigvalsh(ref)
        errors.append(float(np.max(np.abs(lam - lam_ref) / lam_ref)))
    assert errors[1] < RTOL_RICCATI, errors
    assert errors[1] < errors[0], errors  # it converges as dt -> 0


def _final_nees(seed: int, known_landmarks: bool) -> float:
    """One seed: the true robot driven by the path's wheel speeds plus actuation noise, true
    landmarks drawn from the prior around their nominal positions, noisy measurements; the
    NEES of the filter's final belief (over the pose only when the filter takes the landmarks
    as known at their nominal positions)."""
    T, V = PROBLEM.T, PROBLEM.V
    rng = np.random.default_rng(np.random.SeedSequence(2026, spawn_key=(seed,)))
    g = point(0.0)
    start = np.concatenate([unicycle.flat_state(g[0], g[1]), MARKERS[list(LANDMARKS)].ravel()])
    truth = start + rng.multivariate_normal(np.zeros(N), prior_cov())
    true_markers = aug.state_markers(truth, MARKERS, SLOTS)
    slots = (-1,) * len(SLOTS) if known_landmarks else SLOTS
    n = aug.state_size(slots)
    belief = Belief(start[:n].copy(), prior_cov()[:n, :n].copy())
    pose = truth[:3].copy()
    t = 0.0
    length = 11.0  # [s] at v = 1: about the path's length
    while t < length:
        s = min(1.0, t / length)
        g = point(s)
        u = unicycle.flat_inputs(g[1], g[2], 1.0, T)
        w = rng.multivariate_normal(np.zeros(2), V / NEES_DT)
        pose, _ = unicycle.step(pose, u + w, NEES_DT, T)
        belief, _, _ = aug.predict(belief, u, NEES_DT, T, V)
        z = mk.measure(pose, true_markers) + rng.multivariate_normal(np.zeros(R.shape[0]),
                                                                     R / NEES_DT)
        belief, _, _ = aug.update(belief, z, MARKERS, R / NEES_DT, slots)
        t += NEES_DT
    return aug.nees(belief, np.concatenate([pose, truth[3:]])[:n])


def _band(n: int) -> tuple[float, float]:
    """The two-sided band of the mean of N_SEEDS chi^2(n) draws."""
    dof = n * N_SEEDS
    return (float(stats.chi2.ppf(NEES_LEVEL / 2, dof)) / N_SEEDS,
            float(stats.chi2.ppf(1 - NEES_LEVEL / 2, dof)) / N_SEEDS)


@pytest.mark.parametrize("known", [False, True], ids=["estimated", "taken-as-known"])
def test_nees_over_many_seeds(known: bool) -> None:
    """Mean final NEES of 60 seeds: 7.85 for n = 7 (band 5.52-8.70); 18.4 for the filter that
    takes the landmarks as known (band of n = 3: 2.07-4.15). With a 0.5 m^2 landmark prior the
    EKF is overconfident here (11.9: the linearisation at landmark estimates 0.7 m off, the
    known EKF-SLAM inconsistency), which is why the prior is 0.05 m^2."""
    values = [_final_nees(seed, known) for seed in range(N_SEEDS)]
    mean = float(np.mean(values))
    lo, hi = _band(3 if known else N)
    if known:  # the landmarks' errors are not in its covariance: overconfident
        assert mean > hi, (mean, lo, hi)
    else:
        assert lo <= mean <= hi, (mean, lo, hi)

"""Shared fixtures for the core tests: one Table I-like planning set-up, defined once."""

from __future__ import annotations

import numpy as np
import pytest

from sensectl.core import bspline, information, unicycle

N_CTRL, DEGREE = 6, 3


@pytest.fixture(scope="session")
def setup() -> dict[str, object]:
    knots = bspline.clamped_uniform_knots(N_CTRL, DEGREE)
    xi = bspline.greville(knots, DEGREE)
    length = 10.9
    line = np.stack([-10.4 + length * xi * np.cos(-0.3), -0.5 + length * xi * np.sin(-0.3)], 1)
    ctrl = line + np.random.default_rng(0).normal(0.0, 0.5, line.shape)
    T = unicycle.wheel_matrix(0.1, 0.5)
    V = 0.9 * np.eye(2)
    markers = np.array([[0.0, 1.0], [0.0, -1.0]])
    R = 0.9 * np.eye(2)
    model = information.PathModel(markers=markers, R_inv=np.linalg.inv(R), W=T @ V @ T.T, speed=1.0)
    return {
        "knots": knots,
        "ctrl": ctrl,
        "T": T,
        "V": V,
        "R": R,
        "markers": markers,
        "model": model,
        "Y0": np.eye(3) / 0.16,
        "M": 0.01 * np.eye(2),
    }

"""The closed loop with noise that grows with distance: the simulated measurements draw R(q) at
the true position, the runs end ok, and k = 0 is the constant noise bit for bit."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sensectl import simulate
from sensectl.config import RunConfig
from sensectl.runresult import TIMING_COLUMNS
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
GROWTH = (2.0, 1.0)  # (d0 [m], k)
VARIANCE_RTOL = 0.15  # the sample variance of ~600 standardised residuals is 1 within ~3.5 sigma


@pytest.fixture(scope="module")
def config() -> RunConfig:
    base = load_scenario(ROOT / "scenarios" / "quick.toml").to_config()
    sensing = dataclasses.replace(base.sensing, noise_growth=GROWTH)
    return dataclasses.replace(base, sensing=sensing)


def test_the_truth_draws_the_grown_noise(config: RunConfig) -> None:
    """z_a - h_a(q) over the run, divided by sqrt(R_a (1 + d^2/d0^2)^k / h), is N(0, 1): its
    variance is 1, not that of the constant noise (which the far steps would exceed)."""
    run = simulate.run(config, "random", 0)
    assert run.summary["status"] == "ok", run.summary["reason"]
    ts = run.timeseries
    t = np.asarray(ts["t"])
    h = np.diff(t)
    markers = np.asarray(config.sensing.markers)
    d0, k = GROWTH
    z_std, z_const = [], []
    for a in range(markers.shape[0]):
        d2 = (ts["x"][1:] - markers[a, 0]) ** 2 + (ts["y"][1:] - markers[a, 1]) ** 2
        resid = np.asarray(ts[f"z_{a + 1}"][1:]) - d2  # squared ranges: h = d^2
        R = config.sensing.measurement_noise[a]
        z_std.append(resid / np.sqrt(R * (1.0 + d2 / d0**2) ** k / h))
        z_const.append(resid / np.sqrt(R / h))
    assert abs(float(np.var(np.concatenate(z_std))) - 1.0) < VARIANCE_RTOL
    assert float(np.var(np.concatenate(z_const))) > 1.0 + 3 * VARIANCE_RTOL


@pytest.mark.parametrize("planner", ["cre", "og"])
def test_every_measure_runs_with_growth_and_it_changes_the_run(config: RunConfig,
                                                               planner: str) -> None:
    grown = simulate.run(config, planner, 1).summary
    assert grown["status"] == "ok", grown["reason"]
    constant = dataclasses.replace(config, sensing=dataclasses.replace(config.sensing,
                                                                       noise_growth=(2.0, 0.0)))
    plain = simulate.run(constant, planner, 1).summary
    assert grown["info_lambda_min"] != plain["info_lambda_min"]
    default = dataclasses.replace(config, sensing=dataclasses.replace(config.sensing,
                                                                      noise_growth=(1.0, 0.0)))
    again = simulate.run(default, planner, 1).summary  # k = 0 ignores d0: bit for bit
    for key, value in plain.items():
        if key not in TIMING_COLUMNS and not (isinstance(value, float) and math.isnan(value)):
            assert again[key] == value, key

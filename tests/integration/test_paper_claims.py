"""The paper's claims at experiment scale (``pytest -m slow``; minutes, not seconds).

Fig. 2: along CRE paths the maximum estimation uncertainty lambda_max(P(t_f)) and trace(P(t_f))
of the consistent covariance are lower than along OG and random paths (Wilcoxon rank-sum,
p < 0.05), and the CRE filter is consistent (mean NEES within a factor of 2 of its ideal 3).
Table I: CRE's lambda_min(P^-1(t_f)) is at least 1.5x OG's (median over seeds).
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ranksums

from sensectl import simulate
from sensectl.config import RunConfig
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SEEDS = 12  # fewer than the paper's 40: enough for p < 0.05 at the effect sizes seen
ALPHA = 0.05
NEES_FACTOR = 2.0  # issue: mean NEES within a factor of 2 of 3
RATIO_MIN = 1.5  # issue: CRE lambda_min at least 1.5x OG's (median over seeds)
RTOL_BUDGET = 0.005  # issue: every planner spends the budget within 0.5 %


def _summary(args: tuple[RunConfig, str, int]) -> dict[str, object]:
    config, planner, seed = args
    return simulate.run(config, planner, seed).summary


def _sweep(config: RunConfig, seeds: int) -> dict[str, list[dict[str, object]]]:
    tasks = [(config, p, k) for k in range(seeds) for p in ("cre", "og", "random")]
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(_summary, tasks))
    out: dict[str, list[dict[str, object]]] = {}
    for row in rows:
        assert row["status"] == "ok", row["reason"]
        out.setdefault(str(row["planner"]), []).append(row)
    return out


def _metric(rows: list[dict[str, object]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows])  # type: ignore[arg-type]


@pytest.mark.slow
def test_fig2_cre_lowers_the_maximum_and_average_uncertainty() -> None:
    config = load_scenario(ROOT / "scenarios" / "fig2.toml").to_config()
    runs = _sweep(config, SEEDS)
    for key in ("cov_lambda_max", "cov_trace"):
        cre = _metric(runs["cre"], key)
        for other in ("og", "random"):
            rival = _metric(runs[other], key)
            assert np.median(cre) < np.median(rival), (key, other)
            assert ranksums(cre, rival, alternative="less").pvalue < ALPHA, (key, other)
    nees = _metric(runs["cre"], "nees").mean()
    assert 3.0 / NEES_FACTOR <= nees <= 3.0 * NEES_FACTOR


@pytest.mark.slow
def test_table1_cre_lambda_min_at_least_one_and_a_half_times_og() -> None:
    base = load_scenario(ROOT / "scenarios" / "table1.toml").to_config()
    config = dataclasses.replace(base)
    runs = _sweep(config, 10)
    ratio = np.median(_metric(runs["cre"], "info_lambda_min")) / np.median(
        _metric(runs["og"], "info_lambda_min")
    )
    assert ratio >= RATIO_MIN
    for rows in runs.values():
        energy = _metric(rows, "energy")
        assert np.all(np.abs(energy - base.path.energy) <= RTOL_BUDGET * base.path.energy)
        assert np.all(_metric(rows, "min_speed_ratio") > 1.0)

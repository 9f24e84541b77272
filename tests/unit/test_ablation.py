"""The ablation table: paired contrasts by seed, medians of differences, bootstrap intervals,
signed-rank p with Holm over the table, and contrasts left out when an arm is missing."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sensectl.report.ablation import (
    CONTRASTS,
    OG_VAWARE,
    REPLAN,
    ablation_table,
    paired_median_ci,
)
from sensectl.report.stats import holm

SEEDS = 12


def _frame(with_grid: bool = True) -> pd.DataFrame:
    """Synthetic runs: metric = planner's level + the seed's common noise (+ arm offsets)."""
    rng = np.random.default_rng(5)
    common = rng.normal(0.0, 1.0, SEEDS)
    level = {"cre": 30.0, "cg": 25.0, "og": 16.0, "random": 8.0}
    rows = []
    for replan in (True, False) if with_grid else (True,):
        for vaware in (False, True) if with_grid else (False,):
            for planner, base in level.items():
                for seed in range(SEEDS):
                    shift = (4.0 if planner == "og" and vaware else 0.0) - (0.0 if replan else 3.0)
                    lam = base + shift + common[seed] + 0.01 * seed
                    row = {"planner": planner, "seed": seed, "info_lambda_min": lam,
                           "cov_lambda_max": 1.0 / lam, "actual_cov_lambda_max": 2.0 / lam}
                    if with_grid:
                        row.update({REPLAN: replan, OG_VAWARE: vaware})
                    rows.append(row)
    return pd.DataFrame(rows)


def test_every_contrast_of_a_full_ablation_is_reported() -> None:
    table = ablation_table(_frame())
    assert set(table["contrast"]) == {c[0] for c in CONTRASTS}
    # four metrics for a contrast with OG's V-blind filter (its actual error differs from the
    # consistent one), two for the others
    blind = sum(1 for _, a, b in CONTRASTS if "V-blind" in a.label + b.label)
    assert blind == 2
    assert len(table) == blind * 4 + (len(CONTRASTS) - blind) * 2
    actual = table[table["metric"].str.contains("actual")]
    assert (actual["a"] + actual["b"]).str.contains("V-blind").all()
    assert (table["n_pairs"] == SEEDS).all()


def test_paired_differences_remove_the_common_noise() -> None:
    table = ablation_table(_frame())
    lam = table[table["metric"].str.startswith("λmin(P⁻¹(t_f)), consistent")].set_index("contrast")
    # CRE - CG: 5 exactly for every seed (the common noise cancels in the pairs)
    row = lam.loc["process noise in the objective"]
    assert row["median_diff"] == pytest.approx(5.0)
    assert row["ci_low"] == pytest.approx(5.0) and row["ci_high"] == pytest.approx(5.0)
    # CG - OG V-aware: 25 - 20
    assert lam.loc["final-state vs current-state information", "median_diff"] == pytest.approx(5.0)
    # OG V-blind - V-aware: -4
    assert lam.loc["the V-blind filter", "median_diff"] == pytest.approx(-4.0)
    replan = table[(table["contrast"] == "online re-planning")
                   & table["metric"].str.contains("consistent")
                   & table["metric"].str.startswith("λmin")]
    assert np.allclose(replan["median_diff"], 3.0)


def test_holm_runs_over_the_whole_table() -> None:
    table = ablation_table(_frame())
    np.testing.assert_allclose(table["signedrank_p_holm"], holm(table["signedrank_p"]))
    assert (table["signedrank_p_holm"] >= table["signedrank_p"]).all()


def test_missing_arms_drop_their_contrasts() -> None:
    """Without the grid (replan on, OG V-blind only) only CRE - CG remains."""
    table = ablation_table(_frame(with_grid=False))
    assert set(table["contrast"]) == {"process noise in the objective"}
    no_cg = _frame()
    assert ablation_table(no_cg[no_cg["planner"] != "cg"])["a"].str.startswith("CG").sum() == 0


def test_paired_bootstrap_interval_brackets_the_median_and_is_deterministic() -> None:
    d = np.random.default_rng(1).normal(2.0, 1.0, 40)
    low, high = paired_median_ci(d)
    assert low < np.median(d) < high
    assert (low, high) == paired_median_ci(d)
    assert np.isnan(paired_median_ci(d[:1])[0])

"""The report's statistics against values counted or computed by hand on small samples."""

from __future__ import annotations

import math
import warnings
from itertools import combinations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from sensectl.report import stats
from sensectl.report.render import jsonable, min_p_ranksum, min_p_signedrank, verdict

#: Closed-form and counted values: only float rounding separates them from ours.
ATOL = 1e-12
#: Normal-approximation p-values printed to 4 digits in the hand calculation.
P_ATOL = 5e-5


# --- Holm ------------------------------------------------------------------------------------


def test_holm_by_hand() -> None:
    # sorted 0.01, 0.03, 0.04 -> 3 * 0.01, max(0.03, 2 * 0.03), max(0.06, 1 * 0.04)
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06], atol=ATOL)


def test_holm_caps_at_one_keeps_nan_and_order() -> None:
    adjusted = stats.holm([0.5, np.nan, 0.02, 0.4])
    # m = 3 finite: 0.02 * 3 = 0.06; 0.4 * 2 = 0.8; max(0.8, 0.5 * 1) = 0.8
    np.testing.assert_allclose(adjusted, [0.8, np.nan, 0.06, 0.8], atol=ATOL)
    assert stats.holm([0.9, 0.8]).max() == 1.0
    assert np.isnan(stats.holm([np.nan, np.nan])).all()
    assert stats.holm([]).shape == (0,)


def test_holm_is_monotone_and_never_below_raw() -> None:
    p = np.random.default_rng(np.random.SeedSequence(1)).random(30) ** 3
    adjusted = stats.holm(p)
    order = np.argsort(p)
    assert np.all(np.diff(adjusted[order]) >= 0.0)
    assert np.all(adjusted >= p) and np.all(adjusted <= 1.0)


# --- effect sizes ----------------------------------------------------------------------------


def test_cles_by_counting() -> None:
    x, y = [1.0, 2.0, 3.0], [2.0, 4.0]
    # pairs (x, y): (1,2) <, (1,4) <, (2,2) =, (2,4) <, (3,2) >, (3,4) <  -> (4 + 0.5) / 6
    assert stats.cles(x, y) == pytest.approx(4.5 / 6.0, abs=ATOL)
    assert stats.cles(y, x) == pytest.approx(1.0 - 4.5 / 6.0, abs=ATOL)
    # sign convention: positive when the first group tends to be smaller
    assert stats.rank_biserial(x, y) == pytest.approx(2 * 0.75 - 1, abs=ATOL)
    assert stats.rank_biserial([1.0, 2.0], [5.0, 6.0]) == 1.0
    assert stats.rank_biserial([5.0, 6.0], [1.0, 2.0]) == -1.0


def test_cles_matches_brute_force_and_mann_whitney_u() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(2))
    x, y = rng.integers(0, 6, 17).astype(float), rng.integers(0, 6, 11).astype(float)
    diff = x[:, None] - y[None, :]
    brute = (np.sum(diff < 0) + 0.5 * np.sum(diff == 0)) / diff.size
    assert stats.cles(x, y) == pytest.approx(brute, abs=ATOL)
    u_x = sps.mannwhitneyu(x, y).statistic  # counts x > y, ties one half
    assert stats.cles(x, y) == pytest.approx(1.0 - u_x / diff.size, abs=ATOL)


# --- tests -----------------------------------------------------------------------------------


def test_ranksum_z_by_hand_and_p_from_scipy() -> None:
    x, y = [1.0, 2.0, 3.0], [2.0, 4.0]
    # pooled ranks 1, 2.5, 2.5, 4, 5; rank sum of x = 1 + 2.5 + 4 = 7.5; E = 3 * 6 / 2 = 9;
    # Var = 3 * 2 * 6 / 12 = 3  ->  z = -1.5 / sqrt(3)
    result = stats.ranksum(x, y)
    assert result.z == pytest.approx(-1.5 / math.sqrt(3.0), abs=ATOL)
    expected = sps.mannwhitneyu(x, y, alternative="two-sided", method="auto").pvalue
    assert result.p == pytest.approx(expected, abs=ATOL)


def test_ranksum_exact_p_by_enumeration() -> None:
    # no ties, n = 2 and 3: x holds the two smallest of 5 values, 1 of C(5, 2) = 10 splits
    # is that extreme on either side -> two-sided p = 2 / 10
    assert stats.ranksum([1.0, 2.0], [3.0, 4.0, 5.0]).p == pytest.approx(0.2, abs=ATOL)
    assert min_p_ranksum(2, 3) == pytest.approx(0.2, abs=ATOL)
    assert stats.ranksum([1.0, 2.0], [3.0, 4.0, 5.0]).z < 0  # x smaller -> negative z


def test_signed_rank_exact_p_by_enumeration() -> None:
    # d = 1, -2, 3, 4: ranks 1..4, W- = 2, W+ = 8; subsets of {1,2,3,4} with sum <= 2 are
    # {}, {1}, {2}: P(W <= 2) = 3 / 16, two-sided p = 6 / 16
    a, b = np.array([2.0, 1.0, 5.0, 9.0]), np.array([1.0, 3.0, 2.0, 5.0])
    result = stats.signed_rank(a, b)
    assert result.n_pairs == 4
    assert result.stat == 2.0
    assert result.p == pytest.approx(6.0 / 16.0, abs=ATOL)
    assert min_p_signedrank(4) == pytest.approx(2.0 / 16.0, abs=ATOL)
    # a zero difference is dropped (zero_method "wilcox"): same test, one more pair counted
    with_zero = stats.signed_rank(np.append(a, 4.0), np.append(b, 4.0))
    assert with_zero.n_pairs == 5
    assert (with_zero.stat, with_zero.p) == (result.stat, result.p)


def test_signed_rank_drops_non_finite_pairs() -> None:
    a = np.array([2.0, 1.0, np.nan, 5.0, 9.0])
    b = np.array([1.0, 3.0, 7.0, 2.0, 5.0])
    assert stats.signed_rank(a, b) == stats.signed_rank(a[[0, 1, 3, 4]], b[[0, 1, 3, 4]])
    with pytest.raises(ValueError, match="shape"):
        stats.signed_rank(a, b[:3])


def test_tiny_samples_give_nan_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for x, y in (([1.0], [2.0, 3.0]), ([], [1.0, 2.0]), ([np.nan, 1.0], [2.0, 3.0])):
            assert math.isnan(stats.ranksum(x, y).p) and math.isnan(stats.ranksum(x, y).z)
            assert math.isnan(stats.cles(x, y)) and math.isnan(stats.rank_biserial(x, y))
            assert all(math.isnan(v) for v in stats.bootstrap_median_diff_ci(x, y))
        assert math.isnan(stats.signed_rank([1.0], [2.0]).p)
        assert math.isnan(stats.signed_rank([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]).p)  # all zero
        assert stats.nees_check([]).n == 0 and stats.nees_check([]).within is None


# --- bootstrap -------------------------------------------------------------------------------


def test_bootstrap_ci_covers_shift_and_is_deterministic() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(3))
    shift = 1.0
    y = rng.normal(size=120)
    x = y + shift + rng.normal(scale=0.1, size=120)  # median difference ~ shift
    true_diff = float(np.median(x) - np.median(y))
    low, high = stats.bootstrap_median_diff_ci(x, y)
    assert low < true_diff < high
    assert low < shift < high
    assert high - low < 1.0  # informative, not the whole line
    assert stats.bootstrap_median_diff_ci(x, y) == (low, high)
    # the interval narrows as the samples grow
    big_low, big_high = stats.bootstrap_median_diff_ci(np.tile(x, 4), np.tile(y, 4))
    assert big_high - big_low < high - low


def test_bootstrap_ci_of_identical_constant_groups_is_a_point() -> None:
    assert stats.bootstrap_median_diff_ci([2.0, 2.0, 2.0], [1.0, 1.0]) == (1.0, 1.0)


def test_bootstrap_median_ci_covers_the_median_and_shares_the_seeded_scheme() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(4))
    x = rng.normal(loc=5.0, size=80)
    low, high = stats.bootstrap_median_ci(x)
    assert low < float(np.median(x)) < high
    assert low < 5.0 < high and high - low < 1.0
    assert stats.bootstrap_median_ci(x) == (low, high)  # seeded
    # the same resampling as the difference interval: against a constant b it is that interval
    # shifted by the constant (b's resamples are all the constant, whatever they draw)
    d_low, d_high = stats.bootstrap_median_diff_ci(x, [1.0, 1.0])
    assert (d_low + 1.0, d_high + 1.0) == pytest.approx((low, high), abs=ATOL)
    assert all(math.isnan(v) for v in stats.bootstrap_median_ci([3.0, np.nan]))
    assert stats.bootstrap_median_ci([2.0, 2.0]) == (2.0, 2.0)


# --- NEES ------------------------------------------------------------------------------------


def test_nees_band_is_chi2_of_3n_over_n() -> None:
    check = stats.nees_check([1.0, 2.0, 6.0, np.nan])
    n = 3
    assert check.n == n and check.mean == pytest.approx(3.0, abs=ATOL)
    assert check.low == pytest.approx(sps.chi2.ppf(0.005, 3 * n) / n, abs=ATOL)
    assert check.high == pytest.approx(sps.chi2.ppf(0.995, 3 * n) / n, abs=ATOL)
    assert check.within is True
    assert stats.nees_check([40.0, 50.0]).within is False


def test_nees_of_a_consistent_filter_falls_in_the_band() -> None:
    draws = np.random.default_rng(np.random.SeedSequence(4)).chisquare(3, size=(50, 40))
    inside = np.mean([stats.nees_check(row).within for row in draws])
    assert inside >= 0.9  # nominal 0.99; 50 trials


# --- tables ----------------------------------------------------------------------------------


def _frame() -> pd.DataFrame:
    rows = []
    for seed in range(5):
        for planner, level in (("cre", 1.0), ("og", 3.0), ("random", 2.0)):
            value = level + 0.1 * seed
            rows.append({"planner": planner, "seed": seed, **dict.fromkeys(
                stats.DESCRIBE_METRICS, value)})
    return pd.DataFrame(rows).drop(index=[1])  # og seed 0 missing


def test_compare_rows_and_pairs() -> None:
    table = stats.apply_holm(stats.compare(_frame(), ("cre", "og", "random")))
    assert list(table.columns) == list(stats.STATS_COLUMNS)
    assert len(table) == len(stats.HEADLINE_METRICS) * 3
    assert set(zip(table["a"], table["b"], strict=True)) == set(
        combinations(("cre", "og", "random"), 2))
    row = table[(table["metric"] == "cov_trace") & (table["a"] == "cre") & (table["b"] == "og")]
    rec = row.iloc[0]
    assert (rec["n_a"], rec["n_b"], rec["n_pairs"]) == (5, 4, 4)
    assert rec["median_diff"] == pytest.approx(1.2 - 3.25, abs=ATOL)
    assert rec["cles"] == 1.0 and rec["rank_biserial"] == 1.0 and rec["ranksum_z"] < 0
    np.testing.assert_allclose(table["ranksum_p_holm"], stats.holm(table["ranksum_p"]),
                               atol=ATOL)
    assert verdict(rec.to_dict() | {"ranksum_p_holm": 0.01}) == "cre better"
    info = table[(table["metric"] == "info_lambda_min") & (table["a"] == "cre")
                 & (table["b"] == "og")].iloc[0].to_dict()
    assert verdict(info | {"ranksum_p_holm": 0.01}) == "og better"  # larger is better
    assert verdict(info | {"ranksum_p_holm": 0.2}) == "–"


def test_describe_and_median_row() -> None:
    frame = _frame()
    desc = stats.describe(frame, ("cre", "og", "missing")).set_index("planner")
    assert desc.at["cre", "n"] == 5 and desc.at["missing", "n"] == 0
    assert desc.at["cre", "cov_trace_median"] == pytest.approx(1.2, abs=ATOL)
    assert desc.at["cre", "cov_trace_q25"] == pytest.approx(1.1, abs=ATOL)
    assert math.isnan(desc.at["missing", "cov_trace_median"])
    og = frame[frame["planner"] == "og"]  # seeds 1..4: lower median is seed 2
    assert og.loc[stats.median_row(og, "info_lambda_min"), "seed"] == 2
    assert stats.median_row(og.iloc[:0], "info_lambda_min") is None


def test_jsonable_has_no_nan() -> None:
    data = jsonable({"a": np.float64("nan"), "b": [np.int64(3), float("inf")],
                     "c": pd.DataFrame({"x": [1.0, np.nan]})})
    assert data == {"a": None, "b": [3, None], "c": [{"x": 1.0}, {"x": None}]}

"""Statistics of a results folder: pure functions on arrays and DataFrames, no files, no plots.

Conventions (also printed in the report):

- ``cles(a, b)`` is the common-language effect size P(A < B) + 0.5 P(A = B), counted over all
  n_a * n_b pairs; ``rank_biserial(a, b) = 2 * cles(a, b) - 1 = P(A < B) - P(A > B)``. Both are
  *positive when a tends to be smaller than b*; for the covariance metrics (smaller is better) that
  means "a is better", for ``info_lambda_min`` (larger is better) "a is worse".
- ``ranksum_z`` is the normal-approximation statistic of the Wilcoxon rank sum of a
  (:func:`scipy.stats.ranksums`, no tie correction): *positive when a tends to be larger than b*.
  ``ranksum_p`` is the two-sided Mann-Whitney U p-value (:func:`scipy.stats.mannwhitneyu`,
  ``method="auto"``: exact for a group of at most 8 without ties, else the tie-corrected normal
  approximation with continuity correction). The two tests are the same test.
- The signed-rank test (:func:`scipy.stats.wilcoxon`, two-sided, zero differences dropped) pairs
  runs by seed index: the same index gives every planner the same initial random path and the same
  noise streams (common random numbers), so the pairing is by design.
- Holm's step-down correction is applied across the whole family of one test kind: every
  (metric, a, b[, point]) row of the table at once.
- The bootstrap CI is a percentile interval of median(a*) - median(b*) with a and b resampled
  independently, :data:`BOOTSTRAP_RESAMPLES` times, from ``default_rng(SeedSequence(0))``:
  the same inputs always give the same interval.
- Groups smaller than :data:`MIN_GROUP` give NaN for tests, effect sizes and intervals.
- The NEES of a run is over its whole state, n = ``state_dim`` (3 for the pose, 2 more per
  estimated marker): the mean of k runs is checked against chi2(sum of their n) / k, a single run
  against the central :data:`NEES_RUN_LEVEL` interval of chi2(n). The map block's metrics
  (:data:`LANDMARK_METRICS`) are compared and tabulated only when some run estimated markers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import stats as sps

from sensectl.core.types import FloatArray

#: Metrics compared between planners (consistent, actual covariance; consistent information).
HEADLINE_METRICS: tuple[str, ...] = (
    "cov_lambda_max",
    "cov_trace",
    "actual_cov_lambda_max",
    "actual_cov_trace",
    "info_lambda_min",
)
#: Metrics whose median and IQR are tabulated per planner.
DESCRIBE_METRICS: tuple[str, ...] = (*HEADLINE_METRICS, "nees", "energy", "wall_s")
#: Direction of "better" per headline metric (the report says which planner wins).
LOWER_IS_BETTER: dict[str, bool] = {
    "cov_lambda_max": True,
    "cov_trace": True,
    "actual_cov_lambda_max": True,
    "actual_cov_trace": True,
    "info_lambda_min": False,
    "landmark_cov_lambda_max": True,
    "actual_landmark_cov_lambda_max": True,
    "landmark_area_3sigma": True,
    "landmark_err_rms": True,
}
#: Metrics of the map block (the estimated markers' positions), NaN without estimated markers:
#: λmax of its block of the consistent and of the actual covariance [m²], the mean area of the
#: markers' 3σ ellipses [m²] (of the consistent P) and the RMS of their position errors [m];
#: compared between planners (besides :data:`HEADLINE_METRICS`) when a folder has them.
LANDMARK_METRICS: tuple[str, ...] = (
    "landmark_cov_lambda_max",
    "actual_landmark_cov_lambda_max",
    "landmark_area_3sigma",
    "landmark_err_rms",
)
#: Axis and table labels of the metrics.
METRIC_LABELS: dict[str, str] = {
    "cov_lambda_max": "λmax(P(tf)), consistent",
    "cov_trace": "tr P(tf), consistent",
    "actual_cov_lambda_max": "λmax(P(tf)), actual",
    "actual_cov_trace": "tr P(tf), actual",
    "info_lambda_min": "λmin(P⁻¹(tf)), consistent",
    "nees": "NEES(tf)",
    "energy": "energy",
    "wall_s": "wall time [s]",
    "landmark_cov_lambda_max": "λmax(P_map(tf)) [m²], consistent",
    "actual_landmark_cov_lambda_max": "λmax(P_map(tf)) [m²], actual",
    "landmark_area_3sigma": "mean 3σ ellipse area [m²]",
    "landmark_err_rms": "landmark error, RMS [m]",
}
#: Smallest group (or number of non-zero paired differences) a test or interval is computed for.
MIN_GROUP = 2
BOOTSTRAP_RESAMPLES = 2000
CI_LEVEL = 0.95
#: Two-sided probability mass of the NEES consistency band.
NEES_LEVEL = 0.99
#: Dimension of the robot's pose (x, y, theta): the state of the paper, and of every run that
#: estimates no marker (the expected NEES of a consistent filter). Each run's summary says its
#: own n (``state_dim``: 3 + 2 per estimated marker).
STATE_DIM = 3
#: Probability mass of the per-run NEES band of the augmented-state table: the central
#: ``NEES_RUN_LEVEL`` interval of chi2(n), n the run's state dimension.
NEES_RUN_LEVEL = 0.95
#: Columns of :func:`augmented_table` besides each metric's median and quartiles.
AUGMENTED_COLUMNS: tuple[str, ...] = (
    "planner", "n", "state_dim", "nees_band_low", "nees_band_high", "nees_runs", "nees_inside",
    "nees_fraction",
)
#: Metrics of :func:`augmented_table` in its order: the pose block, the map block, the whole
#: state (the NEES over all n coordinates).
AUGMENTED_METRICS: tuple[str, ...] = (
    "cov_lambda_max", "info_lambda_min", *LANDMARK_METRICS, "nees",
)

#: Columns of ``stats.csv`` (a grid adds ``point`` and the swept parameters in front).
STATS_COLUMNS: tuple[str, ...] = (
    "metric", "a", "b", "n_a", "n_b", "median_a", "median_b", "median_diff", "ci_low", "ci_high",
    "ranksum_z", "ranksum_p", "ranksum_p_holm", "cles", "rank_biserial",
    "n_pairs", "signedrank_stat", "signedrank_p", "signedrank_p_holm",
)

#: Table I of the paper (Fig. 1's runs): q(t_f), q_hat(t_f) [m, rad], e(t_f) [m, rad] as printed
#: (x 1e-3; the paper's e disagrees with q - q_hat in sign and size, see numerics notes), and the
#: eigenvalues of P^-1(t_f). Which covariance the paper scored is unstated; the most plausible one
#: is the consistent covariance (``info_lambda_*`` columns).
PAPER_TABLE1: dict[str, dict[str, float]] = {
    "og": {
        "x": -2.498, "y": -2.86, "theta": -1.058,
        "x_hat": -2.504, "y_hat": -2.874, "theta_hat": -1.059,
        "err_x": -6.3e-3, "err_y": 1.1e-3, "err_theta": -2.7e-3,
        "info_lambda_min": 22.16, "info_lambda_max": 76.47,
    },
    "cre": {
        "x": -2.875, "y": -4.727, "theta": -0.372,
        "x_hat": -2.874, "y_hat": -4.726, "theta_hat": -0.371,
        "err_x": -1.8e-3, "err_y": -1.2e-3, "err_theta": 0.5e-3,
        "info_lambda_min": 62.60, "info_lambda_max": 566.02,
    },
}


def finite(values: ArrayLike) -> FloatArray:
    """The finite entries of ``values`` as a 1-D float array (NaN, inf and None dropped)."""
    numbers = pd.to_numeric(pd.Series(np.ravel(values)), errors="coerce")
    arr: FloatArray = numbers.to_numpy(dtype=float, na_value=np.nan)
    return arr[np.isfinite(arr)]


def holm(pvalues: ArrayLike) -> FloatArray:
    """Holm's step-down adjusted p-values, same shape and order as the input.

    With the m finite p-values sorted ascending, p_(1) <= ... <= p_(m), the adjusted value is
    ``max_{j <= i} min(1, (m - j + 1) p_(j))``. NaN entries stay NaN and do not count in m.

    Parameters
    ----------
    pvalues : array_like, shape (k,)

    Returns
    -------
    ndarray, shape (k,)
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(scaled)
    return out


def cles(a: ArrayLike, b: ArrayLike) -> float:
    """Common-language effect size P(A < B) + 0.5 P(A = B) over all pairs (NaN if a group < 2).

    Counted exactly with sorted searches, O((n_a + n_b) log n_a).
    """
    x, y = np.sort(finite(a)), finite(b)
    if x.size < MIN_GROUP or y.size < MIN_GROUP:
        return float("nan")
    below = np.searchsorted(x, y, side="left")  # per y: number of x < y
    not_above = np.searchsorted(x, y, side="right")  # per y: number of x <= y
    less = float(below.sum())
    ties = float((not_above - below).sum())
    return (less + 0.5 * ties) / (x.size * y.size)


def rank_biserial(a: ArrayLike, b: ArrayLike) -> float:
    """Rank-biserial correlation ``2 * cles(a, b) - 1 = P(A < B) - P(A > B)``, in [-1, 1]."""
    return 2.0 * cles(a, b) - 1.0


@dataclass(frozen=True)
class RankSum:
    """Wilcoxon rank-sum test of two independent groups (see the module conventions)."""

    z: float
    p: float


def ranksum(a: ArrayLike, b: ArrayLike) -> RankSum:
    """Two-sided Wilcoxon rank-sum / Mann-Whitney U test; NaN if a group is smaller than 2."""
    x, y = finite(a), finite(b)
    if x.size < MIN_GROUP or y.size < MIN_GROUP:
        return RankSum(float("nan"), float("nan"))
    z = float(sps.ranksums(x, y).statistic)
    p = float(sps.mannwhitneyu(x, y, alternative="two-sided", method="auto").pvalue)
    return RankSum(z, p)


@dataclass(frozen=True)
class SignedRank:
    """Wilcoxon signed-rank test of paired values (see the module conventions)."""

    n_pairs: int
    stat: float
    p: float


def signed_rank(a: ArrayLike, b: ArrayLike) -> SignedRank:
    """Two-sided signed-rank test of ``a - b`` over pairs where both are finite.

    ``a`` and ``b`` have the same length, element i of each belonging to the same seed.
    ``n_pairs`` counts the finite pairs; zero differences are dropped (``zero_method="wilcox"``),
    and fewer than :data:`MIN_GROUP` non-zero differences give NaN.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired samples differ in shape: {x.shape} vs {y.shape}")
    both = np.isfinite(x) & np.isfinite(y)
    d = x[both] - y[both]
    n_pairs = int(d.size)
    if np.count_nonzero(d) < MIN_GROUP:
        return SignedRank(n_pairs, float("nan"), float("nan"))
    res = sps.wilcoxon(d, zero_method="wilcox", alternative="two-sided", method="auto")
    return SignedRank(n_pairs, float(res.statistic), float(res.pvalue))


def _resampled_medians(x: FloatArray, rng: np.random.Generator, resamples: int) -> FloatArray:
    """Medians of ``resamples`` resamples of ``x`` with replacement (one index array of shape
    (resamples, n) drawn from ``rng``), shape (resamples,)."""
    return np.median(x[rng.integers(0, x.size, size=(resamples, x.size))], axis=1)


def bootstrap_median_diff_ci(
    a: ArrayLike,
    b: ArrayLike,
    resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = CI_LEVEL,
) -> tuple[float, float]:
    """Percentile bootstrap interval of median(a) - median(b); deterministic.

    The groups are resampled independently with replacement, ``resamples`` times, all at once
    (index arrays of shape (resamples, n)), from ``default_rng(SeedSequence(0))``: a first,
    then b.

    Returns
    -------
    (low, high) : floats, NaN if a group is smaller than :data:`MIN_GROUP`.
    """
    x, y = finite(a), finite(b)
    if x.size < MIN_GROUP or y.size < MIN_GROUP:
        return float("nan"), float("nan")
    rng = np.random.default_rng(np.random.SeedSequence(0))
    med_x = _resampled_medians(x, rng, resamples)
    med_y = _resampled_medians(y, rng, resamples)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(med_x - med_y, [tail, 1.0 - tail])
    return float(low), float(high)


def bootstrap_median_ci(
    a: ArrayLike,
    resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = CI_LEVEL,
) -> tuple[float, float]:
    """Percentile bootstrap interval of median(a); deterministic (the scheme and the seed of
    :func:`bootstrap_median_diff_ci`: its interval for ``a`` alone).

    Returns
    -------
    (low, high) : floats, NaN if ``a`` has fewer than :data:`MIN_GROUP` finite values.
    """
    x = finite(a)
    if x.size < MIN_GROUP:
        return float("nan"), float("nan")
    rng = np.random.default_rng(np.random.SeedSequence(0))
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(_resampled_medians(x, rng, resamples), [tail, 1.0 - tail])
    return float(low), float(high)


@dataclass(frozen=True)
class NeesCheck:
    """Mean NEES of n runs against the band of chi2(dim * n) / n (ideal value: dim)."""

    n: int
    mean: float
    low: float
    high: float

    @property
    def within(self) -> bool | None:
        """Whether the mean lies in the band (None without runs)."""
        if self.n == 0:
            return None
        return bool(self.low <= self.mean <= self.high)


def nees_check(values: ArrayLike, dim: int | ArrayLike = STATE_DIM,
               level: float = NEES_LEVEL) -> NeesCheck:
    """NEES consistency check: n * mean(NEES) ~ chi2(dim * n) for a consistent filter.

    Returns the mean of the finite values and the two-sided ``level`` band
    ``[chi2.ppf(tail, dim n) / n, chi2.ppf(1 - tail, dim n) / n]``. ``dim`` is the state
    dimension of every run, or one per value (shape (k,) as ``values``): the sum of independent
    chi2(d_i) is chi2(sum d_i), so the band is that of chi2(sum d_i) / n over the finite values.
    """
    raw = pd.to_numeric(pd.Series(np.ravel(values)), errors="coerce").to_numpy(
        dtype=float, na_value=np.nan)
    dims = np.broadcast_to(np.asarray(dim, dtype=float), raw.shape)
    good = np.isfinite(raw)
    v = raw[good]
    n = int(v.size)
    if n == 0:
        return NeesCheck(0, float("nan"), float("nan"), float("nan"))
    tail = (1.0 - level) / 2.0
    low, high = sps.chi2.ppf([tail, 1.0 - tail], float(dims[good].sum())) / n
    return NeesCheck(n, float(v.mean()), float(low), float(high))


def state_dims(frame: pd.DataFrame) -> FloatArray:
    """Each row's state dimension n, shape (len(frame),): its ``state_dim``, or
    :data:`STATE_DIM` where the column is missing, not finite or below it (a folder written
    before the state could grow)."""
    if "state_dim" not in frame:
        return np.full(len(frame), float(STATE_DIM))
    d = pd.to_numeric(frame["state_dim"], errors="coerce").to_numpy(dtype=float, na_value=np.nan)
    return np.where(np.isfinite(d) & (d >= STATE_DIM), d, float(STATE_DIM))


def has_landmarks(frame: pd.DataFrame) -> bool:
    """True when some run of ``frame`` estimated markers: a state dimension above
    :data:`STATE_DIM` and a finite ``landmark_cov_lambda_max``."""
    if "landmark_cov_lambda_max" not in frame or not len(frame):
        return False
    return bool((state_dims(frame) > STATE_DIM).any()
                and finite(frame["landmark_cov_lambda_max"]).size)


def compared_metrics(frame: pd.DataFrame) -> tuple[str, ...]:
    """The metrics :func:`compare` tests between planners on ``frame``: the headline ones, and
    the map block's (:data:`LANDMARK_METRICS`) when some run estimated markers."""
    return (*HEADLINE_METRICS, *(LANDMARK_METRICS if has_landmarks(frame) else ()))


def described_metrics(frame: pd.DataFrame) -> tuple[str, ...]:
    """The metrics :func:`describe` summarises on ``frame``: :data:`DESCRIBE_METRICS`, and the
    map block's when some run estimated markers (the grid overview's medians)."""
    return (*DESCRIBE_METRICS, *(LANDMARK_METRICS if has_landmarks(frame) else ()))


def nees_in_band(values: ArrayLike, dims: ArrayLike,
                 level: float = NEES_RUN_LEVEL) -> tuple[int, int]:
    """How many single NEES values lie in the central ``level`` interval of chi2(d) of their
    own state dimension d: (inside, finite values).

    Parameters
    ----------
    values : array_like, shape (k,), the runs' NEES(t_f) (non-finite ones are not counted)
    dims : array_like, shape (k,), each run's state dimension
    """
    v = pd.to_numeric(pd.Series(np.ravel(values)), errors="coerce").to_numpy(
        dtype=float, na_value=np.nan)
    d = np.asarray(dims, dtype=float).ravel()
    if v.shape != d.shape:
        raise ValueError(f"NEES values and dimensions differ in shape: {v.shape} vs {d.shape}")
    good = np.isfinite(v) & np.isfinite(d)
    if not good.any():
        return 0, 0
    tail = (1.0 - level) / 2.0
    low, high = sps.chi2.ppf(tail, d[good]), sps.chi2.ppf(1.0 - tail, d[good])
    inside = (v[good] >= low) & (v[good] <= high)
    return int(inside.sum()), int(good.sum())


def median_row(frame: pd.DataFrame, metric: str) -> Any:
    """Index label of the row holding the lower median of ``frame[metric]`` (a real run).

    Ties are broken by the frame's order (sort stably by seed first). Returns None when no value
    is finite.
    """
    values = pd.to_numeric(frame[metric], errors="coerce")
    values = values[np.isfinite(values.to_numpy(dtype=float))]
    if values.empty:
        return None
    ordered = values.sort_values(kind="stable")
    return ordered.index[(len(ordered) - 1) // 2]


def describe(
    frame: pd.DataFrame, planners: Sequence[str], metrics: Sequence[str] = DESCRIBE_METRICS
) -> pd.DataFrame:
    """Median and quartiles of each metric per planner (finite values of the given rows).

    Returns one row per planner: ``planner, n`` (rows of that planner) and, per metric,
    ``<metric>_median, <metric>_q25, <metric>_q75`` (NaN when the metric has no finite value).
    """
    rows: list[dict[str, Any]] = []
    for planner in planners:
        sub = frame[frame["planner"] == planner]
        row: dict[str, Any] = {"planner": planner, "n": int(len(sub))}
        for metric in metrics:
            v = finite(sub[metric]) if metric in sub else np.empty(0)
            q25, med, q75 = np.quantile(v, [0.25, 0.5, 0.75]) if v.size else (np.nan,) * 3
            row[f"{metric}_median"] = float(med)
            row[f"{metric}_q25"] = float(q25)
            row[f"{metric}_q75"] = float(q75)
        rows.append(row)
    return pd.DataFrame(rows)


#: Columns of :func:`preplanning_table`.
PREPLANNING_COLUMNS = (
    "planner", "n", "preplanners", "preplan_value", "optimum_value", "gap_median", "gap_q25",
    "gap_q75", "gap_max", "distinct_median", "distinct_min", "distinct_max",
)


def preplanning_table(frame: pd.DataFrame, planners: Sequence[str]) -> pd.DataFrame:
    """Per planner with an information measure: which pre-planner produced the runs' paths,
    the medians of J at t0 of the pre-plan and of the offline optimum, the quartiles and maximum
    of the gap 1 - J_preplan / J_optimum, and the spread of the number of distinct local optima.

    Planners without a finite ``preplan_value`` (random) are left out; an empty table when no
    run has one (a folder written before pre-planning was recorded).
    """
    rows: list[dict[str, Any]] = []
    for planner in planners:
        sub = frame[frame["planner"] == planner]
        if "preplan_value" not in sub or not finite(sub["preplan_value"]).size:
            continue
        used = sub["preplan"].astype(str).value_counts() if "preplan" in sub else pd.Series()
        gap = finite(sub["preplan_gap"]) if "preplan_gap" in sub else np.empty(0)
        distinct = finite(sub["optimum_distinct"]) if "optimum_distinct" in sub else np.empty(0)
        q25, med, q75 = np.quantile(gap, [0.25, 0.5, 0.75]) if gap.size else (np.nan,) * 3
        rows.append({
            "planner": planner, "n": int(len(sub)),
            "preplanners": ", ".join(f"{k} {v}" for k, v in used.items()),
            "preplan_value": float(np.median(finite(sub["preplan_value"]))),
            "optimum_value": (float(np.median(finite(sub["optimum_value"])))
                              if finite(sub.get("optimum_value", pd.Series(dtype=float))).size
                              else math.nan),
            "gap_median": float(med), "gap_q25": float(q25), "gap_q75": float(q75),
            "gap_max": float(gap.max()) if gap.size else math.nan,
            "distinct_median": float(np.median(distinct)) if distinct.size else math.nan,
            "distinct_min": float(distinct.min()) if distinct.size else math.nan,
            "distinct_max": float(distinct.max()) if distinct.size else math.nan,
        })
    return pd.DataFrame(rows, columns=list(PREPLANNING_COLUMNS))


def _common_dim(dims: FloatArray) -> float:
    """The state dimension all of ``dims`` share; NaN when they differ or there is none."""
    unique = np.unique(dims)
    return float(unique[0]) if unique.size == 1 else float("nan")


def _nees_values(runs: pd.DataFrame) -> FloatArray:
    """The runs' NEES (NaN where missing or not a number), shape (len(runs),)."""
    if "nees" not in runs:
        return np.full(len(runs), np.nan)
    values: FloatArray = pd.to_numeric(runs["nees"], errors="coerce").to_numpy(
        float, na_value=np.nan)
    return values


def nees_table(frame: pd.DataFrame, planners: Sequence[str]) -> pd.DataFrame:
    """:func:`nees_check` per planner, each run at its own state dimension (``state_dim``,
    :func:`state_dims`): ``planner, n, dim, nees_mean, band_low, band_high, within``; ``dim`` is
    the planner's runs' common n (NaN if they differ or it has no run with a NEES)."""
    rows = []
    for planner in planners:
        sub = frame[frame["planner"] == planner]
        values = _nees_values(sub)
        dims = state_dims(sub)
        check = nees_check(values, dims)
        rows.append({"planner": planner, "n": check.n,
                     "dim": _common_dim(dims[np.isfinite(values)]), "nees_mean": check.mean,
                     "band_low": check.low, "band_high": check.high, "within": check.within})
    return pd.DataFrame(rows, columns=["planner", "n", "dim", "nees_mean", "band_low",
                                       "band_high", "within"])


def augmented_table(frame: pd.DataFrame, planners: Sequence[str]) -> pd.DataFrame:
    """The state's blocks per planner, for runs that estimate markers (empty without them).

    One row per planner: ``planner, n`` (its runs), ``state_dim`` (their common n, NaN if they
    differ), the median and quartiles of each of :data:`AUGMENTED_METRICS` (the pose block's
    λmax(P) and λmin(P⁻¹), the map block's λmax of the consistent and of the actual P [m²],
    mean 3σ ellipse area [m²] and error RMS [m], the NEES over all n coordinates; columns as
    :func:`describe`'s), and the per-run
    NEES check: the central :data:`NEES_RUN_LEVEL` interval of chi2(n) (``nees_band_low``,
    ``nees_band_high``: NaN when the dimensions differ), how many runs have a finite NEES
    (``nees_runs``), how many of those lie in the interval of their own n (``nees_inside``) and
    the fraction (``nees_fraction``; a consistent filter puts about ``NEES_RUN_LEVEL`` there).
    """
    if not has_landmarks(frame):
        return pd.DataFrame()
    desc = describe(frame, planners, AUGMENTED_METRICS).set_index("planner")
    tail = (1.0 - NEES_RUN_LEVEL) / 2.0
    rows = []
    for planner in planners:
        sub = frame[frame["planner"] == planner]
        values = _nees_values(sub)
        dims = state_dims(sub)
        dim = _common_dim(dims)
        inside, counted = nees_in_band(values, dims)
        low, high = ((float(sps.chi2.ppf(tail, dim)), float(sps.chi2.ppf(1.0 - tail, dim)))
                     if math.isfinite(dim) else (math.nan, math.nan))
        row: dict[str, Any] = {
            "planner": planner, "n": int(len(sub)), "state_dim": dim, "nees_band_low": low,
            "nees_band_high": high, "nees_runs": counted, "nees_inside": inside,
            "nees_fraction": inside / counted if counted else math.nan}
        row.update({str(k): v for k, v in desc.loc[planner].drop("n").items()})
        rows.append(row)
    metric_columns = [f"{m}_{q}" for m in AUGMENTED_METRICS for q in ("median", "q25", "q75")]
    return pd.DataFrame(rows, columns=[*AUGMENTED_COLUMNS, *metric_columns])


def _median(v: FloatArray) -> float:
    return float(np.median(v)) if v.size else float("nan")


def compare_pair(a: pd.DataFrame, b: pd.DataFrame, metric: str) -> dict[str, Any]:
    """Every statistic of one (metric, a, b) row, Holm columns excluded.

    ``a`` and ``b`` are the ok runs of two planners (columns ``seed`` and ``metric``).
    """
    va, vb = finite(a[metric]), finite(b[metric])
    med_a, med_b = _median(va), _median(vb)
    low, high = bootstrap_median_diff_ci(va, vb)
    rs = ranksum(va, vb)
    paired = a[["seed", metric]].merge(b[["seed", metric]], on="seed", suffixes=("_a", "_b"))
    sr = signed_rank(pd.to_numeric(paired[f"{metric}_a"], errors="coerce").to_numpy(float),
                     pd.to_numeric(paired[f"{metric}_b"], errors="coerce").to_numpy(float))
    return {
        "n_a": int(va.size), "n_b": int(vb.size),
        "median_a": med_a, "median_b": med_b, "median_diff": med_a - med_b,
        "ci_low": low, "ci_high": high,
        "ranksum_z": rs.z, "ranksum_p": rs.p,
        "cles": cles(va, vb), "rank_biserial": rank_biserial(va, vb),
        "n_pairs": sr.n_pairs, "signedrank_stat": sr.stat, "signedrank_p": sr.p,
    }


def compare(
    frame: pd.DataFrame, planners: Sequence[str], metrics: Sequence[str] = HEADLINE_METRICS
) -> pd.DataFrame:
    """One row per (metric, a, b) for every pair a before b in ``planners``; Holm columns NaN.

    ``frame`` holds the ok runs of one grid point (columns ``planner``, ``seed`` and the metrics).
    Apply :func:`apply_holm` to the table of the whole report.
    """
    rows = []
    for metric in metrics:
        for pa, pb in combinations(planners, 2):
            row = {"metric": metric, "a": pa, "b": pb}
            row.update(compare_pair(frame[frame["planner"] == pa],
                                    frame[frame["planner"] == pb], metric))
            rows.append(row)
    table = pd.DataFrame(rows, columns=list(STATS_COLUMNS))
    return table.astype({"ranksum_p_holm": float, "signedrank_p_holm": float})


def apply_holm(table: pd.DataFrame) -> pd.DataFrame:
    """Fill ``ranksum_p_holm`` and ``signedrank_p_holm``, each test kind as one family."""
    out = table.copy()
    out["ranksum_p_holm"] = holm(out["ranksum_p"].to_numpy(dtype=float))
    out["signedrank_p_holm"] = holm(out["signedrank_p"].to_numpy(dtype=float))
    return out

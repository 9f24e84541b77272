"""The ablation: paired contrasts that separate the effects behind CRE's advantage over OG.

CRE and OG differ in two ways at once: CRE models the process noise in its objective, and it
measures information about the *final* state, where OG (the observability Gramian) measures it
about the state at the planning time. OG's filter also ignores V. A folder that runs CRE, CG
(CRE's measure without process noise, :mod:`sensectl.planners.cg`), OG with both filters
(``planner.og_models_actuation_noise``) and random, each with and without online re-planning
(``planner.replan``), separates them (:data:`CONTRASTS`):

=====================================  ==================================================
contrast                               arms (A - B)
=====================================  ==================================================
process noise in the objective         CRE - CG (both filters model V)
final-state vs current-state measure   CG - OG with a V-aware filter (no process noise in
                                       either objective)
the V-blind filter                     OG - OG with a V-aware filter (one objective)
online re-planning, per planner        replan on - replan off
=====================================  ==================================================

Every contrast pairs the two arms' runs by seed (common random numbers: the same initial path
and noise); per metric it reports the median of the paired differences A - B, its percentile
bootstrap interval (pairs resampled; ``SeedSequence(0)``), and the two-sided Wilcoxon
signed-rank p, Holm-adjusted over the whole table. Pure functions on a summary DataFrame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from sensectl.core.types import FloatArray
from sensectl.report.stats import BOOTSTRAP_RESAMPLES, CI_LEVEL, MIN_GROUP, holm, signed_rank

REPLAN = "planner.replan"
OG_VAWARE = "planner.og_models_actuation_noise"
#: Metrics of the ablation: (summary column or derived name, label).
METRICS: tuple[tuple[str, str], ...] = (
    ("info_lambda_min", "λmin(P⁻¹(t_f)), consistent"),
    ("actual_info_lambda_min", "λmin(P⁻¹(t_f)), actual"),
    ("cov_lambda_max", "λmax(P(t_f)) [m², rad²], consistent"),
    ("actual_cov_lambda_max", "λmax(P(t_f)) [m², rad²], actual"),
)
#: The metrics that score the filter actually run; they differ from the consistent ones only
#: for OG's V-blind filter, so a contrast without that arm omits them.
ACTUAL = frozenset({"actual_info_lambda_min", "actual_cov_lambda_max"})
COLUMNS = ("contrast", "a", "b", "metric", "n_pairs", "median_diff", "ci_low", "ci_high",
           "signedrank_p", "signedrank_p_holm")


@dataclass(frozen=True)
class Arm:
    """One arm of a contrast: a planner at fixed values of the grid parameters."""

    label: str
    planner: str
    values: Mapping[str, Any]  # grid parameter -> value (a parameter missing from the folder
    #                            must take its default: see :func:`_select`)


DEFAULTS: dict[str, Any] = {REPLAN: True, OG_VAWARE: False}


def _arm(planner: str, replan: bool = True, vaware: bool = False) -> Arm:
    name = {"cre": "CRE", "cg": "CG", "og": "OG", "random": "random"}.get(planner, planner)
    if planner == "og":
        name += " (V-aware filter)" if vaware else " (V-blind filter)"
    if not replan:
        name += ", no re-planning"
    return Arm(name, planner, {REPLAN: replan, OG_VAWARE: vaware})


#: The contrasts, in reading order: (what it isolates, arm A, arm B).
CONTRASTS: tuple[tuple[str, Arm, Arm], ...] = (
    ("process noise in the objective", _arm("cre"), _arm("cg")),
    ("final-state vs current-state information", _arm("cg"), _arm("og", vaware=True)),
    ("the V-blind filter", _arm("og"), _arm("og", vaware=True)),
    *(("online re-planning", _arm(p, True, v), _arm(p, False, v))
      for p, v in (("cre", False), ("cg", False), ("og", False), ("og", True),
                   ("random", False))),
)


def with_derived(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with ``actual_info_lambda_min`` = 1 / ``actual_cov_lambda_max``."""
    out = frame.copy()
    if "actual_cov_lambda_max" in out:
        out["actual_info_lambda_min"] = 1.0 / pd.to_numeric(out["actual_cov_lambda_max"])
    return out


def _select(frame: pd.DataFrame, arm: Arm) -> pd.DataFrame | None:
    """The arm's runs as a seed-indexed frame, or None when the folder has none.

    A parameter that is not a grid column of the folder has its default for every run; an arm
    that asks for another value is then absent.
    """
    rows = frame["planner"] == arm.planner
    for param, value in arm.values.items():
        if param in frame.columns:
            rows &= frame[param].astype(object).map(_as_bool) == value
        elif value != DEFAULTS[param]:
            return None
    sub = frame[rows]
    if sub.empty or sub["seed"].duplicated().any():
        return None
    return sub.set_index("seed")


def _blind_filter(arm: Arm) -> bool:
    """Whether the arm runs a filter that ignores V (OG's V-blind EKF)."""
    return arm.planner == "og" and not arm.values.get(OG_VAWARE, DEFAULTS[OG_VAWARE])


def _as_bool(value: Any) -> Any:
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    return bool(value) if isinstance(value, (bool, np.bool_)) else value


def paired_median_ci(
    d: FloatArray, resamples: int = BOOTSTRAP_RESAMPLES, level: float = CI_LEVEL
) -> tuple[float, float]:
    """Percentile bootstrap interval of the median of paired differences ``d`` (pairs
    resampled with replacement, ``default_rng(SeedSequence(0))``); NaN for fewer than
    :data:`~sensectl.report.stats.MIN_GROUP` pairs."""
    if d.size < MIN_GROUP:
        return float("nan"), float("nan")
    rng = np.random.default_rng(np.random.SeedSequence(0))
    medians = np.median(d[rng.integers(0, d.size, size=(resamples, d.size))], axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(medians, [tail, 1.0 - tail])
    return float(low), float(high)


def ablation_table(
    frame: pd.DataFrame,
    contrasts: Sequence[tuple[str, Arm, Arm]] = CONTRASTS,
    metrics: Sequence[tuple[str, str]] = METRICS,
) -> pd.DataFrame:
    """The ablation table of the ok runs in ``frame`` (columns :data:`COLUMNS`).

    A contrast appears when the folder holds both arms (runs of each planner at the asked grid
    values); its rows pair the seeds both arms have, one row per metric (the "actual" metrics
    only when an arm runs OG's V-blind filter). Empty when no contrast is possible.
    """
    data = with_derived(frame)
    rows: list[dict[str, Any]] = []
    for what, arm_a, arm_b in contrasts:
        a, b = _select(data, arm_a), _select(data, arm_b)
        if a is None or b is None:
            continue
        seeds = a.index.intersection(b.index)
        blind = _blind_filter(arm_a) or _blind_filter(arm_b)
        for metric, label in metrics:
            if metric not in a or metric not in b or (metric in ACTUAL and not blind):
                continue
            x = pd.to_numeric(a.loc[seeds, metric]).to_numpy(float)
            y = pd.to_numeric(b.loc[seeds, metric]).to_numpy(float)
            both = np.isfinite(x) & np.isfinite(y)
            d = x[both] - y[both]
            low, high = paired_median_ci(d)
            rows.append({
                "contrast": what, "a": arm_a.label, "b": arm_b.label, "metric": label,
                "n_pairs": int(d.size), "median_diff": float(np.median(d)) if d.size else np.nan,
                "ci_low": low, "ci_high": high, "signedrank_p": signed_rank(x, y).p,
            })
    table = pd.DataFrame(rows, columns=list(COLUMNS[:-1]))
    table["signedrank_p_holm"] = holm(table["signedrank_p"].to_numpy(float))
    return table

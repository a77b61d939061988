"""Agreement and objective-vs-subjective statistics of an evaluation panel's 1–7 scores.

Pure functions on numpy arrays; :mod:`backend.services.analysis.agreement` applies them to a
session's score matrix.

A *rating matrix* has one row per *item* (a variant × condition × indicator cell) and one column
per *rater* (evaluator); a missing score is NaN. How each statistic treats missing scores:

- **ICC(2,1), ICC(2,k)** and **Kendall's W** need a complete, balanced matrix: they use the
  *complete cases* only, i.e. the items every included rater scored (:func:`complete_items`).
- **Krippendorff's alpha** (ordinal) uses every *pairable* value: items with at least two
  scores, whoever gave them (the ``krippendorff`` package's coincidence matrix).
- **Rater-vs-rest** correlations are *pairwise*: each rater's scored items against the mean of
  the other raters who scored the same item.

ICC follows Shrout & Fleiss (1979) case 2 (two-way random effects, absolute agreement; McGraw &
Wong's ICC(A,1)/ICC(A,k)) from the two-way ANOVA mean squares, with the F-based confidence
interval of McGraw & Wong (1996, Table 7, Satterthwaite degrees of freedom); the interval of
ICC(2,k) is the Spearman–Brown step-up of ICC(2,1)'s bounds. Kendall's W is corrected for ties
(1–7 scores tie a lot) with its chi-square test; correlations are Spearman's (``scipy.stats``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import krippendorff
import numpy as np
from scipy import stats as sps

from backend.services.cells import CONFIDENCE
from sim_core.conditions import SCALE

DEFAULT_OUTLIER_THRESHOLD = 0.5
"""Rater-vs-rest Spearman correlation below which a rater is flagged as a possible outlier."""

ORDINAL_DOMAIN = tuple(range(SCALE.minimum, SCALE.maximum + 1))

# --- matrices -----------------------------------------------------------------------------


def complete_items(matrix: np.ndarray) -> np.ndarray:
    """The rows of ``matrix`` (items × raters) without any missing (NaN) score."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim != 2:
        raise ValueError("a rating matrix must be 2-D (items × raters)")
    return m[~np.isnan(m).any(axis=1)]


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


# --- the largest complete subset of raters ------------------------------------------------

LARGEST_COMPLETE_RULE = (
    "evaluators without any score are left out; then, one at a time, the evaluator whose "
    "leaving out most enlarges the complete block (complete items × evaluators, the scores "
    "ICC and Kendall's W use) is left out, as long as that enlarges it and at least two "
    "evaluators remain (a tie goes to the evaluator with fewer scores, then the later one)"
)
"""The default choice of the evaluators the agreement statistics use, in words."""


@dataclass(frozen=True)
class RaterChoice:
    """Columns kept, and each column left out with why (``no_scores`` or the block sizes)."""

    kept: list[int]
    no_scores: list[int]
    dropped: list[tuple[int, int, int]]
    """(column, complete items before, complete items after) in the order left out"""


def largest_complete_raters(matrix: np.ndarray) -> RaterChoice:
    """The raters (columns) of ``matrix`` by :data:`LARGEST_COMPLETE_RULE`."""
    x = np.asarray(matrix, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError("a rating matrix must be 2-D (items × raters)")
    present = ~np.isnan(x)
    counts = present.sum(axis=0)
    no_scores = [j for j in range(x.shape[1]) if counts[j] == 0]
    kept = [j for j in range(x.shape[1]) if counts[j] > 0]
    dropped: list[tuple[int, int, int]] = []
    while len(kept) > 2:
        complete = int(present[:, kept].all(axis=1).sum())
        if complete == x.shape[0]:
            break
        best: tuple[int, int, int, int] | None = None  # (block, -scores, column, complete)
        for j in kept:
            rest = [c for c in kept if c != j]
            after = int(present[:, rest].all(axis=1).sum())
            candidate = (after * len(rest), -int(counts[j]), j, after)
            if best is None or candidate[:3] > best[:3]:
                best = candidate
        assert best is not None
        if best[0] <= complete * len(kept):
            break
        kept.remove(best[2])
        dropped.append((best[2], complete, best[3]))
    return RaterChoice(kept=kept, no_scores=no_scores, dropped=dropped)


# --- intraclass correlation ---------------------------------------------------------------


@dataclass(frozen=True)
class MeanSquares:
    """Two-way ANOVA without replication of an n items × k raters matrix."""

    n: int
    k: int
    ms_rows: float
    ms_columns: float
    ms_error: float


def mean_squares(matrix: np.ndarray) -> MeanSquares:
    """Mean squares of items (rows), raters (columns) and residual of a complete matrix."""
    x = np.asarray(matrix, dtype=np.float64)
    n, k = x.shape
    if n < 2 or k < 2:
        raise ValueError(f"need at least 2 items and 2 raters, got {n} × {k}")
    if np.isnan(x).any():
        raise ValueError("the matrix has missing scores; use complete_items() first")
    grand = x.mean()
    ss_rows = k * float(np.sum((x.mean(axis=1) - grand) ** 2))
    ss_columns = n * float(np.sum((x.mean(axis=0) - grand) ** 2))
    ss_error = float(np.sum((x - grand) ** 2)) - ss_rows - ss_columns
    return MeanSquares(
        n=n,
        k=k,
        ms_rows=ss_rows / (n - 1),
        ms_columns=ss_columns / (k - 1),
        ms_error=max(ss_error, 0.0) / ((n - 1) * (k - 1)),
    )


@dataclass(frozen=True)
class ICC:
    """An intraclass correlation with its confidence interval and F test (H0: ICC = 0)."""

    kind: str
    value: float
    ci_low: float | None
    ci_high: float | None
    f: float | None
    df1: int
    df2: int
    p: float | None


def icc2(matrix: np.ndarray, confidence: float = CONFIDENCE) -> tuple[ICC, ICC] | None:
    """ICC(2,1) and ICC(2,k) of a complete items × raters matrix, or None if undefined.

    Undefined: fewer than 2 items or raters, or no variance at all (every score equal).
    """
    x = np.asarray(matrix, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 2:
        return None
    ms = mean_squares(x)
    n, k, msr, msc, mse = ms.n, ms.k, ms.ms_rows, ms.ms_columns, ms.ms_error
    denominator_single = msr + (k - 1) * mse + k * (msc - mse) / n
    if denominator_single <= 0.0 or msr + (msc - mse) / n <= 0.0:
        return None
    single = (msr - mse) / denominator_single
    average = (msr - mse) / (msr + (msc - mse) / n)
    df1, df2 = n - 1, (n - 1) * (k - 1)
    alpha = 1.0 - confidence
    f_obs = msr / mse if mse > 0.0 else math.inf
    p = float(sps.f.sf(f_obs, df1, df2)) if math.isfinite(f_obs) else 0.0
    low = high = None
    if mse > 0.0 and single < 1.0:
        # McGraw & Wong (1996), case 2A: Satterthwaite df of the denominator's mean squares.
        a = k * single / (n * (1.0 - single))
        b = 1.0 + k * single * (n - 1) / (n * (1.0 - single))
        v = (a * msc + b * mse) ** 2 / ((a * msc) ** 2 / (k - 1) + (b * mse) ** 2 / df2)
        f_low = float(sps.f.ppf(1.0 - alpha / 2.0, df1, v))
        f_high = float(sps.f.ppf(1.0 - alpha / 2.0, v, df1))
        c = k * msc + (k * n - k - n) * mse
        low = n * (msr - f_low * mse) / (f_low * c + n * msr)
        high = n * (f_high * msr - mse) / (c + n * f_high * msr)

    def step_up(r: float | None) -> float | None:
        return None if r is None else k * r / (1.0 + (k - 1) * r)

    f_value = _finite_or_none(f_obs)
    return (
        ICC("ICC(2,1)", single, low, high, f_value, df1, df2, p),
        ICC("ICC(2,k)", average, step_up(low), step_up(high), f_value, df1, df2, p),
    )


# --- Kendall's W --------------------------------------------------------------------------


@dataclass(frozen=True)
class KendallW:
    """Kendall's coefficient of concordance (tie-corrected) with its chi-square test."""

    w: float
    chi2: float
    df: int
    p: float


def kendall_w(matrix: np.ndarray) -> KendallW | None:
    """Kendall's W of a complete items × raters matrix (each rater ranks the items).

    W = 12·S / (m²(n³ − n) − m·Σt(t³ − t)) with S the squared deviations of the items' rank
    sums, m raters, n items and t the sizes of tied groups within each rater's scores;
    chi² = m(n − 1)W on n − 1 degrees of freedom. None when undefined (n < 2, m < 2, or every
    rater gave one score to all items).
    """
    x = np.asarray(matrix, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 2:
        return None
    n, m = x.shape
    ranks = np.column_stack([sps.rankdata(x[:, j]) for j in range(m)])
    rank_sums = ranks.sum(axis=1)
    s = float(np.sum((rank_sums - rank_sums.mean()) ** 2))
    ties = 0.0
    for j in range(m):
        _, counts = np.unique(x[:, j], return_counts=True)
        ties += float(np.sum(counts.astype(np.float64) ** 3 - counts))
    denominator = m**2 * (n**3 - n) - m * ties
    if denominator <= 0.0:
        return None
    w = 12.0 * s / denominator
    chi2 = m * (n - 1) * w
    return KendallW(w=w, chi2=chi2, df=n - 1, p=float(sps.chi2.sf(chi2, n - 1)))


# --- Krippendorff's alpha -----------------------------------------------------------------


def krippendorff_ordinal(matrix: np.ndarray) -> float | None:
    """Krippendorff's alpha, ordinal metric on the 1–7 scale, of items × raters (NaN missing).

    Uses every pairable value; None when fewer than two pairable values or no variation. A
    rater's value may be the mean of their replicates (3.5, 4.33…): such values join the
    ordinal domain between the scale's points, in their order.
    """
    x = np.asarray(matrix, dtype=np.float64)
    if x.ndim != 2 or x.size == 0:
        return None
    pairable = np.sum(~np.isnan(x), axis=1) >= 2
    values = x[pairable]
    values = values[~np.isnan(values)]
    if values.size < 2 or np.unique(values).size < 2:
        return None
    present = np.unique(x[~np.isnan(x)])
    domain = (
        ORDINAL_DOMAIN
        if np.isin(present, ORDINAL_DOMAIN).all()
        else np.union1d(np.asarray(ORDINAL_DOMAIN, dtype=np.float64), present).tolist()
    )
    alpha = krippendorff.alpha(
        reliability_data=x.T, level_of_measurement="ordinal", value_domain=domain
    )
    return _finite_or_none(float(alpha))


# --- correlations -------------------------------------------------------------------------


@dataclass(frozen=True)
class Correlation:
    """Spearman's rank correlation of n pairs (None where undefined: n < 3 or a constant)."""

    rho: float | None
    p: float | None
    n: int


def spearman(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> Correlation:
    """Spearman's rho and its two-sided p (``scipy.stats.spearmanr``) of paired finite values."""
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError("x and y must be 1-D arrays of equal length")
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    n = int(a.size)
    if n < 3 or np.ptp(a) == 0.0 or np.ptp(b) == 0.0:
        return Correlation(None, None, n)
    result = sps.spearmanr(a, b)
    return Correlation(
        _finite_or_none(float(result.statistic)), _finite_or_none(float(result.pvalue)), n
    )


def rater_vs_rest(matrix: np.ndarray) -> list[Correlation]:
    """Per rater (column): Spearman of their scores with the mean of the other raters' scores.

    Pairwise: an item counts for a rater when the rater and at least one other rater scored it.
    """
    x = np.asarray(matrix, dtype=np.float64)
    present = ~np.isnan(x)
    totals = np.where(present, x, 0.0).sum(axis=1)
    counts = present.sum(axis=1)
    out = []
    for j in range(x.shape[1]):
        others = counts - present[:, j]
        rest_sum = totals - np.where(present[:, j], x[:, j], 0.0)
        usable = present[:, j] & (others > 0)
        rest = rest_sum[usable] / others[usable]
        out.append(spearman(x[usable, j], rest))
    return out


def flag_outlier(correlation: Correlation, threshold: float) -> bool:
    """A rater whose rater-vs-rest rho is below ``threshold`` (undefined rho is not flagged)."""
    return correlation.rho is not None and correlation.rho < threshold


# --- summary per item group ---------------------------------------------------------------


@dataclass(frozen=True)
class AgreementSummary:
    """Agreement of one group of items (a category or the whole session)."""

    items_total: int
    items_complete: int
    raters: int
    icc_single: ICC | None
    icc_average: ICC | None
    kendall: KendallW | None
    alpha_ordinal: float | None
    alpha_pairable_items: int


def agreement(matrix: np.ndarray, confidence: float = CONFIDENCE) -> AgreementSummary:
    """ICC(2,1)/(2,k) and Kendall's W on the complete items, alpha on all pairable values."""
    x = np.asarray(matrix, dtype=np.float64)
    complete = complete_items(x) if x.size else np.empty((0, x.shape[1] if x.ndim == 2 else 0))
    iccs = icc2(complete, confidence) if complete.shape[0] >= 2 else None
    pairable = int(np.sum(np.sum(~np.isnan(x), axis=1) >= 2)) if x.size else 0
    return AgreementSummary(
        items_total=int(x.shape[0]) if x.ndim == 2 else 0,
        items_complete=int(complete.shape[0]),
        raters=int(x.shape[1]) if x.ndim == 2 else 0,
        icc_single=iccs[0] if iccs else None,
        icc_average=iccs[1] if iccs else None,
        kendall=kendall_w(complete),
        alpha_ordinal=krippendorff_ordinal(x),
        alpha_pairable_items=pairable,
    )

"""The agreement statistics against independent implementations and hand-checkable cases.

ICC: pingouin's ``intraclass_corr`` (ICC(A,1)/ICC(A,k) are Shrout & Fleiss' ICC(2,1)/(2,k)),
with the CI recomputed here by pingouin's own formula (it reports the CI rounded to 2
decimals), and Shrout & Fleiss' (1979) published Table 2 example. Kendall's W: pingouin's
``friedman`` (tie-corrected W) and textbook cases. Krippendorff's alpha: an independent
coincidence-matrix implementation below and Krippendorff's published example. Correlations:
rank-then-Pearson with numpy and pandas.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats as sps

from backend.services import statistics as an
from backend.services.analysis import report

# Shrout & Fleiss (1979), Table 2: 6 targets × 4 judges; ICC(2,1) = 0.29, ICC(2,k) = 0.62.
SHROUT_FLEISS = np.array(
    [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]],
    dtype=float,
)

# Krippendorff (2011), "Computing Krippendorff's alpha-reliability", example C: 4 observers ×
# 12 units, values 1-5, NaN missing. Published: ordinal alpha = 0.815 (nominal 0.743).
KRIPPENDORFF_EXAMPLE = np.array(
    [
        [1, 2, 3, 3, 2, 1, 4, 1, 2, np.nan, np.nan, np.nan],
        [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, np.nan, 3],
        [np.nan, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, np.nan],
        [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, np.nan],
    ]
).T  # items × raters


def _icc2(matrix: np.ndarray) -> tuple[an.ICC, an.ICC]:
    """ICC(2,1) and ICC(2,k) of a matrix they are defined for."""
    iccs = an.icc2(matrix)
    assert iccs is not None
    return iccs


def _kendall_w(matrix: np.ndarray) -> an.KendallW:
    """Kendall's W of a matrix it is defined for."""
    w = an.kendall_w(matrix)
    assert w is not None
    return w


def _panel(seed: int, items: int = 30, raters: int = 8) -> np.ndarray:
    rng = np.random.default_rng(seed)
    truth = rng.integers(2, 7, size=items)
    bias = rng.integers(-1, 2, size=raters)
    noise = rng.integers(-1, 2, size=(items, raters))
    return np.clip(truth[:, None] + bias[None, :] + noise, 1, 7).astype(float)


def _long(matrix: np.ndarray) -> pd.DataFrame:
    n, k = matrix.shape
    return pd.DataFrame(
        [(i, j, matrix[i, j]) for i in range(n) for j in range(k)],
        columns=["target", "rater", "score"],
    )


def _pingouin_icc2_ci(matrix: np.ndarray, alpha: float = 0.05) -> tuple[float, float]:
    """pingouin's ICC2 confidence interval formula, unrounded (an independent form of it)."""
    table = pg.intraclass_corr(_long(matrix), "target", "rater", "score").set_index("Type")
    n, k = matrix.shape
    aov = pg.anova(dv="score", between=["target", "rater"], data=_long(matrix), ss_type=2)
    msb, msj, mse = aov.at[0, "MS"], aov.at[1, "MS"], aov.at[2, "MS"]
    icc = table.at["ICC(A,1)", "ICC"]
    fj = msj / mse
    vn = (k - 1) * (n - 1) * (k * icc * fj + n * (1 + (k - 1) * icc) - k * icc) ** 2
    vd = (n - 1) * (k * icc * fj) ** 2 + (n * (1 + (k - 1) * icc) - k * icc) ** 2
    v = vn / vd
    f_upper = sps.f.ppf(1 - alpha / 2, n - 1, v)
    f_lower = sps.f.ppf(1 - alpha / 2, v, n - 1)
    low = n * (msb - f_upper * mse) / (f_upper * (k * msj + (k * n - k - n) * mse) + n * msb)
    high = n * (f_lower * msb - mse) / (k * msj + (k * n - k - n) * mse + n * f_lower * msb)
    return float(low), float(high)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_icc_matches_pingouin(seed: int) -> None:
    matrix = _panel(seed)
    single, average = _icc2(matrix)
    table = pg.intraclass_corr(_long(matrix), "target", "rater", "score").set_index("Type")
    assert single.value == pytest.approx(table.at["ICC(A,1)", "ICC"], abs=1e-12)
    assert average.value == pytest.approx(table.at["ICC(A,k)", "ICC"], abs=1e-12)
    assert single.f == pytest.approx(table.at["ICC(A,1)", "F"], rel=1e-12)
    assert single.p == pytest.approx(table.at["ICC(A,1)", "pval"], rel=1e-9, abs=1e-300)
    low, high = _pingouin_icc2_ci(matrix)
    assert (single.ci_low, single.ci_high) == pytest.approx((low, high), abs=1e-9)
    rounded = table.at["ICC(A,k)", "CI95"]
    assert average.ci_low == pytest.approx(rounded[0], abs=0.005)
    assert average.ci_high == pytest.approx(rounded[1], abs=0.005)


def test_icc_shrout_fleiss_published_example() -> None:
    single, average = _icc2(SHROUT_FLEISS)
    assert round(single.value, 2) == 0.29
    assert round(average.value, 2) == 0.62
    assert single.ci_low is not None and single.ci_high is not None
    assert single.ci_low < single.value < single.ci_high
    assert average.ci_low == pytest.approx(4 * single.ci_low / (1 + 3 * single.ci_low))


def test_icc_hand_cases() -> None:
    # Perfect agreement with item variance: ICC = 1 (no residual, no interval).
    perfect = np.array([[1, 1, 1], [4, 4, 4], [7, 7, 7]], dtype=float)
    single, average = _icc2(perfect)
    assert single.value == 1.0 and average.value == 1.0 and single.ci_low is None
    # Two items, two raters by hand: grand mean 2.75, row means 1.5 and 4, column means 2.5
    # and 3 -> MSR = 6.25, MSC = 0.25, MSE = 6.75 - 6.25 - 0.25 = 0.25;
    # ICC(2,1) = (6.25 - 0.25) / (6.25 + 0.25 + 2 · 0 / 2) = 12/13, ICC(2,k) = 6 / 6.25.
    x = np.array([[1, 2], [4, 4]], dtype=float)
    ms = an.mean_squares(x)
    assert (ms.ms_rows, ms.ms_columns, ms.ms_error) == pytest.approx((6.25, 0.25, 0.25))
    single, average = _icc2(x)
    assert single.value == pytest.approx(12 / 13)
    assert average.value == pytest.approx(6.0 / 6.25)
    # Undefined cases.
    assert an.icc2(np.full((4, 3), 5.0)) is None
    assert an.icc2(np.array([[1.0, 2.0]])) is None
    with pytest.raises(ValueError, match="missing"):
        an.mean_squares(np.array([[1.0, np.nan], [2.0, 3.0]]))


@pytest.mark.parametrize("seed", [4, 5])
def test_kendall_w_matches_pingouin_friedman(seed: int) -> None:
    matrix = _panel(seed, items=12, raters=6)
    ours = an.kendall_w(matrix)
    assert ours is not None
    long = pd.DataFrame(
        [(j, i, matrix[i, j]) for i in range(matrix.shape[0]) for j in range(matrix.shape[1])],
        columns=["rater", "item", "score"],
    )
    theirs = pg.friedman(long, dv="score", within="item", subject="rater")
    assert ours.w == pytest.approx(theirs["W"].iloc[0], rel=1e-12)
    assert ours.chi2 == pytest.approx(theirs["Q"].iloc[0], rel=1e-12)
    assert ours.p == pytest.approx(theirs["p_unc"].iloc[0], rel=1e-9)


def test_kendall_w_hand_cases() -> None:
    ranks = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3], [4, 4, 4]], dtype=float)
    assert _kendall_w(ranks).w == pytest.approx(1.0)
    # Two raters in exactly opposite order, 3 items: rank sums all 4 -> S = 0 -> W = 0.
    opposite = np.array([[1, 3], [2, 2], [3, 1]], dtype=float)
    assert _kendall_w(opposite).w == pytest.approx(0.0)
    # By hand, 3 raters × 3 items: rank sums 3, 7, 8; S = 14; W = 12·14 / (9·24) = 0.7778.
    x = np.array([[1, 1, 2], [2, 3, 2.5], [3, 2, 2.9]])
    x[:, 2] = [1, 2, 3]
    x[:, 1] = [1, 3, 2]
    w = an.kendall_w(x)
    assert w is not None and w.w == pytest.approx(12 * 14 / (9 * 24))
    assert an.kendall_w(np.full((3, 3), 4.0)) is None


def _alpha_ordinal_reference(matrix: np.ndarray, domain: list[float]) -> float:
    """Krippendorff's alpha, ordinal metric, from the coincidence matrix (Krippendorff 2011)."""
    values = {float(v): i for i, v in enumerate(domain)}
    o = np.zeros((len(domain), len(domain)))
    for row in matrix:
        present = [v for v in row if not np.isnan(v)]
        m = len(present)
        if m < 2:
            continue
        for a, b in itertools.permutations(range(m), 2):
            o[values[float(present[a])], values[float(present[b])]] += 1.0 / (m - 1)
    n_c = o.sum(axis=1)
    total = n_c.sum()

    def delta(c: int, k: int) -> float:
        lo, hi = min(c, k), max(c, k)
        return (n_c[lo : hi + 1].sum() - (n_c[c] + n_c[k]) / 2.0) ** 2

    size = len(domain)
    observed = sum(o[c, k] * delta(c, k) for c in range(size) for k in range(size))
    expected = sum(n_c[c] * n_c[k] * delta(c, k) for c in range(size) for k in range(size))
    return 1.0 - (total - 1.0) * observed / expected


def test_krippendorff_alpha_published_example_and_reference() -> None:
    matrix = KRIPPENDORFF_EXAMPLE
    reference = _alpha_ordinal_reference(matrix, [1, 2, 3, 4, 5])
    assert round(reference, 3) == 0.815
    # Our function fixes the 1-7 domain; categories without any value do not change alpha.
    assert an.krippendorff_ordinal(matrix) == pytest.approx(reference, abs=1e-12)


@pytest.mark.parametrize("seed", [6, 7])
def test_krippendorff_alpha_with_missing_matches_reference(seed: int) -> None:
    matrix = _panel(seed, items=20, raters=5)
    rng = np.random.default_rng(seed)
    matrix[rng.random(matrix.shape) < 0.2] = np.nan
    expected = _alpha_ordinal_reference(matrix, list(range(1, 8)))
    assert an.krippendorff_ordinal(matrix) == pytest.approx(expected, abs=1e-12)


def test_krippendorff_alpha_of_replicate_means_orders_them_between_the_scale_points() -> None:
    # an evaluator's value of an item is the mean of their replicates: 3.5, 4.333…
    matrix = _panel(8, items=15, raters=4)
    second = np.clip(matrix + np.random.default_rng(3).integers(-1, 2, matrix.shape), 1, 7)
    means = (matrix + second) / 2
    domain = sorted(set(range(1, 8)) | set(np.unique(means).tolist()))
    expected = _alpha_ordinal_reference(means, domain)
    assert an.krippendorff_ordinal(means) == pytest.approx(expected, abs=1e-12)


def test_krippendorff_alpha_hand_cases() -> None:
    assert an.krippendorff_ordinal(np.array([[1, 1], [5, 5], [7, 7]], dtype=float)) == 1.0
    assert an.krippendorff_ordinal(np.full((3, 2), 4.0)) is None  # no variation
    assert an.krippendorff_ordinal(np.array([[1, np.nan], [np.nan, 2]])) is None  # unpairable


def test_spearman_against_ranked_pearson_and_undefined_cases() -> None:
    x = np.array([0.3, 1.2, 0.7, 2.5, 1.9, 0.1])
    y = np.array([6, 4, 5, 2, 2, 7], dtype=float)
    ours = an.spearman(x, y)
    rx, ry = sps.rankdata(x), sps.rankdata(y)
    assert ours.rho == pytest.approx(np.corrcoef(rx, ry)[0, 1], rel=1e-12)
    assert ours.n == 6 and ours.p is not None and ours.p < 0.05
    assert an.spearman([1, 2], [3, 4]).rho is None  # n < 3
    assert an.spearman([1, 2, 3], [4, 4, 4]).rho is None  # constant
    assert an.spearman([1, np.nan, 2, 3], [1, 5, 2, 3]).n == 3  # non-finite pairs dropped


def test_rater_vs_rest_pairwise_against_pandas() -> None:
    matrix = _panel(8, items=25, raters=6)
    matrix[:, 5] = 8 - matrix[:, 0]  # an outlier: reversed scale
    matrix[3, 2] = np.nan
    matrix[7, 4] = np.nan
    ours = an.rater_vs_rest(matrix)
    frame = pd.DataFrame(matrix)
    for j, corr in enumerate(ours):
        rest = frame.drop(columns=j).mean(axis=1, skipna=True)
        pair = pd.DataFrame({"r": frame[j], "rest": rest}).dropna()
        assert corr.n == len(pair)
        assert corr.rho == pytest.approx(pair.corr(method="spearman").iloc[0, 1], rel=1e-12)
    flags = [an.flag_outlier(c, an.DEFAULT_OUTLIER_THRESHOLD) for c in ours]
    assert flags == [False] * 5 + [True]


def test_agreement_uses_complete_items_for_icc_and_all_pairs_for_alpha() -> None:
    matrix = _panel(9, items=10, raters=4)
    matrix[0, 1] = np.nan
    matrix[5, 3] = np.nan
    summary = an.agreement(matrix)
    complete = np.delete(matrix, [0, 5], axis=0)
    assert (summary.items_total, summary.items_complete, summary.raters) == (10, 8, 4)
    assert summary.icc_single is not None and summary.kendall is not None
    assert summary.icc_single.value == pytest.approx(_icc2(complete)[0].value)
    assert summary.kendall.w == pytest.approx(_kendall_w(complete).w)
    assert summary.alpha_ordinal == pytest.approx(an.krippendorff_ordinal(matrix))
    assert summary.alpha_pairable_items == 10


def test_figures_and_paper_panel() -> None:
    from sim_core.conditions import CONDITIONS

    category_of = {c: v.category for c, v in CONDITIONS.items()}
    figures = report.figures_for(list(CONDITIONS), category_of)
    assert [f.number for f in figures] == list(range(11, 22))
    assert sum(len(f.conditions) for f in figures) == 37
    assert figures[0].conditions == ("start_30", "start_50", "start_80")
    assert [f.number for f in report.figures_for(["cruise_30", "start_50"], category_of)] == [
        11,
        20,
    ]
    assert report.paper_panel([3, 5, 8, 9, 10, 11, 12, 13, 14, 15]) == [3, 5, 8, 9, 10, 11, 12, 13]

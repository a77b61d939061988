"""Panel performance: per-evaluator ANOVA, agreement, the panel's mixed ANOVA and the flags.

Checked against hand computations, published examples (Montgomery's measurement-systems
experiment; Shrout & Fleiss 1979), pingouin, statsmodels' OLS ``anova_lm`` and formula-built
``MixedLM``, ``scipy.stats.f_oneway``, numpy's eigen-decomposition and least squares, and a
simulated panel with one random and one noisy evaluator.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import warnings

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm

from backend.panel.performance import (
    COLUMNS,
    FlagRules,
    compare_without,
    ems_anova,
    evaluator_statistics,
    manhattan,
    panel_anova,
    panel_flags,
    panel_performance,
    performance_flags,
    profiles,
    reml_anova,
    tucker1,
)

# Montgomery, "Design and Analysis of Experiments", chapter 13: the measurement-systems
# capability experiment (20 parts × 3 operators × 2 measurements, Table 13.1), revisited as a
# two-factor mixed model with the three operators fixed and the parts random. Rows: parts;
# columns: operator 1 (two measurements), operator 2, operator 3.
MONTGOMERY = [
    [21, 20, 20, 20, 19, 21], [24, 23, 24, 24, 23, 24], [20, 21, 19, 21, 20, 22],
    [27, 27, 28, 26, 27, 28], [19, 18, 19, 18, 18, 21], [23, 21, 24, 21, 23, 22],
    [22, 21, 22, 24, 22, 20], [19, 17, 18, 20, 19, 18], [24, 23, 25, 23, 24, 24],
    [25, 23, 26, 25, 24, 25], [21, 20, 20, 20, 21, 20], [18, 19, 17, 19, 18, 19],
    [23, 25, 25, 25, 25, 25], [24, 24, 23, 25, 24, 25], [29, 30, 30, 28, 31, 30],
    [26, 26, 25, 26, 25, 27], [20, 20, 19, 20, 20, 20], [19, 21, 19, 19, 21, 23],
    [25, 26, 25, 24, 25, 25], [19, 19, 18, 17, 19, 17],
]  # fmt: skip


def montgomery_cube() -> np.ndarray:
    """``y[operator, part, measurement]``: operators are the fixed factor (our products), parts
    the random one (our evaluators)."""
    data = np.asarray(MONTGOMERY, dtype=float).reshape(20, 3, 2)  # part, operator, measurement
    return data.transpose(1, 0, 2)


def cube_table(cube: np.ndarray, indicator: str = "jerk") -> dict[str, list]:
    """A long score table from ``cube[product, evaluator, replicate]`` (one condition)."""
    rows: dict[str, list] = {name: [] for name in COLUMNS}
    for (p, e, r), value in np.ndenumerate(cube):
        if np.isnan(value):
            continue
        rows["evaluator"].append(f"E{e:02d}")
        rows["vehicle"].append(f"V{p:02d}")
        rows["condition"].append("c")
        rows["indicator"].append(indicator)
        rows["replicate"].append(r + 1)
        rows["score"].append(float(value))
    return rows


def simulated_panel(
    seed: int,
    n_evaluators: int = 8,
    conditions: int = 6,
    indicators: tuple[str, ...] = ("response", "jerk", "pitch"),
    random_evaluator: str | None = "E7",
    noisy_evaluator: str | None = "E6",
) -> pd.DataFrame:
    """2 vehicles × ``conditions`` × evaluators × 3 replicates, 1–7 scores.

    Each product (vehicle × condition) has a true score per indicator; an evaluator adds their
    own offset, a small product × evaluator interaction and replicate noise (SD 0.5). The
    random evaluator answers uniformly on 1–7; the noisy one has replicate noise SD 1.5.
    """
    rng = np.random.default_rng(seed)
    evaluators = [f"E{k}" for k in range(n_evaluators)]
    offsets = rng.normal(0, 0.3, n_evaluators)
    rows = []
    for indicator in indicators:
        for vehicle in ("A", "B"):
            for c in range(conditions):
                truth = rng.normal(4.0, 1.2)
                for k, name in enumerate(evaluators):
                    interaction = rng.normal(0, 0.2)
                    for rep in (1, 2, 3):
                        if name == random_evaluator:
                            score = float(rng.integers(1, 8))
                        else:
                            noise = 1.5 if name == noisy_evaluator else 0.5
                            raw = truth + offsets[k] + interaction + rng.normal(0, noise)
                            score = float(np.clip(np.round(raw), 1, 7))
                        rows.append((name, vehicle, f"c{c}", indicator, rep, score))
    return pd.DataFrame(rows, columns=list(COLUMNS))


# --- the EMS ANOVA ---------------------------------------------------------------------------


def test_ems_anova_by_hand_on_a_tiny_balanced_set():
    # 2 products × 2 evaluators × 2 replicates.
    y = np.array([[[1.0, 3.0], [4.0, 4.0]], [[5.0, 7.0], [6.0, 8.0]]])
    # grand mean 4.75; product means 3, 6.5; evaluator means 4, 5.5; cells 2, 4, 6, 7.
    ss_p = 4 * ((3 - 4.75) ** 2 + (6.5 - 4.75) ** 2)  # 24.5
    ss_e = 4 * ((4 - 4.75) ** 2 + (5.5 - 4.75) ** 2)  # 4.5
    cells = {(0, 0): 2, (0, 1): 4, (1, 0): 6, (1, 1): 7}
    pm, em = {0: 3, 1: 6.5}, {0: 4, 1: 5.5}
    ss_pe = 2 * sum((m - pm[p] - em[e] + 4.75) ** 2 for (p, e), m in cells.items())  # 0.5
    ss_err = (1 - 2) ** 2 + (3 - 2) ** 2 + 0 + 0 + 1 + 1 + 1 + 1  # 6
    a = ems_anova(y)
    product, evaluator, inter, error = a.rows
    assert [r.ss for r in a.rows] == pytest.approx([ss_p, ss_e, ss_pe, ss_err])
    assert [r.df for r in a.rows] == [1, 1, 1, 4]
    assert product.f == pytest.approx(ss_p / ss_pe)  # MS_product / MS_interaction
    assert product.p == pytest.approx(sps.f.sf(ss_p / ss_pe, 1, 1))
    assert evaluator.f == pytest.approx(ss_e / ss_pe)
    assert inter.f == pytest.approx(ss_pe / (ss_err / 4))
    assert a.variance_components["error"] == pytest.approx(1.5)
    assert a.variance_components["product:evaluator"] == pytest.approx((0.5 - 1.5) / 2)
    assert a.variance_components["evaluator"] == pytest.approx((4.5 - 0.5) / 4)
    assert product.denominator == "product:evaluator" and error.f is None


def test_montgomery_mixed_model_unrestricted_matches_published_table():
    # Montgomery ch. 13, operators fixed / parts random, unrestricted model (Minitab output):
    # part 19 df SS 1185.425 F 87.65; operator 2 df SS 2.617 MS 1.308 F 1.84 P 0.173;
    # part*operator 38 df SS 27.050 MS 0.712 F 0.72 P 0.861; error 60 df SS 59.500 MS 0.992;
    # variance components part 10.2798, part*operator -0.1399, error 0.9917.
    a = ems_anova(montgomery_cube(), model="unrestricted")
    operator, part, inter, error = a.rows
    assert operator.df == 2 and part.df == 19 and inter.df == 38 and error.df == 60
    assert operator.ss == pytest.approx(2.617, abs=5e-4)
    assert part.ss == pytest.approx(1185.425, abs=5e-4)
    assert inter.ss == pytest.approx(27.050, abs=5e-4)
    assert error.ss == pytest.approx(59.500, abs=5e-4)
    assert operator.ms == pytest.approx(1.308, abs=5e-4)
    assert operator.f == pytest.approx(1.84, abs=5e-3)
    assert operator.p == pytest.approx(0.173, abs=5e-4)
    assert part.f == pytest.approx(87.65, abs=5e-3)
    assert inter.f == pytest.approx(0.72, abs=5e-3)
    assert inter.p == pytest.approx(0.861, abs=5e-4)
    assert a.variance_components["evaluator"] == pytest.approx(10.2798, abs=5e-5)
    assert a.variance_components["product:evaluator"] == pytest.approx(-0.1399, abs=5e-5)
    assert a.variance_components["error"] == pytest.approx(0.9917, abs=5e-5)


def test_montgomery_mixed_model_restricted_matches_published_table():
    # Same experiment, restricted model: part F 62.92 (tested against error), component 10.2332.
    a = ems_anova(montgomery_cube(), model="restricted")
    operator, part, _, _ = a.rows
    assert part.f == pytest.approx(62.92, abs=5e-3) and part.denominator == "error"
    assert operator.f == pytest.approx(1.84, abs=5e-3)
    assert a.variance_components["evaluator"] == pytest.approx(10.2332, abs=5e-5)


def test_montgomery_through_the_score_table():
    rows = cube_table(montgomery_cube())
    [a] = panel_anova(rows)
    assert a.method == "ems" and a.balanced and a.n_replicates == 2
    assert a.product.f == pytest.approx(1.84, abs=5e-3)


def test_montgomery_reml_sets_the_negative_interaction_to_zero():
    # REML keeps variances >= 0: the interaction goes to 0 and the fit is Montgomery's reduced
    # model (Table 13.3): part component 10.2513, error 0.8832; operators F = 1.308/0.883 = 1.48.
    cube = montgomery_cube()
    p, e, _ = np.indices(cube.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = reml_anova(p.ravel(), e.ravel(), cube.ravel())
    assert a.variance_components["product:evaluator"] == pytest.approx(0.0, abs=2e-3)
    assert a.variance_components["evaluator"] == pytest.approx(10.2513, abs=2e-3)
    assert a.variance_components["error"] == pytest.approx(0.8832, abs=2e-3)
    assert a.product.f == pytest.approx(1.48, abs=5e-3)


def test_shrout_fleiss_one_replicate():
    # Shrout & Fleiss (1979), 6 targets × 4 judges: BMS 11.24, JMS 32.49, EMS (residual) 1.02.
    y = np.array(
        [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]],
        dtype=float,
    )[:, :, None]
    a = ems_anova(y)
    product, evaluator, residual = a.rows
    assert product.ms == pytest.approx(11.24, abs=5e-3)
    assert evaluator.ms == pytest.approx(32.49, abs=5e-3)
    assert residual.ms == pytest.approx(1.02, abs=5e-3)
    assert product.ms is not None and residual.ms is not None
    assert product.f == pytest.approx(product.ms / residual.ms)
    assert math.isnan(a.variance_components["product:evaluator"]) and a.notes


def balanced_cube(seed: int, products=5, evaluators=6, replicates=3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (
        rng.normal(0, 1.0, (products, 1, 1))
        + rng.normal(0, 0.7, (1, evaluators, 1))
        + rng.normal(0, 0.6, (products, evaluators, 1))
        + rng.normal(0, 0.5, (products, evaluators, replicates))
    )


def long_frame(cube: np.ndarray) -> pd.DataFrame:
    p, e, r = np.indices(cube.shape)
    return pd.DataFrame(
        {"product": p.ravel(), "evaluator": e.ravel(), "rep": r.ravel(), "y": cube.ravel()}
    )


PINGOUIN_PANDAS = "ignore:The inplace keyword"  # pingouin 0.7 on pandas 3


@pytest.mark.filterwarnings(PINGOUIN_PANDAS)
def test_ems_sums_of_squares_match_pingouin_and_statsmodels_anova_lm():
    cube = balanced_cube(1)
    a = ems_anova(cube)
    df = long_frame(cube)
    ping = pg.anova(data=df, dv="y", between=["product", "evaluator"], ss_type=2).set_index(
        "Source"
    )
    ours = {r.source: r for r in a.rows}
    assert ours["product"].ss == pytest.approx(ping.loc["product", "SS"])
    assert ours["evaluator"].ss == pytest.approx(ping.loc["evaluator", "SS"])
    assert ours["product:evaluator"].ss == pytest.approx(ping.loc["product * evaluator", "SS"])
    assert ours["error"].ss == pytest.approx(ping.loc["Residual", "SS"])
    # The mixed-model F divides by the interaction mean square, not the residual.
    assert ours["product"].f == pytest.approx(
        ping.loc["product", "MS"] / ping.loc["product * evaluator", "MS"]
    )
    fit = smf.ols("y ~ C(product) * C(evaluator)", data=df).fit()
    table = anova_lm(fit, typ=2)
    assert ours["product"].ss == pytest.approx(table.loc["C(product)", "sum_sq"])
    assert ours["product:evaluator"].ss == pytest.approx(
        table.loc["C(product):C(evaluator)", "sum_sq"]
    )
    assert ours["product:evaluator"].f == pytest.approx(table.loc["C(product):C(evaluator)", "F"])
    assert ours["product:evaluator"].p == pytest.approx(
        table.loc["C(product):C(evaluator)", "PR(>F)"]
    )


@pytest.mark.filterwarnings(PINGOUIN_PANDAS)
def test_product_f_matches_pingouin_repeated_measures_on_cell_means():
    # Evaluators as subjects, products as the within factor, on the means over replicates:
    # F = MS_product / MS_product×subject, the mixed-model F test of the products.
    cube = balanced_cube(2)
    a = ems_anova(cube)
    means = long_frame(cube.mean(axis=2, keepdims=True))
    rm = pg.rm_anova(data=means, dv="y", within="product", subject="evaluator", correction=False)
    assert a.product.f == pytest.approx(float(rm["F"].iloc[0]))
    assert a.product.p == pytest.approx(float(rm["p_unc"].iloc[0]))


def test_reml_equals_ems_on_balanced_data_with_positive_components():
    cube = balanced_cube(3, products=6, evaluators=7)
    ems = ems_anova(cube)
    assert all(v > 0 for v in ems.variance_components.values())
    p, e, _ = np.indices(cube.shape)
    reml = reml_anova(p.ravel(), e.ravel(), cube.ravel())
    assert reml.converged
    for name, value in ems.variance_components.items():
        assert reml.variance_components[name] == pytest.approx(value, rel=2e-3)
    assert reml.product.f == pytest.approx(ems.product.f, rel=2e-3)
    assert reml.product.df_denominator == ems.product.df_denominator


def test_reml_matches_formula_built_mixedlm_on_unbalanced_data():
    cube = balanced_cube(4, products=5, evaluators=6)
    cube[0, 0, :2] = np.nan
    cube[3, 2, 1] = np.nan
    cube[4, 5, :] = np.nan
    keep = ~np.isnan(cube)
    grid = np.indices(cube.shape)
    p, e = grid[0], grid[1]  # product and evaluator index of every score
    ours = reml_anova(p[keep], e[keep], cube[keep])
    df = pd.DataFrame({"p": p[keep], "e": e[keep], "y": cube[keep]})
    model = smf.mixedlm(
        "y ~ 0 + C(p)", df, groups="e", re_formula="1", vc_formula={"pe": "0 + C(p)"}
    )
    fit = model.fit(reml=True)
    assert ours.variance_components["evaluator"] == pytest.approx(
        float(fit.cov_re.iloc[0, 0]), rel=1e-3
    )
    assert ours.variance_components["product:evaluator"] == pytest.approx(
        float(fit.vcomp[0]), rel=1e-3
    )
    assert ours.variance_components["error"] == pytest.approx(float(fit.scale), rel=1e-3)
    # Wald F of the product contrasts from the formula fit's covariance.
    beta = fit.fe_params.to_numpy()
    cov = fit.cov_params().to_numpy()[:5, :5]
    contrast = np.hstack([-np.ones((4, 1)), np.eye(4)])
    d = contrast @ beta
    f = d @ np.linalg.solve(contrast @ cov @ contrast.T, d) / 4
    assert ours.product.f == pytest.approx(f, rel=1e-3)
    cells = len({(a, b) for a, b in zip(p[keep], e[keep], strict=True)})
    assert ours.product.df_denominator == cells - 5 - 6 + 1
    assert not ours.balanced


def test_a_zero_evaluator_variance_is_fitted_on_the_boundary():
    rng = np.random.default_rng(11)
    cube = (  # products x evaluators x replicates
        rng.normal(0, 1.0, (8, 1, 1))
        + rng.normal(0, 0.6, (8, 6, 1))
        + rng.normal(0, 0.5, (8, 6, 3))
    )
    cube -= cube.mean(axis=(0, 2), keepdims=True)  # every evaluator's mean the same: none
    cube[0, 0, :2] = np.nan
    cube[5, 3, 1] = np.nan
    keep = ~np.isnan(cube)
    p, e = np.indices(cube.shape)[:2]
    ours = reml_anova(p[keep], e[keep], cube[keep])
    assert ours.converged and ours.variance_components["evaluator"] == 0.0
    assert "the evaluator variance is estimated as 0 (a boundary fit)" in ours.notes
    # statsmodels' own fit of the full model (Nelder-Mead, which reaches the boundary)
    df = pd.DataFrame({"p": p[keep], "e": e[keep], "y": cube[keep]})
    model = smf.mixedlm(
        "y ~ 0 + C(p)", df, groups="e", re_formula="1", vc_formula={"pe": "0 + C(p)"}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = model.fit(reml=True, method=["nm"], maxiter=5000)
    assert float(fit.cov_re.iloc[0, 0]) < 1e-3 * fit.scale  # the boundary
    assert ours.variance_components["product:evaluator"] == pytest.approx(
        float(fit.vcomp[0]), rel=1e-3
    )
    assert ours.variance_components["error"] == pytest.approx(float(fit.scale), rel=1e-3)
    beta = fit.fe_params.to_numpy()
    cov = fit.cov_params().to_numpy()[:8, :8]
    contrast = np.hstack([-np.ones((7, 1)), np.eye(7)])
    d = contrast @ beta
    f = d @ np.linalg.solve(contrast @ cov @ contrast.T, d) / 7
    assert ours.product.f == pytest.approx(f, rel=1e-3)


def test_a_reml_fit_is_kept_for_the_same_data_and_redone_for_other_data():
    cube = balanced_cube(7, products=4, evaluators=5)
    cube[1, 2, 0] = np.nan
    rows = cube_table(cube, "pitch")
    (first,) = panel_anova(rows)
    (again,) = panel_anova({k: list(v) for k, v in rows.items()})
    assert first.method == "reml" and again is first  # the same data: the kept fit
    rows["score"][0] = 7.0 if rows["score"][0] != 7.0 else 1.0
    (changed,) = panel_anova(rows)
    assert changed is not first and changed.product.f != first.product.f
    renamed = cube_table(cube, "jerk")
    (other,) = panel_anova(renamed)
    assert other is not first and other.indicator == "jerk"
    assert other.product.f == pytest.approx(first.product.f, rel=1e-12)


def test_auto_method_uses_reml_for_unbalanced_indicators():
    cube = balanced_cube(5)
    rows = cube_table(cube, "jerk")
    cube2 = balanced_cube(6)
    cube2[1, 1, 0] = np.nan
    for key, values in cube_table(cube2, "pitch").items():
        rows[key].extend(values)
    results = {a.indicator: a for a in panel_anova(rows)}
    assert results["jerk"].method == "ems" and results["pitch"].method == "reml"
    both = panel_anova(rows, method="both")
    assert [(a.indicator, a.method) for a in both] == [
        ("jerk", "ems"),
        ("jerk", "reml"),
        ("pitch", "reml"),
    ]
    with pytest.raises(ValueError, match="unbalanced"):
        panel_anova(rows, method="ems")


# --- per evaluator -----------------------------------------------------------------------------


def test_evaluator_f_and_mse_match_f_oneway_and_hand_computation():
    panel = simulated_panel(10)
    panel = panel.drop(index=[3, 50, 51, 400]).reset_index(drop=True)  # some unbalance
    stats = evaluator_statistics(panel)
    assert len(stats) == 8 * 3
    for s in stats:
        rows = panel[(panel.evaluator == s.evaluator) & (panel.indicator == s.indicator)]
        groups = [g.score.to_numpy() for _, g in rows.groupby(["vehicle", "condition"])]
        ref = sps.f_oneway(*groups)
        assert s.f == pytest.approx(ref.statistic, rel=1e-9)
        assert s.p == pytest.approx(ref.pvalue, rel=1e-6, abs=1e-300)
        ssw = sum(float(((g - g.mean()) ** 2).sum()) for g in groups)
        dfw = sum(len(g) for g in groups) - len(groups)
        assert s.mse == pytest.approx(ssw / dfw)
        assert s.df_within == dfw and s.df_between == len(groups) - 1
        assert s.mean == pytest.approx(rows.score.mean())
        assert s.sd == pytest.approx(rows.score.std(ddof=1))
        product_means = [g.mean() for g in groups]
        assert s.range == pytest.approx(max(product_means) - min(product_means))
    for indicator in ("response", "jerk", "pitch"):
        mses = [s.mse for s in stats if s.indicator == indicator]
        ratios = [s.mse_ratio for s in stats if s.indicator == indicator]
        assert ratios == pytest.approx([m / np.median(mses) for m in mses])


def test_agreement_is_the_correlation_with_the_other_evaluators_mean():
    panel = simulated_panel(11)
    stats = {(s.evaluator, s.indicator): s for s in evaluator_statistics(panel)}
    means = panel.groupby(["indicator", "vehicle", "condition", "evaluator"]).score.mean()
    for indicator in ("jerk",):
        table = means.loc[indicator].unstack("evaluator")
        for name in table.columns:
            others = table.drop(columns=name).mean(axis=1)
            expected = np.corrcoef(table[name], others)[0, 1]
            assert stats[(name, indicator)].agreement == pytest.approx(expected)


def test_constant_scores_give_undefined_f_and_zero_within_gives_infinite_f():
    cube = np.ones((3, 2, 2))
    cube[:, 1, :] = np.array([[1, 1], [2, 2], [3, 3]])  # E01: no replicate noise, distinct
    stats = {s.evaluator: s for s in evaluator_statistics(cube_table(cube))}
    assert math.isnan(stats["E00"].f) and math.isnan(stats["E00"].p)
    assert stats["E01"].f == math.inf and stats["E01"].p == 0.0
    flags = performance_flags(list(stats.values()))
    assert any(f.evaluator == "E00" and f.kind == "discrimination" for f in flags)


# --- agreement ---------------------------------------------------------------------------------


def test_tucker1_matches_numpy_eigendecomposition():
    panel = simulated_panel(12)
    results = {t.indicator: t for t in tucker1(panel)}
    means = panel.groupby(["indicator", "vehicle", "condition", "evaluator"]).score.mean()
    for indicator, t in results.items():
        x = means.loc[indicator].unstack("evaluator")[t.evaluators].to_numpy()
        x = x - x.mean(axis=0)
        values, vectors = np.linalg.eigh(x.T @ x)
        order = np.argsort(values)[::-1]
        values, vectors = values[order], vectors[:, order]
        assert t.explained[: len(values)] == pytest.approx(values / values.sum(), abs=1e-10)
        scores = x @ vectors[:, :2]
        for k, name in enumerate(t.evaluators):
            for c in range(2):
                r = np.corrcoef(x[:, k], scores[:, c])[0, 1]
                assert abs(t.loadings[name][c]) == pytest.approx(abs(r), abs=1e-9)
        assert sum(v[0] for v in t.loadings.values()) >= 0
        assert np.abs(np.asarray(t.scores)[:, 0]) == pytest.approx(np.abs(scores[:, 0]))


def test_manhattan_matches_least_squares_on_the_components():
    panel = simulated_panel(13)
    [block] = manhattan(panel)
    assert block.indicators == ["jerk", "pitch", "response"]
    assert len(block.products) == 12
    means = panel.groupby(["evaluator", "vehicle", "condition", "indicator"]).score.mean()
    for name, explained in block.explained.items():
        x = means.loc[name].unstack("indicator")[block.indicators].to_numpy()
        x = x - x.mean(axis=0)
        u, s, _ = np.linalg.svd(x, full_matrices=False)
        for j in range(x.shape[1]):
            for k in range(1, x.shape[1] + 1):
                t = u[:, :k] * s[:k]
                coef, *_ = np.linalg.lstsq(t, x[:, j], rcond=None)
                r2 = 1 - np.sum((x[:, j] - t @ coef) ** 2) / np.sum(x[:, j] ** 2)
                assert explained[j][k - 1] == pytest.approx(r2, abs=1e-9)
            assert explained[j][-1] == pytest.approx(1.0)
            assert all(a <= b + 1e-12 for a, b in itertools.pairwise(explained[j]))


def test_manhattan_groups_products_by_their_indicator_set():
    a = simulated_panel(14, conditions=4, indicators=("jerk", "pitch"))
    b = simulated_panel(15, conditions=3, indicators=("shrugging", "controllability"))
    b["condition"] = "u" + b["condition"]
    blocks = manhattan(pd.concat([a, b], ignore_index=True))
    assert sorted(tuple(m.indicators) for m in blocks) == [
        ("controllability", "shrugging"),
        ("jerk", "pitch"),
    ]
    assert sorted(len(m.products) for m in blocks) == [6, 8]


def test_profiles_order_products_by_panel_mean():
    panel = simulated_panel(16)
    for profile in profiles(panel):
        assert profile.panel_mean == sorted(profile.panel_mean)
        sub = panel[panel.indicator == profile.indicator]
        cell = sub.groupby(["vehicle", "condition", "evaluator"]).score.mean()
        first = profile.products[0]
        vehicle, condition = first.split(" | ")
        assert profile.panel_mean[0] == pytest.approx(cell.loc[(vehicle, condition)].mean())
        assert profile.evaluator_means["E0"][0] == pytest.approx(
            cell.loc[(vehicle, condition, "E0")]
        )


# --- flags and the whole analysis ------------------------------------------------------------


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_flags_catch_exactly_the_random_and_the_noisy_evaluator(seed):
    result = panel_performance(simulated_panel(seed))
    flagged = {f.evaluator for f in result.flags}
    assert flagged == {"E6", "E7"}
    kinds = {(f.evaluator, f.kind) for f in result.flags}
    assert ("E7", "discrimination") in kinds and ("E7", "agreement") in kinds
    assert ("E6", "repeatability") in kinds
    # The noisy evaluator still follows the panel (a noisier F may or may not reach p > α).
    assert ("E6", "agreement") not in kinds
    for flag in result.flags:
        assert flag.failed == len(flag.indicators) and flag.total == 3
        assert flag.share > 0.5 and f"{flag.failed} of 3" in flag.rule
    e6 = next(f for f in result.flags if f.kind == "repeatability" and f.evaluator == "E6")
    assert all(v > 2.0 for v in e6.indicators.values())


def test_panel_flags_are_the_flags_of_the_whole_analysis():
    panel = simulated_panel(3)
    panel = panel.drop(index=[5, 40, 41])  # unbalanced: the whole analysis fits REML models
    for rules in (FlagRules(), FlagRules(alpha=0.2, min_agreement=0.8)):
        assert panel_flags(panel, rules) == panel_performance(panel, rules).flags
    one = panel[panel["evaluator"] == "E0"]
    for run in (panel_flags, panel_performance):
        with pytest.raises(ValueError, match="two products and two evaluators"):
            run(one)


def test_flag_rules_are_adjustable():
    stats = evaluator_statistics(simulated_panel(21))
    strict = performance_flags(stats, FlagRules(mse_ratio=1000.0, min_agreement=-1.0, alpha=1.0))
    assert strict == []


def test_compare_without_the_flagged_evaluators():
    panel = simulated_panel(21)
    comparison = compare_without(panel, ["E7", "E6"])
    assert comparison.excluded == ["E6", "E7"]
    assert comparison.without.evaluators == [f"E{k}" for k in range(6)]
    assert comparison.without.flags == []
    for line in comparison.product_tests:
        assert line["f_without"] > line["f_with"]
    with pytest.raises(ValueError, match="unknown"):
        compare_without(panel, ["nobody"])


def test_panel_performance_on_a_dataframe_equals_dict_input_and_is_json_ready():
    panel = simulated_panel(24)
    from_frame = panel_performance(panel)
    from_dict = panel_performance({k: panel[k].tolist() for k in COLUMNS})
    text = json.dumps(dataclasses.asdict(from_frame))
    assert text == json.dumps(dataclasses.asdict(from_dict))
    decoded = json.loads(text)
    assert set(decoded["anova"][0]["variance_components"]) == {
        "evaluator",
        "product:evaluator",
        "error",
    }
    assert [a.method for a in from_frame.anova] == ["ems"] * 3
    assert from_frame.products[0] == "A | c0"


def test_table_validation():
    panel = simulated_panel(25)
    with pytest.raises(ValueError, match="duplicate"):
        evaluator_statistics(pd.concat([panel, panel.iloc[[0]]], ignore_index=True))
    with pytest.raises(ValueError, match="no column"):
        evaluator_statistics(panel.drop(columns="replicate"))
    with pytest.raises(ValueError, match="finite"):
        evaluator_statistics(panel.assign(score=np.where(panel.index == 0, np.nan, panel.score)))


def test_single_replicate_panels_are_not_flagged_on_discrimination_or_repeatability():
    panel = simulated_panel(26)
    single = panel[panel.replicate == 1].reset_index(drop=True)
    result = panel_performance(single)
    assert all(math.isnan(s.f) and s.df_within == 0 for s in result.evaluator_stats)
    assert {f.kind for f in result.flags} == {"agreement"}
    assert {f.evaluator for f in result.flags} == {"E7"}
    assert [a.n_replicates for a in result.anova] == [1, 1, 1]


def test_f_critical_is_the_upper_quantile_of_the_f_distribution():
    from backend.panel.performance import f_critical

    got = f_critical([1, 5, 73, 0], [2, 10, 148, 4], 0.05)
    expected = sps.f.ppf(0.95, [1, 5, 73], [2, 10, 148])
    np.testing.assert_allclose(got[:3], expected, rtol=1e-10)
    assert math.isnan(got[3])
    assert f_critical(3, 20, 0.01) == pytest.approx(sps.f.isf(0.01, 3, 20), rel=1e-10)
    with pytest.raises(ValueError):
        f_critical(1, 2, 0.0)

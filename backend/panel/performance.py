"""Panel performance: how well each evaluator discriminates, repeats and agrees (PanelCheck).

Input: a long table of scores with the columns ``evaluator, vehicle, condition, indicator,
replicate, score`` — a pandas DataFrame or any mapping of those column names to equal-length
sequences. One row is one score; ``replicate`` labels the repeated evaluations of the same
vehicle in the same condition by the same evaluator.

**Products.** A *product* (PanelCheck's sample) is one vehicle driven in one condition: what an
evaluator scores. Over a table with several conditions the products are the vehicle × condition
cells (the analyses pool the conditions by treating each cell as its own product, so the
differences between conditions count as differences between products); to compare the vehicles
alone, pass the rows of one condition, where the products are the vehicles. Every analysis is
per indicator, over the products that have scores for that indicator.

Analyses (Tomic et al. 2010, "Analysing sensory panel performance in a proficiency test using
the PanelCheck software", Food Quality and Preference 21; Næs, Brockhoff & Tomic 2010,
"Statistics for Sensory and Consumer Science", Wiley):

- per evaluator and indicator (:func:`evaluator_statistics`): discrimination — one-way ANOVA
  of the evaluator's scores across products (F and p as ``scipy.stats.f_oneway``); repeatability —
  the residual mean square (MSE) of that ANOVA, the variance between replicates; scale use —
  mean, SD and the range of the product means;
- agreement: profiles (:func:`profiles`), the correlation of each evaluator's product means
  with the mean of the other evaluators, Tucker-1 (:func:`tucker1`) and Manhattan
  (:func:`manhattan`);
- the panel as a whole (:func:`panel_anova`): the mixed model ``score = product (fixed) +
  evaluator (random) + product × evaluator (random) + error``; balanced data by expected mean
  squares (:func:`ems_anova`, F_product = MS_product / MS_product×evaluator), unbalanced data by
  REML (:func:`reml_anova`, statsmodels ``MixedLM``);
- flags (:func:`performance_flags`) of evaluators who do not discriminate, repeat or agree,
  each with the rule and the numbers that triggered it; :func:`panel_performance` runs it all
  and :func:`compare_without` reruns it without given evaluators.
"""

from __future__ import annotations

import hashlib
import math
import threading
import warnings
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import special

COLUMNS = ("evaluator", "vehicle", "condition", "indicator", "replicate", "score")
PRODUCT_SEPARATOR = " | "
"""Products are labelled ``vehicle | condition``."""

AnovaMethod = Literal["auto", "ems", "reml", "both"]
EmsModel = Literal["unrestricted", "restricted"]


# --- the table -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Indicator:
    """One indicator's scores as a cube ``y[product, evaluator, replicate]`` (NaN = missing)."""

    name: str
    products: list[str]
    evaluators: list[str]
    """The evaluators who scored this indicator (the cube's second axis)."""
    y: np.ndarray
    balanced: bool


@dataclass(frozen=True)
class _Data:
    evaluators: list[str]
    products: list[str]
    indicators: list[_Indicator]


def _column(table: Any, name: str) -> np.ndarray:
    try:
        values = table[name]
    except (KeyError, IndexError, TypeError) as exc:
        raise ValueError(f"the score table has no column {name!r}") from exc
    return np.asarray(values)


def _codes(values: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Sorted distinct labels (as text) and each row's index into them.

    Numbers sort by value; anything else by its text. Values with equal text are one label.
    """
    if values.dtype.kind in "iufb":
        distinct, inverse = np.unique(values, return_inverse=True)
        labels = [str(x) for x in distinct.tolist()]
        if len(set(labels)) == len(labels):
            return labels, inverse.astype(np.int64)
    text = values if values.dtype.kind == "U" else values.astype(str)
    distinct, inverse = np.unique(text, return_inverse=True)
    return distinct.tolist(), inverse.astype(np.int64)


def _prepare(table: Any) -> _Data:
    columns = {name: _column(table, name) for name in COLUMNS}
    n = columns["score"].shape[0]
    if any(c.shape != (n,) for c in columns.values()):
        raise ValueError("the score table's columns must be one-dimensional and equally long")
    if n == 0:
        raise ValueError("the score table is empty")
    score = columns["score"].astype(np.float64)
    if not np.all(np.isfinite(score)):
        raise ValueError("scores must be finite numbers")
    evaluators, e = _codes(columns["evaluator"])
    vehicles, v = _codes(columns["vehicle"])
    conditions, c = _codes(columns["condition"])
    indicators, i = _codes(columns["indicator"])
    replicates, r = _codes(columns["replicate"])
    used_products, p = np.unique(v * len(conditions) + c, return_inverse=True)
    products = [
        f"{vehicles[k // len(conditions)]}{PRODUCT_SEPARATOR}{conditions[k % len(conditions)]}"
        for k in used_products.tolist()
    ]
    n_e, n_p, n_r = len(evaluators), len(products), len(replicates)
    key = ((i * n_p + p) * n_e + e) * n_r + r
    unique_keys, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        k = int(unique_keys[np.argmax(counts > 1)])
        k, rr = divmod(k, n_r)
        k, ee = divmod(k, n_e)
        ii, pp = divmod(k, n_p)
        raise ValueError(
            "duplicate score: evaluator "
            f"{evaluators[ee]!r}, product {products[pp]!r}, indicator {indicators[ii]!r}, "
            f"replicate {replicates[rr]!r}"
        )
    result: list[_Indicator] = []
    for index, name in enumerate(indicators):
        rows = i == index
        used, p_local = np.unique(p[rows], return_inverse=True)
        raters, e_local = np.unique(e[rows], return_inverse=True)
        cube = np.full((used.size, raters.size, n_r), np.nan)
        cube[p_local, e_local, r[rows]] = score[rows]
        present = ~np.isnan(cube)
        per_cell = present.sum(axis=2)
        balanced = bool(np.all(per_cell == per_cell.flat[0]))
        if balanced:
            # Same number of replicates in every cell: move them, in replicate order, to the
            # leading slots and drop the empty ones.
            order = np.argsort(~present, axis=2, kind="stable")
            cube = np.take_along_axis(cube, order, axis=2)[:, :, : per_cell.flat[0]]
        result.append(
            _Indicator(
                name,
                [products[j] for j in used.tolist()],
                [evaluators[j] for j in raters.tolist()],
                cube,
                balanced,
            )
        )
    return _Data(evaluators, products, result)


# --- per evaluator -------------------------------------------------------------------------


@dataclass(frozen=True)
class EvaluatorIndicatorStats:
    """One evaluator's performance on one indicator (see :func:`evaluator_statistics`)."""

    evaluator: str
    indicator: str
    n_products: int
    n_scores: int
    f: float
    """One-way ANOVA F across products (NaN when not computable, e.g. constant scores)."""
    p: float
    df_between: int
    df_within: int
    mse: float
    """Residual mean square of the one-way ANOVA: the variance between replicates."""
    mse_ratio: float
    """``mse`` over the panel's median MSE for this indicator."""
    mean: float
    sd: float
    range: float
    """Largest minus smallest product mean: the part of the scale used between products."""
    agreement: float
    """Pearson correlation of the product means with the mean of the other evaluators (over
    the products every evaluator scored); NaN if either is constant or under 3 products."""
    n_common_products: int
    """Products scored by every evaluator of the indicator: the base of ``agreement``."""
    tucker1_pc1: float
    """Correlation loading on Tucker-1's first component (see :func:`tucker1`)."""
    tucker1_pc2: float


def _f_sf(f: np.ndarray | float, df1: Any, df2: Any) -> np.ndarray:
    """Upper tail of the F distribution (``scipy.special.fdtrc``); 0 for F = ∞, NaN for NaN."""
    f = np.asarray(f, dtype=np.float64)
    df1 = np.broadcast_to(np.asarray(df1, dtype=np.float64), f.shape)
    df2 = np.broadcast_to(np.asarray(df2, dtype=np.float64), f.shape)
    ok = np.isfinite(f) & (df1 > 0) & (df2 > 0)
    out = np.where(np.isinf(f), 0.0, np.nan)
    out[ok] = special.fdtrc(df1[ok], df2[ok], f[ok])
    return out


def f_critical(df1: Any, df2: Any, alpha: float = 0.05) -> np.ndarray:
    """The F value whose upper tail is ``alpha`` for ``(df1, df2)`` degrees of freedom
    (``scipy.special.fdtri``): the significance lines of PanelCheck's F plot. Element-wise;
    NaN where a degree of freedom is not positive."""
    if not 0.0 < alpha < 1.0:
        raise ValueError("alpha must lie strictly between 0 and 1")
    d1 = np.asarray(df1, dtype=np.float64)
    d2 = np.asarray(df2, dtype=np.float64)
    d1, d2 = np.broadcast_arrays(d1, d2)
    out = np.full(d1.shape, np.nan)
    ok = (d1 > 0) & (d2 > 0)
    out[ok] = special.fdtri(d1[ok], d2[ok], 1.0 - alpha)
    return out


@dataclass(frozen=True)
class _OneWay:
    f: np.ndarray
    p: np.ndarray
    df_between: np.ndarray
    df_within: np.ndarray
    mse: np.ndarray
    n_scores: np.ndarray
    n_groups: np.ndarray
    cell_mean: np.ndarray
    mean: np.ndarray
    sd: np.ndarray


def _one_way(cube: np.ndarray) -> _OneWay:
    """One-way ANOVA across products for every evaluator of ``cube[product, evaluator, rep]``.

    The classical between/within decomposition with the products as groups (the same F as
    ``scipy.stats.f_oneway`` on each evaluator's groups, computed in closed form for all
    evaluators at once): F = (SS_between/(G − 1)) / (SS_within/(N − G)). F is ∞ when only the
    within-product variance is 0, NaN when both are.
    """
    present = ~np.isnan(cube)
    y = np.where(present, cube, 0.0)
    counts = present.sum(axis=2)  # (P, E)
    n_scores = counts.sum(axis=0)
    n_groups = (counts > 0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cell_mean = y.sum(axis=2) / counts
        mean = y.sum(axis=(0, 2)) / n_scores
        ssw = (np.where(present, cube - cell_mean[:, :, None], 0.0) ** 2).sum(axis=(0, 2))
        ssb = (counts * np.where(counts > 0, cell_mean - mean, 0.0) ** 2).sum(axis=0)
        sst = (np.where(present, cube - mean[None, :, None], 0.0) ** 2).sum(axis=(0, 2))
        df_b = n_groups - 1
        df_w = n_scores - n_groups
        msb = np.where(df_b > 0, ssb / np.maximum(df_b, 1), np.nan)
        mse = np.where(df_w > 0, ssw / np.maximum(df_w, 1), np.nan)
        # Zero within-product variance (to rounding of the totals) with spread between products:
        # F = ∞; no variance at all: F undefined.
        tiny = ssw <= 1e-12 * np.maximum(sst, 1e-300)
        f = np.where(tiny, np.where(ssb > 1e-12 * sst, np.inf, np.nan), msb / mse)
        sd = np.sqrt(np.where(n_scores > 1, sst / np.maximum(n_scores - 1, 1), np.nan))
    f = np.where((df_b > 0) & (df_w > 0), f, np.nan)
    p = _f_sf(f, df_b, df_w)
    return _OneWay(f, p, df_b, df_w, mse, n_scores, n_groups, cell_mean, mean, sd)


def _complete_means(cube: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cell means ``(P, E)`` of the products every evaluator scored, and those products' rows."""
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        means = np.nanmean(cube, axis=2)
    rows = np.flatnonzero(~np.isnan(means).any(axis=1))
    return means[rows], rows


def _column_correlations(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Pearson correlation of each column of ``x`` with the matching column of ``z`` (same
    shape); NaN for fewer than 3 rows or a (numerically) constant column."""
    if x.shape[0] < 3:
        return np.full(x.shape[1], np.nan)
    xc, zc = x - x.mean(axis=0), z - z.mean(axis=0)
    sxx, szz = (xc**2).sum(axis=0), (zc**2).sum(axis=0)
    scale_x = np.maximum((x**2).sum(axis=0), 1e-300)
    scale_z = np.maximum((z**2).sum(axis=0), 1e-300)
    ok = (sxx > 1e-20 * scale_x) & (szz > 1e-20 * scale_z)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, (xc * zc).sum(axis=0) / np.sqrt(sxx * szz), np.nan)


def _leave_one_out_agreement(means: np.ndarray) -> np.ndarray:
    n_e = means.shape[1]
    if n_e < 2:
        return np.full(n_e, np.nan)
    others = (means.sum(axis=1, keepdims=True) - means) / (n_e - 1)
    return _column_correlations(means, others)


def _indicator_stats(ind: _Indicator, t1: Tucker1 | None) -> list[EvaluatorIndicatorStats]:
    ow = _one_way(ind.y)
    finite = np.isfinite(ow.mse)
    median_mse = float(np.median(ow.mse[finite])) if finite.any() else math.nan
    complete, _ = _complete_means(ind.y)
    agreement = _leave_one_out_agreement(complete)
    with np.errstate(invalid="ignore"):
        ratio = ow.mse / median_mse if median_mse > 0 else np.full_like(ow.mse, np.nan)
    scored = np.isfinite(ow.cell_mean)
    low = np.where(scored, ow.cell_mean, np.inf).min(axis=0)
    high = np.where(scored, ow.cell_mean, -np.inf).max(axis=0)
    rows = zip(
        ind.evaluators,
        ow.n_groups.tolist(),
        ow.n_scores.tolist(),
        ow.f.tolist(),
        ow.p.tolist(),
        ow.df_between.tolist(),
        ow.df_within.tolist(),
        ow.mse.tolist(),
        ratio.tolist(),
        ow.mean.tolist(),
        ow.sd.tolist(),
        (high - low).tolist(),
        agreement.tolist(),
        strict=True,
    )
    out = []
    for name, n_groups, n_scores, f, p, df_b, df_w, mse, mse_ratio, mean, sd, spread, r in rows:
        loading = t1.loadings.get(name) if t1 is not None else None
        out.append(
            EvaluatorIndicatorStats(
                evaluator=name,
                indicator=ind.name,
                n_products=n_groups,
                n_scores=n_scores,
                f=f,
                p=p,
                df_between=df_b,
                df_within=df_w,
                mse=mse,
                mse_ratio=mse_ratio,
                mean=mean,
                sd=sd,
                range=spread,
                agreement=r,
                n_common_products=int(complete.shape[0]),
                tucker1_pc1=loading[0] if loading else math.nan,
                tucker1_pc2=loading[1] if loading else math.nan,
            )
        )
    return out


def evaluator_statistics(table: Any) -> list[EvaluatorIndicatorStats]:
    """Discrimination, repeatability, scale use and agreement per evaluator and indicator.

    Input: the long score table (module docstring; products = vehicle × condition cells).
    Output: one :class:`EvaluatorIndicatorStats` per evaluator and indicator that the
    evaluator scored, ordered by indicator then evaluator. Method: the evaluator's one-way
    ANOVA across products with the replicates as error (the F test of
    ``scipy.stats.f_oneway``, computed in closed form for all evaluators at once): F and p
    measure discrimination, the residual mean square (MSE) repeatability (PanelCheck's F and
    MSE plots; Tomic et al. 2010); scale use by the mean, the SD of all the evaluator's scores
    and the range of their product means; agreement by the correlation with the other
    evaluators' mean profile and the Tucker-1 loadings (:func:`tucker1`).
    """
    data = _prepare(table)
    out: list[EvaluatorIndicatorStats] = []
    for ind in data.indicators:
        out.extend(_indicator_stats(ind, _tucker1(ind)))
    return out


# --- agreement -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Profile:
    """Profile plot data of one indicator: products in increasing panel mean."""

    indicator: str
    products: list[str]
    panel_mean: list[float]
    evaluator_means: dict[str, list[float | None]]
    """Per evaluator, the mean over replicates of each product (None: not scored)."""


def profiles(table: Any) -> list[Profile]:
    """PanelCheck's profile plots: each evaluator's product means against the panel's.

    Per indicator, the products are ordered by the panel mean (the mean of the evaluators'
    product means, over the evaluators who scored the product); each evaluator's line is their
    product means. An evaluator who agrees with the panel follows its rising line.
    """
    return _profiles(_prepare(table))


def _profiles(data: _Data) -> list[Profile]:
    out = []
    for ind in data.indicators:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            means = np.nanmean(ind.y, axis=2)
            panel = np.nanmean(means, axis=1)
        order = np.argsort(panel, kind="stable")
        out.append(
            Profile(
                indicator=ind.name,
                products=[ind.products[j] for j in order],
                panel_mean=panel[order].tolist(),
                evaluator_means={
                    name: [None if x != x else x for x in column]  # NaN: not scored
                    for name, column in zip(ind.evaluators, means[order].T.tolist(), strict=True)
                },
            )
        )
    return out


@dataclass(frozen=True)
class Tucker1:
    """Tucker-1 of one indicator (see :func:`tucker1`)."""

    indicator: str
    products: list[str]
    evaluators: list[str]
    explained: list[float]
    """Share of the total variance explained by each component, decreasing."""
    loadings: dict[str, tuple[float, float]]
    """Per evaluator, the correlation loadings on PC1 and PC2."""
    scores: list[tuple[float, float]]
    """Per product, the common scores on PC1 and PC2."""
    standardized: bool


def _tucker1(ind: _Indicator, standardize: bool = False) -> Tucker1 | None:
    means, rows = _complete_means(ind.y)
    if rows.size < 2 or means.shape[1] < 2:
        return None
    x = means - means.mean(axis=0)
    if standardize:
        sd = x.std(axis=0, ddof=1)
        x = np.divide(x, sd, out=np.zeros_like(x), where=sd > 1e-12)
    u, s, _ = np.linalg.svd(x, full_matrices=False)
    total = float(np.sum(s**2))
    explained = (s**2 / total) if total > 0 else np.zeros_like(s)
    scores = u * s
    k = min(2, scores.shape[1])
    pcs = np.zeros((x.shape[0], 2))
    pcs[:, :k] = scores[:, :k]
    loadings = np.column_stack(
        [_column_correlations(x, np.repeat(pcs[:, [c]], x.shape[1], axis=1)) for c in range(2)]
    )
    for c in range(2):  # orientation: the evaluators' loadings sum to >= 0
        if np.nansum(loadings[:, c]) < 0:
            loadings[:, c] *= -1
            pcs[:, c] *= -1
    return Tucker1(
        indicator=ind.name,
        products=[ind.products[j] for j in rows],
        evaluators=list(ind.evaluators),
        explained=[float(v) for v in explained],
        loadings={
            name: (float(loadings[e, 0]), float(loadings[e, 1]))
            for e, name in enumerate(ind.evaluators)
        },
        scores=[(float(a), float(b)) for a, b in pcs],
        standardized=standardize,
    )


def tucker1(table: Any, standardize: bool = False) -> list[Tucker1]:
    """Tucker-1 per indicator: PCA of the evaluators' centred product means.

    Per indicator, the matrix has a row per product (those scored by every evaluator; others
    are left out) and a column per evaluator holding the evaluator's mean over replicates,
    centred per evaluator (and scaled to unit SD with ``standardize``). Its PCA (SVD) gives the
    common product scores and the explained variance of each component; an evaluator's
    *correlation loading* on a component is the correlation of their column with the
    component's scores. Evaluators who agree with the panel have high PC1 loadings; loadings
    near the origin (inside the 50 % explained-variance circle, radius √0.5) mean noise or
    disagreement (Tomic et al. 2010; Dahl, Tomic, Wold & Næs 2008, "Some new tools for
    visualising multi-way sensory data", Food Quality and Preference 19). Components are
    oriented so the evaluators' loadings sum to ≥ 0. Indicators with fewer than two complete
    products or evaluators are omitted.
    """
    data = _prepare(table)
    return [t for ind in data.indicators if (t := _tucker1(ind, standardize)) is not None]


@dataclass(frozen=True)
class ManhattanBlock:
    """Manhattan data of the products that share one set of indicators (see :func:`manhattan`)."""

    indicators: list[str]
    products: list[str]
    explained: dict[str, list[list[float]]]
    """Per evaluator, ``[indicator][k]``: share of the indicator's variance explained by the
    evaluator's first k + 1 principal components (cumulative, non-decreasing, last = 1)."""
    standardized: bool


def manhattan(table: Any, standardize: bool = False) -> list[ManhattanBlock]:
    """PanelCheck's Manhattan plot data: per evaluator × indicator, the cumulative explained
    variance of each indicator by the principal components of that evaluator's own PCA.

    Per evaluator, the matrix has a row per product (the evaluator's mean over replicates) and a
    column per indicator, centred (and scaled to unit SD with ``standardize``); its PCA (SVD) is
    the evaluator's. For indicator j and k components the value is ``1 − ‖x_j − x̂_j(k)‖² /
    ‖x_j‖²``, with x̂_j(k) the rank-k reconstruction (Dahl et al. 2008; Tomic et al. 2010). An
    evaluator whose indicator is explained only by late components scores it unlike their other
    indicators. A PCA needs every product scored on every indicator, so products are grouped by
    their set of indicators (in the drive matrix: the conditions of one category) and each block
    with at least two indicators and three products is analysed on its own; an evaluator's rows
    are the block's products they scored on every indicator (at least three). Constant columns
    give NaN.
    """
    return _manhattan(_prepare(table), standardize)


def _manhattan(data: _Data, standardize: bool) -> list[ManhattanBlock]:
    index = {name: k for k, name in enumerate(data.products)}
    evaluator_index = {name: k for k, name in enumerate(data.evaluators)}
    has = np.zeros((len(data.products), len(data.indicators)), dtype=bool)
    cell = np.full((len(data.products), len(data.indicators), len(data.evaluators)), np.nan)
    for k, ind in enumerate(data.indicators):
        rows = [index[name] for name in ind.products]
        raters = [evaluator_index[name] for name in ind.evaluators]
        has[rows, k] = True
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            cell[np.ix_(rows, [k], raters)] = np.nanmean(ind.y, axis=2)[:, None, :]
    blocks: dict[tuple[int, ...], list[int]] = {}
    for j in range(len(data.products)):
        blocks.setdefault(tuple(np.flatnonzero(has[j])), []).append(j)
    out = []
    for cols, rows in sorted(blocks.items()):
        if len(cols) < 2 or len(rows) < 3:
            continue
        explained: dict[str, list[list[float]]] = {}
        for e, name in enumerate(data.evaluators):
            x = cell[np.ix_(rows, cols, [e])][:, :, 0]
            x = x[~np.isnan(x).any(axis=1)]
            if x.shape[0] < 3:
                continue
            explained[name] = _cumulative_explained(x, standardize)
        out.append(
            ManhattanBlock(
                indicators=[data.indicators[c].name for c in cols],
                products=[data.products[j] for j in rows],
                explained=explained,
                standardized=standardize,
            )
        )
    return out


def _cumulative_explained(x: np.ndarray, standardize: bool) -> list[list[float]]:
    x = x - x.mean(axis=0)
    sd = x.std(axis=0, ddof=1)
    if standardize:
        x = np.divide(x, sd, out=np.zeros_like(x), where=sd > 1e-12)
    _, s, vt = np.linalg.svd(x, full_matrices=False)
    ss = (x**2).sum(axis=0)
    n_pc = min(x.shape[0] - 1, x.shape[1])
    # Column j's reconstruction from the first k components has sum of squares
    # sum_{c<k} s_c² v_{cj}² (the components' scores are orthogonal).
    parts = (s[:n_pc, None] ** 2) * vt[:n_pc] ** 2
    cumulative = np.cumsum(parts, axis=0)
    result = []
    for j in range(x.shape[1]):
        if sd[j] <= 1e-12:
            result.append([math.nan] * n_pc)
        else:
            result.append([float(min(1.0, v / ss[j])) for v in cumulative[:, j]])
    return result


# --- the panel's mixed-model ANOVA ---------------------------------------------------------


@dataclass(frozen=True)
class AnovaRow:
    """One source of a mixed-model ANOVA table."""

    source: str
    """``"product"``, ``"evaluator"``, ``"product:evaluator"`` or ``"error"``."""
    df: float
    ss: float | None
    ms: float | None
    f: float | None
    p: float | None
    denominator: str | None
    """The source whose mean square is the F test's denominator (None: not tested)."""
    df_denominator: float | None


@dataclass(frozen=True)
class PanelAnova:
    """The panel's mixed-model ANOVA of one indicator (see :func:`panel_anova`)."""

    indicator: str
    method: str
    """``"ems"`` (expected mean squares, balanced data) or ``"reml"``."""
    model: str
    """``"unrestricted"`` or ``"restricted"`` (EMS only; REML fits the unrestricted model)."""
    balanced: bool
    n_products: int
    n_evaluators: int
    n_replicates: int | None
    """Replicates per cell (balanced data), else None."""
    n_scores: int
    rows: list[AnovaRow]
    variance_components: dict[str, float]
    """``evaluator``, ``product:evaluator`` and ``error`` variances (EMS: method-of-moments,
    may be negative; REML: ≥ 0)."""
    converged: bool = True
    notes: list[str] = field(default_factory=list)

    @property
    def product(self) -> AnovaRow:
        """The product row: does the panel as a whole discriminate the products?"""
        return self.rows[0]


def _fdist_sf(f: float, df1: float, df2: float) -> float:
    return float(_f_sf(f, df1, df2))


def ems_anova(scores: Any, model: EmsModel = "unrestricted", indicator: str = "") -> PanelAnova:
    """Mixed-model ANOVA of balanced data by expected mean squares.

    Input: ``scores[product, evaluator, replicate]`` — an array of P products × E evaluators ×
    R replicates, no missing values. Model: ``y = μ + τ_product (fixed) + β_evaluator (random)
    + (τβ) (random) + ε``. Sums of squares of the fully crossed two-way layout; F tests with the
    denominators from the expected mean squares (Montgomery, "Design and Analysis of
    Experiments", chapter 13, the two-factor mixed model; Næs, Brockhoff & Tomic 2010):

    - product: MS_product / MS_product×evaluator, df (P − 1, (P − 1)(E − 1));
    - evaluator: MS_evaluator / MS_product×evaluator in the unrestricted model (interaction
      effects independent: SAS, JMP, lme4, statsmodels ``MixedLM``), MS_evaluator / MS_error in
      the restricted one (interaction summing to zero over products);
    - product×evaluator: MS_product×evaluator / MS_error.

    Variance components by the method of moments: error = MS_error, product×evaluator =
    (MS_PE − MS_error)/R, evaluator = (MS_E − MS_PE)/(P·R) (unrestricted) or (MS_E −
    MS_error)/(P·R) (restricted). With R = 1 there is no error term: the interaction mean square
    is the residual, the product and evaluator tests use it and the interaction is not
    separable (it is reported as the error row).
    """
    y = np.asarray(scores, dtype=np.float64)
    if y.ndim != 3 or min(y.shape) < 1 or not np.all(np.isfinite(y)):
        raise ValueError("scores must be a complete products × evaluators × replicates array")
    if model not in ("unrestricted", "restricted"):
        raise ValueError("model must be 'unrestricted' or 'restricted'")
    n_p, n_e, n_r = y.shape
    if n_p < 2 or n_e < 2:
        raise ValueError("need at least two products and two evaluators")
    grand = y.mean()
    mp = y.mean(axis=(1, 2))
    me = y.mean(axis=(0, 2))
    mpe = y.mean(axis=2)
    ss_p = n_e * n_r * float(np.sum((mp - grand) ** 2))
    ss_e = n_p * n_r * float(np.sum((me - grand) ** 2))
    ss_pe = n_r * float(np.sum((mpe - mp[:, None] - me[None, :] + grand) ** 2))
    ss_err = float(np.sum((y - mpe[:, :, None]) ** 2))
    df_p, df_e, df_pe, df_err = n_p - 1, n_e - 1, (n_p - 1) * (n_e - 1), n_p * n_e * (n_r - 1)
    ms_p, ms_e, ms_pe = ss_p / df_p, ss_e / df_e, ss_pe / df_pe

    def ratio(num: float, den: float) -> float:
        if den > 0:
            return num / den
        return math.inf if num > 0 else math.nan

    notes: list[str] = []
    if n_r == 1:
        f_p, f_e = ratio(ms_p, ms_pe), ratio(ms_e, ms_pe)
        rows = [
            AnovaRow("product", df_p, ss_p, ms_p, f_p, _fdist_sf(f_p, df_p, df_pe), "error", df_pe),
            AnovaRow(
                "evaluator", df_e, ss_e, ms_e, f_e, _fdist_sf(f_e, df_e, df_pe), "error", df_pe
            ),
            AnovaRow("error", df_pe, ss_pe, ms_pe, None, None, None, None),
        ]
        components = {
            "evaluator": (ms_e - ms_pe) / n_p,
            "product:evaluator": math.nan,
            "error": ms_pe,
        }
        notes.append("one replicate: the interaction is the residual and is not separable")
    else:
        ms_err = ss_err / df_err
        f_p, f_pe = ratio(ms_p, ms_pe), ratio(ms_pe, ms_err)
        if model == "unrestricted":
            f_e, e_den, e_df = ratio(ms_e, ms_pe), "product:evaluator", df_pe
            sigma_e = (ms_e - ms_pe) / (n_p * n_r)
        else:
            f_e, e_den, e_df = ratio(ms_e, ms_err), "error", df_err
            sigma_e = (ms_e - ms_err) / (n_p * n_r)
        rows = [
            AnovaRow(
                "product", df_p, ss_p, ms_p, f_p, _fdist_sf(f_p, df_p, df_pe),
                "product:evaluator", df_pe,
            ),
            AnovaRow("evaluator", df_e, ss_e, ms_e, f_e, _fdist_sf(f_e, df_e, e_df), e_den, e_df),
            AnovaRow(
                "product:evaluator", df_pe, ss_pe, ms_pe, f_pe, _fdist_sf(f_pe, df_pe, df_err),
                "error", df_err,
            ),
            AnovaRow("error", df_err, ss_err, ms_err, None, None, None, None),
        ]  # fmt: skip
        components = {
            "evaluator": sigma_e,
            "product:evaluator": (ms_pe - ms_err) / n_r,
            "error": ms_err,
        }
    return PanelAnova(
        indicator=indicator,
        method="ems",
        model=model,
        balanced=True,
        n_products=n_p,
        n_evaluators=n_e,
        n_replicates=n_r,
        n_scores=int(y.size),
        rows=rows,
        variance_components={k: float(v) for k, v in components.items()},
        notes=notes,
    )


def reml_anova(
    product: Sequence[int] | np.ndarray,
    evaluator: Sequence[int] | np.ndarray,
    score: Sequence[float] | np.ndarray,
    indicator: str = "",
) -> PanelAnova:
    """Mixed model by REML (statsmodels ``MixedLM``), for balanced or unbalanced data.

    Inputs: per score its product index, evaluator index and value (long arrays). Model: one
    fixed mean per product; per evaluator a random intercept (evaluator variance) and a random
    effect per product within the evaluator (the product×evaluator variance, a variance
    component); residual error. The variances are REML estimates (≥ 0). The product effect is
    tested by the Wald F statistic ``(Lβ)ᵀ(L·Cov(β)·Lᵀ)⁻¹(Lβ)/(P − 1)`` for the P − 1
    contrasts of the product means, with the containment denominator df: the product×evaluator
    df, (number of scored product × evaluator cells) − P − E + 1. For balanced data with
    positive variance estimates this equals the EMS F test exactly; for unbalanced data it is an
    approximation (no Kenward–Roger or Satterthwaite correction). When no cell has two scores
    the interaction is not separable from the error and is left out of the model. Indices are
    renumbered, so any integer labels work.
    """
    from statsmodels.regression.mixed_linear_model import MixedLM, VCSpec

    _, p = np.unique(np.asarray(product), return_inverse=True)
    _, e = np.unique(np.asarray(evaluator), return_inverse=True)
    y = np.asarray(score, dtype=np.float64)
    n = y.size
    if p.shape != (n,) or e.shape != (n,):
        raise ValueError("product, evaluator and score must be equally long")
    n_p, n_e = int(p.max()) + 1, int(e.max()) + 1
    if n_p < 2 or n_e < 2:
        raise ValueError("need at least two products and two evaluators")
    cells, cell_counts = np.unique(p * n_e + e, return_counts=True)
    interaction = bool(np.any(cell_counts > 1))
    exog = np.zeros((n, n_p))
    exog[np.arange(n), p] = 1.0
    notes: list[str] = []
    kwargs: dict[str, Any] = {}
    if interaction:
        mats, names = [], []
        for g in range(n_e):
            rows = np.flatnonzero(e == g)
            used = np.unique(p[rows])
            mat = (p[rows][:, None] == used[None, :]).astype(np.float64)
            mats.append(mat)
            names.append([f"p{j}" for j in used])
        # VCSpec takes, per variance component, a list over groups in the order MixedLM
        # sorts the groups (here 0 … E − 1).
        kwargs["exog_vc"] = VCSpec(["product:evaluator"], [names], [mats])
    else:
        notes.append("no cell has two scores: the interaction is not separable from the error")
    model = MixedLM(y, exog, groups=e, exog_re=np.ones((n, 1)), **kwargs)
    start, at_zero = _moment_start(p, e, y, n_p, n_e, interaction)
    fit = None
    for component in at_zero:
        # the moments put this variance at zero: fit without it, which is the REML fit when
        # the likelihood falls as the variance leaves zero (gradient methods stall there);
        # else the full fit starts from there, near its optimum
        tried = _boundary_fit(model, y, exog, e, kwargs, start, component)
        if isinstance(tried, _RemlFit):
            fit = tried
            notes.append(f"the {component} variance is estimated as 0 (a boundary fit)")
            break
        if tried is not None:
            start = tried
    if fit is None:
        fit = _interior_fit(model, start, interaction)
    result, converged = fit.result, fit.converged
    if not converged:
        notes.append("REML did not fully converge")
    beta = np.asarray(result.fe_params, dtype=np.float64)
    cov = np.asarray(result.cov_params(), dtype=np.float64)[:n_p, :n_p]
    contrast = np.hstack([-np.ones((n_p - 1, 1)), np.eye(n_p - 1)])
    diff = contrast @ beta
    middle = contrast @ cov @ contrast.T
    f = float(diff @ np.linalg.solve(middle, diff)) / (n_p - 1)
    df_den = float(cells.size - n_p - n_e + 1)
    evaluator_var = fit.evaluator_var
    pe_var = fit.pe_var if interaction else math.nan
    rows_ = [
        AnovaRow(
            "product", float(n_p - 1), None, None, f, _fdist_sf(f, n_p - 1, df_den),
            "product:evaluator" if interaction else "error", df_den,
        )
    ]  # fmt: skip
    return PanelAnova(
        indicator=indicator,
        method="reml",
        model="unrestricted",
        balanced=bool(np.all(cell_counts == cell_counts[0]) and cells.size == n_p * n_e),
        n_products=n_p,
        n_evaluators=n_e,
        n_replicates=None,
        n_scores=n,
        rows=rows_,
        variance_components={
            "evaluator": evaluator_var,
            "product:evaluator": pe_var,
            "error": float(result.scale),
        },
        converged=converged,
        notes=notes,
    )


@dataclass(frozen=True)
class _RemlFit:
    """A REML fit of :func:`reml_anova`'s model (or of it without one variance at zero)."""

    result: Any
    converged: bool
    evaluator_var: float
    pe_var: float


def _interior_fit(model: Any, start: Any, interaction: bool) -> _RemlFit:
    """The full model by BFGS from ``start``; where a variance ends near zero (or BFGS did not
    converge), polished with Nelder–Mead, the better fit kept."""
    result, converged = _fit_reml(model, start, "bfgs")
    scale = float(result.scale)
    components = [float(np.asarray(result.cov_re)[0, 0])]
    if interaction:
        components.append(float(np.asarray(result.vcomp)[0]))
    if not converged or min(components) < 1e-3 * scale:
        # Gradient methods stall near a zero variance (statsmodels' square-root
        # parametrisation is flat there); polish with Nelder–Mead and keep the better fit.
        polished, ok = _fit_reml(model, result.params_object, "nm")
        if polished.llf > result.llf:
            result, converged = polished, ok
    return _RemlFit(
        result,
        converged,
        float(np.asarray(result.cov_re)[0, 0]),
        float(np.asarray(result.vcomp)[0]) if interaction else math.nan,
    )


BOUNDARY_STEPS = (1e-6, 1e-3)
"""Variances (relative to the error's) at which :func:`_boundary_fit` checks that the REML
likelihood is below its value at zero."""


def _boundary_fit(
    model: Any,
    y: np.ndarray,
    exog: np.ndarray,
    groups: np.ndarray,
    kwargs: dict[str, Any],
    start: Any,
    component: str,
) -> Any:
    """The REML fit with the variance ``component`` ("evaluator" or "product:evaluator") at
    zero: the model without that random effect, fitted by statsmodels. It is the fit of the
    full ``model`` (a :class:`_RemlFit`) when the full model's REML likelihood, at that
    optimum with the variance moved off zero (:data:`BOUNDARY_STEPS`), is lower (the
    boundary's optimality condition). Where it is higher, the variance is small but not zero:
    the reduced optimum with the variance at its start value, a start for the full fit near
    its optimum. None when the
    reduced fit did not converge or the other variance is at zero too (a model statsmodels
    cannot fit without random effects)."""
    from statsmodels.regression.mixed_linear_model import MixedLM, MixedLMParams

    if component == "evaluator":
        if "exog_vc" not in kwargs:
            return None
        reduced = MixedLM(y, exog, groups=groups, exog_vc=kwargs["exog_vc"])
        reduced_start = MixedLMParams.from_components(
            fe_params=start.fe_params, cov_re=np.zeros((0, 0)), vcomp=start.vcomp
        )
    else:
        reduced = MixedLM(y, exog, groups=groups, exog_re=np.ones((y.size, 1)))
        reduced_start = MixedLMParams.from_components(
            fe_params=start.fe_params, cov_re=start.cov_re, vcomp=np.zeros(0)
        )
    result, converged = _fit_reml(reduced, reduced_start, "bfgs")
    optimum = result.params_object
    kept = optimum.vcomp if component == "evaluator" else np.diag(optimum.cov_re)
    if not converged or float(np.min(kept)) < 1e-3:
        return None
    at_zero = float(result.llf)
    for step in BOUNDARY_STEPS:
        moved = MixedLMParams.from_components(
            fe_params=optimum.fe_params,
            cov_re=np.array([[step]]) if component == "evaluator" else optimum.cov_re,
            vcomp=optimum.vcomp if component == "evaluator" else np.array([step]),
        )
        if _reml_loglike(model, moved) > at_zero + 1e-9 * abs(at_zero):
            # the full fit from the reduced optimum, the variance back at its moment start
            # (statsmodels' square-root parametrisation is flat near zero)
            return MixedLMParams.from_components(
                fe_params=optimum.fe_params,
                cov_re=start.cov_re if component == "evaluator" else optimum.cov_re,
                vcomp=optimum.vcomp if component == "evaluator" else start.vcomp,
            )
    if component == "evaluator":
        return _RemlFit(result, True, 0.0, float(np.asarray(result.vcomp)[0]))
    return _RemlFit(result, True, float(np.asarray(result.cov_re)[0, 0]), 0.0)


def _reml_loglike(model: Any, params: Any) -> float:
    """The REML log-likelihood of an unfitted ``model`` at ``params`` (variances relative to
    the error's, which statsmodels profiles out, as are the fixed effects). ``MixedLM.loglike``
    reads the settings its ``fit`` makes; they are set here as ``fit(reml=True)`` without
    penalties sets them."""
    model.reml = True
    model.cov_pen = None
    model.fe_pen = None
    model._cov_sing = 0
    model._freepat = None
    return float(model.loglike(params, profile_fe=True))


def _fit_reml(model: Any, start: Any, method: str) -> tuple[Any, bool]:
    from statsmodels.tools.sm_exceptions import ConvergenceWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = model.fit(reml=True, start_params=start, method=method)
    failed = any(
        issubclass(w.category, ConvergenceWarning) and "boundary" not in str(w.message)
        for w in caught
    )
    return result, bool(result.converged) and not failed


def _moment_start(
    p: np.ndarray, e: np.ndarray, y: np.ndarray, n_p: int, n_e: int, interaction: bool
) -> tuple[Any, list[str]]:
    """Starting values for REML from moment estimates on the cell means (relative to the
    error variance, as statsmodels profiles it out), kept away from zero; and the variances
    whose moment estimate is at or below that floor ("evaluator", "product:evaluator"), for
    which a fit with the variance at zero is tried first."""
    from statsmodels.regression.mixed_linear_model import MixedLMParams

    cell = p * n_e + e
    counts = np.bincount(cell, minlength=n_p * n_e).astype(np.float64)
    sums = np.bincount(cell, weights=y, minlength=n_p * n_e)
    scored = counts > 0
    means = np.where(scored, sums / np.maximum(counts, 1), np.nan).reshape(n_p, n_e)
    within = y - (sums / np.maximum(counts, 1))[cell]
    dof = y.size - int(scored.sum())
    error = float(within @ within) / dof if dof > 0 else float(np.var(y))
    error = max(error, 1e-6 * max(float(np.var(y)), 1e-12))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        product_means = np.nanmean(means, axis=1)
        centred = means - product_means[:, None]
        evaluator_effect = np.nanmean(centred, axis=0)
        residual = centred - evaluator_effect[None, :]
        evaluator_var = float(np.nanvar(evaluator_effect))
        per_cell = error / float(np.mean(counts[scored]))
        interaction_var = float(np.nanvar(residual)) - per_cell
        # an evaluator's effect is a mean over their products: less their cells' own spread
        products_per_evaluator = float(np.mean(scored.reshape(n_p, n_e).sum(axis=0)))
        evaluator_moment = evaluator_var - (max(interaction_var, 0.0) + per_cell) / max(
            products_per_evaluator, 1.0
        )
    product_means = np.where(np.isnan(product_means), float(np.mean(y)), product_means)
    floor = 0.05 * error
    at_zero = [
        name
        for name, moment, present in (
            ("evaluator", evaluator_moment, True),
            ("product:evaluator", interaction_var, interaction),
        )
        if present and not moment > floor
    ]
    start = MixedLMParams.from_components(
        fe_params=product_means,
        cov_re=np.array([[max(evaluator_var, floor) / error]]),
        vcomp=np.array([max(interaction_var, floor) / error]) if interaction else np.zeros(0),
    )
    return start, at_zero


REML_CACHE_SIZE = 512
"""REML fits kept (:func:`_reml_from_cube`): one per indicator's data."""
_reml_cache: OrderedDict[bytes, PanelAnova] = OrderedDict()
_reml_lock = threading.Lock()


def _reml_from_cube(ind: _Indicator) -> PanelAnova:
    """:func:`reml_anova` of one indicator's cube, remembered by the cube's content (its
    scores, where they are missing, and the indicator's name): a ``MixedLM`` fit takes up to
    seconds, and the same data give the same fit, so asking again for data already fitted
    (other flag rules, the results without the flagged evaluators, a session where only some
    indicators' scores changed) costs nothing. The fits are read-only."""
    digest = hashlib.blake2b(digest_size=20)
    digest.update(ind.name.encode())
    digest.update(np.asarray(ind.y.shape, dtype=np.int64).tobytes())
    digest.update(np.ascontiguousarray(ind.y, dtype=np.float64).tobytes())
    key = digest.digest()
    with _reml_lock:
        cached = _reml_cache.get(key)
        if cached is not None:
            _reml_cache.move_to_end(key)
            return cached
    pp, ee, _ = np.nonzero(~np.isnan(ind.y))
    values = ind.y[~np.isnan(ind.y)]
    fitted = reml_anova(pp, ee, values, indicator=ind.name)
    with _reml_lock:
        _reml_cache[key] = fitted
        while len(_reml_cache) > REML_CACHE_SIZE:
            _reml_cache.popitem(last=False)
    return fitted


def _panel_anova(ind: _Indicator, method: AnovaMethod, model: EmsModel) -> list[PanelAnova]:
    if method not in ("auto", "ems", "reml", "both"):
        raise ValueError("method must be 'auto', 'ems', 'reml' or 'both'")
    if method == "ems" and not ind.balanced:
        raise ValueError(f"indicator {ind.name!r}: unbalanced data; use method 'reml' or 'auto'")
    out = []
    if ind.balanced and method in ("auto", "ems", "both"):
        out.append(ems_anova(ind.y, model=model, indicator=ind.name))
    if method in ("reml", "both") or not out:
        out.append(_reml_from_cube(ind))
    return out


def panel_anova(
    table: Any, method: AnovaMethod = "auto", model: EmsModel = "unrestricted"
) -> list[PanelAnova]:
    """The panel's mixed-model ANOVA per indicator (product fixed, evaluator and product ×
    evaluator random, replicates as error).

    ``method``: ``"auto"`` (default) — :func:`ems_anova` when the indicator's data are balanced
    (every evaluator scored every product equally often), else :func:`reml_anova`;
    ``"ems"`` — EMS only (``ValueError`` for unbalanced data); ``"reml"`` — REML only;
    ``"both"`` — EMS (where balanced) and REML. EMS is the default because REML
    (statsmodels ``MixedLM``) takes a tenth of a second to seconds per indicator of the drive
    matrix while the EMS ANOVA takes well under a millisecond; both give the same product F
    test on balanced data with positive variance estimates. A variance whose moment estimate
    is zero is fitted on its boundary first (the model without it, checked against the full
    model's likelihood), where the full model's gradient search would stall; a REML fit is
    kept for data it was computed from (:func:`_reml_from_cube`). Output: one
    :class:`PanelAnova` per indicator and method, ordered by indicator.
    """
    data = _prepare(table)
    return [a for ind in data.indicators for a in _panel_anova(ind, method, model)]


# --- flags ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlagRules:
    """Thresholds of :func:`performance_flags`.

    An evaluator fails an indicator on *discrimination* when the p of their one-way F is above
    ``alpha`` (or not computable); on *repeatability* when their MSE exceeds ``mse_ratio`` times
    the panel's median MSE; on *agreement* when the correlation of their product means with the
    other evaluators' mean is below ``min_agreement`` (or not computable). They are flagged on a
    criterion when they fail more than ``share`` of the indicators where it can be assessed:
    discrimination and repeatability need two products and a replicate (within-product
    degrees of freedom), agreement three products scored by every evaluator. A p or a
    correlation that is NaN there (the evaluator's scores are constant) counts as a failure.
    """

    alpha: float = 0.05
    mse_ratio: float = 2.0
    min_agreement: float = 0.5
    share: float = 0.5


@dataclass(frozen=True)
class Flag:
    """One evaluator flagged on one criterion, with the rule and the numbers behind it."""

    evaluator: str
    kind: str
    """``"discrimination"``, ``"repeatability"`` or ``"agreement"``."""
    rule: str
    failed: int
    total: int
    share: float
    indicators: dict[str, float]
    """The failing indicators with the evaluator's value (p, MSE ratio or correlation)."""


_Criterion = tuple[
    str,  # the flag's kind
    Callable[[EvaluatorIndicatorStats], bool],  # whether the criterion can be assessed
    Callable[[EvaluatorIndicatorStats], float],  # the evaluator's value
    Callable[[float], bool],  # whether the value fails
    str,  # the rule's text
]


def performance_flags(
    stats: Sequence[EvaluatorIndicatorStats], rules: FlagRules = FlagRules()
) -> list[Flag]:
    """Evaluators who do not discriminate, do not repeat or do not agree with the panel.

    Input: :func:`evaluator_statistics` output and the thresholds (:class:`FlagRules`). Output:
    one :class:`Flag` per evaluator and failed criterion, ordered by evaluator then criterion;
    each names its rule (e.g. "p > 0.05 in 6 of 7 indicators (> 50 %)") and the failing
    indicators with their values.
    """
    by_evaluator: dict[str, list[EvaluatorIndicatorStats]] = {}
    for s in stats:
        by_evaluator.setdefault(s.evaluator, []).append(s)

    def anova_applies(s: EvaluatorIndicatorStats) -> bool:
        return s.df_between > 0 and s.df_within > 0

    criteria: tuple[_Criterion, ...] = (
        (
            "discrimination",
            anova_applies,
            lambda s: s.p,
            lambda v: not v <= rules.alpha,
            f"p > {rules.alpha}",
        ),
        (
            "repeatability",
            anova_applies,
            lambda s: s.mse_ratio,
            lambda v: v > rules.mse_ratio,
            f"MSE > {rules.mse_ratio} × the panel's median MSE",
        ),
        (
            "agreement",
            lambda s: s.n_common_products >= 3,
            lambda s: s.agreement,
            lambda v: not v >= rules.min_agreement,
            f"correlation with the other evaluators' mean < {rules.min_agreement}",
        ),
    )
    flags = []
    for evaluator in sorted(by_evaluator):
        for kind, applies, value, fails, text in criteria:
            items = [s for s in by_evaluator[evaluator] if applies(s)]
            if not items:
                continue
            failing = {s.indicator: float(value(s)) for s in items if fails(value(s))}
            share = len(failing) / len(items)
            if share > rules.share:
                flags.append(
                    Flag(
                        evaluator=evaluator,
                        kind=kind,
                        rule=(
                            f"{text} in {len(failing)} of {len(items)} indicators "
                            f"(> {rules.share:.0%})"
                        ),
                        failed=len(failing),
                        total=len(items),
                        share=share,
                        indicators=failing,
                    )
                )
    return flags


# --- everything ----------------------------------------------------------------------------


@dataclass(frozen=True)
class PanelPerformance:
    """Everything :func:`panel_performance` computes."""

    evaluators: list[str]
    products: list[str]
    indicators: list[str]
    evaluator_stats: list[EvaluatorIndicatorStats]
    anova: list[PanelAnova]
    tucker1: list[Tucker1]
    manhattan: list[ManhattanBlock]
    profiles: list[Profile]
    flags: list[Flag]
    rules: FlagRules


def panel_performance(
    table: Any,
    rules: FlagRules = FlagRules(),
    method: AnovaMethod = "auto",
    model: EmsModel = "unrestricted",
    standardize: bool = False,
) -> PanelPerformance:
    """The whole panel-performance analysis of a long score table.

    Runs :func:`evaluator_statistics`, :func:`panel_anova` (``method``, ``model``),
    :func:`tucker1` and :func:`manhattan` (``standardize``), :func:`profiles` and
    :func:`performance_flags` (``rules``) on one parsed copy of the table. Outputs are plain
    dataclasses of Python numbers and lists (``dataclasses.asdict`` gives JSON-ready data,
    with NaN where a value is not computable).
    """
    data = _prepare(table)
    stats: list[EvaluatorIndicatorStats] = []
    tuckers: list[Tucker1] = []
    anovas: list[PanelAnova] = []
    for ind in data.indicators:
        t1 = _tucker1(ind, standardize)
        if t1 is not None:
            tuckers.append(t1)
        stats.extend(_indicator_stats(ind, t1))
        anovas.extend(_panel_anova(ind, method, model))
    return PanelPerformance(
        evaluators=data.evaluators,
        products=data.products,
        indicators=[ind.name for ind in data.indicators],
        evaluator_stats=stats,
        anova=anovas,
        tucker1=tuckers,
        manhattan=_manhattan(data, standardize),
        profiles=_profiles(data),
        flags=performance_flags(stats, rules),
        rules=rules,
    )


def panel_flags(table: Any, rules: FlagRules = FlagRules()) -> list[Flag]:
    """The flags of :func:`panel_performance` (the same statistics and rules) without the rest
    of the analysis: no mixed models, no profiles or Manhattan data. ``ValueError`` where
    :func:`panel_performance` raises one (e.g. an indicator with fewer than two products or
    evaluators: no panel ANOVA)."""
    data = _prepare(table)
    stats: list[EvaluatorIndicatorStats] = []
    for ind in data.indicators:
        scored = ~np.isnan(ind.y)
        n_products = int(np.any(scored, axis=(1, 2)).sum())
        n_evaluators = int(np.any(scored, axis=(0, 2)).sum())
        if n_products < 2 or n_evaluators < 2:
            raise ValueError("need at least two products and two evaluators")
        stats.extend(_indicator_stats(ind, _tucker1(ind)))
    return performance_flags(stats, rules)


@dataclass(frozen=True)
class Comparison:
    """The analysis with all evaluators and without the excluded ones."""

    excluded: list[str]
    with_all: PanelPerformance
    without: PanelPerformance
    product_tests: list[dict[str, Any]]
    """Per indicator (and method): the panel's product F and p with and without."""


def _subset(table: Any, exclude: set[str]) -> dict[str, np.ndarray]:
    columns = {name: _column(table, name) for name in COLUMNS}
    keep = np.array([str(v) not in exclude for v in columns["evaluator"]], dtype=bool)
    return {name: values[keep] for name, values in columns.items()}


def compare_without(
    table: Any,
    exclude: Sequence[str],
    rules: FlagRules = FlagRules(),
    method: AnovaMethod = "auto",
    model: EmsModel = "unrestricted",
    standardize: bool = False,
) -> Comparison:
    """:func:`panel_performance` with all evaluators and without those in ``exclude``.

    The flags and statistics of the reduced panel are recomputed from its own data (the panel
    median MSE and the consensus change without the excluded evaluators). ``product_tests``
    lines up the panel's product F test per indicator side by side. Raises ``ValueError`` for
    an unknown evaluator name.
    """
    excluded = {str(e) for e in exclude}
    known = {str(v) for v in _column(table, "evaluator")}
    if unknown := sorted(excluded - known):
        raise ValueError(f"unknown evaluators: {unknown}")
    full = panel_performance(table, rules, method, model, standardize)
    reduced = panel_performance(_subset(table, excluded), rules, method, model, standardize)
    after = {(a.indicator, a.method): a for a in reduced.anova}
    tests = []
    for a in full.anova:
        b = after.get((a.indicator, a.method))
        tests.append(
            {
                "indicator": a.indicator,
                "method": a.method,
                "f_with": a.product.f,
                "p_with": a.product.p,
                "f_without": b.product.f if b else None,
                "p_without": b.product.p if b else None,
            }
        )
    return Comparison(sorted(excluded), full, reduced, tests)

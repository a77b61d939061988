"""Panel performance of a rating session (``GET /api/sessions/{id}/panel``).

Every number that cannot be computed (an F of constant scores, a correlation over fewer than
three products) is ``null``. Evaluators are named by id and name; products are
``"Vehicle A | start_30"`` (a vehicle's blind label and a condition), or the vehicles' labels
when the analysis is asked for one condition.
"""

from __future__ import annotations

from pydantic import BaseModel, Field


class PanelEvaluator(BaseModel):
    """An evaluator of the analysis, with the criteria they are flagged on."""

    evaluator_id: int
    name: str
    flags: list[str] = Field(description="discrimination, repeatability, agreement (failed)")


class EvaluatorIndicatorOut(BaseModel):
    """One evaluator's performance on one indicator (PanelCheck's per-assessor statistics)."""

    evaluator_id: int
    name: str
    indicator: str
    n_products: int
    n_scores: int
    f: float | None = Field(description="one-way ANOVA F across the products")
    p: float | None
    df_between: int
    df_within: int
    f_critical_05: float | None = Field(description="F at p = 0.05 for these degrees of freedom")
    f_critical_01: float | None
    mse: float | None = Field(description="residual mean square: the variance between replicates")
    mse_ratio: float | None = Field(description="mse over the panel's median MSE")
    mean: float
    sd: float | None
    range: float | None = Field(description="largest minus smallest product mean")
    agreement: float | None = Field(
        description="correlation of the product means with the other evaluators' mean"
    )
    n_common_products: int
    tucker1_pc1: float | None
    tucker1_pc2: float | None


class AnovaRowOut(BaseModel):
    """One source of the panel's mixed-model ANOVA."""

    source: str = Field(description="product, evaluator, product:evaluator or error")
    df: float
    ss: float | None
    ms: float | None
    f: float | None
    p: float | None
    denominator: str | None = Field(description="the source whose mean square divides")
    df_denominator: float | None


class PanelAnovaOut(BaseModel):
    """The panel's mixed model of one indicator: product fixed, evaluator and product ×
    evaluator random, replicates as error."""

    indicator: str
    method: str = Field(description="ems (balanced data) or reml")
    model: str
    balanced: bool
    n_products: int
    n_evaluators: int
    n_replicates: int | None
    n_scores: int
    rows: list[AnovaRowOut]
    variance_components: dict[str, float | None]
    converged: bool
    notes: list[str]
    product_f: float | None = Field(description="the vehicle (product) effect's F test")
    product_p: float | None
    disagreement_f: float | None = Field(
        description="the product × evaluator interaction's F: the panel's disagreement"
    )
    disagreement_p: float | None


class LoadingOut(BaseModel):
    """An evaluator's Tucker-1 correlation loadings."""

    evaluator_id: int
    name: str
    pc1: float | None
    pc2: float | None


class Tucker1Out(BaseModel):
    """Tucker-1 of one indicator: PCA of the evaluators' centred product means."""

    indicator: str
    products: list[str]
    explained: list[float] = Field(description="share of the variance per component")
    loadings: list[LoadingOut]
    scores: list[tuple[float, float]] = Field(description="per product: common scores PC1, PC2")


class ManhattanRowOut(BaseModel):
    """One evaluator's cumulative explained variance of each indicator."""

    evaluator_id: int
    name: str
    explained: list[list[float | None]] = Field(
        description="[indicator][k]: share explained by the evaluator's first k + 1 components"
    )


class ManhattanOut(BaseModel):
    """Manhattan plot data of the products that share one set of indicators."""

    indicators: list[str]
    products: list[str]
    evaluators: list[ManhattanRowOut]


class ProfileLine(BaseModel):
    """One evaluator's product means in a profile plot."""

    evaluator_id: int
    name: str
    means: list[float | None]


class ProfileOut(BaseModel):
    """Profile plot of one indicator: products in increasing panel mean."""

    indicator: str
    products: list[str]
    panel_mean: list[float | None]
    evaluators: list[ProfileLine]


class FlagOut(BaseModel):
    """An evaluator flagged on one criterion, with the rule and the numbers behind it."""

    evaluator_id: int
    name: str
    kind: str = Field(description="discrimination, repeatability or agreement")
    text: str = Field(description="the flag in plain words")
    rule: str
    failed: int
    total: int
    share: float
    indicators: dict[str, float | None] = Field(
        description="the failing indicators with the evaluator's value (p, MSE ratio or r)"
    )


class FlagRulesOut(BaseModel):
    """The thresholds the flags were raised with."""

    alpha: float
    mse_ratio: float
    min_agreement: float
    share: float


class ProductTestOut(BaseModel):
    """The panel's product F test of one indicator with and without the flagged evaluators."""

    indicator: str
    method: str
    f_with: float | None
    p_with: float | None
    f_without: float | None
    p_without: float | None


class WithoutFlaggedOut(BaseModel):
    """The panel's tests without the flagged evaluators (their scores are kept, only left out
    of this comparison)."""

    excluded: list[int]
    kept: list[int]
    product_tests: list[ProductTestOut]


class PanelOut(BaseModel):
    """PanelCheck's analyses of a rating session's scores (vehicles × conditions × indicators
    × evaluators × replicates)."""

    session_id: int
    session_name: str = Field(description="the session's name (for the page's title)")
    conditions: list[str] = Field(description="the session's conditions, in session order")
    condition: str | None = Field(description="the one condition analysed (products: vehicles)")
    replicates: int
    include_nonconforming: bool
    n_scores: int
    products: list[str]
    indicators: list[str]
    vehicles: dict[str, str] = Field(description="blind label -> vehicle name")
    evaluators: list[PanelEvaluator]
    evaluator_stats: list[EvaluatorIndicatorOut]
    anova: list[PanelAnovaOut]
    tucker1: list[Tucker1Out]
    manhattan: list[ManhattanOut]
    profiles: list[ProfileOut]
    flags: list[FlagOut]
    rules: FlagRulesOut
    without_flagged: WithoutFlaggedOut | None = Field(
        description="the product tests without the flagged evaluators; null when none is"
    )
    notes: list[str] = Field(description="what the data allow and do not, in plain words")

"""Panel performance of a rating session (admin): PanelCheck's analyses of the evaluators'
discrimination, repeatability, scale use and agreement, the panel's mixed-model ANOVA and the
flags (:mod:`backend.services.analysis.performance`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from backend.deps import AdminOnly, DbSession, IncludeNonconforming
from backend.errors import error_responses
from backend.panel.performance import FlagRules
from backend.schemas import Identifier, PanelOut, RowIdParam
from backend.services.analysis import performance as service
from backend.services.exports import CSV_RESPONSE, Format, csv_response

router = APIRouter(
    prefix="/api/sessions/{session_id}",
    tags=["analysis"],
    dependencies=AdminOnly,
    responses=error_responses(401, 403, 404, 409, 422),
)

DEFAULT_RULES = FlagRules()
ConditionQuery = Annotated[
    Identifier | None,
    Query(
        description="one of the session's conditions: its vehicles are the products; "
        "default: every condition (products: vehicle × condition)",
    ),
]
Alpha = Annotated[
    float, Query(gt=0.0, lt=1.0, description="an evaluator's F test fails above this p")
]
MseRatio = Annotated[
    float,
    Query(gt=0.0, le=100.0, description="MSE above this times the panel's median fails"),
]
MinAgreement = Annotated[
    float,
    Query(ge=-1.0, le=1.0, description="correlation with the others' mean below this fails"),
]
Share = Annotated[
    float,
    Query(ge=0.0, lt=1.0, description="flagged when failing more than this share of indicators"),
]


@router.get("/panel", response_model=PanelOut, responses=CSV_RESPONSE)
def session_panel(
    session_id: RowIdParam,
    db: DbSession,
    format: Format = "json",
    condition: ConditionQuery = None,
    alpha: Alpha = DEFAULT_RULES.alpha,
    mse_ratio: MseRatio = DEFAULT_RULES.mse_ratio,
    min_agreement: MinAgreement = DEFAULT_RULES.min_agreement,
    share: Share = DEFAULT_RULES.share,
    include_nonconforming: IncludeNonconforming = False,
) -> PanelOut | Response:
    """Per evaluator and indicator: discrimination (one-way ANOVA F and p across the
    products), repeatability (MSE across replicates), scale use (mean, SD, range) and
    agreement (correlation with the others, Tucker-1 loadings); profiles, Tucker-1 and
    Manhattan data; the panel's mixed model per indicator (vehicle fixed, evaluator and
    vehicle × evaluator random, replicate error: the vehicle effect's F test and the
    interaction as the disagreement); the flags in plain words, and the vehicle tests without
    the flagged evaluators. ``format=csv`` gives the per-evaluator × indicator table. 409 for
    a session without scores to analyse (a difference test or staircase, or scores that
    do not allow the analysis yet)."""
    rules = FlagRules(alpha=alpha, mse_ratio=mse_ratio, min_agreement=min_agreement, share=share)
    out, text = service.panel_with_json(db, session_id, rules, condition, include_nonconforming)
    if format == "csv":
        return csv_response(service.panel_csv(out), f"session-{session_id}-panel.csv")
    # the body is the PanelOut's JSON, serialized once and kept with it in the cache
    return Response(content=text, media_type="application/json")

"""Results analysis of a session (admin): the paper's figures, the per-indicator table with the
objective metrics beside the panel's scores, agreement, objective vs subjective, and exports.

Every endpoint loads the session once (:func:`backend.services.analysis.panel.load_panel`);
the views are built by :mod:`backend.services.analysis` (the vehicles against the session's
reference vehicle by :mod:`backend.services.analysis.reference`). ``evaluators`` chooses whose
scores the statistics use (default: everyone for the cells, the largest complete subset for the
agreement; :mod:`backend.services.analysis.selection`), ``ci`` the cells' interval. Drives that
did not follow their condition (their metrics and the scores given for them) are left out when
the panel is loaded, unless ``include_nonconforming=true``; the selection applies on top.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from backend.deps import AdminOnly, CiQuery, DbSession, ExcludeFlagged, IncludeNonconforming
from backend.domain import CiMethod, MetricSource
from backend.errors import error_responses
from backend.schemas import (
    AgreementOut,
    FiguresOut,
    IndicatorRow,
    MetricRow,
    ObjectiveOut,
    ReferenceMetricRow,
    RowIdParam,
    SessionAnalysis,
)
from backend.services.analysis import reference, report
from backend.services.analysis import selection as chooser
from backend.services.analysis.agreement import agreement
from backend.services.analysis.panel import load_panel
from backend.services.analysis.performance import excluding_flagged
from backend.services.exports import CSV_RESPONSE, Format, csv_response
from backend.services.statistics import DEFAULT_OUTLIER_THRESHOLD
from sim_core.ratings import load_transfer_functions

router = APIRouter(
    prefix="/api/sessions/{session_id}/analysis",
    tags=["analysis"],
    dependencies=AdminOnly,
    responses=error_responses(401, 403, 404, 409, 422),
)

SourceQuery = Annotated[
    MetricSource, Query(description="objective metric from the recorded drives or a headless run")
]
Threshold = Annotated[
    float, Query(ge=-1.0, le=1.0, description="rater-vs-rest rho below which a rater is flagged")
]
EvaluatorsQuery = Annotated[
    str | None,
    Query(
        max_length=1000,
        description="comma-separated evaluator ids whose scores every statistic uses; "
        "default: all for the cells, the largest complete subset for the agreement",
    ),
]


def _views(
    db: DbSession, session_id: int, evaluators: str | None, include_nonconforming: bool
) -> chooser.Views:
    ids = chooser.parse_evaluators(evaluators)
    return chooser.choose(load_panel(db, session_id, include_nonconforming), ids)


@router.get("")
def session_analysis(
    session_id: RowIdParam,
    db: DbSession,
    source: SourceQuery = MetricSource.DRIVES,
    threshold: Threshold = DEFAULT_OUTLIER_THRESHOLD,
    ci: CiQuery = CiMethod.BOOTSTRAP,
    evaluators: EvaluatorsQuery = None,
    include_nonconforming: IncludeNonconforming = False,
    exclude_flagged: ExcludeFlagged = False,
) -> SessionAnalysis:
    """Everything the results page shows, from one load: figures, indicator table,
    agreement and objective vs subjective; ``roster`` lists every evaluator, ``panel``
    describes those behind the means (size, genders, driving experience).
    ``exclude_flagged=true`` uses the chosen evaluators without those the panel performance
    flags (the selection names them)."""
    ids = chooser.parse_evaluators(evaluators)
    if exclude_flagged:
        ids = excluding_flagged(db, session_id, ids, include_nonconforming)
    return report.session_analysis(
        db, session_id, source, threshold, ci, ids, include_nonconforming
    )


@router.get("/figures")
def session_figures(
    session_id: RowIdParam,
    db: DbSession,
    ci: CiQuery = CiMethod.BOOTSTRAP,
    evaluators: EvaluatorsQuery = None,
    include_nonconforming: IncludeNonconforming = False,
) -> FiguresOut:
    """The paper's Figs. 11–21 as chart data: per figure and variant, mean, 95 % CI
    (``ci_method``), n and the paper panel's mean over (condition, indicator)."""
    views = _views(db, session_id, evaluators, include_nonconforming)
    rows = report.indicator_rows(views.means, load_transfer_functions(), ci)
    return report.figures(views.means, rows, views.means_selection, ci)


@router.get("/indicators", response_model=list[IndicatorRow], responses=CSV_RESPONSE)
def session_indicators(
    session_id: RowIdParam,
    db: DbSession,
    format: Format = "json",
    ci: CiQuery = CiMethod.BOOTSTRAP,
    evaluators: EvaluatorsQuery = None,
    include_nonconforming: IncludeNonconforming = False,
) -> list[IndicatorRow] | Response:
    """Per variant × condition × indicator: mean, SD, n, 95 % CI (``ci_method``), min/max, the
    paper panel's mean, and each objective metric of the indicator from the recorded drives
    and from the newest headless run side by side; ``format=csv`` gives one row per cell and
    metric."""
    views = _views(db, session_id, evaluators, include_nonconforming)
    rows = report.indicator_rows(views.means, load_transfer_functions(), ci)
    if format == "csv":
        return csv_response(report.indicators_csv(rows), f"session-{session_id}-indicators.csv")
    return rows


@router.get("/agreement")
def session_agreement(
    session_id: RowIdParam,
    db: DbSession,
    threshold: Threshold = DEFAULT_OUTLIER_THRESHOLD,
    evaluators: EvaluatorsQuery = None,
    include_nonconforming: IncludeNonconforming = False,
) -> AgreementOut:
    """ICC(2,1) and ICC(2,k) with CIs, Kendall's W and Krippendorff's alpha (ordinal) per
    category and overall; each evaluator's correlation with the rest of the panel, flagged
    below ``threshold``. ``missing`` states how missing scores are handled, ``selection``
    which evaluators were used and who was left out why."""
    views = _views(db, session_id, evaluators, include_nonconforming)
    return agreement(views.agreement, threshold, views.agreement_selection)


@router.get("/objective")
def session_objective(
    session_id: RowIdParam,
    db: DbSession,
    source: SourceQuery = MetricSource.DRIVES,
    evaluators: EvaluatorsQuery = None,
    include_nonconforming: IncludeNonconforming = False,
) -> ObjectiveOut:
    """Per transfer term (``category.indicator.metric``): objective metric vs panel mean per
    variant × condition, Spearman's rho, the current transfer curve and the latest refit."""
    views = _views(db, session_id, evaluators, include_nonconforming)
    model = load_transfer_functions()
    rows = report.indicator_rows(views.means, model)
    return report.objective(db, views.means, rows, source, model)


@router.get("/reference", response_model=list[ReferenceMetricRow], responses=CSV_RESPONSE)
def session_reference_metrics(
    session_id: RowIdParam,
    db: DbSession,
    format: Format = "json",
    source: SourceQuery = MetricSource.DRIVES,
    include_nonconforming: IncludeNonconforming = False,
) -> list[ReferenceMetricRow] | Response:
    """Each compared vehicle against the session's reference vehicle, per condition and
    objective metric: both values (the mean over the recorded drives, or the newest headless
    run's), ``difference`` = vehicle − reference and ``ratio`` = vehicle / reference;
    ``format=csv`` for a file. 409 when the session has no reference."""
    rows = reference.reference_rows(db, session_id, source, include_nonconforming)
    if format == "csv":
        return csv_response(reference.reference_csv(rows), f"session-{session_id}-reference.csv")
    return rows


@router.get("/metrics", response_model=list[MetricRow], responses=CSV_RESPONSE)
def session_metrics(
    session_id: RowIdParam,
    db: DbSession,
    format: Format = "json",
    include_nonconforming: IncludeNonconforming = False,
) -> list[MetricRow] | Response:
    """Objective metrics in long form: every recorded drive's (``source: drives``) and the
    matching headless runs' (``source: headless``); ``format=csv`` for a file."""
    rows = report.metric_rows(db, load_panel(db, session_id, include_nonconforming))
    if format == "csv":
        return csv_response(report.metrics_csv(rows), f"session-{session_id}-metrics.csv")
    return rows

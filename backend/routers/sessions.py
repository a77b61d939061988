"""Evaluation sessions (admin): set-up with trial order and invites, status, progress and the
per-cell results. Each write is one transaction (:mod:`backend.services.sessions`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from backend.deps import (
    AdminOnly,
    BaseUrl,
    CiQuery,
    DbSession,
    ExcludeFlagged,
    IncludeNonconforming,
    LiveDrivesDep,
    TraceStoreDep,
)
from backend.domain import CiMethod, SessionStatus, SocketCutoff
from backend.errors import error_responses
from backend.schemas import (
    DiscriminationOut,
    Invite,
    ProgressOut,
    ResultsOut,
    RowIdParam,
    SessionCreate,
    SessionCreated,
    SessionCuesIn,
    SessionOut,
    StaircaseOut,
)
from backend.services import sessions as service
from backend.services import sets as set_service
from backend.services import staircase as staircase_service
from backend.services.analysis.performance import excluding_flagged
from backend.services.analysis.selection import parse_evaluators
from backend.services.exports import CSV_RESPONSE, Format, csv_response

router = APIRouter(
    prefix="/api/sessions",
    tags=["sessions"],
    dependencies=AdminOnly,
    responses=error_responses(401, 403, 404, 409, 422),
)


@router.post("", status_code=status.HTTP_201_CREATED)
def create_session(body: SessionCreate, db: DbSession, base_url: BaseUrl) -> SessionCreated:
    """Create a draft session with its trials in per-evaluator order; returns the invites."""
    return service.create_session(db, body, base_url)


@router.get("")
def list_sessions(db: DbSession) -> list[SessionOut]:
    """Every session, newest first, with its completeness."""
    return service.list_sessions(db)


@router.get("/{session_id}")
def get_session(session_id: RowIdParam, db: DbSession) -> SessionOut:
    """One session."""
    return service.session_out(db, service.load_session(db, session_id))


@router.post("/{session_id}/open")
def open_session(session_id: RowIdParam, db: DbSession, drives: LiveDrivesDep) -> SessionOut:
    """Open a draft (or re-open a closed) session: evaluators may drive and score; their open
    pages are told (status socket)."""
    opened = service.set_status(db, session_id, SessionStatus.OPEN)
    drives.session_changed(session_id, SessionStatus.OPEN)
    return opened


@router.put("/{session_id}/cues")
def set_cues(session_id: RowIdParam, body: SessionCuesIn, db: DbSession) -> SessionOut:
    """Give the session a new cue profile (``null``: no cues); 409 once any of its trials was
    driven, so that every evaluator of a session drives with the same cues."""
    return service.set_cues(db, session_id, body.cues)


@router.post("/{session_id}/close")
def close_session(session_id: RowIdParam, db: DbSession, drives: LiveDrivesDep) -> SessionOut:
    """Close an open session: scores are frozen (writes get 409); its evaluators' live drive
    sockets are closed (4423) and their running drives discarded; their open pages are told
    (status socket)."""
    closed = service.set_status(db, session_id, SessionStatus.CLOSED)
    drives.end_sockets(SocketCutoff.SESSION_CLOSED, session_id=session_id)
    drives.session_changed(session_id, SessionStatus.CLOSED)
    return closed


@router.delete("/{session_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_session(
    session_id: RowIdParam, db: DbSession, store: TraceStoreDep, drives: LiveDrivesDep
) -> None:
    """Delete a session with its evaluators, trials, scores and recorded traces; its live drive
    sockets are closed (4404) and their running drives discarded."""
    service.delete_session(db, store, session_id)
    drives.end_sockets(SocketCutoff.SESSION_DELETED, session_id=session_id)


@router.post("/{session_id}/evaluators/{evaluator_id}/invite")
def renew_invite(
    session_id: RowIdParam,
    evaluator_id: RowIdParam,
    db: DbSession,
    base_url: BaseUrl,
    drives: LiveDrivesDep,
) -> Invite:
    """Issue a new token (and link) for an evaluator; the old one stops working: a drive socket
    open with it is closed (4410) and its running drive discarded."""
    invite = service.renew_invite(db, session_id, evaluator_id, base_url)
    drives.end_sockets(SocketCutoff.REVOKED, evaluator_id=evaluator_id)
    return invite


@router.get("/{session_id}/progress")
def progress(session_id: RowIdParam, db: DbSession) -> ProgressOut:
    """Evaluators × (variant × condition): ``scored``, ``partial``, ``driven`` or ``pending``."""
    return service.progress(db, session_id)


@router.get("/{session_id}/results", response_model=ResultsOut, responses=CSV_RESPONSE)
def results(
    session_id: RowIdParam,
    db: DbSession,
    format: Format = "json",
    ci: CiQuery = CiMethod.BOOTSTRAP,
    evaluators: Annotated[
        str | None,
        Query(max_length=1000, description="comma-separated evaluator ids; default: all"),
    ] = None,
    include_nonconforming: IncludeNonconforming = False,
    exclude_flagged: ExcludeFlagged = False,
) -> ResultsOut | Response:
    """Per variant × condition × indicator: mean, SD, n, 95 % CI, completeness; category means.

    ``ci`` chooses the interval (``ci_method``: percentile bootstrap by default, or Student's
    t), ``evaluators`` whose scores count; scores given for drives that did not follow their
    condition are left out unless ``include_nonconforming=true``; ``exclude_flagged=true``
    leaves out the evaluators the panel performance flags (of those chosen; ``evaluator_ids``
    says who is left). ``format=csv`` gives the per-cell table as a file.
    """
    ids = parse_evaluators(evaluators)
    if exclude_flagged:
        ids = excluding_flagged(db, session_id, ids, include_nonconforming)
    result = service.results(db, session_id, ci, ids, include_nonconforming)
    if format == "csv":
        return csv_response(service.results_csv(result), f"session-{session_id}-results.csv")
    return result


@router.get("/{session_id}/discrimination")
def discrimination(
    session_id: RowIdParam,
    db: DbSession,
    alpha: Annotated[
        float, Query(gt=0.0, lt=0.5, description="significance level of the one-sided test")
    ] = 0.05,
    power: Annotated[
        float, Query(ge=0.5, lt=1.0, description="the power the sample size is computed for")
    ] = 0.8,
    d_prime: Annotated[
        float | None,
        Query(
            gt=0.0,
            le=6.0,
            description="the d′ to detect in the sample size; default: the observed d′",
        ),
    ] = None,
) -> DiscriminationOut:
    """The result of a difference test (triangle, duo–trio, paired comparison) per condition
    and pooled: answers, correct answers, the exact one-sided binomial p against chance (1/3
    or 1/2), Thurstonian d′ with its standard error and interval, and the evaluators needed
    for ``power`` at ``alpha``. 409 for a rating session or a staircase."""
    session = service.load_session(db, session_id)
    return set_service.discrimination(db, session, alpha, power, d_prime)


@router.get("/{session_id}/staircase")
def staircase(session_id: RowIdParam, db: DbSession) -> StaircaseOut:
    """The result of a staircase session: each evaluator's pairs (level, the comparison's
    value, the answer), reversals, threshold and psychometric fit (probit or logit GLM: the
    JND and the point of subjective equality with confidence intervals), and the panel's fit
    of every answer pooled. 409 for a session of another kind."""
    return staircase_service.result(db, service.load_session(db, session_id))

"""A session's trials, recorded traces, scores and sets of drives, for its evaluators and the
admin.

An evaluator's token works only for their own session, trials, scores and sets (403
otherwise); the admin sees everyone's. Scores and answers are written by evaluators only,
while the session is open.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from backend.deps import (
    CurrentEvaluator,
    CurrentPrincipal,
    DbSession,
    LiveDrivesDep,
    TracePoints,
    TraceStoreDep,
)
from backend.errors import error_responses
from backend.schemas import (
    AnswerIn,
    RowIdParam,
    ScoreOut,
    ScoresSubmit,
    SetOut,
    TraceOut,
    TrialOut,
)
from backend.services import sessions as service
from backend.services.exports import CSV_RESPONSE, Format, csv_response

router = APIRouter(
    prefix="/api/sessions/{session_id}",
    tags=["sessions"],
    responses=error_responses(401, 403, 404, 409, 422),
)


@router.get("/trials")
def list_trials(
    session_id: RowIdParam, principal: CurrentPrincipal, db: DbSession, drives: LiveDrivesDep
) -> list[TrialOut]:
    """An evaluator's own trials in their assigned order; the admin gets every trial.
    ``drive_running`` marks a trial whose drive runs now (a page loaded meanwhile resumes it)."""
    return service.list_trials(db, session_id, principal, drives.running_trials())


@router.get("/trials/{trial_id}/trace")
def trial_trace(
    session_id: RowIdParam,
    trial_id: RowIdParam,
    principal: CurrentPrincipal,
    db: DbSession,
    store: TraceStoreDep,
    points: TracePoints = 1000,
) -> TraceOut:
    """The recorded drive of a trial, downsampled (its evaluator or the admin)."""
    return service.trial_trace(db, store, session_id, trial_id, principal, points)


History = Annotated[
    bool,
    Query(
        description="also the scores of earlier drives of the trials (admin only), with "
        "superseded_at set"
    ),
]


@router.get("/scores", response_model=list[ScoreOut], responses=CSV_RESPONSE)
def list_scores(
    session_id: RowIdParam,
    principal: CurrentPrincipal,
    db: DbSession,
    format: Format = "json",
    history: History = False,
) -> list[ScoreOut] | Response:
    """Raw scores of the trials' current drives: an evaluator's own, or (admin) everyone's;
    ``history=true`` (admin) adds the scores of earlier drives, which a trial's re-drive moved
    to its history; ``format=csv`` for a file (its ``variant`` column is empty for evaluators
    of a blinded session)."""
    session, pairs = service.visible_scores(db, session_id, principal, history)
    if format == "csv":
        text = service.scores_csv(principal, session, pairs)
        return csv_response(text, f"session-{session_id}-scores.csv")
    return service.scores_out(principal, session, pairs)


@router.put("/scores")
def put_scores(
    session_id: RowIdParam, body: ScoresSubmit, evaluator: CurrentEvaluator, db: DbSession
) -> list[ScoreOut]:
    """Create or update the caller's scores (one transaction; re-submitting updates).

    Only the caller's own trials, only the indicators of each trial's category, only while the
    session is open (else 409), only driven trials unless the session allows scoring without a
    drive (else 409 naming the trial).
    """
    return service.put_scores(db, session_id, evaluator, body)


@router.get("/sets")
def list_sets(session_id: RowIdParam, principal: CurrentPrincipal, db: DbSession) -> list[SetOut]:
    """The sets of drives of a difference test or staircase, each with its question: an
    evaluator's own in their order (drive numbers only), or (admin) everyone's with the
    serving order, the vehicles and the right answer. Empty for a rating session."""
    return service.list_sets(db, session_id, principal)


@router.post("/sets/{set_id}/answer")
def answer_set(
    session_id: RowIdParam,
    set_id: RowIdParam,
    body: AnswerIn,
    evaluator: CurrentEvaluator,
    db: DbSession,
) -> SetOut:
    """Answer one of the caller's sets with the number of a drive (the question says which
    ones it offers, else 422 on ``drive``): once, after the set's drives unless the session
    allows answering without a drive, while the session is open (else 409). A staircase's
    answer sets the level of its next pair."""
    return service.answer_set(db, session_id, set_id, evaluator, body)

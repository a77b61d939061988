"""Evaluation sessions: set-up with trial order and invites, status, progress, trials and
scores, and the per-cell results.

Scores belong to the drive of their trial they were given for: when a trial is driven again,
its scores move to the score history (``backend.drive.manager``), and the scores endpoints,
progress and results see only the current ones (the admin can read the history). A stored
drive that did not follow its condition (``Trial.protocol_ok`` false) is left out of the
results, with its scores, unless ``include_nonconforming`` is asked for.

A session may have a reference vehicle (``SessionCreate.reference``): in every condition each
evaluator drives it first (``Reference``, never blinded), then the session's vehicles. Unless
the session scores it (``score_reference``) its trials are drive-only: they count toward no
completeness, and scoring them is a 409; re-driving it moves no scores.

Every function takes the request's ORM session and commits its one write transaction itself.
Access rules: an evaluator (``Principal.evaluator``) sees only their own session, trials and
scores (:func:`check_access`); admin-only operations are guarded by the routers.
"""

from __future__ import annotations

import secrets
from collections.abc import Collection, Sequence
from datetime import datetime
from typing import Any, Literal, NamedTuple

import numpy as np
from fastapi import HTTPException, status
from sqlalchemy import func, select, true
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session, contains_eager, selectinload

from backend.auth import AuthError, Principal, hash_token, new_token
from backend.catalog import condition_out, scale_out, validate_condition_ids, validate_indicator
from backend.domain import (
    DIFFERENCE_KINDS,
    SESSION_TRANSITIONS,
    SET_KINDS,
    CiMethod,
    SessionKind,
    SessionStatus,
    TrialState,
)
from backend.errors import FieldError
from backend.models import (
    EvaluationSession,
    Evaluator,
    Score,
    ScoreHistory,
    SessionCondition,
    SessionVariant,
    Trial,
    TrialSet,
    utcnow,
)
from backend.ordering import REFERENCE_LABEL, blind_labels, replicated_order
from backend.schemas import (
    DEFAULT_EVALUATORS,
    AnswerIn,
    CategoryMeanOut,
    CellOut,
    EvaluatorIn,
    EvaluatorOut,
    Invite,
    MeOut,
    ProgressColumn,
    ProgressOut,
    ResultsOut,
    ScoreOut,
    ScoresSubmit,
    SessionCreate,
    SessionCreated,
    SessionOut,
    SessionVariantOut,
    SetOut,
    TraceOut,
    TrialOut,
    VariantRef,
)
from backend.schemas.cues import CueProfile
from backend.services import sets as set_service
from backend.services import staircase as staircase_service
from backend.services.blinding import VisibleVehicle, visible_vehicle
from backend.services.cells import (
    CI_DESCRIPTIONS,
    CONFIDENCE,
    DEFAULT_CI,
    Cell,
    CellResult,
    ScoreMatrix,
    category_means,
)
from backend.services.exports import csv_text
from backend.traces import TraceStore, trace_out
from backend.vehicles import VehicleSpec, resolve_vehicle, session_variant_spec
from sim_core.conditions import CONDITIONS

SCORE_COLUMNS = [
    "session_id",
    "evaluator_id",
    "evaluator",
    "session_variant_id",
    "label",
    "variant",
    "condition",
    "replicate",
    "category",
    "indicator",
    "score",
    "comment",
    "created_at",
    "updated_at",
    "drive_number",
    "superseded_at",
]
CELL_COLUMNS = list(CellOut.model_fields)


# --- loading ------------------------------------------------------------------------------


def load_session(
    db: Session, session_id: int, lock: Literal["share", "update"] | None = None
) -> EvaluationSession:
    """The session or 404; ``lock`` takes a row lock (PostgreSQL) for status-dependent writes."""
    query = select(EvaluationSession).where(EvaluationSession.id == session_id)
    if lock is not None:
        query = query.with_for_update(read=lock == "share").execution_options(
            populate_existing=True
        )
    found = db.scalars(query).one_or_none()
    if found is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no session {session_id}")
    return found


def check_access(principal: Principal, session_id: int) -> None:
    """403 for an evaluator's token used on another session (the admin may see every one)."""
    if principal.evaluator is not None and principal.evaluator.session_id != session_id:
        raise AuthError(status.HTTP_403_FORBIDDEN, "this token belongs to another session")


def session_cells(session: EvaluationSession) -> list[Cell]:
    """The session's cells: variant × condition × indicator, in session order (the scored
    vehicles: the reference after the others when it is scored)."""
    return [
        Cell(v.id, c, CONDITIONS[c].category, indicator)
        for v in session.scored_variants
        for c in session.condition_ids
        for indicator in CONDITIONS[c].indicators
    ]


def conforming(include_nonconforming: bool = False) -> Any:
    """The SQL condition on ``Trial`` of the drives the results count: those that followed
    their condition or were not checked (all, with ``include_nonconforming``)."""
    return true() if include_nonconforming else Trial.protocol_ok.is_not(False)


def nonconforming_drives(db: Session, session_id: int) -> int:
    """How many of the session's stored drives did not follow their condition."""
    query = (
        select(func.count(Trial.id))
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id, Trial.protocol_ok.is_(False))
    )
    return int(db.scalar(query) or 0)


def load_score_matrix(
    db: Session, session: EvaluationSession, include_nonconforming: bool = False
) -> ScoreMatrix:
    """The session's current scores as cells × evaluators (one query), without those of
    drives that did not follow their condition unless ``include_nonconforming``. With
    replicates, an evaluator's value of a cell is the mean of their replicates' scores (so a
    cell's n counts evaluators)."""
    cells = session_cells(session)
    evaluator_ids = [e.id for e in session.evaluators]
    column = {e: j for j, e in enumerate(evaluator_ids)}
    row_of = {(c.variant, c.condition, c.indicator): i for i, c in enumerate(cells)}
    total = np.zeros((len(cells), len(evaluator_ids)))
    count = np.zeros((len(cells), len(evaluator_ids)))
    query = (
        select(
            Trial.evaluator_id,
            Trial.session_variant_id,
            Trial.condition_id,
            Score.indicator,
            Score.value,
        )
        .join(Trial, Score.trial_id == Trial.id)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session.id, conforming(include_nonconforming))
    )
    for evaluator_id, variant_id, condition_id, indicator, value in db.execute(query):
        row = row_of.get((variant_id, condition_id, indicator))
        if row is not None:
            total[row, column[evaluator_id]] += value
            count[row, column[evaluator_id]] += 1
    matrix = np.divide(total, count, out=np.full(total.shape, np.nan), where=count > 0)
    return ScoreMatrix(cells, evaluator_ids, matrix)


class _TrialRow(NamedTuple):
    """A trial with the number of its scores (:func:`_trial_rows`)."""

    id: int
    evaluator_id: int
    session_variant_id: int
    condition_id: str
    replicate: int
    finished_at: datetime | None
    n_scores: int
    set_id: int | None = None
    answered: bool = False


def _trial_rows(db: Session, session_id: int) -> list[_TrialRow]:
    """Every trial of a session with the number of its scores (and, a drive of a set,
    whether the set is answered)."""
    query = (
        select(
            Trial.id,
            Trial.evaluator_id,
            Trial.session_variant_id,
            Trial.condition_id,
            Trial.replicate,
            Trial.finished_at,
            func.count(Score.id),
            Trial.set_id,
            TrialSet.answer.is_not(None),
        )
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .outerjoin(Score, Score.trial_id == Trial.id)
        .outerjoin(TrialSet, Trial.set_id == TrialSet.id)
        .where(Evaluator.session_id == session_id)
        .group_by(Trial.id, TrialSet.id)
    )
    return [_TrialRow(*row) for row in db.execute(query)]


def trial_state(condition_id: str, finished_at: datetime | None, n_scores: int) -> TrialState:
    """How far a trial got: every indicator scored, some, driven only, or nothing yet."""
    if n_scores >= len(CONDITIONS[condition_id].indicators):
        return TrialState.SCORED
    if n_scores:
        return TrialState.PARTIAL
    return TrialState.DRIVEN if finished_at is not None else TrialState.PENDING


def _row_state(row: _TrialRow) -> TrialState:
    if row.set_id is not None:  # a drive of a set: scored once the set is answered
        if row.answered:
            return TrialState.SCORED
        return TrialState.DRIVEN if row.finished_at is not None else TrialState.PENDING
    return trial_state(row.condition_id, row.finished_at, row.n_scores)


def _scored_rows(session: EvaluationSession, rows: Sequence[_TrialRow]) -> list[_TrialRow]:
    """The trials among ``rows`` that take scores (not those of a drive-only reference)."""
    scored = {v.id for v in session.scored_variants}
    return [r for r in rows if r.session_variant_id in scored]


# --- API forms ----------------------------------------------------------------------------


def variant_out(session_variant: SessionVariant) -> SessionVariantOut:
    """A session variant with the vehicle it stands for."""
    spec = session_variant_spec(session_variant)
    return SessionVariantOut(
        id=session_variant.id,
        label=session_variant.label,
        name=spec.name,
        preset=spec.preset,
        variant_id=spec.variant_id,
        overrides=spec.overrides,
        reference=session_variant.reference,
    )


def variant_ref(session_variant: SessionVariant) -> VariantRef:
    """A session variant as results name it (id, blind label, vehicle name)."""
    return VariantRef(
        session_variant_id=session_variant.id,
        label=session_variant.label,
        variant=session_variant_spec(session_variant).name,
    )


def session_out(db: Session, session: EvaluationSession) -> SessionOut:
    """A session with its completeness (evaluator × variant × condition cells scored)."""
    rows = _scored_rows(session, _trial_rows(db, session.id))
    scored = sum(1 for r in rows if _row_state(r) == TrialState.SCORED)
    reference = session.reference_variant
    return SessionOut(
        id=session.id,
        name=session.name,
        description=session.description,
        status=session.status,
        kind=session.kind,
        attribute=(session.design or {}).get("attribute"),
        staircase=(session.design or {}).get("staircase"),
        blinded=session.blinded,
        engineering_readouts=session.engineering_readouts,
        allow_scoring_without_drive=session.allow_scoring_without_drive,
        cues=CueProfile.model_validate(session.cues) if session.cues is not None else None,
        score_reference=session.score_reference,
        replicates=session.replicates,
        seed=session.seed,
        created_at=session.created_at,
        updated_at=session.updated_at,
        variants=[variant_out(v) for v in session.variants],
        reference=variant_out(reference) if reference is not None else None,
        conditions=session.condition_ids,
        evaluators=[EvaluatorOut.model_validate(e) for e in session.evaluators],
        scored_cells=scored,
        total_cells=len(rows),
    )


def _trial_out(
    trial: Trial, principal: Principal, session: EvaluationSession, running: bool = False
) -> TrialOut:
    """A trial; evaluators see no objective metrics, and its vehicle as the blinding rule
    (:func:`~backend.services.blinding.visible_vehicle`) lets them; ``running``: its drive
    runs now."""
    scores = {s.indicator: s.value for s in trial.scores}
    comments = {s.indicator: s.comment for s in trial.scores if s.comment}
    condition = CONDITIONS[trial.condition_id]
    vehicle = visible_vehicle(principal, session, trial.session_variant, trial)
    scored = trial.session_variant.scored
    in_set = trial.trial_set
    complete = (
        in_set.answer is not None
        if in_set is not None
        else scored and len(scores) >= len(condition.indicators)
    )
    return TrialOut(
        id=trial.id,
        position=trial.position,
        evaluator_id=trial.evaluator_id,
        session_variant_id=trial.session_variant_id,
        vehicle_label=vehicle.label,
        vehicle_name=vehicle.name,
        condition=condition_out(condition),
        set_id=trial.set_id,
        slot=trial.slot if trial.set_id is not None else None,
        replicate=trial.replicate if principal.is_admin else None,
        started_at=trial.started_at,
        finished_at=trial.finished_at,
        lateness=trial.lateness,
        metrics=trial.metrics if principal.is_admin else None,
        cues=trial.cues,
        photon_latency=trial.photon_latency,
        has_trace=trial.trace_path is not None,
        protocol_ok=trial.protocol_ok,
        protocol_violations=list(trial.protocol_violations or []),
        drive_number=trial.drive_number,
        earlier_scores=len(trial.score_history),
        scores=scores,
        comments=comments,
        reference=vehicle.reference,
        scored=scored,
        complete=complete,
        drive_running=running,
    )


def score_out(
    score: Score | ScoreHistory,
    trial: Trial,
    vehicle: VisibleVehicle,
    admin: bool = False,
) -> ScoreOut:
    """A stored score (current, or of an earlier drive) with its trial's context (its vehicle
    as the caller may see it; its replicate for the ``admin`` only)."""
    return ScoreOut(
        id=score.id,
        trial_id=trial.id,
        evaluator_id=trial.evaluator_id,
        session_variant_id=trial.session_variant_id,
        label=vehicle.label,
        condition=trial.condition_id,
        replicate=trial.replicate if admin else None,
        category=CONDITIONS[trial.condition_id].category,
        indicator=score.indicator,
        score=score.value,
        comment=score.comment,
        created_at=score.created_at,
        updated_at=score.updated_at,
        drive_number=score.drive_number if isinstance(score, ScoreHistory) else trial.drive_number,
        superseded_at=score.superseded_at if isinstance(score, ScoreHistory) else None,
    )


def _invite(base_url: str, evaluator: Evaluator, token: str) -> Invite:
    url = f"{base_url}/evaluate#token={token}"
    return Invite(evaluator_id=evaluator.id, name=evaluator.name, token=token, url=url)


# --- set-up and status (admin) ------------------------------------------------------------


def create_session(db: Session, body: SessionCreate, base_url: str) -> SessionCreated:
    """A draft session with its trials in per-evaluator order, and one invite per evaluator
    (their links start with ``base_url``)."""
    condition_ids = validate_condition_ids(body.conditions, "conditions")
    specs = [resolve_vehicle(db, ref, f"variants[{i}]") for i, ref in enumerate(body.variants)]
    seen: dict[tuple[int | None, str], int] = {}
    for index, spec in enumerate(specs):
        key = _vehicle_key(spec)
        if key in seen:
            raise FieldError(f"variants[{index}]", f"same vehicle as variants[{seen[key]}]")
        seen[key] = index
    if body.reference is not None and body.kind != SessionKind.RATING:
        raise FieldError(
            "reference",
            f"a {body.kind.value} session has no reference vehicle: its drives are compared "
            "with each other; only a rating session (kind rating) drives a reference first",
        )
    reference = None
    if body.reference is not None:
        reference = resolve_vehicle(db, body.reference, "reference")
        if _vehicle_key(reference) in seen:
            raise FieldError(
                "reference",
                f"same vehicle as variants[{seen[_vehicle_key(reference)]}]: the reference is "
                "driven beside the session's vehicles, not among them",
            )
    elif body.score_reference:
        raise FieldError("score_reference", "needs a reference vehicle (reference)")
    design: dict[str, Any] | None = None
    if body.staircase is not None and body.kind != SessionKind.STAIRCASE:
        raise FieldError("staircase", "only a staircase session has a staircase; leave it out")
    if body.kind in DIFFERENCE_KINDS:
        set_service.check_difference_design(body, len(specs), condition_ids)
        design = {"attribute": body.attribute} if body.attribute is not None else {}
    elif body.kind == SessionKind.STAIRCASE:
        design = staircase_service.check_design(body, specs, condition_ids)
    elif body.attribute is not None:
        raise FieldError(
            "attribute", "only a paired comparison or a staircase asks about an attribute"
        )
    if (
        body.kind == SessionKind.RATING
        and body.replicates > 1
        and reference is None
        and len(specs) * len(condition_ids) < 2
    ):
        raise FieldError(
            "replicates",
            "one vehicle in one condition: its replicates could only be driven back to back; "
            "add a vehicle, a condition or a reference, or use replicates 1",
        )
    seed = body.seed if body.seed is not None else secrets.randbelow(2**53)
    labels = blind_labels(seed, len(specs))
    session = EvaluationSession(
        name=body.name,
        description=body.description,
        status=SessionStatus.DRAFT,
        blinded=body.blinded,
        engineering_readouts=body.engineering_readouts,
        allow_scoring_without_drive=body.allow_scoring_without_drive,
        cues=body.cues.model_dump() if body.cues is not None else None,
        score_reference=body.score_reference,
        kind=body.kind,
        replicates=body.replicates,
        design=design,
        seed=seed,
    )
    session.all_variants = [
        SessionVariant(
            position=i,
            label=labels[i],
            variant_id=spec.variant_id,
            preset=spec.preset if spec.variant_id is None else None,
        )
        for i, spec in enumerate(specs)
    ]
    if reference is not None:  # after the compared vehicles, at variant index len(specs)
        session.all_variants.append(
            SessionVariant(
                position=len(specs),
                label=REFERENCE_LABEL,
                variant_id=reference.variant_id,
                preset=reference.preset if reference.variant_id is None else None,
                reference=True,
            )
        )
    session.conditions = [
        SessionCondition(position=i, condition_id=c) for i, c in enumerate(condition_ids)
    ]
    panel = body.evaluators or [
        EvaluatorIn(name=f"Evaluator {i + 1}") for i in range(DEFAULT_EVALUATORS)
    ]
    tokens = []
    for position, member in enumerate(panel):
        token = new_token()
        evaluator = Evaluator(
            position=position,
            name=member.name,
            experience_years=member.experience_years,
            gender=member.gender,
            token_hash=hash_token(token),
        )
        if body.kind == SessionKind.RATING:
            order = replicated_order(
                seed, position, len(specs), condition_ids, body.replicates, reference is not None
            )
            evaluator.trials = [
                Trial(
                    position=k, session_variant=session.all_variants[v], condition_id=c, replicate=r
                )
                for k, (v, c, r) in enumerate(order)
            ]
        session.evaluators.append(evaluator)
        tokens.append(token)
    if body.kind in DIFFERENCE_KINDS:
        set_service.build_difference_sets(session, session.evaluators, body.kind)
    elif body.kind == SessionKind.STAIRCASE:
        staircase_service.build_first_pairs(session, session.evaluators)
    db.add(session)
    db.commit()
    invites = [_invite(base_url, e, t) for e, t in zip(session.evaluators, tokens, strict=True)]
    return SessionCreated(**session_out(db, session).model_dump(), invites=invites)


def _vehicle_key(spec: VehicleSpec) -> tuple[int | None, str]:
    """What makes two resolved vehicles the same: the variant id, or the bare preset."""
    return (spec.variant_id, spec.preset if spec.variant_id is None else "")


def list_sessions(db: Session) -> list[SessionOut]:
    """Every session, newest first."""
    sessions = db.scalars(select(EvaluationSession).order_by(EvaluationSession.id.desc())).all()
    return [session_out(db, s) for s in sessions]


def set_status(db: Session, session_id: int, target: SessionStatus) -> SessionOut:
    """Move a session to ``target`` (409 unless :data:`~backend.domain.SESSION_TRANSITIONS`
    allows it from the current status; already there is fine)."""
    allowed_from = SESSION_TRANSITIONS[target]
    session = load_session(db, session_id, lock="update")
    if session.status != target:
        if session.status not in allowed_from:
            raise HTTPException(
                status.HTTP_409_CONFLICT,
                f"session {session_id} is {session.status}; it can be {target} only from "
                f"{' or '.join(sorted(allowed_from))}",
            )
        session.status = target
        db.commit()
    return session_out(db, session)


def set_cues(db: Session, session_id: int, cues: CueProfile | None) -> SessionOut:
    """Give the session a new cue profile (None: no cues); 409 once any of its trials was
    driven: every evaluator of a session drives with the same cues (each stored drive also
    records the profile it ran with)."""
    session = load_session(db, session_id, lock="update")
    driven = db.scalar(
        select(func.count(Trial.id))
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id, Trial.drive_number > 0)
    )
    if driven:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session_id}'s cue profile cannot change: {driven} of its trials were "
            "driven with the current one (create a new session for other cues)",
        )
    session.cues = cues.model_dump() if cues is not None else None
    db.commit()
    return session_out(db, session)


def delete_session(db: Session, store: TraceStore, session_id: int) -> None:
    """Delete a session with its evaluators, trials, scores and recorded traces."""
    session = load_session(db, session_id, lock="update")
    trace_names = db.scalars(
        select(Trial.trace_path)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id, Trial.trace_path.is_not(None))
    ).all()
    db.delete(session)
    db.commit()
    for name in trace_names:
        assert name is not None  # the query keeps only trials with a trace
        store.delete(name)


def renew_invite(db: Session, session_id: int, evaluator_id: int, base_url: str) -> Invite:
    """A new token (and link) for an evaluator; the old one stops working."""
    load_session(db, session_id)
    evaluator = db.get(Evaluator, evaluator_id)
    if evaluator is None or evaluator.session_id != session_id:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"no evaluator {evaluator_id} in session {session_id}"
        )
    token = new_token()
    evaluator.token_hash = hash_token(token)
    db.commit()
    return _invite(base_url, evaluator, token)


def progress(db: Session, session_id: int) -> ProgressOut:
    """Evaluators × (variant × condition × replicate): each trial's
    :class:`~backend.domain.TrialState`; a drive-only reference's columns are shown
    (``scored`` false) but not counted."""
    session = load_session(db, session_id)
    if session.kind in SET_KINDS:
        return _set_progress(db, session)
    states: dict[tuple[int, int | None, str, int], TrialState] = {
        (r.evaluator_id, r.session_variant_id, r.condition_id, r.replicate): _row_state(r)
        for r in _trial_rows(db, session_id)
    }
    columns = [
        ProgressColumn(
            session_variant_id=v.id,
            label=v.label,
            condition=c,
            reference=v.reference,
            scored=v.scored,
            replicate=k,
        )
        for v in session.all_variants
        for c in session.condition_ids
        for k in range(1, session.replicates + 1)
    ]
    matrix = [
        [states[(e.id, col.session_variant_id, col.condition, col.replicate)] for col in columns]
        for e in session.evaluators
    ]
    counted = [j for j, col in enumerate(columns) if col.scored]
    scored = sum(1 for row in matrix for j in counted if row[j] == TrialState.SCORED)
    return ProgressOut(
        session_id=session_id,
        evaluators=[EvaluatorOut.model_validate(e) for e in session.evaluators],
        columns=columns,
        matrix=matrix,
        scored_cells=scored,
        total_cells=len(counted) * len(session.evaluators),
    )


def _set_progress(db: Session, session: EvaluationSession) -> ProgressOut:
    """Evaluators × (condition × replicate) of a session of sets: ``scored`` (answered),
    ``partial`` (some drives driven), ``driven`` (all, not answered) or ``pending``."""
    rows = _trial_rows(db, session.id)
    by_set: dict[tuple[int, str, int], list[_TrialRow]] = {}
    for r in rows:
        by_set.setdefault((r.evaluator_id, r.condition_id, r.replicate), []).append(r)

    def state(drives: list[_TrialRow] | None) -> TrialState:
        if not drives:
            return TrialState.PENDING
        if drives[0].answered:
            return TrialState.SCORED
        driven = sum(1 for d in drives if d.finished_at is not None)
        if driven == len(drives):
            return TrialState.DRIVEN
        return TrialState.PARTIAL if driven else TrialState.PENDING

    order = {c: i for i, c in enumerate(session.condition_ids)}
    keys = sorted({(c, k) for _, c, k in by_set}, key=lambda x: (x[1], order.get(x[0], 0)))
    columns = [
        ProgressColumn(session_variant_id=None, label="Set", condition=c, replicate=k)
        for c, k in keys
    ]
    matrix = [[state(by_set.get((e.id, c, k))) for c, k in keys] for e in session.evaluators]
    scored = sum(row.count(TrialState.SCORED) for row in matrix)
    return ProgressOut(
        session_id=session.id,
        evaluators=[EvaluatorOut.model_validate(e) for e in session.evaluators],
        columns=columns,
        matrix=matrix,
        scored_cells=scored,
        total_cells=len(columns) * len(session.evaluators),
    )


# --- evaluators: trials and scores --------------------------------------------------------


def me(db: Session, evaluator: Evaluator) -> MeOut:
    """The evaluator, their session (its reference vehicle, if any) and how many of their
    trials that take scores are fully scored."""
    session = load_session(db, evaluator.session_id)
    rows = [r for r in _trial_rows(db, session.id) if r.evaluator_id == evaluator.id]
    rows = _scored_rows(session, rows)
    reference = session.reference_variant
    return MeOut(
        evaluator=EvaluatorOut.model_validate(evaluator),
        session_id=session.id,
        session_name=session.name,
        session_status=session.status,
        session_kind=session.kind,
        blinded=session.blinded,
        engineering_readouts=session.engineering_readouts,
        reference=session_variant_spec(reference).name if reference is not None else None,
        score_reference=session.score_reference,
        allow_scoring_without_drive=session.allow_scoring_without_drive,
        scale=scale_out(),
        trials_total=len(rows),
        trials_complete=sum(1 for r in rows if _row_state(r) == TrialState.SCORED),
    )


def list_trials(
    db: Session, session_id: int, principal: Principal, running: Collection[int] = ()
) -> list[TrialOut]:
    """An evaluator's own trials in their assigned order; the admin gets every trial;
    ``running``: the trials whose drive runs now."""
    check_access(principal, session_id)
    session = load_session(db, session_id)
    query = (
        select(Trial)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id)
        .options(
            selectinload(Trial.scores),
            selectinload(Trial.score_history),
            selectinload(Trial.trial_set),
        )
        .order_by(Evaluator.position, Trial.position)
    )
    if principal.evaluator is not None:
        query = query.where(Trial.evaluator_id == principal.evaluator.id)
    return [_trial_out(t, principal, session, t.id in running) for t in db.scalars(query).all()]


def trial_trace(
    db: Session,
    store: TraceStore,
    session_id: int,
    trial_id: int,
    principal: Principal,
    points: int,
) -> TraceOut:
    """A trial's recorded drive, downsampled to ``points`` (its evaluator or the admin)."""
    check_access(principal, session_id)
    session = load_session(db, session_id)
    trial = db.get(Trial, trial_id)
    if trial is None or trial.evaluator.session_id != session_id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no trial {trial_id} in this session")
    if principal.evaluator is not None and trial.evaluator_id != principal.evaluator.id:
        raise AuthError(status.HTTP_403_FORBIDDEN, f"trial {trial_id} is not yours")
    if trial.trace_path is None or not store.exists(trial.trace_path):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"trial {trial_id} has no recorded trace")
    vehicle = visible_vehicle(principal, session, trial.session_variant, trial)
    trace = trace_out(store, trial.trace_path, trial.condition_id, points)
    return trace.model_copy(update={"vehicle_label": vehicle.label, "vehicle_name": vehicle.name})


def scores(
    db: Session,
    session_id: int,
    evaluator_id: int | None,
    trial_ids: set[int] | None = None,
) -> list[tuple[Score, Trial]]:
    """Scores of a session (optionally one evaluator's, optionally some trials') with trials."""
    query = (
        select(Score, Trial)
        .join(Trial, Score.trial_id == Trial.id)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id)
        .options(contains_eager(Trial.evaluator))
        .order_by(Evaluator.position, Trial.position, Score.indicator)
    )
    if evaluator_id is not None:
        query = query.where(Trial.evaluator_id == evaluator_id)
    if trial_ids is not None:
        query = query.where(Trial.id.in_(trial_ids))
    return [(score, trial) for score, trial in db.execute(query).all()]


def score_history(db: Session, session_id: int) -> list[tuple[ScoreHistory, Trial]]:
    """The scores of earlier drives of a session's trials, with their trials."""
    query = (
        select(ScoreHistory, Trial)
        .join(Trial, ScoreHistory.trial_id == Trial.id)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id)
        .options(contains_eager(Trial.evaluator))
        .order_by(
            Evaluator.position, Trial.position, ScoreHistory.drive_number, ScoreHistory.indicator
        )
    )
    return [(score, trial) for score, trial in db.execute(query).all()]


ScorePairs = Sequence[tuple[Score | ScoreHistory, Trial]]


def visible_scores(
    db: Session, session_id: int, principal: Principal, history: bool = False
) -> tuple[EvaluationSession, ScorePairs]:
    """The session and the raw scores the caller may read: an evaluator's own, or (admin)
    everyone's; with ``history`` (admin only, else 403) also those of earlier drives, after
    the current ones."""
    check_access(principal, session_id)
    session = load_session(db, session_id)
    if history and not principal.is_admin:
        raise AuthError(status.HTTP_403_FORBIDDEN, "only the admin can read the score history")
    evaluator_id = principal.evaluator.id if principal.evaluator is not None else None
    pairs: list[tuple[Score | ScoreHistory, Trial]] = list(scores(db, session_id, evaluator_id))
    if history:
        pairs += score_history(db, session_id)
    return session, pairs


def scores_out(
    principal: Principal, session: EvaluationSession, pairs: ScorePairs
) -> list[ScoreOut]:
    """Scores of ``session`` as ``principal`` may see them."""
    return [
        score_out(
            score,
            trial,
            visible_vehicle(principal, session, trial.session_variant),
            principal.is_admin,
        )
        for score, trial in pairs
    ]


def scores_csv(principal: Principal, session: EvaluationSession, pairs: ScorePairs) -> str:
    """Scores as CSV (:data:`SCORE_COLUMNS`): each with its evaluator and its vehicle as
    ``principal`` may see it (``variant`` is empty where the session hides it)."""
    rows = []
    for score, trial in pairs:
        vehicle = visible_vehicle(principal, session, trial.session_variant)
        row = score_out(score, trial, vehicle, principal.is_admin).model_dump()
        row.update(
            session_id=session.id,
            evaluator=trial.evaluator.name,
            variant=vehicle.name,
            created_at=score.created_at.isoformat(),
            updated_at=score.updated_at.isoformat(),
            superseded_at=(
                score.superseded_at.isoformat() if isinstance(score, ScoreHistory) else None
            ),
        )
        rows.append(row)
    return csv_text(rows, SCORE_COLUMNS)


def put_scores(
    db: Session, session_id: int, evaluator: Evaluator, body: ScoresSubmit
) -> list[ScoreOut]:
    """Create or update the evaluator's scores in one transaction (re-submitting updates).

    Only the evaluator's own trials, only the indicators of each trial's category, only while
    the session is open (else 409), only trials that were driven unless the session allows
    scoring without a drive (else 409 naming the trial), never a reference trial of a session
    that does not score the reference (409).
    """
    check_access(Principal(evaluator=evaluator), session_id)
    session = load_session(db, session_id, lock="share")
    if session.status != SessionStatus.OPEN:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session_id} is {session.status}: scores can be written only while open",
        )
    ids = {item.trial_id for item in body.scores}
    trials = {t.id: t for t in db.scalars(select(Trial).where(Trial.id.in_(ids))).all()}
    seen: set[tuple[int, str]] = set()
    now = utcnow()
    rows = []
    for index, item in enumerate(body.scores):
        trial = trials.get(item.trial_id)
        if trial is None:
            raise FieldError(f"scores[{index}].trial_id", f"no trial {item.trial_id}")
        if trial.evaluator_id != evaluator.id:
            raise AuthError(
                status.HTTP_403_FORBIDDEN,
                f"scores[{index}].trial_id: trial {item.trial_id} belongs to another evaluator",
            )
        if not trial.session_variant.scored:
            raise HTTPException(
                status.HTTP_409_CONFLICT,
                f"scores[{index}].trial_id: trial {trial.id} drives the reference vehicle, "
                "which this session does not score: it is driven for comparison only",
            )
        if trial.set_id is not None:
            raise HTTPException(
                status.HTTP_409_CONFLICT,
                f"scores[{index}].trial_id: trial {trial.id} is a drive of a set: answer the "
                f"set (POST /api/sessions/{session_id}/sets/{trial.set_id}/answer), it has "
                "no scores",
            )
        if trial.finished_at is None and not session.allow_scoring_without_drive:
            raise HTTPException(
                status.HTTP_409_CONFLICT,
                f"scores[{index}].trial_id: trial {trial.id} has not been driven yet; score it "
                "after its drive (this session does not allow scoring without a drive)",
            )
        validate_indicator(trial.condition_id, item.indicator, f"scores[{index}].indicator")
        key = (trial.id, item.indicator)
        if key in seen:
            raise FieldError(f"scores[{index}]", "the same trial and indicator are given twice")
        seen.add(key)
        rows.append(
            {
                "trial_id": trial.id,
                "indicator": item.indicator,
                "value": item.score,
                "comment": item.comment,
                "created_at": now,
                "updated_at": now,
            }
        )
    insert = postgresql.insert if db.get_bind().dialect.name == "postgresql" else sqlite.insert
    statement = insert(Score).values(rows)
    statement = statement.on_conflict_do_update(
        index_elements=[Score.trial_id, Score.indicator],
        set_={
            "value": statement.excluded.value,
            "comment": statement.excluded.comment,
            "updated_at": statement.excluded.updated_at,
        },
    )
    db.execute(statement)
    db.commit()
    written = scores(db, session_id, evaluator.id, ids)
    return scores_out(Principal(evaluator=evaluator), session, written)


def list_sets(db: Session, session_id: int, principal: Principal) -> list[SetOut]:
    """An evaluator's own sets of drives in their order; the admin gets everyone's."""
    check_access(principal, session_id)
    session = load_session(db, session_id)
    return set_service.list_sets(db, session, principal)


def answer_set(
    db: Session, session_id: int, set_id: int, evaluator: Evaluator, body: AnswerIn
) -> SetOut:
    """Store the evaluator's answer to their set (one transaction; answers are final)."""
    principal = Principal(evaluator=evaluator)
    check_access(principal, session_id)
    session = load_session(db, session_id, lock="share")
    trial_set = set_service.load_set(db, session, set_id, evaluator)
    set_service.record_answer(session, trial_set, body)
    if session.kind == SessionKind.STAIRCASE:
        staircase_service.after_answer(db, session, evaluator)
    db.commit()
    return set_service.set_out(principal, session, trial_set)


# --- results (admin) ----------------------------------------------------------------------


def cell_out(result: CellResult, variant: VariantRef, ci: CiMethod = DEFAULT_CI) -> CellOut:
    """A cell's statistics as the API shows them (results and the analysis' indicator table);
    ``ci`` names the interval ``result`` was computed with."""
    cell, summary = result.cell, result.summary
    return CellOut(
        **variant.model_dump(),
        condition=cell.condition,
        category=cell.category,
        indicator=cell.indicator,
        n=summary.n,
        mean=summary.mean,
        sd=summary.sd,
        ci_low=summary.ci_low,
        ci_high=summary.ci_high,
        minimum=summary.minimum,
        maximum=summary.maximum,
        complete=result.complete,
        ci_method=ci,
    )


def results(
    db: Session,
    session_id: int,
    ci: CiMethod = DEFAULT_CI,
    evaluator_ids: Sequence[int] | None = None,
    include_nonconforming: bool = False,
) -> ResultsOut:
    """Per variant × condition × indicator: mean, SD, n, 95 % CI (``ci``), completeness;
    category means (:mod:`backend.services.cells`); of ``evaluator_ids``' scores only if
    given (422 on ``evaluators`` for an id not in the session). Scores of drives that did not
    follow their condition are left out unless ``include_nonconforming``."""
    session = load_session(db, session_id)
    matrix = load_score_matrix(db, session, include_nonconforming)
    if evaluator_ids is not None:
        known = set(matrix.evaluator_ids)
        for index, evaluator_id in enumerate(evaluator_ids):
            if evaluator_id not in known:
                raise FieldError(
                    "evaluators",
                    f"evaluators[{index}]: no evaluator {evaluator_id} in session {session_id}",
                )
        wanted = set(evaluator_ids)
        matrix = matrix.restricted([e for e in matrix.evaluator_ids if e in wanted])
    computed = matrix.cell_results(method=ci)
    variants = {v.id: variant_ref(v) for v in session.scored_variants}
    categories = [
        CategoryMeanOut(
            **variants[m.variant].model_dump(),
            category=m.category,
            mean=m.mean,
            scored_cells=m.scored_cells,
            total_cells=m.total_cells,
            indicators=m.indicators,
        )
        for m in category_means(computed)
    ]
    return ResultsOut(
        session_id=session_id,
        evaluators=len(matrix.evaluator_ids),
        evaluator_ids=matrix.evaluator_ids,
        include_nonconforming=include_nonconforming,
        nonconforming_drives=nonconforming_drives(db, session_id),
        confidence=CONFIDENCE,
        ci_method=ci,
        ci_description=CI_DESCRIPTIONS[ci],
        complete=all(c.complete for c in computed),
        cells=[cell_out(r, variants[r.cell.variant], ci) for r in computed],
        categories=categories,
    )


def results_csv(result: ResultsOut) -> str:
    """The per-cell table of :func:`results` as CSV (:data:`CELL_COLUMNS`)."""
    return csv_text([c.model_dump() for c in result.cells], CELL_COLUMNS)

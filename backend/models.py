"""SQLAlchemy 2 ORM models: variants, evaluation sessions, evaluators, trials, scores (and those of
earlier drives), batch runs, traces waiting for the trace store.

All times are timezone-aware UTC. JSON columns hold plain dicts/lists. Tables whose ids appear
in links and exports (sessions, their variants, evaluators, trials, vehicle variants, batch runs,
refits) never reuse an id: SQLite declares them ``AUTOINCREMENT`` (:data:`NEVER_REUSE_IDS`),
PostgreSQL's sequences never go back anyway. The schema itself is built
by the Alembic migrations in ``backend/migrations``; these classes must stay in step with them
(``tests/backend/test_migrations.py`` checks that).
"""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, ClassVar, TypeVar

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    false,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from backend.domain import MetricSource, RunStatus, SessionKind, SessionStatus, sql_in

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


NEVER_REUSE_IDS = {"sqlite_autoincrement": True}
"""Table option: on SQLite, ids of deleted rows are never given out again (AUTOINCREMENT)."""


def utcnow() -> datetime:
    """The current time, timezone-aware UTC."""
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A datetime stored as UTC and always returned timezone-aware (SQLite keeps no zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime; use timezone-aware UTC times")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


E = TypeVar("E", bound=StrEnum)


class EnumString(TypeDecorator[E]):
    """A :class:`~enum.StrEnum` stored as its string value (``VARCHAR(length)``), read back as
    the enum member; pair it with a CHECK constraint from :func:`backend.domain.sql_in`."""

    impl = String
    cache_ok = True

    def __init__(self, enum: type[E], length: int = 16) -> None:
        super().__init__(length)
        self.enum = enum

    def process_bind_param(self, value: E | str | None, dialect: Dialect) -> str | None:
        return None if value is None else self.enum(value).value

    def process_result_value(self, value: str | None, dialect: Dialect) -> E | None:
        return None if value is None else self.enum(value)


class Base(DeclarativeBase):
    """Declarative base with a constraint naming convention shared with the migrations."""

    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
        list[Any]: JSON(),
    }


class AdminCredential(Base):
    """The generated admin token (only its SHA-256 hash); at most one row (id 1)."""

    __tablename__ = "admin_credentials"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    token_hash: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class VehicleVariant(Base):
    """A preset plus parameter overrides (dotted path -> value), validated by sim_core."""

    __tablename__ = "vehicle_variants"
    __table_args__ = NEVER_REUSE_IDS

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(120), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    preset: Mapped[str] = mapped_column(String(120))
    overrides: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class EvaluationSession(Base):
    """An evaluation: variants × conditions × evaluators, with status draft → open → closed.

    ``engineering_readouts`` shows the evaluators the objective readouts of their drive
    (acceleration, jerk, motor torque, fuel cell and battery power, their charts); off, they see
    what a driver sees: the speedometer and their pedals. ``cues`` is the session's cue profile
    (:class:`backend.schemas.cues.CueProfile` as a dict; None: no cues), the same for every
    evaluator; it cannot change once a trial of the session was driven. ``kind`` says what the
    evaluators do (:class:`~backend.domain.SessionKind`): score every trial ``replicates``
    times (1–3), or answer sets of drives (:class:`TrialSet`); ``design`` holds the kind's
    settings (the attribute asked about, the staircase's parameter and step rule) as the API
    took them.

    ``all_variants`` are the session's vehicles: the compared ones (:attr:`variants`, blind
    labels) and at most one reference vehicle (:attr:`reference_variant`, labelled
    "Reference", never blinded), driven first in every condition (of a rating session only).
    ``score_reference`` says whether the evaluators score the reference too (else its trials
    are drive-only).
    """

    __tablename__ = "evaluation_sessions"
    __table_args__ = (
        CheckConstraint(sql_in("status", SessionStatus), name="status"),
        CheckConstraint(sql_in("kind", SessionKind), name="kind"),
        CheckConstraint("replicates BETWEEN 1 AND 3", name="replicates"),
        NEVER_REUSE_IDS,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    description: Mapped[str] = mapped_column(Text, default="")
    status: Mapped[SessionStatus] = mapped_column(
        EnumString(SessionStatus), default=SessionStatus.DRAFT
    )
    blinded: Mapped[bool] = mapped_column(Boolean, default=True)
    engineering_readouts: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    allow_scoring_without_drive: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    cues: Mapped[dict[str, Any] | None] = mapped_column()
    score_reference: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    kind: Mapped[SessionKind] = mapped_column(
        EnumString(SessionKind), default=SessionKind.RATING, server_default=SessionKind.RATING.value
    )
    replicates: Mapped[int] = mapped_column(Integer, default=1, server_default="1")
    design: Mapped[dict[str, Any] | None] = mapped_column()
    seed: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    all_variants: Mapped[list[SessionVariant]] = relationship(
        back_populates="session",
        order_by="SessionVariant.position",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )
    conditions: Mapped[list[SessionCondition]] = relationship(
        order_by="SessionCondition.position", cascade="all, delete-orphan", passive_deletes=True
    )
    evaluators: Mapped[list[Evaluator]] = relationship(
        back_populates="session",
        order_by="Evaluator.position",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )

    @property
    def condition_ids(self) -> list[str]:
        """The session's condition ids in their listed order."""
        return [c.condition_id for c in self.conditions]

    @property
    def variants(self) -> list[SessionVariant]:
        """The compared vehicles (blind labels), in session order; not the reference."""
        return [v for v in self.all_variants if not v.reference]

    @property
    def reference_variant(self) -> SessionVariant | None:
        """The reference vehicle, if the session has one."""
        return next((v for v in self.all_variants if v.reference), None)

    @property
    def scored_variants(self) -> list[SessionVariant]:
        """The vehicles the evaluators score: the compared ones, and the reference after them
        when ``score_reference``."""
        reference = self.reference_variant
        scored = reference is not None and self.score_reference
        return self.variants + ([reference] if scored and reference is not None else [])


class SessionVariant(Base):
    """One vehicle of a session: a stored variant or a bare preset, with its blind label;
    ``reference``: the session's reference vehicle (label "Reference", never blinded)."""

    __tablename__ = "session_variants"
    __table_args__ = (
        UniqueConstraint("session_id", "position"),
        CheckConstraint(
            "(variant_id IS NULL AND preset IS NOT NULL) OR "
            "(variant_id IS NOT NULL AND preset IS NULL)",
            name="variant_or_preset",
        ),
        NEVER_REUSE_IDS,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("evaluation_sessions.id", ondelete="CASCADE"), index=True
    )
    position: Mapped[int] = mapped_column(Integer)
    label: Mapped[str] = mapped_column(String(32))
    variant_id: Mapped[int | None] = mapped_column(
        ForeignKey("vehicle_variants.id", ondelete="RESTRICT"), index=True
    )
    preset: Mapped[str | None] = mapped_column(String(120))
    reference: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())

    session: Mapped[EvaluationSession] = relationship(back_populates="all_variants")

    @property
    def scored(self) -> bool:
        """Whether its trials take scores: every compared vehicle's; the reference's only when
        the session scores it."""
        return not self.reference or self.session.score_reference

    variant: Mapped[VehicleVariant | None] = relationship(lazy="joined")


class SessionCondition(Base):
    """One test condition (a ``sim_core.conditions`` id) of a session, in listed order."""

    __tablename__ = "session_conditions"
    __table_args__ = (UniqueConstraint("session_id", "position"),)

    session_id: Mapped[int] = mapped_column(
        ForeignKey("evaluation_sessions.id", ondelete="CASCADE"), primary_key=True
    )
    condition_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    position: Mapped[int] = mapped_column(Integer)


class Evaluator(Base):
    """A panel member of one session, authenticated by the token of their invite link."""

    __tablename__ = "evaluators"
    __table_args__ = (UniqueConstraint("session_id", "position"), NEVER_REUSE_IDS)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("evaluation_sessions.id", ondelete="CASCADE"), index=True
    )
    position: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(120))
    experience_years: Mapped[float | None] = mapped_column(Float)
    gender: Mapped[str | None] = mapped_column(String(32))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    session: Mapped[EvaluationSession] = relationship(back_populates="evaluators")
    trials: Mapped[list[Trial]] = relationship(
        back_populates="evaluator",
        order_by="Trial.position",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )
    sets: Mapped[list[TrialSet]] = relationship(
        back_populates="evaluator",
        order_by="TrialSet.position",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )


class TrialSet(Base):
    """One evaluator's set of drives answered with one choice: a triangle, duo–trio or paired
    comparison of the session's two vehicles in one condition, or one standard + comparison
    pair of a staircase.

    ``order`` is the serving order of the set's drives (its trials' ``slot`` 0, 1, …): ``A``
    and ``B`` the session's first and second vehicle (difference tests), ``S`` the standard
    and ``C`` the comparison (staircase). ``correct`` is the slot of the right answer (the odd
    drive; the sample matching the reference; the drive expected to have more of the
    attribute: vehicle B, or the comparison). ``level`` and ``value`` are the staircase's
    level (0–1) and the comparison's parameter value. ``answer`` is the slot the evaluator
    chose; answers are final.
    """

    __tablename__ = "trial_sets"
    __table_args__ = (UniqueConstraint("evaluator_id", "position"), NEVER_REUSE_IDS)

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluator_id: Mapped[int] = mapped_column(
        ForeignKey("evaluators.id", ondelete="CASCADE"), index=True
    )
    position: Mapped[int] = mapped_column(Integer)
    condition_id: Mapped[str] = mapped_column(String(64))
    replicate: Mapped[int] = mapped_column(Integer, default=1)
    order: Mapped[str] = mapped_column(String(8))
    correct: Mapped[int] = mapped_column(Integer)
    level: Mapped[float | None] = mapped_column(Float)
    value: Mapped[float | None] = mapped_column(Float)
    answer: Mapped[int | None] = mapped_column(Integer)
    is_correct: Mapped[bool | None] = mapped_column(Boolean)
    answered_at: Mapped[datetime | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    evaluator: Mapped[Evaluator] = relationship(back_populates="sets")
    trials: Mapped[list[Trial]] = relationship(
        back_populates="trial_set", order_by="Trial.slot", passive_deletes=True
    )


class Trial(Base):
    """One evaluator driving one condition of one session variant, in their assigned order.

    ``started_at``/``finished_at`` bound the recorded drive; ``lateness`` holds the real-time
    loop's tick lateness statistics (e.g. ``{"max_s", "p99_s", "missed"}``), ``metrics`` the
    objective metrics computed on the actual drive (same keys as the headless matrix) and
    ``trace_path`` the stored trace's name inside the trace store (``backend.traces``).
    ``protocol_ok`` says whether the drive followed its condition
    (:func:`sim_core.events.check_protocol`; None: not driven, or not checked), and
    ``protocol_violations`` how it did not (``[{"code", "message"}]``). ``drive_number`` counts
    the stored drives (0: none yet); the scores belong to the current one, those of earlier
    drives are in :class:`ScoreHistory`. ``cues`` records the cue profile the stored drive ran
    with and the cues its page reported active (``{"profile", "active"}``; None: no cue
    profile), ``photon_latency`` what the page measured (pedal-to-photon p50/p99, sound and
    rumble lag, camera update rate; :class:`backend.schemas.cues.PhotonLatency`).
    ``replicate`` numbers the repetitions of the same vehicle × condition (1..the session's
    ``replicates``; a set's drives carry their set's replicate, a staircase's pairs are
    numbered 1, 2, …). A drive of a set (``set_id``) has its ``slot`` in the set (0-based:
    "Drive 1" is slot 0); ``overrides`` are parameter overrides applied on top of the session
    variant's for this drive (a staircase's standard and comparison).
    """

    __tablename__ = "trials"
    __table_args__ = (
        UniqueConstraint(
            "evaluator_id",
            "session_variant_id",
            "condition_id",
            "replicate",
            "slot",
            name="uq_trials_identity",
        ),
        UniqueConstraint("evaluator_id", "position"),
        NEVER_REUSE_IDS,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluator_id: Mapped[int] = mapped_column(
        ForeignKey("evaluators.id", ondelete="CASCADE"), index=True
    )
    session_variant_id: Mapped[int] = mapped_column(
        ForeignKey("session_variants.id", ondelete="CASCADE"), index=True
    )
    condition_id: Mapped[str] = mapped_column(String(64))
    position: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()
    lateness: Mapped[dict[str, Any] | None] = mapped_column()
    metrics: Mapped[dict[str, Any] | None] = mapped_column()
    trace_path: Mapped[str | None] = mapped_column(String(500))
    protocol_ok: Mapped[bool | None] = mapped_column(Boolean)
    protocol_violations: Mapped[list[Any] | None] = mapped_column()
    drive_number: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    cues: Mapped[dict[str, Any] | None] = mapped_column()
    photon_latency: Mapped[dict[str, Any] | None] = mapped_column()
    replicate: Mapped[int] = mapped_column(Integer, default=1, server_default="1")
    set_id: Mapped[int | None] = mapped_column(
        ForeignKey("trial_sets.id", ondelete="CASCADE"), index=True
    )
    slot: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    overrides: Mapped[dict[str, Any] | None] = mapped_column()

    evaluator: Mapped[Evaluator] = relationship(back_populates="trials")
    session_variant: Mapped[SessionVariant] = relationship(lazy="joined")
    trial_set: Mapped[TrialSet | None] = relationship(back_populates="trials")
    scores: Mapped[list[Score]] = relationship(
        back_populates="trial", cascade="all, delete-orphan", passive_deletes=True
    )
    score_history: Mapped[list[ScoreHistory]] = relationship(
        back_populates="trial", cascade="all, delete-orphan", passive_deletes=True
    )


class PendingTrace(Base):
    """A trial's recorded drive the trace store could not take, kept until it can.

    ``data`` is the trace as the store would write it (``.npz`` bytes), ``error`` the last
    reason the store refused it. :func:`backend.traces.flush_pending_traces` moves it to the
    store, points ``Trial.trace_path`` at it and deletes this row.
    """

    __tablename__ = "pending_traces"

    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), primary_key=True, autoincrement=False
    )
    data: Mapped[bytes] = mapped_column(LargeBinary)
    error: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Score(Base):
    """A 1–7 score of one indicator of one trial; unique per trial × indicator."""

    __tablename__ = "scores"
    __table_args__ = (
        UniqueConstraint("trial_id", "indicator"),
        CheckConstraint("value BETWEEN 1 AND 7", name="value_range"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), index=True)
    indicator: Mapped[str] = mapped_column(String(32))
    value: Mapped[int] = mapped_column(Integer)
    comment: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    trial: Mapped[Trial] = relationship(back_populates="scores")


class ScoreHistory(Base):
    """A score given for an earlier drive of its trial, kept when the trial was driven again.

    ``drive_number`` is the drive it was given for (``Trial.drive_number`` then),
    ``superseded_at`` when the next drive was stored; the other columns are the score's.
    """

    __tablename__ = "score_history"
    __table_args__ = (CheckConstraint("value BETWEEN 1 AND 7", name="value_range"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), index=True)
    indicator: Mapped[str] = mapped_column(String(32))
    value: Mapped[int] = mapped_column(Integer)
    comment: Mapped[str | None] = mapped_column(Text)
    drive_number: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column()
    updated_at: Mapped[datetime] = mapped_column()
    superseded_at: Mapped[datetime] = mapped_column(default=utcnow)

    trial: Mapped[Trial] = relationship(back_populates="score_history")


class BatchRun(Base):
    """A headless matrix run requested through the API, executed by the run worker.

    ``reference``, when set, is the vehicle the predicted scores are anchored to (a resolved
    preset or variant: name, preset, variant_id, overrides); the worker drives it too.
    """

    __tablename__ = "batch_runs"
    __table_args__ = (CheckConstraint(sql_in("status", RunStatus), name="status"), NEVER_REUSE_IDS)

    id: Mapped[int] = mapped_column(primary_key=True)
    status: Mapped[RunStatus] = mapped_column(
        EnumString(RunStatus), default=RunStatus.QUEUED, index=True
    )
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    vehicle: Mapped[str] = mapped_column(String(120))
    variant_id: Mapped[int | None] = mapped_column(
        ForeignKey("vehicle_variants.id", ondelete="SET NULL"), index=True
    )
    preset: Mapped[str] = mapped_column(String(120))
    overrides: Mapped[dict[str, Any]] = mapped_column(default=dict)
    conditions: Mapped[list[Any]] = mapped_column()
    reference: Mapped[dict[str, Any] | None] = mapped_column()
    results: Mapped[dict[str, Any] | None] = mapped_column()
    traces: Mapped[dict[str, Any] | None] = mapped_column()
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()


class Sweep(Base):
    """A parameter sweep requested through the API, executed by the sweep worker.

    ``definition`` is the checked sweep as plain data (``SweepDefinition.describe()``, with the
    resolved ``vehicle``/``reference`` presets and overrides the worker rebuilds it from);
    ``summary`` holds, once done, the analysis (best per indicator, Pareto set, sensitivity),
    the reference vehicle and the execution record (workers, chunks, events, rescheduled
    chunks). The variant table is a file written whole (``table``, relative to the traces
    directory).
    """

    __tablename__ = "sweeps"
    __table_args__ = (CheckConstraint(sql_in("status", RunStatus), name="status"), NEVER_REUSE_IDS)

    id: Mapped[int] = mapped_column(primary_key=True)
    status: Mapped[RunStatus] = mapped_column(
        EnumString(RunStatus), default=RunStatus.QUEUED, index=True
    )
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    sim_s: Mapped[float | None] = mapped_column(Float)
    """Simulated seconds of the variants done so far (at the end: the execution's total)."""
    run_wall_s: Mapped[float | None] = mapped_column(Float)
    """Wall seconds the sweep had run when ``sim_s`` was reached."""
    vehicle: Mapped[str] = mapped_column(String(120))
    preset: Mapped[str] = mapped_column(String(120))
    overrides: Mapped[dict[str, Any]] = mapped_column(default=dict)
    variants: Mapped[int] = mapped_column(Integer)
    definition: Mapped[dict[str, Any]] = mapped_column()
    summary: Mapped[dict[str, Any] | None] = mapped_column()
    table: Mapped[str | None] = mapped_column(String(500))
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()


class RatingRefit(Base):
    """A predicted-rating transfer function refitted to one panel's mean scores.

    ``key`` names the term as ``sim_core.ratings.refit_transfer`` does
    (``category.indicator.metric``); ``transfer`` is the refitted
    :class:`~sim_core.ratings.TransferFunction` as a dict; ``source`` says where the objective
    metric came from (``drives``: the evaluators' recorded drives, ``headless``: a batch run).
    The session link is cleared when the session is deleted; the refit stays usable.
    """

    __tablename__ = "rating_refits"
    __table_args__ = (
        CheckConstraint(sql_in("source", MetricSource), name="source"),
        NEVER_REUSE_IDS,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("evaluation_sessions.id", ondelete="SET NULL"), index=True
    )
    key: Mapped[str] = mapped_column(String(120))
    source: Mapped[MetricSource] = mapped_column(EnumString(MetricSource))
    transfer: Mapped[dict[str, Any]] = mapped_column()
    points: Mapped[int] = mapped_column(Integer)
    rmse: Mapped[float] = mapped_column(Float)
    spearman_rho: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    session: Mapped[EvaluationSession | None] = relationship(lazy="joined")

    @property
    def session_name(self) -> str | None:
        """The name of the session it was fitted to; None once that session is deleted."""
        return self.session.name if self.session is not None else None

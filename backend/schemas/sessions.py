"""Evaluation sessions: set-up, progress, trials and scores, and the per-cell results."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, StrictBool, model_validator

from backend.domain import CiMethod, SessionKind, SessionStatus, TrialState
from backend.schemas.base import (
    DiscardedReversals,
    ExperienceYears,
    Identifier,
    IndicatorName,
    Level,
    LongName,
    Name,
    OrmModel,
    OverridePath,
    ParameterValue,
    Replicates,
    RequestModel,
    Reversals,
    RowId,
    ScoreValue,
    Seed,
    ShortText,
    StaircaseStep,
    StaircaseTrials,
    TargetProbability,
    Text,
    VehicleRef,
)
from backend.schemas.catalog import ConditionOut, ScaleOut
from backend.schemas.cues import CueProfile

MAX_SESSION_VARIANTS = 8
MAX_EVALUATORS = 64
DEFAULT_EVALUATORS = 8


# --- sessions -----------------------------------------------------------------------------


class EvaluatorIn(RequestModel):
    """One panel member (paper §6: evaluators of different gender and driving experience)."""

    name: Name
    experience_years: ExperienceYears | None = None
    gender: ShortText | None = None


class StaircaseIn(RequestModel):
    """The staircase of a ``staircase`` session: which parameter it scales, between which
    values, and the step rule (Kaernbach's weighted up-down).

    Each trial is a pair of drives of the session's vehicle in its condition: the
    *standard* (``parameter`` = ``standard``) and the *comparison* (``standard + level ·
    (comparison − standard)``), in a random order; the evaluator says which had more of the
    session's ``attribute``. The level starts at ``start_level``, goes down by ``step`` after a
    right answer and up by ``step · target / (1 − target)`` after a wrong one, within [0, 1],
    and the track stops after ``max_reversals`` reversals or ``max_trials`` pairs.
    """

    parameter: OverridePath = Field(
        description="dotted parameter path, e.g. vcu.antijerk_time_constant_s"
    )
    standard: ParameterValue = Field(description="the standard drive's value")
    comparison: ParameterValue = Field(
        description="the comparison's value at level 1, the far end of the parameter range"
    )
    more: Literal["comparison", "standard"] = Field(
        default="comparison",
        description="which drive is expected to have more of the attribute (the right answer)",
    )
    start_level: Level = Field(default=1.0, description="level of the first pair")
    step: StaircaseStep = Field(default=0.05, description="level step after a right answer")
    target: TargetProbability = Field(
        default=0.75, description="the proportion right the track converges to"
    )
    max_reversals: Reversals = Field(default=12)
    max_trials: StaircaseTrials = Field(default=80, description="most pairs per evaluator")
    discard_reversals: DiscardedReversals = Field(
        default=2, description="first reversals left out of the threshold"
    )
    link: Literal["probit", "logit"] = Field(default="probit", description="psychometric fit")

    @model_validator(mode="after")
    def _range(self) -> StaircaseIn:
        if self.comparison == self.standard:
            raise ValueError(
                "comparison must differ from standard: the staircase needs a parameter range"
            )
        if self.discard_reversals >= self.max_reversals:
            raise ValueError("discard_reversals must be smaller than max_reversals")
        return self


class SessionCreate(RequestModel):
    """A new evaluation session (created as ``draft``).

    ``kind`` says what the evaluators do: ``rating`` (every vehicle × condition driven and
    scored 1–7, ``replicates`` times) or a difference test between exactly two vehicles on
    the chosen conditions: ``triangle`` (ISO 4120: three drives, two of the same vehicle;
    which is different?), ``duo_trio`` (a reference drive, then two; which is the
    reference's vehicle?) or ``paired`` (two drives; which has more of ``attribute``? The
    second vehicle is the one expected to have more). The difference tests are blind, their
    drives labelled "Drive 1/2/3" only, the serving orders counterbalanced over the
    evaluators; each evaluator answers one set per condition and replicate. ``staircase``:
    the just-noticeable difference of one parameter of one vehicle in one condition, pairs of
    a standard and a comparison drive whose level follows each answer (``staircase``).
    """

    name: LongName
    description: Text = ""
    kind: SessionKind = Field(default=SessionKind.RATING, description="what the evaluators do")
    variants: Annotated[list[VehicleRef], Field(min_length=1, max_length=MAX_SESSION_VARIANTS)]
    conditions: Annotated[list[Identifier], Field(min_length=1, max_length=200)] | None = Field(
        default=None, description="condition ids; default: the whole matrix (37)"
    )
    evaluators: (
        Annotated[list[EvaluatorIn], Field(min_length=1, max_length=MAX_EVALUATORS)] | None
    ) = Field(default=None, description=f"default: {DEFAULT_EVALUATORS} numbered slots")
    blinded: StrictBool = Field(default=True, description="show evaluators 'Vehicle A/B' only")
    engineering_readouts: StrictBool = Field(
        default=False,
        description="show evaluators objective readouts while driving (acceleration, jerk, "
        "motor torque, fuel cell and battery power, their charts); default: only what a "
        "driver sees (speedometer and pedals)",
    )
    allow_scoring_without_drive: StrictBool = Field(
        default=False,
        description="accept scores of trials nobody drove yet (default: a trial is scored "
        "after its drive, else 409)",
    )
    cues: CueProfile | None = Field(
        default=None,
        description="the cue profile every evaluator drives with (visual motion cueing in the "
        "driver's-eye view, sound, gamepad rumble; {} takes the defaults: all on); default: "
        "none, the 3D chase view only",
    )
    reference: VehicleRef | None = Field(
        default=None,
        description="a reference vehicle (preset name, variant name or variant id, not one of "
        "the variants; rating sessions only, a 422 for the other kinds): in every condition "
        "each evaluator drives it first, labelled 'Reference' and never blinded, then the "
        "session's vehicles (with replicates: again in every round); 4 on the scale means "
        "'as good as the reference'",
    )
    score_reference: StrictBool = Field(
        default=False,
        description="the evaluators score the reference too (default: its trials are "
        "drive-only: they do not count toward completeness and scoring them is a 409)",
    )
    replicates: Replicates = Field(
        default=1,
        description="how many times each evaluator drives and scores every trial (1–3), or "
        "answers each condition's set (difference tests); the replicates are spread through "
        "the randomized order, never back to back",
    )
    attribute: IndicatorName | None = Field(
        default=None,
        description="paired comparison and staircase: the indicator asked about ('which has "
        "more jerk?'), one of every chosen condition's indicators",
    )
    staircase: StaircaseIn | None = Field(
        default=None, description="staircase sessions: the parameter, its range, the step rule"
    )
    seed: Seed | None = Field(default=None, description="order seed; default: random")


class SessionCuesIn(RequestModel):
    """A session's new cue profile (null: no cues); refused once a trial was driven."""

    cues: CueProfile | None


class SessionVariantOut(BaseModel):
    """One vehicle of a session with its blind label (the reference: ``Reference``)."""

    id: int
    label: str
    name: str
    preset: str
    variant_id: int | None
    overrides: dict[str, Any]
    reference: bool = Field(default=False, description="the session's reference vehicle")


class EvaluatorOut(OrmModel):
    """A panel member (never with a token)."""

    id: int
    position: int
    name: str
    experience_years: float | None
    gender: str | None


class SessionOut(BaseModel):
    """An evaluation session."""

    id: int
    name: str
    description: str
    status: SessionStatus
    kind: SessionKind
    attribute: str | None = Field(
        description="the indicator a paired comparison or staircase asks about"
    )
    staircase: dict[str, Any] | None = Field(description="a staircase session's settings")
    blinded: bool
    engineering_readouts: bool
    allow_scoring_without_drive: bool
    cues: CueProfile | None = Field(description="the session's cue profile (null: no cues)")
    score_reference: bool = Field(description="the reference's trials are scored too")
    replicates: int
    seed: int
    created_at: datetime
    updated_at: datetime
    variants: list[SessionVariantOut] = Field(description="the compared vehicles")
    reference: SessionVariantOut | None = Field(
        description="the reference vehicle, driven first in every condition (None: no reference)"
    )
    conditions: list[str]
    evaluators: list[EvaluatorOut]
    scored_cells: int = Field(
        description="evaluator × variant × condition cells fully scored (a reference that is "
        "not scored is not counted)"
    )
    total_cells: int


class Invite(BaseModel):
    """An evaluator's invite: the only time their token is shown."""

    evaluator_id: int
    name: str
    token: str
    url: str


class SessionCreated(SessionOut):
    """A created session with one invite per evaluator."""

    invites: list[Invite]


class ProgressColumn(BaseModel):
    """One column of the progress matrix: a session variant × condition × replicate, or (a
    session of sets) a condition's set × replicate."""

    session_variant_id: int | None = Field(description="null for a column of sets")
    label: str
    condition: str
    reference: bool = Field(default=False, description="the reference vehicle's column")
    scored: bool = Field(
        default=True,
        description="its trials take scores (false: a drive-only reference, not counted)",
    )
    replicate: int = Field(default=1, description="which repetition (1..the session's replicates)")


class ProgressOut(BaseModel):
    """Who has scored what: ``matrix[e][c]`` for evaluator e and column c."""

    session_id: int
    evaluators: list[EvaluatorOut]
    columns: list[ProgressColumn]
    matrix: list[list[TrialState]]
    scored_cells: int
    total_cells: int


# --- evaluator side -----------------------------------------------------------------------


class ScoreIn(RequestModel):
    """One indicator's score of one trial."""

    trial_id: RowId
    indicator: IndicatorName
    score: ScoreValue = Field(description="1 Severe … 4 Fair (reference) … 7 Excellent")
    comment: Text | None = None


class ScoresSubmit(RequestModel):
    """Scores to create or update, written in one transaction."""

    scores: Annotated[list[ScoreIn], Field(min_length=1, max_length=1000)]


class ScoreOut(BaseModel):
    """A stored score with its context: the drive it was given for (``drive_number``) and,
    for a score of an earlier drive (``history=true``), when that drive was replaced."""

    id: int
    trial_id: int
    evaluator_id: int
    session_variant_id: int
    label: str
    condition: str
    replicate: int | None = Field(
        default=None, description="the trial's repetition (admin only; null for evaluators)"
    )
    category: str
    indicator: str
    score: int
    comment: str | None
    created_at: datetime
    updated_at: datetime
    drive_number: int = Field(description="the trial's drive it was given for (1 = first)")
    superseded_at: datetime | None = Field(
        default=None, description="set for a score of an earlier drive: the trial was driven again"
    )


class ProtocolViolation(BaseModel):
    """One way a drive did not follow its condition."""

    code: str = Field(description="a stable name, e.g. initial_speed_not_held, ended_early")
    message: str = Field(description="what went wrong, in plain words")


class TrialOut(BaseModel):
    """One trial; evaluators get the vehicle's name only if not blinded, never the metrics."""

    id: int
    position: int
    evaluator_id: int
    session_variant_id: int
    vehicle_label: str
    vehicle_name: str | None
    condition: ConditionOut
    set_id: int | None = Field(
        description="the set of drives this drive belongs to (difference tests; null: a rated "
        "trial)"
    )
    slot: int | None = Field(description="its place in the set: 0 is Drive 1 (null: a rated trial)")
    replicate: int | None = Field(
        description="the repetition of this vehicle × condition (admin only: evaluators see "
        "replicates as separate trials, null)"
    )
    started_at: datetime | None
    finished_at: datetime | None
    lateness: dict[str, Any] | None
    metrics: dict[str, Any] | None = Field(description="objective metrics (admin only)")
    cues: dict[str, Any] | None = Field(
        default=None,
        description="the cue profile the stored drive ran with and the cues its page reported "
        "active ({profile, active}); null: no cue profile",
    )
    photon_latency: dict[str, Any] | None = Field(
        default=None,
        description="what the drive's page measured: pedal-to-photon p50/p99 (ms), sound and "
        "rumble lag, the driver camera's update rate",
    )
    has_trace: bool
    protocol_ok: bool | None = Field(
        description="the stored drive followed its condition (null: not driven, or driven "
        "before drives were checked); results leave out drives that did not"
    )
    protocol_violations: list[ProtocolViolation] = Field(
        description="how the stored drive did not follow its condition"
    )
    drive_number: int = Field(description="stored drives of this trial (0: not driven yet)")
    earlier_scores: int = Field(
        description="scores given for earlier drives, kept in the history (not counted)"
    )
    scores: dict[str, int]
    comments: dict[str, str]
    reference: bool = Field(
        default=False,
        description="a trial of the session's reference vehicle (labelled 'Reference', never "
        "blinded), driven first in its condition",
    )
    scored: bool = Field(
        default=True,
        description="the trial takes scores (false: a drive-only reference trial)",
    )
    complete: bool = Field(
        description="every indicator scored (always false for a trial that takes no scores)"
    )
    drive_running: bool = Field(
        default=False,
        description="a drive of this trial runs now (its page, reloaded, goes back to it)",
    )


class MeOut(BaseModel):
    """The calling evaluator and their session."""

    evaluator: EvaluatorOut
    session_id: int
    session_name: str
    session_status: SessionStatus
    session_kind: SessionKind
    blinded: bool
    engineering_readouts: bool
    reference: str | None = Field(
        default=None,
        description="the session's reference vehicle's name (None: no reference); 4 on the "
        "scale means 'as good as the reference you just drove'",
    )
    score_reference: bool = Field(default=False, description="the reference is scored too")
    allow_scoring_without_drive: bool
    scale: ScaleOut
    trials_total: int = Field(description="trials that take scores")
    trials_complete: int


# --- results ------------------------------------------------------------------------------


class VariantRef(BaseModel):
    """A session variant as the results name it: its id, blind label and vehicle name."""

    session_variant_id: int
    label: str
    variant: str


class CellOut(VariantRef):
    """Statistics of one variant × condition × indicator (see :mod:`backend.services.cells`)."""

    condition: str
    category: str
    indicator: str
    n: int
    mean: float | None
    sd: float | None
    ci_low: float | None
    ci_high: float | None
    minimum: float | None
    maximum: float | None
    complete: bool
    ci_method: CiMethod = Field(description="which interval ci_low/ci_high are")


class CategoryMeanOut(VariantRef):
    """Mean of a category's cell means for one variant."""

    category: str
    mean: float | None
    scored_cells: int
    total_cells: int
    indicators: dict[str, float | None]


class ResultsOut(BaseModel):
    """A session's aggregated scores."""

    session_id: int
    evaluators: int = Field(description="evaluators whose scores the cells use")
    evaluator_ids: list[int]
    include_nonconforming: bool = Field(
        description="scores of drives that did not follow their condition are counted"
    )
    nonconforming_drives: int = Field(
        description="stored drives that did not follow their condition (left out unless "
        "include_nonconforming)"
    )
    confidence: float
    ci_method: CiMethod
    ci_description: str
    complete: bool
    cells: list[CellOut]
    categories: list[CategoryMeanOut]

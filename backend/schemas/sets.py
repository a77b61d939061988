"""Sets of drives answered with one choice (difference tests, staircases), the answers and the
difference tests' results."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from backend.domain import SessionKind
from backend.schemas.base import DriveNumber, RequestModel


class SetDrive(BaseModel):
    """One drive of a set, as its evaluator sees it: "Drive 1", its trial, whether driven."""

    drive: int = Field(description="1, 2, 3: the drive's number in the set")
    trial_id: int
    driven: bool
    vehicle_label: str | None = Field(
        default=None, description="the vehicle's blind label (admin only; null for evaluators)"
    )
    value: float | None = Field(
        default=None,
        description="staircase: the drive's value of the parameter (admin only)",
    )


class SetOut(BaseModel):
    """A set of drives and its question; the answer once given. Which drive is the right
    answer is shown to the admin only."""

    id: int
    evaluator_id: int
    position: int = Field(description="the set's place in the evaluator's order (0 first)")
    kind: SessionKind
    condition: str
    question: str
    choices: list[int] = Field(description="the drive numbers the answer may name")
    drives: list[SetDrive]
    ready: bool = Field(
        description="the set may be answered now: every drive driven (or the session allows "
        "answering without a drive), not answered yet, the session open"
    )
    answer: int | None = Field(description="the drive chosen (null: not answered yet)")
    answered_at: datetime | None
    replicate: int | None = Field(default=None, description="admin only")
    order: str | None = Field(
        default=None,
        description="admin only: the serving order, A and B the session's first and second "
        "vehicle (S standard, C comparison for a staircase)",
    )
    correct: int | None = Field(default=None, description="admin only: the right drive")
    is_correct: bool | None = Field(default=None, description="admin only")
    level: float | None = Field(default=None, description="admin only: staircase level (0–1)")


class AnswerIn(RequestModel):
    """The evaluator's choice: the number of a drive of the set."""

    drive: DriveNumber = Field(
        description="triangle: the drive that was different (1–3); duo–trio: the drive that "
        "was the reference's vehicle (2 or 3); paired and staircase: the drive with more of "
        "the attribute (1 or 2)"
    )


class DifferenceTestOut(BaseModel):
    """The exact binomial test of one condition's answers (or of all of them) against chance,
    Thurstonian d′ and the evaluators needed for the target power."""

    condition: str = Field(description="a condition id, or 'all' for every answer pooled")
    answered: int
    correct: int
    proportion: float | None
    p_value: float | None = Field(description="one-sided exact binomial test against chance")
    significant: bool | None
    critical_correct: int | None = Field(
        description="fewest correct answers of this many that would be significant"
    )
    proportion_ci: tuple[float, float] | None = Field(description="exact (Clopper–Pearson)")
    d_prime: float | None = Field(description="Thurstonian d′; null for ∞ (every answer right)")
    d_prime_se: float | None
    d_prime_ci: tuple[float, float | None] | None = Field(
        description="from the proportion's exact interval (upper end null: ∞)"
    )
    d_prime_for_power: float | None = Field(
        description="the d′ the sample size is computed for (the request's, else the observed)"
    )
    evaluators_for_power: int | None = Field(
        description="answers (evaluators) needed to detect d_prime_for_power with the target "
        "power at alpha; null where d′ is 0 or ∞"
    )
    power_at_answered: float | None = Field(
        description="the power of this many answers at d_prime_for_power"
    )
    orders: dict[str, int] = Field(description="answered sets per serving order")
    chosen: dict[str, int] = Field(
        description="paired comparison: how often each vehicle (blind label) was chosen as "
        "having more of the attribute"
    )


class DiscriminationOut(BaseModel):
    """The result of a difference test session (triangle, duo–trio, paired comparison)."""

    session_id: int
    kind: SessionKind
    protocol: str = Field(description="triangle, duo_trio or two_afc")
    chance: float
    attribute: str | None
    question: str
    vehicles: dict[str, str] = Field(description="A and B of the serving orders -> blind label")
    vehicle_names: dict[str, str] = Field(description="blind label -> vehicle name")
    expected_more: str | None = Field(
        description="paired comparison: the blind label of the vehicle expected to have more"
    )
    alpha: float
    confidence: float
    target_power: float
    sets: int
    answered: int
    conditions: list[DifferenceTestOut]
    overall: DifferenceTestOut
    notes: list[str]


class EstimateOut(BaseModel):
    """A point estimate with its delta-method standard error and two-sided interval
    (Fieller's, for a ratio of the psychometric fit's coefficients)."""

    value: float
    se: float
    ci_low: float | None = Field(description="null: unbounded below")
    ci_high: float | None = Field(
        description="null: unbounded above (the fitted slope is not significantly positive)"
    )


class PsychometricOut(BaseModel):
    """A psychometric function ``P(right | x) = F(intercept + slope·x)`` fitted to a
    staircase's answers by a binomial GLM; x is the comparison's difference from the standard
    in parameter units (its absolute value)."""

    link: str
    intercept: float
    slope: float
    n_trials: int
    n_levels: int
    confidence: float
    pse: EstimateOut = Field(description="x at P = 0.5: the point of subjective equality")
    jnd: EstimateOut = Field(description="half the 25–75 % spread: the just-noticeable difference")
    x75: EstimateOut = Field(description="x at P = 0.75 (pse + jnd)")
    deviance: float


class StaircasePairOut(BaseModel):
    """One answered (or pending) pair of a staircase."""

    pair: int = Field(description="1, 2, …")
    set_id: int
    level: float
    value: float = Field(description="the comparison's parameter value")
    difference: float = Field(description="|value − standard|, parameter units")
    order: str = Field(description="SC: standard first; CS: comparison first")
    answer: int | None
    correct: bool | None


class StaircaseTrackOut(BaseModel):
    """One evaluator's staircase: its pairs, reversals, threshold and psychometric fit."""

    evaluator_id: int
    name: str
    pairs: list[StaircasePairOut]
    answered: int
    finished: bool
    next_level: float | None
    reversal_levels: list[float]
    threshold_level: float | None = Field(
        description="mean level of the counted reversals (the staircase's own estimate)"
    )
    threshold_difference: float | None = Field(description="the threshold in parameter units")
    fit: PsychometricOut | None
    fit_error: str | None = Field(description="why no function could be fitted (yet)")


class StaircaseOut(BaseModel):
    """The result of a staircase session: per evaluator and for the panel pooled."""

    session_id: int
    parameter: str
    standard: float
    comparison: float
    more: str
    attribute: str
    question: str
    target: float
    link: str
    evaluators: list[StaircaseTrackOut]
    panel_fit: PsychometricOut | None = Field(description="every evaluator's answers pooled")
    panel_fit_error: str | None
    notes: list[str]

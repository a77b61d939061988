"""Sets of drives answered with one choice: the difference tests (triangle, duo–trio, paired
comparison) between a session's two vehicles, their answers and their results.

Design: per condition and replicate, the protocol's serving orders are dealt out to the
evaluators counterbalanced (:func:`backend.panel.discrimination.presentation_orders`: the six
triangle orders AAB, ABA, BAA, ABB, BAB, BBA in rounds, the odd vehicle alternating), ``A``
being the session's first vehicle and ``B`` its second; each evaluator answers their sets in
a seeded random order of the conditions (:func:`backend.ordering.set_order`). Every drive is a
trial of the set (its ``slot``), shown to the evaluator as "Drive 1/2/3" only
(:func:`backend.services.blinding.visible_vehicle`).

Answers are final: a set is answered once, after its drives (unless the session allows
answering without a drive), while the session is open. The results are the exact one-sided
binomial test against chance, Thurstone's d′ with its interval and the number of evaluators
needed for a target power (:mod:`backend.panel.discrimination`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any

from fastapi import HTTPException, status
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from backend.auth import AuthError, Principal
from backend.catalog import validate_indicator
from backend.domain import DIFFERENCE_KINDS, SessionKind, SessionStatus
from backend.errors import FieldError
from backend.models import EvaluationSession, Evaluator, Trial, TrialSet, utcnow
from backend.ordering import presentation_seed, set_order
from backend.panel import discrimination as dt
from backend.schemas import (
    AnswerIn,
    DifferenceTestOut,
    DiscriminationOut,
    SessionCreate,
    SetDrive,
    SetOut,
)
from backend.vehicles import session_variant_spec

PROTOCOLS: dict[SessionKind, dt.Protocol] = {
    SessionKind.TRIANGLE: "triangle",
    SessionKind.DUO_TRIO: "duo_trio",
    SessionKind.PAIRED: "two_afc",
}
"""The statistical protocol of each difference test."""
CHOICES: dict[SessionKind, list[int]] = {
    SessionKind.TRIANGLE: [1, 2, 3],
    SessionKind.DUO_TRIO: [2, 3],
    SessionKind.PAIRED: [1, 2],
    SessionKind.STAIRCASE: [1, 2],
}
"""The drive numbers an answer may name, per kind."""
KIND_NAMES = {
    SessionKind.TRIANGLE: "a triangle test",
    SessionKind.DUO_TRIO: "a duo–trio test",
    SessionKind.PAIRED: "a paired comparison",
    SessionKind.STAIRCASE: "a staircase",
}


def attribute_words(attribute: str) -> str:
    """An indicator as the question says it: ``speed_response`` -> ``speed response``."""
    return attribute.replace("_", " ")


def question(kind: SessionKind, attribute: str | None) -> str:
    """What the evaluator is asked after the set's drives."""
    if kind == SessionKind.TRIANGLE:
        return "Two of the three drives were the same vehicle. Which drive was different?"
    if kind == SessionKind.DUO_TRIO:
        return (
            "Drive 1 was the reference. Which of drives 2 and 3 was the same vehicle as the "
            "reference?"
        )
    return f"Which of the two drives had more {attribute_words(attribute or '')}?"


# --- design -------------------------------------------------------------------------------


def check_difference_design(body: SessionCreate, n_vehicles: int, condition_ids: list[str]) -> None:
    """422 naming the field for a difference test that cannot be run as asked: not exactly
    two vehicles, no conditions chosen, not blinded, an attribute missing (paired) or given
    where none is asked (triangle, duo–trio), or not an indicator of every condition."""
    kind = body.kind
    what = KIND_NAMES[kind]
    if n_vehicles != 2:
        raise FieldError(
            "variants",
            f"{what} compares exactly two vehicles; got {n_vehicles}",
        )
    if body.conditions is None:
        raise FieldError("conditions", f"choose the conditions of {what}")
    if not body.blinded:
        raise FieldError(
            "blinded", f"{what} is blind: its evaluators see 'Drive 1/2/3' only (blinded true)"
        )
    if kind == SessionKind.PAIRED:
        if body.attribute is None:
            raise FieldError(
                "attribute", "a paired comparison asks which drive has more of an indicator"
            )
        for condition in condition_ids:
            validate_indicator(condition, body.attribute, "attribute")
    elif body.attribute is not None:
        raise FieldError(
            "attribute", f"{what} asks which drive differs, not about an attribute; leave it out"
        )


def build_difference_sets(
    session: EvaluationSession, evaluators: Sequence[Evaluator], kind: SessionKind
) -> None:
    """Give every evaluator their sets and drives (module docstring); the session's two
    variants are A (first) and B (second)."""
    protocol = PROTOCOLS[kind]
    conditions = session.condition_ids
    names = [str(e.position) for e in evaluators]
    dealt = {
        (condition, replicate): dt.presentation_orders(
            protocol, names, presentation_seed(session.seed, condition, replicate)
        )
        for condition in conditions
        for replicate in range(1, session.replicates + 1)
    }
    vehicles = {"A": session.variants[0], "B": session.variants[1]}
    for k, evaluator in enumerate(evaluators):
        position = 0
        for set_position, (condition, replicate) in enumerate(
            set_order(session.seed, evaluator.position, conditions, session.replicates)
        ):
            presentation = dealt[(condition, replicate)][k]
            trial_set = TrialSet(
                position=set_position,
                condition_id=condition,
                replicate=replicate,
                order=presentation.order,
                correct=presentation.correct,
            )
            evaluator.sets.append(trial_set)
            for slot, letter in enumerate(presentation.order):
                evaluator.trials.append(
                    Trial(
                        position=position,
                        session_variant=vehicles[letter],
                        condition_id=condition,
                        replicate=replicate,
                        slot=slot,
                        trial_set=trial_set,
                    )
                )
                position += 1


# --- evaluators: their sets and answers ---------------------------------------------------


def _ready(session: EvaluationSession, trial_set: TrialSet) -> bool:
    driven = all(t.finished_at is not None for t in trial_set.trials)
    return (
        session.status == SessionStatus.OPEN
        and trial_set.answer is None
        and bool(trial_set.trials)
        and (driven or session.allow_scoring_without_drive)
    )


def set_out(principal: Principal, session: EvaluationSession, trial_set: TrialSet) -> SetOut:
    """A set as ``principal`` may see it: its evaluator sees drive numbers, never the order,
    the vehicles or the right answer; the admin sees all of it."""
    admin = principal.is_admin
    drives = [
        SetDrive(
            drive=t.slot + 1,
            trial_id=t.id,
            driven=t.finished_at is not None,
            vehicle_label=t.session_variant.label if admin else None,
            value=_drive_value(session, t) if admin else None,
        )
        for t in trial_set.trials
    ]
    design = session.design or {}
    return SetOut(
        id=trial_set.id,
        evaluator_id=trial_set.evaluator_id,
        position=trial_set.position,
        kind=session.kind,
        condition=trial_set.condition_id,
        question=question(session.kind, design.get("attribute")),
        choices=CHOICES[session.kind],
        drives=drives,
        ready=_ready(session, trial_set),
        answer=None if trial_set.answer is None else trial_set.answer + 1,
        answered_at=trial_set.answered_at,
        replicate=trial_set.replicate if admin else None,
        order=trial_set.order if admin else None,
        correct=trial_set.correct + 1 if admin else None,
        is_correct=trial_set.is_correct if admin else None,
        level=trial_set.level if admin else None,
    )


def _drive_value(session: EvaluationSession, trial: Trial) -> float | None:
    parameter = (session.design or {}).get("staircase", {}).get("parameter")
    if parameter is None or not trial.overrides:
        return None
    value = trial.overrides.get(parameter)
    return float(value) if isinstance(value, int | float) else None


def _sets_query(session_id: int) -> Any:
    return (
        select(TrialSet)
        .join(Evaluator, TrialSet.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session_id)
        .options(selectinload(TrialSet.trials).joinedload(Trial.session_variant))
        .order_by(Evaluator.position, TrialSet.position)
    )


def list_sets(db: Session, session: EvaluationSession, principal: Principal) -> list[SetOut]:
    """An evaluator's own sets in their order; the admin gets everyone's."""
    query = _sets_query(session.id)
    if principal.evaluator is not None:
        query = query.where(TrialSet.evaluator_id == principal.evaluator.id)
    return [set_out(principal, session, s) for s in db.scalars(query).unique().all()]


def load_set(
    db: Session, session: EvaluationSession, set_id: int, evaluator: Evaluator
) -> TrialSet:
    """The evaluator's set ``set_id`` of ``session`` (404: none in the session; 403: another
    evaluator's)."""
    trial_set = db.get(TrialSet, set_id)
    if trial_set is None or trial_set.evaluator.session_id != session.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no set {set_id} in session {session.id}")
    if trial_set.evaluator_id != evaluator.id:
        raise AuthError(status.HTTP_403_FORBIDDEN, f"set {set_id} belongs to another evaluator")
    return trial_set


def record_answer(session: EvaluationSession, trial_set: TrialSet, body: AnswerIn) -> None:
    """Check and store the answer on ``trial_set`` (not committed): 409 for a closed session,
    a set answered before or drives not driven yet; 422 on ``drive`` for a drive the question
    does not offer."""
    if session.status != SessionStatus.OPEN:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session.id} is {session.status}: answers can be given only while open",
        )
    if trial_set.answer is not None:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"set {trial_set.id} was answered before (drive {trial_set.answer + 1}); answers "
            "are final",
        )
    undriven = [t.slot + 1 for t in trial_set.trials if t.finished_at is None]
    if undriven and not session.allow_scoring_without_drive:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"set {trial_set.id}: drive {', '.join(map(str, undriven))} not driven yet; answer "
            "after the set's drives",
        )
    choices = CHOICES[session.kind]
    if body.drive not in choices:
        raise FieldError(
            "drive", f"the question offers drive {' or '.join(map(str, choices))}; got {body.drive}"
        )
    trial_set.answer = body.drive - 1
    trial_set.is_correct = trial_set.answer == trial_set.correct
    trial_set.answered_at = utcnow()


# --- results (admin) ----------------------------------------------------------------------


def _number(value: float) -> float | None:
    return value if math.isfinite(value) else None


def difference_test(
    condition: str,
    sets: Sequence[TrialSet],
    protocol: dt.Protocol,
    alpha: float,
    target_power: float,
    d_prime: float | None,
    labels: dict[str, str],
) -> DifferenceTestOut:
    """The test of the answered ``sets`` (one condition's, or all)."""
    answered = [s for s in sets if s.answer is not None]
    orders = dict(sorted(Counter(s.order for s in answered).items()))
    chosen: dict[str, int] = {}
    if protocol == "two_afc":
        counts = Counter(labels[s.order[s.answer]] for s in answered if s.answer is not None)
        chosen = {label: counts.get(label, 0) for label in labels.values()}
    correct = sum(1 for s in answered if s.is_correct)
    empty: dict[str, Any] = {
        "proportion": None,
        "p_value": None,
        "significant": None,
        "critical_correct": None,
        "proportion_ci": None,
        "d_prime": None,
        "d_prime_se": None,
        "d_prime_ci": None,
    }
    result: dict[str, Any] = empty
    observed: float | None = None
    if answered:
        test = dt.discrimination_test(correct, len(answered), protocol, alpha=alpha)
        observed = test.d_prime
        result = {
            "proportion": test.proportion,
            "p_value": test.p_value,
            "significant": test.significant,
            "critical_correct": test.critical_correct,
            "proportion_ci": test.proportion_ci,
            "d_prime": _number(test.d_prime),
            "d_prime_se": test.d_prime_se,
            "d_prime_ci": (test.d_prime_ci[0], _number(test.d_prime_ci[1])),
        }
    wanted = d_prime if d_prime is not None else observed
    needed: int | None = None
    power_now: float | None = None
    if wanted is not None and 0.0 < wanted < math.inf:
        try:
            needed = dt.trials_for_power(wanted, protocol, target_power, alpha).n
        except ValueError:
            needed = None  # not reached within the search limit
        if answered:
            power_now = dt.power(len(answered), wanted, protocol, alpha)
    return DifferenceTestOut(
        condition=condition,
        answered=len(answered),
        correct=correct,
        **result,
        d_prime_for_power=wanted if wanted is not None and math.isfinite(wanted) else None,
        evaluators_for_power=needed,
        power_at_answered=power_now,
        orders=orders,
        chosen=chosen,
    )


def discrimination(
    db: Session,
    session: EvaluationSession,
    alpha: float,
    target_power: float,
    d_prime: float | None,
) -> DiscriminationOut:
    """The result of a difference test session, per condition and pooled."""
    if session.kind not in DIFFERENCE_KINDS:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session.id} is a {session.kind} session, not a difference test",
        )
    protocol = PROTOCOLS[session.kind]
    sets = list(db.scalars(_sets_query(session.id)).unique().all())
    first, second = session.variants[0], session.variants[1]
    labels = {"A": first.label, "B": second.label}
    args = (protocol, alpha, target_power, d_prime, labels)
    per_condition = [
        difference_test(c, [s for s in sets if s.condition_id == c], *args)
        for c in session.condition_ids
    ]
    notes = [
        "Each answer counts as one trial of the binomial test; a proportion at or below "
        "chance gives d′ = 0, every answer right d′ = ∞ (shown as null), where no sample "
        "size can be computed."
    ]
    if session.replicates > 1:
        notes.append(
            "With replicates, one evaluator's answers are not independent: the pooled test "
            "treats them as if they were, so read it with care."
        )
    if session.kind == SessionKind.PAIRED:
        notes.append(
            f"Correct means choosing {second.label}, the vehicle expected to have more "
            f"{attribute_words((session.design or {}).get('attribute', ''))}; the test is "
            "one-sided."
        )
    answered = sum(1 for s in sets if s.answer is not None)
    return DiscriminationOut(
        session_id=session.id,
        kind=session.kind,
        protocol=protocol,
        chance=dt.CHANCE[protocol],
        attribute=(session.design or {}).get("attribute"),
        question=question(session.kind, (session.design or {}).get("attribute")),
        vehicles=labels,
        vehicle_names={v.label: session_variant_spec(v).name for v in session.variants},
        expected_more=second.label if session.kind == SessionKind.PAIRED else None,
        alpha=alpha,
        confidence=0.95,
        target_power=target_power,
        sets=len(sets),
        answered=answered,
        conditions=per_condition,
        overall=difference_test("all", sets, *args),
        notes=notes,
    )

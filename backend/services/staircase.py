"""Staircase sessions: the just-noticeable difference of one vehicle parameter.

Each trial is a pair of drives (a :class:`~backend.models.TrialSet` of two) of the session's
vehicle in its condition: the *standard*, with the parameter at ``standard``, and the
*comparison*, at ``standard + level · (comparison − standard)`` (the drive's ``overrides``), in
a seeded random order ("SC" or "CS"). The evaluator says which drive had more of the
attribute; the right answer is the drive the design expects to have more (``more``: the
comparison by default). After each answer the evaluator's next level follows from all their
answers so far by Kaernbach's weighted up-down rule
(:class:`backend.panel.staircase.WeightedUpDown`), and the next pair is created, until the track
stops. The result fits a psychometric function per evaluator and pooled
(:func:`backend.panel.staircase.fit_psychometric`) to the answers against the comparison's
difference from the standard, for the JND and the PSE with confidence intervals.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from typing import Any

from fastapi import HTTPException, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from backend.catalog import validate_indicator
from backend.domain import SessionKind
from backend.errors import FieldError
from backend.models import EvaluationSession, Evaluator, Trial, TrialSet
from backend.panel.staircase import PsychometricFit, WeightedUpDown, fit_psychometric
from backend.schemas import (
    EstimateOut,
    PsychometricOut,
    SessionCreate,
    StaircaseIn,
    StaircaseOut,
    StaircasePairOut,
    StaircaseTrackOut,
)
from backend.services.sets import question
from backend.vehicles import VehicleSpec
from sim_core.params import ParameterError, apply_overrides, load_vehicle


def check_design(
    body: SessionCreate, specs: Sequence[VehicleSpec], condition_ids: list[str]
) -> dict[str, Any]:
    """The stored design of a staircase session, or a 422 naming the field: one vehicle, one
    condition, blinded, one replicate, an attribute of the condition, and a parameter path
    whose standard, comparison and start values the vehicle accepts."""
    if len(specs) != 1:
        raise FieldError(
            "variants", f"a staircase scales one parameter of one vehicle; got {len(specs)}"
        )
    if body.conditions is None or len(condition_ids) != 1:
        raise FieldError("conditions", "a staircase is driven in exactly one condition")
    if not body.blinded:
        raise FieldError("blinded", "a staircase is blind: its drives are 'Drive 1/2' only")
    if body.replicates != 1:
        raise FieldError(
            "replicates", "a staircase adapts to each answer; it has no replicates (use 1)"
        )
    if body.staircase is None:
        raise FieldError(
            "staircase", "is required: the parameter, its standard and comparison values"
        )
    if body.attribute is None:
        raise FieldError("attribute", "a staircase asks which drive has more of an indicator")
    validate_indicator(condition_ids[0], body.attribute, "attribute")
    design = body.staircase
    vehicle = specs[0]
    staircase = _staircase(design)
    for field, value in (
        ("standard", design.standard),
        ("comparison", design.comparison),
        ("start_level", staircase.value(design.start_level)),
    ):
        try:
            apply_overrides(
                load_vehicle(vehicle.preset), {**vehicle.overrides, design.parameter: value}
            )
        except ParameterError as exc:
            unknown = exc.message.startswith("unknown parameter path")
            where = "staircase.parameter" if unknown else f"staircase.{field}"
            raise FieldError(where, f"{exc.path}: {exc.message}") from None
    return {"attribute": body.attribute, "staircase": design.model_dump()}


def _staircase(design: StaircaseIn | dict[str, Any]) -> WeightedUpDown:
    d = design if isinstance(design, StaircaseIn) else StaircaseIn.model_validate(design)
    return WeightedUpDown(
        target=d.target,
        start=d.start_level,
        step_down=d.step,
        max_reversals=d.max_reversals,
        max_trials=d.max_trials,
        discard_reversals=d.discard_reversals,
        standard=d.standard,
        comparison=d.comparison,
    )


def _settings(session: EvaluationSession) -> StaircaseIn:
    return StaircaseIn.model_validate((session.design or {})["staircase"])


def _add_pair(
    session: EvaluationSession, evaluator: Evaluator, pair: int, level: float, position: int
) -> TrialSet:
    """The evaluator's ``pair``-th (0-based) pair at ``level``, its drives from trial
    ``position`` on."""
    design = _settings(session)
    value = _staircase(design).value(level)
    rng = random.Random(f"{session.seed}:{evaluator.position}:pair:{pair}")
    order = "SC" if rng.random() < 0.5 else "CS"
    expected = "C" if design.more == "comparison" else "S"
    trial_set = TrialSet(
        position=pair,
        condition_id=session.condition_ids[0],
        replicate=pair + 1,
        order=order,
        correct=order.index(expected),
        level=level,
        value=value,
    )
    evaluator.sets.append(trial_set)
    for slot, letter in enumerate(order):
        evaluator.trials.append(
            Trial(
                position=position + slot,
                session_variant=session.variants[0],
                condition_id=session.condition_ids[0],
                replicate=pair + 1,
                slot=slot,
                overrides={design.parameter: design.standard if letter == "S" else value},
                trial_set=trial_set,
            )
        )
    return trial_set


def build_first_pairs(session: EvaluationSession, evaluators: Sequence[Evaluator]) -> None:
    """Every evaluator's first pair, at the start level."""
    start = _settings(session).start_level
    for evaluator in evaluators:
        _add_pair(session, evaluator, 0, start, 0)


def after_answer(db: Session, session: EvaluationSession, evaluator: Evaluator) -> None:
    """Create the evaluator's next pair at the level their answers so far give (nothing once
    the track has stopped). Call after the answer is recorded, before the commit."""
    sets = db.scalars(
        select(TrialSet).where(TrialSet.evaluator_id == evaluator.id).order_by(TrialSet.position)
    ).all()
    if any(s.answer is None for s in sets):
        return  # a pair is still open
    state = _staircase(_settings(session)).run([bool(s.is_correct) for s in sets])
    if state.finished or state.next_level is None:
        return
    last = db.scalar(select(func.max(Trial.position)).where(Trial.evaluator_id == evaluator.id))
    _add_pair(session, evaluator, len(sets), state.next_level, (last or 0) + 1)


def _estimate(e: Any) -> EstimateOut:
    low, high = e.ci
    return EstimateOut(
        value=e.value,
        se=e.se,
        ci_low=low if math.isfinite(low) else None,
        ci_high=high if math.isfinite(high) else None,
    )


def _fit_out(fit: PsychometricFit) -> PsychometricOut:
    return PsychometricOut(
        link=fit.link,
        intercept=fit.intercept,
        slope=fit.slope,
        n_trials=fit.n_trials,
        n_levels=fit.n_levels,
        confidence=fit.confidence,
        pse=_estimate(fit.pse),
        jnd=_estimate(fit.jnd),
        x75=_estimate(fit.x75),
        deviance=fit.deviance,
    )


def _fit(
    differences: list[float], right: list[bool], link: str
) -> tuple[PsychometricOut | None, str | None]:
    if not differences:
        return None, "no answers yet"
    try:
        fitted = fit_psychometric(
            differences,
            [1.0 if r else 0.0 for r in right],
            link="logit" if link == "logit" else "probit",
        )
    except ValueError as exc:
        return None, str(exc)
    return _fit_out(fitted), None


def result(db: Session, session: EvaluationSession) -> StaircaseOut:
    """Each evaluator's track and fit, and the panel's pooled fit."""
    if session.kind != SessionKind.STAIRCASE:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session.id} is a {session.kind} session, not a staircase",
        )
    design = _settings(session)
    staircase = _staircase(design)
    span = abs(design.comparison - design.standard)
    sets = db.scalars(
        select(TrialSet)
        .join(Evaluator, TrialSet.evaluator_id == Evaluator.id)
        .where(Evaluator.session_id == session.id)
        .options(selectinload(TrialSet.trials))
        .order_by(Evaluator.position, TrialSet.position)
    ).all()
    by_evaluator: dict[int, list[TrialSet]] = {}
    for s in sets:
        by_evaluator.setdefault(s.evaluator_id, []).append(s)
    tracks = []
    pooled_x: list[float] = []
    pooled_y: list[bool] = []
    for evaluator in session.evaluators:
        own = by_evaluator.get(evaluator.id, [])
        answered = [s for s in own if s.answer is not None]
        state = staircase.run([bool(s.is_correct) for s in answered])
        x = [float(s.level or 0.0) * span for s in answered]
        y = [bool(s.is_correct) for s in answered]
        pooled_x += x
        pooled_y += y
        fit, error = _fit(x, y, design.link)
        tracks.append(
            StaircaseTrackOut(
                evaluator_id=evaluator.id,
                name=evaluator.name,
                pairs=[
                    StaircasePairOut(
                        pair=s.position + 1,
                        set_id=s.id,
                        level=float(s.level or 0.0),
                        value=float(s.value if s.value is not None else design.standard),
                        difference=float(s.level or 0.0) * span,
                        order=s.order,
                        answer=None if s.answer is None else s.answer + 1,
                        correct=s.is_correct,
                    )
                    for s in own
                ],
                answered=len(answered),
                finished=state.finished,
                next_level=state.next_level,
                reversal_levels=state.reversal_levels,
                threshold_level=state.threshold,
                threshold_difference=None if state.threshold is None else state.threshold * span,
                fit=fit,
                fit_error=error,
            )
        )
    panel_fit, panel_error = _fit(pooled_x, pooled_y, design.link)
    return StaircaseOut(
        session_id=session.id,
        parameter=design.parameter,
        standard=design.standard,
        comparison=design.comparison,
        more=design.more,
        attribute=str((session.design or {}).get("attribute")),
        question=question(session.kind, (session.design or {}).get("attribute")),
        target=design.target,
        link=design.link,
        evaluators=tracks,
        panel_fit=panel_fit,
        panel_fit_error=panel_error,
        notes=[
            "x is the comparison's difference from the standard, |value − standard|, in the "
            "parameter's units; a right answer names the drive expected to have more of the "
            f"attribute (the {design.more}).",
            "The intervals are Fieller's for each ratio of the GLM's coefficients (from its "
            "covariance); in simulated staircases the 95 % intervals of the JND covered the "
            "true value in about 94 % of pooled panels and 91 % of single tracks. An open "
            "end means the slope is not significantly positive.",
        ],
    )

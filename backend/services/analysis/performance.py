"""Panel performance of a rating session: PanelCheck's analyses (:mod:`backend.panel.performance`)
on the session's current scores, with the flags in plain words.

The scores are loaded in one query as the long table the library takes (evaluator id, vehicle's
blind label, condition, indicator, replicate, score), without those of drives that did not
follow their condition unless ``include_nonconforming``. Only the compared vehicles' scores are
analysed: a scored reference vehicle is left out (it is driven unblinded and anchors the scale,
4 = as good as the reference, so it would tell nothing of whether the evaluators can tell the
vehicles apart; the results show it beside them). A *product* is one vehicle in one
condition (``Vehicle A | start_30``); with ``condition`` only that condition's scores are used
and the products are the vehicles. Flagged evaluators' scores are kept: the flags are shown,
and the results can be asked for without them (``exclude_flagged``).

A computed analysis is kept (:data:`CACHE_SIZE` of them) with the fingerprint of the scores
it was computed from (their number, sum, largest id and latest change, one aggregate query):
asked again while the scores are the same, it is answered from the cache.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from fastapi import HTTPException, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.domain import SessionKind
from backend.errors import FieldError
from backend.models import EvaluationSession, Evaluator, Score, Trial
from backend.panel import performance as pp
from backend.schemas import (
    AnovaRowOut,
    EvaluatorIndicatorOut,
    FlagOut,
    FlagRulesOut,
    LoadingOut,
    ManhattanOut,
    ManhattanRowOut,
    PanelAnovaOut,
    PanelEvaluator,
    PanelOut,
    ProductTestOut,
    ProfileLine,
    ProfileOut,
    Tucker1Out,
    WithoutFlaggedOut,
)
from backend.services.exports import csv_text
from backend.services.sessions import conforming, load_session
from backend.vehicles import session_variant_spec

STAT_COLUMNS = [
    "evaluator_id",
    "evaluator",
    "indicator",
    "n_products",
    "n_scores",
    "f",
    "p",
    "df_between",
    "df_within",
    "f_critical_05",
    "mse",
    "mse_ratio",
    "mean",
    "sd",
    "range",
    "agreement",
    "tucker1_pc1",
    "tucker1_pc2",
    "flags",
]
"""Columns of the per-evaluator × indicator table (``format=csv``)."""

FLAG_WORDS = {
    "discrimination": "does not discriminate between the vehicles",
    "repeatability": "does not repeat their scores across replicates",
    "agreement": "does not agree with the rest of the panel",
}
ONE_REPLICATE_NOTE = (
    "One score per evaluator, product and indicator (no replicates): an evaluator's F test "
    "and MSE have no within-product degrees of freedom, so discrimination and repeatability "
    "cannot be assessed, and the panel's ANOVA cannot separate the vehicle × evaluator "
    "interaction from the error. Create the session with replicates 2 or 3 for them."
)


CACHE_SIZE = 32
_cache: OrderedDict[tuple[Any, ...], tuple[tuple[Any, ...], PanelOut, bytes]] = OrderedDict()
_cache_lock = threading.Lock()


def finite(value: Any) -> float | None:
    """``value`` as a float, or None where it is NaN, infinite or missing (JSON has neither)."""
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


@dataclass(frozen=True)
class ScoreTable:
    """A session's scores as the library's long table, with the evaluators' names."""

    columns: dict[str, np.ndarray]
    names: dict[int, str]
    vehicles: dict[str, str]

    @property
    def n_scores(self) -> int:
        """Rows of the table."""
        return int(self.columns["score"].shape[0])

    def without(self, excluded: set[int]) -> dict[str, np.ndarray]:
        """The table without the rows of the ``excluded`` evaluators."""
        keep = ~np.isin(self.columns["evaluator"], sorted(excluded))
        return {name: values[keep] for name, values in self.columns.items()}


def rating_session(db: Session, session_id: int) -> EvaluationSession:
    """The session (404), which must be a rating session (409: difference tests and staircases
    have answers, not scores)."""
    session = load_session(db, session_id)
    if session.kind != SessionKind.RATING:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session_id} is a {session.kind} session: its evaluators answer sets of "
            "drives instead of scoring them, so it has no panel performance",
        )
    return session


def _scores_of(
    session: EvaluationSession, include_nonconforming: bool, condition: str | None
) -> Any:
    """The SQL condition of the session's scores an analysis uses (the compared vehicles')."""
    where = [
        Evaluator.session_id == session.id,
        Trial.session_variant_id.in_([v.id for v in session.variants]),
        conforming(include_nonconforming),
    ]
    if condition is not None:
        where.append(Trial.condition_id == condition)
    return where


def score_table(
    db: Session,
    session: EvaluationSession,
    include_nonconforming: bool = False,
    condition: str | None = None,
) -> ScoreTable:
    """The session's current scores in long form (one query, through the Core layer: the rows
    are plain tuples, no ORM objects)."""
    query = (
        select(
            Trial.evaluator_id,
            Trial.session_variant_id,
            Trial.condition_id,
            Score.indicator,
            Trial.replicate,
            Score.value,
        )
        .join(Trial, Score.trial_id == Trial.id)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(*_scores_of(session, include_nonconforming, condition))
    )
    rows = db.connection().execute(query).all()
    evaluator, variant, cond, indicator, replicate, score = (
        tuple(zip(*rows, strict=True)) if rows else ((), (), (), (), (), ())
    )
    labels = {v.id: v.label for v in session.variants}
    variant_ids = np.asarray(variant, dtype=np.int64)
    distinct, inverse = np.unique(variant_ids, return_inverse=True)
    vehicle = np.asarray([labels[int(v)] for v in distinct], dtype=str)[inverse]
    columns = {
        "evaluator": np.asarray(evaluator, dtype=np.int64),
        "vehicle": vehicle if rows else np.asarray([], dtype=str),
        "condition": np.asarray(cond, dtype=str),
        "indicator": np.asarray(indicator, dtype=str),
        "replicate": np.asarray(replicate, dtype=np.int64),
        "score": np.asarray(score, dtype=np.float64),
    }
    return ScoreTable(
        columns=columns,
        names={e.id: e.name for e in session.evaluators},
        vehicles={v.label: session_variant_spec(v).name for v in session.variants},
    )


def fingerprint(
    db: Session, session: EvaluationSession, include_nonconforming: bool, condition: str | None
) -> tuple[Any, ...]:
    """What identifies the scores an analysis uses: their number, sum, largest id and latest
    change (a re-drive deletes a trial's scores, a revision updates its score's time)."""
    query = (
        select(func.count(Score.id), func.sum(Score.value), func.max(Score.id))
        .add_columns(func.max(Score.updated_at))
        .join(Trial, Score.trial_id == Trial.id)
        .join(Evaluator, Trial.evaluator_id == Evaluator.id)
        .where(*_scores_of(session, include_nonconforming, condition))
    )
    return tuple(db.connection().execute(query).one())


def check_condition(session: EvaluationSession, condition: str | None) -> None:
    """422 on ``condition`` unless it is None or one of the session's conditions."""
    if condition is not None and condition not in session.condition_ids:
        raise FieldError(
            "condition",
            f"{condition!r} is not a condition of session {session.id}; allowed: "
            f"{', '.join(session.condition_ids)}",
        )


def analyse(table: ScoreTable, rules: pp.FlagRules) -> pp.PanelPerformance:
    """The library's whole analysis; 409 where the scores do not allow it (e.g. one evaluator)."""
    try:
        return pp.panel_performance(table.columns, rules)
    except ValueError as exc:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"the panel performance cannot be computed from these scores yet: {exc}",
        ) from None


def flag_text(flag: pp.Flag, name: str) -> str:
    """``"Rater 8 does not agree with the rest of the panel: correlation … in 6 of 7
    indicators (> 50 %)."``"""
    return f"{name} {FLAG_WORDS.get(flag.kind, flag.kind)}: {flag.rule}."


def flagged_ids(flags: Sequence[pp.Flag]) -> list[int]:
    """The evaluators flagged on any criterion, by id."""
    return sorted({int(f.evaluator) for f in flags})


def excluding_flagged(
    db: Session,
    session_id: int,
    evaluator_ids: Sequence[int] | None,
    include_nonconforming: bool = False,
) -> list[int]:
    """The evaluators a results view ``exclude_flagged`` uses: ``evaluator_ids`` (default:
    every evaluator) without those the panel performance flags (default rules, every
    condition). 422 on ``exclude_flagged`` if nobody is left."""
    session = rating_session(db, session_id)
    table = score_table(db, session, include_nonconforming)
    flagged: set[int] = set()
    if table.n_scores:
        try:  # the flags alone: no mixed models to fit
            flags = pp.panel_flags(table.columns, pp.FlagRules())
        except ValueError as exc:
            raise HTTPException(
                status.HTTP_409_CONFLICT,
                f"the panel performance cannot be computed from these scores yet: {exc}",
            ) from None
        flagged = set(flagged_ids(flags))
    everyone = [e.id for e in session.evaluators]
    chosen = list(evaluator_ids) if evaluator_ids is not None else everyone
    kept = [e for e in chosen if e not in flagged]
    if not kept:
        raise FieldError("exclude_flagged", "every evaluator chosen is flagged: nobody is left")
    return kept


def _stats_out(
    stats: Sequence[pp.EvaluatorIndicatorStats], names: dict[int, str]
) -> list[EvaluatorIndicatorOut]:
    df_b = [s.df_between for s in stats]
    df_w = [s.df_within for s in stats]
    crit05 = pp.f_critical(df_b, df_w, 0.05) if stats else np.empty(0)
    crit01 = pp.f_critical(df_b, df_w, 0.01) if stats else np.empty(0)
    return [
        EvaluatorIndicatorOut(
            evaluator_id=int(s.evaluator),
            name=names.get(int(s.evaluator), s.evaluator),
            indicator=s.indicator,
            n_products=s.n_products,
            n_scores=s.n_scores,
            f=finite(s.f),
            p=finite(s.p),
            df_between=s.df_between,
            df_within=s.df_within,
            f_critical_05=finite(crit05[k]),
            f_critical_01=finite(crit01[k]),
            mse=finite(s.mse),
            mse_ratio=finite(s.mse_ratio),
            mean=float(s.mean),
            sd=finite(s.sd),
            range=finite(s.range),
            agreement=finite(s.agreement),
            n_common_products=s.n_common_products,
            tucker1_pc1=finite(s.tucker1_pc1),
            tucker1_pc2=finite(s.tucker1_pc2),
        )
        for k, s in enumerate(stats)
    ]


def _anova_out(anova: pp.PanelAnova) -> PanelAnovaOut:
    rows = {r.source: r for r in anova.rows}
    interaction = rows.get("product:evaluator")
    return PanelAnovaOut(
        indicator=anova.indicator,
        method=anova.method,
        model=anova.model,
        balanced=anova.balanced,
        n_products=anova.n_products,
        n_evaluators=anova.n_evaluators,
        n_replicates=anova.n_replicates,
        n_scores=anova.n_scores,
        rows=[
            AnovaRowOut(
                source=r.source,
                df=float(r.df),
                ss=finite(r.ss),
                ms=finite(r.ms),
                f=finite(r.f),
                p=finite(r.p),
                denominator=r.denominator,
                df_denominator=finite(r.df_denominator),
            )
            for r in anova.rows
        ],
        variance_components={k: finite(v) for k, v in anova.variance_components.items()},
        converged=anova.converged,
        notes=list(anova.notes),
        product_f=finite(anova.product.f),
        product_p=finite(anova.product.p),
        disagreement_f=finite(interaction.f) if interaction else None,
        disagreement_p=finite(interaction.p) if interaction else None,
    )


def _name(names: dict[int, str], label: str) -> str:
    return names.get(int(label), label)


def _without_flagged(
    table: ScoreTable, result: pp.PanelPerformance, flagged: list[int]
) -> WithoutFlaggedOut | None:
    if not flagged:
        return None
    kept = sorted({int(e) for e in result.evaluators} - set(flagged))
    tests = []
    after: dict[tuple[str, str], pp.PanelAnova] = {}
    if kept:
        try:
            reduced = pp.panel_anova(table.without(set(flagged)))
            after = {(a.indicator, a.method): a for a in reduced}
        except ValueError:
            after = {}  # too few evaluators left for the mixed model: the tests stay empty
    for a in result.anova:
        b = after.get((a.indicator, a.method))
        tests.append(
            ProductTestOut(
                indicator=a.indicator,
                method=a.method,
                f_with=finite(a.product.f),
                p_with=finite(a.product.p),
                f_without=finite(b.product.f) if b else None,
                p_without=finite(b.product.p) if b else None,
            )
        )
    return WithoutFlaggedOut(excluded=flagged, kept=kept, product_tests=tests)


def panel(
    db: Session,
    session_id: int,
    rules: pp.FlagRules,
    condition: str | None = None,
    include_nonconforming: bool = False,
) -> PanelOut:
    """The panel performance of a rating session (module docstring), from the cache while the
    scores are those it was computed from."""
    return panel_with_json(db, session_id, rules, condition, include_nonconforming)[0]


def panel_with_json(
    db: Session,
    session_id: int,
    rules: pp.FlagRules,
    condition: str | None = None,
    include_nonconforming: bool = False,
) -> tuple[PanelOut, bytes]:
    """:func:`panel` and its JSON (kept with it in the cache)."""
    session = rating_session(db, session_id)
    check_condition(session, condition)
    database = db.get_bind().engine.url.render_as_string(hide_password=True)
    key = (database, session_id, condition, include_nonconforming, rules)
    stamp = fingerprint(db, session, include_nonconforming, condition)
    with _cache_lock:
        cached = _cache.get(key)
        if cached is not None and cached[0] == stamp:
            _cache.move_to_end(key)
            return cached[1], cached[2]
    out = _compute(db, session, rules, condition, include_nonconforming)
    text = out.model_dump_json().encode()
    with _cache_lock:
        _cache[key] = (stamp, out, text)
        _cache.move_to_end(key)
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return out, text


def _compute(
    db: Session,
    session: EvaluationSession,
    rules: pp.FlagRules,
    condition: str | None,
    include_nonconforming: bool,
) -> PanelOut:
    table = score_table(db, session, include_nonconforming, condition)
    names = table.names
    notes = []
    if session.replicates == 1:
        notes.append(ONE_REPLICATE_NOTE)
    base: dict[str, Any] = {
        "session_id": session.id,
        "session_name": session.name,
        "conditions": session.condition_ids,
        "condition": condition,
        "replicates": session.replicates,
        "include_nonconforming": include_nonconforming,
        "n_scores": table.n_scores,
        "vehicles": table.vehicles,
        "rules": FlagRulesOut(
            alpha=rules.alpha,
            mse_ratio=rules.mse_ratio,
            min_agreement=rules.min_agreement,
            share=rules.share,
        ),
    }
    if not table.n_scores:
        return PanelOut(
            **base,
            products=[],
            indicators=[],
            evaluators=[],
            evaluator_stats=[],
            anova=[],
            tucker1=[],
            manhattan=[],
            profiles=[],
            flags=[],
            without_flagged=None,
            notes=[*notes, "No scores yet."],
        )
    result = analyse(table, rules)
    flags_of: dict[int, list[str]] = {}
    for flag in result.flags:
        flags_of.setdefault(int(flag.evaluator), []).append(flag.kind)
    flagged = flagged_ids(result.flags)
    if condition is None and len(session.condition_ids) > 1:
        notes.append(
            "Products are the vehicle × condition cells: an evaluator's F test across them "
            "also counts the differences between conditions. Choose one condition to compare "
            "the vehicles alone."
        )
    return PanelOut(
        **base,
        products=result.products,
        indicators=result.indicators,
        evaluators=[
            PanelEvaluator(
                evaluator_id=int(e), name=_name(names, e), flags=flags_of.get(int(e), [])
            )
            for e in result.evaluators
        ],
        evaluator_stats=_stats_out(result.evaluator_stats, names),
        anova=[_anova_out(a) for a in result.anova],
        tucker1=[
            Tucker1Out(
                indicator=t.indicator,
                products=t.products,
                explained=[float(x) for x in t.explained],
                loadings=[
                    LoadingOut(
                        evaluator_id=int(e),
                        name=_name(names, e),
                        pc1=finite(t.loadings[e][0]),
                        pc2=finite(t.loadings[e][1]),
                    )
                    for e in t.evaluators
                ],
                scores=[(float(a), float(b)) for a, b in t.scores],
            )
            for t in result.tucker1
        ],
        manhattan=[
            ManhattanOut(
                indicators=m.indicators,
                products=m.products,
                evaluators=[
                    ManhattanRowOut(
                        evaluator_id=int(e),
                        name=_name(names, e),
                        explained=[[finite(v) for v in column] for column in values],
                    )
                    for e, values in m.explained.items()
                ],
            )
            for m in result.manhattan
        ],
        profiles=[
            ProfileOut(
                indicator=p.indicator,
                products=p.products,
                panel_mean=[finite(v) for v in p.panel_mean],
                evaluators=[
                    ProfileLine(
                        evaluator_id=int(e), name=_name(names, e), means=[finite(v) for v in m]
                    )
                    for e, m in p.evaluator_means.items()
                ],
            )
            for p in result.profiles
        ],
        flags=[
            FlagOut(
                evaluator_id=int(f.evaluator),
                name=_name(names, f.evaluator),
                kind=f.kind,
                text=flag_text(f, _name(names, f.evaluator)),
                rule=f.rule,
                failed=f.failed,
                total=f.total,
                share=f.share,
                indicators={k: finite(v) for k, v in f.indicators.items()},
            )
            for f in result.flags
        ],
        without_flagged=_without_flagged(table, result, flagged),
        notes=notes,
    )


def panel_csv(out: PanelOut) -> str:
    """The per-evaluator × indicator table of :func:`panel` as CSV (:data:`STAT_COLUMNS`)."""
    flags = {e.evaluator_id: e.flags for e in out.evaluators}
    rows = []
    for s in out.evaluator_stats:
        row = s.model_dump()
        row["evaluator"] = row.pop("name")
        row["flags"] = " ".join(flags.get(s.evaluator_id, []))
        rows.append(row)
    return csv_text(rows, STAT_COLUMNS)

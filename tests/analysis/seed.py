"""Seed a complete evaluation through the public API (and the database where the API has no
write path: recorded-drive metrics and finished headless runs), with known scores.

Used by the analysis tests and by ``benchmarks/results_bench.py``. ``client`` is an
``httpx.Client``: a FastAPI ``TestClient`` (a subclass) or an ``httpx.Client`` on a live server.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from backend.domain import RunStatus
from backend.models import BatchRun, Trial, utcnow
from sim_core.conditions import CONDITIONS

VARIANT_OVERRIDES = {"vcu.antijerk_time_constant_s": 0.12}
"""The second vehicle of a seeded session: fcv_midsize with a slower anti-jerk filter."""


def score_for(rater: int, variant: int, condition: str, indicator: str) -> int:
    """A deterministic 1–7 score: a cell's "true" quality plus a small rater-specific offset;
    rater 7 (the eighth) scores the reverse of the others (a planted outlier)."""
    conditions = list(CONDITIONS)
    base = 2 + (conditions.index(condition) * 3 + len(indicator) + 2 * variant) % 5  # 2..6
    offset = (rater * 5 + conditions.index(condition)) % 3 - 1  # -1, 0, 1
    value = base + offset
    if rater == 7:
        value = 8 - base
    return int(min(7, max(1, value)))


def replicate_score(
    rater: int, variant: int, condition: str, indicator: str, replicate: int
) -> int:
    """The score of one replicate: :func:`score_for` for the first, then a known wobble of
    −1, 0 or +1; rater 6 (the seventh) repeats badly: ±3 on the later replicates."""
    value = score_for(rater, variant, condition, indicator)
    if replicate == 1:
        return value
    index = list(CONDITIONS).index(condition)
    wobble = (rater + 2 * replicate + index + len(indicator)) % 3 - 1
    if rater == 6:
        wobble = 3 if (replicate + index + len(indicator)) % 2 else -3
    return int(min(7, max(1, value + wobble)))


@dataclass
class Seeded:
    """A seeded session: its id, variants (session-variant ids in order) and the invites."""

    session_id: int
    variant_ids: list[int]
    evaluator_ids: list[int]
    tokens: list[str]
    variant_name: str


def ensure_variant(client: httpx.Client, headers: dict[str, str], name: str) -> str:
    """Create the seeded variant (once); returns its name."""
    listed = client.get("/api/vehicles", headers=headers).json()
    if not any(v["name"] == name for v in listed):
        created = client.post(
            "/api/vehicles",
            json={"name": name, "preset": "fcv_midsize", "overrides": VARIANT_OVERRIDES},
            headers=headers,
        )
        assert created.status_code == 201, created.text
    return name


def create_session(
    client: httpx.Client,
    headers: dict[str, str],
    evaluators: int = 8,
    conditions: list[str] | None = None,
    variant_name: str = "slow anti-jerk",
    replicates: int = 1,
) -> Seeded:
    """Create and open a two-variant session (fcv_midsize and the seeded variant) whose trials
    may be scored without a drive (the seeded panel scores trials nobody drove), each trial
    ``replicates`` times."""
    ensure_variant(client, headers, variant_name)
    body: dict[str, Any] = {
        "name": "Seeded panel",
        "variants": ["fcv_midsize", variant_name],
        "evaluators": [{"name": f"Rater {i + 1}"} for i in range(evaluators)],
        "seed": 42,
        "blinded": True,
        "allow_scoring_without_drive": True,
        "replicates": replicates,
    }
    if conditions is not None:
        body["conditions"] = conditions
    created = client.post("/api/sessions", json=body, headers=headers)
    assert created.status_code == 201, created.text
    data = created.json()
    opened = client.post(f"/api/sessions/{data['id']}/open", headers=headers)
    assert opened.status_code == 200, opened.text
    return Seeded(
        session_id=data["id"],
        variant_ids=[v["id"] for v in data["variants"]],
        evaluator_ids=[e["id"] for e in data["evaluators"]],
        tokens=[invite["token"] for invite in data["invites"]],
        variant_name=variant_name,
    )


def submit_scores(
    client: httpx.Client, seeded: Seeded, raters: range | list[int] | None = None, skip: int = 0
) -> dict[tuple[int, int, str, str], int]:
    """Every rater in ``raters`` (default: all) scores all their trials with :func:`score_for`;
    with ``skip`` > 0 the last rater leaves their last ``skip`` trials unscored.
    Returns {(rater, variant index, condition, indicator): score}."""
    given: dict[tuple[int, int, str, str], int] = {}
    chosen = list(raters) if raters is not None else list(range(len(seeded.tokens)))
    for rater in chosen:
        auth = {"Authorization": f"Bearer {seeded.tokens[rater]}"}
        trials = client.get(f"/api/sessions/{seeded.session_id}/trials", headers=auth).json()
        if skip and rater == chosen[-1]:
            trials = trials[:-skip]
        scores = []
        for trial in trials:
            variant = seeded.variant_ids.index(trial["session_variant_id"])
            condition = trial["condition"]["id"]
            for indicator in trial["condition"]["indicators"]:
                value = score_for(rater, variant, condition, indicator)
                given[(rater, variant, condition, indicator)] = value
                scores.append({"trial_id": trial["id"], "indicator": indicator, "score": value})
        put = client.put(
            f"/api/sessions/{seeded.session_id}/scores", json={"scores": scores}, headers=auth
        )
        assert put.status_code == 200, put.text
    return given


def submit_replicated_scores(
    client: httpx.Client, seeded: Seeded, headers: dict[str, str]
) -> dict[tuple[int, int, str, str, int], int]:
    """Every rater scores all their trials with :func:`replicate_score` (the replicates read
    from the admin's trial list: ``headers``). Returns {(rater, variant index, condition,
    indicator, replicate): score}."""
    listed = client.get(f"/api/sessions/{seeded.session_id}/trials", headers=headers).json()
    replicate_of = {t["id"]: t["replicate"] for t in listed}
    given: dict[tuple[int, int, str, str, int], int] = {}
    for rater, token in enumerate(seeded.tokens):
        auth = {"Authorization": f"Bearer {token}"}
        trials = client.get(f"/api/sessions/{seeded.session_id}/trials", headers=auth).json()
        scores = []
        for trial in trials:
            variant = seeded.variant_ids.index(trial["session_variant_id"])
            condition = trial["condition"]["id"]
            replicate = replicate_of[trial["id"]]
            for indicator in trial["condition"]["indicators"]:
                value = replicate_score(rater, variant, condition, indicator, replicate)
                given[(rater, variant, condition, indicator, replicate)] = value
                scores.append({"trial_id": trial["id"], "indicator": indicator, "score": value})
        for start in range(0, len(scores), 1000):
            put = client.put(
                f"/api/sessions/{seeded.session_id}/scores",
                json={"scores": scores[start : start + 1000]},
                headers=auth,
            )
            assert put.status_code == 200, put.text
    return given


def drive_metric(variant: int, condition: str, rater: int) -> float:
    """The seeded recorded-drive value of every metric of a trial (a known function)."""
    return 0.1 * (1 + list(CONDITIONS).index(condition)) + 0.5 * variant + 0.01 * rater


def seed_drive_metrics(factory: sessionmaker[Session], seeded: Seeded, metrics: list[str]) -> None:
    """Give every trial of the session recorded-drive ``metrics`` (the drive page's job)."""
    rater_of = {e: i for i, e in enumerate(seeded.evaluator_ids)}
    with factory() as db:
        trials = db.query(Trial).filter(Trial.evaluator_id.in_(seeded.evaluator_ids)).all()
        for trial in trials:
            variant = seeded.variant_ids.index(trial.session_variant_id)
            value = drive_metric(variant, trial.condition_id, rater_of[trial.evaluator_id])
            trial.metrics = {m: value for m in metrics}
            trial.finished_at = utcnow()
        db.commit()


def headless_metric(variant: int, condition: str) -> float:
    """The seeded headless value of every metric (a known function)."""
    return 1.0 + np.sin(list(CONDITIONS).index(condition)) + variant


def seed_headless_run(
    factory: sessionmaker[Session],
    preset: str,
    overrides: dict[str, Any],
    variant: int,
    conditions: list[str],
    metrics: list[str],
) -> int:
    """A finished batch run of one vehicle as the run worker would store it; returns its id."""
    results = {
        "vehicle": {"name": preset, "preset": preset, "overrides": overrides},
        "results": [
            {
                "condition": c,
                "category": CONDITIONS[c].category,
                "metrics": {m: headless_metric(variant, c) for m in metrics},
                "predicted_scores": {},
            }
            for c in conditions
        ],
    }
    with factory() as db:
        run = BatchRun(
            status=RunStatus.DONE,
            progress=1.0,
            vehicle=preset,
            preset=preset,
            overrides=overrides,
            conditions=conditions,
            results=results,
            traces={},
            started_at=utcnow(),
            finished_at=utcnow(),
        )
        db.add(run)
        db.commit()
        return run.id

"""Staircase sessions through the API: a simulated evaluator with a known just-noticeable
difference answers every pair (the session allows answering without a drive); the levels
follow the weighted up-down rule, the track converges near the 75 % point, and the
psychometric fit recovers the JND within its confidence interval. Bad designs are refused."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy import stats as sps
from sqlalchemy import select

from backend.models import TrialSet
from backend.vehicles import trial_vehicle_spec
from tests.app_state import app_state

from . import conftest as fixtures
from .conftest import ADMIN, SessionMaker, bearer

client = fixtures.shared_client
"""One app per database for the whole module: its tests only add sessions of their own."""

PARAMETER = "vcu.antijerk_time_constant_s"
STANDARD, COMPARISON = 0.04, 0.24
SPAN = COMPARISON - STANDARD
JND = 0.05  # of the simulated evaluator, in seconds of the time constant
SIGMA = JND / float(sps.norm.ppf(0.75))  # P(right | x) = Φ(x / σ): the 2-AFC of a JND of 0.05 s
STEP = 0.05
DESIGN = {
    "parameter": PARAMETER,
    "standard": STANDARD,
    "comparison": COMPARISON,
    "more": "standard",  # a slower anti-jerk filter: less jerk, so the standard has more
    "start_level": 0.6,
    "step": STEP,
    "target": 0.75,
    "max_reversals": 40,
    "max_trials": 200,
    "discard_reversals": 2,
}


def _staircase_session(make_session: SessionMaker, evaluators: int, **extra: Any) -> dict:
    return make_session(
        kind="staircase",
        variants=["fcv_midsize"],
        conditions=["tip_30_at_25"],
        attribute="jerk",
        staircase={**DESIGN, **extra},
        evaluators=[{"name": f"Listener {i + 1}"} for i in range(evaluators)],
    )


def _open_set(client: TestClient, evaluator_id: int) -> TrialSet | None:
    factory = app_state(client).session_factory
    with factory() as db:
        return db.scalars(
            select(TrialSet).where(TrialSet.evaluator_id == evaluator_id, TrialSet.answer.is_(None))
        ).one_or_none()


@pytest.mark.slow  # about 300 answers through the API per database
def test_a_simulated_evaluator_with_a_known_jnd_is_recovered(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = _staircase_session(make_session, evaluators=3)
    sid = created["id"]
    assert created["kind"] == "staircase" and created["staircase"]["parameter"] == PARAMETER
    rng = np.random.default_rng(20250101)
    for evaluator, invite in zip(created["evaluators"], created["invites"], strict=True):
        token = invite["token"]
        first = client.get(f"/api/sessions/{sid}/sets", headers=bearer(token)).json()
        assert len(first) == 1 and first[0]["question"] == "Which of the two drives had more jerk?"
        assert first[0]["choices"] == [1, 2] and first[0]["order"] is None
        trials = client.get(f"/api/sessions/{sid}/trials", headers=bearer(token)).json()
        assert [t["vehicle_label"] for t in trials] == ["Drive 1", "Drive 2"]
        while (pair := _open_set(client, evaluator["id"])) is not None:
            difference = float(pair.level or 0.0) * SPAN
            right = bool(rng.random() < sps.norm.cdf(difference / SIGMA))
            drive = pair.correct + 1 if right else 2 - pair.correct
            answered = client.post(
                f"/api/sessions/{sid}/sets/{pair.id}/answer",
                json={"drive": drive},
                headers=bearer(token),
            )
            assert answered.status_code == 200, answered.text

    result = client.get(f"/api/sessions/{sid}/staircase", headers=ADMIN)
    assert result.status_code == 200, result.text
    body = result.json()
    assert body["parameter"] == PARAMETER and body["more"] == "standard"
    x75 = JND  # the 2-AFC's point of subjective equality is 0: x75 = PSE + JND
    for track in body["evaluators"]:
        assert track["finished"] and track["next_level"] is None
        levels = [p["level"] for p in track["pairs"]]
        assert levels[0] == pytest.approx(0.6)
        # the weighted up-down rule: down one step after a right answer, up three after a wrong
        for before, after, pair in zip(levels, levels[1:], track["pairs"], strict=False):
            step = -STEP if pair["correct"] else 3 * STEP
            assert after == pytest.approx(min(1.0, max(0.0, before + step)))
        assert len(track["reversal_levels"]) == 40 or track["answered"] == 200
        # converged near the 75 % point
        assert abs(track["threshold_difference"] - x75) < 0.5 * x75, track["threshold_difference"]
        assert track["fit"] is not None and track["fit"]["jnd"]["value"] > 0
    fit = body["panel_fit"]
    assert fit["n_trials"] == sum(t["answered"] for t in body["evaluators"])
    assert fit["jnd"]["ci_low"] <= JND <= fit["jnd"]["ci_high"], fit["jnd"]
    assert fit["pse"]["ci_low"] <= 0.0 <= fit["pse"]["ci_high"], fit["pse"]
    assert fit["jnd"]["ci_high"] - fit["jnd"]["ci_low"] < JND  # and the interval is informative


def test_the_pairs_drive_the_standard_and_the_comparison(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = _staircase_session(make_session, evaluators=1, start_level=0.5)
    sid = created["id"]
    (pair,) = client.get(f"/api/sessions/{sid}/sets", headers=ADMIN).json()
    assert pair["level"] == pytest.approx(0.5) and pair["order"] in ("SC", "CS")
    values = {d["drive"]: d["value"] for d in pair["drives"]}
    standard_drive = pair["order"].index("S") + 1
    assert values[standard_drive] == pytest.approx(STANDARD)
    assert values[3 - standard_drive] == pytest.approx(STANDARD + 0.5 * SPAN)
    assert pair["correct"] == standard_drive  # "more": the standard
    factory = app_state(client).session_factory
    with factory() as db:
        trial_set = db.get(TrialSet, pair["id"])
        assert trial_set is not None
        specs = {t.slot + 1: trial_vehicle_spec(t) for t in trial_set.trials}
    # what the drive simulates: the vehicle with the drive's value of the parameter
    assert specs[standard_drive].overrides == {PARAMETER: STANDARD}
    vcu = specs[3 - standard_drive].params().vcu
    assert vcu is not None and vcu.antijerk_time_constant_s == pytest.approx(0.14)
    token = created["invites"][0]["token"]
    answered = client.post(
        f"/api/sessions/{sid}/sets/{pair['id']}/answer",
        json={"drive": standard_drive},
        headers=bearer(token),
    )
    assert answered.status_code == 200
    sets = client.get(f"/api/sessions/{sid}/sets", headers=ADMIN).json()
    assert [s["level"] for s in sets] == pytest.approx([0.5, 0.45])  # right: one step down
    again = client.post(
        f"/api/sessions/{sid}/sets/{pair['id']}/answer", json={"drive": 1}, headers=bearer(token)
    )
    assert again.status_code == 409
    early = client.get(f"/api/sessions/{sid}/staircase", headers=ADMIN).json()
    assert early["evaluators"][0]["fit"] is None and early["evaluators"][0]["fit_error"]
    assert client.get(f"/api/sessions/{sid}/discrimination", headers=ADMIN).status_code == 409


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"staircase": None}, "staircase", "is required"),
        ({"staircase": {"parameter": PARAMETER, "standard": 0.04}}, "staircase.comparison", ""),
        (
            {"staircase": {**DESIGN, "comparison": STANDARD}},
            "staircase",
            "needs a parameter range",
        ),
        ({"staircase": {**DESIGN, "parameter": "vcu.nope"}}, "staircase.parameter", "unknown"),
        ({"staircase": {**DESIGN, "comparison": 1.5}}, "staircase.comparison", "1"),
        ({"staircase": {**DESIGN, "step": 0}}, "staircase.step", "from 0.005"),
        ({"variants": ["fcv_midsize", "conventional_midsize"]}, "variants", "one vehicle"),
        ({"conditions": ["tip_30_at_25", "tip_50_at_25"]}, "conditions", "exactly one"),
        ({"attribute": None}, "attribute", "more of an indicator"),
        ({"attribute": "shrugging"}, "attribute", "not an indicator"),
        ({"replicates": 2}, "replicates", "no replicates"),
        ({"kind": "rating"}, "staircase", "leave it out"),
    ],
)
def test_bad_staircase_designs_are_refused(
    client: TestClient, change: dict[str, Any], field: str, words: str
) -> None:
    body = {
        "name": "jnd",
        "kind": "staircase",
        "variants": ["fcv_midsize"],
        "conditions": ["tip_30_at_25"],
        "attribute": "jerk",
        "staircase": DESIGN,
        **change,
    }
    response = client.post("/api/sessions", json=body, headers=ADMIN)
    assert response.status_code == 422, response.text
    error = response.json()["errors"][0]
    assert error["field"] == field and words in error["message"], error
